"""Inverse statics: muscle actions (paper 003 Table I), exact equilibria without slack, stability, workspace."""

import math

import numpy as np
import pytest

from eye_description.description import load_description, with_pulleys
from eye_plant_sim import so3
from eye_plant_sim.dynamics import EyeModel, SingleEyeStepper
from eye_plant_sim.equilibrium import stiffness
from eye_plant_sim.statics import (STIFFNESS_MARGIN_N_M_PER_RAD, orientation_from_angles, reachable_range,
                                   solve_equilibrium, workspace_map)


@pytest.fixture(scope="module")
def description():
    return load_description(with_camera=False)


@pytest.fixture(scope="module", params=[(path, pulleys) for path in ("wrapped", "straight")
                                        for pulleys in ("none", "fixed", "active")])
def any_model(request, description):
    path, pulleys = request.param
    return EyeModel.from_description(with_pulleys(description, pulleys), path=path)


@pytest.fixture(scope="module")
def model(description):
    return EyeModel.from_description(description)


# Paper 003 Table I, right eye, in frames.py's signs: horizontal + = adduction (torque about +z),
# vertical + = elevation (about −y), torsion + = extorsion (about +x).
TABLE_I = {
    "SR": {"vertical": +1, "horizontal": +1, "torsion": -1},
    "IR": {"vertical": -1, "horizontal": +1, "torsion": +1},
    "LR": {"horizontal": -1},
    "MR": {"horizontal": +1},
    "SO": {"horizontal": -1, "vertical": -1, "torsion": -1},
    "IO": {"horizontal": -1, "vertical": +1, "torsion": +1},
}


def test_muscle_actions_at_primary_position_match_table_i(any_model):
    _, gradient = any_model.path_lengths(np.eye(3))
    for m, name in enumerate(any_model.muscles):
        torque = -gradient[m]                       # torque per newton of tension
        components = {"torsion": torque[0], "vertical": -torque[1], "horizontal": torque[2]}
        for action, sign in TABLE_I[name].items():
            assert np.sign(components[action]) == sign, (name, action, components)
        if name in ("MR", "LR"):                    # the horizontal recti act almost purely horizontally
            assert abs(components["horizontal"]) > 10 * max(abs(components["vertical"]), abs(components["torsion"]))


@pytest.mark.parametrize("angles_deg", [(0, 0, 0), (20, 10, 0), (-30, 0, 0), (0, -20, 5), (-40, 20, -5)])
def test_equilibrium_balances_torque_exactly_within_every_limit(model, angles_deg):
    result = solve_equilibrium(model, orientation_from_angles(*np.radians(angles_deg)))
    assert result.feasible, result.reason
    torque, tensions = model.cable_torque(result.rotation, result.spindle_rad)
    assert np.abs(torque).max() < 1e-10
    np.testing.assert_allclose(tensions, result.tensions_n, rtol=1e-9)
    assert tensions.min() >= model.min_tension_n - 1e-9 and tensions.max() <= model.max_tension_n + 1e-9
    low, high = model.motor_limits_rad
    assert np.all(result.spindle_rad >= low) and np.all(result.spindle_rad <= high)
    # The reported stiffness is that of the torque itself (central differences, spindles held), and stable.
    step = 1e-6
    jacobian = np.column_stack([(model.cable_torque(result.rotation @ so3.exp(step * axis), result.spindle_rad)[0]
                                 - model.cable_torque(result.rotation @ so3.exp(-step * axis), result.spindle_rad)[0])
                                / (2 * step) for axis in np.eye(3)])
    np.testing.assert_allclose(result.stiffness_eigenvalues, np.linalg.eigvalsh(-0.5 * (jacobian + jacobian.T)),
                               rtol=1e-5, atol=1e-6)
    assert result.stiffness_eigenvalues.min() >= STIFFNESS_MARGIN_N_M_PER_RAD * (1 - 1e-6)


