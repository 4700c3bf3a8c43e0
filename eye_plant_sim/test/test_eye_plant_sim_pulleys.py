"""Cables through pulleys (none, fixed, active): exact derivatives, energy, statics, range, half-angle measure."""

import math

import numpy as np
import pytest

from eye_description.description import load_description, with_pulleys
from eye_plant_sim import so3
from eye_plant_sim.cables import active_pulley_paths, lengths_and_gradients
from eye_plant_sim.dynamics import EyeModel, SingleEyeStepper, simulate, simulate_reference
from eye_plant_sim.experiments import pulling_axis_turn
from eye_plant_sim.statics import orientation_from_angles, solve_equilibrium

OPTIONS = ("none", "fixed", "active")


@pytest.fixture(scope="module")
def description():
    return load_description(with_camera=False)


def model_for(description, option, path="wrapped", **overrides):
    return EyeModel.from_description(with_pulleys(description, option), path=path, **overrides)


def lengths(model, rotation, eta):
    return model.path_lengths(rotation @ so3.exp(eta))[0]


@pytest.mark.parametrize("path", ["wrapped", "straight"])
@pytest.mark.parametrize("option", OPTIONS)
@pytest.mark.parametrize("angles_deg", [(0, 0, 0), (25, -15, 8), (-35, 20, -5)])
def test_lengths_gradients_and_hessians_match_finite_differences(description, option, path, angles_deg):
    model = model_for(description, option, path)
    rotation = orientation_from_angles(*np.radians(angles_deg)).as_matrix()
    _, gradient = model.path_lengths(rotation)
    hessian = model.length_hessians(rotation)
    h1, h2 = 1e-6, 1e-4
    basis = np.eye(3)
    gradient_fd = np.stack([(lengths(model, rotation, h1 * e) - lengths(model, rotation, -h1 * e)) / (2 * h1)
                            for e in basis], axis=-1)
    hessian_fd = np.empty_like(hessian)
    for i in range(3):
        for j in range(3):
            a, b = h2 * basis[i], h2 * basis[j]
            hessian_fd[:, i, j] = (lengths(model, rotation, a + b) - lengths(model, rotation, a - b)
                                   - lengths(model, rotation, b - a) + lengths(model, rotation, -a - b)) / (4 * h2 * h2)
    assert np.abs(gradient - gradient_fd).max() <= 1e-7 * np.abs(gradient).max()
    assert np.abs(hessian - hessian_fd).max() <= 1e-5 * np.abs(hessian_fd).max()
    np.testing.assert_allclose(hessian, np.swapaxes(hessian, -1, -2), atol=1e-15)


def test_none_is_the_model_without_pulleys(description):
    bare = EyeModel.from_description(description)
    assert description.pulleys.model == "none" and bare.pulley_models == ()
    rotations = so3.exp(np.random.default_rng(2).normal(size=(20, 3)) * 0.5)
    routed = model_for(description, "none")
    for a, b in zip(bare.path_lengths(rotations), routed.path_lengths(rotations)):
        assert np.array_equal(a, b)
    assert np.array_equal(bare.rest_length_m, routed.rest_length_m)


def test_a_fixed_pulley_is_a_head_point_at_the_pulley_plus_a_constant_segment(description):
    fixed = model_for(description, "fixed")
    pulleys = description.pulleys
    rotation = orientation_from_angles(*np.radians([30.0, 10.0, -4.0])).as_matrix()
    length, gradient = fixed.path_lengths(rotation)
    moved = EyeModel.from_description(description)
    head = np.array(moved.head_point_m)
    for name, point in zip(pulleys.names, pulleys.point_m):
        head[moved.muscles.index(name)] = point
    at_pulleys = EyeModel.from_description(description, head_point_m=head)
    reference_length, reference_gradient = at_pulleys.path_lengths(rotation)
    segment = np.linalg.norm(fixed.head_point_m - head, axis=1)
    np.testing.assert_allclose(length, reference_length + segment, rtol=1e-13)
    np.testing.assert_allclose(gradient, reference_gradient, atol=1e-15)


def test_active_pulley_travels_the_fraction_of_the_arc_and_fraction_zero_is_fixed(description):
    pulleys = description.pulleys
    model = EyeModel.from_description(description)
    index = [model.muscles.index(name) for name in pulleys.names]
    origin, insertion = model.head_point_m[index], model.insertion_eye_m[index]
    rotation = orientation_from_angles(*np.radians([40.0, -20.0, 6.0])).as_matrix()
    fixed_length, fixed_gradient = active_pulley_paths(rotation, pulleys.point_m, origin, insertion, model.radius_m, 0.0)
    reference_length, reference_gradient = model_for(description, "fixed").path_lengths(rotation)
    np.testing.assert_allclose(fixed_length, reference_length[index], rtol=1e-13)
    np.testing.assert_allclose(fixed_gradient, reference_gradient[index], atol=1e-15)
    # k = 1/2: the pulley is the midpoint of the great-circle arc from P0 to R P0 (equal angles to both),
    # and the length is |C − P| plus the wrapped length from P (eye frame: Rᵀ P) to the insertion.
    carried = pulleys.point_m @ rotation.T
    mid = pulleys.point_m + carried
    point = np.linalg.norm(pulleys.point_m, axis=1)[:, None] * mid / np.linalg.norm(mid, axis=1)[:, None]
    angle = lambda a, b: np.arccos(np.sum(a * b, axis=1) / np.linalg.norm(a, axis=1) / np.linalg.norm(b, axis=1))
    np.testing.assert_allclose(angle(point, pulleys.point_m), angle(point, carried), rtol=1e-12)
    wrapped, _, _ = lengths_and_gradients(point @ rotation, insertion, model.radius_m, "wrapped")
    active = model_for(description, "active")
    assert active.pulley_fraction == 0.5
    np.testing.assert_allclose(active.path_lengths(rotation)[0][index], np.linalg.norm(origin - point, axis=1) + wrapped,
                               rtol=1e-13)


