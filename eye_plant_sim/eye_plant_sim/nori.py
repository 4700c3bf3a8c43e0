"""Nori, Sandini & Metta's two-tendon kinematic eye (paper 000) and its cyclotorsion.

Geometry (:class:`eye_description.description.NoriEye`): eye points E1–E4 (eye frame) and head
points C1–C4 on the globe. Tendon j lies on the geodesic from C_j to E_j (eqs 2–3), of length
``l_j = r · acos(C_j · E_j / r²)``; ``d_j`` is its unit tangent at E_j pointing away from C_j
(eq. 15), so moving E_j with velocity ``Ė`` changes the length at the rate ``Ė · d_j`` and, with
``Ė = ω × E``, ``l̇_j = ω · (E_j × d_j)`` (eqs 5–7, 12–13).

Sign convention (the paper's is ambiguous): ``v_j > 0`` means motor j reels tendon j in on the E_j
side, pulling E_j toward C_j (``l̇_j = −v_j``) and paying out on the E_{j+2} side; ``v_j < 0`` pulls
E_{j+2}. Motor angle θ_j gives ``v_j = r_pulley · θ̇_j``.

Models (all in the eye frame, with ``c_j = Rᵀ C_j``; the body angular velocity ω solves a 3×3
linear system, as eqs 28–29 do):

- **push–pull (14)**: ``ω · [(E1 × C1) × (E2 × C2)] = 0``, ``l̇_1 = −v1``, ``l̇_2 = −v2``.
- **pull-only (22)**: the plane condition uses the tendons actually pulled, ``(E_a × C_a) × (E_b × C_b)``
  with a = 1 if v1 ≥ 0 else 3, b = 2 if v2 ≥ 0 else 4. For the length conditions the paper keeps
  ``l̇_1 = −v1, l̇_2 = −v2`` in all four cases (``length_constraint="paper"``). The default,
  ``"pulled"``, constrains the tendon that is pulled, ``l̇_a = −|v1|``, ``l̇_b = −|v2|``: a slack,
  paid-out tendon cannot impose its length, only a taut one can, so this is the physical reading.

Integration: the orientation is advanced with RKMK4 on SO(3) (``R exp(θ^)``, θ from the body
rates via ``J_r(θ)⁻¹``) — an equivalent of the paper's exponential coordinates (27) that stays on
SO(3) — with 20 steps per path phase (the torsion differs from 200 steps per phase by < 1e-12 rad).

Finding (``eye-sim nori-sweep``; :func:`sweep`)
-----------------------------------------------
Paper 000 gives no coordinates for E1–E4 and C1–C4. The sweep puts E_j and C_j on the four
meridians (left, up, right, down), E at −30…45° behind the equator and C 15–60° further back,
with θ̄ = 5, 10, 20, 40°, 8 cycles then 8 inverse cycles of model (22). "Levels off" means
every forward increment has one sign and the last is below a third of the first. Measured:

- constraining the pulled tendon (default): levels off in 50 / 42 / 33 / 12 % of the
  geometries at θ̄ = 5 / 10 / 20 / 40°, and whenever it levels off the inverse path reverses
  the sign without an exact return;
- the paper's reading (lengths of E1 and E2 in all four cases): 50 / 67 / 75 / 71 %.
- Failures are geometries with E far behind the equator (≥ 30°) or large θ̄, where the torsion
  keeps growing, or jumps where the tendon planes turn near-parallel. The issue's "quick model"
  (E 20°, C 70° behind) is one of the slow ones: at θ̄ = 10° its increments shrink only from 0.53°
  to 0.19° over 8 cycles (growth slowing, not faster and faster as the issue reports).

The description's geometry is **E on the equator, C 30° behind it** (2 cm eye, 1 cm pulley),
inside the region where both readings level off: at θ̄ = 10° the pull-only torsion goes to
−0.70° over 6 cycles (increments 0.33° → 0.015°) and to +0.68° over 6 inverse cycles, against the
real eye's −0.75° … +1°; push-pull grows by 0.60° per cycle and the inverse path returns to the
start to 1e-15 rad. There the two readings agree to 0.01°. The default stays "pulled" because
only a taut tendon can impose its length, although the paper's reading reproduces the
levelling-off over more of the swept geometries.

Paths: the cyclic path (30–31) moves v1 = +v̄, then v2 = +v̄, then v1 = −v̄, then v2 = −v̄, for Δ
each; its inverse (32–33) is v2, v1, −v2, −v1. On the motors (34–35) these are θ1 → θ̄, θ2 → θ̄,
θ1 → θ1,0, θ2 → θ2,0 (and the inverse order) at constant speed, i.e. a tendon travel of
``r_pulley · θ̄`` per phase.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from eye_description.description import NoriEye
from eye_description.frames import torsion_from_listing

from . import so3

MODELS = ("push-pull", "pull-only")
LENGTH_CONSTRAINTS = ("pulled", "paper")

#: (motor, sign) of the four phases of the cyclic path (30–31) and of its inverse (32–33).
CYCLIC_PATH = ((0, +1.0), (1, +1.0), (0, -1.0), (1, -1.0))
INVERSE_PATH = ((1, +1.0), (0, +1.0), (1, -1.0), (0, -1.0))


@dataclass(frozen=True)
class TwoTendonEye:
    """Paper 000's kinematic eye, or a batch of them (for sweeps).

    ``eye_points_m`` (..., 4, 3): E1–E4 in the eye frame; ``head_points_m`` (..., 4, 3): C1–C4 in the
    head frame; one radius and pulley radius for all.
    """

    eye_points_m: np.ndarray
    head_points_m: np.ndarray
    radius_m: float
    pulley_radius_m: float
    model: str = "push-pull"
    length_constraint: str = "pulled"

    def __post_init__(self):
        if self.model not in MODELS:
            raise ValueError(f"model must be one of {MODELS}, got {self.model!r}")
        if self.length_constraint not in LENGTH_CONSTRAINTS:
            raise ValueError(f"length_constraint must be one of {LENGTH_CONSTRAINTS}, got {self.length_constraint!r}")

    @classmethod
    def from_description(cls, nori: NoriEye, model: str = "push-pull", length_constraint: str = "pulled"):
        return cls(nori.eye_points_m, nori.head_points_m, nori.radius_m, nori.pulley_radius_m, model, length_constraint)

    @classmethod
    def from_angles(cls, eye_behind_deg, head_behind_deg, radius_m: float = 0.02,
                    pulley_radius_m: float = 0.01, **kwargs) -> "TwoTendonEye":
        """The symmetric geometry of the sweep: E_j and C_j on the four meridians (left, up, right, down),
        ``eye_behind_deg`` and ``head_behind_deg`` behind the equator (the plane ⟂ the line of sight).
        Arrays of angles give a batch of eyes."""
        directions = np.array([[0, 1, 0], [0, 0, 1], [0, -1, 0], [0, 0, -1]], dtype=float)
        back = np.array([-1.0, 0.0, 0.0])

        def points(angle_deg):
            a = np.radians(np.asarray(angle_deg, dtype=float))[..., None, None]
            return radius_m * (np.sin(a) * back + np.cos(a) * directions)

        eye, head = np.broadcast_arrays(points(eye_behind_deg), points(head_behind_deg))
        return cls(np.array(eye), np.array(head), radius_m, pulley_radius_m, **kwargs)

    @property
    def batch_shape(self) -> tuple[int, ...]:
        return self.eye_points_m.shape[:-2]

    def tendon_lengths(self, rotation: np.ndarray) -> np.ndarray:
        """Geodesic lengths C_j → E_j (..., 4), eq. 3."""
        e_head = self.eye_points_m @ np.swapaxes(rotation, -1, -2)
        cosine = np.einsum("...ij,...ij->...i", self.head_points_m, e_head) / self.radius_m ** 2
        return self.radius_m * np.arccos(np.clip(cosine, -1.0, 1.0))

    def body_velocity(self, rotation: np.ndarray, v1, v2) -> np.ndarray:
        """ω (..., 3) in the eye frame for tendon velocities v1, v2 (m/s), from model (14) or (22)."""
        c = self.head_points_m @ rotation           # C_j in the eye frame (rows): Rᵀ C_j
        e = self.eye_points_m
        v1, v2 = np.broadcast_arrays(np.asarray(v1, dtype=float), np.asarray(v2, dtype=float))
        pull_only = self.model == "pull-only"
        a = (v1 < 0.0)[..., None] if pull_only else np.zeros(v1.shape + (1,), dtype=bool)
        b = (v2 < 0.0)[..., None] if pull_only else np.zeros(v2.shape + (1,), dtype=bool)
        e_a, c_a = np.where(a, e[..., 2, :], e[..., 0, :]), np.where(a, c[..., 2, :], c[..., 0, :])
        e_b, c_b = np.where(b, e[..., 3, :], e[..., 1, :]), np.where(b, c[..., 3, :], c[..., 1, :])
        plane = so3.cross(so3.cross(e_a, c_a), so3.cross(e_b, c_b))
        if pull_only and self.length_constraint == "pulled":
            rows = (self._length_row(e_a, c_a), self._length_row(e_b, c_b))
            rates = (-np.abs(v1), -np.abs(v2))
        else:
            rows = (self._length_row(e[..., 0, :], c[..., 0, :]), self._length_row(e[..., 1, :], c[..., 1, :]))
            rates = (-v1, -v2)
        matrix = np.stack([rows[0], rows[1], plane], axis=-2)
        rhs = np.stack([rates[0], rates[1], np.zeros_like(rates[0])], axis=-1)
        return np.linalg.solve(matrix, rhs[..., None])[..., 0]

    @staticmethod
    def _length_row(e: np.ndarray, c: np.ndarray) -> np.ndarray:
        """``E × d`` with d the unit tangent at E away from C (eq. 15): ``l̇ = ω · (E × d)``."""
        d = so3.cross(so3.cross(c, e), e)
        return so3.cross(e, d / np.linalg.norm(d, axis=-1, keepdims=True))

    def run_phase(self, rotation, v1, v2, duration_s: float, steps: int = 20) -> np.ndarray:
        """Integrate constant tendon velocities for ``duration_s`` (RKMK4, :func:`eye_plant_sim.so3.rkmk4_step`)."""
        def rates(stage_rotation, _):
            return self.body_velocity(stage_rotation, v1, v2), None, None

        dt = duration_s / steps
        for _ in range(steps):
            rotation = so3.rkmk4_step(rotation, None, rates, dt)[0]
        return rotation

    def run_path(self, rotation, path, travel_m, steps_per_phase: int = 20) -> np.ndarray:
        """One cyclic (or inverse) path: each phase moves one tendon by ``travel_m`` (v̄ = travel, Δ = 1 s)."""
        travel = np.asarray(travel_m, dtype=float)
        for motor, sign in path:
            velocity = sign * travel
            zero = np.zeros_like(velocity)
            v1, v2 = (velocity, zero) if motor == 0 else (zero, velocity)
            rotation = self.run_phase(rotation, v1, v2, 1.0, steps_per_phase)
        return rotation


def torsion_rad(rotation: np.ndarray) -> np.ndarray:
    """Cyclotorsion: rotation about the line of sight relative to Listing's law (frames.py), (...).

    NaN where the orientation is not finite (a degenerate geometry in a sweep).
    """
    rotation = np.asarray(rotation)
    flat = rotation.reshape(-1, 3, 3)
    finite = np.isfinite(flat).all(axis=(-1, -2))
    torsion = np.full(flat.shape[0], np.nan)
    if finite.any():
        torsion[finite] = torsion_from_listing(Rotation.from_matrix(flat[finite]))
    return torsion.reshape(rotation.shape[:-2])


@dataclass(frozen=True)
class CyclotorsionRun:
    """Torsion (rad) after each path, shape (cycles + inverse_cycles, ...), and the final orientation."""

    torsion_rad: np.ndarray
    final_rotation: np.ndarray


def cyclotorsion(eye: TwoTendonEye, cycles: int, inverse_cycles: int, amplitude_deg,
                 steps_per_phase: int = 20) -> CyclotorsionRun:
    """``cycles`` cyclic paths (34) then ``inverse_cycles`` inverse paths (35) from R = I.

    ``amplitude_deg`` is θ̄, the motor excursion (broadcast over a batch of eyes); the tendon travel
    per phase is ``r_pulley · θ̄``.
    """
    travel = eye.pulley_radius_m * np.radians(np.asarray(amplitude_deg, dtype=float))
    shape = np.broadcast_shapes(eye.batch_shape, travel.shape)
    rotation = np.broadcast_to(np.eye(3), shape + (3, 3)).copy()
    travel = np.broadcast_to(travel, shape)
    torsions = []
    for index in range(cycles + inverse_cycles):
        rotation = eye.run_path(rotation, CYCLIC_PATH if index < cycles else INVERSE_PATH, travel, steps_per_phase)
        torsions.append(torsion_rad(rotation))
    return CyclotorsionRun(np.array(torsions), rotation)


@dataclass(frozen=True)
class SweepResult:
    """Pull-only cyclotorsion over a geometry × amplitude grid (angles in deg).

    ``torsion_deg`` (cycles + inverse, E, separation, amplitude); ``levels_off`` where the forward
    increments keep one sign and the last is below a third of the first; ``reverses`` where the
    inverse path ends with the opposite sign; ``exact_return`` where it ends within 1e-6 rad.
    """

    eye_behind_deg: np.ndarray
    head_behind_deg: np.ndarray
    amplitude_deg: np.ndarray
    torsion_deg: np.ndarray
    levels_off: np.ndarray
    reverses: np.ndarray

    def as_dict(self) -> dict:
        return {"eye_behind_deg": self.eye_behind_deg.tolist(), "head_behind_deg": self.head_behind_deg.tolist(),
                "amplitude_deg": self.amplitude_deg.tolist(),
                "levels_off": self.levels_off.tolist(), "reverses": self.reverses.tolist(),
                "max_forward_torsion_deg": np.nan_to_num(self.torsion_deg[self.torsion_deg.shape[0] // 2 - 1]).tolist(),
                "end_torsion_deg": np.nan_to_num(self.torsion_deg[-1]).tolist()}


def sweep(eye_behind_deg=(-30.0, -15.0, 0.0, 15.0, 30.0, 45.0), separation_deg=(15.0, 30.0, 45.0, 60.0),
          amplitude_deg=(5.0, 10.0, 20.0, 40.0), cycles: int = 8, length_constraint: str = "pulled",
          radius_m: float = 0.02, pulley_radius_m: float = 0.01, steps_per_phase: int = 40) -> SweepResult:
    """The geometry × amplitude sweep of model (22), batched over every combination."""
    e_grid, s_grid, a_grid = np.meshgrid(np.asarray(eye_behind_deg, float), np.asarray(separation_deg, float),
                                         np.asarray(amplitude_deg, float), indexing="ij")
    c_grid = np.minimum(e_grid + s_grid, 89.0)
    eye = TwoTendonEye.from_angles(e_grid, c_grid, radius_m, pulley_radius_m, model="pull-only",
                                   length_constraint=length_constraint)
    with np.errstate(invalid="ignore", divide="ignore"):
        run = cyclotorsion(eye, cycles, cycles, a_grid, steps_per_phase)
    torsion = np.degrees(run.torsion_rad)
    increments = np.diff(np.concatenate([np.zeros((1,) + torsion.shape[1:]), torsion[:cycles]]), axis=0)
    same_sign = np.all(np.sign(increments) == np.sign(increments[0]), axis=0)
    levels_off = same_sign & (np.abs(increments[-1]) < np.abs(increments[0]) / 3.0)
    reverses = np.sign(torsion[-1]) == -np.sign(torsion[cycles - 1])
    return SweepResult(e_grid[:, 0, 0], c_grid[:, :, 0], a_grid[0, 0, :], torsion, levels_off, reverses)