def test_the_remaining_freedom_is_closest_to_pretension(model):
    result = solve_equilibrium(model, orientation_from_angles(math.radians(15), math.radians(-10)))
    _, gradient = model.path_lengths(result.rotation)
    null_space = np.linalg.svd(gradient.T)[2][3:]        # tension changes that leave the torque at zero
    objective = lambda t: np.sum((t - model.pretension_n) ** 2)
    rng = np.random.default_rng(0)
    for _ in range(50):
        candidate = result.tensions_n + 1e-3 * rng.normal(size=3) @ null_space
        if candidate.min() >= model.min_tension_n:
            assert objective(candidate) >= objective(result.tensions_n) - 1e-12


@pytest.mark.parametrize("angles_deg", [(0, 0, 0), (20, 10, 0), (-35, -15, 5)])
def test_holding_the_command_keeps_the_eye_within_0p01_deg_for_2_s(model, angles_deg):
    result = solve_equilibrium(model, orientation_from_angles(*np.radians(angles_deg)))
    assert result.feasible
    stepper = SingleEyeStepper(model)
    rotation, omega = result.rotation.copy(), np.zeros(3)
    worst_angle, lowest_tension = 0.0, np.inf
    for _ in range(2000):
        rotation, omega, tension = stepper.step(rotation, omega, result.spindle_rad, 1e-3)
        worst_angle = max(worst_angle, float(np.linalg.norm(so3.log(result.rotation.T @ rotation))))
        lowest_tension = min(lowest_tension, float(tension.min()))
    assert math.degrees(worst_angle) < 0.01
    assert lowest_tension >= model.min_tension_n - 1e-9


def test_a_stable_equilibrium_pulls_a_perturbed_eye_back(model):
    result = solve_equilibrium(model, orientation_from_angles(math.radians(10), math.radians(5)))
    stepper = SingleEyeStepper(model)
    rotation, omega = result.rotation @ so3.exp(np.radians([2.0, -2.0, 2.0])), np.zeros(3)
    for _ in range(1500):
        rotation, omega, _ = stepper.step(rotation, omega, result.spindle_rad, 1e-3)
    assert math.degrees(np.linalg.norm(so3.log(result.rotation.T @ rotation))) < 0.01
    # At an equilibrium the skew parts of −∂τ/∂η cancel: the full Jacobian is the symmetric stiffness.
    full = stiffness(model, result.rotation, result.tensions_n, symmetric=False)
    scale = np.abs(full).max()
    np.testing.assert_allclose(full, full.T, atol=1e-9 * scale)
    np.testing.assert_allclose(stiffness(model, result.rotation, result.tensions_n), full, atol=1e-9 * scale)
    assert np.linalg.eigvalsh(full).min() >= STIFFNESS_MARGIN_N_M_PER_RAD * (1 - 1e-6)


def test_unreachable_orientations_say_why(model):
    result = solve_equilibrium(model, orientation_from_angles(math.radians(40), math.radians(25)))
    assert not result.feasible and result.reason.startswith("cables")
    assert np.isnan(result.spindle_rad).all()
    tight = EyeModel.from_description(load_description(with_camera=False), motor_limits_rad=(-0.05, 0.05))
    result = solve_equilibrium(tight, orientation_from_angles(math.radians(-30), 0.0))
    assert not result.feasible and result.reason.startswith("motor limits")


def test_workspace_map_marks_feasible_orientations_with_their_min_tension(model):
    grid = np.radians([-30.0, 0.0, 30.0])
    workspace = workspace_map(model, grid, np.radians([-20.0, 0.0, 20.0]), np.radians([0.0, 10.0]), progress=False)
    assert workspace.feasible.shape == (3, 3, 2)
    assert workspace.feasible[1, 1, 0]                                      # primary position
    feasible_tension = workspace.min_tension_n[workspace.feasible]
    assert np.all(feasible_tension >= model.min_tension_n - 1e-9)
    assert np.isnan(workspace.min_tension_n[~workspace.feasible]).all()
    assert sum(workspace.reasons.values()) == int((~workspace.feasible).sum())