@pytest.mark.parametrize("option", ["fixed", "active"])
def test_kinetic_plus_elastic_energy_is_conserved(description, option):
    undamped = model_for(description, option, damping_n_m_s=0.0)
    motors = np.radians([10.0, -10.0, 5.0, -5.0, 3.0, -3.0])
    run = simulate_reference(undamped, np.eye(3), np.array([0.5, -1.0, 2.0]), motors, 0.5,
                             sample_times_s=np.linspace(0.0, 0.5, 101))
    energy = undamped.kinetic_energy(run.omega) + undamped.potential_energy(run.rotation, motors)
    exchanged = np.ptp(undamped.kinetic_energy(run.omega))
    assert exchanged > 1e-3 and np.ptp(energy) < 1e-4 * exchanged
    assert np.abs(energy / energy[0] - 1.0).max() < 1e-4


def test_single_eye_advance_with_active_pulleys_is_the_batch_scheme(description):
    """Active pulleys break the single-eye fast path's linear features; advance runs the batch step."""
    model = model_for(description, "active")
    motors = np.radians([8.0, -8.0, 4.0, -4.0, 2.0, -2.0])
    rotation, omega = SingleEyeStepper(model).advance(np.eye(3), np.array([0.2, -0.1, 0.3]), motors, 1e-3, 3)
    expected = simulate(model, np.eye(3), np.array([0.2, -0.1, 0.3]), motors, 3e-3)
    np.testing.assert_array_equal(rotation, expected.rotation[-1])
    np.testing.assert_array_equal(omega, expected.omega[-1])


@pytest.mark.parametrize("option", ["fixed", "active"])
@pytest.mark.parametrize("angles_deg", [(0, 0, 0), (30, -10, 0), (-45, 25, 5)])
def test_equilibria_balance_exactly_and_hold_the_eye(description, option, angles_deg):
    model = model_for(description, option)
    result = solve_equilibrium(model, orientation_from_angles(*np.radians(angles_deg)))
    assert result.feasible, result.reason
    torque, tensions = model.cable_torque(result.rotation, result.spindle_rad)
    assert np.abs(torque).max() < 1e-10 and tensions.min() >= model.min_tension_n - 1e-9
    pushed = result.rotation @ so3.exp(np.radians([0.5, -0.5, 0.5]))
    settled, _ = SingleEyeStepper(model).advance(pushed, np.zeros(3), result.spindle_rad, 1e-3, 300)
    assert np.degrees(np.linalg.norm(so3.log(result.rotation.T @ settled))) < 0.05


@pytest.mark.parametrize("option", ["fixed", "active"])
def test_pulleys_reach_paper_003s_ranges_with_every_cable_taut_and_stable(description, option):
    """Paper 003 §VII: ±55° horizontal, ±40° vertical, ±30° torsion; without pulleys adduction stops at 26.8°."""
    model = model_for(description, option)
    for angles in ((55, 0, 0), (-55, 0, 0), (0, 40, 0), (0, -40, 0), (0, 0, 30), (0, 0, -30)):
        result = solve_equilibrium(model, orientation_from_angles(*np.radians(angles)))
        assert result.feasible, (angles, result.reason)
        assert result.stiffness_eigenvalues.min() >= 0.1 * (1 - 1e-6)
    assert not solve_equilibrium(model_for(description, "none"), orientation_from_angles(math.radians(30), 0)).feasible


def test_pulling_axis_turn_is_one_when_the_cable_turns_with_the_eye(description):
    """A straight cable from a head point on the eye's rotation axis: its torque axis R p × C = R (p × C)
    turns with the eye exactly, so the measured fraction is 1 (a head-fixed axis would give 0)."""
    on_z = EyeModel.from_description(description, path="straight", head_point_m=np.tile([0.0, 0.0, 0.2], (6, 1)))
    on_y = EyeModel.from_description(description, path="straight", head_point_m=np.tile([0.0, 0.2, 0.0], (6, 1)))
    for angle in (math.radians(20), math.radians(-40)):
        assert pulling_axis_turn(on_z, "SR", "horizontal", angle) == pytest.approx(1.0, abs=1e-9)
        assert pulling_axis_turn(on_y, "LR", "vertical", angle) == pytest.approx(1.0, abs=1e-9)
