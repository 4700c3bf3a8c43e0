"""The plant's synthetic eye camera feeds the torsion estimator over real DDS (issue 6, closed loop).

plant_sim renders what the camera inside the eye sees of the calibration panel, stamped with the
orientation it was rendered from; torsion_estimator measures the orientation from the markers.
The estimate, matched by stamp to the plant's own ``eye/orientation``, must agree within the
markers' tolerance (0.2 deg per axis), and the CameraInfo must carry the description's intrinsics.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_msgs.msg import QuaternionStamped
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import CameraInfo, Image, JointState
from rclpy.qos import qos_profile_sensor_data

from eye_description.description import load_description
from eye_description.frames import MUSCLES, as_gaze_angles
from eye_plant_sim.dynamics import EyeModel
from eye_plant_sim.statics import orientation_from_angles, solve_equilibrium

pytestmark = pytest.mark.dds


def stamp_ns(message) -> int:
    return message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec


def rotation_of(message: QuaternionStamped) -> Rotation:
    q = message.quaternion
    return Rotation.from_quat([q.x, q.y, q.z, q.w])


def test_camera_frames_come_back_as_the_plants_orientation(ros_run, ros_probe):
    description = load_description()
    target = solve_equilibrium(EyeModel.from_description(description),
                               orientation_from_angles(math.radians(12.0), math.radians(-8.0)))
    assert target.feasible, target.reason
    plant = ros_run("eye_plant_sim", "plant_sim")
    vision = ros_run("eye_vision", "torsion_estimator")
    truth = ros_probe.subscribe(QuaternionStamped, "eye/orientation", qos=500)
    estimates = ros_probe.subscribe(QuaternionStamped, "eye/vision/orientation")
    images = ros_probe.subscribe(Image, "eye_camera/image_raw", qos=qos_profile_sensor_data)
    infos = ros_probe.subscribe(CameraInfo, "eye_camera/camera_info", qos=qos_profile_sensor_data)
    motor_states = ros_probe.publisher(JointState, "eye/motor_states")

    def hold_target():
        message = JointState(name=list(MUSCLES), position=[float(p) for p in target.spindle_rad])
        message.header.stamp = ros_probe.node.get_clock().now().to_msg()
        motor_states.publish(message)

    def settled_estimates():
        hold_target()
        by_stamp = {stamp_ns(m): rotation_of(m) for m in truth}
        return [(by_stamp[stamp_ns(e)], rotation_of(e)) for e in estimates
                if stamp_ns(e) in by_stamp
                and (Rotation.from_matrix(target.rotation).inv() * by_stamp[stamp_ns(e)]).magnitude() < math.radians(0.01)]

    ros_probe.wait(lambda: len(settled_estimates()) >= 5, timeout=120.0,
                   what="vision estimates of the settled eye, matched by stamp to the plant's orientation")
    for true_rotation, estimate in settled_estimates():
        error_deg = np.degrees(as_gaze_angles(estimate) - as_gaze_angles(true_rotation))
        assert np.all(np.abs(error_deg) < 0.2), error_deg

    image, info = images[-1], infos[-1]
    camera = description.camera
    assert (image.width, image.height, image.encoding) == (camera.width, camera.height, "mono8")
    assert image.header.frame_id == info.header.frame_id == "eye_camera_optical"
    np.testing.assert_allclose(np.reshape(info.k, (3, 3)), camera.camera_matrix)
    assert plant.process.poll() is None and vision.process.poll() is None
