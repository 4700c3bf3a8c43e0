"""The fit recovers a robot from settled postures seen through the sensor models, says what it cannot see, and refuses bad data."""

import json
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from eye_calibration.cli import EXIT_NOT_CALIBRATED, main
from eye_calibration.fit import FRAME_CONSTRAINTS, CalibrationError, calibrate
from eye_calibration.recording import SettledPosture
from eye_calibration.sensors import (CURRENT_TENSION_SIGMA_N, VISION_POSITION_SIGMA_M, VISION_ROTATION_SIGMA_RAD,
                                     VisionModel, friction_tension_n)
from eye_controller.plant_models import PlantModels
from eye_description.calibration import apply_calibration, nominal_calibration
from eye_description.description import load_description
from eye_plant_sim.dynamics import EyeModel
from eye_plant_sim.robot import perturbed_robot
from eye_plant_sim.statics import orientation_from_angles, rest_orientation


@pytest.fixture(scope="module")
def description():
    return load_description()


def _settled_postures(description, truth, rng):
    """What the sensors would report at a grid of postures commanded with the nominal model (no rendering)."""
    plant = PlantModels(description, equilibrium_margin_n=1.5)
    rotations = [orientation_from_angles(*np.radians([h, v, 0.0])) for h in range(-32, 17, 12)
                 for v in range(-16, 33, 12)]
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
    noise = Rotation.from_rotvec(rng.normal(size=(len(rest), 3)) * VISION_ROTATION_SIGMA_RAD).as_matrix()
    approach = rng.choice([-1.0, 1.0], size=tensions.shape)
    gain = np.asarray(truth.value("muscles.current_to_tension"))
    currents = (tensions + approach * friction_tension_n(description)
                + CURRENT_TENSION_SIGMA_N * rng.normal(size=tensions.shape)) / gain
    return [SettledPosture((0.0, 0.2), u, i, r @ n, c + VISION_POSITION_SIGMA_M * rng.normal(size=3), 6, s)
            for u, i, r, n, c, s in zip(commands, currents, reported, noise, centres, approach)]


@pytest.mark.slow
def test_the_static_fit_recovers_a_perturbed_robot_within_its_intervals(description):
    truth, _ = perturbed_robot(4, description=description)
    rng = np.random.default_rng(0)
    postures = _settled_postures(description, truth, rng)
    held_out = np.arange(len(postures)) % 5 == 4
    result = calibrate(description, nominal_calibration(description), postures, [], held_out, "test", "test",
                       truth=truth)
    report = result.report
    identified = [row for row in report["static"]["parameters"] if row["identified"]]
    # Most of the 57 unknowns are identified, and their 95 % intervals hold the truth: 37 of 37 here (31
    # postures, noise seed 0; on a 55-posture grid, seeds 0, 1, 2 gave 35 of 41, 40 of 41 and 37 of 42). At
    # least 80 % of a few dozen intervals allows for the binomial spread of 95 % intervals and the fit's
    # nonlinearity.
    assert len(identified) >= 25
    assert np.mean([row["truth_in_interval"] for row in identified]) >= 0.8
    identifiability = report["static"]["identifiability"]
    # The frames' gauge (a common turn of the head points with the panel, of the insertions with the
    # camera mount: six directions) is not in the data, and the report says so.
    assert identifiability["parameters"] - identifiability["rank"] >= FRAME_CONSTRAINTS
    assert identifiability["inseparable"]                              # and it says which
    # Held-out postures: the calibrated model explains the vision within its noise; the nominal one does not.
    held = report["held_out_residuals"]
    assert held["calibrated"]["vision_rms_deg"] < 2.5 * math.degrees(np.max(VISION_ROTATION_SIGMA_RAD))
    assert held["nominal"]["vision_rms_deg"] > 5 * held["calibrated"]["vision_rms_deg"]
    # The calibrated model knows far better than the nominal one where its commands put the real eye. Here
    # the forward statics' error is 0.31° median (0.45° max) against the nominal model's 1.34° (3.2°): what
    # is left is mostly one common turn, the panel's rotation, through which alone the vision sees the head
    # frame (its estimate is 0.17–0.31° off per axis with these 25 postures and no co-contraction).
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
    assert np.all(stiffness_sigma < nominal_calibration(description).uncertainties["muscles.stiffness"])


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
