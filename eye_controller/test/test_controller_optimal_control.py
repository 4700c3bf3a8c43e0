"""The QP machinery against optima known in closed form, and the duration search against a scan.

The toy plant is the static one, ``x_{k+1} = u_{k+1}`` (the orientation is the
command): then the energy term is minimised by a straight ramp for any final
command, and the final command minimises a scalar quadratic per axis, clipped by
the speed limit and by a tension floor. Everything below is derived on paper,
not computed by the code under test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from eye_controller.optimal_control import (ENERGY_STEP_S, AffineModelSequence, CommandLimits, CostWeights,
                                            HorizonProblem, first_order_hold, scan_durations, search_duration,
                                            solve_horizon)
from eye_controller.qp import SOLVERS, QuadraticProgram, solve

M = 3
H = 0.005
TAIL = 4


def static_plant(steps: int, tension_offset: float = 10.0) -> AffineModelSequence:
    """x_{k+1} = u_{k+1}; tension T = t0 − u per axis (pulling a cable shortens it)."""
    return AffineModelSequence.time_invariant(np.zeros((M, M)), np.zeros((M, M)), np.eye(M), np.zeros(M),
                                              np.zeros((M, M)), -np.eye(M), np.full(M, tension_offset), steps)


def toy_problem(goal, u0=None, weights=None, speed=1e3, tension_min=-1e3, desired=None) -> HorizonProblem:
    goal = np.asarray(goal, dtype=float)
    return HorizonProblem(
        initial_state=np.zeros(M) if u0 is None else np.asarray(u0, float),
        initial_command=np.zeros(M) if u0 is None else np.asarray(u0, float),
        goal=goal, orientation_map=np.eye(M),
        desired_command=goal if desired is None else np.asarray(desired, float),
        limits=CommandLimits(np.full(M, -10.0), np.full(M, 10.0), np.full(M, speed), np.full(M, tension_min)),
        weights=weights or CostWeights(accuracy=3.0, energy=2.0, equilibrium=1.0, last_command=5.0),
        knot_period_s=H, tail_knots=TAIL)


def closed_form_final(problem: HorizonProblem, knots: int) -> np.ndarray:
    """argmin over U_N of λx(U_N−g)² + (a/N)(U_N−U0)² + λu(U_N−u_des)², a = λe·δ/h (ramp energy)."""
    w = problem.weights
    a = w.energy * ENERGY_STEP_S / H / knots
    return ((w.accuracy * problem.goal + a * problem.initial_command + w.last_command * problem.desired_command)
            / (w.accuracy + a + w.last_command))


def closed_form_cost(problem: HorizonProblem, knots: int, final: np.ndarray) -> float:
    w = problem.weights
    a = w.energy * ENERGY_STEP_S / H / knots
    return float(w.duration_cost(knots * H) + w.accuracy * np.sum((final - problem.goal) ** 2)
                 + a * np.sum((final - problem.initial_command) ** 2)
                 + w.last_command * np.sum((final - problem.desired_command) ** 2))


@pytest.mark.parametrize("solver", SOLVERS)
def test_unconstrained_optimum_is_the_closed_form_ramp(solver):
    problem = toy_problem(goal=[0.3, -0.2, 0.1], desired=[0.25, -0.15, 0.12])
    knots = 7
    solution = solve_horizon(problem, static_plant(knots + TAIL), knots, solver=solver)
    assert solution.status == "optimal"
    final = closed_form_final(problem, knots)
    ramp = np.outer(np.arange(knots + 1) / knots, final)
    np.testing.assert_allclose(solution.commands[:knots + 1], ramp, atol=2e-5)
    np.testing.assert_allclose(solution.commands[knots + 1:], np.tile(final, (TAIL, 1)), atol=2e-5)
    assert solution.total_cost == pytest.approx(closed_form_cost(problem, knots, final), rel=1e-5, abs=1e-9)
    # The static plant's predicted orientation is the command itself.
    np.testing.assert_allclose(solution.states[1:], solution.commands[1:], atol=1e-9)


@pytest.mark.parametrize("solver", SOLVERS)
def test_speed_limit_clips_the_final_command_exactly(solver):
    knots, speed = 6, 5.0                       # at most 6 · 5 rad/s · 5 ms = 0.15 rad per axis
    problem = toy_problem(goal=[0.4, -0.05, -0.3], speed=speed)
    solution = solve_horizon(problem, static_plant(knots + TAIL), knots, solver=solver)
    reach = knots * speed * H
    final = np.clip(closed_form_final(problem, knots), -reach, reach)
    np.testing.assert_allclose(solution.commands[knots], final, atol=2e-5)
    np.testing.assert_allclose(solution.commands[:knots + 1], np.outer(np.arange(knots + 1) / knots, final), atol=2e-5)
    assert problem.limits.command_violation(np.arange(knots + 1) * H, solution.commands[:knots + 1]) < 1e-6


@pytest.mark.parametrize("solver", SOLVERS)
def test_tension_floor_binds_on_the_final_command(solver):
    knots = 5
    problem = toy_problem(goal=[0.5, 0.2, -0.4], tension_min=9.7)   # T = 10 − u ≥ 9.7  ⇔  u ≤ 0.3
    solution = solve_horizon(problem, static_plant(knots + TAIL), knots, solver=solver)
    final = np.minimum(closed_form_final(problem, knots), 0.3)
    np.testing.assert_allclose(solution.commands[knots], final, atol=2e-5)
    assert np.min(solution.tensions[1:]) >= 9.7 - 1e-6


@pytest.mark.parametrize("solver", SOLVERS)
def test_a_scenario_robot_keeps_its_own_tensions_above_the_floor_under_the_same_commands(solver):
    """The robust plan: a second robot whose cables are 0.1 N slacker (T = 9.9 − u) must also keep T ≥ 9.7, so
    u ≤ 0.2 binds instead of the model's u ≤ 0.3; cost and prediction stay the model's."""
    knots = 5
    problem = toy_problem(goal=[0.5, 0.2, -0.4], tension_min=9.7)
    solution = solve_horizon(problem, static_plant(knots + TAIL), knots, solver=solver,
                             scenarios=(static_plant(knots + TAIL, tension_offset=9.9),))
    final = np.minimum(closed_form_final(problem, knots), 0.2)
    np.testing.assert_allclose(solution.commands[knots], final, atol=2e-5)
    np.testing.assert_allclose(solution.tensions[1:], 10.0 - solution.commands[1:], atol=1e-9)   # the model's
    assert np.min(9.9 - solution.commands[1:]) >= 9.7 - 1e-6
    assert solution.total_cost == pytest.approx(closed_form_cost(problem, knots, final), rel=1e-5, abs=1e-9)


@pytest.mark.parametrize("solver", SOLVERS)
def test_impossible_tension_floor_is_reported_infeasible(solver):
    problem = toy_problem(goal=[0.1, 0.1, 0.1], tension_min=50.0)  # needs u ≤ −40, below the position limit −10
    solution = solve_horizon(problem, static_plant(4 + TAIL), 4, solver=solver)
    assert solution.status == "infeasible"
    assert solution.total_cost == math.inf


def test_solvers_agree_on_a_dynamic_plant_with_active_constraints():
    """A damped second-order axis per motor (ω̇ = −k(x−u) − d ω): all four solvers, one optimum."""
    k, d = 400.0, 30.0
    a = np.block([[np.zeros((M, M)), np.eye(M)], [-k * np.eye(M), -d * np.eye(M)]])
    b = np.vstack([np.zeros((M, M)), k * np.eye(M)])
    phi, g0, g1 = first_order_hold(a, b, H)
    knots = 10
    model = AffineModelSequence.time_invariant(phi, g0, g1, np.zeros(2 * M), np.zeros((M, 2 * M)), -np.eye(M),
                                               np.full(M, 10.0), knots + TAIL)
    problem = HorizonProblem(np.zeros(2 * M), np.zeros(M), np.array([0.3, -0.2, 0.25]),
                             np.hstack([np.eye(M), np.zeros((M, M))]), np.array([0.3, -0.2, 0.25]),
                             CommandLimits(np.full(M, -1.0), np.full(M, 1.0), np.full(M, 8.0), np.full(M, 9.65)),
                             CostWeights(accuracy=1e3, energy=1.0, equilibrium=1e3, last_command=1e2), H, TAIL)
    solutions = {name: solve_horizon(problem, model, knots, solver=name) for name in SOLVERS}
    reference = solutions["clarabel"]
    assert reference.status == "optimal"
    assert np.max(reference.commands) > 0.3         # the tension floor (u ≤ 0.35) is near: it shapes the pulse
    for name, solution in solutions.items():
        assert solution.status == "optimal", name
        assert solution.total_cost == pytest.approx(reference.total_cost, rel=1e-4), name
        np.testing.assert_allclose(solution.commands, reference.commands, atol=2e-3, err_msg=name)
        assert np.min(solution.tensions[1:]) >= 9.65 - 1e-5, name


def test_first_order_hold_matches_the_continuous_system_under_a_ramp():
    rng = np.random.default_rng(3)
    a = np.array([[0.0, 1.0], [-300.0, -25.0]])
    b = np.array([[0.0, 0.0], [200.0, -80.0]])
    x0, u0, u1 = rng.normal(size=2), rng.normal(size=2), rng.normal(size=2)
    phi, g0, g1 = first_order_hold(a, b, H)

    def rhs(t, x):
        return a @ x + b @ (u0 + (u1 - u0) * t / H)

    exact = solve_ivp(rhs, (0.0, H), x0, rtol=1e-12, atol=1e-14).y[:, -1]
    np.testing.assert_allclose(phi @ x0 + g0 @ u0 + g1 @ u1, exact, rtol=1e-8, atol=1e-10)


def test_qp_layer_rejects_an_unknown_solver():
    program = QuadraticProgram(np.eye(1), np.zeros(1), np.zeros(1), np.ones(1), np.zeros((0, 1)), np.zeros(0),
                               np.zeros(0))
    with pytest.raises(ValueError, match="unknown QP solver"):
        solve(program, "cplex")


def closed_form_duration_cost(problem: HorizonProblem, knots: int) -> float:
    return closed_form_cost(problem, knots, closed_form_final(problem, knots))


@pytest.mark.parametrize("seed", range(40))
def test_duration_search_finds_the_scan_optimum_of_the_closed_form_cost(seed):
    """J(N) = λp(1 − 1/(1+βNh)) + J*(N), J* from the closed form; the search equals the exhaustive scan."""
    rng = np.random.default_rng(seed)
    weights = CostWeights(accuracy=rng.uniform(1, 100), duration=rng.uniform(0.1, 2.0),
                          discount=rng.uniform(1, 20), energy=rng.uniform(0.5, 50),
                          equilibrium=1.0, last_command=rng.uniform(1, 100))
    problem = toy_problem(goal=rng.uniform(-1, 1, M), weights=weights)
    scan = scan_durations(lambda n: closed_form_duration_cost(problem, n), 1, 120)
    search = search_duration(lambda n: closed_form_duration_cost(problem, n), 1, 120, int(rng.integers(1, 120)))
    assert search.best_knots == scan.best_knots
    assert search.evaluations < scan.evaluations


@pytest.mark.parametrize("seed", range(10))
def test_duration_search_walks_out_of_infeasible_durations(seed):
    """Below the speed limit's minimum duration the QP is infeasible (+inf); the search still matches the scan."""
    rng = np.random.default_rng(100 + seed)
    goal = rng.uniform(-0.6, 0.6, M)
    problem = toy_problem(goal=goal, speed=4.0,
                          weights=CostWeights(accuracy=50, duration=1.0, discount=10.0, energy=5.0, last_command=50))
    problem_hard = HorizonProblem(**{**problem.__dict__, "limits": CommandLimits(
        np.full(M, -10.0), np.full(M, 10.0), np.full(M, 4.0), np.full(M, -1e3))})
    minimum = math.ceil(np.max(np.abs(goal)) / (4.0 * H))

    def cost(n: int) -> float:
        if n < minimum:          # the ramp to the goal cannot be done: model it as the planner's +inf
            return math.inf
        return solve_horizon(problem_hard, static_plant(n + TAIL), n).total_cost

    scan = scan_durations(cost, 1, minimum + 30)
    search = search_duration(cost, 1, minimum + 30, 1)
    assert search.best_knots == scan.best_knots
    assert search.best_knots >= minimum
