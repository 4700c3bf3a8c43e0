"""The calibration schedule cut into driver plans (eye_bringup.calibration_plans, no ROS): the driver, sampling
the plans one after another, commands exactly the schedule, and nothing unsafe is sent."""

import numpy as np
import pytest

from eye_bringup.calibration_plans import APPROACH_LIMIT_RAD, calibration_plans
from eye_calibration.fit import CalibrationError
from eye_calibration.postures import PostureSet, Schedule
from eye_dynamixel_driver.trajectory import MotorPlan

LIMITS = (-1.0, 1.0)
SPEED = 1.2


def _schedule() -> Schedule:
    """Three postures: held 1 s, a ramp through a waypoint, held 0.6 s, a ramp, held 0.6 s (rad, s)."""
    a, b, c = np.full(6, 0.05), np.linspace(-0.1, 0.1, 6), np.linspace(0.2, -0.2, 6)
    times = np.array([0.0, 1.0, 1.1, 1.2, 1.8, 2.1, 2.7])
    knots = np.array([a, a, (a + b) / 2, b, b, c, c])
    postures = PostureSet(np.tile(np.eye(3), (3, 1, 1)), np.zeros((3, 3)), np.array([a, b, c]), np.zeros(3, bool))
    return Schedule(times, knots, np.array([[0.0, 1.0], [1.2, 1.8], [2.1, 2.7]]), postures)


def _driver_goal(plans, t: float) -> np.ndarray:
    """What the driver commands at ``t``: the latest plan sent (each just before it starts) sampled there."""
    current = [p for p in plans if p.start_s <= t][-1]
    plan = MotorPlan.build([f"m{k}" for k in range(6)], current.start_s, current.times_s, current.positions_rad)
    return np.array(plan.sample(t)[0])


def test_the_plans_replay_the_schedule_after_the_lead_in_and_meet_in_holds():
    schedule = _schedule()
    present = schedule.knot_commands_rad[0] - 0.06
    plans = calibration_plans(schedule, present, SPEED, LIMITS)
    lead_in = plans[0].times_s[0]
    assert lead_in == pytest.approx(0.06 / SPEED)
    assert len(plans) == len(schedule.hold_windows_s) + 1
    holds = lead_in + schedule.hold_windows_s
    for before, after, hold in zip(plans[:-1], plans[1:], holds):   # cut in each hold, the goal constant there
        assert before.end_s == pytest.approx(after.start_s)
        assert hold[0] < after.start_s < hold[1]
        np.testing.assert_array_equal(before.positions_rad[-1], after.positions_rad[0])
    for t in np.linspace(lead_in, plans[-1].end_s, 200):
        np.testing.assert_allclose(_driver_goal(plans, t), schedule.goal_at(t - lead_in), atol=1e-12)


def test_a_far_start_or_a_command_beyond_the_motor_limits_is_refused():
    schedule = _schedule()
    with pytest.raises(CalibrationError, match="bring the eye to rest near primary"):
        calibration_plans(schedule, schedule.knot_commands_rad[0] + APPROACH_LIMIT_RAD + 0.01, SPEED, LIMITS)
    with pytest.raises(CalibrationError, match="bring the eye to rest near primary"):
        calibration_plans(schedule, np.full(6, np.nan), SPEED, LIMITS)
    with pytest.raises(CalibrationError, match="leave the motors' limits"):
        calibration_plans(schedule, schedule.knot_commands_rad[0], SPEED, (-0.15, 0.15))
