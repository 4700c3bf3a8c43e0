"""The error-state Kalman filter (eye_vision.fusion) on a gyro that is not its model, and its input rules.

The sensors differ from the filter's model: the simulated BMI088 (eye_plant_sim.imu) draws its turn-on
bias, scale factor and misalignment from the data sheet's tolerances and they are unknown to the
filter; vision has noise and a jittered delay. The truth is a rotation integrated exactly from
piecewise-constant angular velocities (one per IMU period), so the gyro's integral is the truth's.
"""

import math

import numpy as np
import pytest

from eye_description.head import load_head
from eye_plant_sim import so3
from eye_plant_sim.imu import SimulatedImu, body_specific_force
from eye_vision.fusion import FusionNoise, OrientationFilter

SPEC = load_head().imu
PERIOD = 1.0 / SPEC.rate_hz
NOISE = FusionNoise.from_imu_spec(SPEC)
REST_FORCE = body_specific_force(np.eye(3), np.zeros(3), np.zeros(3), np.zeros(3), SPEC.gravity_m_s2)


def saccade_truth(duration_s, rest_s=1.0, every_s=0.4, amplitude_deg=15.0, saccade_s=0.05, seed=0):
    """Eye orientations (in the world) and angular velocities (eye frame) at the IMU's sample times: rest,
    then min-jerk saccades about random axes in the gaze plane, each followed by a fixation; exact
    (each saccade turns about one body axis: ``R(t) = R₀ exp(a θ(t))``, ``ω = a θ̇(t)``)."""
    rng = np.random.default_rng(seed)
    times = np.arange(1, int(round(duration_s / PERIOD)) + 1) * PERIOD
    rotations, rates = np.tile(np.eye(3), (times.size, 1, 1)), np.zeros((times.size, 3))
    start, base = rest_s, np.eye(3)
    while start < duration_s:
        axis = np.array([0.0, *rng.normal(size=2)])
        axis /= np.linalg.norm(axis)
        inside = times >= start
        f = np.clip((times[inside] - start) / saccade_s, 0.0, 1.0)
        angle = np.radians(amplitude_deg) * (10 * f ** 3 - 15 * f ** 4 + 6 * f ** 5)
        rotations[inside] = base @ so3.exp(angle[:, None] * axis)
        rates[inside] = (np.radians(amplitude_deg) / saccade_s * 30.0 * f ** 2 * (1 - f) ** 2)[:, None] * axis
        base = base @ so3.exp(np.radians(amplitude_deg) * axis)
        start += every_s
    return rotations, rates


def run(eye, head=None, seed=0, vision_sigma_rad=None, latency_s=0.040, jitter_s=0.010,
        use_head_gyro=False, noise=NOISE, spec=SPEC, last_image_s=math.inf):
    """Feed a filter the IMU samples and the delayed 30 Hz vision (images up to ``last_image_s``) of a truth
    ``eye`` (and ``head``), each ``(rotations in the world, rates)`` at the IMU's times (a fixed head when
    None); return the eye in the head, the estimates, the filter and the eye's IMU."""
    rng = np.random.default_rng(seed + 500)
    sigma = noise.vision_sigma_rad if vision_sigma_rad is None else vision_sigma_rad
    eye_imu = SimulatedImu(spec, spec.eye_mount_m, seed)
    head_imu = SimulatedImu(spec, spec.head_mount_m, seed + 1)
    eye_world, eye_rates = eye
    head_world, head_rates = head if head is not None else (np.tile(np.eye(3), (len(eye_rates), 1, 1)),
                                                            np.zeros_like(eye_rates))
    fusion = OrientationFilter(noise, head_gyro=use_head_gyro)
    truth, estimates, arrivals = [], [], []
    next_frame = 0.0
    for k in range(len(eye_rates)):
        stamp = (k + 1) * PERIOD
        in_head = head_world[k].T @ eye_world[k]
        truth.append(in_head)
        if next_frame <= stamp <= last_image_s:
            next_frame += 1.0 / 30.0
            measured = in_head @ so3.exp(rng.normal(0.0, sigma, 3))
            arrivals.append((stamp + latency_s + rng.uniform(0.0, jitter_s), stamp, measured))
        for arrival in [a for a in arrivals if a[0] <= stamp]:
            arrivals.remove(arrival)
            fusion.add_vision(arrival[1], arrival[2])
        # The filter reads the gyros only; the accelerometers are given the force at rest.
        eye_gyro = eye_imu.measure(eye_rates[k], REST_FORCE)[0]
        head_gyro = head_imu.measure(head_rates[k], REST_FORCE)[0]
        estimates.append(fusion.add_imu(stamp, eye_gyro, head_gyro if use_head_gyro else None))
    return np.array(truth), estimates, fusion, eye_imu


