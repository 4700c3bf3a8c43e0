"""Linearization on SO(3) against finite differences of the nonlinear model, ZOH, small-step responses."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from eye_description.description import load_description, with_pulleys
from eye_plant_sim import so3
from eye_plant_sim.dynamics import EyeModel, simulate
from eye_plant_sim.linearize import linearize, local_dynamics
from eye_plant_sim.statics import orientation_from_angles, solve_equilibrium


@pytest.fixture(scope="module")
def description():
    return load_description(with_camera=False)


def central_difference(function, x0, step=1e-6):
    return np.stack([(function(x0 + step * e) - function(x0 - step * e)) / (2 * step) for e in np.eye(x0.size)], axis=1)


@pytest.mark.parametrize("pulleys", ["none", "fixed", "active"])
@pytest.mark.parametrize("path", ["wrapped", "straight"])
@pytest.mark.parametrize("angles_deg", [(0, 0, 0), (15, 5, 0), (-30, 5, 3)])
def test_jacobians_match_central_differences(description, path, angles_deg, pulleys):
    model = EyeModel.from_description(with_pulleys(description, pulleys), path=path, orbital_stiffness_n_m_per_rad=0.05)
    equilibrium = solve_equilibrium(model, orientation_from_angles(*np.radians(angles_deg)))
    assert equilibrium.feasible
    linear = linearize(model, equilibrium)
    a_fd = central_difference(lambda xi: local_dynamics(model, equilibrium, xi, np.zeros(6)), np.zeros(6))
    b_fd = central_difference(lambda du: local_dynamics(model, equilibrium, np.zeros(6), du), np.zeros(6))
    assert np.abs(linear.A - a_fd).max() <= 1e-4 * np.abs(a_fd).max()
    assert np.abs(linear.B - b_fd).max() <= 1e-4 * np.abs(b_fd).max()
    # Tension sensitivities for the no-slack constraints.
    tension = lambda xi, du: model.tensions(equilibrium.rotation @ so3.exp(xi[:3]), equilibrium.spindle_rad + du)
    ts_fd = central_difference(lambda xi: tension(xi, np.zeros(6)), np.zeros(6))
    tu_fd = central_difference(lambda du: tension(np.zeros(6), du), np.zeros(6))
    assert np.abs(linear.tension_state - ts_fd).max() <= 1e-4 * np.abs(ts_fd).max()
    assert np.abs(linear.tension_input - tu_fd).max() <= 1e-4 * np.abs(tu_fd).max()
    # At rest the equilibrium is a fixed point of the nonlinear model.
    assert np.abs(local_dynamics(model, equilibrium, np.zeros(6), np.zeros(6))).max() < 1e-9


def test_zero_order_hold_matches_integrating_the_continuous_model(description):
    model = EyeModel.from_description(description)
    linear = linearize(model, solve_equilibrium(model, orientation_from_angles(0.2, 0.1)))
    rng = np.random.default_rng(1)
    x0, du = rng.normal(size=6) * 0.01, rng.normal(size=6) * 0.01
    for dt in (1e-4, 1e-3, 2e-2):
        discrete = linear.discretize(dt)
        exact = solve_ivp(lambda t, x: linear.A @ x + linear.B @ du, (0, dt), x0, rtol=1e-12, atol=1e-15).y[:, -1]
        np.testing.assert_allclose(discrete.A @ x0 + discrete.B @ du, exact, rtol=1e-8, atol=1e-14)
        np.testing.assert_allclose(discrete.A, expm(linear.A * dt), rtol=1e-10, atol=1e-13)


def test_linear_step_response_tracks_the_nonlinear_one_for_small_steps(description):
    model = EyeModel.from_description(description)
    start = solve_equilibrium(model, orientation_from_angles(math.radians(10), 0.0))
    target = solve_equilibrium(model, orientation_from_angles(math.radians(11), math.radians(0.5)))
    du = target.spindle_rad - start.spindle_rad
    dt, steps = 1e-3, 300
    discrete = linearize(model, start).discretize(dt)
    xi = np.zeros(6)
    linear_eta = []
    for _ in range(steps + 1):
        linear_eta.append(xi[:3].copy())
        xi = discrete.A @ xi + discrete.B @ du
    nonlinear = simulate(model, start.rotation, np.zeros(3), target.spindle_rad, steps * dt, dt)
    nonlinear_eta = so3.log(np.swapaxes(start.rotation, -1, -2) @ nonlinear.rotation)
    amplitude = np.linalg.norm(nonlinear_eta[-1])
    assert math.degrees(amplitude) > 0.8
    assert np.abs(np.array(linear_eta) - nonlinear_eta).max() < 0.03 * amplitude


def test_motor_states_extend_the_model_and_stay_stable(description):
    model = EyeModel.from_description(description)
    equilibrium = solve_equilibrium(model, orientation_from_angles(0.1, 0.0))
    eye_only = linearize(model, equilibrium)
    with_motors = linearize(model, equilibrium, motor_dynamics=True, motor=description.motor)
    assert with_motors.A.shape == (18, 18) and with_motors.B.shape == (18, 6)
    np.testing.assert_array_equal(with_motors.A[:6, :6], eye_only.A)
    np.testing.assert_array_equal(with_motors.A[:6, 6:12], eye_only.B)
    assert np.all(with_motors.eigenvalues().real < 0)
    # In steady state every servo holds u = u_goal − r_s·δt / gain: the droop of a P-only position loop.
    steady = np.linalg.solve(with_motors.A, -with_motors.B @ np.full(6, 0.01))
    assert np.abs(steady[12:]).max() < 1e-12 and np.all(np.abs(steady[6:12] - 0.01) < 0.01 * 0.05)


def test_infeasible_orientation_cannot_be_linearised(description):
    model = EyeModel.from_description(description)
    with pytest.raises(ValueError, match="infeasible"):
        linearize(model, solve_equilibrium(model, orientation_from_angles(math.radians(40), math.radians(25))))
