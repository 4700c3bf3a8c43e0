"""The calibration's schedule as timed motor plans for the driver (no rclpy): what ``eye-calibrate-graph`` sends.

The posture set and its schedule are :mod:`eye_calibration.postures`'s. Through the graph the
robot starts wherever its driver holds it, so the schedule here begins at the believed model's
**primary position** (:func:`calibration_schedule`: its equilibrium is put before the grid, held
``first_hold_s``, and the move from it to the grid's first posture follows the model's
equilibria like every other move). :func:`calibration_plans` then

- leads in from the motors' present positions to the primary command in a straight line at the
  schedule's spindle speed: only from within :data:`APPROACH_LIMIT_RAD` of it (the eye at rest near
  primary position; anything else is refused, since a long straight move in motor space is no
  equilibrium path);
- cuts the schedule into one plan per posture, each from the middle of one hold to the middle of
  the next (:class:`TimedPlan`). A plan replaces the driver's previous one when it arrives
  (``eye/motor_trajectory``), so each is sent shortly before its start, while the goal it replaces
  is held constant;
- refuses (:class:`~eye_calibration.fit.CalibrationError`) any knot outside the motors' position
  limits, or a plan the driver would refuse (:data:`eye_dynamixel_driver.trajectory.MAX_DURATION_S`,
  ``MAX_POINTS``), before anything is sent.

Times are s from the calibration's start, positions rad, in :data:`eye_description.frames.MUSCLES` order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from eye_calibration.fit import CalibrationError
from eye_calibration.postures import PostureSet, PostureSetConfig, Schedule, believed_plant, posture_set, schedule
from eye_description.calibration import Calibration
from eye_description.description import EyeDescription
from eye_dynamixel_driver.trajectory import MAX_DURATION_S, MAX_POINTS

#: Farthest any motor may be from the primary command when the calibration starts, rad: 8.6° of
#: spindle. The sim's fake motors start at 0 rad, within 0.08 rad of the nominal primary command.
APPROACH_LIMIT_RAD = 0.15


@dataclass(frozen=True)
class TimedPlan:
    """One plan for the driver: knots ``times_s`` (K,) after ``start_s`` (s) and ``positions_rad`` (K, 6)."""

    start_s: float
    times_s: np.ndarray
    positions_rad: np.ndarray

    @property
    def end_s(self) -> float:
        return self.start_s + float(self.times_s[-1])


def calibration_schedule(nominal: EyeDescription, prior: Calibration,
                         config: PostureSetConfig = PostureSetConfig()) -> Schedule:
    """The schedule of ``prior``'s posture set (``prior`` applied to ``nominal``: the believed model), starting
    with the believed primary position's equilibrium (module doc)."""
    plant = believed_plant(nominal, prior, config)
    primary = plant.equilibrium(Rotation.identity())
    if not primary.feasible:
        raise CalibrationError(f"the believed model has no safe equilibrium at primary position: {primary.reason}")
    grid = posture_set(nominal, prior, config)
    postures = PostureSet(np.concatenate([np.eye(3)[None], grid.rotations]),
                          np.concatenate([np.zeros((1, 3)), grid.angles_deg]),
                          np.concatenate([primary.command[None], grid.commands]),
                          np.concatenate([[False], grid.cocontracted]))
    return schedule(plant, postures, config)


def calibration_plans(plan: Schedule, present_rad: np.ndarray, move_speed_rad_s: float,
                      position_limits_rad: tuple[float, float]) -> list[TimedPlan]:
    """The lead-in from ``present_rad`` and ``plan`` cut at its holds' middles, as driver plans (module doc).

    The first plan's first knot comes after its start: the driver ramps to it from the goal it holds
    (``MotorPlan.build``'s ``ramp_from_rad``), which the present positions stand for.
    """
    present = np.asarray(present_rad, dtype=float)
    first = plan.knot_commands_rad[0]
    distance = float(np.max(np.abs(first - present)))
    if not np.all(np.isfinite(present)) or distance > APPROACH_LIMIT_RAD:
        raise CalibrationError(f"the motors are {distance:.3f} rad from the primary position's command (at most "
                               f"{APPROACH_LIMIT_RAD} rad): bring the eye to rest near primary position first")
    lead_in_s = max(distance / move_speed_rad_s, 1e-3)
    times, commands = lead_in_s + plan.knot_times_s, plan.knot_commands_rad
    low, high = position_limits_rad
    outside = np.flatnonzero(np.any((commands < low) | (commands > high), axis=1))
    if outside.size:
        raise CalibrationError(f"{outside.size} knots of the schedule leave the motors' limits [{low:.3f}, "
                               f"{high:.3f}] rad (first at t = {times[outside[0]]:.2f} s): nothing sent")
    cuts = np.concatenate([[0.0], lead_in_s + plan.hold_windows_s.mean(axis=1), [times[-1]]])
    plans = []
    for start, end in zip(cuts[:-1], cuts[1:]):
        inside = (times > start) & (times < end)
        knots = np.concatenate([[start] if start > 0.0 else [], times[inside], [end]])
        positions = np.stack([np.interp(knots, times, commands[:, m]) for m in range(commands.shape[1])], axis=-1)
        if knots[-1] - start > MAX_DURATION_S or len(knots) > MAX_POINTS:
            raise CalibrationError(f"a plan of {knots[-1] - start:.1f} s and {len(knots)} knots from t = {start:.2f} s "
                                   f"exceeds the driver's {MAX_DURATION_S:g} s or {MAX_POINTS} knots")
        plans.append(TimedPlan(float(start), knots - start, positions))
    return plans
