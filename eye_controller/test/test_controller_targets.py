"""Targets: Listing's law from a chosen primary position, the half-angle rule, and invalid input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from eye_controller.targets import (TargetError, TorsionRule, checked_quaternion, direction_from_angles,
                                   random_saccades, saccade_walk)
from eye_description.frames import as_gaze_angles, gaze_direction, torsion_from_listing

angles = st.floats(min_value=-np.deg2rad(40), max_value=np.deg2rad(40))


@given(angles, angles)
@settings(max_examples=60, deadline=None)
def test_listing_target_points_at_the_direction_with_zero_torsion(h, v):
    direction = direction_from_angles(h, v)
    target = TorsionRule().target(direction)
    np.testing.assert_allclose(gaze_direction(target), direction, atol=1e-12)
    assert abs(torsion_from_listing(target)) < 1e-12
    assert abs(target.as_rotvec()[0]) < 1e-12          # rotation vector in Listing's plane x = 0


@given(angles, angles, angles, angles)
@settings(max_examples=60, deadline=None)
def test_half_angle_rule_from_a_listing_start_reproduces_listing_law(h0, v0, h1, v1):
    """Saccade axes in the plane tilted by half the start's eccentricity ⇔ both ends obey Listing's law."""
    rule = TorsionRule()
    start = rule.target(direction_from_angles(h0, v0))
    direction = direction_from_angles(h1, v1)
    half_angle = TorsionRule(velocity_plane_gain=0.5).target(direction, start=start)
    assert (half_angle * rule.target(direction).inv()).magnitude() < 1e-9


def test_other_velocity_plane_gains_tilt_the_target_out_of_listing_plane():
    rule = TorsionRule()
    start = rule.target(direction_from_angles(np.deg2rad(30), np.deg2rad(20)))
    direction = direction_from_angles(np.deg2rad(-10), np.deg2rad(-20))
    torsions = [float(torsion_from_listing(TorsionRule(velocity_plane_gain=g).target(direction, start=start)))
                for g in (0.0, 0.5, 1.0)]
    assert abs(torsions[1]) < 1e-9
    assert abs(torsions[0]) > np.deg2rad(1.0) and abs(torsions[2]) > np.deg2rad(1.0)
    assert np.sign(torsions[0]) == -np.sign(torsions[2])


def test_tilted_primary_direction_tilts_listing_plane():
    primary = direction_from_angles(0.0, np.deg2rad(10))       # primary position 10 deg up
    rule = TorsionRule(primary_direction=primary)
    np.testing.assert_allclose(gaze_direction(rule.target(primary)), primary, atol=1e-12)
    np.testing.assert_allclose(rule.target(primary).as_rotvec(), rule.primary_orientation.as_rotvec(), atol=1e-12)
    # Rotations from primary position to any target have axes perpendicular to the primary direction.
    for h, v in [(0.3, 0.1), (-0.4, -0.2), (0.1, 0.5)]:
        relative = rule.target(direction_from_angles(h, v)) * rule.primary_orientation.inv()
        assert abs(relative.as_rotvec() @ primary) < 1e-12


def test_free_mode_family_points_at_the_target_with_the_requested_torsion():
    direction = direction_from_angles(0.2, -0.3)
    family = TorsionRule(mode="free").torsion_family(direction, [-0.1, 0.0, 0.2])
    np.testing.assert_allclose(gaze_direction(family), np.tile(direction, (3, 1)), atol=1e-12)
    np.testing.assert_allclose(torsion_from_listing(family), [-0.1, 0.0, 0.2], atol=1e-12)


@pytest.mark.parametrize("direction, match", [([np.nan, 0, 1], "finite"), ([0, 0, 0], "zero length"),
                                               ([-1, 0.1, 0], "behind the eye"), ([1, 2], "finite 3-vector")])
def test_invalid_directions_are_refused_with_the_reason(direction, match):
    with pytest.raises(TargetError, match=match):
        TorsionRule().target(direction)


@pytest.mark.parametrize("quaternion, match", [([0, 0, 0, 2], "unit norm"), ([0, np.inf, 0, 1], "finite")])
def test_invalid_quaternions_are_refused_with_the_reason(quaternion, match):
    with pytest.raises(TargetError, match=match):
        checked_quaternion(quaternion)
    assert checked_quaternion(Rotation.from_rotvec([0.1, 0.2, 0.3]).as_quat()).magnitude() > 0


def _left_of_20_deg_is_infeasible(orientation: Rotation) -> bool:
    """A stand-in workspace for the generators: no gaze more than 20 deg to the left."""
    return as_gaze_angles(orientation)[0] <= np.deg2rad(20.0)


def _gaze_angle_deg(start: Rotation, target: Rotation) -> float:
    return float(np.rad2deg(np.arccos(np.clip(gaze_direction(start) @ gaze_direction(target), -1.0, 1.0))))


def test_random_saccades_are_seeded_listing_saccades_of_the_asked_amplitudes_inside_the_workspace():
    pairs = random_saccades(_left_of_20_deg_is_infeasible, 40, 5.0, 30.0, seed=3, eccentricity_deg=25.0)
    assert len(pairs) == 40
    listing = TorsionRule()
    for start, direction in pairs:
        target = listing.target(direction)
        amplitude = _gaze_angle_deg(start, target)
        assert 5.0 - 1e-9 <= amplitude <= 30.0 + 1e-9
        assert abs(torsion_from_listing(start)) < 1e-12 and abs(torsion_from_listing(target)) < 1e-12
        assert np.all(np.abs(np.rad2deg(as_gaze_angles(start)[:2])) <= 25.0 + 1e-9)
        assert np.all(np.abs(np.rad2deg(as_gaze_angles(target)[:2])) <= 25.0 + amplitude + 1e-9)
        assert _left_of_20_deg_is_infeasible(start) and _left_of_20_deg_is_infeasible(target)
    again = random_saccades(_left_of_20_deg_is_infeasible, 40, 5.0, 30.0, seed=3, eccentricity_deg=25.0)
    assert all(np.allclose(a[1], b[1], rtol=0, atol=0) for a, b in zip(pairs, again))
    other = random_saccades(_left_of_20_deg_is_infeasible, 40, 5.0, 30.0, seed=4, eccentricity_deg=25.0)
    assert not np.allclose([p[1] for p in pairs], [p[1] for p in other])


def test_saccade_walk_chains_targets_from_primary_position_inside_the_workspace():
    targets = saccade_walk(_left_of_20_deg_is_infeasible, 30, 5.0, 40.0, seed=0)
    starts = [TorsionRule().primary_orientation] + targets[:-1]
    for start, target in zip(starts, targets):
        assert 5.0 - 1e-9 <= _gaze_angle_deg(start, target) <= 40.0 + 1e-9
        assert abs(torsion_from_listing(target)) < 1e-12
        assert np.all(np.abs(np.rad2deg(as_gaze_angles(target)[:2])) <= 30.0 + 1e-9)
        assert _left_of_20_deg_is_infeasible(target)
    with pytest.raises(RuntimeError, match="no feasible saccade"):
        saccade_walk(lambda orientation: False, 1, 5.0, 40.0, seed=0, max_tries=20)

