"""Cable paths from a head-fixed point to an insertion on the globe: lengths and exact derivatives.

A cable runs from its head point ``C`` (head frame) to its insertion ``p`` (eye frame, |p| = r).
In the eye frame the head point is ``c = Rᵀ C``, so every quantity is a function ``f(c)`` of c
with p fixed. Two path models:

- **straight** (paper 003 eq. 4): ``l = |c − p|``, the force along ``c − p`` acting at p. If the
  segment dips into the globe (``p · c < r²``) this cable passes through the eyeball, as in the paper.
- **wrapped** (default): the cable leaves C along the tangent to the sphere and follows the great
  circle through p and c down to p. With ρ = |c|, θ = ∠(p, c) and the tangent angle
  α = acos(r/ρ): ``l = √(ρ² − r²) + r (θ − α)`` when θ > α, else the straight segment (which then
  does not touch the globe). The force acts at the tangent point. l is C¹ across θ = α.

Derivatives are with respect to the body perturbation η of ``R = R̄ exp(η^)`` (paper 001 eq. 17),
under which ``c(η) = exp(−η^) c``:

- gradient ``g = ∂l/∂η = ∇f × c``. For both paths it is along ``n = p × c``:
  straight ``g = −n / l``, wrapped ``g = −r n / |n|``; the cable's torque on the eye is ``−t g``
  (paper 003 eq. 3, ``p × f`` for the straight path, ``r·t`` about n for the wrapped one).
- Hessian ``H = [c]×ᵀ ∇²f [c]× + ½ (∇f cᵀ + c ∇fᵀ) − (∇f · c) I`` (second-order expansion of
  ``exp(−η^) c``), with ∇f and ∇²f of the straight or wrapped length in c (derived here).
"""

from __future__ import annotations

import numpy as np

from .so3 import cross, hat

PATH_MODELS = ("wrapped", "straight")


def _check_path(path: str) -> None:
    if path not in PATH_MODELS:
        raise ValueError(f"cable path must be one of {PATH_MODELS}, got {path!r}")


def lengths_and_gradients(c: np.ndarray, p: np.ndarray, radius: float, path: str = "wrapped"):
    """Path lengths (..., m), gradients ∂l/∂η (..., m, 3) and the wrapped mask (..., m).

    ``c``: head points in the eye frame (..., m, 3); ``p``: insertions (m, 3) on the sphere of ``radius``.
    """
    _check_path(path)
    n = np.cross(p, c)
    n_norm = np.sqrt(np.einsum("...i,...i->...", n, n))
    pc = np.einsum("...i,...i->...", c, p)
    d = c - p
    straight_length = np.sqrt(np.einsum("...i,...i->...", d, d))
    if path == "straight":
        return straight_length, -n / straight_length[..., None], np.zeros(straight_length.shape, dtype=bool)
    rho2 = np.einsum("...i,...i->...", c, c)
    wrapped = pc < radius * radius
    theta = np.arctan2(n_norm, pc)
    tangent = np.sqrt(rho2 - radius * radius)
    alpha = np.arctan2(tangent, radius)
    length = np.where(wrapped, tangent + radius * (theta - alpha), straight_length)
    factor = np.where(wrapped, radius / np.where(n_norm > 0.0, n_norm, 1.0), 1.0 / straight_length)
    return length, -factor[..., None] * n, wrapped


def _length_and_gradient_in_c(c: np.ndarray, p: np.ndarray, radius: float, path: str):
    """f (..., m) and ∇f (..., m, 3) of the straight or wrapped length from the eye-frame point c to p."""
    d = c - p
    straight_length = np.sqrt(np.sum(d * d, axis=-1))
    grad_straight = d / straight_length[..., None]
    if path == "straight":
        return straight_length, grad_straight
    rho = np.sqrt(np.sum(c * c, axis=-1))
    c_hat = c / rho[..., None]
    p_hat = p / radius
    w = np.sum(p_hat * c_hat, axis=-1)
    s = np.sqrt(np.maximum(1.0 - w * w, 1e-300))
    tangent = np.sqrt(rho * rho - radius * radius)
    grad_theta = -(p_hat - w[..., None] * c_hat) / (rho * s)[..., None]
    wrapped = w * rho < radius
    length = np.where(wrapped, tangent + radius * (np.arctan2(s, w) - np.arctan2(tangent, radius)), straight_length)
    gradient = np.where(wrapped[..., None], (tangent / rho)[..., None] * c_hat + radius * grad_theta, grad_straight)
    return length, gradient


