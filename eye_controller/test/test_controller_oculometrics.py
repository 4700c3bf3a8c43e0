"""Oculometrics against synthetic data with known, closed-form answers."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq
from scipy.spatial.transform import Rotation

from eye_controller import oculometrics as om
from eye_description.frames import from_gaze_angles, listing_rotation

RATE_HZ = 1000.0


def profile_angle(t, peak_velocity, accel_time, decel_time):
    """Angle (rad) of an asymmetric saccade whose speed is Vp·sin²(πt/2Ta) then Vp·cos²(πτ/2Td)."""
    t = np.asarray(t, dtype=float)
    accel = peak_velocity * (t / 2 - accel_time / (2 * np.pi) * np.sin(np.pi * t / accel_time))
    tau = t - accel_time
    decel = peak_velocity * (accel_time / 2 + tau / 2 + decel_time / (2 * np.pi) * np.sin(np.pi * tau / decel_time))
    total = peak_velocity * (accel_time + decel_time) / 2
    return np.where(t <= 0, 0.0, np.where(t <= accel_time, accel, np.where(tau <= decel_time, decel, total)))


def expected_boundaries(peak_velocity, accel_time, decel_time, level):
    """Closed-form onset and offset (s, from the saccade's start) where the speed crosses ``level``."""
    root = np.sqrt(level / peak_velocity)
    return 2 * accel_time / np.pi * np.arcsin(root), accel_time + 2 * decel_time / np.pi * np.arccos(root)


def saccade_sequence(specs, fixation=0.15, rate=RATE_HZ):
    """Concatenate saccades (axis, Vp, Ta, Td) separated by fixations; returns times, rotations, starts."""
    t = np.arange(0.0, fixation * (len(specs) + 1) + sum(ta + td for _, _, ta, td in specs), 1.0 / rate)
    current = from_gaze_angles(0.0, 0.0)
    pieces = []
    starts = []
    start = fixation
    for axis, vp, ta, td in specs:
        starts.append(start)
        pieces.append((start, np.asarray(axis, float) / np.linalg.norm(axis), vp, ta, td))
        start += ta + td + fixation
    rotations = []
    for time in t:
        r = current
        for s0, axis, vp, ta, td in pieces:
            r = Rotation.from_rotvec(axis * float(profile_angle(time - s0, vp, ta, td))) * r
        rotations.append(r)
    return t, Rotation.concatenate(rotations), starts


def test_angular_speed_of_a_constant_rotation_is_exact():
    t = np.linspace(0.0, 0.5, 501)
    axis = np.array([0.2, -0.5, 0.8]) / np.linalg.norm([0.2, -0.5, 0.8])
    omega = np.deg2rad(200.0)
    rot = Rotation.from_rotvec(np.outer(omega * t, axis)) * from_gaze_angles(0.3, -0.2, 0.1)
    np.testing.assert_allclose(om.angular_speed(t, rot), omega, rtol=1e-9)
    np.testing.assert_allclose(om.angular_speed(t, rot.as_quat()), omega, rtol=1e-9)


def test_detects_saccades_with_closed_form_onset_offset_amplitude_peak_and_skewness():
    specs = [((0, 0, 1), np.deg2rad(300), 0.020, 0.030),     # leftward, 7.5°
             ((0, -1, 0), np.deg2rad(450), 0.025, 0.060),    # upward, 21°
             ((0, 0.6, -0.8), np.deg2rad(500), 0.030, 0.110)]  # oblique, 35°
    t, rot, starts = saccade_sequence(specs)
    level = om.DEFAULT_BOUNDARY_THRESHOLD
    found = om.detect_saccades(t, rot)
    assert len(found) == len(specs)
    for saccade, (axis, vp, ta, td), start in zip(found, specs, starts):
        on, off = expected_boundaries(vp, ta, td, level)
        assert saccade.onset_s == pytest.approx(start + on, abs=3e-4)
        assert saccade.offset_s == pytest.approx(start + off, abs=3e-4)
        amplitude = profile_angle(off, vp, ta, td) - profile_angle(on, vp, ta, td)
        assert saccade.amplitude_rad == pytest.approx(amplitude, rel=2e-3)
        assert saccade.peak_velocity_rad_s == pytest.approx(vp, rel=1.5e-2)
        assert saccade.peak_velocity_rad_s <= vp * (1 + 1e-9)
        assert saccade.skewness == pytest.approx((ta - on) / (off - on), abs=0.02)
        # The flat top puts the sampled peak within the skewness tolerance of ta.
        assert saccade.acceleration_s == pytest.approx(ta - on, abs=0.02 * (off - on))
        assert saccade.acceleration_s + saccade.deceleration_s == pytest.approx(saccade.duration_s)
        assert saccade.as_dict()["amplitude_deg"] == pytest.approx(np.rad2deg(amplitude), rel=2e-3)


def test_profile_shape_has_the_closed_form_half_amplitude_time_and_plateau_share():
    specs = [((0, 0, 1), np.deg2rad(300), 0.040, 0.040),     # symmetric
             ((0, -1, 0), np.deg2rad(450), 0.025, 0.100)]    # long deceleration
    t, rot, starts = saccade_sequence(specs, rate=5000.0)
    level = om.DEFAULT_BOUNDARY_THRESHOLD
    for saccade, (axis, vp, ta, td), start in zip(om.detect_saccades(t, rot), specs, starts):
        on, off = expected_boundaries(vp, ta, td, level)
        start_angle = profile_angle(on, vp, ta, td)
        half = start_angle + 0.5 * (profile_angle(off, vp, ta, td) - start_angle)
        half_time = brentq(lambda x: profile_angle(x, vp, ta, td) - half, on, off)
        # Speed ≥ 0.9·Vp: the last part of the sin² rise and the first part of the cos² fall.
        plateau = ta * (1 - 2 / np.pi * np.arcsin(np.sqrt(0.9))) + td * 2 / np.pi * np.arccos(np.sqrt(0.9))
        shape = om.profile_shape(t, rot, saccade)
        assert shape["half_amplitude_fraction"] == pytest.approx((half_time - on) / (off - on), abs=2e-3)
        assert shape["plateau_fraction"] == pytest.approx(plateau / (off - on), abs=1e-2)
    symmetric, skewed = (om.profile_shape(t, rot, s)["half_amplitude_fraction"] for s in om.detect_saccades(t, rot))
    assert symmetric == pytest.approx(0.5, abs=2e-3) and skewed < 0.4
    # Sampled at 100 Hz (a camera's rate), the onset-to-offset interpolation still places the half point.
    coarse = slice(None, None, 50)
    for saccade, fine in zip(om.detect_saccades(t[coarse], rot[coarse]), (symmetric, skewed)):
        assert om.profile_shape(t[coarse], rot[coarse], saccade)["half_amplitude_fraction"] == pytest.approx(
            fine, abs=0.05)


def test_fixation_drift_below_threshold_is_not_a_saccade():
    t = np.arange(0.0, 2.0, 1.0 / RATE_HZ)
    drift = np.deg2rad(3.0) * t  # 3 °/s slow drift, below the 5 °/s boundary
    rot = Rotation.from_rotvec(np.outer(drift, [0, 0, 1]))
    assert om.detect_saccades(t, rot) == []


def test_duration_fit_recovers_an_exact_affine_main_sequence():
    amplitude = np.deg2rad(np.linspace(5, 40, 15))
    slope = 2.2e-3 / np.deg2rad(1.0)  # 2.2 ms/°
    duration = slope * amplitude + 0.021
    fit = om.fit_duration(amplitude, duration)
    assert fit.as_dict()["duration_slope_ms_per_deg"] == pytest.approx(2.2, rel=1e-9)
    assert fit.as_dict()["duration_intercept_ms"] == pytest.approx(21.0, rel=1e-9)
    assert fit.r2 == pytest.approx(1.0)
    noisy = duration + np.random.default_rng(1).normal(0, 0.003, duration.size)
    assert om.fit_duration(amplitude, noisy).r2 < 1.0


def test_velocity_fit_recovers_a_saturating_main_sequence():
    amplitude = np.deg2rad(np.linspace(2, 60, 40))
    vmax, constant = np.deg2rad(500.0), np.deg2rad(12.0)
    velocity = vmax * (1 - np.exp(-amplitude / constant))
    fit = om.fit_peak_velocity(amplitude, velocity)
    assert fit.as_dict()["vmax_dps"] == pytest.approx(500.0, rel=1e-6)
    assert fit.as_dict()["amp_constant_deg"] == pytest.approx(12.0, rel=1e-6)
    rng = np.random.default_rng(7)
    noisy = om.fit_peak_velocity(amplitude, velocity * (1 + rng.normal(0, 0.02, velocity.size)))
    assert noisy.vmax_rad_s == pytest.approx(vmax, rel=0.03)
    assert noisy.amp_constant_rad == pytest.approx(constant, rel=0.08)


def _noisy_main_sequence(count, seed):
    """Human-like main sequence (2.2 ms/deg + 21 ms; 500 deg/s, C 12 deg) with 5 ms and 5 % noise."""
    rng = np.random.default_rng(seed)
    amplitude = np.deg2rad(rng.uniform(5, 40, count))
    duration = 2.2e-3 / np.deg2rad(1.0) * amplitude + 0.021 + rng.normal(0, 0.005, count)
    velocity = np.deg2rad(500.0) * (1 - np.exp(-amplitude / np.deg2rad(12.0))) * (1 + rng.normal(0, 0.05, count))
    return amplitude, duration, velocity


def test_bootstrap_intervals_cover_the_true_main_sequence_and_narrow_as_one_over_root_n():
    # Over 40 independent data sets a 95 % interval should hold the true coefficient about 95 % of
    # the time (the binomial SD of the hit rate is 3.5 %; the percentile bootstrap runs a little low
    # on 40 points), and four times the saccades should halve its width.
    truth = np.array([2.2, 21.0, 500.0, 12.0])
    keys = ("duration_slope_ms_per_deg", "duration_intercept_ms", "vmax_dps", "amp_constant_deg")
    hits, widths = np.zeros(4), {40: [], 160: []}
    for seed in range(40):
        intervals = om.main_sequence_intervals(*_noisy_main_sequence(40, seed), resamples=150, seed=seed)
        bounds = np.array([intervals[k] for k in keys])
        hits += (bounds[:, 0] < truth) & (truth < bounds[:, 1])
        widths[40].append(bounds[:, 1] - bounds[:, 0])
    for seed in range(8):
        intervals = om.main_sequence_intervals(*_noisy_main_sequence(160, 100 + seed), resamples=150, seed=seed)
        widths[160].append(np.array([intervals[k][1] - intervals[k][0] for k in keys]))
    coverage = hits / 40
    assert np.all((coverage >= 0.83) & (coverage <= 1.0)), dict(zip(keys, coverage))
    ratio = np.mean(widths[160], axis=0) / np.mean(widths[40], axis=0)
    np.testing.assert_allclose(ratio, 0.5, rtol=0.2)


@pytest.mark.filterwarnings("ignore::RuntimeWarning", "ignore::scipy.stats.DegenerateDataWarning")
def test_bootstrap_intervals_are_exact_without_noise_and_reproducible():
    # Noise-free: every resample gives the same fit, a degenerate bootstrap distribution (scipy warns).
    amplitude = np.deg2rad(np.linspace(5, 40, 12))
    duration = 2.2e-3 / np.deg2rad(1.0) * amplitude + 0.021
    velocity = np.deg2rad(500.0) * (1 - np.exp(-amplitude / np.deg2rad(12.0)))
    intervals = om.main_sequence_intervals(amplitude, duration, velocity, resamples=50)
    np.testing.assert_allclose(intervals["duration_slope_ms_per_deg"], [2.2, 2.2], rtol=1e-6)
    np.testing.assert_allclose(intervals["vmax_dps"], [500.0, 500.0], rtol=1e-4)
    noisy = _noisy_main_sequence(30, seed=3)
    assert om.main_sequence_intervals(*noisy, resamples=50) == om.main_sequence_intervals(*noisy, resamples=50)
    with pytest.raises(ValueError, match="at least three"):
        om.main_sequence_intervals(amplitude[:2], duration[:2], velocity[:2])


def test_main_sequence_end_to_end_from_detected_saccades():
    """Saccades built on D = 2.2·A + 21 ms with a fixed 20 ms acceleration phase (skewness falls)."""
    amplitudes_deg = np.array([5.0, 10.0, 15.0, 20.0, 30.0, 40.0])
    specs = []
    for a_deg in amplitudes_deg:
        duration = 2.2e-3 * a_deg + 0.021
        vp = 2 * np.deg2rad(a_deg) / duration
        specs.append(((0, 0, 1), vp, 0.018, duration - 0.018))
    t, rot, _ = saccade_sequence(specs, fixation=0.1)
    found = om.detect_saccades(t, rot)
    assert len(found) == len(specs)
    expected = [np.subtract(*expected_boundaries(vp, ta, td, om.DEFAULT_BOUNDARY_THRESHOLD)[::-1])
                for _, vp, ta, td in specs]
    np.testing.assert_allclose([s.duration_s for s in found], expected, atol=5e-4)
    fit = om.fit_duration([s.amplitude_rad for s in found], [s.duration_s for s in found])
    assert fit.r2 > 0.99
    assert 1.8 < fit.as_dict()["duration_slope_ms_per_deg"] < 2.3  # truncated ends shorten the longest a little
    skew = [s.skewness for s in found]
    assert all(np.diff(skew) < 0)


def random_directions(rng, count, max_eccentricity_deg, primary=(1.0, 0.0, 0.0)):
    """Gaze directions uniformly spread within a cone about ``primary``."""
    ecc = np.deg2rad(max_eccentricity_deg) * np.sqrt(rng.uniform(0, 1, count))
    meridian = rng.uniform(0, 2 * np.pi, count)
    local = np.stack([np.cos(ecc), np.sin(ecc) * np.cos(meridian), np.sin(ecc) * np.sin(meridian)], axis=-1)
    return listing_rotation(np.asarray(primary)).apply(local)


def test_listing_plane_of_exact_listing_orientations_is_flat_and_straight_ahead():
    rng = np.random.default_rng(3)
    rot = listing_rotation(random_directions(rng, 300, 35))
    fit = om.fit_listing_plane(rot)
    assert fit.sd_rad < 1e-12
    np.testing.assert_allclose(fit.plane.normal, [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(fit.primary_direction, [1, 0, 0], atol=1e-12)


@pytest.mark.parametrize("primary_h_deg, primary_v_deg", [(0.0, 12.0), (-8.0, 5.0), (15.0, -10.0)])
def test_listing_plane_recovers_a_tilted_primary_position(primary_h_deg, primary_v_deg):
    """Orientations built by frames.listing_rotation about a tilted primary direction: the half-angle geometry."""
    rng = np.random.default_rng(11)
    primary = from_gaze_angles(np.deg2rad(primary_h_deg), np.deg2rad(primary_v_deg)).apply([1.0, 0, 0])
    rot = listing_rotation(random_directions(rng, 200, 30, primary), primary) * listing_rotation(primary)
    fit = om.fit_listing_plane(rot)
    assert fit.sd_rad < 1e-10
    np.testing.assert_allclose(fit.primary_direction, primary, atol=1e-9)
    assert fit.as_dict()["primary_vertical_deg"] == pytest.approx(primary_v_deg, abs=1e-6)


def test_listing_plane_thickness_equals_the_torsional_noise():
    rng = np.random.default_rng(5)
    sigma = np.deg2rad(0.5)
    count = 4000
    torsion = rng.normal(0, sigma, count)
    rot = listing_rotation(random_directions(rng, count, 15)) * Rotation.from_rotvec(np.outer(torsion, [1, 0, 0]))
    fit = om.fit_listing_plane(rot.as_quat())
    assert fit.sd_rad == pytest.approx(sigma, rel=0.06)
    np.testing.assert_allclose(fit.primary_direction, [1, 0, 0], atol=np.deg2rad(0.3))


def test_listing_plane_intervals_cover_the_true_thickness_and_primary_position():
    # 40 data sets of 50 Listing orientations with 0.5 deg of torsional noise: the 95 % intervals of
    # the SD and of the primary position (straight ahead) should hold the truth about 95 % of the time.
    sigma_deg, hits = 0.5, np.zeros(3)
    for seed in range(40):
        rng = np.random.default_rng(seed)
        torsion = rng.normal(0, np.deg2rad(sigma_deg), 50)
        rot = listing_rotation(random_directions(rng, 50, 15)) * Rotation.from_rotvec(np.outer(torsion, [1, 0, 0]))
        intervals = om.listing_plane_intervals(rot, resamples=300, seed=seed)
        for i, (key, truth) in enumerate((("sd_deg", sigma_deg), ("primary_horizontal_deg", 0.0),
                                          ("primary_vertical_deg", 0.0))):
            hits[i] += intervals[key][0] < truth < intervals[key][1]
    assert np.all(hits / 40 >= 0.83), hits / 40


def test_listing_plane_intervals_of_the_fewest_orientations_are_computed():
    # Three orientations (the shortest run a report analyses) are fitted exactly: the thickness is 0,
    # and the jackknife of BCa leaves two points, which span no plane: its resamples count as NaN.
    rng = np.random.default_rng(3)
    rot = listing_rotation(random_directions(rng, 3, 15))
    intervals = om.listing_plane_intervals(rot, resamples=50, seed=0)
    assert set(intervals) >= {"sd_deg", "primary_horizontal_deg", "primary_vertical_deg"}
    assert om.fit_listing_plane(rot).sd_rad < 1e-12


def test_plane_deviation_of_pure_torsion_is_the_torsion_angle():
    plane = om.Plane(np.array([1.0, 0, 0]), 0.0)
    torsion = np.deg2rad([-3.0, 0.0, 1.5, 4.9])
    rot = Rotation.from_rotvec(np.outer(torsion, [1, 0, 0]))
    np.testing.assert_allclose(om.plane_deviation(rot, plane), np.abs(torsion), atol=1e-15)
    in_plane = Rotation.from_rotvec([[0, 0.3, -0.2], [0, -0.5, 0.1]])
    np.testing.assert_allclose(om.plane_deviation(in_plane, plane), 0.0, atol=1e-15)


def test_bad_inputs_are_refused_with_a_reason():
    with pytest.raises(ValueError, match="xyzw"):
        om.as_rotation(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="non-finite"):
        om.as_rotation([[0, 0, 0, np.nan]])
    with pytest.raises(ValueError, match="increasing"):
        om.angular_speed([0.0, 0.0, 1.0], Rotation.identity(3))
    with pytest.raises(ValueError, match="three"):
        om.fit_duration([1.0], [2.0])
    with pytest.raises(ValueError, match="degenerate"):
        om.fit_listing_plane(Rotation.from_rotvec(np.outer([0.1, 0.2, 0.3], [0, 0, 1])))
    saccade = om.Saccade(0.0, 0.1, 0.1, 1.0, 0.05, Rotation.identity(), Rotation.identity())
    with pytest.raises(ValueError, match="plateau_level"):
        om.profile_shape(np.linspace(0, 0.1, 11), Rotation.identity(11), saccade, plateau_level=1.0)
    with pytest.raises(ValueError, match="no sample lies inside"):
        om.profile_shape(np.array([0.2, 0.3]), Rotation.identity(2), saccade)
