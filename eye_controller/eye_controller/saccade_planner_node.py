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
arrive. The state subscriptions are reliable in lockstep (a target must not wait for a lost sample);
in real time they take sensor-data QoS of depth 1 (only the newest 200 Hz sample counts).

Bad input (NaN, non-unit quaternion, wrong frame, zero direction, unknown joint names) is
logged (at most once per :data:`BAD_INPUT_LOG_PERIOD_S`), counted and dropped; the node keeps
running. The trajectory of every plan (:meth:`~eye_controller.planner.SaccadePlanner.trajectory`:
the transfer from the measured spindles, then the knots) is checked against the motors' position
and speed limits before it is published.
"""

from __future__ import annotations

import collections
import math

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import QoSProfile, qos_profile_sensor_data
from rclpy.time import Time
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from eye_controller.blas import limit_to_one_thread
from eye_controller.optimal_control import CostWeights
from eye_controller.planner import PlannerConfig, SaccadePlan, SaccadePlanner, UnsafeTrajectory
from eye_controller.plant_models import HeldEquilibrium, PlantModels
from eye_controller.qp import SOLVERS
from eye_controller.targets import (TargetError, TorsionRule, check_quaternion, checked_direction,
                                   checked_quaternion, direction_from_angles)
from eye_description import diagnostics
from eye_description.description import PULLEY_MODELS, load_description, with_pulleys
from eye_description.frames import HEAD_FRAME, MUSCLES
from eye_description.messages import joint_trajectory
from eye_description.node_main import spin_node
from eye_description.parameters import declare
from eye_description.rate_monitor import OK, WARN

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
#: Lockstep: eye states kept to plan from the one a target's stamp names (1 s of the plant's 200 Hz).
STATE_HISTORY = 200
#: Lockstep: the least delay from a target's stamp to its plan's start, s: four driver cycles, so the plan
#: reaches the driver before it starts (the experiment holds simulated time until the plan is out).
LOCKSTEP_START_DELAY_S = 0.02
#: Real time: the eye state at 200 Hz, of which only the newest sample counts (sensor-data QoS, depth 1).
REAL_TIME_STATE_QOS = QoSProfile(depth=1, reliability=qos_profile_sensor_data.reliability,
                                 durability=qos_profile_sensor_data.durability)
#: Shortest interval between two log lines about bad input, s (every message is still counted).
BAD_INPUT_LOG_PERIOD_S = 1.0


class SaccadePlannerNode(Node):
    """Plans a saccade for every target and publishes it to the driver (module doc)."""

    def __init__(self, **node_options):
        """``node_options`` go to rclpy's Node (a context, parameter overrides)."""
        super().__init__("saccade_planner", **node_options)
        self._declare_parameters()
        self._lockstep = bool(self._param("lockstep"))
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self._description = with_pulleys(load_description(), self._param("pulleys"))
        self._plant = PlantModels(self._description)
        self._planner = self._make_planner()
        self._orientation: tuple[float, float, float, float] | None = None   # checked (x, y, z, w)
        self._spindle_rad: np.ndarray | None = None
        #: Lockstep: (stamp ns, value) of the latest eye orientations and spindle angles, and the
        #: targets waiting for the state at their stamp.
        self._orientations: collections.deque = collections.deque(maxlen=STATE_HISTORY)
        self._spindle_history: collections.deque = collections.deque(maxlen=STATE_HISTORY)
        self._pending: collections.deque = collections.deque()
        self._last_target: HeldEquilibrium | None = None
        self.counts = {"accepted": 0, "refused": 0, "bad_input": 0}

        self._trajectory_pub = self.create_publisher(JointTrajectory, "eye/motor_trajectory", 10)
        self._status_pub = self.create_publisher(DiagnosticStatus, "eye/planner/status", 10)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(QuaternionStamped, "eye/target", self._on_target, 10)
        self.create_subscription(Vector3Stamped, "eye/target_gaze", self._on_target_gaze, 10)
        # Lockstep needs every state sample (reliable); in real time only the newest counts.
        state_qos = 10 if self._lockstep else REAL_TIME_STATE_QOS
        self.create_subscription(QuaternionStamped, "eye/orientation", self._on_orientation, state_qos)
        self.create_subscription(JointState, "eye/motor_states", self._on_motor_states, state_qos)
        self.create_timer(1.0, self._publish_diagnostics, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info("saccade_planner ready: targets on eye/target and eye/target_gaze")

    # -- parameters -------------------------------------------------------------------------------
    def _declare_parameters(self) -> None:
        defaults = PlannerConfig()
        weights = CostWeights()
        declare(self, "torsion_mode", "listing", "target torsion for eye/target_gaze: 'listing' or 'free'")
        declare(self, "primary_horizontal_rad", 0.0, "primary direction, Fick horizontal (+ left), rad", (-0.5, 0.5))
        declare(self, "primary_vertical_rad", 0.0, "primary direction, Fick vertical (+ up), rad", (-0.5, 0.5))
        declare(self, "velocity_plane_gain", -1.0, "velocity-plane gain g in [0, 1] (0.5 = half-angle rule); "
                "-1 = plain Listing's law", (-1.0, 1.0))
        for name, (field_name, description) in _WEIGHTS.items():
            declare(self, name, float(getattr(weights, field_name)), description, (0.0, 1e12))
        declare(self, "knot_period_s", defaults.knot_period_s, "command knot spacing, s", (0.001, 0.05))
        declare(self, "max_duration_s", defaults.max_duration_s, "longest saccade considered, s", (0.02, 5.0))
        declare(self, "tension_margin_n", defaults.tension_margin_n, "planned margin above the minimum tension, N",
                (0.0, 10.0))
        declare(self, "speed_fraction", defaults.speed_fraction, "planned command speed / XM430 no-load speed",
                (0.05, 1.0))
        declare(self, "solver", defaults.solver, f"QP solver: one of {', '.join(SOLVERS)}")
        declare(self, "start_delay_s", 0.0, "trajectory start = now + this (0: start on arrival), s; in lockstep "
                f"the target's stamp + this, at least {LOCKSTEP_START_DELAY_S} s", (0.0, 1.0))
        declare(self, "lockstep", False, "plan from the state at each target's stamp, and start the plan at a "
                "stamped time (the sim graph's lockstep); fixed at start", read_only=True)
        declare(self, "pulleys", "none", f"rectus cable routing of the plant model: one of {', '.join(PULLEY_MODELS)} "
                "(fixed at start; set it as the plant's)", read_only=True)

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
        self.get_logger().warning(f"dropped {topic}: {why} ({self.counts['bad_input']} bad messages so far)",
                                  throttle_duration_sec=BAD_INPUT_LOG_PERIOD_S)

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
            bad = ", ".join(f"{m} {positions[k]}" for k, m in enumerate(MUSCLES) if not math.isfinite(positions[k]))
            self._bad("eye/motor_states", f"position not finite for {bad} (the driver publishes NaN for a motor that "
                      f"did not answer); plans keep the last finite spindle angles")
            return
        self._spindle_rad = positions
        if self._lockstep:
            self._spindle_history.append((Time.from_msg(msg.header.stamp).nanoseconds, positions))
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
            self._plan(make_plan, self._orientation, self._spindle_rad, None)
            return
        self._pending.append((stamp_ns, make_plan))
        self._serve_pending()

    def _serve_pending(self) -> None:
        """Plan the waiting targets whose stamp the eye state has reached."""
        while self._pending and self._orientations and self._spindle_history \
                and self._orientations[-1][0] >= self._pending[0][0] \
                and self._spindle_history[-1][0] >= self._pending[0][0]:
            stamp_ns, make_plan = self._pending.popleft()
            at = lambda history: next((value for t, value in reversed(history) if t <= stamp_ns), None)
            self._plan(make_plan, at(self._orientations), at(self._spindle_history), stamp_ns)

    def _plan(self, make_plan, start: tuple | None, spindle_rad: np.ndarray | None, stamp_ns: int | None) -> None:
        """Plan from the orientation quaternion ``start`` (x, y, z, w) and the spindles at ``spindle_rad``
        (rad, or None if unknown); ``stamp_ns``: lockstep target time."""
        if start is None:
            self.counts["refused"] += 1
            detail = "no eye orientation received yet on eye/orientation"
            self.get_logger().warning(f"target refused: {detail}")
            self._publish_status(None, detail, reason="invalid_start")
            return
        plan: SaccadePlan = make_plan(*self._planner.resting_start(Rotation.from_quat(start), self._last_target))
        if not plan.accepted:
            self.counts["refused"] += 1
            self.get_logger().warning(f"target refused ({plan.reason}): {plan.detail}")
            self._publish_status(plan)
            return
        try:
            times, commands = self._planner.trajectory(plan, spindle_rad)
        except UnsafeTrajectory as error:
            self.counts["refused"] += 1
            self.get_logger().error(str(error))
            self._publish_status(None, str(error), reason="unsafe_command")
            return
        self._trajectory_pub.publish(joint_trajectory(MUSCLES, times, commands, self._plan_start(stamp_ns)))
        self._last_target = self._plant.equilibrium(plan.target)
        self.counts["accepted"] += 1
        self._publish_status(plan)

    def _plan_start(self, stamp_ns: int | None):
        """The trajectory's start stamp: lockstep, the target's time plus the start delay; else now plus
        ``start_delay_s``, or None (start on arrival) without one."""
        delay = float(self._param("start_delay_s"))
        if stamp_ns is not None:
            return (Time(nanoseconds=stamp_ns, clock_type=ClockType.ROS_TIME)
                    + Duration(seconds=max(delay, LOCKSTEP_START_DELAY_S))).to_msg()
        if delay > 0.0:
            return (self.get_clock().now() + Duration(seconds=delay)).to_msg()
        return None

    def _publish_status(self, plan: SaccadePlan | None, detail: str = "", reason: str = "invalid_target") -> None:
        if plan is not None and plan.accepted:
            values = {"accepted": "true", "reason": "", "detail": "",
                      "predicted_duration_ms": f"{1e3 * plan.duration_s:.1f}",
                      "plan_time_ms": f"{1e3 * plan.plan_time_s:.2f}",
                      "predicted_min_tension_n": f"{float(np.min(plan.predicted_tensions_n[1:])):.3f}"}
            values.update({f"cost_{k}": f"{v:.6g}" for k, v in plan.costs.items()})
            status = diagnostics.status("saccade_planner", "eye", OK, "accepted", values)
        else:
            reason = plan.reason if plan is not None else reason
            values = {"accepted": "false", "reason": reason, "detail": plan.detail if plan is not None else detail,
                      "predicted_duration_ms": "nan",
                      "plan_time_ms": f"{1e3 * plan.plan_time_s:.2f}" if plan is not None else "0"}
            status = diagnostics.status("saccade_planner", "eye", WARN, f"refused: {reason}", values)
        self._status_pub.publish(status)

    def _publish_diagnostics(self) -> None:
        ready = self._orientation is not None
        status = diagnostics.status("saccade_planner: counts", "eye", OK if ready else WARN,
                                    "ready" if ready else "waiting for the eye state on eye/orientation", self.counts)
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics_pub.publish(array)


def main(args=None) -> int:
    """Run the planner until Ctrl-C (SIGINT), SIGTERM or an external shutdown (:func:`spin_node`)."""
    limit_to_one_thread()
    return spin_node(SaccadePlannerNode, name="saccade_planner", args=args)


if __name__ == "__main__":
    raise SystemExit(main())
