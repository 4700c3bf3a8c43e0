"""Six-cable eye dynamics on SO(3) (paper 003 eqs 1–5, paper 001 eqs 1, 3 and 5).

The eye is a rigid sphere turning about its fixed centre. State: the orientation ``R`` (eye → head,
:mod:`eye_description.frames`) and the body angular velocity ``ω`` (eye frame). Inputs: the six
spindle angles ``u`` (rad, :data:`~eye_description.frames.MUSCLES` order; positive winds the cable in).

- ``Ṙ = R ω^``                                   (paper 001 eq. 3)
- ``I ω̇ = τ − ω × I ω``                          (paper 003 eq. 1, paper 001 eq. 5)
- ``τ = Σ_m −t_m g_m − D ω − K_orb log(R)``       (paper 003 eqs 2–3; ``−t g`` is ``p × f`` for the
  straight path, see :mod:`eye_plant_sim.cables`; ``log R`` is the rotation vector, so the optional
  passive orbital stiffness is a potential ``½ K_orb |log R|²``)
- ``t_m = k · max(0, l_m(R) + r_s u_m − l0_m)``   (paper 003 eqs 4–5, pull-only: a slack cable gives
  no force, never a push). ``l0`` is set so that at primary position with ``u = 0`` every cable
  pulls with the description's pretension.

Integrators
-----------
- :func:`step` — fixed-step Runge–Kutta–Munthe-Kaas of order 4 (RKMK4,
  :func:`eye_plant_sim.so3.rkmk4_step`): the stages move on the group by ``R_n exp(θ^)`` with
  ``θ̇ = J_r(θ)^{-1} ω``, so ``R`` only ever changes by products with exact (Rodrigues) rotations
  and stays orthonormal to round-off. 1 kHz by default.
  Batches: ``R (B, 3, 3)``, ``ω (B, 3)``, ``u (B, 6)``; for parameter sweeps the cable stiffness,
  damping and rest lengths may also be per-eye arrays ((B, 1), (B, 1), (B, 6)) in
  :meth:`EyeModel.from_description` overrides.
- :class:`SingleEyeStepper` — the same scheme for one eye with the 3-vector algebra on floats: the
  one second copy of RKMK4, kept because it is measured several times faster for one eye (its
  docstring; ``eye-sim bench``; README, "Measured"), which is the plant node's 1 kHz loop.
- :func:`simulate_reference` — scipy ``solve_ivp`` (DOP853, tight tolerances) on the quaternion and
  ω, for bounding the fixed step's error and checking energy conservation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from eye_description.description import EyeDescription

from . import so3
from .cables import PATH_MODELS, active_pulley_paths, length_hessians, lengths_and_gradients

_MAX = np.maximum.reduce  # ndarray.max goes through a Python wrapper; this is the bare ufunc reduction


@dataclass(frozen=True)
class EyeModel:
    """Parameters of the six-cable eye, SI, ready for vectorised evaluation."""

    insertion_eye_m: np.ndarray      # (6, 3) p_m, eye frame
    head_point_m: np.ndarray         # (6, 3) C_m, head frame
    radius_m: float
    path: str
    stiffness_n_per_m: float | np.ndarray   # scalar, or (6,) per cable (a calibrated description)
    spindle_radius_m: float
    rest_length_m: np.ndarray        # (6,) l0_m
    inertia: np.ndarray              # (3, 3)
    inertia_inverse: np.ndarray      # (3, 3)
    damping_n_m_s: float
    orbital_stiffness_n_m_per_rad: float
    min_tension_n: float
    max_tension_n: float
    pretension_n: float | np.ndarray        # scalar, or (6,) per cable
    motor_limits_rad: tuple[float, float]
    muscles: tuple[str, ...]
    #: Per cable: "none" (head point → globe), "fixed" (head point → head-fixed pulley → globe) or
    #: "active" (through a pulley that moves with the eye, see :func:`.cables.active_pulley_paths`).
    pulley_models: tuple[str, ...] = ()
    pulley_point_m: np.ndarray | None = None   # (6, 3) pulleys at primary position, head frame
    pulley_fraction: float = 0.5               # k of the active pulleys

    @classmethod
    def from_description(cls, description: EyeDescription, path: str = "wrapped", **overrides) -> "EyeModel":
        """The model of ``description`` with the given cable path; ``overrides`` replace fields (e.g. damping).

        Spindle angles are the encoders': with a spindle zero offset ``z`` (a calibrated description)
        the spindle turns to ``u + z``, which is the rest length ``l0 − r_s z``.
        The cables' pulleys come from ``description.pulleys`` (none when it is None or its model is "none").
        """
        if path not in PATH_MODELS:
            raise ValueError(f"cable path must be one of {PATH_MODELS}, got {path!r}")
        eyeball, cables, muscles = description.eyeball, description.cables, description.muscles
        fields = dict(
            insertion_eye_m=muscles.insertion_eye_m, head_point_m=muscles.head_point_m, radius_m=eyeball.radius_m,
            path=path, stiffness_n_per_m=cables.stiffness_n_per_m, spindle_radius_m=cables.spindle_radius_m,
            rest_length_m=np.zeros(muscles.insertion_eye_m.shape[0]),
            inertia=eyeball.inertia_kg_m2, inertia_inverse=np.linalg.inv(eyeball.inertia_kg_m2),
            damping_n_m_s=eyeball.damping_n_m_s, orbital_stiffness_n_m_per_rad=eyeball.orbital_stiffness_n_m_per_rad,
            min_tension_n=cables.min_tension_n, max_tension_n=cables.max_tension_n, pretension_n=cables.pretension_n,
            motor_limits_rad=(description.motor.position_limit_min_rad, description.motor.position_limit_max_rad),
            muscles=muscles.names, **_pulley_fields(description),
        )
        if "pulley_models" in fields:
            primary_length = cls(**fields).path_lengths(np.eye(3))[0]
        else:
            primary_length, _, _ = lengths_and_gradients(muscles.head_point_m, muscles.insertion_eye_m,
                                                         eyeball.radius_m, path)
        fields["rest_length_m"] = (primary_length - cables.pretension_n / cables.stiffness_n_per_m
                                   - cables.spindle_radius_m * np.asarray(cables.zero_offset_rad, dtype=float))
        fields.update(overrides)
        if "inertia" in overrides and "inertia_inverse" not in overrides:
            fields["inertia_inverse"] = np.linalg.inv(fields["inertia"])
        return cls(**fields)

    def __post_init__(self):
        # Everything the cable torque needs is linear in the entries of R: with c_m = Rᵀ C_m,
        # p_m · c_m = C_mᵀ R p_m and p_m × c_m = [p_m]× Rᵀ C_m. |c_m| = |C_m| is constant, and
        # |p × c|² = r²ρ² − (p·c)². One (24, 9) matrix maps vec(R) to (p·c, p × c) for all six cables.
        p, head = self.insertion_eye_m, self._wrap_points()
        rows_dot = np.einsum("mi,mj->mij", head, p).reshape(-1, 9)
        rows_cross = np.einsum("mi,mlk->mlik", head, so3.hat(p)).reshape(-1, 9)
        rho2 = np.einsum("mi,mi->m", head, head)
        r = self.radius_m
        tangent = np.sqrt(rho2 - r * r)
        fixed_segment = np.where(np.asarray(self._models()) == "fixed",
                                 np.linalg.norm(self.head_point_m - head, axis=-1), 0.0)
        active = np.flatnonzero(np.asarray(self._models()) == "active")
        derived = dict(_linear=np.vstack([rows_dot, rows_cross]), _r2_rho2=r * r * rho2, _rho2_r2=rho2 + r * r,
                       _wrap_offset=tangent - r * np.arctan2(tangent, r) + fixed_segment,
                       _fixed_segment=fixed_segment if fixed_segment.any() else None,
                       _active=active if active.size else None)
        for name, value in derived.items():
            object.__setattr__(self, name, value)

    def _models(self) -> tuple[str, ...]:
        return self.pulley_models or ("none",) * self.n_cables

    def _wrap_points(self) -> np.ndarray:
        """The head-frame points each cable leaves for the globe: its pulley, or its head point without one."""
        if self.pulley_point_m is None:
            return self.head_point_m
        through_pulley = (np.asarray(self._models()) != "none")[:, None]
        return np.where(through_pulley, self.pulley_point_m, self.head_point_m)

    @property
    def n_cables(self) -> int:
        return self.insertion_eye_m.shape[0]

    @property
    def has_active_pulleys(self) -> bool:
        return self._active is not None

    def head_points_in_eye(self, rotation: np.ndarray) -> np.ndarray:
        """``c_m = Rᵀ C_m`` for rotations (..., 3, 3) → (..., 6, 3): the head points, or the head-fixed
        pulleys of the cables that pass through one (for active pulleys, their primary positions)."""
        if self.pulley_point_m is None:
            return self.head_point_m @ rotation
        return self._wrap_points() @ rotation

    def _active_paths(self, rotation: np.ndarray, hessians: bool = False):
        index = self._active
        return active_pulley_paths(rotation, self.pulley_point_m[index], self.head_point_m[index],
                                   self.insertion_eye_m[index], self.radius_m, self.pulley_fraction, self.path,
                                   hessians=hessians)

    def length_hessians(self, rotation: np.ndarray) -> np.ndarray:
        """Exact ∂²l/∂η² (..., 6, 3, 3) of every cable's path length at ``rotation`` (:mod:`.cables`)."""
        rotation = np.asarray(rotation, dtype=float)
        hessian = length_hessians(self.head_points_in_eye(rotation), self.insertion_eye_m, self.radius_m, self.path)
        if self._active is not None:
            hessian[..., self._active, :, :] = self._active_paths(rotation, hessians=True)[2]
        return hessian

    def _lengths_and_factors(self, pc: np.ndarray):
        """Path lengths and the factors f with g = f · (p × c), from p·c (see :mod:`.cables`)."""
        r = self.radius_m
        if self.path == "wrapped" and _MAX(pc, axis=None) < r * r:
            # Every cable wraps (the usual case): skip the straight-segment branch.
            n_norm = np.sqrt(self._r2_rho2 - pc * pc)
            return self._wrap_offset + r * np.arctan2(n_norm, pc), -r / n_norm
        straight = np.sqrt(self._rho2_r2 - 2.0 * pc)
        # A fixed pulley adds its constant segment from the head point to the length (not to g).
        straight_length = straight if self._fixed_segment is None else straight + self._fixed_segment
        if self.path == "straight":
            return straight_length, -1.0 / straight
        n_norm = np.sqrt(np.maximum(self._r2_rho2 - pc * pc, 0.0))
        wrapped = pc < r * r
        length = np.where(wrapped, self._wrap_offset + r * np.arctan2(n_norm, pc), straight_length)
        factor = np.where(wrapped, -r / np.where(n_norm > 0.0, n_norm, 1.0), -1.0 / straight)
        return length, factor

    def path_lengths(self, rotation: np.ndarray):
        """Path lengths (..., 6) and their gradients g = ∂l/∂η (..., 6, 3), as in :mod:`.cables`."""
        rotation = np.asarray(rotation, dtype=float)
        linear = rotation.reshape(rotation.shape[:-2] + (9,)) @ self._linear.T
        length, factor = self._lengths_and_factors(linear[..., :6])
        n = linear[..., 6:].reshape(rotation.shape[:-2] + (6, 3))
        gradient = n * factor[..., None]
        if self._active is not None:
            length[..., self._active], gradient[..., self._active, :] = self._active_paths(rotation)
        return length, gradient

    def cable_state(self, rotation: np.ndarray, spindle_rad: np.ndarray):
        """Lengths l (..., 6), stretches, tensions t (N) and length gradients g = ∂l/∂η (..., 6, 3)."""
        length, gradient = self.path_lengths(rotation)
        stretch = length + self.spindle_radius_m * spindle_rad - self.rest_length_m
        tension = self.stiffness_n_per_m * np.maximum(stretch, 0.0)
        return length, stretch, tension, gradient

    def tensions(self, rotation: np.ndarray, spindle_rad: np.ndarray) -> np.ndarray:
        return self.cable_state(rotation, np.asarray(spindle_rad, dtype=float))[2]

    def cable_torque(self, rotation: np.ndarray, spindle_rad: np.ndarray):
        """Net cable torque (..., 3) in the eye frame, and the tensions (..., 6)."""
        _, _, tension, gradient = self.cable_state(rotation, spindle_rad)
        return -np.einsum("...m,...mi->...i", tension, gradient), tension

    def passive_torque(self, rotation: np.ndarray, omega: np.ndarray) -> np.ndarray:
        torque = -self.damping_n_m_s * omega
        if self.orbital_stiffness_n_m_per_rad:
            torque = torque - self.orbital_stiffness_n_m_per_rad * so3.log(rotation)
        return torque

    def angular_acceleration(self, rotation, omega, spindle_rad):
        """``ω̇`` (..., 3) and the tensions (..., 6) (paper 003 eq. 1)."""
        cable, tension = self.cable_torque(rotation, spindle_rad)
        torque = cable + self.passive_torque(rotation, omega)
        gyroscopic = so3.cross(omega, omega @ self.inertia.T)
        return (torque - gyroscopic) @ self.inertia_inverse.T, tension

    def kinetic_energy(self, omega: np.ndarray) -> np.ndarray:
        return 0.5 * np.einsum("...i,ij,...j->...", omega, self.inertia, omega)

    def potential_energy(self, rotation: np.ndarray, spindle_rad: np.ndarray) -> np.ndarray:
        """Elastic energy of the taut cables plus the passive orbital stiffness (J)."""
        _, stretch, _, _ = self.cable_state(rotation, spindle_rad)
        energy = 0.5 * np.sum(self.stiffness_n_per_m * np.maximum(stretch, 0.0) ** 2, axis=-1)
        if self.orbital_stiffness_n_m_per_rad:
            phi = so3.log(rotation)
            energy = energy + 0.5 * self.orbital_stiffness_n_m_per_rad * np.einsum("...i,...i->...", phi, phi)
        return energy


