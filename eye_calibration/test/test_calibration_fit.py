"""The fit recovers a robot from settled postures seen through the sensor models, says what it cannot see, and refuses bad data."""

import dataclasses
import json
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from eye_calibration.cli import EXIT_NOT_CALIBRATED, main
from eye_calibration.fit import (DATA_RANK_TOLERANCE, FRAME_CONSTRAINTS, CalibrationError, StageResult,
                                 StaticResiduals, _forward_difference, _true_change, calibrate, calibration_from,
                                 fit_parameters, identifiability)
from eye_calibration.recording import SettledPosture
from eye_calibration.sensors import (CURRENT_TENSION_SIGMA_N, VISION_POSE_MEAN, VISION_POSE_SIGMA, VisionModel,
                                     friction_tension_n)
from eye_controller.plant_models import PlantModels
from eye_description.calibration import apply_calibration, nominal_calibration
from eye_description.description import load_description
from eye_plant_sim.dynamics import EyeModel
from eye_plant_sim.robot import perturbed_robot
from eye_plant_sim.statics import orientation_from_angles, rest_orientation


@pytest.fixture(scope="module")
def description():
    return load_description()


#: The overlay quantities of the small fit: the cables' and the current sensors' own constants (the geometry, the
#: camera and the panel held exact in the prior and in the truth); the full fit is eye-calibrate run's (README).
SMALL_FIT = ("muscles.spindle_zero_offset", "muscles.stiffness", "muscles.current_to_tension")


def _settled_postures(description, truth, rng, grid_deg=12):
    """What the sensors would report at a grid of postures commanded with the nominal model (no rendering)."""
    plant = PlantModels(description, equilibrium_margin_n=1.5)
    rotations = [orientation_from_angles(*np.radians([h, v, 0.0])) for h in range(-32, 17, grid_deg)
                 for v in range(-16, 33, grid_deg)]
    rotations += [orientation_from_angles(*np.radians([h, v, t])) for h, v, t in
                  ((-16, 0, 6), (0, 8, -6), (8, -8, 6), (-24, 16, -6), (0, 24, 6), (-8, -16, -6))]
    commands = np.array([plant.equilibrium(r).spindle_rad for r in rotations])
    robot = EyeModel.from_description(apply_calibration(description, truth))
    rest, converged = rest_orientation(robot, commands, np.stack([r.as_matrix() for r in rotations]))
    assert np.all(converged)
    tensions = robot.tensions(rest, commands)
    reported, centres = VisionModel(description.camera, description.panel).predict(
        rest, truth.value("camera.mount_rotation"), truth.value("panel.rotation_correction"),
        truth.value("panel.position_correction"))
    pose_noise = VISION_POSE_MEAN + rng.normal(size=(len(rest), 6)) * VISION_POSE_SIGMA
    noise = Rotation.from_rotvec(pose_noise[:, :3]).as_matrix()
    approach = rng.choice([-1.0, 1.0], size=tensions.shape)
    gain = np.asarray(truth.value("muscles.current_to_tension"))
    currents = (tensions + approach * friction_tension_n(description)
                + CURRENT_TENSION_SIGMA_N * rng.normal(size=tensions.shape)) / gain
    return [SettledPosture((0.0, 0.2), u, i, r @ n, c + d, 6, s)
            for u, i, r, n, c, d, s in zip(commands, currents, reported, noise, centres, pose_noise[:, 3:], approach)]


def _only(calibration, names):
    """``calibration`` with every uncertainty outside ``names`` zero (those quantities held)."""
    return calibration.replaced(uncertainties={name: np.zeros_like(sigma) if name not in names else sigma
                                               for name, sigma in calibration.uncertainties.items()})


def _small_fit(description):
    """The small fit's truth (a perturbed robot's SMALL_FIT quantities, the rest nominal), prior and 20 postures."""
    perturbed, _ = perturbed_robot(4, description=description)
    truth = _only(perturbed, SMALL_FIT)
    truth = truth.replaced({name: np.zeros_like(value) for name, value in truth.values.items()
                            if name not in SMALL_FIT and np.ndim(value) and name != "muscles.pretension"})
    prior = _only(nominal_calibration(description), SMALL_FIT)
    return truth, prior, _settled_postures(description, truth, np.random.default_rng(0), grid_deg=16)


def test_the_frames_convention_is_what_the_data_cannot_see(description):
    """Every unknown of the full fit at the truth: the data Jacobian misses exactly the frames' six rotations
    (a common turn of the head points with the panel, of the insertions with the camera mount) and no more
    on this posture set, and the report names what it cannot separate."""
    truth, _ = perturbed_robot(4, description=description)
    postures = _settled_postures(description, truth, np.random.default_rng(0), grid_deg=24)
    prior = nominal_calibration(description)
    parameters = fit_parameters(prior, description, dynamic=False)
    residuals = StaticResiduals(description, postures)
    x = np.array([_true_change(p, truth, prior) / p.sigma for p in parameters])
    vector = lambda xi: residuals.vector(calibration_from(xi, parameters, prior))
    jacobian = _forward_difference(vector, x, vector(x))
    data = jacobian[:-FRAME_CONSTRAINTS]
    singular = np.linalg.svd(data, compute_uv=False)
    assert np.count_nonzero(singular > DATA_RANK_TOLERANCE) <= len(parameters) - FRAME_CONSTRAINTS
    assert np.linalg.matrix_rank(jacobian, tol=DATA_RANK_TOLERANCE) > np.linalg.matrix_rank(data, tol=DATA_RANK_TOLERANCE)
    stage = StageResult(parameters, prior, x, np.linalg.inv(jacobian.T @ jacobian + np.eye(len(x))), jacobian,
                        vector(x), 1.0, True, "", 1, FRAME_CONSTRAINTS)
    report = identifiability(stage)
    assert report["unseen_directions"] >= FRAME_CONSTRAINTS and report["inseparable"]


