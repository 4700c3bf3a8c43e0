"""``gaze_stabilizer``: the VOR beside the planner, a thin ROS shell over :class:`eye_controller.vor.GazeStabilizer`.

- subscribes ``head/imu`` (sensor_msgs/Imu, reliable): the head gyro; the samples of the first
  ``calibration_s`` (the head at rest) give its bias, and from then on every sample at least one control
  period after the last command drives one :meth:`~eye_controller.vor.GazeStabilizer.update`;
- subscribes ``eye/orientation`` (geometry_msgs/QuaternionStamped, frame ``head``): the eye in the head
  (on the robot remap it to ``eye/fused/orientation``); the newest one when the reflex starts is the gaze
  it holds in the world;
- subscribes ``eye/gaze_target_world`` (geometry_msgs/Vector3Stamped, frame ``world``): a saccade on the
  moving head to this gaze direction in the world as the reflex knows it (the head's frame when the
  reflex started, carried by the head gyro), :meth:`~eye_controller.vor.GazeStabilizer.saccade_to`; the
  reflex holds it there afterwards;
- publishes ``eye/motor_commands`` (sensor_msgs/JointState, names MR…IO, positions = spindle goals in
  rad, the IMU sample's stamp) at the control rate, what the driver streams to the motors;
- publishes ``/diagnostics``: updates, gazes outside the workspace, speed-limited periods, the bias,
  rejected input by reason.

The reflex starts once calibrated and an eye orientation has come, when ``enabled`` (a runtime
parameter; switching it on again restarts it at the eye's orientation then). A gaze beyond the
workspace holds the last command (counted). Bad input (a non-finite rate, a stamp not after the
previous, a non-unit or non-finite quaternion, a frame other than ``head``; a world target that is
zero, non-finite, in another frame, or comes before the reflex runs) is logged, counted and dropped;
the node goes on.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # small dense algebra: BLAS threads only contend

import math

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import Imu, JointState

from eye_description.description import load_description
from eye_description.diagnostics import status
from eye_description.frames import HEAD_FRAME, MUSCLES
from eye_description.head import WORLD_FRAME
from eye_description.node_main import spin_node
from eye_description.parameters import declare
from eye_description.rate_monitor import OK, WARN

from .plant_models import PlantModels
from .targets import TargetError, checked_quaternion
from .vor import GazeStabilizer, VorConfig

IMU_QOS = QoSProfile(depth=400, reliability=ReliabilityPolicy.RELIABLE)


class GazeStabilizerNode(Node):
    """Streams the VOR's motor commands from the head gyro (module doc)."""

    def __init__(self):
        super().__init__("gaze_stabilizer")
        p = lambda *args, **kw: declare(self, *args, **kw)      # noqa: E731
        enabled = p("enabled", True, "Run the reflex (at run time; it restarts at the eye's orientation).")
        p("calibration_s", 0.5, "s of head gyro at rest for its bias; fixed at start.", (0.01, 60.0), read_only=True)
        period = p("control_period_s", 0.005, "s between commands; fixed at start.", (0.0005, 0.05), read_only=True)
        lead = p("lead_s", -1.0, "s, the first-order lead (-1: from the model); fixed at start.", (-1.0, 0.2),
                 read_only=True)
        lead2 = p("lead2_s2", -1.0, "s^2, the second-order lead (-1: from the model); fixed at start.",
                  (-1.0, 0.01), read_only=True)
        diagnostics_period = p("diagnostics_period", 1.0, "s between /diagnostics messages; fixed at start.",
                               (0.1, 60.0), read_only=True)
        config = VorConfig(control_period_s=period, lead_s=None if lead < 0.0 else lead,
                           lead2_s2=None if lead2 < 0.0 else lead2)
        self.stabilizer = GazeStabilizer(PlantModels(load_description(with_camera=False)), config)
        self.enabled = bool(enabled)
        self.rejected = {"imu_non_finite": 0, "imu_time_backwards": 0, "orientation_invalid": 0,
                         "start_outside_workspace": 0, "target_invalid": 0, "target_not_running": 0}
        self.saccades = 0
        self._calibration: list[np.ndarray] = []
        self._first_stamp_s: float | None = None
        self._last_stamp_s = -math.inf
        self._next_command_s = -math.inf
        self._last_command_s: float | None = None   # the head IMU stamp of the last update, s
        self._calibrated = False
        self._running = False
        self._eye: np.ndarray | None = None
        self.commands = self.create_publisher(JointState, "eye/motor_commands", 10)
        self.diagnostics_publisher = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(Imu, "head/imu", self._on_head_imu, IMU_QOS)
        self.create_subscription(QuaternionStamped, "eye/orientation", self._on_orientation, 10)
        self.create_subscription(Vector3Stamped, "eye/gaze_target_world", self._on_world_target, 10)
        self.add_on_set_parameters_callback(self._on_parameters)
        self.create_timer(diagnostics_period, self._publish_diagnostics)

    def _on_parameters(self, parameters) -> SetParametersResult:
        for parameter in parameters:
            if parameter.name == "enabled":
                self.enabled = bool(parameter.value)
                self._running = False                  # restarts at the eye's orientation then
        return SetParametersResult(successful=True)

    def _on_orientation(self, message: QuaternionStamped) -> None:
        q = message.quaternion
        try:
            if message.header.frame_id != HEAD_FRAME:
                raise TargetError(f"frame {message.header.frame_id!r}, not {HEAD_FRAME!r}")
            orientation = checked_quaternion([q.x, q.y, q.z, q.w])
        except TargetError as error:
            self.rejected["orientation_invalid"] += 1
            self.get_logger().warn(f"dropped eye/orientation: {error}", throttle_duration_sec=1.0)
            return
        self._eye = orientation.as_matrix()

    def _on_world_target(self, message: Vector3Stamped) -> None:
        direction = [message.vector.x, message.vector.y, message.vector.z]
        if not self._running:
            self.rejected["target_not_running"] += 1
            self.get_logger().warn("dropped eye/gaze_target_world: the reflex is not running yet",
                                   throttle_duration_sec=1.0)
            return
        if message.header.frame_id != WORLD_FRAME:
            self.rejected["target_invalid"] += 1
            self.get_logger().warn(f"dropped eye/gaze_target_world: frame {message.header.frame_id!r}, not "
                                   f"{WORLD_FRAME!r}", throttle_duration_sec=1.0)
            return
        try:
            amplitude = self.stabilizer.saccade_to(direction)
        except ValueError as error:
            self.rejected["target_invalid"] += 1
            self.get_logger().warn(f"dropped eye/gaze_target_world: {error}", throttle_duration_sec=1.0)
            return
        self.saccades += 1
        self.get_logger().info(f"saccade in the world: {math.degrees(amplitude):.1f} deg")

    def _on_head_imu(self, message: Imu) -> None:
        rate = np.array([message.angular_velocity.x, message.angular_velocity.y, message.angular_velocity.z])
        stamp = Time.from_msg(message.header.stamp).nanoseconds * 1e-9
        if not np.all(np.isfinite(rate)):
            self.rejected["imu_non_finite"] += 1
            self.get_logger().warn("dropped head/imu: non-finite rate", throttle_duration_sec=1.0)
            return
        if stamp <= self._last_stamp_s:
            self.rejected["imu_time_backwards"] += 1
            self.get_logger().warn(f"dropped head/imu: stamp {stamp:.6f} s not after {self._last_stamp_s:.6f} s",
                                   throttle_duration_sec=1.0)
            return
        self._last_stamp_s = stamp
        if not self._calibrated:
            self._first_stamp_s = stamp if self._first_stamp_s is None else self._first_stamp_s
            self._calibration.append(rate)
            if stamp - self._first_stamp_s >= self.get_parameter("calibration_s").value:
                self.stabilizer.calibrate(np.array(self._calibration))
                self._calibrated = True
            return
        if not self.enabled or self._eye is None:
            return
        if not self._running:
            equilibrium = self.stabilizer.plant.equilibrium(Rotation.from_matrix(self._eye), check_stability=False)
            if not equilibrium.feasible:
                self.rejected["start_outside_workspace"] += 1
                self.get_logger().error(f"cannot hold the gaze: {equilibrium.reason}", throttle_duration_sec=1.0)
                return
            self.stabilizer.start(self._eye, equilibrium.command)
            self._running = True
            self._next_command_s, self._last_command_s = stamp, None
        if stamp + 1e-9 < self._next_command_s:
            return
        # The head turned over the time since the last update, whichever samples it skipped.
        dt = None if self._last_command_s is None else stamp - self._last_command_s
        self._last_command_s = stamp
        self._next_command_s = stamp + self.stabilizer.config.control_period_s
        command = self.stabilizer.update(rate, dt)
        out = JointState(name=list(MUSCLES), position=command.tolist())
        out.header.stamp = message.header.stamp
        self.commands.publish(out)

    def _publish_diagnostics(self) -> None:
        counters = self.stabilizer.counters
        state = "running" if self._running else ("calibrating" if not self._calibrated else
                                                 "waiting for eye/orientation" if self._eye is None else
                                                 "disabled" if not self.enabled else "starting")
        level = OK if self._running and not counters.outside_workspace else WARN
        values = {"state": state, "updates": counters.updates, "saccades": self.saccades, "outside_workspace": counters.outside_workspace,
                  "speed_limited": counters.speed_limited,
                  "head_gyro_bias_rad_s": np.round(self.stabilizer.head_bias, 6).tolist(),
                  "lead_s": self.stabilizer.lead_s, "lead2_s2": self.stabilizer.lead2_s2,
                  **{f"rejected.{k}": v for k, v in self.rejected.items()}}
        message = f"{state}; {counters.updates} updates, {counters.outside_workspace} outside the workspace"
        array = DiagnosticArray(status=[status("eye_controller: gaze_stabilizer", "head_imu", level, message, values)])
        array.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_publisher.publish(array)


def main(args=None) -> int:
    """Run the stabiliser until Ctrl-C (SIGINT), SIGTERM or an external shutdown (:func:`spin_node`)."""
    return spin_node(GazeStabilizerNode, name="gaze_stabilizer", args=args)


if __name__ == "__main__":
    raise SystemExit(main())
