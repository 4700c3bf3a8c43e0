"""The driver's safety core (no rclpy): cable tension from present current, the latched fault, its limits.

- :class:`TensionModel`: each cable's tension from its motor's Present Current, Velocity and Position
  between two readings, by the output-shaft torque balance of :mod:`eye_plant_sim.motor`
  (``J ω̇ = Kt i − r T − b ω − τc sign(ω)``, the motor model's mechanics, with the description's
  Kt, friction, inertia and spindle radius), and the mean current over the interval from the position
  loop's response to the goals written in it (the goal steps once a cycle, so the current is a sawtooth
  that one reading a cycle samples at a fixed phase).
- :class:`TensionMonitor`: over-tension (the tension predicted for when a hold could take effect
  exceeds the maximum) and slack (below the threshold for longer than ``slack_time_s``, judged only
  while the spindle turns: at rest the dry friction hides up to ±τc / r = 1.3 N of tension).
- :class:`Fault`: what latched the driver's fault state, when, and when the reaction was on the bus.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from eye_plant_sim.motor import CONTROL_PERIOD_S, OperatingMode, position_loop_current_gains

from . import units

FAULT_KINDS = ("hardware_error", "over_tension", "slack", "silent_motor", "port_lost")
SLACK_SPEED_RAD_S = 0.5
"""Slack is judged only while the spindle turns at least this fast: slower, the dry friction's ±1.3 N (and its
stick-slip) hides a slack cable as well as a taut one. (On 30 planner saccades, judging from one velocity unit
up read a 0.6 N cable creeping at the end of a saccade as 0 to -2.5 N for 0.3 s.)"""
PREDICT_FROM_FRACTION = 0.5
"""The tension's rate enters the prediction only above this fraction of the maximum: below, no cable can reach the
maximum within one reaction (6 N at 2000 N/m wound at 7 rad/s for 30 ms), and a noisy rate would trip it."""
QUIET_FRACTION = 0.2
"""Below this fraction of the hold deceleration, a spindle turns steadily enough for the tension's rate to be trusted."""


@dataclass
class Fault:
    """A latched fault: its kind (:data:`FAULT_KINDS`), the motor IDs, a message naming cables and causes.

    ``detected_s``: when the driver saw it (its clock); ``reacted_s``: when the reaction (hold goals on the
    others, torque off on the faulted motor) had been written to the bus.
    """

    kind: str
    ids: tuple[int, ...]
    message: str
    detected_s: float
    reacted_s: float | None = None


