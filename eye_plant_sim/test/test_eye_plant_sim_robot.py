"""Robots that are not the datasheet: overlays in the model, the primary-position check, seeded perturbed robots."""

import math

import numpy as np
import pytest

from eye_description.calibration import (apply_calibration, common_rotation, nominal_calibration, read_calibration,
                                         write_calibration)
from eye_description.description import load_description
from eye_description.fields import DescriptionError
from eye_description.frames import MUSCLES
from eye_plant_sim.dynamics import EyeModel
from eye_plant_sim.robot import (DRAW_CLIP, Perturbation, check_primary_equilibrium, load_robot_description,
                                 perturbed_robot)
from eye_plant_sim.statics import solve_equilibrium


@pytest.fixture(scope="module")
def description():
    return load_description()


def test_the_nominal_overlay_gives_the_nominal_model(description):
    nominal = EyeModel.from_description(description)
    calibrated = EyeModel.from_description(apply_calibration(description, nominal_calibration(description)))
    np.testing.assert_allclose(calibrated.rest_length_m, nominal.rest_length_m, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(calibrated.stiffness_n_per_m, np.full(6, nominal.stiffness_n_per_m))
    equilibrium = solve_equilibrium(calibrated, np.eye(3))
    np.testing.assert_allclose(equilibrium.tensions_n, solve_equilibrium(nominal, np.eye(3)).tensions_n, atol=1e-9)


def test_zero_offset_pretension_and_stiffness_enter_the_cable_law(description):
    """Paper 003 eq. 5 with the overlay's meaning: at primary position t = p + k r_s (u + z)."""
    z = np.radians([1.0, -2.0, 0.5, 0.0, 3.0, -1.0])
    k = np.array([400.0, 500.0, 600.0, 450.0, 550.0, 520.0])
    p = np.array([3.0, 3.5, 2.5, 3.0, 4.0, 3.0])
    calibration = nominal_calibration(description).replaced({"muscles.spindle_zero_offset": z,
                                                             "muscles.stiffness": k, "muscles.pretension": p})
    model = EyeModel.from_description(apply_calibration(description, calibration))
    u = np.radians([5.0, -3.0, 2.0, 1.0, -4.0, 0.0])
    r_s = description.cables.spindle_radius_m
    np.testing.assert_allclose(model.tensions(np.eye(3), u), p + k * r_s * (u + z), rtol=1e-12)


def test_a_robot_that_cannot_hold_primary_position_is_refused_with_the_cable_named(description, tmp_path):
    # Springs of 1 N/m fix every tension near its pretension: no motor angle can balance a 10 N MR.
    pretension = np.full(6, 3.0)
    pretension[0] = 10.0
    calibration = nominal_calibration(description).replaced({"muscles.stiffness": np.full(6, 1.0),
                                                             "muscles.pretension": pretension})
    path = tmp_path / "robot.yaml"
    write_calibration(calibration, path)
    with pytest.raises(DescriptionError) as error:
        load_robot_description(path)
    assert error.value.field_path == "muscles.MR.spindle_zero_offset"
    assert "cannot be taut at primary position" in str(error.value)


def test_perturbed_robots_are_seeded_plausible_and_hold_primary_with_every_cable_taut(description, tmp_path):
    sizes = Perturbation.from_tolerances()
    robot, draws = perturbed_robot(7, sizes, description)
    again, _ = perturbed_robot(7, sizes, description)
    other, _ = perturbed_robot(8, sizes, description)
    assert draws >= 1
    np.testing.assert_array_equal(robot.value("muscles.stiffness"), again.value("muscles.stiffness"))
    assert not np.array_equal(robot.value("muscles.stiffness"), other.value("muscles.stiffness"))
    # Every draw within its clipped normal: |z| <= 2 standard deviations.
    limit = DRAW_CLIP * (1.0 + 1e-12)
    assert np.all(np.abs(robot.value("muscles.spindle_zero_offset")) <= limit * sizes.spindle_zero_offset_rad)
    assert np.all(np.abs(robot.value("muscles.stiffness") / 500.0 - 1.0) <= limit * sizes.stiffness)
    assert np.all(np.abs(robot.value("muscles.head_point_correction")) <= limit * sizes.geometry_m)
    assert abs(float(robot.value("eyeball.damping_scale")) - 1.0) <= limit * sizes.damping
    assert np.linalg.norm(robot.value("panel.rotation_correction")) <= limit * sizes.panel_rotation_rad * math.sqrt(3)
    # Insertions moved along the globe, not off it; neither the head points nor the insertions turned together
    # (that would be a turn of the head or eye frame, which the parts define).
    calibrated = apply_calibration(description, robot)
    np.testing.assert_allclose(np.linalg.norm(calibrated.muscles.insertion_eye_m, axis=1), 0.04, rtol=1e-12)
    assert np.linalg.norm(common_rotation(description.muscles.head_point_m,
                                          robot.value("muscles.head_point_correction"))) < 1e-12
    assert np.linalg.norm(common_rotation(description.muscles.insertion_eye_m,
                                          calibrated.muscles.insertion_eye_m - description.muscles.insertion_eye_m)) < 1e-5
    # (to second order in the moves: the insertions are projected back onto the globe after the removal)
    # The statics hold primary position with every cable above the minimum tension.
    check_primary_equilibrium(calibrated)
    equilibrium = solve_equilibrium(EyeModel.from_description(calibrated), np.eye(3))
    assert equilibrium.feasible and equilibrium.min_tension_n >= description.cables.min_tension_n
    # The file is the truth of a simulated robot: read back exactly, uncertainty 0.
    path = tmp_path / "robot.yaml"
    write_calibration(robot, path)
    read = read_calibration(path)
    np.testing.assert_array_equal(read.value("muscles.insertion_correction"), robot.value("muscles.insertion_correction"))
    assert all(np.all(u == 0.0) for u in read.uncertainties.values())
    assert len(MUSCLES) == read.value("muscles.stiffness").size


def test_elastic_energy_with_per_cable_stiffness(description):
    """½ Σ k_m s_m² for every eye of a batch (per-cable stiffness of a calibrated description)."""
    k = np.array([400.0, 500.0, 600.0, 450.0, 550.0, 520.0])
    model = EyeModel.from_description(apply_calibration(description, nominal_calibration(description).replaced(
        {"muscles.stiffness": k})))
    rotations = np.stack([np.eye(3)] * 2)
    motors = np.array([np.radians([2.0, 1.0, 0.0, 3.0, 1.0, 2.0]), np.zeros(6)])
    _, stretch, _, _ = model.cable_state(rotations, motors)
    np.testing.assert_allclose(model.potential_energy(rotations, motors),
                               0.5 * np.sum(k * np.maximum(stretch, 0.0) ** 2, axis=1), rtol=1e-12)


def test_the_node_core_simulates_the_robot_file_not_the_nominal_robot(description, tmp_path):
    """plant_sim's robot_file: the simulation built from the loaded overlay, held at the nominal model's
    primary equilibrium, comes to rest where that robot's forward statics put the eye, not at primary position."""
    from scipy.spatial.transform import Rotation

    from eye_plant_sim.simulation import PlantSimulation
    from eye_plant_sim.statics import rest_orientation

    robot, _ = perturbed_robot(2, description=description)
    write_calibration(robot, tmp_path / "robot.yaml")
    command = solve_equilibrium(EyeModel.from_description(description), Rotation.identity()).spindle_rad
    rest, converged = rest_orientation(EyeModel.from_description(apply_calibration(description, robot)),
                                       command[None], np.eye(3)[None])
    assert converged[0] and math.degrees(Rotation.from_matrix(rest[0]).magnitude()) > 0.5   # the robot differs
    simulation = PlantSimulation(load_robot_description(tmp_path / "robot.yaml"))
    for k in range(300):                                           # 1.5 s of 200 Hz motor reports
        simulation.apply_motor_state(MUSCLES, list(command), 0.005 * k)
        simulation.advance(0.005 * k)
    error = Rotation.from_matrix(rest[0]).inv() * Rotation.from_matrix(simulation.rotation)
    assert math.degrees(error.magnitude()) < 0.01
