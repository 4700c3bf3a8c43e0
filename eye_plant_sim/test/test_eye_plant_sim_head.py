"""The eye on a moving head (paper 001 eqs 2–7, Figs 5–7): reduction to today's plant, conservation laws,
the coupled linearization, and the thesis's three head experiments as tests of the physics."""

import math

import numpy as np
import pytest

from eye_description.description import load_description
from eye_description.head import load_head
from eye_plant_sim import so3
from eye_plant_sim.dynamics import EyeModel, SingleEyeStepper, step
from eye_plant_sim.head import (CoupledStepper, EyeHeadModel, EyeHeadState, HeadModel, coupled_local_dynamics,
                                coupled_step, eye_step_head_motion, head_step_response, linearize_coupled)
from eye_plant_sim.statics import orientation_from_angles, solve_equilibrium


@pytest.fixture(scope="module")
def eye():
    return EyeModel.from_description(load_description(with_camera=False))


@pytest.fixture(scope="module")
def head():
    return HeadModel.from_spec(load_head().head)


@pytest.fixture(scope="module")
def saccade(eye):
    """The primary position's equilibrium and the command of a 20° leftward, 5° upward gaze."""
    rest = solve_equilibrium(eye, np.eye(3))
    goal = solve_equilibrium(eye, orientation_from_angles(math.radians(20.0), math.radians(5.0)))
    assert rest.feasible and goal.feasible
    return rest, goal.spindle_rad


def central_difference(function, x0, step=1e-6):
    return np.stack([(function(x0 + step * e) - function(x0 - step * e)) / (2 * step) for e in np.eye(x0.size)], axis=1)


def test_with_a_fixed_head_the_coupled_model_is_todays_plant(eye, saccade):
    """The world-frame equations with ᵂRₕ = I and ωₕ = 0 integrate exactly like dynamics.step and the
    single-eye stepper the plant runs, through a saccade-sized motor step."""
    rest, command = saccade
    fixed = EyeHeadModel(eye, None)
    state = fast = EyeHeadState.at_rest(rest.rotation)
    rotation, omega = rest.rotation, np.zeros(3)
    stepper, fast_stepper = SingleEyeStepper(eye), CoupledStepper(fixed)
    single_rotation, single_omega = rest.rotation, np.zeros(3)
    for _ in range(150):
        state, _ = coupled_step(fixed, state, command, 1e-3)
        fast = fast_stepper.step(fast, command, 1e-3)
        rotation, omega, _ = step(eye, rotation, omega, command, 1e-3)
        single_rotation, single_omega, _ = stepper.step(single_rotation, single_omega, command, 1e-3)
    assert so3.orthonormality_error(rotation) < 1e-12
    assert np.degrees(np.linalg.norm(so3.log(rotation.T @ rest.rotation))) > 10.0   # the eye did move
    for coupled in (state, fast):
        np.testing.assert_allclose(coupled.eye_in_head, rotation, atol=1e-12)
        np.testing.assert_allclose(coupled.relative_omega, omega, atol=1e-9)
        np.testing.assert_allclose(coupled.eye_in_head, single_rotation, atol=1e-12)
        np.testing.assert_array_equal(coupled.head_world, np.eye(3))
        np.testing.assert_array_equal(coupled.head_omega, np.zeros(3))


def test_float_stepper_matches_the_array_scheme_with_a_free_head(eye, head, saccade):
    rest, command = saccade
    model = EyeHeadModel(eye, head)
    torque = np.array([0.5, -1.0, 3.0])
    reference = fast = EyeHeadState.at_rest(rest.rotation)
    stepper = CoupledStepper(model)
    for _ in range(100):
        reference, _ = coupled_step(model, reference, command, 1e-3, torque)
        fast = stepper.step(fast, command, 1e-3, torque)
    for name in ("eye_world", "head_world", "eye_omega", "head_omega"):
        np.testing.assert_allclose(getattr(fast, name), getattr(reference, name), atol=1e-12)
    assert np.linalg.norm(fast.head_omega) > 0.1


def test_internal_torques_are_equal_and_opposite_so_the_pair_keeps_its_angular_momentum(eye, head, saccade):
    """Without the neck and with no applied torque, cables and rollers act only between the two bodies:
    the pair's world-frame angular momentum stays what it was (the eye's rollers still damp)."""
    rest, command = saccade
    model = EyeHeadModel(eye, HeadModel.from_spec(load_head().head, neck_stiffness=np.zeros((3, 3)),
                                                  neck_damping_n_m_s=0.0))
    state = EyeHeadState(rest.rotation, np.eye(3), np.array([0.0, 0.5, -0.3]), np.array([0.1, 0.0, 0.2]))
    stepper = CoupledStepper(model)
    momentum0 = model.angular_momentum(state)
    eye_momentum0 = state.eye_world @ eye.inertia @ state.eye_omega
    for _ in range(300):
        state = stepper.step(state, command, 1e-3)
    momentum = model.angular_momentum(state)
    eye_momentum = state.eye_world @ eye.inertia @ state.eye_omega
    assert np.linalg.norm(eye_momentum - eye_momentum0) > 100 * np.linalg.norm(momentum - momentum0)
    assert np.linalg.norm(momentum - momentum0) < 1e-9 * np.linalg.norm(momentum0) + 1e-14


