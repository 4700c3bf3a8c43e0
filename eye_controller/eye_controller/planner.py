"""The saccade planner: exact equilibria, a path-scheduled linear model, the QP and its duration search.

Pipeline of :meth:`SaccadePlanner.plan` (paper 001 §III.E with the issue's fixes)
---------------------------------------------------------------------------------
1. **Target.** A quaternion, or a gaze direction turned into an orientation by the
   :class:`~eye_controller.targets.TorsionRule` (Listing's law by default). In ``free``
   mode the planner searches the torsion itself (:meth:`SaccadePlanner.plan_gaze`).
2. **Exact equilibria.** The plant's inverse statics at the target gives ``u_des``
   (no sparse table: the thesis's errors of up to 7° came from one). An
   infeasible or unstable target is refused with the statics' reason.
3. **Model along the path.** The eye turns from ``R₀`` to ``R_g``; the reference path
   is the single-axis rotation ``R(s) = R₀ exp(s η_g^)``, ``η_g = log(R₀ᵀR_g)``, which
   stays in Listing's plane when both ends are in it. The plant is linearised
   (``eye_plant_sim``'s analytic linearisation on SO(3), paper 001 eqs 9–33) at
   exact equilibria at ``s_j`` along it (the two ends and, for longer paths, points every
   8° or less between). Each local model
   is moved into one global chart, ``x = [η, ω, motor states]`` with ``R = R₀ exp(η^)``,
   by ``ξ_η ≈ J_r(η_j)(η − η_j)`` (:func:`eye_plant_sim.so3.right_jacobian`), and
   discretised by first-order hold at the knot period. The model of each knot
   interval blends the two neighbouring points by the path progress
   ``s = η·η_g/|η_g|²``; the progress is guessed as a minimum-jerk profile delayed by
   the servos' lag (optionally refined from the QP's own prediction, ``schedule_passes``).
   The blend is exact at both ends, so the goal, the final command and the equilibrium
   terms agree with each other.
4. **QP and duration** (:mod:`eye_controller.optimal_control`): the paper's cost,
   linearised tensions ≥ minimum + margin at every knot, motor position and speed
   limits; the duration by :func:`~eye_controller.optimal_control.search_duration`.
5. **Safety.** The emitted commands are checked against the hardware limits
   (position range, no-load speed) before they leave; a plan that fails is refused.

Refusal reasons (:data:`REFUSAL_REASONS`) are stable strings for logs and status.
No rclpy here.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import minimize_scalar
from scipy.spatial.transform import Rotation

from eye_controller.optimal_control import (AffineModelSequence, CommandLimits, CostWeights, HorizonProblem,
                                            HorizonSolution, first_order_hold, search_duration, solve_horizon)
from eye_controller.plant_models import HeldEquilibrium, OperatingPoint, PlantModels
from eye_controller.qp import DEFAULT_SOLVER, SOLVERS
from eye_controller.targets import TargetError, TorsionRule
from eye_plant_sim import so3

#: Distance below which the eye counts as resting at the previous plan's target, rad
#: (:meth:`SaccadePlanner.resting_start`).
SAME_ORIENTATION_RAD = float(np.deg2rad(0.5))


class UnsafeTrajectory(ValueError):
    """A trajectory that would leave the motors' position or speed limits (the message says by how much)."""


#: Why a target can be refused (the ``reason`` of a refused :class:`SaccadePlan`).
REFUSAL_REASONS: dict[str, str] = {
    "invalid_target": "the target is not a valid orientation or gaze direction",
    "outside_workspace": "the target has no stable equilibrium without slack within the motor limits",
    "invalid_start": "the current eye orientation is not a stable no-slack equilibrium within the motor limits",
    "no_safe_plan": "no saccade up to the maximum duration avoids slack within the motor limits",
    "unsafe_command": "the optimised commands failed the final check against the hardware limits",
}


