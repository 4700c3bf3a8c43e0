"""Timed motor plans (the content of a trajectory_msgs/JointTrajectory), sampled at the cycle rate.

A plan is a start time and knots ``(t_k, q_k)`` (s from the start, rad per
joint), optionally with velocities ``v_k`` (rad/s) and goal currents (A).
Between knots the position is the cubic Hermite spline through ``(q, v)``
when velocities are given, else linear; the goal current is held from the
last knot passed. Before the start the plan gives nothing; after the last
knot it holds the last knot. The driver samples it at the moment it writes
the goals, so the bus follows the plan's own timing (measured in the tests).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Mapping, Sequence


class PlanError(ValueError):
    """A plan that cannot be executed as given."""


MAX_POINTS = 10_000
"""Most knots a plan may have (a 60 s plan at 10 ms knots is 6000): a bigger message is refused, not queued."""
MAX_DURATION_S = 60.0
"""Longest plan, s: a saccade experiment's plans last well under a second."""

PLAN_STARTS = ("on_time", "unstamped", "late", "stale", "ahead")
"""How a plan's stamped start stands to the driver's clock on arrival (:func:`plan_start`)."""


def plan_start(stamp_s: float, now_s: float, late_tolerance_s: float, max_lead_s: float) -> tuple[float, str]:
    """Where a plan whose ``header.stamp`` is ``stamp_s`` (0: start on arrival) starts, seen at ``now_s``, s.

    Returns ``(start_s, kind)``, ``kind`` one of :data:`PLAN_STARTS`: ``unstamped`` (starts now), ``late``
    (due at or before now, by at most ``late_tolerance_s``: it starts part-way through), ``stale`` (due more
    than ``late_tolerance_s`` ago: a replayed or held-up plan, to be refused), ``ahead`` (due more than
    ``max_lead_s`` after now: a clock mismatch, to be refused), else ``on_time``.
    """
    if stamp_s == 0.0:
        return now_s, "unstamped"
    if stamp_s > now_s + max_lead_s:
        return stamp_s, "ahead"
    if stamp_s < now_s - late_tolerance_s:
        return stamp_s, "stale"
    return stamp_s, "late" if stamp_s <= now_s else "on_time"


@dataclass(frozen=True)
class MotorPlan:
    joint_names: tuple[str, ...]
    start_s: float
    times_s: tuple[float, ...]
    positions_rad: tuple[tuple[float, ...], ...]
    velocities_rad_s: tuple[tuple[float, ...], ...] | None = None
    currents_a: tuple[tuple[float, ...], ...] | None = None

    @classmethod
    def build(cls, joint_names: Sequence[str], start_s: float, times_s: Sequence[float],
              positions_rad: Sequence[Sequence[float]], velocities_rad_s: Sequence[Sequence[float]] | None = None,
              currents_a: Sequence[Sequence[float]] | None = None, known_joints: Sequence[str] = (),
              ramp_from_rad: Mapping[str, float] | None = None) -> "MotorPlan":
        """Validate and freeze a plan; PlanError names the first problem.

        ``ramp_from_rad`` (goal position per joint, rad): where the motors are commanded now. A plan
        whose first point comes after its start then ramps from there, as ROS trajectory controllers
        do: a point at t = 0 with these positions, zero velocities (if the plan has velocities) and
        the first point's currents.
        """
        names = tuple(joint_names)
        if not names or len(set(names)) != len(names):
            raise PlanError(f"joint names must be present and distinct: {names}")
        unknown = [n for n in names if known_joints and n not in known_joints]
        if unknown:
            raise PlanError(f"unknown joint names {unknown} (joints: {tuple(known_joints)})")
        if len(times_s) > MAX_POINTS:
            raise PlanError(f"{len(times_s)} points: at most {MAX_POINTS}")
        times = tuple(float(t) for t in times_s)
        if not times:
            raise PlanError("a plan needs at least one point")
        if not all(math.isfinite(t) and t >= 0.0 for t in times) or any(b <= a for a, b in zip(times, times[1:])):
            raise PlanError(f"time_from_start must be finite, >= 0 and strictly increasing: {times}")
        if not math.isfinite(start_s):
            raise PlanError("start time must be finite")
        if times[-1] > MAX_DURATION_S:
            raise PlanError(f"the plan lasts {times[-1]:g} s: at most {MAX_DURATION_S:g} s")
        if ramp_from_rad is not None and times[0] > 0.0:
            times = (0.0, *times)
            positions_rad = [[ramp_from_rad[n] for n in names], *positions_rad]
            if velocities_rad_s is not None and any(len(row) for row in velocities_rad_s):
                velocities_rad_s = [[0.0] * len(names), *velocities_rad_s]
            if currents_a is not None and len(currents_a):
                currents_a = [currents_a[0], *currents_a]

        def table(rows, what, required):
            if rows is None or (not required and all(len(r) == 0 for r in rows)):
                if required:
                    raise PlanError(f"every point needs {what}")
                return None
            rows = [tuple(float(v) for v in row) for row in rows]
            if len(rows) != len(times) or any(len(row) != len(names) for row in rows):
                raise PlanError(f"every point needs {len(names)} {what}")
            if not all(math.isfinite(v) for row in rows for v in row):
                raise PlanError(f"{what} must be finite")
            return tuple(rows)

        return cls(names, float(start_s), times, table(positions_rad, "positions", True),
                   table(velocities_rad_s, "velocities", False), table(currents_a, "efforts (goal currents)", False))

    @property
    def end_s(self) -> float:
        return self.start_s + self.times_s[-1]

    def sample(self, now_s: float) -> tuple[list[float], list[float] | None] | None:
        """Positions (and goal currents) at ``now_s``; None before the start."""
        t = now_s - self.start_s
        if t < 0.0:
            return None
        times, q = self.times_s, self.positions_rad
        k = bisect.bisect_right(times, t) - 1
        currents = list(self.currents_a[max(k, 0)]) if self.currents_a is not None else None
        if k >= len(times) - 1:
            return list(q[-1]), currents
        if k < 0:  # before a first knot at t_0 > 0 (callers prepend the present goal at t = 0 to ramp)
            return list(q[0]), currents
        h = times[k + 1] - times[k]
        s = (t - times[k]) / h
        if self.velocities_rad_s is None:
            return [a + s * (b - a) for a, b in zip(q[k], q[k + 1])], currents
        v = self.velocities_rad_s
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        return [h00 * a + h10 * h * va + h01 * b + h11 * h * vb
                for a, b, va, vb in zip(q[k], q[k + 1], v[k], v[k + 1])], currents