@dataclass(frozen=True)
class TensionModel:
    """Cable tension from a motor's readings, SI: ``T = (Kt ī − b ω̄ − τc sign(ω̄) − J Δω/Δt) / r``.

    The output-shaft torque balance of :mod:`eye_plant_sim.motor`, integrated over the interval between two
    readings, with ``ī`` the motor current's mean over it. With the spindle at rest (below one velocity unit,
    0.024 rad/s) the dry friction can take any load within ±τc, so the tension is known only to
    ±``rest_uncertainty_n`` there; the estimate takes the middle, ``Kt i / r``.

    ``position_gain_a_per_rad`` and ``speed_gain_a_s_per_rad``: the current the motor's position loop draws per
    rad of position error and per rad/s of speed (:func:`eye_plant_sim.motor.position_loop_current_gains`, from
    the e-manual's KPP = P/128 and KPD = D/16 and the motor's V/R). The driver moves the goal once a cycle, so
    the current jumps with each goal step and falls as the spindle follows: a sawtooth of ``kp |ω| Δt``
    (0.26 A, 23 N of tension, at 5 rad/s and 200 Hz). One reading a cycle samples it at a fixed phase, so the
    mean over the interval is rebuilt from the loop's law ``i = kp (goal − position) − kd ω``, evaluated once per
    ``control_period_s`` (``Tc``, :data:`eye_plant_sim.motor.CONTROL_PERIOD_S`) and held, Present Current being
    the last period's value: each earlier period's current is the reading plus ``kp`` times the goal's change
    since that period and the loop's own change back to it (position and speed taken as linear over the
    interval), clipped as the motor clips it, to the Goal Current and to what the supply can drive against the
    back-EMF (``(±V − Kt ω) / R``), and the periods are averaged (:meth:`mean_current`).
    """

    spindle_radius_m: float
    torque_constant_n_m_per_a: float
    viscous_friction_n_m_s: float
    coulomb_friction_n_m: float
    output_inertia_kg_m2: float
    position_gain_a_per_rad: float
    speed_gain_a_s_per_rad: float
    supply_voltage_v: float
    winding_resistance_ohm: float
    control_period_s: float = CONTROL_PERIOD_S

    @classmethod
    def from_description(cls, description, operating_mode: int | None = None,
                         position_d_gain: int | None = None) -> "TensionModel":
        """From the motor model and the cables; the position loop as the motors run it (``operating_mode``, and
        ``position_d_gain`` in register units, None for the motor's default); without ``operating_mode``, the
        description's safety settings (the robot's firmware cap)."""
        motor, safety = description.motor, description.safety
        if operating_mode is None:
            operating_mode = safety.operating_mode if safety else OperatingMode.POSITION
            position_d_gain = safety.position_d_gain if safety else None
        kp, kd = position_loop_current_gains(motor, operating_mode, position_d_gain)
        return cls(description.cables.spindle_radius_m, motor.torque_constant_n_m_per_a,
                   motor.viscous_friction_n_m_s, motor.coulomb_friction_n_m, motor.output_inertia_kg_m2, kp, kd,
                   motor.supply_voltage_v, motor.winding_resistance_ohm)

    @property
    def rest_uncertainty_n(self) -> float:
        return self.coulomb_friction_n_m / self.spindle_radius_m

    def estimate(self, current_a, velocity_rad_s, acceleration_rad_s2) -> np.ndarray:
        """Tension, N, per motor (arrays of mean current A, velocity rad/s, its rate rad/s²)."""
        current, velocity = np.asarray(current_a, float), np.asarray(velocity_rad_s, float)
        moving = np.abs(velocity) >= units.RAD_S_PER_VELOCITY_UNIT
        friction = np.where(moving, self.viscous_friction_n_m_s * velocity
                            + self.coulomb_friction_n_m * np.sign(velocity), 0.0)
        torque = self.torque_constant_n_m_per_a * current - friction - self.output_inertia_kg_m2 * np.where(
            moving, np.asarray(acceleration_rad_s2, float), 0.0)
        return torque / self.spindle_radius_m

    def periods(self, dt_s: float) -> np.ndarray:
        """The control periods of an interval of ``dt_s`` that ends with a whole period: their starts, s before the
        interval's end, oldest first (the oldest may be a part period, starting with the interval)."""
        count = max(1, math.ceil(dt_s / self.control_period_s - 1e-9))
        return np.minimum(self.control_period_s * np.arange(count, 0, -1), dt_s)

    def mean_current(self, dt_s: float, current_a, positions_rad, velocities_rad_s, goal_steps_rad,
                     current_cap_a) -> np.ndarray:
        """The current's mean over an interval of ``dt_s``, A, from the reading at its end (class doc).

        ``positions_rad``, ``velocities_rad_s``: pairs of arrays (before, after). ``goal_steps_rad``, ``current_cap_a``:
        per control period of the interval (:meth:`periods`, oldest first), the goal in force over it (averaged)
        less the one the last period ran on, rad, and the Goal Current's magnitude then, A.
        """
        p0, p1 = (np.asarray(p, float) for p in positions_rad)
        w0, w1 = (np.asarray(w, float) for w in velocities_rad_s)
        starts = self.periods(dt_s)
        lengths = np.diff(np.append(starts, 0.0) * -1.0)[:, None]  # each period's duration
        before_last = (starts - self.control_period_s)[:, None]   # its start before the last period's
        loop_rate = (self.position_gain_a_per_rad * (p1 - p0) + self.speed_gain_a_s_per_rad * (w1 - w0)) / dt_s
        currents = (np.asarray(current_a, float) + self.position_gain_a_per_rad * np.asarray(goal_steps_rad, float)
                    + loop_rate * before_last)
        speeds = w1 - (w1 - w0) / dt_s * starts[:, None]
        back_emf = self.torque_constant_n_m_per_a * speeds
        cap = np.asarray(current_cap_a, float)
        high = np.minimum(cap, (self.supply_voltage_v - back_emf) / self.winding_resistance_ohm)
        low = np.maximum(-cap, (-self.supply_voltage_v - back_emf) / self.winding_resistance_ohm)
        return np.sum(np.clip(currents, low, high) * lengths, axis=0) / dt_s

    def between(self, dt_s: float, current_a, positions_rad, velocities_rad_s, goal_steps_rad,
                current_cap_a) -> np.ndarray:
        """Mean tension, N, over the interval between two readings ``dt_s`` apart (class doc): the torque balance
        ``J Δω = ∫ (Kt i − r T − b ω − τc sign ω) dt`` with the mean current of :meth:`mean_current`, the
        velocity taken as linear in between (trapezoid)."""
        w0, w1 = (np.asarray(w, float) for w in velocities_rad_s)
        current = self.mean_current(dt_s, current_a, positions_rad, velocities_rad_s, goal_steps_rad, current_cap_a)
        return self.estimate(current, 0.5 * (w0 + w1), (w1 - w0) / dt_s)


