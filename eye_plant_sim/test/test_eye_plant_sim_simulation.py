"""PlantSimulation between motor reports: interpolated between reports, extrapolated with the velocity after."""

import numpy as np
import pytest

from eye_description.description import load_description
from eye_description.frames import MUSCLES
from eye_plant_sim.dynamics import EyeModel, SingleEyeStepper
from eye_plant_sim.simulation import MAX_EXTRAPOLATION_S, REPORT_HISTORY, PlantSimulation

# A horizontal pull: MR winds and LR unwinds at 4 rad/s (half the XM430's no-load speed).
SPINDLE_VELOCITY = np.array([4.0, -4.0, 0.0, 0.0, 0.0, 0.0])


@pytest.fixture(scope="module")
def description():
    return load_description(with_camera=False)


def _reports(simulation, report_period_s, duration_s, velocities=True):
    """Report a spindle ramp every ``report_period_s`` (positions, and velocities if asked) and advance."""
    rest = simulation.spindle_rad.copy()
    for t in np.arange(0.0, duration_s, report_period_s):
        velocity = SPINDLE_VELOCITY.tolist() if velocities else []
        assert simulation.apply_motor_state(MUSCLES, rest + SPINDLE_VELOCITY * t, t, velocity) is None
        simulation.advance(t + report_period_s)
    return rest


def test_reports_with_velocities_drive_the_eye_as_the_continuous_ramp_does(description):
    # 200 Hz reports of a ramp and the ramp itself at every 1 ms physics step are the same input.
    simulation = PlantSimulation(description)
    start_rotation, rest = simulation.rotation.copy(), simulation.spindle_rad.copy()
    _reports(simulation, 0.005, 0.05)
    stepper = SingleEyeStepper(EyeModel.from_description(description))
    midpoints = (np.arange(50) + 0.5) * 1e-3
    truth, _ = stepper.advance(start_rotation, np.zeros(3), rest + midpoints[:, None] * SPINDLE_VELOCITY, 1e-3, 50)
    np.testing.assert_allclose(simulation.rotation, truth, atol=1e-12)


def test_after_a_stall_the_past_is_integrated_with_the_angles_the_motors_had_then(description):
    # The node stalls for 50 ms: ten reports of the ramp arrive, then one advance over all of it.
    simulation = PlantSimulation(description)
    start_rotation, rest = simulation.rotation.copy(), simulation.spindle_rad.copy()
    for t in np.arange(0.0, 0.05, 0.005):
        simulation.apply_motor_state(MUSCLES, rest + SPINDLE_VELOCITY * t, t, SPINDLE_VELOCITY.tolist())
    assert simulation.advance(0.05) == 50
    stepper = SingleEyeStepper(EyeModel.from_description(description))
    midpoints = (np.arange(50) + 0.5) * 1e-3
    truth, _ = stepper.advance(start_rotation, np.zeros(3), rest + midpoints[:, None] * SPINDLE_VELOCITY, 1e-3, 50)
    np.testing.assert_allclose(simulation.rotation, truth, atol=1e-12)


def test_positions_alone_are_held_and_shake_the_eye(description):
    # Without velocities the reports are steps (zero-order hold): the eye lags the ramp by about
    # half a report period instead.
    held, smooth = PlantSimulation(description), PlantSimulation(description)
    _reports(held, 0.005, 0.05, velocities=False)
    _reports(smooth, 0.005, 0.05)
    angle = lambda s: np.degrees(np.arccos(np.clip((np.trace(s.rotation) - 1) / 2, -1, 1)))
    assert angle(held) < angle(smooth)
    assert abs(held.spindle_at(0.0475)[0] - held.spindle_rad[0]) == 0.0


def test_the_hold_stops_when_the_reports_stop(description):
    simulation = PlantSimulation(description)
    rest = simulation.spindle_rad.copy()
    simulation.apply_motor_state(MUSCLES, rest, 0.0, SPINDLE_VELOCITY.tolist())
    late = simulation.spindle_at(np.array([0.01, MAX_EXTRAPOLATION_S, 0.5]))
    np.testing.assert_allclose(late[0], rest + 0.01 * SPINDLE_VELOCITY)
    np.testing.assert_allclose(late[1], late[2])                  # held beyond the last report's reach
    assert simulation.apply_motor_state(MUSCLES, rest, 0.1, [0.0] * 5).startswith("wrong_count")
    assert simulation.apply_motor_state(MUSCLES, rest, 0.1, [np.nan] * 6).startswith("non_finite")


def test_the_last_report_history_is_kept_and_interpolated(description):
    # Many more reports than are kept (a ramp, one every 5 ms): inside the kept ones the ramp is exact;
    # before the oldest kept one the angles are that report's.
    simulation = PlantSimulation(description)
    rest = simulation.spindle_rad.copy()
    times = np.arange(3 * REPORT_HISTORY + 7) * 0.005
    for t in times:
        assert simulation.apply_motor_state(MUSCLES, rest + SPINDLE_VELOCITY * t, t, SPINDLE_VELOCITY.tolist()) is None
    assert simulation.apply_motor_state(MUSCLES, rest + SPINDLE_VELOCITY * times[-1], times[-1],
                                        SPINDLE_VELOCITY.tolist()) is None        # a repeated stamp replaces
    oldest = times[-REPORT_HISTORY]
    inside = np.linspace(oldest, times[-1], 41)
    np.testing.assert_allclose(simulation.spindle_at(inside), rest + inside[:, None] * SPINDLE_VELOCITY, atol=1e-12)
    np.testing.assert_allclose(simulation.spindle_at(oldest - 0.1), rest + oldest * SPINDLE_VELOCITY, atol=1e-12)