def step(model: EyeModel, rotation: np.ndarray, omega: np.ndarray, spindle_rad: np.ndarray, dt_s: float):
    """One RKMK4 step (:func:`eye_plant_sim.so3.rkmk4_step`, state ω) of length ``dt_s`` with the
    motor angles held (zero-order hold).

    Returns the new ``(rotation, omega, tensions)``; tensions are at the start of the step.
    """
    def rates(stage_rotation, stage_omega):
        acceleration, tension = model.angular_acceleration(stage_rotation, stage_omega, spindle_rad)
        return stage_omega, acceleration, tension

    return so3.rkmk4_step(rotation, omega, rates, dt_s)


#: I, the three generators [e_k]× and their products [e_k]×[e_l]×: exp(θ^) = I + a Σ θ_k [e_k]× + b Σ θ_k θ_l [e_k]×[e_l]×.
_EXP_BASIS = np.concatenate([np.eye(3)[None], so3.hat(np.eye(3)),
                             np.einsum("kij,ljm->klim", so3.hat(np.eye(3)), so3.hat(np.eye(3))).reshape(9, 3, 3)])


class SingleEyeStepper:
    """The RKMK4 step of :func:`step` for one eye, with the 3-vector algebra on plain floats.

    Numerically the same scheme as :func:`step` (tests hold them together); it exists because for a
    single eye numpy's per-call overhead, not arithmetic, dominates: it measured several times faster
    than :func:`step` on one eye (eye_plant_sim README, "Measured").
    The stage orientations ``R exp(θ^)`` enter the cable model only through the linear features
    ``L vec(R exp(θ^))`` (:class:`EyeModel`), and Rodrigues' formula is linear in 13 fixed matrices, so
    once per step the features of ``R`` times each of them are computed and every stage is one
    13-term combination (exact, not an approximation).
    """

    def __init__(self, model: EyeModel):
        self.model = model
        #: Active pulleys break the linear features (their c is not linear in R): step the batch scheme instead.
        self._batch_scheme = model.has_active_pulleys
        self._inertia = model.inertia.tolist()
        self._inertia_inverse = model.inertia_inverse.tolist()
        self._linear_t = np.ascontiguousarray(model._linear.T)
        self._wrapped_model = model.path == "wrapped"
        self._r2 = model.radius_m ** 2
        self._k_r = model.stiffness_n_per_m * model.radius_m

    def acceleration(self, linear: np.ndarray, wx: float, wy: float, wz: float, offset: np.ndarray, rotation=None):
        """``ω̇ = I⁻¹ (τ − ω × I ω)`` as a float triple, with ``τ`` from :meth:`torque`, and the stretches (6,)."""
        (tx, ty, tz), stretch = self.torque(linear, wx, wy, wz, offset, rotation)
        (i00, i01, i02), (i10, i11, i12), (i20, i21, i22) = self._inertia
        hx, hy, hz = i00 * wx + i01 * wy + i02 * wz, i10 * wx + i11 * wy + i12 * wz, i20 * wx + i21 * wy + i22 * wz
        tx, ty, tz = tx - (wy * hz - wz * hy), ty - (wz * hx - wx * hz), tz - (wx * hy - wy * hx)
        (j00, j01, j02), (j10, j11, j12), (j20, j21, j22) = self._inertia_inverse
        return (j00 * tx + j01 * ty + j02 * tz, j10 * tx + j11 * ty + j12 * tz, j20 * tx + j21 * ty + j22 * tz), stretch

    def torque(self, linear: np.ndarray, wx: float, wy: float, wz: float, offset: np.ndarray, rotation=None):
        """The torque on the eye (cables, damping, orbital stiffness; N·m, eye frame) as a float triple, and the
        stretches (6,) (tension = k·stretch).

        ``linear`` is ``L vec(R)`` (24,), ``offset = r_s u − l0 + wrap offset``; ``rotation`` is needed
        only with a passive orbital stiffness.
        """
        model = self.model
        pc = linear[:6]
        n = linear[6:].reshape(6, 3)
        if self._wrapped_model and _MAX(pc) < self._r2:
            # Every cable wraps (the usual case): l = offset_w + r·θ and t·g = −k·stretch·r n/|n|.
            n_norm = np.sqrt(model._r2_rho2 - pc * pc)
            stretch = np.maximum(model.radius_m * np.arctan2(n_norm, pc) + offset, 0.0)
            tx, ty, tz = ((stretch * self._k_r / n_norm) @ n).tolist()
        else:
            length, factor = model._lengths_and_factors(pc)
            stretch = np.maximum(length + (offset - model._wrap_offset), 0.0)
            tx, ty, tz = ((-model.stiffness_n_per_m * stretch * factor) @ n).tolist()
        d = model.damping_n_m_s
        tx, ty, tz = tx - d * wx, ty - d * wy, tz - d * wz
        if model.orbital_stiffness_n_m_per_rad:
            phi = so3.log(rotation)
            tx, ty, tz = (np.array([tx, ty, tz]) - model.orbital_stiffness_n_m_per_rad * phi).tolist()
        return (tx, ty, tz), stretch

    def step(self, rotation: np.ndarray, omega, spindle_rad, dt_s: float):
        """One RKMK4 step; returns ``(rotation, omega, tensions at the start)`` like :func:`step`."""
        if self._batch_scheme:
            return step(self.model, np.asarray(rotation, dtype=float), np.asarray(omega, dtype=float),
                        np.asarray(spindle_rad, dtype=float), dt_s)
        offset = self._offset(spindle_rad)
        rotation, (wx, wy, wz), stretch = self._step_floats(rotation, *np.asarray(omega, dtype=float).tolist(),
                                                            offset, dt_s)
        return rotation, np.array([wx, wy, wz]), self.model.stiffness_n_per_m * stretch

    def advance(self, rotation: np.ndarray, omega, spindle_rad, dt_s: float, n_steps: int):
        """``n_steps`` steps; returns ``(rotation, omega)`` (same result as calling :meth:`step` n
        times, with less per-step overhead).

        ``spindle_rad`` is (6,), held through every step, or (n_steps, 6), one set per step.
        """
        offsets = self._offset(spindle_rad)
        if self._batch_scheme:
            motors = np.broadcast_to(np.asarray(spindle_rad, dtype=float), (n_steps, self.model.n_cables))
            rotation, omega = np.asarray(rotation, dtype=float), np.asarray(omega, dtype=float)
            if offsets.ndim == 2 and offsets.shape[0] != n_steps:
                raise ValueError(f"spindle_rad has {offsets.shape[0]} rows for {n_steps} steps")
            for motor in motors:
                rotation, omega, _ = step(self.model, rotation, omega, motor, dt_s)
            return rotation, omega
        if offsets.ndim == 1:
            offsets = np.broadcast_to(offsets, (n_steps, offsets.size))
        elif offsets.shape[0] != n_steps:
            raise ValueError(f"spindle_rad has {offsets.shape[0]} rows for {n_steps} steps")
        w = np.asarray(omega, dtype=float).tolist()
        for offset in offsets:
            rotation, w, _ = self._step_floats(rotation, *w, offset, dt_s)
        return rotation, np.array(w)

    def _offset(self, spindle_rad) -> np.ndarray:
        # The wrapped-path constant is folded into the offset (the general branch takes it back out).
        model = self.model
        return model.spindle_radius_m * np.asarray(spindle_rad, dtype=float) - model.rest_length_m + model._wrap_offset

    def _step_floats(self, rotation: np.ndarray, wx: float, wy: float, wz: float, offset: np.ndarray, dt_s: float):
        features = (rotation @ _EXP_BASIS).reshape(13, 9) @ self._linear_t       # (13, 24)
        passive = bool(self.model.orbital_stiffness_n_m_per_rad)

        def stage(x, y, z):
            a, b = so3.rodrigues_coefficients(x * x + y * y + z * z)
            ax, ay, az = a * x, a * y, a * z
            bx, by, bz = b * x, b * y, b * z
            coefficients = [1.0, ax, ay, az, bx * x, bx * y, bx * z, by * x, by * y, by * z, bz * x, bz * y, bz * z]
            linear = np.dot(coefficients, features)
            return linear, (rotation @ so3.exp(np.array([x, y, z])) if passive else None)

        h2 = 0.5 * dt_s
        (a1x, a1y, a1z), stretch = self.acceleration(features[0], wx, wy, wz, offset, rotation)
        o2 = (wx + h2 * a1x, wy + h2 * a1y, wz + h2 * a1z)
        t2 = (h2 * wx, h2 * wy, h2 * wz)
        k2 = so3.right_jacobian_inverse_apply_floats(*t2, *o2)
        linear, stage_rotation = stage(*t2)
        (a2x, a2y, a2z), _ = self.acceleration(linear, *o2, offset, stage_rotation)
        o3 = (wx + h2 * a2x, wy + h2 * a2y, wz + h2 * a2z)
        t3 = (h2 * k2[0], h2 * k2[1], h2 * k2[2])
        k3 = so3.right_jacobian_inverse_apply_floats(*t3, *o3)
        linear, stage_rotation = stage(*t3)
        (a3x, a3y, a3z), _ = self.acceleration(linear, *o3, offset, stage_rotation)
        o4 = (wx + dt_s * a3x, wy + dt_s * a3y, wz + dt_s * a3z)
        t4 = (dt_s * k3[0], dt_s * k3[1], dt_s * k3[2])
        k4 = so3.right_jacobian_inverse_apply_floats(*t4, *o4)
        linear, stage_rotation = stage(*t4)
        (a4x, a4y, a4z), _ = self.acceleration(linear, *o4, offset, stage_rotation)
        h6 = dt_s / 6.0
        theta = (h6 * (wx + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]), h6 * (wy + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
                 h6 * (wz + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]))
        new_omega = (wx + h6 * (a1x + 2.0 * a2x + 2.0 * a3x + a4x), wy + h6 * (a1y + 2.0 * a2y + 2.0 * a3y + a4y),
                     wz + h6 * (a1z + 2.0 * a2z + 2.0 * a3z + a4z))
        return rotation @ so3.exp_floats(*theta), new_omega, stretch