def _length_derivatives_in_c(c: np.ndarray, p: np.ndarray, radius: float, path: str):
    """∇f (..., m, 3) and ∇²f (..., m, 3, 3) of the straight or wrapped length f(c) in the eye-frame point c."""
    eye = np.eye(3)
    d = c - p
    straight_length = np.linalg.norm(d, axis=-1)
    d_hat = d / straight_length[..., None]
    grad_straight = d_hat
    hess_straight = (eye - d_hat[..., :, None] * d_hat[..., None, :]) / straight_length[..., None, None]
    if path == "straight":
        return grad_straight, hess_straight
    rho = np.linalg.norm(c, axis=-1)
    c_hat = c / rho[..., None]
    p_hat = p / radius
    w = np.einsum("...i,...i->...", p_hat, c_hat)
    s = np.sqrt(np.maximum(1.0 - w * w, 1e-300))
    tangent = np.sqrt(rho * rho - radius * radius)
    sin_alpha = tangent / rho
    d_sin_alpha = radius * radius / (rho * rho * tangent)
    projector = eye - c_hat[..., :, None] * c_hat[..., None, :]
    grad_w = (p_hat - w[..., None] * c_hat) / rho[..., None]
    grad_theta = -grad_w / s[..., None]
    hess_w = (-(c_hat[..., :, None] * grad_w[..., None, :] + grad_w[..., :, None] * c_hat[..., None, :])
              / rho[..., None, None] - w[..., None, None] * projector / (rho * rho)[..., None, None])
    hess_theta = (-hess_w / s[..., None, None]
                  - (w / s ** 3)[..., None, None] * grad_w[..., :, None] * grad_w[..., None, :])
    grad_wrapped = sin_alpha[..., None] * c_hat + radius * grad_theta
    hess_wrapped = (d_sin_alpha[..., None, None] * c_hat[..., :, None] * c_hat[..., None, :]
                    + (sin_alpha / rho)[..., None, None] * projector + radius * hess_theta)
    wrapped = np.einsum("...i,...i->...", c, p) < radius * radius
    grad_f = np.where(wrapped[..., None], grad_wrapped, grad_straight)
    hess_f = np.where(wrapped[..., None, None], hess_wrapped, hess_straight)
    return grad_f, hess_f


def length_hessians(c: np.ndarray, p: np.ndarray, radius: float, path: str = "wrapped") -> np.ndarray:
    """Exact Hessians ∂²l/∂η² (..., m, 3, 3) of the path lengths (see the module docstring)."""
    _check_path(path)
    eye = np.eye(3)
    grad_f, hess_f = _length_derivatives_in_c(c, p, radius, path)
    cx = hat(c)
    first = np.swapaxes(cx, -1, -2) @ hess_f @ cx
    outer = 0.5 * (grad_f[..., :, None] * c[..., None, :] + c[..., :, None] * grad_f[..., None, :])
    trace = np.einsum("...i,...i->...", grad_f, c)[..., None, None] * eye
    return first + outer - trace


#: The Levi-Civita symbol ε_ijk.
_LEVI_CIVITA = np.zeros((3, 3, 3))
_LEVI_CIVITA[0, 1, 2] = _LEVI_CIVITA[1, 2, 0] = _LEVI_CIVITA[2, 0, 1] = 1.0
_LEVI_CIVITA[0, 2, 1] = _LEVI_CIVITA[2, 1, 0] = _LEVI_CIVITA[1, 0, 2] = -1.0


