"""eye-calibrate fit reads a calibration run from a real rosbag2 bag: the graph's topics, message types and stamps."""

import numpy as np
from scipy.spatial.transform import Rotation

from eye_bringup.bag import BagWriter, make_qos
from eye_calibration.bag import MOTOR_STATES, PANEL_POSE, VISION_ORIENTATION, recording_from_bag
from eye_calibration.recording import Recording


def _recording() -> Recording:
    rng = np.random.default_rng(0)
    motor_times = np.round(np.arange(0.0, 1.0, 0.005), 3)
    vision_times = np.round(np.arange(0.0, 1.0, 1 / 30), 3)
    rotations = Rotation.from_rotvec(rng.normal(0.0, 0.2, (len(vision_times), 3))).as_matrix()
    return Recording(motor_times, rng.normal(0.0, 0.5, (len(motor_times), 6)), rng.normal(0.03, 0.01, (len(motor_times), 6)),
                     vision_times, rotations, rng.normal(0.0, 0.1, (len(vision_times), 3)) + [0.0, 0.0, 0.22])


def _write_bag(path, recording: Recording, joint_order):
    with BagWriter(path) as writer:
        types = writer.typestore.types
        Header, Time = types["std_msgs/msg/Header"], types["builtin_interfaces/msg/Time"]

        def header(t, frame):
            return Header(stamp=Time(sec=int(t), nanosec=int(round((t - int(t)) * 1e9))), frame_id=frame)

        def write_message(topic, timestamp_ns, message):
            writer.write(topic, timestamp_ns, writer.typestore.serialize_cdr(message, message.__msgtype__))

        for topic, msgtype in ((MOTOR_STATES, "sensor_msgs/msg/JointState"),
                               (VISION_ORIENTATION, "geometry_msgs/msg/QuaternionStamped"),
                               (PANEL_POSE, "geometry_msgs/msg/PoseStamped")):
            writer.add_topic(topic, msgtype, [make_qos()])
        order = [recording.joint_names.index(name) for name in joint_order]
        for t, position, current in zip(recording.motor_times_s, recording.spindle_rad, recording.current_a):
            message = types["sensor_msgs/msg/JointState"](header=header(t, ""), name=list(joint_order),
                                                          position=position[order], velocity=np.zeros(6),
                                                          effort=current[order])
            write_message(MOTOR_STATES, int(t * 1e9), message)
        Quaternion, Point, Pose = (types[f"geometry_msgs/msg/{name}"] for name in ("Quaternion", "Point", "Pose"))
        for t, rotation, centre in zip(recording.vision_times_s, recording.vision_rotations,
                                       recording.camera_in_panel_m):
            x, y, z, w = Rotation.from_matrix(rotation).as_quat()
            write_message(VISION_ORIENTATION, int(t * 1e9), types["geometry_msgs/msg/QuaternionStamped"](
                header=header(t, "head"), quaternion=Quaternion(x=x, y=y, z=z, w=w)))
            # The panel in the camera whose centre is ``centre`` in the panel frame: R_cp = I, t_cp = −centre.
            pose = Pose(position=Point(x=-centre[0], y=-centre[1], z=-centre[2]),
                        orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))
            write_message(PANEL_POSE, int(t * 1e9), types["geometry_msgs/msg/PoseStamped"](
                header=header(t, "eye_camera_optical"), pose=pose))


def test_a_calibration_bag_reads_back_as_the_recording(tmp_path):
    recording = _recording()
    joint_order = ("IO", "SO", "IR", "SR", "LR", "MR")            # the driver's own order is honoured by name
    _write_bag(tmp_path / "calibration", recording, joint_order)
    read = recording_from_bag(tmp_path / "calibration")
    np.testing.assert_allclose(read.motor_times_s, recording.motor_times_s, atol=1e-9)
    np.testing.assert_allclose(read.spindle_rad, recording.spindle_rad)
    np.testing.assert_allclose(read.current_a, recording.current_a)
    np.testing.assert_allclose(read.vision_times_s, recording.vision_times_s, atol=1e-9)
    np.testing.assert_allclose(read.vision_rotations, recording.vision_rotations, atol=1e-12)
    np.testing.assert_allclose(read.camera_in_panel_m, recording.camera_in_panel_m, atol=1e-12)
