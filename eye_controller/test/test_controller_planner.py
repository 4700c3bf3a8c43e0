"""The planner on the real plant model: exact statics at the target, limits, refusals, duration search."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from eye_controller.execution import NonlinearPlant
from eye_controller.optimal_control import scan_durations, search_duration
from eye_controller.planner import (REFUSAL_REASONS, SAME_ORIENTATION_RAD, PlannerConfig, SaccadePlanner,
                                    UnsafeTrajectory)
from eye_controller.plant_models import PlantModels
from eye_controller.statistics import SaccadeRun
from eye_controller.targets import TorsionRule, direction_from_angles
from eye_description.calibration import apply_calibration, nominal_calibration
from eye_description.description import load_description, with_pulleys
from eye_description.frames import torsion_from_listing


@pytest.fixture(scope="module")
def plant():
    return PlantModels(load_description())


@pytest.fixture(scope="module")
def planner(plant):
    return SaccadePlanner(plant)


def listing(h_deg, v_deg):
    return TorsionRule().target(direction_from_angles(np.deg2rad(h_deg), np.deg2rad(v_deg)))


def test_plan_ends_on_the_exact_equilibrium_command(planner, plant):
    start = listing(0, 0)
    plan = planner.plan(listing(15, 5), start, plant.equilibrium(start))
    assert plan.accepted, plan.detail
    target_eq = plant.equilibrium(listing(15, 5))
    np.testing.assert_allclose(plan.knot_commands_rad[-1], target_eq.command, atol=1e-4)
    # The held goal keeps the loaded spindle at the statics angle: servo gain × error = r_s × tension.
    np.testing.assert_allclose(plant.servo_gain_n_m_per_rad * (target_eq.command - target_eq.spindle_rad),
                               plant.model.spindle_radius_m * target_eq.tensions_n, rtol=1e-12)


def test_the_trajectory_starts_with_a_speed_limited_transfer_from_the_measured_spindles(planner, plant):
    start = listing(0, 0)
    plan = planner.plan(listing(15, 5), start, plant.equilibrium(start))
    assert plan.accepted, plan.detail
    # At the first command already: the plan's own knots.
    times, commands = planner.trajectory(plan, plan.knot_commands_rad[0])
    np.testing.assert_array_equal(times, plan.knot_times_s)
    np.testing.assert_array_equal(commands, plan.knot_commands_rad)
    # 0.2 rad away: a first leg at no more than the planned speed, whole knot periods long, then the plan.
    away = plan.knot_commands_rad[0] + np.array([0.2, -0.1, 0.0, 0.05, 0.0, 0.0])
    times, commands = planner.trajectory(plan, away)
    period = planner.config.knot_period_s
    np.testing.assert_array_equal(commands[0], away)
    np.testing.assert_array_equal(commands[1:], plan.knot_commands_rad)
    assert times[1] == pytest.approx(period * np.ceil(0.2 / planner.limits.speed_max_rad_s[0] / period))
    np.testing.assert_allclose(times[1:] - times[1], plan.knot_times_s, atol=1e-12)
    assert np.all(np.abs(commands[1] - commands[0]) / times[1] <= planner.limits.speed_max_rad_s + 1e-12)
    assert planner.hardware_limits.command_violation(times, commands) == 0.0
    # Spindles beyond the position limits: nothing is sent.
    with pytest.raises(UnsafeTrajectory, match="exceed the motor limits"):
        planner.trajectory(plan, np.full(6, plant.motor_limits.position_max_rad[0] + 0.1))


def test_a_start_near_the_last_target_is_planned_from_its_exact_equilibrium(planner, plant):
    last = plant.equilibrium(listing(10, -5))
    nearby = last.rotation * Rotation.from_rotvec([0.0, 0.5 * SAME_ORIENTATION_RAD, 0.0])
    start, equilibrium = planner.resting_start(nearby, last)
    assert equilibrium is last and start is last.rotation
    farther = last.rotation * Rotation.from_rotvec([0.0, 2.0 * SAME_ORIENTATION_RAD, 0.0])
    start, equilibrium = planner.resting_start(farther, last)
    assert equilibrium is None and start is farther
    assert planner.resting_start(nearby, None) == (nearby, None)


@pytest.mark.slow
def test_open_loop_saccade_settles_on_target_without_slack(planner, plant):
    start = listing(-10, 5)
    start_eq = plant.equilibrium(start)
    plan = planner.plan_gaze(direction_from_angles(np.deg2rad(12), np.deg2rad(-8)), start, start_eq)
    assert plan.accepted, plan.detail
    run = NonlinearPlant(plant.description).run(start, start_eq.command, plan.command_at, plan.duration_s + 0.3)
    result = SaccadeRun(run.times_s, run.orientations, run.tensions_n, plan.target, plan.plan_time_s,
                        plan.duration_s, plant.model.min_tension_n)
    assert np.rad2deg(result.final_error_rad) < 0.2
    assert result.slack_samples == 0
    saccade = result.main_saccade()
    assert saccade is not None and np.rad2deg(saccade.amplitude_rad) == pytest.approx(
        np.rad2deg((start.inv() * plan.target).magnitude()), abs=1.0)
    hardware = planner.hardware_limits
    times, commands = plan.sampled(1e-3)
    assert hardware.command_violation(times, commands) == 0.0


@pytest.mark.slow
def test_where_the_model_is_uncertain_the_plan_keeps_a_less_damped_heavier_robot_taut(plant):
    """A robot with half the damping and 1.3 times the inertia (within 2 standard deviations of the tolerances):
    the model's plan lets its antagonist (MR) overshoot into slack; planned against the dynamic corner
    (``uncertainty_z`` 2), every cable stays taut, in a saccade of the same duration."""
    description = plant.description
    robot = NonlinearPlant(apply_calibration(description, nominal_calibration(description).replaced(
        {"eyeball.damping_scale": np.array(0.5), "eyeball.inertia_scale": np.array(1.3)})))
    start, direction = listing(-13.5, 7.7), direction_from_angles(np.deg2rad(15.2), np.deg2rad(21.5))
    lowest, durations = {}, {}
    for z in (0.0, 2.0):
        planner = SaccadePlanner(PlantModels(description, uncertainty_z=z))
        start_eq = planner.plant.equilibrium(start)
        plan = planner.plan_gaze(direction, start, start_eq)
        assert plan.accepted, plan.detail
        run = robot.run(start, start_eq.command, plan.command_at, plan.duration_s + 0.3)
        lowest[z], durations[z] = float(run.tensions_n.min()), plan.duration_s
    minimum = float(np.min(plant.model.min_tension_n))
    assert lowest[0.0] < minimum <= lowest[2.0]
    assert durations[2.0] <= durations[0.0] + 0.02


@pytest.mark.slow
@pytest.mark.parametrize("pulleys", ["fixed", "active"])
def test_with_pulleys_a_saccade_past_the_bare_eyes_adduction_limit_settles_on_target(pulleys):
    """40 deg adduction: refused without pulleys (the LR slips over the globe past 26.8 deg), planned,
    executed on the plant with the same routing and settled on target, every cable taut, with them."""
    routed = PlantModels(with_pulleys(load_description(), pulleys))
    planner = SaccadePlanner(routed)
    start = listing(0, 0)
    start_eq = routed.equilibrium(start)
    plan = planner.plan_gaze(direction_from_angles(np.deg2rad(40), 0.0), start, start_eq)
    assert plan.accepted, plan.detail
    run = NonlinearPlant(routed.description).run(start, start_eq.command, plan.command_at, plan.duration_s + 0.3)
    assert run_uses_the_routing(run, routed)
    result = SaccadeRun(run.times_s, run.orientations, run.tensions_n, plan.target, plan.plan_time_s,
                        plan.duration_s, routed.model.min_tension_n)
    assert np.rad2deg(result.final_error_rad) < 0.2 and result.slack_samples == 0


def run_uses_the_routing(run, plant):
    """The executed run's tensions are those of the routed model at its orientations and spindle angles."""
    tensions = plant.model.tensions(run.orientations.as_matrix()[-1], run.spindle_rad[-1])
    return np.allclose(tensions, run.tensions_n[-1], rtol=1e-9)


