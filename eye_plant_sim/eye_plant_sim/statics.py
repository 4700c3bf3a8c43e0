"""Inverse statics: the motor angles that hold the eye at rest at a given orientation, without slack.

At a fixed orientation R the cable torque is linear in the tensions, ``τ = −Gᵀ t`` with
``G = ∂l/∂η`` (:mod:`eye_plant_sim.cables`), so the rest condition ``τ_cables + τ_passive = 0``
(paper 001 eq. 8 with ω = 0) is three linear equations in the six tensions. Every cable must be
taut, ``t_min ≤ t ≤ t_max``, and every motor within its limits: ``u = (l0 + t/k − l(R)) / r_s``
is affine in t, so the motor limits are bounds on t as well. This is solved exactly as a small
strictly convex QP (DAQP, a dual active-set solver):

    minimise Σ_m (t_m − t_pre)²   subject to   Gᵀ t = τ_passive(R),  lo(R) ≤ t ≤ hi(R)

**The rule for the remaining three degrees of freedom** is *closest to the pretension*: of all
tension sets that hold the eye, take the one nearest (Euclidean) to the description's uniform
pretension. It keeps co-contraction at the robot's designed level instead of driving it to
the no-slack minimum, which would leave no margin for the dynamics.

**Stability.** The stiffness ``K = −∂τ/∂η`` at the equilibrium (symmetric there, see
:mod:`eye_plant_sim.equilibrium`) must be positive definite — with positive damping the
equilibrium is then asymptotically stable — and, to be useful, at least
:data:`STIFFNESS_MARGIN_N_M_PER_RAD` in every direction. Its eigenvalues are reported. K is affine in the
tensions, ``K(t) = Σ k g gᵀ + Σ t_m H_m`` (H_m the path-length Hessians), and a wrapped cable
whose head point comes near the antipode of its insertion adds a strongly negative ``t·H`` (it
can slip sideways over the globe). So when the closest-to-pretension set is unstable, the
rule becomes: *closest to the pretension among the tension sets with* ``K(t) ⪰ margin·I``, a
convex QP with a linear matrix inequality (solved with Clarabel, then projected exactly onto the
torque balance and re-checked). Only if no taut, in-limits tension set is stable is the
orientation reported unstable.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import clarabel
import daqp
import numpy as np
from scipy import sparse
from scipy.spatial.transform import Rotation

from eye_description.frames import from_gaze_angles, listing_from_gaze_angles

from . import so3
from .dynamics import EyeModel
from .equilibrium import StaticEquilibrium, stiffness, stiffness_terms

#: Smallest stiffness eigenvalue (N·m/rad) an equilibrium must have to count as stable. A merely
#: positive K is not enough in practice: with K → 0 the restoring torque is dominated by the
#: nonlinear terms and a 1° disturbance escapes (measured at 32° adduction with K_min = 0.01).
#: 0.1 N·m/rad bounds the slowest settling time constant D/K by 0.4 s with the default damping.
STIFFNESS_MARGIN_N_M_PER_RAD = 0.1
#: Radius of the neighbourhood in which the stiffness must stay positive definite (with the
#: equilibrium's motor command held). Near a wrapped cable's antipodal configuration the stiffness
#: changes sign within a fraction of a degree, so a positive K at the target alone does not keep a
#: disturbed eye there (measured: at 33.5° adduction K_min = 0.1 N·m/rad, yet a 1.7° push escapes).
BASIN_RADIUS_RAD = np.radians(2.0)
_SQRT2 = np.sqrt(2.0)
_BASIN_DIRECTIONS = np.vstack([np.eye(3), -np.eye(3),
                               np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) / np.sqrt(3)])


def orientation_from_angles(horizontal_rad, vertical_rad, torsion_rad=0.0) -> Rotation:
    """Gaze (h, v) as Fick angles of the line of sight, at Listing's-law orientation, then torsion.

    ``R = L(h, v) · Rx(torsion)``: the torsion is the rotation about the line of sight away from
    Listing's law (positive = extorsion for the right eye, :mod:`eye_description.frames`).
    """
    listing = listing_from_gaze_angles(horizontal_rad, vertical_rad)
    return listing * from_gaze_angles(0.0, 0.0, torsion_rad)


def _qp(gradients, passive_torque, lower, upper, target):
    n = gradients.shape[0]
    hessian = np.eye(n)
    linear_cost = -np.full(n, target)
    rows = np.ascontiguousarray(gradients.T)           # −Gᵀ t + τ_passive = 0
    rhs = np.asarray(passive_torque, dtype=float)
    upper_all = np.ascontiguousarray(np.concatenate([upper, rhs]))
    lower_all = np.ascontiguousarray(np.concatenate([lower, rhs]))
    sense = np.zeros(upper_all.size, dtype=np.int32)
    sense[n:] = 5  # equality (active and immutable)
    x, _, exitflag, _ = daqp.solve(hessian, linear_cost, rows, upper_all, lower_all, sense)
    if exitflag < 1:
        return None
    x = np.asarray(x, dtype=float)
    if (np.abs(gradients.T @ x - rhs).max() > 1e-9 or np.any(x < lower - 1e-9) or np.any(x > upper + 1e-9)):
        return None
    return x


def _svec(matrices: np.ndarray) -> np.ndarray:
    """Clarabel's PSD-triangle vectorisation: upper triangle by columns, off-diagonals × √2."""
    m = np.asarray(matrices)
    return np.stack([m[..., 0, 0], _SQRT2 * m[..., 0, 1], m[..., 1, 1],
                     _SQRT2 * m[..., 0, 2], _SQRT2 * m[..., 1, 2], m[..., 2, 2]], axis=-1)


