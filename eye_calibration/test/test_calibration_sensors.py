"""The calibration's sensor models against what the sensors do: the vision pipeline on rendered frames, the XM430 model's friction."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from eye_calibration.postures import PostureSet, PostureSetConfig, approach_signs, believed_plant, schedule
from eye_calibration.recording import ExtractionConfig, Recording, extract
from eye_calibration.sensors import (CURRENT_TENSION_SIGMA_N, VISION_CORRELATION_DEG, VISION_POSE_SIGMA,
                                     VISION_SHARED_FRACTION, VisionModel, camera_in_panel,
                                     friction_tension_n, tension_from_current)
from eye_calibration.vision_noise import measure
from eye_description.calibration import apply_calibration, nominal_calibration
from eye_description.description import load_description
from eye_plant_sim.eye_camera import EyeCamera
from eye_plant_sim.motor import MotorBank, OperatingMode
from eye_plant_sim.statics import orientation_from_angles
from eye_vision.markers import MarkerOrientation


@pytest.fixture(scope="module")
def description():
    return load_description()


def test_vision_model_predicts_the_pipeline_on_a_robot_whose_camera_and_panel_are_off(description):
    """The free-pose marker estimator, assuming the nominal camera and panel, reports what VisionModel says."""
    mount, turn, shift = np.radians([0.4, -0.3, 0.5]), np.radians([0.8, 1.0, -0.6]), np.array([0.004, -0.003, 0.005])
    robot = apply_calibration(description, nominal_calibration(description).replaced(
        {"camera.mount_rotation": mount, "panel.rotation_correction": turn, "panel.position_correction": shift}))
    camera = EyeCamera(robot.camera, robot.panel, noise_sigma=2.0, blur_px=0.7, supersample=1, seed=3)
    estimator = MarkerOrientation(description.camera.camera_matrix, description.camera.distortion, description.panel,
                                  description.camera.R_eye_camera, description.camera.t_eye_camera, fixed_centre=False)
    model = VisionModel(description.camera, description.panel)
    rotations = [orientation_from_angles(*np.radians(a)) for a in ((0, 0, 0), (-25, 15, 4))]
    reported, centres = model.predict(np.stack([r.as_matrix() for r in rotations]), mount, turn, shift)
    for rotation, predicted, centre in zip(rotations, reported, centres):
        estimate = estimator.estimate(camera.render(rotation))
        assert estimate is not None
        bias = Rotation.from_matrix(rotation.as_matrix().T @ estimate.rotation.as_matrix()).magnitude()
        error = Rotation.from_matrix(predicted.T @ estimate.rotation.as_matrix()).as_rotvec()
        assert math.degrees(bias) > 0.5                      # the errors matter ...
        assert np.all(np.abs(error) < 4 * VISION_POSE_SIGMA[:3])      # ... and the model explains them
        assert np.linalg.norm(camera_in_panel(estimate.R_camera_panel, estimate.t_camera_panel) - centre) < 0.5e-3


def test_the_free_pose_error_is_one_error_in_rotation_and_centre_shared_by_nearby_views(description):
    """Measured over the posture set on the nominal robot (eye-calibrate vision-noise, single frames): the stated
    mean and standard deviations explain the free pose's errors; postures share them as vision_view_correlation
    says for their separation; and the rotation's error about the eye's y and z follows the camera centre's
    along the panel's x and y (a turn of the camera and a shift across the view move the image almost alike:
    the coupling the fit leaves out of its weights, sensors module doc)."""
    measured = measure(description, frames=1)
    correlation = np.array(measured["correlation"])
    assert correlation[1, 4] > 0.8 and correlation[2, 3] > 0.8
    # Once the centre's error is known, the rotation's about y and z is less than half of what it is alone.
    given = np.array(measured["rotation_sd_given_centre_deg"])
    assert np.all(given[1:] < np.array(measured["sd_deg_mm"])[1:3] / 2)
    assert 0.5 < measured["stated_variance_mean_square"] < 2.0
    # Nearby views share about a third, within 13° about a fifth, beyond 25° nothing: averaging nearby
    # postures does not shrink it.
    assert measured["shared_fraction"] == pytest.approx(VISION_SHARED_FRACTION, abs=0.1)
    assert VISION_CORRELATION_DEG / 2 < measured["correlation_length_deg"] < 2 * VISION_CORRELATION_DEG
    for band in measured["shared_by_separation"]:
        assert band["pairs"] > 100
        assert band["measured"] == pytest.approx(band["stated"], abs=0.1)
    assert measured["shared_by_separation"][0]["stated"] > 0.1


@pytest.mark.parametrize("approach", [1.0, -1.0])
def test_a_motor_at_rest_holds_its_load_with_the_friction_against_its_last_motion(description, approach):
    """XM430 model (position mode): c·i − s·τc/r_s is the cable's tension within the stated σ."""
    motor, r_s = description.motor, description.cables.spindle_radius_m
    tension = 3.0
    bank = MotorBank(motor, 1, initial_position_rad=-0.2 * approach)
    for _ in range(600):                                    # approach the goal 0 from below (+) or above (−)
        bank.step(1e-3, mode=OperatingMode.POSITION, torque_enabled=True, goal_position_rad=0.0,
                  load_torque_nm=tension * r_s)
    assert abs(bank.velocity_rad_s[0]) < 1e-6
    gain = motor.torque_constant_n_m_per_a / r_s
    read = tension_from_current(description, [gain], bank.current_a, [approach])[0]
    assert read == pytest.approx(tension, abs=CURRENT_TENSION_SIGMA_N)
    # Ignoring the friction's direction would be off by its whole band, 1.3 N.
    assert abs(gain * bank.current_a[0] - tension) == pytest.approx(friction_tension_n(description), rel=0.2)


