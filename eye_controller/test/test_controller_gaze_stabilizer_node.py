"""The gaze_stabilizer node over real DDS: head/imu in, the VOR's motor commands out at the control rate."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
from rclpy.time import Time
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import Imu, JointState

from eye_controller.gaze_stabilizer_node import IMU_QOS
from eye_controller.plant_models import PlantModels
from eye_controller.vor import lead_coefficients
from eye_description.description import load_description
from eye_description.frames import MUSCLES

pytestmark = pytest.mark.dds
PERIOD_NS = 2_500_000
BIAS = np.array([0.01, -0.012, 0.015])
YAW_RATE = 0.5            # rad/s, after the calibration


def imu(stamp_ns: int, rate) -> Imu:
    message = Imu()
    message.header.stamp = Time(nanoseconds=stamp_ns).to_msg()
    message.header.frame_id = "head_imu"
    message.orientation_covariance[0] = -1.0
    message.angular_velocity.x, message.angular_velocity.y, message.angular_velocity.z = (float(v) for v in rate)
    return message


def test_the_reflex_turns_the_eye_against_the_head_at_the_control_rate(ros_run, ros_probe):
    node = ros_run("eye_controller", "gaze_stabilizer", "--ros-args", "-p", "calibration_s:=0.25",
                   "-p", "diagnostics_period:=0.5")
    commands = ros_probe.subscribe(JointState, "eye/motor_commands", qos=1000)
    diagnostics = ros_probe.subscribe(DiagnosticArray, "/diagnostics")
    imus = ros_probe.publisher(Imu, "head/imu", IMU_QOS)
    orientation = ros_probe.publisher(QuaternionStamped, "eye/orientation")
    ros_probe.wait(lambda: imus.get_subscription_count() and orientation.get_subscription_count(), 60.0,
                   "the node's subscriptions")
    eye = QuaternionStamped()
    eye.header.frame_id = "head"
    eye.quaternion.w = 1.0
    orientation.publish(eye)
    bad = QuaternionStamped()
    bad.header.frame_id = "head"
    bad.quaternion.w = 2.0
    orientation.publish(bad)
    rest, turning = 120, 80                                   # 0.3 s at rest, then 0.2 s turning
    for k in range(rest + turning):
        rate = BIAS + (np.array([0.0, 0.0, YAW_RATE]) if k >= rest else 0.0)
        imus.publish(imu((k + 1) * PERIOD_NS, rate))
        if k % 10 == 0:
            time.sleep(0.01)
    imus.publish(imu(PERIOD_NS, BIAS))                        # backwards
    imus.publish(imu((rest + turning + 1) * PERIOD_NS, [math.nan, 0.0, 0.0]))
    last_ns = (rest + turning) * PERIOD_NS
    ros_probe.wait(lambda: commands and Time.from_msg(commands[-1].header.stamp).nanoseconds == last_ns, 60.0,
                   "the command of the last sample")
    stamps = np.array([Time.from_msg(c.header.stamp).nanoseconds for c in commands])
    assert np.all(np.diff(stamps) == 2 * PERIOD_NS)           # one command per 5 ms control period
    assert list(commands[0].name) == list(MUSCLES)
    plant = PlantModels(load_description(with_camera=False))
    start = plant.equilibrium(Rotation.identity())
    np.testing.assert_allclose(commands[0].position, start.command, atol=2e-3)
    # After the head has turned by θ (from sample ``rest`` on), the eye is commanded to −(θ + ω τ₁) about the
    # yaw: the world gaze held, the servos' and the eye's lag led (within the trapezoid's half period at
    # the turn's onset, 1.2e-3 rad of eye, about 2e-3 rad of spindle).
    first, _ = lead_coefficients(plant)
    turned = YAW_RATE * (last_ns - rest * PERIOD_NS) * 1e-9
    expected = plant.equilibrium(Rotation.from_rotvec([0.0, 0.0, -(turned + YAW_RATE * first)]), check_stability=False)
    np.testing.assert_allclose(commands[-1].position, expected.command, atol=4e-3)
    assert np.max(np.abs(np.array(commands[-1].position) - start.command)) > 0.05    # it did move

    def values():
        for array in reversed(diagnostics):
            for status in array.status:
                if status.name == "eye_controller: gaze_stabilizer":
                    return {kv.key: kv.value for kv in status.values}
        return {}

    # A saccade to 10 deg left in the world, the head held still from now on: the eye lands where that
    # world direction is seen from the turned head (the held world gaze was the start's, primary position).
    targets = ros_probe.publisher(Vector3Stamped, "eye/gaze_target_world")
    ros_probe.wait(lambda: targets.get_subscription_count(), 60.0, "the node's world target subscription")
    target = Vector3Stamped()
    target.header.frame_id = "world"
    targets.publish(target)                                   # a zero direction: refused
    target.vector.x, target.vector.y = math.cos(math.radians(10.0)), math.sin(math.radians(10.0))
    targets.publish(target)
    ros_probe.wait(lambda: values().get("saccades") == "1", 60.0, "the saccade taken")
    after = rest + turning + 2
    for k in range(after, after + 120):                       # 0.3 s, the head still
        imus.publish(imu(k * PERIOD_NS, BIAS))
        if k % 10 == 0:
            time.sleep(0.01)
    ros_probe.wait(lambda: Time.from_msg(commands[-1].header.stamp).nanoseconds == (after + 118) * PERIOD_NS, 60.0,
                   "the commands after the saccade")
    landed = plant.equilibrium(Rotation.from_rotvec([0.0, 0.0, math.radians(10.0) - turned]), check_stability=False)
    np.testing.assert_allclose(commands[-1].position, landed.command, atol=4e-3)

    ros_probe.wait(lambda: values().get("rejected.imu_non_finite") == "1", 60.0, "the diagnostics")
    counted = values()
    assert counted["state"] == "running"
    assert counted["rejected.imu_time_backwards"] == "1" and counted["rejected.orientation_invalid"] == "1"
    assert counted["rejected.target_invalid"] == "1"
    assert node.process.poll() is None