@dataclass(frozen=True)
class TensionLimits:
    """What the monitor holds the cables to: ``max_tension_n`` (never above ``ceiling_n``, the description's
    maximum), ``slack_tension_n`` for longer than ``slack_time_s``; ``hold_deceleration_rad_s2``: how fast a
    motor told to hold stops (its current cap over the rotor inertia), for the over-tension prediction."""

    max_tension_n: float
    slack_tension_n: float
    slack_time_s: float
    hold_deceleration_rad_s2: float
    ceiling_n: float

    def __post_init__(self) -> None:
        if not 0.0 < self.max_tension_n <= self.ceiling_n:
            raise ValueError(f"max_tension_n {self.max_tension_n} N must be in (0, {self.ceiling_n}] N: raising it "
                             f"beyond the description's maximum cable tension is refused")
        if not 0.0 <= self.slack_tension_n < self.max_tension_n or not self.slack_time_s > 0.0:
            raise ValueError("slack_tension_n must be in [0, max_tension_n) and slack_time_s > 0")
        if not self.hold_deceleration_rad_s2 > 0.0:
            raise ValueError("hold_deceleration_rad_s2 must be > 0")

    @classmethod
    def from_description(cls, description, **overrides) -> "TensionLimits":
        cables, motor = description.cables, description.motor
        cap_a = description.safety.current_limit_a if description.safety else motor.current_limit_a
        values = dict(max_tension_n=cables.max_tension_n, slack_tension_n=cables.min_tension_n, slack_time_s=0.2,
                      hold_deceleration_rad_s2=motor.torque_constant_n_m_per_a * cap_a / motor.output_inertia_kg_m2,
                      ceiling_n=cables.max_tension_n)
        values.update(overrides)
        return cls(**values)