def _recording(drift_second_hold: bool):
    """Three holds of 0.7 s joined by 0.2 s ramps, at 200 Hz, with 30 Hz vision."""
    times = np.round(np.arange(0.0, 2.5, 0.005), 3)
    spindle = np.interp(times, [0.0, 0.7, 0.9, 1.6, 1.8, 2.5], [0.0, 0.0, 0.1, 0.1, 0.05, 0.05])
    positions = np.column_stack([spindle * (m + 1) for m in range(6)])
    vision_times = np.round(np.arange(0.0, 2.5, 1 / 30), 3)
    angle = np.interp(vision_times, [0.0, 0.7, 0.9, 1.6, 1.8, 2.5], [0.0, 0.0, 0.1, 0.1, 0.05, 0.05])
    if drift_second_hold:
        angle = angle + np.where((vision_times > 0.9) & (vision_times < 1.6), 0.02 * (vision_times - 0.9), 0.0)
    rotations = Rotation.from_rotvec(np.column_stack([np.zeros_like(angle), angle, np.zeros_like(angle)])).as_matrix()
    return Recording(times, positions, np.full_like(positions, 0.03), vision_times, rotations,
                     np.zeros((len(vision_times), 3)))


def test_settled_postures_and_their_approach_are_found_in_the_data():
    pulse = 2 * math.pi / 4096
    config = ExtractionConfig()
    postures, transients = extract(_recording(False), pulse, config)
    assert len(postures) == 3 and len(transients) == 2
    np.testing.assert_array_equal(postures[1].approach, np.ones(6))     # wound in to the second hold
    np.testing.assert_array_equal(postures[2].approach, -np.ones(6))    # unwound to the third
    np.testing.assert_array_equal(postures[0].approach, np.zeros(6))    # never moved: unknown
    assert postures[1].frames >= 3 and postures[1].window_s[1] == pytest.approx(1.6 - config.end_trim_s, abs=0.01)
    # The window ends before the next move begins (at 1.6 s), where the current already answers it.


def test_a_posture_whose_eye_still_moves_is_not_taken_as_settled():
    pulse = 2 * math.pi / 4096
    postures, _ = extract(_recording(True), pulse, ExtractionConfig())
    assert len(postures) == 2


def test_the_schedule_enters_every_hold_from_its_side_so_the_friction_and_the_encoder_agree(description):
    """Three holds (a posture, its co-contracted twin, a posture one pulse away), six loaded XM430 models driven
    by the schedule's goals in whole pulses: every motor slides into every hold from the side the schedule chose
    (+ for a first hold, − for a twin), far enough for the encoder to see it, and stops with its friction at that
    side's limit of the band, ``c·i − t = s·τc/r_s``, also where the goal moved by one pulse or none (the servo's
    band is about ±0.9 pulse: without the approach those motors would not move at all)."""
    plant = believed_plant(description, nominal_calibration(description))
    pulse = description.motor.rad_per_pulse
    commands = np.array([[0.0] * 6, [0.15] * 6, [0.15 + pulse * s for s in (1, -1, 1, -1, 0, 1)]])
    postures = PostureSet(np.repeat(np.eye(3)[None], 3, axis=0), np.zeros((3, 3)), commands,
                          np.array([False, True, False]))
    plan = schedule(plant, postures, PostureSetConfig(first_hold_s=0.05))     # the first hold is not looked at
    tensions = np.array([2.0, 3.0, 4.0, 5.0, 6.0, 7.0])
    r_s = description.cables.spindle_radius_m
    bank = MotorBank(description.motor, 6, initial_position_rad=commands[0])
    times = np.arange(0.0, plan.duration_s, 1e-3)
    goals = np.round(plan.goal_at(times) / pulse) * pulse
    positions, currents = np.empty_like(goals), np.empty_like(goals)
    for k, goal in enumerate(goals):
        bank.step(1e-3, mode=OperatingMode.POSITION, torque_enabled=True, goal_position_rad=goal,
                  load_torque_nm=tensions * r_s)
        positions[k], currents[k] = np.round(bank.position_rad / pulse) * pulse, bank.current_a
    driver = slice(0, None, 5)                                     # 200 Hz
    vision_times = np.arange(0.0, plan.duration_s, 1 / 30)
    recording = Recording(times[driver], positions[driver], currents[driver], vision_times,
                          np.repeat(np.eye(3)[None], len(vision_times), axis=0), np.zeros((len(vision_times), 3)))
    found, _ = extract(recording, pulse)
    assert len(found) == 2
    gain = description.motor.torque_constant_n_m_per_a / r_s
    for posture, sign in zip(found, approach_signs(postures)[1:]):
        np.testing.assert_array_equal(posture.approach, np.full(6, sign))
        read = tension_from_current(description, np.full(6, gain), posture.current_a, posture.approach)
        assert np.all(np.abs(read - tensions) < CURRENT_TENSION_SIGMA_N)
