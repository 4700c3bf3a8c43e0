"""Head-motion stimuli: the applied head torque of an experiment as a function of time (no rclpy).

:class:`HeadTorqueProfile` is what the ``head_motion`` node publishes on ``head/torque`` and what
the VOR experiment applies: a sinusoid ``A sin(2πf(t − t₀))`` or a step ``A`` from ``t₀`` about one head
axis (yaw by default), zero before ``t₀``. :func:`torque_for_amplitude` sizes a sinusoid's torque for a
wanted head amplitude from the neck's impedance about that axis, ``|K − Iω² + iDω|`` (paper 001 eq. 6
without the eye's reaction, which moves the head by ~1e-3 of the eye's motion); a step's is ``K θ``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .head import HeadModel

PROFILES = ("off", "sine", "step")


@dataclass(frozen=True)
class HeadTorqueProfile:
    """The applied head torque (N·m, head frame) over time (module doc)."""

    kind: str = "off"
    amplitude_n_m: float = 0.0
    frequency_hz: float = 1.0
    start_s: float = 0.0
    axis: tuple = (0.0, 0.0, 1.0)

    def __post_init__(self):
        if self.kind not in PROFILES:
            raise ValueError(f"head torque profile must be one of {PROFILES}, got {self.kind!r}")
        if not (math.isfinite(self.amplitude_n_m) and math.isfinite(self.start_s)):
            raise ValueError("the head torque's amplitude and start must be finite")
        if self.kind == "sine" and not 0.0 < self.frequency_hz <= 100.0:
            raise ValueError(f"a sinusoid's frequency must be in (0, 100] Hz, got {self.frequency_hz}")

    def torque_at(self, time_s: float) -> np.ndarray:
        axis = np.asarray(self.axis, dtype=float)
        if self.kind == "off" or time_s < self.start_s:
            return np.zeros(3)
        if self.kind == "step":
            return self.amplitude_n_m * axis
        return self.amplitude_n_m * math.sin(2.0 * math.pi * self.frequency_hz * (time_s - self.start_s)) * axis


def torque_for_amplitude(head: HeadModel, amplitude_rad: float, frequency_hz: float, axis: int = 2) -> float:
    """The torque amplitude (N·m) that swings the head by ``amplitude_rad`` at ``frequency_hz`` about head
    axis ``axis`` (0 = x torsion, 1 = y pitch, 2 = z yaw); 0 Hz: the step that holds it there."""
    w = 2.0 * math.pi * frequency_hz
    stiffness, inertia = head.neck_stiffness[axis, axis], head.inertia[axis, axis]
    return abs(complex(stiffness - inertia * w * w, head.neck_damping_n_m_s * w)) * amplitude_rad