def errors_deg(truth, estimates, from_index=0):
    return np.array([math.degrees(float(np.linalg.norm(so3.log(e.rotation.T @ t))))
                     for t, e in zip(truth[from_index:], estimates[from_index:])])


def test_the_noise_model_is_the_data_sheets():
    """The filter's assumptions come from the BMI088's figures (head.yaml), not from the simulated unit."""
    assert NOISE.gyro_noise_density_rad_s_rt_hz == SPEC.gyro_noise_density_rad_s_rt_hz
    assert NOISE.gyro_initial_bias_rad_s == SPEC.gyro_zero_rate_offset_rad_s
    assert NOISE.gyro_scale_error == pytest.approx(math.hypot(SPEC.gyro_scale_factor_error,
                                                              math.sqrt(2.0) * SPEC.gyro_cross_axis))


def test_fused_orientation_beats_gyro_and_vision_through_saccades_and_learns_the_bias():
    """Paper 003's drift removed: over 2.2 s of 15° saccades (after 1 s at rest) the fused error stays within the issue's targets
    (fixation RMS ≤ 0.05°, saccades ≤ 0.5°), below the noisy delayed vision's, and the bias estimate ends
    within a tenth of the data sheet's 1 °/s zero-rate offset of the unit's true bias."""
    eye = saccade_truth(3.2)
    rates = eye[1]
    truth, estimates, fusion, imu = run(eye)
    first = int(1.0 / PERIOD)
    assert all(e is not None for e in estimates[first:])
    errors = errors_deg(truth, estimates, first)
    moving = np.linalg.norm(rates[first:], axis=1) > math.radians(30.0)
    still = np.linalg.norm(rates[first:], axis=1) < math.radians(5.0)
    assert moving.sum() > 80 and still.sum() > 400
    assert math.sqrt(np.mean(errors[still] ** 2)) <= 0.05
    assert math.sqrt(np.mean(errors[moving] ** 2)) <= 0.5
    bias_error = np.linalg.norm(fusion.latest.eye_gyro_bias - imu.gyro_bias_rad_s)
    assert bias_error < 0.1 * SPEC.gyro_zero_rate_offset_rad_s
    assert np.linalg.norm(imu.gyro_bias_rad_s) > 0.5 * SPEC.gyro_zero_rate_offset_rad_s   # a bias worth learning
    # The covariance is honest: the errors in fixation are of the size the filter claims (within 3x).
    claimed = np.degrees(np.sqrt([np.trace(e.covariance_eye) for e in estimates[first:]]))
    assert 1.0 / 3.0 < math.sqrt(np.mean(errors[still] ** 2)) / np.sqrt(np.mean(claimed[still] ** 2)) < 3.0
    assert fusion.counters.vision_applied >= 90 and fusion.counters.vision_outliers == 0


def test_a_delayed_vision_orientation_is_applied_at_its_image_time():
    """Arriving 40–50 ms late changes nothing once every image has arrived: the estimate at the end equals
    the one of a filter that got each image at once (to rounding)."""
    eye = saccade_truth(1.5, rest_s=0.5, seed=3)
    truth, on_time, *_ = run(eye, seed=3, latency_s=0.0, jitter_s=0.0, last_image_s=1.4)
    _, late, late_filter, _ = run(eye, seed=3, latency_s=0.040, jitter_s=0.010, last_image_s=1.4)
    assert late_filter.counters.replayed_steps > 500 and late_filter.counters.vision_applied == 42
    assert np.linalg.norm(so3.log(late[-1].rotation.T @ truth[-1])) < math.radians(0.1)
    np.testing.assert_allclose(late[-1].rotation, on_time[-1].rotation, atol=1e-9)
    np.testing.assert_allclose(late[-1].eye_gyro_bias, on_time[-1].eye_gyro_bias, atol=1e-9)


