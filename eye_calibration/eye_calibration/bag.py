"""A calibration run's :class:`~eye_calibration.recording.Recording` from a rosbag2 bag (``rosbags``, no rclpy).

Topics read (the graph's names; times are the messages' header stamps, the robot's clock):

- ``eye/motor_states`` (sensor_msgs/JointState): ``position`` rad, ``effort`` = Present Current, A,
  reordered to :data:`eye_description.frames.MUSCLES` by joint name;
- ``eye/vision/orientation`` (geometry_msgs/QuaternionStamped): the vision node's eye orientation,
  from the free 6-DoF marker pose (the node's ``fixed_centre: false``);
- ``eye/vision/panel_pose`` (geometry_msgs/PoseStamped, frame ``eye_camera_optical``): the panel's
  pose in the camera, stamped like the orientation it came with;
- ``eye/motor_trajectory`` (trajectory_msgs/JointTrajectory): the goal positions, for the record.

A bag without motor states or vision raises :class:`~eye_calibration.fit.CalibrationError`
naming the missing topic.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from scipy.spatial.transform import Rotation

from eye_description.frames import MUSCLES

from .fit import CalibrationError
from .recording import Recording
from .sensors import camera_in_panel

MOTOR_STATES = "/eye/motor_states"
VISION_ORIENTATION = "/eye/vision/orientation"
PANEL_POSE = "/eye/vision/panel_pose"
TRAJECTORY = "/eye/motor_trajectory"


def _stamp(header) -> float:
    return header.stamp.sec + 1e-9 * header.stamp.nanosec


def recording_from_bag(path: str | Path) -> Recording:
    """Read the calibration's streams from the bag at ``path`` (module doc)."""
    motor_times, spindle_rad, current_a = [], [], []
    orientations: dict[float, np.ndarray] = {}
    panel_poses: dict[float, tuple[np.ndarray, np.ndarray]] = {}
    command_times, commands = [], []
    try:
        reader = AnyReader([Path(path)], default_typestore=get_typestore(Stores.ROS2_JAZZY))
        reader.open()
    except Exception as error:                          # rosbags raises its own error types per storage
        raise CalibrationError(f"{path}: cannot open the bag: {error}") from error
    try:
        topics = {c.topic for c in reader.connections}
        for topic in (MOTOR_STATES, VISION_ORIENTATION, PANEL_POSE):
            if topic not in topics:
                raise CalibrationError(f"{path}: the bag has no {topic} (recorded topics: {sorted(topics)})")
        wanted = [c for c in reader.connections if c.topic in (MOTOR_STATES, VISION_ORIENTATION, PANEL_POSE, TRAJECTORY)]
        for connection, _, raw in reader.messages(connections=wanted):
            message = reader.deserialize(raw, connection.msgtype)
            if connection.topic == MOTOR_STATES:
                order = [list(message.name).index(m) for m in MUSCLES]
                motor_times.append(_stamp(message.header))
                spindle_rad.append(np.asarray(message.position)[order])
                current_a.append(np.asarray(message.effort)[order])
            elif connection.topic == VISION_ORIENTATION:
                q = message.quaternion
                orientations[_stamp(message.header)] = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
            elif connection.topic == PANEL_POSE:
                pose = message.pose
                q = pose.orientation
                panel_poses[_stamp(message.header)] = (Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix(),
                                                       np.array([pose.position.x, pose.position.y, pose.position.z]))
            else:
                start = _stamp(message.header)
                order = [list(message.joint_names).index(m) for m in MUSCLES]
                for point in message.points:
                    command_times.append(start + point.time_from_start.sec + 1e-9 * point.time_from_start.nanosec)
                    commands.append(np.asarray(point.positions)[order])
    finally:
        reader.close()
    stamps = sorted(set(orientations) & set(panel_poses))
    if not motor_times or not stamps:
        raise CalibrationError(f"{path}: no motor states or no vision frames with both orientation and panel pose")
    motor_order = np.argsort(motor_times)
    return Recording(np.array(motor_times)[motor_order], np.array(spindle_rad)[motor_order],
                     np.array(current_a)[motor_order], np.array(stamps),
                     np.array([orientations[t] for t in stamps]),
                     np.array([camera_in_panel(*panel_poses[t]) for t in stamps]),
                     np.array(command_times), np.array(commands).reshape(-1, len(MUSCLES)))
