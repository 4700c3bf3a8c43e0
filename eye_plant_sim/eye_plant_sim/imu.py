"""Simulated MEMS IMUs (gyroscope + accelerometer) on the eye and on the head, no rclpy.

Paper 003 §VII measured the eye's motion with an IMU inside the eyeball, and took its absolute
orientation from vision "as the IMU presents some drift". :class:`SimulatedImu` is one such unit
with the error model of its data sheet (:class:`eye_description.head.ImuSpec`, a BMI088):

- **gyroscope** ``ω_m = M_g ω + b₀ + b_gm(t) + b_rw(t) + n``: ``M_g = I + S + C`` with a scale-factor
  error S (diagonal) and axis misalignment C (off-diagonal, the cross-axis sensitivity), drawn once;
  the turn-on bias b₀ (the zero-rate offset, drawn once); the bias instability b_gm, a first-order
  Gauss–Markov process of stationary sigma σ_b and correlation time τ
  (``b ← e^{−Δt/τ} b + σ_b √(1 − e^{−2Δt/τ}) w``); the bias random walk ``b_rw ← b_rw + K √Δt w``; and
  white noise of the data sheet's density N. The unit is modelled as **integrating** over its sample
  period Δt (a delta-angle sensor), so the white noise of one sample has σ = N / √Δt and its integral
  is the angle random walk N √t; the data sheet's digital low-pass filter is not modelled.
- **accelerometer** ``f_m = M_a f + b₀ + b_rw(t) + n`` on the specific force ``f = a − g`` in the sensor
  frame, with ``a = α × r + ω × (ω × r)`` at the mounting point r (the eye's centre is fixed in the
  world: the head turns about it) and ``g = (0, 0, −9.81) m/s²`` in the world (REP-103 z up), so a unit
  at rest reads +1 g on its up axis (the BMI088 data sheet's §8.2 convention).

Every draw comes from the unit's own seeded generator, in a fixed order (the once-only errors, then
15 normals per sample), so a run is repeatable. :func:`body_specific_force` is the kinematics,
:func:`gyro_drift` the drift experiment.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from eye_description.head import ImuSpec

from . import so3


def body_specific_force(world_from_body: np.ndarray, omega: np.ndarray, alpha: np.ndarray, mount_m: np.ndarray,
                        gravity_m_s2: float) -> np.ndarray:
    """``α × r + ω × (ω × r) − Rᵀ g`` (body frame, m/s²): what an accelerometer at ``mount_m`` reads.

    ``omega`` and ``alpha`` are the body's world-relative angular velocity and acceleration in the body
    frame (rad/s, rad/s²); the body turns about the world-fixed origin.
    """
    r = np.asarray(mount_m, dtype=float)
    down = np.array([0.0, 0.0, -gravity_m_s2])
    return so3.cross(alpha, r) + so3.cross(omega, so3.cross(omega, r)) - np.asarray(world_from_body).T @ down


@dataclass(frozen=True)
class ImuErrors:
    """The errors of one unit that are drawn once (at turn-on)."""

    gyro_matrix: np.ndarray         # I + scale factor + misalignment (3, 3)
    gyro_turn_on_bias: np.ndarray   # rad/s (3,)
    accel_matrix: np.ndarray
    accel_turn_on_bias: np.ndarray  # m/s² (3,)


def _error_matrix(rng: np.random.Generator, scale_factor: float, cross_axis: float) -> np.ndarray:
    matrix = np.eye(3) + np.diag(rng.normal(0.0, scale_factor, 3))
    off = ~np.eye(3, dtype=bool)
    matrix[off] += rng.normal(0.0, cross_axis, 6)
    return matrix


class SimulatedImu:
    """One gyroscope + accelerometer unit sampled at ``spec.rate_hz`` (module doc); SI throughout."""

    def __init__(self, spec: ImuSpec, mount_m: np.ndarray, seed: int):
        self.spec = spec
        self.mount_m = np.asarray(mount_m, dtype=float)
        self.period_s = 1.0 / spec.rate_hz
        self._rng = np.random.default_rng(seed)
        rng = self._rng
        self.errors = ImuErrors(
            gyro_turn_on_bias=rng.normal(0.0, spec.gyro_zero_rate_offset_rad_s, 3),
            gyro_matrix=_error_matrix(rng, spec.gyro_scale_factor_error, spec.gyro_cross_axis),
            accel_turn_on_bias=rng.normal(0.0, spec.accel_zero_g_offset_m_s2, 3),
            accel_matrix=_error_matrix(rng, spec.accel_scale_factor_error, spec.accel_cross_axis))
        self._instability = rng.normal(0.0, spec.gyro_bias_instability_rad_s, 3)   # stationary at turn-on
        self._gyro_walk = np.zeros(3)
        self._accel_walk = np.zeros(3)
        decay = math.exp(-self.period_s / spec.gyro_bias_correlation_time_s)
        self._decay = decay
        self._instability_step = spec.gyro_bias_instability_rad_s * math.sqrt(1.0 - decay * decay)
        root = math.sqrt(self.period_s)
        self._gyro_walk_step = spec.gyro_bias_random_walk_rad_s_rt_s * root
        self._accel_walk_step = spec.accel_bias_random_walk_m_s2_rt_s * root
        self.gyro_sigma_rad_s = spec.gyro_noise_density_rad_s_rt_hz / root
        self.accel_sigma_m_s2 = spec.accel_noise_density_m_s2_rt_hz / root

    @property
    def gyro_bias_rad_s(self) -> np.ndarray:
        """The gyroscope's bias now (turn-on + instability + random walk), rad/s."""
        return self.errors.gyro_turn_on_bias + self._instability + self._gyro_walk

    @property
    def accel_bias_m_s2(self) -> np.ndarray:
        return self.errors.accel_turn_on_bias + self._accel_walk

    def measure(self, omega: np.ndarray, specific_force: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One sample: the biases advance by a period, then ``(gyro rad/s, accelerometer m/s²)``.

        ``omega`` and ``specific_force`` are the truth in the sensor frame (:func:`body_specific_force`).
        """
        w = self._rng.normal(size=15)
        self._instability = self._decay * self._instability + self._instability_step * w[0:3]
        self._gyro_walk = self._gyro_walk + self._gyro_walk_step * w[3:6]
        self._accel_walk = self._accel_walk + self._accel_walk_step * w[6:9]
        gyro = self.errors.gyro_matrix @ omega + self.gyro_bias_rad_s + self.gyro_sigma_rad_s * w[9:12]
        accel = self.errors.accel_matrix @ specific_force + self.accel_bias_m_s2 + self.accel_sigma_m_s2 * w[12:15]
        return gyro, accel


@dataclass(frozen=True)
class GyroDrift:
    """Paper 003's drift: a gyroscope at rest, integrated alone for ``duration_s``, per unit (deg)."""

    duration_s: float
    drift_deg: np.ndarray              # raw integration, turn-on bias included
    calibrated_drift_deg: np.ndarray   # with the bias averaged over ``calibration_s`` at rest subtracted
    calibration_s: float
    datasheet_offset_deg_per_min: float        # the zero-rate offset's 1 sigma (per axis) × 60 s
    datasheet_bias_instability_deg_per_min: float
    angle_random_walk_deg: float                # N √t over the run, per axis

    def as_dict(self) -> dict:
        minutes = self.duration_s / 60.0
        return {"duration_s": self.duration_s, "units": int(self.drift_deg.size),
                "drift_deg_per_min": float(np.sqrt(np.mean(self.drift_deg ** 2))) / minutes,
                "drift_deg_per_min_per_unit": (self.drift_deg / minutes).tolist(),
                "calibrated_drift_deg_per_min": float(np.sqrt(np.mean(self.calibrated_drift_deg ** 2))) / minutes,
                "calibration_s": self.calibration_s,
                "datasheet_zero_rate_offset_deg_per_min": self.datasheet_offset_deg_per_min,
                "datasheet_zero_rate_offset_3axis_deg_per_min": math.sqrt(3.0) * self.datasheet_offset_deg_per_min,
                "datasheet_bias_instability_deg_per_min": self.datasheet_bias_instability_deg_per_min,
                "angle_random_walk_3axis_deg": math.sqrt(3.0) * self.angle_random_walk_deg}


def gyro_drift(spec: ImuSpec, duration_s: float = 60.0, units: int = 20, calibration_s: float = 10.0,
               seed: int = 0) -> GyroDrift:
    """Integrate ``units`` eye gyroscopes at rest for ``duration_s`` (the eye IMU's mount, upright).

    The drift of a unit is the angle of its integrated orientation (RKMK on the measured rates) after
    ``duration_s``; the calibrated drift subtracts the mean rate of a first ``calibration_s`` at rest,
    as a lab would before an experiment, leaving the angle random walk and the bias's wander.
    """
    n_cal = int(round(calibration_s * spec.rate_hz))
    n_run = int(round(duration_s * spec.rate_hz))
    drift, calibrated = [], []
    for unit in range(units):
        imu = SimulatedImu(spec, spec.eye_mount_m, seed + unit)
        rest_force = body_specific_force(np.eye(3), np.zeros(3), np.zeros(3), spec.eye_mount_m, spec.gravity_m_s2)
        calibration = np.array([imu.measure(np.zeros(3), rest_force)[0] for _ in range(n_cal)])
        bias = calibration.mean(axis=0)
        rates = np.array([imu.measure(np.zeros(3), rest_force)[0] for _ in range(n_run)])
        for offset, out in ((np.zeros(3), drift), (bias, calibrated)):
            rotation = np.eye(3)
            for increment in so3.exp((rates - offset) * imu.period_s):
                rotation = rotation @ increment
            out.append(math.degrees(float(np.linalg.norm(so3.log(rotation)))))
    return GyroDrift(duration_s, np.array(drift), np.array(calibrated), calibration_s,
                     math.degrees(spec.gyro_zero_rate_offset_rad_s) * 60.0,
                     math.degrees(spec.gyro_bias_instability_rad_s) * 60.0,
                     math.degrees(spec.gyro_noise_density_rad_s_rt_hz * math.sqrt(duration_s)))
