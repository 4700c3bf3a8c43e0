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
  plus ``start_delay_s``; a plan is sent only while a driver's reader is matched to that topic, else
  refused as ``no_driver`` (a plan no motor hears is not an accepted saccade: a driver on another
  machine matches seconds after discovery, and the volatile topic drops what came before);
- publishes ``eye/planner/status`` (diagnostic_msgs/DiagnosticStatus) for every target: level
  OK (accepted) or WARN (refused); ``message`` "accepted" or "refused: <reason>"; values
  ``accepted``, ``reason``, ``detail``, ``predicted_duration_ms``, ``plan_time_ms`` and the
  costs; refusals are also logged;
- publishes ``/diagnostics`` (DiagnosticArray) once a wall second with the counts of accepted,
  refused and bad messages, and of the closed loop's landings, corrective saccades and adaptation
  updates; its message is "ready" once the node has the eye state and a matched driver, else what it
  waits for.

**The model** (``calibration_file``): the planner plans with the nominal description, or with a
believed calibration overlay applied (``eye-calibrate`` writes one), loaded and checked by
:func:`eye_plant_sim.robot.load_robot_description`. A bad file stops the node at start, naming its
field. Set at run time (a new calibration, without restarting the graph), it is taken only between
trials; a bad file is refused with the field named and the planner keeps its model. The miss prior and
the adaptation then start afresh, since both were learnt against the old model
(:meth:`TrialLoop.new_model`); the trials go on counting. ``uncertainty_z`` and ``equilibrium_margin_n``
are the margins where that model is uncertain (:mod:`eye_controller.robustness`: ``eye-plan batch
--uncertainty-z``, ``--margin-n``).