def _stable_qp(gradient, passive_torque, lower, upper, target, k0, hessians):
    """Closest-to-target tensions with torque balance, bounds and ``K(t) ⪰ margin·I`` (Clarabel)."""
    n = gradient.shape[0]
    rhs = np.asarray(passive_torque, dtype=float)
    rows = np.vstack([gradient.T, np.eye(n), -np.eye(n), -_svec(hessians).T])
    bounds = np.concatenate([rhs, upper, -lower, _svec(k0 - STIFFNESS_MARGIN_N_M_PER_RAD * np.eye(3))])
    cones = [clarabel.ZeroConeT(3), clarabel.NonnegativeConeT(2 * n), clarabel.PSDTriangleConeT(3)]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    solution = clarabel.DefaultSolver(sparse.csc_matrix(2.0 * np.eye(n)), -2.0 * np.full(n, target),
                                      sparse.csc_matrix(rows), bounds, cones, settings).solve()
    if str(solution.status) not in ("Solved", "AlmostSolved"):
        return None
    t = np.asarray(solution.x, dtype=float)
    # Exact projection onto the torque balance (the interior-point answer is feasible to ~1e-8).
    t = t - gradient @ np.linalg.solve(gradient.T @ gradient, gradient.T @ t - rhs)
    if np.any(t < lower - 1e-7) or np.any(t > upper + 1e-7):
        return None
    return np.clip(t, lower, upper)


def solve_equilibrium(model: EyeModel, rotation, check_stability: bool = True) -> StaticEquilibrium:
    """Spindle angles and tensions that hold the eye at rest at ``rotation`` (Rotation or 3×3)."""
    matrix = rotation.as_matrix() if isinstance(rotation, Rotation) else np.asarray(rotation, dtype=float)
    length, gradient = model.path_lengths(matrix)
    passive = np.zeros(3)
    if model.orbital_stiffness_n_m_per_rad:
        passive = -model.orbital_stiffness_n_m_per_rad * so3.log(matrix)
    k, r_s = model.stiffness_n_per_m, model.spindle_radius_m
    u_low, u_high = model.motor_limits_rad
    motor_low = k * (length + r_s * u_low - model.rest_length_m)
    motor_high = k * (length + r_s * u_high - model.rest_length_m)
    tension_low = np.full(model.n_cables, model.min_tension_n)
    tension_high = np.full(model.n_cables, model.max_tension_n)
    lower, upper = np.maximum(tension_low, motor_low), np.minimum(tension_high, motor_high)
    nan6 = np.full(model.n_cables, np.nan)

    def infeasible(reason):
        return StaticEquilibrium(False, reason, matrix, nan6, nan6)

    tensions = None
    if np.all(lower <= upper):
        tensions = _qp(gradient, passive, lower, upper, model.pretension_n)
    if tensions is None:
        if _qp(gradient, passive, tension_low, np.full(model.n_cables, 1e6), model.pretension_n) is None:
            return infeasible("cables: no set of taut cables (every tension >= the minimum) balances the eye here")
        if _qp(gradient, passive, tension_low, tension_high, model.pretension_n) is None:
            return infeasible("tension limits: holding the eye here needs a cable above the maximum tension")
        return infeasible("motor limits: the tensions that hold the eye here need a motor beyond its position limits")
    eigenvalues = np.full(3, np.nan)
    if check_stability:
        k0, hessians = stiffness_terms(model, matrix, gradient=gradient)
        eigenvalues = np.linalg.eigvalsh(k0 + np.einsum("m,mij->ij", tensions, hessians))
        if eigenvalues.min() < STIFFNESS_MARGIN_N_M_PER_RAD:
            stable = _stable_qp(gradient, passive, lower, upper, model.pretension_n, k0, hessians)
            if stable is not None:
                stable_eigenvalues = np.linalg.eigvalsh(k0 + np.einsum("m,mij->ij", stable, hessians))
                if (stable_eigenvalues.min() >= STIFFNESS_MARGIN_N_M_PER_RAD * (1 - 1e-6)
                        and np.abs(gradient.T @ stable - passive).max() < 1e-9):
                    tensions, eigenvalues = stable, stable_eigenvalues
        if eigenvalues.min() < STIFFNESS_MARGIN_N_M_PER_RAD * (1 - 1e-6):
            spindle = (model.rest_length_m + tensions / k - length) / r_s
            return StaticEquilibrium(False, f"unstable: no taut, in-limits tension set gives a stiffness of at "
                                     f"least {STIFFNESS_MARGIN_N_M_PER_RAD} N*m/rad in every direction (closest to "
                                     f"pretension: smallest eigenvalue {eigenvalues.min():.4g} N*m/rad)",
                                     matrix, spindle, tensions, eigenvalues)
    spindle = (model.rest_length_m + tensions / k - length) / r_s
    if check_stability:
        softest = _softest_stiffness_nearby(model, matrix, spindle)
        if softest <= 0.0:
            return StaticEquilibrium(False, f"unstable: the stiffness is positive definite here but not within "
                                     f"{np.degrees(BASIN_RADIUS_RAD):g} deg of the target (smallest eigenvalue "
                                     f"there {softest:.4g} N*m/rad): a small disturbance escapes", matrix, spindle,
                                     tensions, eigenvalues)
    return StaticEquilibrium(True, "", matrix, spindle, tensions, eigenvalues)