@dataclass(frozen=True)
class PlannerConfig:
    """Planner settings; see :class:`~eye_controller.optimal_control.CostWeights` for the cost.

    - ``knot_period_s``: command knots every 10 ms (commands linear in between).
    - ``tail_knots``: settling window after the saccade over which the model, the tension
      constraints and ``J_eq`` are evaluated (12 × 10 ms = 120 ms).
    - ``max_duration_s``: the longest saccade considered.
    - ``tension_margin_n``: added to the cables' minimum tension in the plan, to cover the
      linear model's error on the nonlinear plant; near the two ends it shrinks to what
      the exact equilibria there have (:meth:`HorizonProblem.tension_floor`).
    - ``speed_fraction``: the planned motor speed limit as a fraction of the XM430's
      no-load speed. The loaded servo cannot reach its no-load speed: it must also hold
      the cable (at most max_tension × spindle radius = 0.3 N·m, 10 % of stall torque)
      and its P controller needs PWM headroom to keep its lag bounded; 0.85 leaves both.
    - ``position_margin_rad``: keeps the planned commands this far inside the position limits.
    - ``servo_error_fraction``: keeps the goal within this fraction of the error that saturates
      the servo's PWM (so the servo stays in the linear regime the model assumes), and the
      spindle speed within ``spindle_speed_fraction`` of the no-load speed.
    - ``model_spacing_rad``: linearisation points along the path, evenly spaced at most this far
      apart (8°; at least the two ends, at most ``max_model_points``): 2 points for 5°, 6 for 40°.
      With a fixed four, a 33° saccade toward the workspace's edge was mispredicted by 2.3° and
      slackened a cable; six points predicted it within 1°.
    - ``schedule_passes``: the duration search solves each duration once, on a minimum-jerk
      progress delayed by ``schedule_lag_s`` (default: the servos' velocity lag, about 27 ms,
      from :class:`~eye_controller.plant_models.PlantModels`); the chosen duration is then
      solved ``schedule_passes − 1`` more times with the schedule from the previous
      prediction. With the delay, one pass predicted the hard cases of the batch as well as
      two passes from an undelayed guess, at one QP solve less per plan.
    """

    weights: CostWeights = field(default_factory=CostWeights)
    knot_period_s: float = 0.010
    tail_knots: int = 12
    max_duration_s: float = 0.6
    tension_margin_n: float = 0.3
    speed_fraction: float = 0.85
    position_margin_rad: float = 0.02
    servo_error_fraction: float = 0.9
    spindle_speed_fraction: float = 0.95
    model_spacing_rad: float = float(np.deg2rad(8.0))
    max_model_points: int = 8
    schedule_passes: int = 1
    schedule_lag_s: float | None = None
    solver: str = DEFAULT_SOLVER
    torsion: TorsionRule = field(default_factory=TorsionRule)

    def __post_init__(self):
        checks = {
            "knot_period_s": 0.0005 <= self.knot_period_s <= 0.05,
            "tail_knots": 1 <= self.tail_knots <= 200,
            "max_duration_s": self.knot_period_s < self.max_duration_s <= 5.0,
            "tension_margin_n": 0.0 <= self.tension_margin_n <= 10.0,
            "speed_fraction": 0.05 <= self.speed_fraction <= 1.0,
            "position_margin_rad": 0.0 <= self.position_margin_rad <= 0.5,
            "servo_error_fraction": 0.1 <= self.servo_error_fraction <= 1.0,
            "spindle_speed_fraction": 0.1 <= self.spindle_speed_fraction <= 1.0,
            "model_spacing_rad": 0.01 <= self.model_spacing_rad <= 1.0,
            "max_model_points": 2 <= self.max_model_points <= 16,
            "schedule_passes": 1 <= self.schedule_passes <= 5,
            "schedule_lag_s": self.schedule_lag_s is None or 0.0 <= self.schedule_lag_s <= 0.2,
            "solver": self.solver in SOLVERS,
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"planner setting {name} = {getattr(self, name)!r} is out of range")