**The closed loop** (issue 11, :mod:`eye_controller.trial_loop`). ``settle_s`` after a plan's last
command (on message stamps: the plan's start stamp plus its knots), the node takes the first sample
of ``landing_topic`` stamped then or later (``eye/orientation``, the plant's, in sim;
``eye/vision/orientation`` or ``eye/fused/orientation`` on the robot) as where the eye landed. If
it misses the target by more than ``correction_threshold_rad`` (``correction_enabled``), one
corrective saccade to the corrected aim, from the aim the motors hold; with ``adaptation_enabled``
every trial's primary saccade aims where the adaptation learnt from the earlier landings. A new
target gives up a trial still waiting for its landing. Each landing gets its own status (below).

Status values (``eye/planner/status``): every plan has ``saccade`` (``primary`` or ``corrective``),
``trial`` (the count of primary targets), ``aim_correction_deg`` (the angle from the target to the
aim planned to: the adaptation's on a primary, the correction's on a corrective saccade),
``adaptation_kept_fraction`` (on a corrective saccade: the fraction of its step the model holds),
``landing_check_s`` (the stamp at which the landing is taken, s;
"nan" when no landing is awaited) and ``model``. A **landing** status (``saccade`` ``landing``,
level OK, WARN for a fault, an eye that still moved or motors another node has commanded since) has ``trial``, ``after`` (the saccade it
follows), ``miss_deg``, ``primary_miss_deg``, ``settled``, ``decision`` (one of
:data:`eye_controller.trial_loop.DECISIONS`), ``correction_enabled``, ``adaptation_enabled``,
``adaptation_updated``, ``adaptation_updates``, ``adaptation_max_correction_deg``,
``miss_prior_landings_learnt``, ``stamp_s`` and
``landing_topic``.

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
from dataclasses import replace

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
from eye_controller.closed_loop import CORRECTION_THRESHOLD_RAD, PLAUSIBLE_MISS_RAD, MissPrior
from eye_controller.execution import SETTLE_S
from eye_controller.optimal_control import CostWeights
from eye_controller.planner import PlannerConfig, SaccadePlan, SaccadePlanner, UnsafeTrajectory
from eye_controller.plant_models import EQUILIBRIUM_MARGIN_N, HeldEquilibrium, PlantModels
from eye_controller.qp import SOLVERS
from eye_controller.targets import (TargetError, TorsionRule, check_quaternion, checked_direction,
                                   checked_quaternion, direction_from_angles)
from eye_controller.trial_loop import HELD_TOLERANCE_RAD, SETTLED_WINDOW_S, Aim, LoopSettings, TrialLoop, still
from eye_description import diagnostics
from eye_description.description import PULLEY_MODELS, with_pulleys
from eye_description.frames import HEAD_FRAME, MUSCLES
from eye_description.messages import joint_trajectory
from eye_description.node_main import spin_node
from eye_description.parameters import declare
from eye_description.rate_monitor import OK, WARN
from eye_plant_sim.robot import load_robot_description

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
#: The closed loop's switches and threshold, parameter name → LoopSettings field.
_LOOP_PARAMETERS = {"correction_enabled": "correct", "adaptation_enabled": "adapt",
                    "correction_threshold_rad": "threshold_rad", "settle_s": "settle_s"}


class SaccadePlannerNode(Node):
    """Plans a saccade for every target and publishes it to the driver (module doc)."""

    def __init__(self, **node_options):
        """``node_options`` go to rclpy's Node (a context, parameter overrides)."""
        super().__init__("saccade_planner", **node_options)
        self._declare_parameters()
        self._lockstep = bool(self._param("lockstep"))
        self.add_on_set_parameters_callback(self._on_set_parameters)

        calibration = self._param("calibration_file")
        self._model_name = calibration or "nominal"
        self._plant = self._models(calibration)
        self._planner = self._make_planner()
        self._loop = TrialLoop(lambda aim: self._plant.equilibrium(aim).feasible, MissPrior.from_models(self._plant),
                               LoopSettings(**{field: self._param(name) for name, field in _LOOP_PARAMETERS.items()}))
        self._landing_topic = self._param("landing_topic")
        #: (stamp ns, checked quaternion) of the landing topic's latest samples.
        self._landings: collections.deque = collections.deque(maxlen=STATE_HISTORY)
        #: The stamp (ns) at which the awaited saccade's landing is taken, or None, and the last command it holds.
        self._landing_due_ns: int | None = None
        self._held_command: np.ndarray | None = None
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
        if self._landing_topic != "eye/orientation":
            self.create_subscription(QuaternionStamped, self._landing_topic, self._on_landing_sample,
                                     10 if self._lockstep else REAL_TIME_STATE_QOS)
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
        declare(self, "calibration_file", "", "the believed calibration overlay the planner plans with (e.g. from "
                "eye-calibrate); empty: the nominal description. Refused, naming the field, if it is malformed or "
                "its cables cannot be taut at primary position (at start the node stops). Set at run time only "
                "between trials: the miss prior and the adaptation start afresh")
        declare(self, "uncertainty_z", 0.0, "refuse resting equilibria that a robot this many standard deviations of "
                "the model's stated uncertainty away could not hold taut and stiff (eye_controller.robustness; "
                "0: off); fixed at start", (0.0, 5.0), read_only=True)
        declare(self, "equilibrium_margin_n", EQUILIBRIUM_MARGIN_N, "tension floor of the planned equilibria above "
                "the minimum tension, N; fixed at start", (0.0, 5.0), read_only=True)
        declare(self, "landing_topic", "eye/orientation", "where the eye landed after a saccade "
                "(QuaternionStamped, frame head): eye/orientation (the plant's) in sim, eye/vision/orientation or "
                "eye/fused/orientation on the robot; fixed at start", read_only=True)
        declare(self, "correction_enabled", True, "plan one corrective saccade when a saccade lands more than "
                "correction_threshold_rad off its target")
        declare(self, "adaptation_enabled", True, "aim each primary saccade where the adaptation learnt from earlier "
                "landings, and learn from each trial's last landing (eye_controller.closed_loop)")
        declare(self, "correction_threshold_rad", CORRECTION_THRESHOLD_RAD, "miss beyond which a corrective saccade "
                "follows, rad", (0.0, PLAUSIBLE_MISS_RAD))
        declare(self, "settle_s", SETTLE_S, "time after a plan's last command at which its landing is taken, s",
                (0.05, 5.0))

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

    def _models(self, calibration: str) -> PlantModels:
        """The planner's models of the description with ``calibration`` applied (empty: the nominal one)."""
        description = with_pulleys(load_robot_description(calibration or None), self._param("pulleys"))
        return PlantModels(description, equilibrium_margin_n=self._param("equilibrium_margin_n"),
                           uncertainty_z=self._param("uncertainty_z"))

    def _new_model(self, calibration: str) -> str | None:
        """Plan with ``calibration`` from the next trial on (module doc, "The model"); why not, or None."""
        if self._loop.awaiting is not None or self._pending:
            return "calibration_file: a trial is in flight; set it between trials"
        try:
            plant = self._models(calibration)
        except (ValueError, OSError) as error:    # DescriptionError names the field
            return f"calibration_file: {error}"
        self._plant, self._model_name, self._last_target = plant, calibration or "nominal", None
        self._loop.new_model(MissPrior.from_models(plant))
        self.get_logger().info(f"planning with {self._model_name} from the next trial on")
        return None

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        values = self._current_values()
        values.update({p.name: p.value for p in parameters if p.name in values})
        loop = {_LOOP_PARAMETERS[p.name]: p.value for p in parameters if p.name in _LOOP_PARAMETERS}
        try:
            config = self._config_from(values)
            replace(self._loop.settings, **loop)    # checked before anything changes
        except (ValueError, TypeError) as error:
            return SetParametersResult(successful=False, reason=str(error))
        calibration = next((p.value for p in parameters if p.name == "calibration_file"), None)
        if calibration is not None and (refused := self._new_model(calibration)) is not None:
            return SetParametersResult(successful=False, reason=refused)
        if loop:
            self._loop.configure(**loop)
        self._planner = SaccadePlanner(self._plant, config)
        return SetParametersResult(successful=True)

    # -- inputs -----------------------------------------------------------------------------------
    def _bad(self, topic: str, why: str) -> None:
        self.counts["bad_input"] += 1
        self.get_logger().warning(f"dropped {topic}: {why} ({self.counts['bad_input']} bad messages so far)",
                                  throttle_duration_sec=BAD_INPUT_LOG_PERIOD_S)

    def _on_orientation(self, msg: QuaternionStamped) -> None:
        quaternion = self._checked_orientation("eye/orientation", msg)
        if quaternion is None:
            return
        # Kept as the checked quaternion; made a Rotation only when a plan starts from it (200 Hz of
        # Rotations would cost more than the planner's other work between targets).
        self._orientation = quaternion
        stamp_ns = Time.from_msg(msg.header.stamp).nanoseconds
        if self._lockstep:
            self._orientations.append((stamp_ns, quaternion))
        if self._landing_topic == "eye/orientation":
            self._landing_sample(stamp_ns, quaternion)
        elif self._lockstep:
            self._serve_pending()

    def _on_landing_sample(self, msg: QuaternionStamped) -> None:
        quaternion = self._checked_orientation(self._landing_topic, msg)
        if quaternion is not None:
            self._landing_sample(Time.from_msg(msg.header.stamp).nanoseconds, quaternion)

    def _checked_orientation(self, topic: str, msg: QuaternionStamped) -> tuple | None:
        """The message's quaternion (x, y, z, w) if it is a unit quaternion in the head frame, else None (counted)."""
        q = msg.quaternion
        quaternion = (q.x, q.y, q.z, q.w)
        try:
            self._check_frame(msg.header.frame_id)
            check_quaternion(quaternion)
        except TargetError as error:
            self._bad(topic, str(error))
            return None
        return quaternion

    def _landing_sample(self, stamp_ns: int, quaternion: tuple) -> None:
        """A sample of where the eye is on the landing topic: lockstep, served by stamp; real time, the awaited
        landing as soon as a sample reaches its stamp."""
        self._landings.append((stamp_ns, quaternion))
        if self._lockstep:
            self._serve_pending()
        elif self._landing_due_ns is not None and stamp_ns >= self._landing_due_ns:
            self._take_landing(stamp_ns, quaternion, self._spindle_rad)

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
        self._submit(lambda start: target, msg.header.stamp)

    def _on_target_gaze(self, msg: Vector3Stamped) -> None:
        try:
            self._check_frame(msg.header.frame_id)
            v = msg.vector
            direction = checked_direction([v.x, v.y, v.z], self._planner.config.torsion.primary_direction)
        except TargetError as error:
            self._bad("eye/target_gaze", str(error))
            self._publish_status(None, str(error))
            return
        # Free torsion: the planner picks the target's torsion as it plans (no adapted aim then).
        self._submit(direction if self._planner.config.torsion.mode == "free"
                     else lambda start: self._planner.config.torsion.target(direction, start=start), msg.header.stamp)

    # -- planning and output --------------------------------------------------------------------
    def _submit(self, request, stamp) -> None:
        """Plan now from the latest state, or, in lockstep, from the state at the target's stamp.

        ``request``: the target orientation as a function of the start, or (free torsion) a gaze direction."""
        stamp_ns = Time.from_msg(stamp).nanoseconds
        if not (self._lockstep and stamp_ns):
            self._plan_primary(request, self._orientation, self._spindle_rad, None)
            return
        self._pending.append((stamp_ns, request))
        self._serve_pending()

    @staticmethod
    def _at(history, stamp_ns: int):
        """The latest value of ``history`` ((stamp ns, value) in order) stamped at or before ``stamp_ns``."""
        return next((value for t, value in reversed(history) if t <= stamp_ns), None)

    def _serve_pending(self) -> None:
        """Lockstep: the awaited landing and the waiting targets whose stamps the eye state has reached, in the order
        of their stamps. A target supersedes a landing its stamp follows only if the landing topic (a topic of its
        own, e.g. vision) has no sample of the landing yet when the state has reached the target."""
        while True:
            head = self._pending[0][0] if self._pending else None
            reached = head is not None and self._orientations and self._spindle_history \
                and self._orientations[-1][0] >= head and self._spindle_history[-1][0] >= head
            due = self._landing_due_ns
            if due is not None and (head is None or due <= head):
                sample = None if not self._landings or self._landings[-1][0] < due else \
                    next((t, q) for t, q in self._landings if t >= due)
                if sample is not None and self._spindle_history and self._spindle_history[-1][0] >= sample[0]:
                    self._take_landing(*sample, self._at(self._spindle_history, sample[0]))
                    continue
                if not reached:
                    return
            if not reached:
                return
            stamp_ns, request = self._pending.popleft()
            self._plan_primary(request, self._at(self._orientations, stamp_ns), self._at(self._spindle_history, stamp_ns),
                               stamp_ns)

    def _plan_primary(self, request, start: tuple | None, spindle_rad: np.ndarray | None, stamp_ns: int | None) -> None:
        """A new trial: plan from the orientation quaternion ``start`` (x, y, z, w) and the spindles at ``spindle_rad``
        (rad, or None if unknown) to ``request``'s target (:meth:`_submit`); ``stamp_ns``: lockstep target time."""
        self._landing_due_ns = None
        if start is None:
            self.counts["refused"] += 1
            detail = "no eye orientation received yet on eye/orientation"
            self.get_logger().warning(f"target refused: {detail}")
            self._publish_status(None, detail, reason="invalid_start")
            return
        start, start_eq = self._planner.resting_start(Rotation.from_quat(start), self._last_target)
        if callable(request):
            try:
                target = request(start)
            except TargetError as error:
                self.counts["refused"] += 1
                self._publish_status(None, str(error))
                return
            aim = self._loop.primary_aim(target)
            plan = self._planner.plan(aim.aim, start, start_eq)
        else:
            plan = self._planner.plan_gaze(request, start, start_eq)
            aim = self._loop.primary_aim(plan.target, adaptable=False) if plan.target is not None else None
        self._send(plan, aim, spindle_rad, stamp_ns)

    def _send(self, plan: SaccadePlan, aim: Aim | None, spindle_rad: np.ndarray | None, stamp_ns: int | None) -> bool:
        """Publish an accepted plan's trajectory from the spindles at ``spindle_rad`` and await its landing; a
        refused or unsafe one is counted and reported. Returns whether it was sent."""
        if not plan.accepted:
            self.counts["refused"] += 1
            self.get_logger().warning(f"target refused ({plan.reason}): {plan.detail}")
            self._publish_status(plan, aim=aim)
            return False
        try:
            times, commands = self._planner.trajectory(plan, spindle_rad)
        except UnsafeTrajectory as error:
            self.counts["refused"] += 1
            self.get_logger().error(str(error))
            self._publish_status(None, str(error), reason="unsafe_command", aim=aim)
            return False
        if self._trajectory_pub.get_subscription_count() == 0:
            self.counts["refused"] += 1
            detail = "no driver's reader matched on eye/motor_trajectory: the plan would reach no motor"
            self.get_logger().warning(f"target refused: {detail}")
            self._publish_status(None, detail, reason="no_driver", aim=aim)
            return False
        start = self._plan_start(stamp_ns)
        self._trajectory_pub.publish(joint_trajectory(MUSCLES, times, commands, start))
        self._last_target = self._plant.equilibrium(plan.target)
        self.counts["accepted"] += 1
        self._held_command = commands[-1]
        start_ns = Time.from_msg(start).nanoseconds if start is not None else self.get_clock().now().nanoseconds
        self._landing_due_ns = start_ns + int(round(1e9 * (float(times[-1]) + self._loop.settings.settle_s)))
        if aim is not None:
            self._loop.planned(aim)
        self._publish_status(plan, aim=aim, landing_ns=self._landing_due_ns)
        return True

    def _take_landing(self, stamp_ns: int, quaternion: tuple, spindle_rad: np.ndarray | None) -> None:
        """The awaited saccade's landing at ``stamp_ns``: report it, and plan the corrective saccade it calls for."""
        self._landing_due_ns = None
        awaited = self._loop.awaiting
        if awaited is None:
            return
        earlier = self._at(self._landings, stamp_ns - int(1e9 * SETTLED_WINDOW_S))
        landed = Rotation.from_quat(quaternion)
        held = spindle_rad is None or float(np.max(np.abs(spindle_rad - self._held_command))) <= HELD_TOLERANCE_RAD
        landing = self._loop.landed(landed, earlier is not None and still(Rotation.from_quat(earlier), landed), held)
        self._publish_landing(landing, stamp_ns)
        if landing.corrective is None:
            return
        plan = self._planner.plan(landing.corrective.aim, awaited.aim, self._last_target)
        if not self._send(plan, landing.corrective, spindle_rad, stamp_ns if self._lockstep else None):
            self._loop.corrective_refused()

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

    def _aim_values(self, aim: Aim | None, landing_ns: int | None) -> dict:
        """The closed loop's values of a plan's status (module doc)."""
        return {"saccade": aim.saccade if aim is not None else "primary",
                "trial": aim.trial if aim is not None else self._loop.trials,
                "aim_correction_deg": f"{math.degrees(aim.correction_rad):.4f}" if aim is not None else "nan",
                "adaptation_kept_fraction": f"{aim.kept_fraction:.3g}" if aim is not None else "nan",
                "landing_check_s": f"{1e-9 * landing_ns:.9f}" if landing_ns is not None else "nan",
                "model": self._model_name}

    def _publish_status(self, plan: SaccadePlan | None, detail: str = "", reason: str = "invalid_target",
                        aim: Aim | None = None, landing_ns: int | None = None) -> None:
        if plan is not None and plan.accepted:
            values = {"accepted": "true", "reason": "", "detail": "",
                      "predicted_duration_ms": f"{1e3 * plan.duration_s:.1f}",
                      "plan_time_ms": f"{1e3 * plan.plan_time_s:.2f}",
                      "predicted_min_tension_n": f"{float(np.min(plan.predicted_tensions_n[1:])):.3f}"}
            values.update({f"cost_{k}": f"{v:.6g}" for k, v in plan.costs.items()})
            values.update(self._aim_values(aim, landing_ns))
            status = diagnostics.status("saccade_planner", "eye", OK, "accepted", values)
        else:
            reason = plan.reason if plan is not None else reason
            values = {"accepted": "false", "reason": reason, "detail": plan.detail if plan is not None else detail,
                      "predicted_duration_ms": "nan",
                      "plan_time_ms": f"{1e3 * plan.plan_time_s:.2f}" if plan is not None else "0"}
            values.update(self._aim_values(aim, None))
            status = diagnostics.status("saccade_planner", "eye", WARN, f"refused: {reason}", values)
        self._status_pub.publish(status)

    def _publish_landing(self, landing, stamp_ns: int) -> None:
        """A landing's status (module doc): OK, or WARN for a fault, an eye that still moved or motors not held."""
        settings, adaptation = self._loop.settings, self._loop.adaptation.summary()
        values = {"saccade": "landing", "trial": landing.trial, "after": landing.after,
                  "miss_deg": f"{math.degrees(landing.miss_rad):.4f}",
                  "primary_miss_deg": f"{math.degrees(landing.primary_miss_rad):.4f}",
                  "settled": str(landing.settled).lower(), "decision": landing.decision,
                  "correction_enabled": str(settings.correct).lower(), "adaptation_enabled": str(settings.adapt).lower(),
                  "correction_threshold_deg": f"{math.degrees(settings.threshold_rad):.4f}",
                  "adaptation_updated": str(landing.adaptation_updated).lower(),
                  "adaptation_updates": adaptation["updates"],
                  "adaptation_max_correction_deg": f"{adaptation['max_correction_deg']:.4f}",
                  "miss_prior_landings_learnt": self._loop.prior.learnt,
                  "stamp_s": f"{1e-9 * stamp_ns:.9f}", "landing_topic": self._landing_topic, "model": self._model_name}
        level = WARN if landing.decision in ("fault", "unsettled", "not_held") else OK
        if level == WARN:
            self.get_logger().warning(f"trial {landing.trial}: landed {values['miss_deg']} deg off after the "
                                      f"{landing.after} saccade: {landing.decision}")
        message = f"landed after {landing.after}: miss {values['miss_deg']} deg, {landing.decision}"
        self._status_pub.publish(diagnostics.status("saccade_planner", "eye", level, message, values))

    def _publish_diagnostics(self) -> None:
        waiting = ("the eye state on eye/orientation" if self._orientation is None else
                   "a driver on eye/motor_trajectory" if self._trajectory_pub.get_subscription_count() == 0 else None)
        status = diagnostics.status("saccade_planner: counts", "eye", WARN if waiting else OK,
                                    f"waiting for {waiting}" if waiting else "ready",
                                    {**self.counts, **self._loop.counts,
                                     "adaptation_updates": self._loop.adaptation.updates})
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics_pub.publish(array)


def main(args=None) -> int:
    """Run the planner until Ctrl-C (SIGINT), SIGTERM or an external shutdown (:func:`spin_node`)."""
    limit_to_one_thread()
    return spin_node(SaccadePlannerNode, name="saccade_planner", args=args)


if __name__ == "__main__":
    raise SystemExit(main())