def test_target_outside_the_workspace_is_refused_with_the_statics_reason(planner, plant):
    start = listing(0, 0)
    plan = planner.plan_gaze(direction_from_angles(np.deg2rad(35), np.deg2rad(-30)), start, plant.equilibrium(start))
    assert not plan.accepted
    assert plan.reason == "outside_workspace" and plan.reason in REFUSAL_REASONS
    assert "target:" in plan.detail and len(plan.detail) > 20


def test_invalid_gaze_is_refused(planner, plant):
    start = listing(0, 0)
    plan = planner.plan_gaze([-1.0, 0.0, 0.0], start, plant.equilibrium(start))
    assert not plan.accepted and plan.reason == "invalid_target" and "behind the eye" in plan.detail


def test_impossible_tension_floor_gives_no_safe_plan(plant):
    """A margin so large that no command keeps every cable above it: refused, not emitted."""
    strict = SaccadePlanner(plant, PlannerConfig(tension_margin_n=4.0, max_duration_s=0.2))
    start = listing(0, 0)
    plan = strict.plan(listing(10, 0), start, plant.equilibrium(start))
    assert not plan.accepted and plan.reason == "no_safe_plan"
    assert plan.durations_evaluated_s and all(np.isinf(v) for v in plan.durations_evaluated_s.values())


