"""A static equilibrium of the six-cable eye, and the stiffness about it (paper 001 eqs 8–9).

Shared by :mod:`eye_plant_sim.statics`, which solves for equilibria, and
:mod:`eye_plant_sim.linearize`, which linearises about them; neither imports the other.

**Stiffness.** With ``R = R̄ exp(η^)`` and the spindles held, the cable and passive torque
``τ = Σ_m −t_m g_m − K_orb log R`` (:mod:`eye_plant_sim.dynamics`) has the exact derivative

    K = −∂τ/∂η = Σ_taut k g gᵀ + Σ_m t_m (H_m + ½ [g_m]×) + K_orb J_r(log R)⁻¹

(``H_m`` the path-length Hessians of :func:`eye_plant_sim.cables.length_hessians`; a taut cable's
tension ``t = k (l + r_s u − l0)`` gives the ``k g gᵀ``; the ``½ [g]×`` comes from g being
expressed in the perturbed body frame). It is affine in the tensions, ``K(t) = K_0 + Σ t_m T_m``,
which the stability LMI of :mod:`eye_plant_sim.statics` uses. At an equilibrium the skew parts
cancel (``Σ t g = τ_passive``), so there K is the symmetric stiffness; ``symmetric=True`` keeps
only the symmetric parts anywhere (what bounds the potential energy's curvature).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import so3
from .dynamics import EyeModel


@dataclass(frozen=True)
class StaticEquilibrium:
    """An equilibrium of the eye at ``rotation`` (or why there is none), from inverse statics.

    ``reason`` is empty when ``feasible``; otherwise it says which constraint fails
    ("cables", "tension limits", "motor limits", "unstable").
    """

    feasible: bool
    reason: str
    rotation: np.ndarray                 # (3, 3)
    spindle_rad: np.ndarray              # (6,) spindle angles that hold it, NaN when infeasible
    tensions_n: np.ndarray               # (6,), NaN when infeasible
    stiffness_eigenvalues: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))  # N·m/rad

    @property
    def min_tension_n(self) -> float:
        return float(np.min(self.tensions_n))

    def as_dict(self) -> dict:
        """JSON-ready: NaN (no solution) becomes None."""
        clean = lambda values: [None if math.isnan(v) else float(v) for v in np.asarray(values, dtype=float)]
        minimum = self.min_tension_n
        return {"feasible": self.feasible, "reason": self.reason,
                "spindle_rad": clean(self.spindle_rad), "tensions_n": clean(self.tensions_n),
                "min_tension_n": None if math.isnan(minimum) else minimum,
                "stiffness_eigenvalues_n_m_per_rad": clean(self.stiffness_eigenvalues)}


def stiffness_terms(model: EyeModel, rotation: np.ndarray, taut: np.ndarray | None = None, symmetric: bool = True,
                    gradient: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``K_0`` (..., 3, 3) and ``T`` (..., 6, 3, 3) of ``K(t) = K_0 + Σ_m t_m T_m`` at ``rotation`` (..., 3, 3).

    ``taut`` (..., 6) says which cables are taut (default: all); ``symmetric`` drops the skew parts
    (``½ [g]×`` and that of ``J_r⁻¹``); ``gradient`` (..., 6, 3), when the caller has it, saves a
    path evaluation. Units: N·m/rad, and m per cable for ``T`` (times N).
    """
    rotation = np.asarray(rotation, dtype=float)
    if gradient is None:
        _, gradient = model.path_lengths(rotation)
    k = model.stiffness_n_per_m * (np.ones(gradient.shape[:-1]) if taut is None else taut)
    constant = np.einsum("...m,...mi,...mj->...ij", k, gradient, gradient)
    if model.orbital_stiffness_n_m_per_rad:
        jr = so3.right_jacobian_inverse(so3.log(rotation))
        constant = constant + model.orbital_stiffness_n_m_per_rad * (
            0.5 * (jr + np.swapaxes(jr, -1, -2)) if symmetric else jr)
    hessian = model.length_hessians(rotation)
    return constant, hessian if symmetric else hessian + 0.5 * so3.hat(gradient)


def stiffness(model: EyeModel, rotation: np.ndarray, tensions: np.ndarray, symmetric: bool = True,
              gradient: np.ndarray | None = None) -> np.ndarray:
    """``K = −∂τ/∂η`` (..., 3, 3), N·m/rad, at ``rotation`` with the given ``tensions`` (..., 6) (module doc).

    Cables with positive tension are taut; slack ones contribute nothing.
    """
    tensions = np.asarray(tensions, dtype=float)
    constant, per_tension = stiffness_terms(model, rotation, tensions > 0.0, symmetric, gradient)
    return constant + np.einsum("...m,...mij->...ij", tensions, per_tension)
