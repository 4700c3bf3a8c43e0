"""Six-cable dynamics on SO(3): conservation laws, pull-only cables, wrapping geometry, integrator accuracy."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from eye_description.description import load_description, with_pulleys
from eye_plant_sim import so3
from eye_plant_sim.cables import lengths_and_gradients
from eye_plant_sim.dynamics import EyeModel, SingleEyeStepper, simulate, simulate_reference, step
from eye_plant_sim.statics import orientation_from_angles, solve_equilibrium


@pytest.fixture(scope="module")
def description():
    return load_description(with_camera=False)


@pytest.fixture(scope="module")
def model(description):
    return EyeModel.from_description(description)


def angle_between_deg(a, b):
    return np.degrees(np.linalg.norm(so3.log(np.swapaxes(a, -1, -2) @ b), axis=-1))


def test_kinetic_energy_is_conserved_without_cables_or_damping(description):
    free = EyeModel.from_description(description, stiffness_n_per_m=0.0, damping_n_m_s=0.0)
    omega0 = np.array([3.0, -2.0, 5.0])  # a tumbling asymmetric body (Ixx > Iyy > Izz)
    run = simulate_reference(free, np.eye(3), omega0, np.zeros(6), 10.0, rtol=1e-12, atol=1e-14)
    energy = free.kinetic_energy(run.omega)
    assert np.abs(energy / energy[0] - 1.0).max() < 1e-6
    # The angular momentum is fixed in the head frame (no torque at all).
    momentum_head = np.einsum("nij,nj->ni", run.rotation, run.omega @ free.inertia.T)
    assert np.abs(momentum_head - momentum_head[0]).max() / np.linalg.norm(momentum_head[0]) < 1e-6
    # It really tumbles: ω changes direction in the body.
    assert np.abs(run.omega - omega0).max() > 1.0


def test_kinetic_plus_elastic_energy_is_conserved_with_cables_and_no_damping(description):
    undamped = EyeModel.from_description(description, damping_n_m_s=0.0)
    motors = np.radians([10.0, -10.0, 5.0, -5.0, 3.0, -3.0])
    run = simulate_reference(undamped, np.eye(3), np.array([0.5, -1.0, 2.0]), motors, 2.0,
                             sample_times_s=np.linspace(0.0, 2.0, 401))
    energy = undamped.kinetic_energy(run.omega) + undamped.potential_energy(run.rotation, motors)
    assert np.abs(energy / energy[0] - 1.0).max() < 1e-4
    # Stricter: the drift is also tiny against the energy that moves between kinetic and elastic.
    exchanged = np.ptp(undamped.kinetic_energy(run.omega))
    assert exchanged > 1e-3 and np.ptp(energy) < 1e-4 * exchanged


def test_slack_cables_never_push(model):
    motors = np.zeros(6)
    motors[model.muscles.index("LR")] = -1.0  # unwinds 15 mm: far slack
    _, stretch, tension, _ = model.cable_state(np.eye(3), motors)
    assert stretch[1] < 0 and tension[1] == 0.0
    assert np.all(tension >= 0.0)
    torque, _ = model.cable_torque(np.eye(3), motors)
    taut_only = -np.einsum("m,mi->i", np.delete(tension, 1), np.delete(model.path_lengths(np.eye(3))[1], 1, 0))
    np.testing.assert_allclose(torque, taut_only, atol=1e-15)


def test_wrapped_cable_follows_tangent_and_great_circle(model):
    """Check the closed form against an explicit construction of the tangent point."""
    rotation = orientation_from_angles(*np.radians([25.0, -10.0, 5.0])).as_matrix()
    c_all = model.head_points_in_eye(rotation)
    r = model.radius_m
    lengths, gradients, wrapped = lengths_and_gradients(c_all, model.insertion_eye_m, r, "wrapped")
    assert wrapped.all()
    for m, (c, p) in enumerate(zip(c_all, model.insertion_eye_m)):
        normal = np.cross(p, c)
        normal /= np.linalg.norm(normal)
        c_hat = c / np.linalg.norm(c)
        alpha = math.acos(r / np.linalg.norm(c))
        # The tangent point: in the plane of p and c, alpha away from c toward p, on the sphere.
        tangent_point = r * (math.cos(alpha) * c_hat + math.sin(alpha) * np.cross(c_hat, normal))
        free = c - tangent_point
        assert abs(np.dot(free, tangent_point)) < 1e-12                # the free segment is tangent
        closest = np.linalg.norm(tangent_point + np.clip(-np.dot(tangent_point, free) / np.dot(free, free), 0, 1) * free)
        assert closest >= r * (1 - 1e-12)                               # and never enters the globe
        arc = r * math.acos(np.clip(np.dot(p, tangent_point) / r**2, -1, 1))
        assert lengths[m] == pytest.approx(np.linalg.norm(free) + arc, rel=1e-12)
        # The force acts at the tangent point along the free segment: torque = T × t·free/|free|.
        np.testing.assert_allclose(-gradients[m], np.cross(tangent_point, free / np.linalg.norm(free)), atol=1e-14)


def test_straight_path_is_paper_003_eq_4(description):
    straight = EyeModel.from_description(description, path="straight")
    rotation = Rotation.from_rotvec([0.1, -0.2, 0.3]).as_matrix()
    insertion_head = straight.insertion_eye_m @ rotation.T
    lengths, _ = straight.path_lengths(rotation)
    np.testing.assert_allclose(lengths, np.linalg.norm(insertion_head - straight.head_point_m, axis=1), rtol=1e-13)


@pytest.mark.parametrize("pulleys", ["none", "fixed", "active"])
@pytest.mark.parametrize("orbital_stiffness", [0.0, 0.05])
@pytest.mark.parametrize("path", ["wrapped", "straight"])
def test_fast_single_eye_step_equals_the_batch_step(description, orbital_stiffness, path, pulleys):
    model = EyeModel.from_description(with_pulleys(description, pulleys), path=path,
                                      orbital_stiffness_n_m_per_rad=orbital_stiffness)
    rng = np.random.default_rng(3)
    rotations = so3.exp(rng.normal(size=(5, 3)) * 0.3)
    omegas = rng.normal(size=(5, 3))
    motors = rng.normal(size=(5, 6)) * 0.2
    batch_rotation, batch_omega, batch_tension = step(model, rotations, omegas, motors, 1e-3)
    stepper = SingleEyeStepper(model)
    for i in range(5):
        r, w, t = stepper.step(rotations[i], omegas[i], motors[i], 1e-3)
        np.testing.assert_allclose(r, batch_rotation[i], atol=1e-15)
        np.testing.assert_allclose(w, batch_omega[i], atol=1e-12)
        np.testing.assert_allclose(t, batch_tension[i], atol=1e-12)


def test_fixed_step_stays_within_0p05_deg_of_the_reference_over_a_saccade_step(model):
    start = solve_equilibrium(model, orientation_from_angles(0.0, 0.0))
    goal = solve_equilibrium(model, orientation_from_angles(math.radians(25.0), math.radians(10.0)))
    assert start.feasible and goal.feasible
    duration = 0.3
    fixed = simulate(model, start.rotation, np.zeros(3), goal.spindle_rad, duration, 1e-3)
    reference = simulate_reference(model, start.rotation, np.zeros(3), goal.spindle_rad, duration,
                                   sample_times_s=fixed.time_s)
    error = angle_between_deg(fixed.rotation, reference.rotation)
    travelled = angle_between_deg(start.rotation, goal.rotation)
    assert travelled > 20.0 and angle_between_deg(reference.rotation[-1], goal.rotation) < 1.0
    assert error.max() < 0.05


@pytest.mark.slow
def test_orthonormality_drift_below_1e9_per_million_steps(model):
    """R stays a rotation: its orthonormality error grows by round-off only, at most linearly in the
    step count (each step's R exp(θ^) adds a few ulps), so the bound of 1e-9 per million steps is held
    over 50,000 steps as 5e-11, with the eye kicked every 5,000 steps so that it keeps turning."""
    stepper = SingleEyeStepper(model)
    rotation, omega = np.eye(3), np.array([2.0, -3.0, 4.0])
    motors = np.radians([20.0, -20.0, 10.0, -10.0, 5.0, -5.0])
    n_steps, kick_every = 50_000, 5_000
    errors = []
    for _ in range(n_steps // kick_every):
        omega = omega + np.array([3.0, -2.0, 1.0])
        rotation, omega = stepper.advance(rotation, omega, motors, 1e-3, kick_every)
        errors.append(float(so3.orthonormality_error(rotation)))
    assert max(errors) < 1e-9 * n_steps / 1_000_000
    assert abs(np.linalg.det(rotation) - 1.0) < 1e-9 * n_steps / 1_000_000


def test_a_parameter_sweep_in_one_batch_equals_separate_runs(description):
    base = EyeModel.from_description(description)
    stiffness = np.array([300.0, 500.0, 800.0])
    damping = np.array([0.02, 0.04, 0.08])
    rest = base.rest_length_m + base.pretension_n / base.stiffness_n_per_m - base.pretension_n / stiffness[:, None]
    batch = EyeModel.from_description(description, stiffness_n_per_m=stiffness[:, None],
                                      damping_n_m_s=damping[:, None], rest_length_m=rest)
    motors = np.radians([8.0, -8.0, 3.0, -3.0, 1.0, -1.0])
    rotations, omegas = np.broadcast_to(np.eye(3), (3, 3, 3)).copy(), np.zeros((3, 3))
    for _ in range(200):
        rotations, omegas, _ = step(batch, rotations, omegas, np.broadcast_to(motors, (3, 6)), 1e-3)
    for i in range(3):
        single = EyeModel.from_description(description, stiffness_n_per_m=float(stiffness[i]),
                                           damping_n_m_s=float(damping[i]), rest_length_m=rest[i])
        run = simulate(single, np.eye(3), np.zeros(3), motors, 0.2, 1e-3)
        np.testing.assert_allclose(run.rotation[-1], rotations[i], atol=1e-12)
    # Stiffer and less damped eyes move differently: the sweep is not trivial.
    assert angle_between_deg(rotations[0], rotations[2]) > 0.1


def test_advance_equals_repeated_steps(model):
    stepper = SingleEyeStepper(model)
    motors = np.radians([6.0, -6.0, 2.0, -2.0, 1.0, -1.0])
    rotation, omega = np.eye(3), np.array([0.3, -0.2, 0.1])
    for _ in range(7):
        rotation, omega, _ = stepper.step(rotation, omega, motors, 1e-3)
    advanced_rotation, advanced_omega = stepper.advance(np.eye(3), np.array([0.3, -0.2, 0.1]), motors, 1e-3, 7)
    np.testing.assert_array_equal(advanced_rotation, rotation)
    np.testing.assert_array_equal(advanced_omega, omega)


def test_quaternion_of_a_matrix_is_scipys_canonical_one_in_every_branch():
    """so3.quaternion_xyzw (Shepperd's method) against scipy, on random rotations and on the half turns that
    take each of its four branches."""
    from scipy.spatial.transform import Rotation

    rotations = Rotation.random(2000, random_state=7)
    got = np.array([so3.quaternion_xyzw(m) for m in rotations.as_matrix()])
    np.testing.assert_allclose(got, rotations.as_quat(canonical=True), atol=1e-14)
    for axis in np.eye(3):
        half_turn = Rotation.from_rotvec(np.pi * axis * 0.999)
        np.testing.assert_allclose(so3.quaternion_xyzw(half_turn.as_matrix()), half_turn.as_quat(canonical=True),
                                   atol=1e-14)


def test_right_jacobian_inverts_its_inverse_and_linearises_exp():
    rng = np.random.default_rng(0)
    for phi in [np.zeros(3), 1e-6 * rng.normal(size=3), rng.normal(size=3) * 0.4, np.array([0.0, 0.0, 1.2])]:
        inverse = so3.right_jacobian_inverse_apply(np.broadcast_to(phi, (3, 3)), np.eye(3)).T
        np.testing.assert_allclose(so3.right_jacobian(phi) @ inverse, np.eye(3), atol=1e-9)
        np.testing.assert_allclose(so3.right_jacobian_inverse(phi), inverse, atol=1e-15)
        delta = 1e-6 * rng.normal(size=3)
        exact = (so3.exp(phi).T @ so3.exp(phi + delta))
        np.testing.assert_allclose(exact, so3.exp(so3.right_jacobian(phi) @ delta), atol=1e-11)


@pytest.mark.parametrize("coefficients", [so3.rodrigues_coefficients, so3.right_jacobian_inverse_coefficient])
def test_float_and_array_coefficients_agree_and_follow_their_series_across_the_switch(coefficients):
    """The single-eye fast path (floats) and the arrays give the same coefficients, through the small-angle switch."""
    angles = np.concatenate([[0.0], np.geomspace(1e-9, 3.0, 200)])
    columns = lambda value: np.column_stack(value) if isinstance(value, tuple) else np.reshape(value, (-1, 1))
    arrays = columns(coefficients(angles ** 2))
    floats = np.vstack([columns(coefficients(float(a) ** 2)) for a in angles])
    np.testing.assert_allclose(floats, arrays, rtol=1e-12, atol=0.0)
    # Away from zero, the closed forms: sin θ/θ, (1 − cos θ)/θ², 1/θ² − (1 + cos θ)/(2θ sin θ).
    large = angles > 0.1
    theta = angles[large]
    exact = ({"rodrigues_coefficients": np.stack([np.sin(theta) / theta, (1 - np.cos(theta)) / theta ** 2], -1),
              "right_jacobian_inverse_coefficient": (1 / theta ** 2 - (1 + np.cos(theta)) / (2 * theta * np.sin(theta)))
              [:, None]})[coefficients.__name__]
    np.testing.assert_allclose(arrays[large], exact, rtol=1e-9)
    # Through the switch to the series the closed form cancels (1 − cos θ loses digits), but each
    # coefficient enters the formula times θ²: that contribution stays within round-off of the series'.
    series = {"rodrigues_coefficients": lambda t2: np.stack([1 - t2 / 6, 0.5 - t2 / 24], -1),
              "right_jacobian_inverse_coefficient": lambda t2: (1 / 12 + t2 / 720)[:, None]}[coefficients.__name__]
    small = angles < 1e-3
    theta2 = angles[small, None] ** 2
    np.testing.assert_allclose(arrays[small] * theta2, series(angles[small] ** 2) * theta2, rtol=0.0, atol=1e-15)


def test_log_floats_is_scipys_rotation_vector_from_zero_to_pi():
    """The fast path agrees with ``Rotation.as_rotvec`` for angles from 1e-12 rad to just below π (above
    LOG_FLOATS_MAX_ANGLE_RAD it hands over to :func:`so3.log`), and inverts :func:`so3.exp`."""
    rng = np.random.default_rng(3)
    axes = rng.normal(size=(60, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([np.geomspace(1e-12, 1.0, 30), np.linspace(1.0, math.pi - 1e-6, 30)])
    for vector in axes * angles[:, None]:
        matrix = so3.exp(vector)
        got = so3.log_floats(matrix)
        assert np.allclose(got, Rotation.from_matrix(matrix).as_rotvec(), rtol=0.0, atol=1e-12)
        if np.linalg.norm(vector) <= so3.LOG_FLOATS_MAX_ANGLE_RAD:   # its own formula, not the hand-over
            assert np.allclose(got, vector, rtol=0.0, atol=1e-12)
