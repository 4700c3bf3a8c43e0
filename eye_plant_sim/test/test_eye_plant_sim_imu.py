"""Simulated IMUs against kinematics and the BMI088 data sheet's noise figures; the plant's moving head."""

import dataclasses
import math

import numpy as np
import pytest

from eye_description.description import load_description
from eye_description.frames import MUSCLES
from eye_description.head import load_head
from eye_plant_sim import so3
from eye_plant_sim.head import HeadModel
from eye_plant_sim.imu import SimulatedImu, body_specific_force, gyro_drift
from eye_plant_sim.simulation import PlantSimulation


@pytest.fixture(scope="module")
def spec():
    return load_head().imu


@pytest.fixture(scope="module")
def description():
    return load_description(with_camera=False)


def quiet(spec, **keep):
    """The spec with every error off but those in ``keep``."""
    zero = {name: 0.0 for name in ("gyro_noise_density_rad_s_rt_hz", "gyro_zero_rate_offset_rad_s",
                                   "gyro_bias_instability_rad_s", "gyro_bias_random_walk_rad_s_rt_s",
                                   "gyro_scale_factor_error", "gyro_cross_axis", "accel_noise_density_m_s2_rt_hz",
                                   "accel_zero_g_offset_m_s2", "accel_bias_random_walk_m_s2_rt_s",
                                   "accel_scale_factor_error", "accel_cross_axis")}
    zero.update(keep)
    return dataclasses.replace(spec, **zero)


def test_specific_force_is_the_second_derivative_of_the_mount_minus_gravity(spec):
    """A body spinning up about a tilted axis: the accelerometer's truth is the mount point's acceleration
    (finite differences of R(t) r in the world) minus gravity, in the body frame."""
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    angle = lambda t: 2.0 * t + 3.0 * t * t               # rad: ω = 2 + 6t, α = 6 about the axis
    rotation = lambda t: so3.exp(angle(t) * axis) @ so3.exp(np.array([0.1, 0.2, 0.0]))
    r = np.array([-0.015, 0.01, 0.02])
    t, h = 0.4, 1e-4
    position = lambda s: rotation(s) @ r
    world_acceleration = (position(t + h) - 2 * position(t) + position(t - h)) / h**2
    body = rotation(t)
    omega_body = body.T @ axis * (2.0 + 6.0 * t)
    alpha_body = body.T @ axis * 6.0
    expected = body.T @ (world_acceleration - np.array([0.0, 0.0, -spec.gravity_m_s2]))
    np.testing.assert_allclose(body_specific_force(body, omega_body, alpha_body, r, spec.gravity_m_s2), expected,
                               atol=1e-5)
    # At rest and upright the unit reads +1 g on its up axis (BMI088 data sheet §8.2).
    np.testing.assert_allclose(body_specific_force(np.eye(3), np.zeros(3), np.zeros(3), r, spec.gravity_m_s2),
                               [0.0, 0.0, spec.gravity_m_s2])


def test_gyro_white_noise_integrates_to_the_data_sheets_angle_random_walk(spec):
    """Only the white noise on: 100 units integrated at rest for 1 s spread by N √t (the density 0.014
    °/s/√Hz of the data sheet), to within the sampling error of 300 axes (chi-square, ~4 %)."""
    noisy = quiet(spec, gyro_noise_density_rad_s_rt_hz=spec.gyro_noise_density_rad_s_rt_hz)
    n = int(noisy.rate_hz)
    angles = []
    for seed in range(100):
        imu = SimulatedImu(noisy, noisy.eye_mount_m, seed)
        angles.append(sum(imu.measure(np.zeros(3), np.zeros(3))[0] for _ in range(n)) * imu.period_s)
    spread = np.sqrt(np.mean(np.square(angles)))
    assert spread == pytest.approx(noisy.gyro_noise_density_rad_s_rt_hz, rel=0.15)


def test_scale_factor_and_misalignment_are_drawn_at_the_data_sheets_size(spec):
    """Over many units, the diagonal of M − I spreads by the sensitivity tolerance and its off-diagonal by
    the cross-axis sensitivity; a noiseless unit then reads M ω + b₀ exactly."""
    matrices = np.array([SimulatedImu(spec, spec.eye_mount_m, seed).errors.gyro_matrix for seed in range(400)])
    deviation = matrices - np.eye(3)
    off = ~np.eye(3, dtype=bool)
    assert np.std(deviation[:, np.eye(3, dtype=bool)]) == pytest.approx(spec.gyro_scale_factor_error, rel=0.1)
    assert np.std(deviation[:, off]) == pytest.approx(spec.gyro_cross_axis, rel=0.1)
    biases = np.array([SimulatedImu(spec, spec.eye_mount_m, seed).errors.gyro_turn_on_bias for seed in range(400)])
    assert np.std(biases) == pytest.approx(spec.gyro_zero_rate_offset_rad_s, rel=0.1)
    unit = SimulatedImu(quiet(spec, gyro_scale_factor_error=0.01, gyro_cross_axis=0.01,
                              gyro_zero_rate_offset_rad_s=0.02), spec.eye_mount_m, 3)
    omega = np.array([1.0, -2.0, 0.5])
    np.testing.assert_allclose(unit.measure(omega, np.zeros(3))[0],
                               unit.errors.gyro_matrix @ omega + unit.errors.gyro_turn_on_bias, atol=1e-15)