def test_vision_out_of_order_is_reordered_and_too_old_is_dropped():
    fusion = OrientationFilter(NOISE, history_s=0.1)
    stamps = (np.arange(1, 201)) * PERIOD
    first, second = so3.exp([0.0, 0.01, 0.0]), so3.exp([0.0, 0.012, 0.0])
    reference = OrientationFilter(NOISE, history_s=0.1)
    for k, stamp in enumerate(stamps):
        for f in (fusion, reference):
            f.add_imu(stamp, np.zeros(3))
        if k == 20:
            reference.add_vision(stamps[10], first)
            reference.add_vision(stamps[15], second)
            assert fusion.add_vision(stamps[15], second) is None        # the newer one arrives first
            assert fusion.add_vision(stamps[10], first) is None
            assert fusion.add_vision(stamps[15], second).startswith("duplicate")
    np.testing.assert_allclose(fusion.latest.rotation, reference.latest.rotation, atol=1e-12)
    before = fusion.latest.rotation.copy()
    problem = fusion.add_vision(stamps[100], so3.exp([0.0, 0.2, 0.0]))   # 0.25 s old, history 0.1 s
    assert problem.startswith("too_old") and fusion.counters.vision_dropped == {
        "non_finite": 0, "too_old": 1, "duplicate": 1, "pending_overflow": 0}
    np.testing.assert_array_equal(fusion.latest.rotation, before)


def test_vision_ahead_of_the_imu_waits_for_it():
    fusion = OrientationFilter(NOISE)
    fusion.add_imu(PERIOD, np.zeros(3))
    rotation = so3.exp([0.1, 0.0, 0.0])
    assert fusion.add_vision(2.5 * PERIOD, rotation) is None
    assert fusion.add_imu(2 * PERIOD, np.zeros(3)) is None               # not yet reached
    estimate = fusion.add_imu(3 * PERIOD, np.zeros(3))
    np.testing.assert_allclose(estimate.rotation, rotation, atol=1e-6)


def test_bad_imu_samples_are_refused_and_counted():
    fusion = OrientationFilter(NOISE)
    fusion.add_imu(0.01, np.zeros(3))
    with pytest.raises(ValueError, match="non-finite"):
        fusion.add_imu(0.02, [0.0, math.nan, 0.0])
    with pytest.raises(ValueError, match="not after"):
        fusion.add_imu(0.01, np.zeros(3))
    assert fusion.counters.imu_rejected == {"non_finite": 1, "time_backwards": 1}
    assert fusion.add_vision(0.01, np.full((3, 3), math.nan)).startswith("non_finite")


def test_a_wrong_vision_orientation_is_gated_and_a_lost_filter_restarts_on_vision():
    fusion = OrientationFilter(NOISE)
    truth = so3.exp([0.0, 0.1, 0.0])
    for k in range(1, 400):
        fusion.add_imu(k * PERIOD, np.zeros(3))
        if k % 13 == 0:
            # A pose flip of 20° every fourth frame from k = 200 on: gated; then from k = 300 the camera is
            # right and the gyro estimate was wrong (a restart after 5 in a row).
            wrong = truth @ so3.exp([0.35, 0.0, 0.0])
            fusion.add_vision(k * PERIOD, wrong if (200 <= k < 300 and k % 4 == 0) or k >= 300 else truth)
    assert fusion.counters.vision_outliers >= 5
    assert fusion.counters.resets == 1
    np.testing.assert_allclose(fusion.latest.rotation, truth @ so3.exp([0.35, 0.0, 0.0]), atol=math.radians(0.1))


