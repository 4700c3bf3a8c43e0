"""The driver's safety core (no rclpy): cable tension from present current, the latched fault, its limits.

- :class:`TensionModel`: each cable's tension from its motor's Present Current, Velocity and the
  velocity's change, by the output-shaft torque balance of :mod:`eye_plant_sim.motor`
  (``J ω̇ = Kt i − r T − b ω − τc sign(ω)``, the motor model's mechanics, with the description's
  Kt, friction, inertia and spindle radius).
- :class:`TensionMonitor`: over-tension (the tension predicted for when a hold could take effect
  exceeds the maximum) and slack (below the threshold for longer than ``slack_time_s``, judged only
  while the spindle turns: at rest the dry friction hides up to ±τc / r = 1.3 N of tension).
- :class:`Fault`: what latched the driver's fault state, when, and when the reaction was on the bus.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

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
    """Cable tension from a motor's present current, SI: ``T = (Kt i − b ω − τc sign(ω) − J ω̇) / r``.

    The output-shaft torque balance of :mod:`eye_plant_sim.motor`. With the spindle at rest (below one
    velocity unit, 0.024 rad/s) the dry friction can take any load within ±τc, so the tension is known
    only to ±``rest_uncertainty_n`` there; the estimate takes the middle, ``Kt i / r``.
    """

    spindle_radius_m: float
    torque_constant_n_m_per_a: float
    viscous_friction_n_m_s: float
    coulomb_friction_n_m: float
    output_inertia_kg_m2: float

    @classmethod
    def from_description(cls, description) -> "TensionModel":
        motor = description.motor
        return cls(description.cables.spindle_radius_m, motor.torque_constant_n_m_per_a,
                   motor.viscous_friction_n_m_s, motor.coulomb_friction_n_m, motor.output_inertia_kg_m2)

    @property
    def rest_uncertainty_n(self) -> float:
        return self.coulomb_friction_n_m / self.spindle_radius_m

    def estimate(self, current_a, velocity_rad_s, acceleration_rad_s2) -> np.ndarray:
        """Tension, N, per motor (arrays of present current A, velocity rad/s, its rate rad/s²)."""
        current, velocity = np.asarray(current_a, float), np.asarray(velocity_rad_s, float)
        moving = np.abs(velocity) >= units.RAD_S_PER_VELOCITY_UNIT
        friction = np.where(moving, self.viscous_friction_n_m_s * velocity
                            + self.coulomb_friction_n_m * np.sign(velocity), 0.0)
        torque = self.torque_constant_n_m_per_a * current - friction - self.output_inertia_kg_m2 * np.where(
            moving, np.asarray(acceleration_rad_s2, float), 0.0)
        return torque / self.spindle_radius_m

    def between(self, dt_s: float, currents_a, velocities_rad_s) -> np.ndarray:
        """Mean tension, N, over the interval between two readings ``dt_s`` apart (pairs of arrays: before, after).

        The torque balance integrated over the interval, ``J Δω = ∫ (Kt i − r T − b ω − τc sign ω) dt``, with
        the current and velocity taken as linear in between (trapezoid): consistent where an instant's ω̇ from
        two readings is not, which is off by J |ω̇| (0.2 N per rad/s² of the friction's and current's lag) at
        every acceleration.
        """
        i0, i1 = (np.asarray(c, float) for c in currents_a)
        w0, w1 = (np.asarray(w, float) for w in velocities_rad_s)
        return self.estimate(0.5 * (i0 + i1), 0.5 * (w0 + w1), (w1 - w0) / dt_s)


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

    A single reading's estimate can be far off: the rotor inertia's term J ω̇ / r is 0.17 N per rad/s², and
    the mean current between two readings 5 ms apart is not the mean of its ends while the servo accelerates
    (about 8 N of error at the saccades' accelerations, tens of newtons for one reading at a start or a stop).
    So the monitor judges the median of the last three estimates (a lone outlier never counts; one reading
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
    _readings: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=list, repr=False)
    _medians: list[tuple[float, np.ndarray]] = field(default_factory=list, repr=False)
    _slack_since: dict[int, float] = field(default_factory=dict, repr=False)

    def reset(self) -> None:
        self._readings, self._medians, self._slack_since = [], [], {}
        self.tensions_n = self.filtered_n = None

    def update(self, stamp_s: float, current_a, velocity_rad_s, names) -> list[tuple[int, str, str]]:
        """One reading (NaN for a silent motor): a list of ``(row, kind, message)`` for each cable out of bounds."""
        current, velocity = np.asarray(current_a, float), np.asarray(velocity_rad_s, float)
        readings = self._readings
        dt = stamp_s - readings[-1][0] if readings else 0.0
        if dt > self.max_interval_s:  # after a host stall the readings around it say nothing about one instant
            self.reset()
            readings, dt = self._readings, 0.0
        if readings and dt > 0.0:
            self.tensions_n = self.model.between(dt, (readings[-1][3], current), (readings[-1][1], velocity))
        else:
            self.tensions_n = self.model.estimate(current, velocity, np.zeros_like(velocity))
        readings.append((stamp_s, velocity, self.tensions_n, current))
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