@dataclass
class Trajectory:
    """A simulated run: times (N,), rotations (N, [B,] 3, 3), ω (N, [B,] 3), tensions (N, [B,] 6)."""

    time_s: np.ndarray
    rotation: np.ndarray
    omega: np.ndarray
    tension_n: np.ndarray
    spindle_rad: np.ndarray


def _spindle_schedule(spindle_rad, time_s: float) -> np.ndarray:
    return np.asarray(spindle_rad(time_s) if callable(spindle_rad) else spindle_rad, dtype=float)


def simulate(model: EyeModel, rotation0, omega0, spindle_rad, duration_s: float, dt_s: float = 1e-3,
             record_every: int = 1) -> Trajectory:
    """Fixed-step (RKMK4) run; ``spindle_rad`` is an array (held) or a function of time (sampled per step).

    Works for one eye (``rotation0`` (3, 3)) or a batch (``(B, 3, 3)``); records every
    ``record_every``-th step and the last one.
    """
    rotation, omega = np.array(rotation0, dtype=float), np.array(omega0, dtype=float)
    n_steps = int(round(duration_s / dt_s))
    records = []
    for index in range(n_steps + 1):
        u = _spindle_schedule(spindle_rad, index * dt_s)
        if index % record_every == 0 or index == n_steps:
            records.append((index * dt_s, rotation, omega, model.tensions(rotation, u), u))
        if index < n_steps:
            rotation, omega, _ = step(model, rotation, omega, u, dt_s)
    times, rotations, omegas, tensions, motors = (np.array(column) for column in zip(*records))
    return Trajectory(times, rotations, omegas, tensions, motors)


