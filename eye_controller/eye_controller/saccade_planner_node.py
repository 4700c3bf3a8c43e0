"""``saccade_planner``: the optimal-control saccade planner as a ROS 2 node (thin shell over :mod:`.planner`).

Topics (relative names; SI units, angles in rad, frame ``head``)
-----------------------------------------------------------------
- subscribes ``eye/target`` (geometry_msgs/QuaternionStamped): a full target orientation, the
  eye frame in ``head`` (:mod:`eye_description.frames`);
- subscribes ``eye/target_gaze`` (geometry_msgs/Vector3Stamped): a **gaze direction** in the
  ``head`` frame (x forward, y left, z up; any non-zero length). Its torsion follows the
  ``torsion_mode`` parameter: Listing's law from the primary direction, or ``free``;
  the plan's model has the rectus cable routing of the ``pulleys`` parameter (none, fixed, active;
  set it as the plant's);
- subscribes ``eye/orientation`` (geometry_msgs/QuaternionStamped): the current eye orientation,
  from the plant simulator or, remapped, from the vision estimate (``eye/vision/orientation``);
- subscribes ``eye/motor_states`` (sensor_msgs/JointState, optional): the spindle angles. When
  known and different from the plan's first command, the trajectory starts with a straight,
  speed-limited transfer from them, so no command ever jumps;
- publishes ``eye/motor_trajectory`` (trajectory_msgs/JointTrajectory): the plan's knots, joint
  names MR…IO, positions = spindle goal angles (rad), **linear between points** (no velocities
  given, which the driver interpolates linearly), ``header.stamp`` zero (start on arrival) or now
  plus ``start_delay_s``;
- publishes ``eye/planner/status`` (diagnostic_msgs/DiagnosticStatus) for every target: level
  OK (accepted) or WARN (refused); ``message`` "accepted" or "refused: <reason>"; values
  ``accepted``, ``reason``, ``detail``, ``predicted_duration_ms``, ``plan_time_ms`` and the
  costs; refusals are also logged;
- publishes ``/diagnostics`` (DiagnosticArray) once a wall second with the counts of accepted,
  refused and bad messages.

**Lockstep** (``lockstep: true``, the sim profile): a target's ``header.stamp`` is the simulated
time it is meant for. The planner plans from the eye orientation and motor states stamped at that
time (it keeps the last :data:`STATE_HISTORY` of each, and a target waits until they have come),
and the plan starts at that time plus ``start_delay_s`` (at least :data:`LOCKSTEP_START_DELAY_S`,
so that the driver has it before its start). Plans are then the same whenever the messages
arrive. The state subscriptions are reliable in lockstep (a target must not wait for a lost sample).

Bad input (NaN, non-unit quaternion, wrong frame, zero direction, unknown joint names) is
logged, counted and dropped; the node keeps running. Every trajectory is checked against the
motors' position and speed limits before it is published.
"""

from __future__ import annotations

import collections
import math

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.time import Time
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from eye_controller.blas import limit_to_one_thread
from eye_controller.optimal_control import CostWeights
from eye_controller.planner import PlannerConfig, SaccadePlan, SaccadePlanner
from eye_controller.plant_models import HeldEquilibrium, PlantModels
from eye_controller.qp import SOLVERS
from eye_controller.targets import (TargetError, TorsionRule, check_quaternion, checked_direction,
                                   checked_quaternion, direction_from_angles)
from eye_description.description import PULLEY_MODELS, load_description, with_pulleys
from eye_description.frames import HEAD_FRAME, MUSCLES
from eye_description.node_main import spin_node