def _softest_stiffness_nearby(model: EyeModel, rotation: np.ndarray, spindle_rad: np.ndarray) -> float:
    """Smallest eigenvalue of sym(−∂τ/∂η) on the sphere of :data:`BASIN_RADIUS_RAD` around ``rotation``,
    with the spindles held at ``spindle_rad`` (:func:`eye_plant_sim.equilibrium.stiffness`, all directions at once)."""
    nearby = rotation @ so3.exp(BASIN_RADIUS_RAD * _BASIN_DIRECTIONS)
    _, _, tensions, gradient = model.cable_state(nearby, spindle_rad)
    return float(np.linalg.eigvalsh(stiffness(model, nearby, tensions, gradient=gradient)).min())


def rest_orientation(model: EyeModel, spindle_rad, initial_rotation, *, iterations: int = 50,
                     tolerance_rad: float = 1e-12) -> tuple[np.ndarray, np.ndarray]:
    """Forward statics: where the eye comes to rest with the spindles held at ``spindle_rad``.

    The rest is a minimum of the elastic energy :meth:`EyeModel.potential_energy` (paper 001 eq. 8
    with ω = 0: the cable torque is its negative gradient). From ``initial_rotation`` each step is
    Newton's, ``R ← R exp(α δ^)`` with ``K δ = τ`` and ``K`` the symmetric stiffness
    (:func:`eye_plant_sim.equilibrium.stiffness`), or the torque itself where ``K`` is not
    positive definite, at most 0.1 rad; ``α`` is halved until the energy falls, so the iteration
    cannot settle on a saddle. Batched over leading axes (``spindle_rad`` (..., 6), rotations
    (..., 3, 3)). Returns the rotations and a mask of those converged (step below ``tolerance_rad``)
    with every cable taut and ``K`` positive definite.
    """
    rotation = np.array(initial_rotation, dtype=float)
    spindles = np.asarray(spindle_rad, dtype=float)
    batch_shape = rotation.shape[:-2]
    no_motion = np.zeros(batch_shape + (3,))
    converged = np.zeros(batch_shape, dtype=bool)
    for _ in range(iterations):
        torque, tension = model.cable_torque(rotation, spindles)
        torque = torque + model.passive_torque(rotation, no_motion)
        symmetric = stiffness(model, rotation, tension)
        positive = np.linalg.eigvalsh(symmetric)[..., 0] > 0.0
        safe = np.where(positive[..., None, None], symmetric, np.eye(3))
        newton = np.linalg.solve(safe, torque[..., None])[..., 0]
        scale = 1.0 / np.maximum(np.abs(symmetric).max(axis=(-1, -2)), 1e-12)
        delta = np.where(positive[..., None], newton, scale[..., None] * torque)
        # At most 0.1 rad a step: from far away the iteration must not leap out of the basin (with
        # every cable slack the energy is lowest of all).
        norm = np.linalg.norm(delta, axis=-1, keepdims=True)
        delta = delta * np.minimum(1.0, 0.1 / np.maximum(norm, 1e-300))
        energy = model.potential_energy(rotation, spindles)
        alpha = np.ones(batch_shape)
        for _ in range(30):
            trial = rotation @ so3.exp(alpha[..., None] * delta)
            worse = model.potential_energy(trial, spindles) > energy + 1e-15 * np.abs(energy)
            if not np.any(worse):
                break
            alpha = np.where(worse, 0.5 * alpha, alpha)
        rotation = rotation @ so3.exp(alpha[..., None] * delta)
        converged = np.linalg.norm(alpha[..., None] * delta, axis=-1) < tolerance_rad
        if np.all(converged):
            break
    _, tension = model.cable_torque(rotation, spindles)
    positive = np.linalg.eigvalsh(stiffness(model, rotation, tension))[..., 0] > 0.0
    return rotation, converged & np.all(tension > 0.0, axis=-1) & positive