def test_on_a_moving_head_the_head_gyro_is_needed():
    """With the head turning (1 Hz, 10° amplitude yaw) vision sees the eye in the head while the eye gyro
    sees it in the world: using the head gyro the fused error stays at fixation size; without it the
    head's motion is taken for the eye's between frames."""
    times = np.arange(1, int(round(1.6 / PERIOD)) + 1) * PERIOD
    yaw = math.radians(10.0) * np.sin(2 * math.pi * times)
    head_rates = np.zeros((times.size, 3))
    head_rates[:, 2] = math.radians(10.0) * 2 * math.pi * np.cos(2 * math.pi * times)
    head = (so3.exp(yaw[:, None] * np.array([0.0, 0.0, 1.0])), head_rates)
    eye = head          # the eye is carried, still in the head (no VOR): its gyro sees the head's turning
    truth, with_head, *_ = run(eye, head, use_head_gyro=True)
    _, without, *_ = run(eye, head, use_head_gyro=False)
    first = int(0.6 / PERIOD)
    rms_with = math.sqrt(np.mean(errors_deg(truth, with_head, first) ** 2))
    rms_without = math.sqrt(np.mean(errors_deg(truth, without, first) ** 2))
    assert rms_with <= 0.05
    assert rms_without > 5 * rms_with


def test_fusion_cli_refuses_a_run_too_short(capsys):
    from eye_vision.cli import main

    with pytest.raises(SystemExit) as refused:                      # eye-torsion fusion, in process
        main(["fusion", "--duration-s", "1", "--json"])
    assert refused.value.code == 2 and "--duration-s must exceed" in capsys.readouterr().err


def test_without_a_gyro_vision_is_the_estimate_and_the_gyro_coming_back_is_fused_again():
    """GyroOrVision: with no gyro sample within the timeout, each vision orientation is the estimate at its
    image's stamp with the vision covariance (never stamped before one already given); once the gyro comes
    the filter fuses again, and a gap in the gyro longer than the timeout restarts it (nothing integrated
    across the gap)."""
    from eye_vision.fusion import FUSED, VISION_ONLY, GyroOrVision

    fusion = GyroOrVision(OrientationFilter(NOISE), imu_timeout_s=0.1)
    held = so3.exp(np.array([0.0, 0.1, 0.2]))
    frames = np.arange(12) / 30.0
    taken = [fusion.add_vision(t, held) for t in frames]
    assert all(problem is None for problem, _ in taken) and fusion.mode == VISION_ONLY
    # The first 0.1 s of images wait for the gyro (it may start later); from then on each is the estimate.
    given = [(problem, estimate) for problem, estimate in taken if estimate is not None]
    assert [e.stamp_s for _, e in given] == [t for t in frames if t > 0.1]
    np.testing.assert_allclose(given[-1][1].covariance_head, NOISE.vision_sigma_rad ** 2 * np.eye(3), rtol=1e-12,
                               atol=1e-20)
    np.testing.assert_array_equal(given[-1][1].rotation, held)
    problem, estimate = fusion.add_vision(frames[-2], held)       # older than an estimate already given
    assert estimate is None and problem.startswith("out_of_order") and fusion.vision_out_of_order == 1

    bias = np.array([0.01, -0.02, 0.015])

    def gyro(start_s, stop_s):
        """The gyro at rest from start_s, a vision frame every 1/30 s, 40 ms late; the last estimate."""
        estimate, frame = None, start_s
        for stamp in np.arange(start_s, stop_s, PERIOD):
            if stamp - frame >= 0.040:
                assert fusion.add_vision(frame, held)[1] is None      # into the filter, not forwarded
                frame += 1.0 / 30.0
            estimate = fusion.add_imu(stamp, bias) or estimate
        return estimate

    fused = gyro(0.4, 1.0)
    assert fusion.mode == FUSED and fused.stamp_s > 0.9 and fusion.restarts == 0
    assert math.degrees(float(np.linalg.norm(so3.log(fused.rotation.T @ held)))) < 0.05
    after_gap = gyro(1.5, 2.0)                                   # 0.5 s without the gyro
    assert fusion.restarts == 1 and fusion.mode == FUSED
    assert math.degrees(float(np.linalg.norm(so3.log(after_gap.rotation.T @ held)))) < 0.05
