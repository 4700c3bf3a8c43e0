"""Message building shared by the project's nodes and experiment scripts (shell, like :mod:`.node_main`).

- :func:`duration_msg`: float seconds as a ``builtin_interfaces/Duration``, rounded to the
  nanosecond by rclpy's :class:`~rclpy.duration.Duration` (``Duration(seconds=...)`` would truncate:
  0.1 s summed ten times, 0.9999999999999999 s, would become 999 999 999 ns).
- :func:`joint_trajectory`: a ``trajectory_msgs/JointTrajectory`` of timed joint positions in the
  ``head`` frame, as the planner sends its plans and ``eye-demo`` its motor paths.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

from builtin_interfaces.msg import Duration as DurationMessage
from builtin_interfaces.msg import Time as TimeMessage
from rclpy.duration import Duration
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from .frames import HEAD_FRAME


def duration_msg(seconds: float) -> DurationMessage:
    """``seconds`` (s) as a Duration message, to the nearest nanosecond."""
    return Duration(nanoseconds=round(float(seconds) * 1e9)).to_msg()


def joint_trajectory(joint_names: Sequence[str], times_s: Iterable[float], positions: Iterable[Sequence[float]],
                     start: TimeMessage | None = None) -> JointTrajectory:
    """A JointTrajectory: one point per time (s from ``start``) with its positions (rad), frame ``head``.

    ``start`` is the header stamp; None leaves it zero, which the driver reads as "start on arrival".
    """
    message = JointTrajectory(joint_names=list(joint_names))
    message.header.frame_id = HEAD_FRAME
    if start is not None:
        message.header.stamp = start
    message.points = [JointTrajectoryPoint(positions=[float(v) for v in position], time_from_start=duration_msg(t))
                      for t, position in zip(times_s, positions)]
    return message