def _rotation_second_order(v: np.ndarray) -> np.ndarray:
    """T (..., 3, 3, 3) with ``exp(η^) v = v + η × v + ½ Σ T[:, j, k] η_j η_k + O(η³)``.

    The second-order term ``½ η × (η × v) = ½ ((η·v) η − |η|² v)`` gives
    ``T_ijk = ½ (δ_ij v_k + δ_ik v_j) − δ_jk v_i``.
    """
    eye = np.eye(3)
    return (0.5 * (eye[:, :, None] * v[..., None, None, :] + eye[:, None, :] * v[..., None, :, None])
            - eye[None, :, :] * v[..., :, None, None])


def _active_pulley_points(rotation: np.ndarray, pulley: np.ndarray, fraction: float):
    """P (..., m, 3) of :func:`active_pulley_paths`, with m = (1 − k) P0 + k R P0, |m| and ρ0 = |P0|."""
    mid = (1.0 - fraction) * pulley + fraction * (pulley @ np.swapaxes(rotation, -1, -2))
    mid_norm = np.sqrt(np.sum(mid * mid, axis=-1))
    rho0 = np.sqrt(np.sum(pulley * pulley, axis=-1))
    return rho0[:, None] * mid / mid_norm[..., None], mid, mid_norm, rho0


def active_pulley_points(rotation: np.ndarray, pulley_m: np.ndarray, fraction: float) -> np.ndarray:
    """Where the active pulleys are (head frame, (..., m, 3)) at ``rotation`` (see :func:`active_pulley_paths`)."""
    return _active_pulley_points(np.asarray(rotation, dtype=float), np.asarray(pulley_m, dtype=float),
                                 float(fraction))[0]