@pytest.mark.slow
@pytest.mark.parametrize("start_deg, target_deg", [((0, 0), (6, 0)), ((5, -5), (-15, 10)), ((-15, 10), (20, -5))])
def test_duration_search_finds_the_exhaustive_scan_optimum(planner, plant, start_deg, target_deg):
    start, target = listing(*start_deg), listing(*target_deg)
    start_eq, target_eq = plant.equilibrium(start), plant.equilibrium(target)
    model = planner._path_model(start, start_eq, target, target_eq)
    problem = planner._problem(start_eq, target_eq, model.goal_eta, model.points[0].transition.shape[0])

    def cost(knots):
        return planner._solve_duration(problem, model, knots).total_cost

    highest = int(round(0.45 / planner.config.knot_period_s))
    scan = scan_durations(cost, 1, highest)
    for guess in (1, 12, highest):
        assert search_duration(cost, 1, highest, guess).best_knots == scan.best_knots


@pytest.mark.slow
def test_free_torsion_picks_the_cheapest_equilibrium_pointing_at_the_target(plant):
    free = SaccadePlanner(plant, PlannerConfig(torsion=TorsionRule(mode="free")))
    listing_planner = SaccadePlanner(plant)
    start = listing(-5, 0)
    start_eq = plant.equilibrium(start)
    direction = direction_from_angles(np.deg2rad(15), np.deg2rad(10))
    plan = free.plan_gaze(direction, start, start_eq)
    assert plan.accepted, plan.detail
    np.testing.assert_allclose(plan.target.apply([1.0, 0.0, 0.0]), direction, atol=1e-9)
    chosen = float(torsion_from_listing(plan.target))
    family = TorsionRule(mode="free")
    for offset_deg in (-4.0, -1.0, 1.0, 4.0):
        other = family.torsion_family(direction, [chosen + np.deg2rad(offset_deg)])[0]
        alternative = listing_planner.plan(other, start, start_eq)
        if alternative.accepted:
            assert plan.costs["total"] <= alternative.costs["total"] + 1e-9


def test_path_cost_keeps_the_predicted_orientation_near_the_single_axis_path(plant):
    """From an eccentric start the paper's cost alone lets the path bow out; J_path pulls it back."""
    from dataclasses import replace

    from eye_controller.optimal_control import CostWeights

    start, target = listing(26.5, 17.3), listing(10.5, -5.1)
    start_eq = plant.equilibrium(start)

    def largest_distance_from_path(weights):
        plan = SaccadePlanner(plant, PlannerConfig(weights=weights)).plan(target, start, start_eq)
        assert plan.accepted, plan.detail
        eta = (start.inv() * plan.predicted_orientations).as_rotvec()
        goal = (start.inv() * target).as_rotvec()
        across = eta - np.outer(eta @ goal / (goal @ goal), goal)
        return float(np.max(np.linalg.norm(across, axis=1)))

    free_path = largest_distance_from_path(replace(CostWeights(), path=0.0))
    with_path = largest_distance_from_path(CostWeights())
    assert with_path < 0.5 * free_path