def test_range_is_asymmetric_as_the_thesis_found(model):
    horizontal = reachable_range(model, "horizontal", resolution_deg=2.0)
    assert horizontal[0] < 0 < horizontal[1]
    # The asymmetric insertions leave a much smaller range on one side (paper 001 Fig. 8).
    assert abs(abs(horizontal[0]) - abs(horizontal[1])) > 10.0


def test_equilibria_just_inside_the_range_survive_a_disturbance(model):
    """A reported-stable equilibrium near the edge of the range pulls a 1.7° disturbance back."""
    stepper = SingleEyeStepper(model)
    low, high = reachable_range(model, "horizontal", resolution_deg=2.0)
    for edge in (low + 0.1, high - 0.1):
        result = solve_equilibrium(model, orientation_from_angles(math.radians(edge), 0.0))
        assert result.feasible
        for push in ([1.0, 1.0, 1.0], [-1.0, -1.0, -1.0]):
            rotation, omega = result.rotation @ so3.exp(np.radians(push)), np.zeros(3)
            for _ in range(3000):
                rotation, omega, _ = stepper.step(rotation, omega, result.spindle_rad, 1e-3)
            assert math.degrees(np.linalg.norm(so3.log(result.rotation.T @ rotation))) < 0.01


def test_a_positive_stiffness_with_a_tiny_basin_is_reported_unstable(model):
    """Beyond the adduction limit the LR cable nears the antipode of its origin and slips over the globe:
    the stiffness at the target can be made positive, but a disturbance of a degree or two escapes."""
    result = solve_equilibrium(model, orientation_from_angles(math.radians(33.5), 0.0))
    assert not result.feasible and result.reason.startswith("unstable")
    # And indeed: held at that command, a 1.7 deg push takes the eye away.
    stepper = SingleEyeStepper(model)
    rotation, omega = result.rotation @ so3.exp(np.radians([1.0, 1.0, 1.0])), np.zeros(3)
    for _ in range(3000):
        rotation, omega, _ = stepper.step(rotation, omega, result.spindle_rad, 1e-3)
    assert math.degrees(np.linalg.norm(so3.log(result.rotation.T @ rotation))) > 1.0


def test_forward_statics_finds_where_the_held_motors_put_the_eye(any_model):
    """rest_orientation inverts solve_equilibrium: the equilibria's motor angles bring the eye back to them."""
    from eye_plant_sim.statics import rest_orientation

    targets = [orientation_from_angles(*np.radians(angles)) for angles in ((12, 6, 0), (-20, 10, 4), (5, -15, -3))]
    equilibria = [solve_equilibrium(any_model, target) for target in targets]
    assert all(e.feasible for e in equilibria)
    motors = np.array([e.spindle_rad for e in equilibria])
    rotations, converged = rest_orientation(any_model, motors, np.broadcast_to(np.eye(3), (3, 3, 3)))
    assert np.all(converged)
    for rotation, target in zip(rotations, targets):
        assert np.degrees(so3.orthonormality_error(rotation)) < 1e-9
        assert np.degrees(np.linalg.norm(so3.log(target.as_matrix().T @ rotation))) < 1e-9
    # Slack everywhere (every spindle unwound by a radian): no rest with taut cables.
    _, slack = rest_orientation(any_model, motors - 1.0, rotations)
    assert not np.any(slack)


def test_batched_torque_jacobians_equal_one_by_one(model):
    from eye_plant_sim.linearize import torque_jacobians

    rotations = np.stack([orientation_from_angles(*np.radians(a)).as_matrix() for a in ((10, 0, 0), (0, -20, 5))])
    tensions = np.array([[3.0, 2.0, 4.0, 3.5, 2.5, 3.0], [1.0, 5.0, 2.0, 0.0, 3.0, 2.0]])
    batched = torque_jacobians(model, rotations, tensions)
    for index in range(2):
        single = torque_jacobians(model, rotations[index], tensions[index])
        np.testing.assert_allclose(batched[0][index], single[0], atol=1e-15)
        np.testing.assert_allclose(batched[1][index], single[1], atol=1e-15)
        for batch_part, single_part in zip(batched[2], single[2]):
            np.testing.assert_allclose(batch_part[index], single_part, atol=1e-15)