def test_the_static_fit_recovers_a_perturbed_robot_within_its_intervals(description):
    """A small fit (18 unknowns: per cable zero offset, stiffness, current constant) on 20 postures of a
    perturbed robot."""
    truth, prior, postures = _small_fit(description)
    held_out = np.arange(len(postures)) % 5 == 4
    result = calibrate(description, prior, postures, [], held_out, "test", "test", truth=truth,
                       min_postures=len(postures) - np.count_nonzero(held_out))
    rows = result.report["static"]["parameters"]
    identified = [row for row in rows if row["identified"] and "truth_in_interval" in row]
    # Most of the 18 robot constants are identified and their 95 % intervals hold the truth: 80 % of a
    # dozen or more allows for the binomial spread of 95 % intervals and the fit's nonlinearity.
    assert len(identified) >= 12
    assert np.mean([row["truth_in_interval"] for row in identified]) >= 0.8
    # Held-out postures: the calibrated model explains the vision within its noise; the nominal one does not.
    held = result.report["held_out_residuals"]
    assert held["calibrated"]["vision_rms_deg"] < 2.5 * math.degrees(np.max(VISION_POSE_SIGMA[:3]))
    assert held["nominal"]["vision_rms_deg"] > 5 * held["calibrated"]["vision_rms_deg"]
    # The calibrated model knows far better than the nominal one where its commands put the real eye.
    believed = EyeModel.from_description(apply_calibration(description, result.calibration))
    robot = EyeModel.from_description(apply_calibration(description, truth))
    nominal = EyeModel.from_description(description)
    commands = np.array([p.spindle_rad for p in postures])
    start = np.stack([p.vision_rotation for p in postures])
    true_rest, _ = rest_orientation(robot, commands, start)

    def statics_error_deg(model):
        rest, _ = rest_orientation(model, commands, start)
        return np.degrees(Rotation.from_matrix(np.swapaxes(rest, -1, -2) @ true_rest).magnitude())

    assert np.median(statics_error_deg(believed)) < np.median(statics_error_deg(nominal)) / 3
    # The overlay states posterior uncertainties, smaller than the priors where identified.
    stiffness_sigma = result.calibration.uncertainties["muscles.stiffness"]
    assert np.all(stiffness_sigma < prior.uncertainties["muscles.stiffness"])


def test_a_reading_whose_friction_is_against_its_approach_is_taken_as_unknown(description):
    """A motor whose friction at rest sits on the side opposite its last motion reads 2 τc/r_s (2.6 N) off the
    model, 37 σ of the register's resolution: the fit takes that one reading's approach as unknown (σ τc/r_s) and
    the tensions' reduced χ² stays that of the register's resolution, where one such reading among 120 would
    make it 12 (measured with the release switched off)."""
    truth, prior, postures = _small_fit(description)
    flipped = postures[3]
    band = 2 * friction_tension_n(description) / np.asarray(truth.value("muscles.current_to_tension"))[2]
    current = flipped.current_a.copy()
    current[2] -= flipped.approach[2] * band            # friction on the other side: the reading is 2 τc/r_s off
    postures[3] = dataclasses.replace(flipped, current_a=current)
    held_out = np.zeros(len(postures), dtype=bool)
    result = calibrate(description, prior, postures, [], held_out, "test", "test", truth=truth,
                       min_postures=len(postures))
    assert result.report["static"]["readings_with_friction_against_approach"] == 1
    assert result.report["variance_components"]["tension"][0] < 2.0
    identified = [row for row in result.report["static"]["parameters"]
                  if row["identified"] and "truth_in_interval" in row]
    assert len(identified) >= 12 and np.mean([row["truth_in_interval"] for row in identified]) >= 0.8


def test_too_few_postures_are_refused(description):
    truth, _ = perturbed_robot(4, description=description)
    postures = _settled_postures(description, truth, np.random.default_rng(1))[:10]
    with pytest.raises(CalibrationError, match="too few"):
        calibrate(description, nominal_calibration(description), postures, [], np.zeros(10, dtype=bool), "t", "t")


def test_a_calibration_that_cannot_be_done_says_so_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "calibration.yaml"
    assert main(["fit", str(tmp_path / "no_such_bag"), "--out", str(out), "--json"]) == EXIT_NOT_CALIBRATED
    result = json.loads(capsys.readouterr().out)
    assert result["converged"] is False and "cannot open the bag" in result["error"]
    assert not out.exists()