#: Weights exposed as parameters: name → (CostWeights field, description).
_WEIGHTS = {
    "weight_accuracy": ("accuracy", "λx, paper 001 eq 35: final-orientation error weight, 1/rad²"),
    "weight_duration": ("duration", "λp, paper 001 eq 36: duration cost weight"),
    "discount_rate": ("discount", "β, paper 001 eq 36: temporal discount rate, 1/s"),
    "weight_energy": ("energy", "λe, paper 001 eqs 37-38: motor-motion weight, 1/rad²"),
    "weight_equilibrium": ("equilibrium", "λeq, paper 001 eq 39: post-saccadic drift weight, 1/rad²"),
    "weight_last_command": ("last_command", "λuacc, paper 001 eq 40: final command vs exact equilibrium, 1/rad²"),
    "weight_path": ("path", "λpath (not in the paper): distance from the single-axis path to the target, 1/rad²"),
}
#: Distance below which the eye is taken to rest at the previous plan's target, rad.
_SAME_ORIENTATION_RAD = np.deg2rad(0.5)
#: Lockstep: eye states kept to plan from the one a target's stamp names (1 s of the plant's 200 Hz).
STATE_HISTORY = 200
#: Lockstep: the least delay from a target's stamp to its plan's start, s: four driver cycles, so the plan
#: reaches the driver before it starts (the experiment holds simulated time until the plan is out).
LOCKSTEP_START_DELAY_S = 0.02


def _range(low: float, high: float) -> list[FloatingPointRange]:
    return [FloatingPointRange(from_value=low, to_value=high, step=0.0)]


def _stamp_s(stamp) -> float:
    return stamp.sec + 1e-9 * stamp.nanosec


