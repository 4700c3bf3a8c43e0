"""Gaze stabilisation (eye_controller.vor): the VOR on a robot that is not the controller's model.

The robot has stiffer cables and a heavier globe than the controller's description
(:func:`eye_controller.vor.robot_description`), its head IMU the BMI088's drawn errors (bias, scale,
misalignment, noise), and its head is driven through the neck by torques, not moved ideally.
"""

import json
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from eye_controller.plant_models import PlantModels
from eye_controller.vor import GazeStabilizer, VorConfig, lead_coefficients
from eye_description.description import load_description


@pytest.fixture(scope="module")
def plant():
    return PlantModels(load_description(with_camera=False))


def test_the_lead_inverts_the_servos_and_the_eye(plant):
    """The first-order lead is the servos' lag plus the eye's own delay (its damped ~10 Hz mode on the
    cables, 2ζ/ωₙ ≈ 24 ms from the linear model's poles), and the second-order term is positive."""
    first, second = lead_coefficients(plant)
    assert plant.servo_lag_s + 0.010 < first < plant.servo_lag_s + 0.045
    assert 0.0 < second < first ** 2


def test_vor_gain_and_phase_on_a_driven_head_match_the_human_reflex(capsys):
    """At 4 Hz, where the servos' and the eye's lags matter most (one cycle after half a cycle's
    transient; eye-plan vor gives the others), the reflex's gain is within the human 0.9–1.0 band widened
    by 0.05 (the fit over one cycle of a driven, noisy robot), its phase within 10°, and the gaze in the
    world moves by less than a fifth of the head's swing."""
    from eye_controller.cli import main

    assert main(["vor", "--freq", "4", "--cycles", "1", "--json"]) == 0      # eye-plan vor --json, in process
    lines = [line for line in capsys.readouterr().out.splitlines() if line.strip()]
    assert len(lines) == 1
    report = json.loads(lines[0])
    assert report["human_gain_range"] == [0.9, 1.0]
    for entry in report["frequencies"]:
        assert 0.85 <= entry["gain"] <= 1.05, entry
        assert abs(entry["phase_deg"]) <= 10.0, entry
        assert entry["head_amplitude_deg"] > 4.0
        assert entry["gaze_error_max_deg"] < 0.2 * entry["head_amplitude_deg"], entry
        assert entry["outside_workspace"] == 0


def test_a_gaze_outside_the_workspace_holds_the_last_command_and_is_counted(plant):
    start = plant.equilibrium(Rotation.identity())
    stabilizer = GazeStabilizer(plant, VorConfig(control_period_s=0.005, lead_s=0.0, lead2_s2=0.0))
    stabilizer.start(np.eye(3), start.command)
    # A head turning at 2000 °/s for 0.1 s: 200°, far beyond any no-slack orientation of the eye.
    commands = [stabilizer.update([0.0, 0.0, math.radians(2000.0)]) for _ in range(20)]
    assert stabilizer.counters.outside_workspace > 0
    steps = np.abs(np.diff(np.vstack([start.command, *commands]), axis=0))
    assert np.all(steps <= stabilizer.max_step_rad + 1e-12)          # never faster than the saccades' limit
    assert stabilizer.counters.speed_limited > 0


def test_the_head_gyros_bias_is_calibrated_away(plant):
    start = plant.equilibrium(Rotation.identity())
    stabilizer = GazeStabilizer(plant, VorConfig(lead_s=0.0, lead2_s2=0.0))
    bias = np.array([0.01, -0.015, 0.017])
    stabilizer.calibrate(bias + np.random.default_rng(0).normal(0.0, 1e-4, (200, 3)))
    stabilizer.start(np.eye(3), start.command)
    for _ in range(100):
        command = stabilizer.update(bias)
    np.testing.assert_allclose(command, start.command, atol=1e-4)
    with pytest.raises(ValueError, match="lead_s"):
        VorConfig(lead_s=-1.0)


def test_a_world_saccade_follows_the_main_sequence_in_the_world_while_the_head_turns(plant):
    """The mechanics of GazeStabilizer.saccade_to: the held world gaze turns from the present line of sight
    to the world direction asked for along a minimum-jerk profile of the main sequence's duration
    (D = 2.2 ms/deg A + 21 ms) at every control period (a lead of 0 here), and then points exactly
    there; the commands are the exact equilibrium of that world gaze seen from the turning head."""
    from eye_controller.vor import MAIN_SEQUENCE_INTERCEPT_S, MAIN_SEQUENCE_S_PER_DEG
    from eye_plant_sim import so3

    config = VorConfig(lead_s=0.0, lead2_s2=0.0, speed_fraction=1.0)
    stabilizer = GazeStabilizer(plant, config)
    stabilizer.start(np.eye(3), plant.equilibrium(Rotation.identity()).command)
    target = Rotation.from_euler("zy", [10.0, -5.0], degrees=True).apply([1.0, 0.0, 0.0])   # 10 deg left, 5 up
    amplitude = stabilizer.saccade_to(target)
    assert math.degrees(amplitude) == pytest.approx(math.degrees(math.acos(target[0])), abs=1e-9)
    duration = MAIN_SEQUENCE_S_PER_DEG * math.degrees(amplitude) + MAIN_SEQUENCE_INTERCEPT_S
    periods = int(round(duration / config.control_period_s))
    head_rate = np.array([0.0, 0.0, math.radians(20.0)])     # the head turning at 20 deg/s meanwhile
    turned = []
    for period in range(periods + 40):
        command = stabilizer.update(head_rate)
        turned.append(math.acos(min(1.0, float(stabilizer.gaze_world[:, 0] @ [1.0, 0.0, 0.0]))) / amplitude)
    f = np.minimum(1.0, (np.arange(1, periods + 41) * config.control_period_s) / duration)
    np.testing.assert_allclose(turned, 10 * f ** 3 - 15 * f ** 4 + 6 * f ** 5, atol=1e-9)
    np.testing.assert_allclose(stabilizer.gaze_world[:, 0], target, atol=1e-12)
    expected = plant.equilibrium(Rotation.from_matrix(stabilizer.head_world.T @ stabilizer.gaze_world),
                                 check_stability=False).command
    np.testing.assert_allclose(command, expected, atol=1e-9)
    with pytest.raises(ValueError):
        stabilizer.saccade_to([0.0, 0.0, 0.0])


def test_a_saccade_on_a_moving_head_lands_on_the_world_target_on_the_fused_orientation():
    """Issue 13: on the robot that differs from the model, the head swinging 5 deg at 1 Hz, the eye's
    orientation the gyros fused with delayed vision: an 11 deg saccade to a world direction lands within
    0.5 deg of it (true and fused line of sight, a chosen bound: the reflex's own error at 1 Hz is
    0.2 deg RMS) and stays there while the head goes on turning."""
    from eye_controller.vor import world_saccade_experiment

    report = world_saccade_experiment((10.0, 5.0), hold_s=0.4, rest_s=0.3, saccade_after_s=0.2)
    assert report["landing_time_ms"] is not None and report["landing_time_ms"] < 250.0
    assert report["world_error_true_max_deg"] < 0.5 and report["world_error_fused_max_deg"] < 0.5
    assert report["outside_workspace"] == 0
