"""Paper 003's behaviour: agonist/antagonist motor steps with the XM430s in the loop (Fig. 7, §VII)."""

import numpy as np
import pytest

from eye_description.description import load_description
from eye_plant_sim.dynamics import EyeModel
from eye_plant_sim.experiments import CoupledPlant, step_response
from eye_plant_sim.motor import OperatingMode
from eye_plant_sim.statics import solve_equilibrium


@pytest.fixture(scope="module")
def description():
    return load_description(with_camera=False)


@pytest.fixture(scope="module")
def responses(description):
    model = EyeModel.from_description(description)
    return {(axis, step): step_response(model, description.motor, axis, step, duration_s=0.5)
            for axis in ("horizontal", "vertical") for step in (10.0, 20.0, -10.0)}


def test_tuned_steps_rise_in_tens_of_ms_without_overshoot(responses):
    """A tuned value, not a prediction: eye.yaml's cable stiffness was chosen so that these steps show no
    overshoot and rise in tens of ms (paper 003 Fig. 7 gives no numbers; 55-70 ms here). The test holds
    the model to that tuning; the sign of each response is physics (agonist wins)."""
    for key, response in responses.items():
        assert response.overshoot_pct < 2.0, key
        assert 10.0 <= response.rise_time_ms <= 80.0, key
        assert np.sign(response.final_deg) == np.sign(key[1]), key


def test_response_is_nonlinear_in_amplitude_and_direction_dependent(responses):
    for axis in ("horizontal", "vertical"):
        small, large, negative = (responses[(axis, s)].final_deg for s in (10.0, 20.0, -10.0))
        assert abs(large / small - 2.0) > 0.01        # not linearly scaled
        assert abs(abs(negative) / small - 1.0) > 0.005  # asymmetric insertions: direction matters
    # The same motor rotation moves the eye more horizontally than vertically.
    for step in (10.0, 20.0, -10.0):
        assert abs(responses[("horizontal", step)].final_deg) > 1.2 * abs(responses[("vertical", step)].final_deg)


def test_cables_stay_taut_during_the_steps(description, responses):
    for response in responses.values():
        assert response.min_tension_n > description.cables.min_tension_n


def test_an_unfollowable_motor_command_is_not_followed_by_the_eye(description):
    """A 90 deg spindle step asked in 1 ms takes the XM430 at least 90 deg / 77 rpm; so does the eye."""
    model = EyeModel.from_description(description)
    start = solve_equilibrium(model, np.eye(3))
    goal = start.spindle_rad.copy()
    goal[0] += np.radians(45.0)
    goal[1] -= np.radians(45.0)
    plant = CoupledPlant(model, description.motor, start.rotation, start.spindle_rad)
    moved_in_10ms = None
    for index in range(100):
        plant.step(1e-3, mode=OperatingMode.POSITION, goal_position_rad=goal)
        # The winding agonist works against its cable: never faster than the no-load speed. The unwinding
        # antagonist is helped by its cable's pull, which may carry it a hair beyond (as on the real motor).
        assert plant.motors.velocity_rad_s[0] <= description.motor.no_load_speed_rad_s * (1 + 1e-9)
        assert np.abs(plant.motors.velocity_rad_s).max() <= description.motor.no_load_speed_rad_s * 1.01
        if index == 9:
            moved_in_10ms = plant.motors.position_rad[0] - start.spindle_rad[0]
    assert moved_in_10ms <= description.motor.no_load_speed_rad_s * 0.010 + 1e-9