@dataclass(frozen=True)
class SaccadePlan:
    """A planned saccade (accepted) or a refusal (``reason`` and ``detail`` say why).

    Commands are spindle goal positions in rad, MUSCLES order, linear between the knots
    at ``knot_times_s`` and held after the last one.
    """

    accepted: bool
    reason: str
    detail: str
    start: Rotation | None = None
    target: Rotation | None = None
    knot_times_s: np.ndarray | None = None        # (N+1,)
    knot_commands_rad: np.ndarray | None = None   # (N+1, 6)
    desired_command_rad: np.ndarray | None = None
    target_tensions_n: np.ndarray | None = None
    predicted_orientations: Rotation | None = None   # at knots 0 … N+T
    predicted_tensions_n: np.ndarray | None = None   # at knots 0 … N+T
    costs: dict[str, float] = field(default_factory=dict)
    durations_evaluated_s: dict[float, float] = field(default_factory=dict)
    plan_time_s: float = 0.0

    @property
    def duration_s(self) -> float:
        return float(self.knot_times_s[-1]) if self.accepted else float("nan")

    def command_at(self, time_s) -> np.ndarray:
        """Commands (…, 6) at times (s from the plan's start), held before 0 and after the end."""
        t = np.clip(np.asarray(time_s, dtype=float), self.knot_times_s[0], self.knot_times_s[-1])
        return np.stack([np.interp(t, self.knot_times_s, self.knot_commands_rad[:, m])
                         for m in range(self.knot_commands_rad.shape[1])], axis=-1)

    def sampled(self, period_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Times and commands every ``period_s`` from 0 through the end (the end always included)."""
        times = np.arange(0.0, self.duration_s, period_s)
        times = np.append(times, self.duration_s) if times[-1] < self.duration_s - 1e-12 else times
        return times, self.command_at(times)

    def knots_from(self, spindle_rad: np.ndarray | None, speed_max_rad_s: np.ndarray,
                   period_s: float) -> tuple[np.ndarray, np.ndarray]:
        """The knots (times s, commands rad) to send when the spindles are at ``spindle_rad`` (rad, or None).

        When the spindles are away from the first command, a straight transfer from them comes first:
        every motor at most ``speed_max_rad_s``, its duration rounded up to whole ``period_s``, so no
        command ever jumps; the plan's knots follow, shifted by it. Transfers below 1 ms are left out.
        """
        times, commands = self.knot_times_s, self.knot_commands_rad
        if spindle_rad is None:
            return times, commands
        spindle_rad = np.asarray(spindle_rad, dtype=float)
        transfer = float(np.max(np.abs(commands[0] - spindle_rad) / speed_max_rad_s))
        if transfer <= 1e-3:
            return times, commands
        transfer = period_s * math.ceil(transfer / period_s)
        return np.concatenate([[0.0], times + transfer]), np.vstack([spindle_rad, commands])

    def summary(self) -> dict:
        """A JSON-ready summary (degrees where labelled)."""
        if not self.accepted:
            return {"accepted": False, "reason": self.reason, "detail": self.detail,
                    "plan_time_ms": 1e3 * self.plan_time_s}
        return {"accepted": True, "duration_ms": 1e3 * self.duration_s, "plan_time_ms": 1e3 * self.plan_time_s,
                "costs": self.costs, "final_command_rad": self.knot_commands_rad[-1].tolist(),
                "desired_command_rad": self.desired_command_rad.tolist(),
                "predicted_min_tension_n": float(np.min(self.predicted_tensions_n[1:])),
                "durations_evaluated_ms": {f"{1e3 * k:.0f}": v for k, v in sorted(self.durations_evaluated_s.items())}}


def refusal(reason: str, detail: str, plan_time_s: float = 0.0, **fields) -> SaccadePlan:
    if reason not in REFUSAL_REASONS:
        raise ValueError(f"unknown refusal reason {reason!r}")
    return SaccadePlan(False, reason, detail or REFUSAL_REASONS[reason], plan_time_s=plan_time_s, **fields)


@dataclass(frozen=True)
class _GlobalPoint:
    """One operating point in the global chart, discretised: the pieces of an affine knot model."""

    progress: float
    transition: np.ndarray
    input_start: np.ndarray
    input_end: np.ndarray
    offset: np.ndarray
    tension_state: np.ndarray
    tension_input: np.ndarray
    tension_offset: np.ndarray


def _to_global(point: OperatingPoint, eta: np.ndarray, progress: float, period_s: float) -> _GlobalPoint:
    n = point.a.shape[0]
    chart, chart_inverse = np.eye(n), np.eye(n)
    chart[:3, :3] = so3.right_jacobian(eta)           # local ξ_η = J_r(η_j)(η − η_j)
    chart_inverse[:3, :3] = so3.right_jacobian_inverse(eta)
    phi, gamma0, gamma1 = first_order_hold(point.a, point.b, period_s)
    transition = chart_inverse @ phi @ chart
    input_start, input_end = chart_inverse @ gamma0, chart_inverse @ gamma1
    reference = np.concatenate([eta, np.zeros(3), point.extra_state])
    offset = reference - transition @ reference - (input_start + input_end) @ point.command
    tension_state = point.tension_state @ chart
    tension_offset = point.tensions_n - tension_state @ reference - point.tension_input @ point.command
    return _GlobalPoint(progress, transition, input_start, input_end, offset, tension_state, point.tension_input,
                        tension_offset)


class PathModel:
    """Operating points along the reference path and their blend for any progress schedule."""

    def __init__(self, points: list[_GlobalPoint], goal_eta: np.ndarray, scenarios: tuple["PathModel", ...] = ()):
        self.points = points
        self.goal_eta = goal_eta
        #: The same path for other robots the plan must keep taut (:func:`~.optimal_control.solve_horizon`).
        self.scenarios = scenarios
        self._progress = np.array([p.progress for p in points])
        # Each point's matrices flattened into one row, so a blend is one matrix product.
        interval_names = ("transition", "input_start", "input_end", "offset")
        knot_names = ("tension_state", "tension_input", "tension_offset")
        self._interval_shapes = [getattr(points[0], n).shape for n in interval_names]
        self._knot_shapes = [getattr(points[0], n).shape for n in knot_names]
        self._interval_stack = np.stack([np.concatenate([getattr(p, n).ravel() for n in interval_names])
                                         for p in points])
        self._knot_stack = np.stack([np.concatenate([getattr(p, n).ravel() for n in knot_names]) for p in points])
        self._interval_splits = np.cumsum([int(np.prod(shape)) for shape in self._interval_shapes])[:-1]
        self._knot_splits = np.cumsum([int(np.prod(shape)) for shape in self._knot_shapes])[:-1]

    def weights(self, progress: np.ndarray) -> np.ndarray:
        """Hat-function weights (K, P) of the points for progress values (K,): linear interpolation."""
        s = np.clip(progress, 0.0, 1.0)
        return np.stack([np.interp(s, self._progress, unit) for unit in np.eye(len(self._progress))], axis=1)

    def sequence(self, knot_progress: np.ndarray) -> AffineModelSequence:
        """The affine knot model for the progress at knots 0 … S (intervals use their midpoint)."""
        interval = self.weights(0.5 * (knot_progress[:-1] + knot_progress[1:])) @ self._interval_stack
        at_knots = self.weights(knot_progress) @ self._knot_stack
        steps = len(knot_progress) - 1
        pieces = [part.reshape((steps,) + shape) for part, shape in
                  zip(np.split(interval, self._interval_splits, axis=1), self._interval_shapes)]
        pieces += [part.reshape((steps + 1,) + shape) for part, shape in
                   zip(np.split(at_knots, self._knot_splits, axis=1), self._knot_shapes)]
        return AffineModelSequence(*pieces)

    def progress_of(self, states: np.ndarray) -> np.ndarray:
        norm2 = float(self.goal_eta @ self.goal_eta)
        if norm2 < 1e-16:
            return np.ones(len(states))
        return np.clip(states[:, :3] @ self.goal_eta / norm2, 0.0, 1.0)


def _unit_or_none(vector: np.ndarray) -> np.ndarray | None:
    norm = float(np.linalg.norm(vector))
    return vector / norm if norm > 1e-9 else None


def _stretched_warm_start(solutions: dict[int, HorizonSolution], knots: int) -> np.ndarray | None:
    """Knot increments of the nearest solved duration, stretched in time to ``knots`` intervals.

    Only a starting guess for the QP solver (its active set); the optimum does not depend on it.
    """
    solved = [k for k, s in solutions.items() if s.status == "optimal"]
    if not solved:
        return None
    nearest = min(solved, key=lambda k: abs(k - knots))
    commands = solutions[nearest].commands[:nearest + 1]
    fractions = np.linspace(0.0, 1.0, knots + 1)
    stretched = np.stack([np.interp(fractions, np.linspace(0.0, 1.0, nearest + 1), commands[:, m])
                          for m in range(commands.shape[1])], axis=1)
    return np.diff(stretched, axis=0).reshape(-1)


def minimum_jerk_progress(knots: int, tail: int, lag_fraction: float = 0.0) -> np.ndarray:
    """``10τ³ − 15τ⁴ + 6τ⁵`` at knots 0 … N, delayed by ``lag_fraction`` of the duration, then 1 over the tail.

    The first guess of the schedule: the eye follows the commands with the servo's lag.
    """
    tau = np.clip((np.arange(knots + 1) / knots - lag_fraction) / (1.0 - lag_fraction), 0.0, 1.0)
    return np.concatenate([10 * tau ** 3 - 15 * tau ** 4 + 6 * tau ** 5, np.ones(tail)])


class DurationPrior:
    """The duration search's first guess, ``p ≈ a·t_travel + b·A + c``, refitted to the planner's own optima.

    ``t_travel`` is the slowest motor's travel time at the planned speed limit and ``A`` the
    rotation angle. Only the search's starting point depends on it (and so its cost, not its
    answer, see :func:`~eye_controller.optimal_control.search_duration`). The guess is rounded
    down: the search confirms an optimum above its start in fewer evaluations than one below.
    The initial coefficients are a fit to this plant's optima at the default weights (the
    adapted prior after 300 random saccades of 5-40 deg, seed 2026; residual SD 8 ms).
    """

    def __init__(self, coefficients=(0.31, 0.20, 0.067), memory: int = 200):
        self.coefficients = np.array(coefficients, dtype=float)
        self._samples: list[tuple[float, float, float]] = []
        self._memory = memory

    def guess_knots(self, travel_s: float, amplitude_rad: float, period_s: float) -> int:
        duration = self.coefficients @ np.array([travel_s, amplitude_rad, 1.0])
        return max(1, int(math.floor(duration / period_s)))

    def update(self, travel_s: float, amplitude_rad: float, duration_s: float) -> None:
        self._samples = (self._samples + [(travel_s, amplitude_rad, duration_s)])[-self._memory:]
        samples = np.array(self._samples)
        if len(samples) >= 8 and np.ptp(samples[:, 0]) > 1e-3 and np.ptp(samples[:, 1]) > 1e-3:
            design = np.column_stack([samples[:, 0], samples[:, 1], np.ones(len(samples))])
            self.coefficients = np.linalg.lstsq(design, samples[:, 2], rcond=None)[0]


class SaccadePlanner:
    """Plans saccades for one eye description (module doc)."""

    def __init__(self, plant: PlantModels, config: PlannerConfig | None = None):
        self.plant = plant
        self.config = config or PlannerConfig()
        self.duration_prior = DurationPrior()
        motor = plant.motor_limits
        margin = self.config.position_margin_rad
        self.hardware_limits = motor
        self.limits = CommandLimits(motor.position_min_rad + margin, motor.position_max_rad - margin,
                                    motor.speed_max_rad_s * self.config.speed_fraction, motor.tension_min_n,
                                    self.config.tension_margin_n)

    # -- public API -------------------------------------------------------------------------------
    def plan_gaze(self, direction_head, start: Rotation,
                  start_equilibrium: HeldEquilibrium | None = None) -> SaccadePlan:
        """Plan to a gaze direction with the configured torsion rule (``free``: the planner picks the torsion)."""
        clock = time.perf_counter()
        rule = self.config.torsion
        try:
            if rule.mode == "free":
                return self._plan_free_torsion(direction_head, start, start_equilibrium, clock)
            target = rule.target(direction_head, start=start)
        except TargetError as error:
            return refusal("invalid_target", str(error), time.perf_counter() - clock)
        return self.plan(target, start, start_equilibrium, _clock=clock)

    def plan(self, target: Rotation, start: Rotation, start_equilibrium: HeldEquilibrium | None = None,
             _clock: float | None = None) -> SaccadePlan:
        """Plan from ``start`` (at rest, holding ``start_equilibrium`` if given) to the orientation ``target``."""
        clock = time.perf_counter() if _clock is None else _clock
        target_equilibrium = self.plant.equilibrium(target)
        if not target_equilibrium.feasible:
            return refusal("outside_workspace", f"target: {target_equilibrium.reason}", time.perf_counter() - clock,
                           start=start, target=target)
        if start_equilibrium is None:
            start_equilibrium = self.plant.equilibrium(start)
            if not start_equilibrium.feasible:
                return refusal("invalid_start", f"start: {start_equilibrium.reason}", time.perf_counter() - clock,
                               start=start, target=target)
        return self._plan_between(start, start_equilibrium, target, target_equilibrium, clock)

    def resting_start(self, start: Rotation, last_target: HeldEquilibrium | None
                      ) -> tuple[Rotation, HeldEquilibrium | None]:
        """The start to plan from: the last target's equilibrium when the eye rests within
        :data:`SAME_ORIENTATION_RAD` of it (its exact orientation and held command), else ``start``
        with no equilibrium (the planner solves it)."""
        if last_target is not None and (last_target.rotation.inv() * start).magnitude() < SAME_ORIENTATION_RAD:
            return last_target.rotation, last_target
        return start, None

    def trajectory(self, plan: SaccadePlan, spindle_rad: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The knots (times s, commands rad) that carry out an accepted ``plan`` from the spindles at
        ``spindle_rad``: :meth:`SaccadePlan.knots_from` at the planned speed limit and knot period,
        checked against the hardware limits; :class:`UnsafeTrajectory` if they would leave them."""
        times, commands = plan.knots_from(spindle_rad, self.limits.speed_max_rad_s, self.config.knot_period_s)
        violation = self.hardware_limits.command_violation(times, commands)
        if violation > 0.0 or not np.all(np.isfinite(commands)):
            raise UnsafeTrajectory(f"trajectory would exceed the motor limits by {violation:.3g}; not sent")
        return times, commands

    # -- internals ----------------------------------------------------------------------------------
    def _path_model(self, start: Rotation, start_eq: HeldEquilibrium, target: Rotation, target_eq: HeldEquilibrium):
        goal_eta = (start.inv() * target).as_rotvec()
        count = int(np.clip(math.ceil(np.linalg.norm(goal_eta) / self.config.model_spacing_rad) + 1, 2,
                            self.config.max_model_points))
        nodes = np.linspace(0.0, 1.0, count)
        points, corner_points = [], []
        corner = self.plant.dynamic_corner
        for s in nodes:
            if s == 0.0:
                equilibrium = start_eq
            elif s == 1.0:
                equilibrium = target_eq
            else:
                # The eye passes through, so this point needs taut cables, not a stable rest.
                equilibrium = self.plant.equilibrium(start * Rotation.from_rotvec(s * goal_eta),
                                                     check_stability=False)
                if not equilibrium.feasible:
                    continue                       # the blend then spans the neighbours
            points.append(_to_global(self.plant.operating_point(equilibrium), s * goal_eta, s,
                                     self.config.knot_period_s))
            if corner is not None:
                corner_points.append(_to_global(self.plant.operating_point(equilibrium, corner), s * goal_eta, s,
                                                self.config.knot_period_s))
        return PathModel(points, goal_eta, (PathModel(corner_points, goal_eta),) if corner_points else ())

    def _problem(self, start_eq: HeldEquilibrium, target_eq: HeldEquilibrium, goal_eta: np.ndarray,
                 n: int) -> HorizonProblem:
        initial_state = np.concatenate([np.zeros(6), start_eq.extra_state])
        orientation_map = np.zeros((3, n))
        orientation_map[:, :3] = np.eye(3)
        rows, lower, upper = self.plant.servo_rows(self.config.servo_error_fraction, self.config.spindle_speed_fraction)
        return HorizonProblem(initial_state, start_eq.command, goal_eta, orientation_map, target_eq.command,
                              self.limits, self.config.weights, self.config.knot_period_s, self.config.tail_knots,
                              rows, lower, upper, _unit_or_none(goal_eta),
                              np.stack([start_eq.tensions_n, target_eq.tensions_n]))

    def _solve_duration(self, problem: HorizonProblem, model: PathModel, knots: int, passes: int = 1,
                        progress: np.ndarray | None = None, warm_start: np.ndarray | None = None) -> HorizonSolution:
        """The QP for ``knots`` intervals; each further pass re-schedules the model on the prediction."""
        tail = self.config.tail_knots
        if progress is None:
            lag_s = self.plant.servo_lag_s if self.config.schedule_lag_s is None else self.config.schedule_lag_s
            lag = min(0.5, lag_s / (knots * self.config.knot_period_s))
            progress = minimum_jerk_progress(knots, tail, lag)
        solution = None
        for _ in range(passes):
            solution = solve_horizon(problem, model.sequence(progress), knots, self.config.solver, warm_start,
                                     tuple(scenario.sequence(progress) for scenario in model.scenarios))
            if solution.status != "optimal":
                break
            progress = np.maximum.accumulate(model.progress_of(solution.states))
            warm_start = np.diff(solution.commands[:knots + 1], axis=0).reshape(-1)
        return solution

    def _plan_between(self, start, start_eq, target, target_eq, clock) -> SaccadePlan:
        config = self.config
        model = self._path_model(start, start_eq, target, target_eq)
        n = model.points[0].transition.shape[0]
        problem = self._problem(start_eq, target_eq, model.goal_eta, n)
        h = config.knot_period_s
        highest = max(1, int(math.floor(config.max_duration_s / h + 1e-9)))
        travel_s = float(np.max(np.abs(target_eq.command - start_eq.command) / self.limits.speed_max_rad_s))
        amplitude = float(np.linalg.norm(model.goal_eta))
        guess = self.duration_prior.guess_knots(travel_s, amplitude, h)
        solutions: dict[int, HorizonSolution] = {}

        def cost(knots: int) -> float:
            solutions[knots] = self._solve_duration(problem, model, knots, warm_start=_stretched_warm_start(
                solutions, knots))
            return solutions[knots].total_cost

        search = search_duration(cost, 1, highest, guess)
        evaluated = {k * h: v for k, v in search.costs.items()}
        if search.best_knots is None:
            statuses = sorted({s.status for s in solutions.values()})
            return refusal("no_safe_plan", f"no feasible QP for durations up to {1e3 * highest * h:.0f} ms "
                           f"(solver status: {', '.join(statuses)})", time.perf_counter() - clock, start=start,
                           target=target, durations_evaluated_s=evaluated)
        self.duration_prior.update(travel_s, amplitude, search.best_knots * h)
        if config.schedule_passes > 1:
            first = solutions[search.best_knots]
            refined = self._solve_duration(problem, model, search.best_knots, config.schedule_passes - 1,
                                           np.maximum.accumulate(model.progress_of(first.states)),
                                           np.diff(first.commands[:search.best_knots + 1], axis=0).reshape(-1))
            if refined.status == "optimal":
                solutions[search.best_knots] = refined
        best = solutions[search.best_knots]
        knots = search.best_knots
        elapsed = time.perf_counter() - clock
        commands = np.clip(best.commands[:knots + 1], self.hardware_limits.position_min_rad,
                           self.hardware_limits.position_max_rad)
        times = np.arange(knots + 1) * h
        violation = self.hardware_limits.command_violation(times, commands)
        if violation > 0.0 or not np.all(np.isfinite(commands)):
            return refusal("unsafe_command", f"commands exceed the hardware limits by {violation:.3g}", elapsed,
                           start=start, target=target)
        predicted = start * Rotation.from_rotvec(best.states[:, :3])
        return SaccadePlan(True, "", "", start, target, times, commands, target_eq.command, target_eq.tensions_n,
                           predicted, best.tensions, dict(best.costs), evaluated, time.perf_counter() - clock)

    def _plan_free_torsion(self, direction_head, start, start_eq, clock) -> SaccadePlan:
        """Free torsion: the final torsion minimising the total cost among feasible equilibria (bounded Brent)."""
        rule = self.config.torsion
        if start_eq is None:
            start_eq = self.plant.equilibrium(start)
            if not start_eq.feasible:
                return refusal("invalid_start", f"start: {start_eq.reason}", time.perf_counter() - clock)
        plans: dict[float, SaccadePlan] = {}

        def plan_for(torsion: float) -> SaccadePlan:
            key = round(float(torsion), 9)
            if key not in plans:
                target = rule.torsion_family(direction_head, [torsion])[0]
                plans[key] = self.plan(target, start, start_eq, _clock=time.perf_counter())
            return plans[key]

        def total(torsion: float) -> float:
            plan = plan_for(torsion)
            return plan.costs.get("total", math.inf) if plan.accepted else math.inf

        grid = np.deg2rad(np.arange(-12.0, 12.01, 3.0))
        costs = [total(t) for t in grid]
        best_index = int(np.argmin(costs))
        if not math.isfinite(costs[best_index]):
            reasons = sorted({p.reason for p in plans.values()})
            return refusal("outside_workspace" if reasons == ["outside_workspace"] else "no_safe_plan",
                           f"free torsion: no torsion in ±12° gives a plan ({', '.join(reasons)})",
                           time.perf_counter() - clock)
        low = grid[max(best_index - 1, 0)]
        high = grid[min(best_index + 1, len(grid) - 1)]
        result = minimize_scalar(total, bounds=(low, high), method="bounded", options={"xatol": np.deg2rad(0.05)})
        candidates = [grid[best_index], result.x]
        chosen = min(candidates, key=total)
        return replace(plan_for(chosen), plan_time_s=time.perf_counter() - clock)