def test_integrated_alone_the_gyro_drifts_at_its_zero_rate_offset(spec):
    """Paper 003: 'the IMU presents some drift'. Raw, the drift is the turn-on bias, ~1 °/s per axis (so
    ~100 °/min in three axes); after a 5 s calibration at rest, only the random walk and the bias's
    wander remain, two orders of magnitude less (6 units: the bound is ~3 sigma of their spread)."""
    drift = gyro_drift(spec, duration_s=5.0, units=6, calibration_s=2.0).as_dict()
    expected = drift["datasheet_zero_rate_offset_3axis_deg_per_min"]
    assert 0.5 * expected < drift["drift_deg_per_min"] < 1.5 * expected
    assert drift["calibrated_drift_deg_per_min"] < 0.02 * drift["drift_deg_per_min"]


@pytest.fixture(scope="module")
def head_model():
    return HeadModel.from_spec(load_head().head)


def _drive(simulation, ticks, steps_per_tick=5, torque=(0.0, 0.0, 4.0)):
    """A motor ramp reported every tick and a head torque from t = 0; ``ticks`` advances."""
    rest = simulation.spindle_rad.copy()
    velocity = np.array([3.0, -3.0, 0.0, 0.0, 0.0, 0.0])
    if simulation.moving_head is not None:
        assert simulation.moving_head.apply_head_torque(torque, 0.0) is None
    for tick in range(ticks):
        t = tick * steps_per_tick * 1e-3
        simulation.apply_motor_state(MUSCLES, rest + velocity * t, t, velocity.tolist())
        simulation.step(steps_per_tick)


def test_plant_with_the_head_fixed_through_the_coupled_path_is_todays_plant(description, spec):
    today, coupled = PlantSimulation(description), PlantSimulation(description)
    coupled.enable_moving_head(None, spec, imu_seed=4)
    _drive(today, 20)
    _drive(coupled, 20)
    np.testing.assert_allclose(coupled.rotation, today.rotation, atol=1e-12)
    np.testing.assert_allclose(coupled.omega, today.omega, atol=1e-9)
    eye, head = coupled.moving_head.take_imu_readings()
    assert len(eye) == len(head) == 40                      # 100 ms at 400 Hz
    assert eye[0].stamp_s == pytest.approx(0.0025) and eye[-1].stamp_s == pytest.approx(0.1)


def test_imu_samples_do_not_depend_on_how_the_steps_are_grouped(description, spec, head_model):
    """The same seed and input give the same samples whether the plant takes 5 steps a tick or 1."""
    coarse, fine = PlantSimulation(description), PlantSimulation(description)
    for simulation in (coarse, fine):
        simulation.enable_moving_head(head_model, spec, imu_seed=7)
    _drive(coarse, 12, steps_per_tick=5)
    _drive(fine, 60, steps_per_tick=1)
    (eye_a, head_a), (eye_b, head_b) = coarse.moving_head.take_imu_readings(), fine.moving_head.take_imu_readings()
    assert [r.stamp_s for r in eye_a] == pytest.approx([r.stamp_s for r in eye_b])
    for a, b in zip(eye_a + head_a, eye_b + head_b):
        np.testing.assert_allclose(a.angular_velocity, b.angular_velocity, atol=1e-9)
        np.testing.assert_allclose(a.linear_acceleration, b.linear_acceleration, atol=1e-7)
    # The head turned under its torque, and its gyro saw it (yaw rate well above the noise and the bias).
    assert coarse.moving_head.state.head_omega[2] > 0.5
    assert head_a[-1].angular_velocity[2] > 0.4


def test_head_torque_input_checks(description, spec, head_model):
    simulation = PlantSimulation(description)
    moving = simulation.enable_moving_head(head_model, None)
    assert moving.apply_head_torque([0.0, 0.0, 1.0], 0.01) is None
    assert moving.apply_head_torque([math.nan, 0.0, 0.0], 0.02).startswith("non_finite")
    assert moving.apply_head_torque([0.0, 0.0, 1.0], 0.005).startswith("time_backwards")
    assert moving.apply_head_torque([0.0, 0.0, 1.0], 0.05, "world").startswith("wrong_frame")
    assert moving.apply_head_torque([0.0, 3 * head_model.max_torque_n_m, 0.0], 0.03) is None
    assert moving.counters.clamped == 1 and moving.counters.accepted == 2
    assert moving.counters.dropped == {"non_finite": 1, "wrong_frame": 1, "time_backwards": 1}
    np.testing.assert_allclose(moving.torque_at(0.04), [0.0, head_model.max_torque_n_m, 0.0])
    np.testing.assert_allclose(moving.torque_at(0.02), [0.0, 0.0, 1.0])
    assert moving.torque_at(0.0) is None


def test_two_plants_with_one_seed_sample_the_same_noise(description, spec, head_model):
    runs = []
    for _ in range(2):
        simulation = PlantSimulation(description)
        simulation.enable_moving_head(head_model, spec, imu_seed=11)
        _drive(simulation, 4)
        runs.append(simulation.moving_head.take_imu_readings())
    for a, b in zip(runs[0][0] + runs[0][1], runs[1][0] + runs[1][1]):
        np.testing.assert_array_equal(a.angular_velocity, b.angular_velocity)
        np.testing.assert_array_equal(a.linear_acceleration, b.linear_acceleration)