def quaternion_state_derivative(model: EyeModel, y: np.ndarray, spindle_rad: np.ndarray) -> np.ndarray:
    """d/dt of ``y = [q (x, y, z, w), ω]`` for the reference integrator: ``q̇ = ½ q ⊗ (ω, 0)``, eq. 1 for ω̇."""
    q = y[:4] / np.linalg.norm(y[:4])
    omega = y[4:]
    acceleration, _ = model.angular_acceleration(Rotation.from_quat(q).as_matrix(), omega, spindle_rad)
    x, yq, z, w = q
    wx, wy, wz = omega
    q_dot = 0.5 * np.array([w * wx + yq * wz - z * wy, w * wy + z * wx - x * wz,
                            w * wz + x * wy - yq * wx, -x * wx - yq * wy - z * wz])
    return np.concatenate([q_dot, acceleration])


def simulate_reference(model: EyeModel, rotation0, omega0, spindle_rad, duration_s: float,
                       sample_times_s=None, rtol: float = 1e-11, atol: float = 1e-13,
                       max_step_s: float = np.inf) -> Trajectory:
    """High-accuracy reference for one eye: DOP853 on (quaternion, ω), quaternion renormalised on output.

    ``spindle_rad`` as for :func:`simulate`; a function of time is evaluated inside the integrator, so
    give ``max_step_s`` no larger than its steps' spacing (or integrate piecewise) when it jumps.
    """
    quaternion0 = Rotation.from_matrix(np.asarray(rotation0, dtype=float)).as_quat()

    def rhs(t, y):
        return quaternion_state_derivative(model, y, _spindle_schedule(spindle_rad, t))

    if sample_times_s is None:
        sample_times_s = np.linspace(0.0, duration_s, 101)
    solution = solve_ivp(rhs, (0.0, duration_s), np.concatenate([quaternion0, np.asarray(omega0, dtype=float)]),
                         method="DOP853", t_eval=sample_times_s, rtol=rtol, atol=atol, max_step=max_step_s)
    if not solution.success:
        raise RuntimeError(f"reference integration failed: {solution.message}")
    quaternions = solution.y[:4].T / np.linalg.norm(solution.y[:4].T, axis=1, keepdims=True)
    rotations = Rotation.from_quat(quaternions).as_matrix()
    omegas = solution.y[4:].T
    motors = np.array([_spindle_schedule(spindle_rad, t) for t in solution.t])
    tensions = np.array([model.tensions(r, u) for r, u in zip(rotations, motors)])
    return Trajectory(solution.t, rotations, omegas, tensions, motors)


def _pulley_fields(description: EyeDescription) -> dict:
    """The :class:`EyeModel` pulley fields of ``description`` (empty without pulleys)."""
    pulleys = getattr(description, "pulleys", None)
    if pulleys is None or pulleys.model == "none":
        return {}
    names = description.muscles.names
    points = np.array(description.muscles.head_point_m, dtype=float)
    models = []
    for index, name in enumerate(names):
        if name in pulleys.names:
            points[index] = pulleys.point_m[pulleys.names.index(name)]
            models.append(pulleys.model)
        else:
            models.append("none")
    points.setflags(write=False)
    return dict(pulley_models=tuple(models), pulley_point_m=points, pulley_fraction=pulleys.active_fraction)

