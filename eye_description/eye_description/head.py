"""The head that carries the eye, and its two IMUs, loaded from ``config/head.yaml`` with provenance.

Paper 001 §II.B: the head is a sphere turning about the eye's centre, tied to the torso by neck
springs and generalised friction, stiffer about its torsional axis, and driven by applied torques
(its eqs 2, 4, 6). :func:`load_head` reads :class:`HeadSpec` (inertia, neck, torque limit) and
:class:`ImuSpec` (one BMI088 data sheet's noise figures, the rate and the two mounting points),
each number with its source in ``provenance``. Frames: ``world`` (the torso, REP-103; z up, gravity
along −z) equals ``head`` when the neck is at rest.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import numpy as np

from .fields import Fields, Provenance

WORLD_FRAME = "world"
#: Frame ids of the two IMUs (axes of the eye and of the head; origins at their mounting points).
EYE_IMU_FRAME = "eye_imu"
HEAD_IMU_FRAME = "head_imu"


@dataclass(frozen=True)
class HeadSpec:
    """The head and neck, SI, head-frame axes (x forward = torsional axis, y left, z up)."""

    inertia_kg_m2: np.ndarray             # (3, 3), diagonal
    neck_stiffness_n_m_per_rad: np.ndarray  # (3, 3), diagonal
    neck_damping_n_m_s: float
    max_torque_n_m: float


@dataclass(frozen=True)
class ImuSpec:
    """One 6-axis MEMS IMU's error model (1-sigma figures, SI) and where the two are mounted."""

    part: str
    rate_hz: float
    gyro_noise_density_rad_s_rt_hz: float
    gyro_zero_rate_offset_rad_s: float
    gyro_bias_instability_rad_s: float
    gyro_bias_correlation_time_s: float
    gyro_bias_random_walk_rad_s_rt_s: float
    gyro_scale_factor_error: float
    gyro_cross_axis: float
    accel_noise_density_m_s2_rt_hz: float
    accel_zero_g_offset_m_s2: float
    accel_bias_random_walk_m_s2_rt_s: float
    accel_scale_factor_error: float
    accel_cross_axis: float
    gravity_m_s2: float
    eye_mount_m: np.ndarray     # (3,), eye frame
    head_mount_m: np.ndarray    # (3,), head frame


@dataclass(frozen=True)
class HeadDescription:
    head: HeadSpec
    imu: ImuSpec
    provenance: Mapping[str, Provenance] = field(default_factory=dict)


def _frozen(array) -> np.ndarray:
    array = np.array(array, dtype=float)
    array.setflags(write=False)
    return array


def load_head(path: str | Path | None = None) -> HeadDescription:
    """The head and IMU description (the packaged ``config/head.yaml`` by default)."""
    fields = Fields.from_file(path or Path(__file__).resolve().parent / "config" / "head.yaml")
    h = fields.sub("head")
    head = HeadSpec(
        inertia_kg_m2=_frozen(np.diag(h.array("inertia_diagonal", "kg*m^2", (3,), 0.0, 1e3, low_inclusive=False))),
        neck_stiffness_n_m_per_rad=_frozen(np.diag(h.array("neck_stiffness_diagonal", "N*m/rad", (3,), 0.0, 1e5))),
        neck_damping_n_m_s=h.number("neck_damping", "N*m*s/rad", 0.0, 1e4),
        max_torque_n_m=h.number("max_torque", "N*m", 0.0, 1e4, low_inclusive=False),
    )
    i = fields.sub("imu")
    imu = ImuSpec(
        part=i.text("part"),
        rate_hz=i.number("rate", "Hz", 0.0, 1e5, low_inclusive=False),
        gyro_noise_density_rad_s_rt_hz=i.number("gyro_noise_density", "rad/s/sqrt(Hz)", 0.0, 1.0),
        gyro_zero_rate_offset_rad_s=i.number("gyro_zero_rate_offset", "rad/s", 0.0, 10.0),
        gyro_bias_instability_rad_s=i.number("gyro_bias_instability", "rad/s", 0.0, 1.0),
        gyro_bias_correlation_time_s=i.number("gyro_bias_correlation_time", "s", 0.0, 1e6, low_inclusive=False),
        gyro_bias_random_walk_rad_s_rt_s=i.number("gyro_bias_random_walk", "rad/s/sqrt(s)", 0.0, 1.0),
        gyro_scale_factor_error=i.number("gyro_scale_factor_error", "1", 0.0, 0.5),
        gyro_cross_axis=i.number("gyro_cross_axis", "1", 0.0, 0.5),
        accel_noise_density_m_s2_rt_hz=i.number("accel_noise_density", "m/s^2/sqrt(Hz)", 0.0, 10.0),
        accel_zero_g_offset_m_s2=i.number("accel_zero_g_offset", "m/s^2", 0.0, 100.0),
        accel_bias_random_walk_m_s2_rt_s=i.number("accel_bias_random_walk", "m/s^2/sqrt(s)", 0.0, 10.0),
        accel_scale_factor_error=i.number("accel_scale_factor_error", "1", 0.0, 0.5),
        accel_cross_axis=i.number("accel_cross_axis", "1", 0.0, 0.5),
        gravity_m_s2=i.number("gravity", "m/s^2", 0.0, 100.0),
        eye_mount_m=i.array("eye_mount_position", "m", (3,), -1.0, 1.0),
        head_mount_m=i.array("head_mount_position", "m", (3,), -1.0, 1.0),
    )
    return HeadDescription(head, imu, dict(fields.provenance))