def active_pulley_paths(rotation: np.ndarray, pulley_m: np.ndarray, origin_m: np.ndarray, insertion_m: np.ndarray,
                        radius: float, fraction: float, path: str = "wrapped", hessians: bool = False):
    """Cables through pulleys that move with the eye: lengths (..., m), gradients ∂l/∂η (..., m, 3) and,
    with ``hessians``, ∂²l/∂η² (..., m, 3, 3); ``R = R̄ exp(η^)`` as in the module docstring.

    The cable runs from its head point ``C`` (``origin_m``, head frame) straight to the pulley ``P``
    and from there over the globe (straight or wrapped model) to its insertion ``p``
    (``insertion_m``, eye frame). The pulley is ``P0`` (``pulley_m``, head frame) at primary position;
    at orientation R it lies at the fraction ``k`` of the chord from ``P0`` to the point the eye would
    carry it to, ``R P0``, pushed radially back onto its sphere |P| = |P0|:

        ``m(R) = (1 − k) P0 + k R P0``,  ``P(R) = |P0| m / |m|``.

    For k = ½ this is exactly the midpoint of the great-circle arc from P0 to R P0 (a pulley that
    travels half the eye's rotation along its geodesic); k = 0 is a head-fixed pulley, k = 1 one fixed
    to the globe. The length is ``l = |C − P| + f(c)`` with ``c = Rᵀ P`` the pulley in the eye frame
    and f the straight or wrapped length from c to p, so ``l`` is a function of R alone: the pulley is
    driven kinematically by the eye (through an ideal, massless linkage), and by virtual work the
    cable's torque on the eye is ``−t ∂l/∂η``, pulley reaction included. The system stays conservative
    with the potential ``½ k stretch²``. Derivatives by the chain rule through ``m``, the radial
    projection and ``c = exp(−η^) R̄ᵀ P``, exact to second order.
    """
    _check_path(path)
    rotation = np.asarray(rotation, dtype=float)
    pulley = np.asarray(pulley_m, dtype=float)
    eye = np.eye(3)
    k = float(fraction)
    point, mid, mid_norm, rho0 = _active_pulley_points(rotation, pulley, k)
    mid_hat = mid / mid_norm[..., None]
    c = point @ rotation                                                       # Rᵀ P (eye frame)
    segment = origin_m - point
    segment_length = np.sqrt(np.sum(segment * segment, axis=-1))
    segment_hat = segment / segment_length[..., None]
    wrap_length, grad_f = _length_and_gradient_in_c(c, insertion_m, radius, path)
    length = segment_length + wrap_length
    # g = (∂P/∂η)ᵀ (R̄ ∇f − ŝ) + [c]×ᵀ ∇f with ∂P/∂η = ∇N ∂m/∂η, ∂m/∂η = −k R̄ [P0]× (below), so
    # (∂P/∂η)ᵀ v = k P0 × (R̄ᵀ ∇N v) and [c]×ᵀ ∇f = ∇f × c: three-vectors only.
    pull = grad_f @ np.swapaxes(rotation, -1, -2) - segment_hat               # R̄ ∇f − ŝ (head frame)
    projected = (rho0 / mid_norm)[..., None] * (pull - np.sum(pull * mid_hat, axis=-1)[..., None] * mid_hat)
    gradient = k * cross(pulley, projected @ rotation) + cross(grad_f, c)
    if not hessians:
        return length, gradient
    # ∂m/∂η = −k R̄ [P0]×; the radial projection N(m) = ρ0 m / |m| has ∇N = ρ0 (I − m̂ m̂ᵀ) / |m|.
    rotation_m = rotation[..., None, :, :]
    d_mid = -k * (rotation_m @ hat(pulley))
    d_projection = (rho0 / mid_norm)[..., None, None] * (eye - mid_hat[..., :, None] * mid_hat[..., None, :])
    d_point = d_projection @ d_mid                                             # ∂P/∂η (..., m, 3, 3)
    d_pulley_eye = np.swapaxes(rotation_m, -1, -2) @ d_point                   # R̄ᵀ ∂P/∂η
    d_c = d_pulley_eye + hat(c)                                                # ∂c/∂η
    grad_f, hess_f = _length_derivatives_in_c(c, insertion_m, radius, path)
    # Second-order terms: T[i, j, k] with x(η) = x̄ + J η + ½ T[:, j, k] η_j η_k.
    t_mid = k * np.einsum("...ia,...mabc->...mibc", rotation, _rotation_second_order(pulley))
    m3 = mid_norm[..., None, None, None] ** 3
    hess_projection = rho0[..., None, None, None] * (
        -(eye[:, :, None] * mid[..., None, None, :] + eye[:, None, :] * mid[..., None, :, None]
          + eye[None, :, :] * mid[..., :, None, None]) / m3
        + 3.0 * mid[..., :, None, None] * mid[..., None, :, None] * mid[..., None, None, :]
        / (mid_norm[..., None, None, None] ** 5))
    t_point = (np.einsum("...iab,...aj,...bk->...ijk", hess_projection, d_mid, d_mid)
               + np.einsum("...ia,...ajk->...ijk", d_projection, t_mid))
    t_pulley_eye = np.einsum("...ai,...majk->...mijk", rotation, t_point)
    # c = exp(−η^) S with S = R̄ᵀ P(η): the cross term −η × (∂S/∂η η) and ½ η × (η × S̄).
    cross_term = np.einsum("ipa,...mak->...mipk", _LEVI_CIVITA, d_pulley_eye)
    t_c = t_pulley_eye - cross_term - np.swapaxes(cross_term, -1, -2) + _rotation_second_order(c)
    hessian = (np.swapaxes(d_c, -1, -2) @ hess_f @ d_c + np.einsum("...i,...ijk->...jk", grad_f, t_c)
               + np.swapaxes(d_point, -1, -2)
               @ ((eye - segment_hat[..., :, None] * segment_hat[..., None, :]) / segment_length[..., None, None])
               @ d_point
               - np.einsum("...i,...ijk->...jk", segment_hat, t_point))
    return length, gradient, hessian