@dataclass(frozen=True)
class WorkspaceMap:
    """Feasibility over a horizontal × vertical × torsion grid (rad), with min tension (NaN where infeasible)."""

    horizontal_rad: np.ndarray
    vertical_rad: np.ndarray
    torsion_rad: np.ndarray
    feasible: np.ndarray          # (H, V, T) bool
    min_tension_n: np.ndarray     # (H, V, T)
    reasons: dict                 # reason prefix → count

    @property
    def feasible_fraction(self) -> float:
        return float(self.feasible.mean())


def workspace_map(model: EyeModel, horizontal_rad, vertical_rad, torsion_rad=(0.0,),
                  progress: bool | None = None) -> WorkspaceMap:
    """Solve the equilibrium on every grid point (:func:`orientation_from_angles`), with a tqdm bar.

    The bar goes to stderr, and only when stderr is a terminal (tqdm's ``disable=None``) unless
    ``progress`` says otherwise.
    """
    from tqdm import tqdm

    h, v, t = (np.atleast_1d(np.asarray(a, dtype=float)) for a in (horizontal_rad, vertical_rad, torsion_rad))
    feasible = np.zeros((h.size, v.size, t.size), dtype=bool)
    min_tension = np.full(feasible.shape, np.nan)
    reasons: dict[str, int] = {}
    grid = [(i, j, k) for i in range(h.size) for j in range(v.size) for k in range(t.size)]
    bar = tqdm(grid, desc="workspace", unit="orientation", file=sys.stderr,
               disable=None if progress is None else not progress)
    for i, j, k in bar:
        result = solve_equilibrium(model, orientation_from_angles(h[i], v[j], t[k]))
        feasible[i, j, k] = result.feasible
        if result.feasible:
            min_tension[i, j, k] = result.min_tension_n
        else:
            key = result.reason.split(":")[0]
            reasons[key] = reasons.get(key, 0) + 1
    return WorkspaceMap(h, v, t, feasible, min_tension, reasons)


def reachable_range(model: EyeModel, axis: str, limit_deg: float = 90.0, resolution_deg: float = 0.5):
    """[min, max] (deg) of the contiguous feasible interval through primary position along one axis.

    ``axis`` is "horizontal", "vertical" (gaze angles at Listing's law) or "torsion" (about the line
    of sight at primary gaze). Scans outward from 0 in steps of ``resolution_deg`` and then bisects
    the boundary to 0.01 deg.
    """
    def feasible(angle_deg):
        angles = {"horizontal": (angle_deg, 0.0, 0.0), "vertical": (0.0, angle_deg, 0.0),
                  "torsion": (0.0, 0.0, angle_deg)}[axis]
        return solve_equilibrium(model, orientation_from_angles(*np.radians(angles))).feasible

    if not feasible(0.0):
        return [float("nan"), float("nan")]
    bounds = []
    for sign in (-1.0, 1.0):
        inside = 0.0
        outside = None
        angle = resolution_deg
        while angle <= limit_deg + 1e-9:
            if feasible(sign * angle):
                inside = angle
                angle += resolution_deg
            else:
                outside = angle
                break
        if outside is None:
            bounds.append(sign * inside)
            continue
        while outside - inside > 0.01:
            middle = 0.5 * (inside + outside)
            inside, outside = (middle, outside) if feasible(sign * middle) else (inside, middle)
        bounds.append(sign * inside)
    return [bounds[0], bounds[1]]
