"""Property-based: over random starts and targets, every emitted command is within the motor limits
and every refusal carries a reason. And inside the known workspace (both ends have a stable no-slack
equilibrium, by the plant's statics) nearly every target gets a plan, so a planner that refused
everything fails."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import event, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from eye_controller.planner import REFUSAL_REASONS, SaccadePlanner
from eye_controller.plant_models import PlantModels
from eye_controller.targets import TorsionRule, direction_from_angles
from eye_description.description import load_description

PLANT = PlantModels(load_description())
PLANNER = SaccadePlanner(PLANT)
HARDWARE = PLANNER.hardware_limits
#: The least share of plans accepted where both ends lie in the workspace (the batches accept all).
MIN_ACCEPTED_INSIDE = 0.9

degrees = st.floats(min_value=-50.0, max_value=50.0, allow_nan=False)
torsions = st.floats(min_value=-20.0, max_value=20.0, allow_nan=False)


def listing(h_deg, v_deg):
    return TorsionRule().target(direction_from_angles(np.deg2rad(h_deg), np.deg2rad(v_deg)))


def inside_workspace(start: Rotation, target: Rotation) -> bool:
    return PLANT.equilibrium(start).feasible and PLANT.equilibrium(target).feasible


def check(plan):
    """A safe plan, or a refusal with a reason."""
    if plan.accepted:
        for period in (1e-3, PLANNER.config.knot_period_s):      # as sampled by a driver, and the knots
            times, commands = plan.sampled(period)
            assert np.all(np.isfinite(commands))
            assert HARDWARE.command_violation(times, commands) == 0.0
        assert np.all(plan.predicted_tensions_n[1:] >= HARDWARE.tension_min_n - 1e-6)
        assert plan.reason == "" and np.isfinite(plan.duration_s)
    else:
        assert plan.reason in REFUSAL_REASONS
        assert isinstance(plan.detail, str) and len(plan.detail) > 10
        assert plan.knot_commands_rad is None


def check_share_inside(outcomes: list[tuple[bool, bool]], min_inside: int) -> None:
    """Of the examples inside the workspace (at least ``min_inside`` of them), most were planned."""
    inside = [accepted for is_inside, accepted in outcomes if is_inside]
    assert len(inside) >= min_inside, f"only {len(inside)} examples inside the workspace: too few to judge"
    assert np.mean(inside) >= MIN_ACCEPTED_INSIDE, f"{sum(inside)} of {len(inside)} in-workspace targets planned"


@pytest.mark.slow
@given(degrees, degrees, degrees, degrees, torsions)
@settings(max_examples=40, deadline=None, derandomize=True)
def test_orientation_targets_give_safe_plans_or_reasoned_refusals(h0, v0, h1, v1, torsion):
    start = listing(h0 * 0.7, v0 * 0.7)
    target = listing(h1, v1) * Rotation.from_rotvec([np.deg2rad(torsion), 0.0, 0.0])
    plan = PLANNER.plan(target, start)
    event("accepted" if plan.accepted else f"refused: {plan.reason}")
    check(plan)


@pytest.mark.slow
@given(degrees, degrees, st.floats(min_value=-1.5, max_value=1.5), st.floats(min_value=-1.5, max_value=1.5),
       st.floats(min_value=-1.0, max_value=1.0))
@settings(max_examples=30, deadline=None, derandomize=True)
def test_gaze_targets_give_safe_plans_or_reasoned_refusals(h0, v0, x, y, z):
    """Any direction vector, including backward, tiny or degenerate ones."""
    start = listing(h0 * 0.6, v0 * 0.6)
    plan = PLANNER.plan_gaze(np.array([x, y, z]), start)
    event("accepted" if plan.accepted else f"refused: {plan.reason}")
    check(plan)


@pytest.mark.slow
def test_inside_the_workspace_nearly_every_target_gets_a_plan():
    """Seeded pairs (not Hypothesis's examples, which change with the modules a session has loaded) of
    Listing's-law starts within ±14° and targets within ±20°: most have both ends in the workspace, and
    of those at least :data:`MIN_ACCEPTED_INSIDE` are planned, within the limits."""
    outcomes = []
    for h0, v0, h1, v1 in np.random.default_rng(7).uniform(-20.0, 20.0, (24, 4)):
        start, target = listing(h0 * 0.7, v0 * 0.7), listing(h1, v1)
        plan = PLANNER.plan(target, start)
        check(plan)
        outcomes.append((inside_workspace(start, target), plan.accepted))
    check_share_inside(outcomes, min_inside=20)