@dataclass
class TensionMonitor:
    """Per-cycle check of every cable's estimated tension (module doc); :meth:`update` returns the problems.

    The driver tells it each goal it writes (:meth:`goals_written`), for the position loop's sawtooth
    (:class:`TensionModel`). A single reading's estimate can still be off: the rotor inertia's term J ω̇ / r
    is 0.17 N per rad/s², and where the spindle reverses within an interval the dry friction's sign is not
    one over it (2 τc / r = 2.7 N, more for the velocity's rate). So the monitor judges the median of the
    last three estimates (a lone outlier never counts; one reading
    of delay), and judges over-tension only while the spindle turns steadily (|ω̇| below ``QUIET_FRACTION``
    of the hold deceleration over both intervals: a stall against a taut cable, or winding at a steady
    speed, where the estimate is good; during a servo's start or stop it is not, and those last tens of ms).
    Over-tension: the tension predicted for the moment a hold can have stopped the spindle,
    ``T + max(Ṫ, 0) · (2 periods + ω / a_hold)`` with Ṫ from the medians two readings apart, exceeds the
    maximum (so that the peak stays near the maximum even when a cable is wound fast against a stiff load).
    Slack: the median below the threshold, while the spindle turns at least ``SLACK_SPEED_RAD_S``, for longer
    than ``slack_time_s``.
    """

    model: TensionModel
    limits: TensionLimits
    max_interval_s: float = 0.02
    """Readings further apart start the estimate afresh (a host stall)."""
    tensions_n: np.ndarray | None = None
    """The latest reading's estimate, N per cable."""
    filtered_n: np.ndarray | None = None
    """The median of the last three estimates, what the checks use."""
    _readings: list[tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=list,
                                                                                         repr=False)
    _medians: list[tuple[float, np.ndarray]] = field(default_factory=list, repr=False)
    _slack_since: dict[int, float] = field(default_factory=dict, repr=False)
    _goals: list[tuple[float, np.ndarray, np.ndarray]] = field(default_factory=list, repr=False)

    def reset(self) -> None:
        self._readings, self._medians, self._slack_since, self._goals = [], [], {}, []
        self.tensions_n = self.filtered_n = None

    def goals_written(self, stamp_s: float, goal_position_rad, current_cap_a) -> None:
        """The driver wrote these goals (rad) at ``stamp_s``, under these current caps (A): they act on the motion
        after ``stamp_s`` (a reading stamped at the same instant was taken before them)."""
        self._goals.append((stamp_s, np.asarray(goal_position_rad, float), np.asarray(current_cap_a, float)))
        if self._readings:  # keep the goal in force at the last reading and those written since
            before = [k for k, (t, _, _) in enumerate(self._goals) if t <= self._readings[-1][0]]
            del self._goals[:max(0, (before[-1] if before else 0))]

    def _goals_over(self, t0: float, t1: float, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Per control period of the interval (t0, t1] (:meth:`TensionModel.periods`, oldest first): the goal in force
        over it, averaged, less the one in force over the last period, rad, and the current cap, A (no step and no
        cap when no goal is known). A goal acts from its write on."""
        starts = t1 - self.model.periods(t1 - t0)
        ends = np.append(starts[1:], t1)
        goals, caps = np.zeros((len(starts), n)), np.full((len(starts), n), np.inf)
        for row, (start, end) in enumerate(zip(starts, ends)):
            written = [g for g in self._goals if g[0] <= start]
            if not written:
                continue
            (_, goal, cap), weighted, since = written[-1], np.zeros(n), start
            for t, later_goal, later_cap in self._goals:
                if start < t < end:
                    weighted += goal * (t - since)
                    since, goal, cap = t, later_goal, later_cap
            goals[row], caps[row] = (weighted + goal * (end - since)) / (end - start), cap
        return goals - goals[-1], caps

    def update(self, stamp_s: float, current_a, velocity_rad_s, position_rad, names) -> list[tuple[int, str, str]]:
        """One reading (NaN for a silent motor): a list of ``(row, kind, message)`` for each cable out of bounds."""
        current, velocity = np.asarray(current_a, float), np.asarray(velocity_rad_s, float)
        position = np.asarray(position_rad, float)
        readings = self._readings
        dt = stamp_s - readings[-1][0] if readings else 0.0
        if dt > self.max_interval_s:  # after a host stall the readings around it say nothing about one instant
            goals = self._goals
            self.reset()
            self._goals = goals[-1:]
            readings, dt = self._readings, 0.0
        if readings and dt > 0.0:
            steps, caps = self._goals_over(readings[-1][0], stamp_s, len(current))
            self.tensions_n = self.model.between(dt, current, (readings[-1][4], position), (readings[-1][1], velocity),
                                                 steps, caps)
        else:
            self.tensions_n = self.model.estimate(current, velocity, np.zeros_like(velocity))
        readings.append((stamp_s, velocity, self.tensions_n, current, position))
        del readings[:-3]
        self.filtered_n = np.median(np.array([r[2] for r in readings]), axis=0)
        self._medians.append((stamp_s, self.filtered_n))
        del self._medians[:-3]
        if len(self._medians) == 3 and self._medians[-1][0] > self._medians[0][0]:
            rate = (self._medians[-1][1] - self._medians[0][1]) / (self._medians[-1][0] - self._medians[0][0])
        else:
            rate = np.zeros_like(self.filtered_n)
        horizon = 2.0 * max(dt, 0.0) + np.abs(velocity) / self.limits.hold_deceleration_rad_s2
        quiet = QUIET_FRACTION * self.limits.hold_deceleration_rad_s2
        steady = np.ones_like(velocity, dtype=bool)
        for (t0, w0, *_), (t1, w1, *_) in zip(readings, readings[1:]):
            steady &= np.abs(w1 - w0) < quiet * (t1 - t0)
        rising = np.where(self.filtered_n >= PREDICT_FROM_FRACTION * self.limits.max_tension_n,
                          np.maximum(np.nan_to_num(rate), 0.0), 0.0)
        predicted = self.filtered_n + rising * horizon
        problems = []
        if len(readings) < 3:  # judge only a full window: three readings, two intervals of the torque balance
            return problems
        for row, name in enumerate(names):
            tension = self.filtered_n[row]
            if not math.isfinite(tension):
                self._slack_since.pop(row, None)
                continue
            if steady[row] and predicted[row] > self.limits.max_tension_n:
                problems.append((row, "over_tension", f"cable {name}: tension {tension:.1f} N rising at "
                                 f"{rate[row]:.0f} N/s (predicted {predicted[row]:.1f} N) exceeds the maximum "
                                 f"{self.limits.max_tension_n:g} N"))
            if abs(velocity[row]) >= SLACK_SPEED_RAD_S and tension < self.limits.slack_tension_n:
                since = self._slack_since.setdefault(row, stamp_s)
                if stamp_s - since > self.limits.slack_time_s:
                    problems.append((row, "slack", f"cable {name}: tension {tension:.2f} N below the slack "
                                     f"threshold {self.limits.slack_tension_n:g} N for {stamp_s - since:.2f} s"))
            else:
                self._slack_since.pop(row, None)
        return problems