def test_undamped_pair_conserves_energy(eye, saccade):
    """No roller damping, no neck damping: the cables' and the neck's springs exchange energy with both
    bodies' motion, and the total stays put (RKMK4 at 0.2 ms)."""
    rest, command = saccade
    model = EyeHeadModel(EyeModel.from_description(load_description(with_camera=False), damping_n_m_s=0.0),
                         HeadModel.from_spec(load_head().head, neck_damping_n_m_s=0.0))
    state = EyeHeadState(rest.rotation, so3.exp(np.array([0.05, -0.1, 0.2])), np.zeros(3), np.array([0.5, 0.0, 1.0]))
    stepper = CoupledStepper(model)
    kinetic = lambda s: float(eye.kinetic_energy(s.eye_omega) + 0.5 * s.head_omega @ model.head.inertia @ s.head_omega)
    energy0 = model.energy(state, command)
    energies, kinetics = [], []
    for index in range(1000):
        state = stepper.step(state, command, 2e-4)
        if index % 4 == 0:
            energies.append(model.energy(state, command))
            kinetics.append(kinetic(state))
    exchanged = max(kinetics) - min(kinetics)    # moved between the springs and the two bodies' motion
    assert exchanged > 0.1 * energy0
    assert max(abs(e - energy0) for e in energies) < 1e-5 * exchanged


@pytest.mark.parametrize("angles_deg", [(0, 0, 0), (15, 5, 0), (-30, 5, 3)])
def test_coupled_linearization_matches_central_differences(eye, head, angles_deg):
    equilibrium = solve_equilibrium(eye, orientation_from_angles(*np.radians(angles_deg)))
    assert equilibrium.feasible
    model = EyeHeadModel(eye, head)
    linear = linearize_coupled(model, equilibrium)
    n_in = eye.n_cables + 3
    a_fd = central_difference(lambda xi: coupled_local_dynamics(model, equilibrium, xi, np.zeros(n_in)), np.zeros(12))
    b_fd = central_difference(lambda du: coupled_local_dynamics(model, equilibrium, np.zeros(12), du), np.zeros(n_in))
    assert np.abs(linear.A - a_fd).max() <= 1e-5 * np.abs(a_fd).max()
    assert np.abs(linear.B - b_fd).max() <= 1e-5 * np.abs(b_fd).max()
    tension = lambda xi: eye.tensions((so3.exp(xi[3:6]).T @ equilibrium.rotation @ so3.exp(xi[0:3])),
                                      equilibrium.spindle_rad)
    ts_fd = central_difference(tension, np.zeros(12))
    assert np.abs(linear.tension_state - ts_fd).max() <= 1e-5 * np.abs(ts_fd).max()
    assert np.abs(coupled_local_dynamics(model, equilibrium, np.zeros(12), np.zeros(n_in))).max() < 1e-9
    # The coupled plant is stable: every mode decays.
    assert np.linalg.eigvals(linear.A).real.max() < 0.0


@pytest.fixture(scope="module")
def head_step(eye, head):
    """Paper 001 Figs 5–6 with ideal spindles (the thesis's simulator drives the spindles directly)."""
    return head_step_response(eye, head, None, angle_deg=20.0, duration_s=2.5)


def test_head_step_is_underdamped_and_settles_about_ten_times_slower_than_the_eye(head_step, head):
    """Fig. 5. The overshoot is the second-order one of the neck's K, D and Iₕ; the settling ratio follows
    from the description's reading of the thesis's head parameters (head.yaml), so the bound is that
    reading's check, not a tuned result."""
    zeta = head_step.damping_ratio
    assert 0.0 < zeta < 1.0
    second_order = 100.0 * math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta * zeta))
    assert head_step.overshoot_pct == pytest.approx(second_order, rel=0.05)
    assert head_step.eye_overshoot_pct < 1.0                      # the eye, by contrast, is overdamped (Fig. 4)
    ratio = head_step.settling_time_ms / head_step.eye_settling_time_ms
    assert 6.0 < ratio < 20.0
    assert head_step.head_deg[-1] == pytest.approx(20.0, abs=0.01)


def test_a_head_movement_drags_the_eye_a_few_ms_behind(head_step):
    """Fig. 6: with its motors held, the eye follows the head in the world, a few ms behind, and turns in
    the head only by the cables' give."""
    assert 0.2 < head_step.eye_lag_ms < 5.0
    assert head_step.eye_world_deg[-1] == pytest.approx(head_step.head_deg[-1], abs=0.01)
    assert head_step.max_eye_in_head_deg < 0.1 * np.max(np.abs(head_step.head_deg))


def test_an_eye_step_moves_the_head_by_a_tiny_angle(eye, head):
    """Fig. 7: bounded by the pair's angular momentum — the head turns back by at most Iₑ/Iₕ of the eye's
    rotation (the neck only lessens it) and returns to rest. The thesis reports about 0.0007°; this
    model gives tens of thousandths of a degree (README: why)."""
    motion = eye_step_head_motion(eye, head, None, angle_deg=20.0, duration_s=1.2)
    assert motion.eye_step_deg == pytest.approx(20.0, abs=0.1)
    assert 0.1 * motion.momentum_estimate_deg < motion.peak_head_deg <= motion.momentum_estimate_deg
    assert motion.peak_head_deg < 1e-2 * abs(motion.eye_step_deg)
    assert abs(motion.head_deg[-1]) < 0.2 * motion.peak_head_deg