class SaccadePlannerNode(Node):
    """Plans a saccade for every target and publishes it to the driver (module doc)."""

    def __init__(self):
        super().__init__("saccade_planner")
        defaults = PlannerConfig()
        weights = CostWeights()
        self._declare("torsion_mode", "listing", "target torsion for eye/target_gaze: 'listing' or 'free'")
        self._declare("primary_horizontal_rad", 0.0, "primary direction, Fick horizontal (+ left), rad",
                      _range(-0.5, 0.5))
        self._declare("primary_vertical_rad", 0.0, "primary direction, Fick vertical (+ up), rad", _range(-0.5, 0.5))
        self._declare("velocity_plane_gain", -1.0, "velocity-plane gain g in [0, 1] (0.5 = half-angle rule); "
                      "-1 = plain Listing's law", _range(-1.0, 1.0))
        for name, (field_name, description) in _WEIGHTS.items():
            self._declare(name, float(getattr(weights, field_name)), description, _range(0.0, 1e12))
        self._declare("knot_period_s", defaults.knot_period_s, "command knot spacing, s", _range(0.001, 0.05))
        self._declare("max_duration_s", defaults.max_duration_s, "longest saccade considered, s", _range(0.02, 5.0))
        self._declare("tension_margin_n", defaults.tension_margin_n, "planned margin above the minimum tension, N",
                      _range(0.0, 10.0))
        self._declare("speed_fraction", defaults.speed_fraction, "planned command speed / XM430 no-load speed",
                      _range(0.05, 1.0))
        self._declare("solver", defaults.solver, f"QP solver: one of {', '.join(SOLVERS)}")
        self._declare("start_delay_s", 0.0, "trajectory start = now + this (0: start on arrival), s; in lockstep "
                      f"the target's stamp + this, at least {LOCKSTEP_START_DELAY_S} s", _range(0.0, 1.0))
        self.declare_parameter("lockstep", False, ParameterDescriptor(
            description="plan from the state at each target's stamp, and start the plan at a stamped time (the "
                        "sim graph's lockstep); fixed at start", read_only=True))
        self._lockstep = bool(self._param("lockstep"))
        self.declare_parameter("pulleys", "none", ParameterDescriptor(
            description=f"rectus cable routing of the plant model: one of {', '.join(PULLEY_MODELS)} (fixed at start; "
                        "set it as the plant's)", read_only=True))
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self._description = with_pulleys(load_description(), self._param("pulleys"))
        self._plant = PlantModels(self._description)
        self._planner = self._make_planner()
        self._orientation: tuple[float, float, float, float] | None = None   # checked (x, y, z, w)
        self._motor_positions: np.ndarray | None = None
        #: Lockstep: (stamp ns, value) of the latest eye orientations and motor positions, and the
        #: targets waiting for the state at their stamp.
        self._orientations: collections.deque = collections.deque(maxlen=STATE_HISTORY)
        self._motor_history: collections.deque = collections.deque(maxlen=STATE_HISTORY)
        self._pending: collections.deque = collections.deque()
        self._last_target: HeldEquilibrium | None = None
        self.counts = {"accepted": 0, "refused": 0, "bad_input": 0}

        self._trajectory_pub = self.create_publisher(JointTrajectory, "eye/motor_trajectory", 10)
        self._status_pub = self.create_publisher(DiagnosticStatus, "eye/planner/status", 10)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(QuaternionStamped, "eye/target", self._on_target, 10)
        self.create_subscription(Vector3Stamped, "eye/target_gaze", self._on_target_gaze, 10)
        self.create_subscription(QuaternionStamped, "eye/orientation", self._on_orientation, 10)
        self.create_subscription(JointState, "eye/motor_states", self._on_motor_states, 10)
        self.create_timer(1.0, self._publish_diagnostics, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info("saccade_planner ready: targets on eye/target and eye/target_gaze")

    # -- parameters -------------------------------------------------------------------------------
    def _declare(self, name, default, description, ranges=None):
        descriptor = ParameterDescriptor(description=description)
        if ranges:
            descriptor.floating_point_range = ranges
        self.declare_parameter(name, default, descriptor)

    def _param(self, name):
        return self.get_parameter(name).value

    def _config_from(self, values: dict) -> PlannerConfig:
        gain = values["velocity_plane_gain"]
        rule = TorsionRule(mode=values["torsion_mode"],
                           primary_direction=direction_from_angles(values["primary_horizontal_rad"],
                                                                   values["primary_vertical_rad"]),
                           velocity_plane_gain=None if gain < 0 else gain)
        weights = CostWeights(**{field_name: values[name] for name, (field_name, _) in _WEIGHTS.items()})
        return PlannerConfig(weights=weights, knot_period_s=values["knot_period_s"],
                             max_duration_s=values["max_duration_s"], tension_margin_n=values["tension_margin_n"],
                             speed_fraction=values["speed_fraction"], solver=values["solver"], torsion=rule)

    def _current_values(self) -> dict:
        names = ["torsion_mode", "primary_horizontal_rad", "primary_vertical_rad", "velocity_plane_gain",
                 "knot_period_s", "max_duration_s", "tension_margin_n", "speed_fraction", "solver", *_WEIGHTS]
        return {name: self._param(name) for name in names}

    def _make_planner(self) -> SaccadePlanner:
        return SaccadePlanner(self._plant, self._config_from(self._current_values()))

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        values = self._current_values()
        values.update({p.name: p.value for p in parameters if p.name in values})
        try:
            config = self._config_from(values)
        except (ValueError, TypeError) as error:
            return SetParametersResult(successful=False, reason=str(error))
        self._planner = SaccadePlanner(self._plant, config)
        return SetParametersResult(successful=True)

    # -- inputs -----------------------------------------------------------------------------------
    def _bad(self, topic: str, why: str) -> None:
        self.counts["bad_input"] += 1
        self.get_logger().warning(f"dropped {topic}: {why} ({self.counts['bad_input']} bad messages so far)")

    def _on_orientation(self, msg: QuaternionStamped) -> None:
        q = msg.quaternion
        quaternion = (q.x, q.y, q.z, q.w)
        try:
            self._check_frame(msg.header.frame_id)
            check_quaternion(quaternion)
        except TargetError as error:
            self._bad("eye/orientation", str(error))
            return
        # Kept as the checked quaternion; made a Rotation only when a plan starts from it (200 Hz of
        # Rotations would cost more than the planner's other work between targets).
        self._orientation = quaternion
        if self._lockstep:
            self._orientations.append((Time.from_msg(msg.header.stamp).nanoseconds, quaternion))
            self._serve_pending()

    def _on_motor_states(self, msg: JointState) -> None:
        names = list(msg.name)
        if sorted(names) != sorted(MUSCLES) or len(msg.position) != len(names):
            self._bad("eye/motor_states", f"need positions for joints {MUSCLES}, got names {names}")
            return
        positions = np.array([msg.position[names.index(m)] for m in MUSCLES], dtype=float)
        if not np.all(np.isfinite(positions)):
            self._bad("eye/motor_states", "non-finite position")
            return
        self._motor_positions = positions
        if self._lockstep:
            self._motor_history.append((Time.from_msg(msg.header.stamp).nanoseconds, positions))
            self._serve_pending()

    @staticmethod
    def _check_frame(frame_id: str) -> None:
        if frame_id not in (HEAD_FRAME, ""):
            raise TargetError(f"frame_id must be '{HEAD_FRAME}', got '{frame_id}'")

    def _on_target(self, msg: QuaternionStamped) -> None:
        try:
            self._check_frame(msg.header.frame_id)
            q = msg.quaternion
            target = checked_quaternion([q.x, q.y, q.z, q.w])
        except TargetError as error:
            self._bad("eye/target", str(error))
            self._publish_status(None, str(error))
            return
        self._submit(lambda start, start_eq: self._planner.plan(target, start, start_eq), msg.header.stamp)

    def _on_target_gaze(self, msg: Vector3Stamped) -> None:
        try:
            self._check_frame(msg.header.frame_id)
            v = msg.vector
            direction = checked_direction([v.x, v.y, v.z], self._planner.config.torsion.primary_direction)
        except TargetError as error:
            self._bad("eye/target_gaze", str(error))
            self._publish_status(None, str(error))
            return
        self._submit(lambda start, start_eq: self._planner.plan_gaze(direction, start, start_eq), msg.header.stamp)

    # -- planning and output --------------------------------------------------------------------
    def _submit(self, make_plan, stamp) -> None:
        """Plan now from the latest state, or, in lockstep, from the state at the target's stamp."""
        stamp_ns = Time.from_msg(stamp).nanoseconds
        if not (self._lockstep and stamp_ns):
            self._plan(make_plan, self._orientation, self._motor_positions, None)
            return
        self._pending.append((stamp_ns, make_plan))
        self._serve_pending()

    def _serve_pending(self) -> None:
        """Plan the waiting targets whose stamp the eye state has reached."""
        while self._pending and self._orientations and self._motor_history \
                and self._orientations[-1][0] >= self._pending[0][0] and self._motor_history[-1][0] >= self._pending[0][0]:
            stamp_ns, make_plan = self._pending.popleft()
            at = lambda history: next((value for t, value in reversed(history) if t <= stamp_ns), None)
            self._plan(make_plan, at(self._orientations), at(self._motor_history), stamp_ns)

    def _plan(self, make_plan, start: tuple | None, motor_positions: np.ndarray | None,
              stamp_ns: int | None) -> None:
        """Plan from the orientation quaternion ``start`` (x, y, z, w; and the spindles at ``motor_positions``);
        ``stamp_ns``: lockstep target time."""
        if start is None:
            self.counts["refused"] += 1
            detail = "no eye orientation received yet on eye/orientation"
            self.get_logger().warning(f"target refused: {detail}")
            self._publish_status(None, detail, reason="invalid_start")
            return
        start = Rotation.from_quat(start)
        start_eq = None
        if self._last_target is not None and (self._last_target.rotation.inv() * start).magnitude() < _SAME_ORIENTATION_RAD:
            start_eq = self._last_target
            start = start_eq.rotation
        plan: SaccadePlan = make_plan(start, start_eq)
        if plan.accepted:
            message = self._trajectory(plan, motor_positions, stamp_ns)
            if message is None:
                return
            self._trajectory_pub.publish(message)
            self._last_target = self._plant.equilibrium(plan.target)
            self.counts["accepted"] += 1
        else:
            self.counts["refused"] += 1
            self.get_logger().warning(f"target refused ({plan.reason}): {plan.detail}")
        self._publish_status(plan)

    def _trajectory(self, plan: SaccadePlan, motor_positions: np.ndarray | None,
                    stamp_ns: int | None) -> JointTrajectory | None:
        times, commands = plan.knot_times_s, plan.knot_commands_rad
        limits = self._planner.limits
        if motor_positions is not None:
            jump = np.abs(commands[0] - motor_positions)
            transfer = float(np.max(jump / limits.speed_max_rad_s))
            if transfer > 1e-3:
                period = self._planner.config.knot_period_s
                transfer = period * math.ceil(transfer / period)
                times = np.concatenate([[0.0], times + transfer])
                commands = np.vstack([motor_positions, commands])
        hardware = self._planner.hardware_limits
        violation = hardware.command_violation(times, commands)
        if violation > 0.0 or not np.all(np.isfinite(commands)):
            self.counts["refused"] += 1
            detail = f"trajectory would exceed the motor limits by {violation:.3g}; not sent"
            self.get_logger().error(detail)
            self._publish_status(None, detail, reason="unsafe_command")
            return None
        message = JointTrajectory()
        message.header.frame_id = HEAD_FRAME
        delay = float(self._param("start_delay_s"))
        if stamp_ns is not None:
            message.header.stamp = (Time(nanoseconds=stamp_ns, clock_type=ClockType.ROS_TIME)
                                    + Duration(seconds=max(delay, LOCKSTEP_START_DELAY_S))).to_msg()
        elif delay > 0.0:
            message.header.stamp = (self.get_clock().now() + Duration(seconds=delay)).to_msg()
        message.joint_names = list(MUSCLES)
        for t, q in zip(times, commands):
            point = JointTrajectoryPoint()
            point.positions = [float(v) for v in q]
            seconds = int(math.floor(t))
            point.time_from_start.sec = seconds
            point.time_from_start.nanosec = int(round((t - seconds) * 1e9))
            message.points.append(point)
        return message

    def _publish_status(self, plan: SaccadePlan | None, detail: str = "", reason: str = "invalid_target") -> None:
        status = DiagnosticStatus()
        status.name = "saccade_planner"
        status.hardware_id = "eye"
        if plan is not None and plan.accepted:
            status.level = DiagnosticStatus.OK
            status.message = "accepted"
            values = {"accepted": "true", "reason": "", "detail": "",
                      "predicted_duration_ms": f"{1e3 * plan.duration_s:.1f}",
                      "plan_time_ms": f"{1e3 * plan.plan_time_s:.2f}",
                      "predicted_min_tension_n": f"{float(np.min(plan.predicted_tensions_n[1:])):.3f}"}
            values.update({f"cost_{k}": f"{v:.6g}" for k, v in plan.costs.items()})
        else:
            reason = plan.reason if plan is not None else reason
            status.level = DiagnosticStatus.WARN
            status.message = f"refused: {reason}"
            values = {"accepted": "false", "reason": reason, "detail": plan.detail if plan is not None else detail,
                      "predicted_duration_ms": "nan",
                      "plan_time_ms": f"{1e3 * plan.plan_time_s:.2f}" if plan is not None else "0"}
        status.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        self._status_pub.publish(status)

    def _publish_diagnostics(self) -> None:
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        ready = self._orientation is not None
        status = DiagnosticStatus(name="saccade_planner: counts", hardware_id="eye",
                                  level=DiagnosticStatus.OK if ready else DiagnosticStatus.WARN,
                                  message="ready" if ready else "waiting for the eye state on eye/orientation")
        status.values = [KeyValue(key=k, value=str(v)) for k, v in self.counts.items()]
        array.status = [status]
        self._diagnostics_pub.publish(array)


def main(args=None) -> int:
    """Run the planner until Ctrl-C (SIGINT), SIGTERM or an external shutdown (:func:`spin_node`)."""
    limit_to_one_thread()
    return spin_node(SaccadePlannerNode, name="saccade_planner", args=args)


if __name__ == "__main__":
    raise SystemExit(main())
