"""Small SO(3) helpers, vectorised over leading axes: hat, exp, the right Jacobian and its inverse, RKMK4.

Conventions (paper 001 eqs 10, 14, 17): a perturbed orientation is ``R = R̄ · exp(η^)`` with η in
the eye (body) frame; ``Ṙ = R · ω^`` with ω the body angular velocity (paper 001 eq. 3).

The coefficients of Rodrigues' formula and of ``J_r⁻¹`` live here once each
(:func:`rodrigues_coefficients`, :func:`right_jacobian_inverse_coefficient`), for arrays and, on
the single-eye fast path of :class:`eye_plant_sim.dynamics.SingleEyeStepper`, for Python floats.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

#: Below this rotation angle (rad) Rodrigues' coefficients are taken from their series.
_SMALL = 1e-6
#: Below this rotation angle (rad) the coefficient of ``J_r⁻¹`` is taken from its series.
_SMALL_JR = 1e-4


def hat(v: np.ndarray) -> np.ndarray:
    """Skew matrix ``v^`` with ``v^ · w = v × w``, shape ``(..., 3, 3)``."""
    v = np.asarray(v, dtype=float)
    skew = np.zeros(v.shape[:-1] + (3, 3))
    skew[..., 0, 1], skew[..., 0, 2] = -v[..., 2], v[..., 1]
    skew[..., 1, 0], skew[..., 1, 2] = v[..., 2], -v[..., 0]
    skew[..., 2, 0], skew[..., 2, 1] = -v[..., 1], v[..., 0]
    return skew


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a × b`` on the last axis (broadcasting); much cheaper than ``np.cross`` for small arrays."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def rodrigues_coefficients(angle2):
    """``a = sin θ / θ`` and ``b = (1 − cos θ) / θ²`` of Rodrigues' formula, from ``angle2 = θ²``.

    ``angle2`` is an array (any shape), or a Python float for the single-eye fast path (``math`` on
    a float costs a fraction of a numpy call on a scalar). Below θ = 1e-6 rad the series
    ``a = 1 − θ²/6``, ``b = ½ − θ²/24``.
    """
    if type(angle2) is float:
        if angle2 < _SMALL * _SMALL:
            return 1.0 - angle2 / 6.0, 0.5 - angle2 / 24.0
        angle = math.sqrt(angle2)
        return math.sin(angle) / angle, (1.0 - math.cos(angle)) / angle2
    angle = np.sqrt(angle2)
    small = angle < _SMALL
    safe = np.where(small, 1.0, angle)
    return (np.where(small, 1.0 - angle2 / 6.0, np.sin(safe) / safe),
            np.where(small, 0.5 - angle2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe)))


def right_jacobian_inverse_coefficient(angle2):
    """``c = 1/θ² − (1 + cos θ) / (2 θ sin θ)`` of ``J_r(φ)⁻¹ = I + ½ φ^ + c φ^²``, from ``θ² = angle2``.

    An array or a Python float, as :func:`rodrigues_coefficients`; below θ = 1e-4 rad the series
    ``c = 1/12 + θ²/720`` (the closed form loses digits to cancellation there).
    """
    if type(angle2) is float:
        if angle2 < _SMALL_JR * _SMALL_JR:
            return 1.0 / 12.0 + angle2 / 720.0
        angle = math.sqrt(angle2)
        return 1.0 / angle2 - (1.0 + math.cos(angle)) / (2.0 * angle * math.sin(angle))
    angle = np.sqrt(angle2)
    small = angle < _SMALL_JR
    safe = np.where(small, 1.0, angle)
    return np.where(small, 1.0 / 12.0 + angle2 / 720.0,
                    1.0 / (safe * safe) - (1.0 + np.cos(safe)) / (2.0 * safe * np.sin(safe)))


def exp(phi: np.ndarray) -> np.ndarray:
    """Rodrigues' formula: the rotation matrix of rotation vector ``phi`` (..., 3) → (..., 3, 3).

    ``R = I + a φ^ + b (φ φᵀ − |φ|² I)`` with ``a = sin θ / θ``, ``b = (1 − cos θ) / θ²``.
    """
    phi = np.asarray(phi, dtype=float)
    angle2 = np.einsum("...i,...i->...", phi, phi)
    a, b = rodrigues_coefficients(angle2)
    out = b[..., None, None] * (phi[..., :, None] * phi[..., None, :])
    diagonal = 1.0 - b * angle2
    x, y, z = a * phi[..., 0], a * phi[..., 1], a * phi[..., 2]
    out[..., 0, 0] += diagonal
    out[..., 1, 1] += diagonal
    out[..., 2, 2] += diagonal
    out[..., 0, 1] -= z
    out[..., 1, 0] += z
    out[..., 0, 2] += y
    out[..., 2, 0] -= y
    out[..., 1, 2] -= x
    out[..., 2, 1] += x
    return out


def right_jacobian_inverse_apply(phi: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``J_r(φ)^{-1} v``: the rate of φ for body velocity v when ``R = R0 · exp(φ^)``.

    ``J_r^{-1}(φ) = I + ½ φ^ + (1/θ² − (1 + cos θ) / (2 θ sin θ)) φ^²`` with θ = |φ|.
    """
    coefficient = right_jacobian_inverse_coefficient(np.einsum("...i,...i->...", phi, phi))
    phi_cross_v = cross(phi, v)
    return v + 0.5 * phi_cross_v + coefficient[..., None] * cross(phi, phi_cross_v)


def log(rotation: np.ndarray) -> np.ndarray:
    """Rotation vector of rotation matrices (..., 3, 3) (angles below π)."""
    from scipy.spatial.transform import Rotation

    rotation = np.asarray(rotation, dtype=float)
    return Rotation.from_matrix(rotation.reshape(-1, 3, 3)).as_rotvec().reshape(rotation.shape[:-2] + (3,))


def quaternion_xyzw(rotation: np.ndarray) -> np.ndarray:
    """The unit quaternion ``(x, y, z, w)``, ``w >= 0``, of one rotation matrix (Shepperd's method).

    From the largest of ``trace`` and the diagonal entries, so no square root is taken of a small
    number: e.g. ``w = ½ √(1 + trace)``, ``x = (R21 − R12) / 4w``. About 20 times cheaper for one matrix
    than ``scipy.spatial.transform.Rotation.from_matrix``, which a tick of the plant's node pays once.
    """
    m = np.asarray(rotation, dtype=float)
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = m.tolist()
    trace = m00 + m11 + m22
    if trace >= max(m00, m11, m22):
        w = 0.5 * (1.0 + trace) ** 0.5
        x, y, z = (m21 - m12) / (4.0 * w), (m02 - m20) / (4.0 * w), (m10 - m01) / (4.0 * w)
    elif m00 >= m11 and m00 >= m22:
        x = 0.5 * (1.0 + m00 - m11 - m22) ** 0.5
        w, y, z = (m21 - m12) / (4.0 * x), (m01 + m10) / (4.0 * x), (m02 + m20) / (4.0 * x)
    elif m11 >= m22:
        y = 0.5 * (1.0 - m00 + m11 - m22) ** 0.5
        w, x, z = (m02 - m20) / (4.0 * y), (m01 + m10) / (4.0 * y), (m12 + m21) / (4.0 * y)
    else:
        z = 0.5 * (1.0 - m00 - m11 + m22) ** 0.5
        w, x, y = (m10 - m01) / (4.0 * z), (m02 + m20) / (4.0 * z), (m12 + m21) / (4.0 * z)
    q = np.array([x, y, z, w])
    q /= np.linalg.norm(q)
    return -q if w < 0.0 else q


def orthonormality_error(rotation: np.ndarray) -> np.ndarray:
    """``max |Rᵀ R − I|`` per matrix."""
    rotation = np.asarray(rotation, dtype=float)
    gram = np.swapaxes(rotation, -1, -2) @ rotation
    return np.abs(gram - np.eye(3)).max(axis=(-1, -2))


def right_jacobian_inverse(phi: np.ndarray) -> np.ndarray:
    """The matrix ``J_r(φ)^{-1}`` (..., 3, 3); ``log(R exp(η^)) ≈ φ + J_r(φ)^{-1} η`` for ``R = exp(φ^)``."""
    phi = np.asarray(phi, dtype=float)
    coefficient = right_jacobian_inverse_coefficient(np.einsum("...i,...i->...", phi, phi))
    k = hat(phi)
    return np.eye(3) + 0.5 * k + coefficient[..., None, None] * (k @ k)


def right_jacobian(phi: np.ndarray) -> np.ndarray:
    """``J_r(φ)`` (3, 3) of one rotation vector: ``exp(φ + δ) ≈ exp(φ) exp((J_r δ)^)``.

    ``J_r = I − (1 − cos θ)/θ² φ^ + (θ − sin θ)/θ³ φ^²``, the inverse of :func:`right_jacobian_inverse`.
    """
    phi = np.asarray(phi, dtype=float)
    angle = float(np.linalg.norm(phi))
    skew = hat(phi)
    if angle < _SMALL_JR:
        return np.eye(3) - 0.5 * skew + skew @ skew / 6.0
    return (np.eye(3) - (1.0 - np.cos(angle)) / angle ** 2 * skew
            + (angle - np.sin(angle)) / angle ** 3 * skew @ skew)


#: ``rates(R, x) -> (ω, ẋ, extra)`` of :func:`rkmk4_step`.
Rates = Callable[[np.ndarray, "np.ndarray | None"], tuple]


def rkmk4_step(rotation: np.ndarray, state: np.ndarray | None, rates: Rates, dt_s: float):
    """One Runge–Kutta–Munthe-Kaas step of order 4 on SO(3), with an optional vector state beside R.

    ``rates(R, x)`` gives the body angular velocity ``ω`` (..., 3) at ``(R, x)``, the state's rate
    ``ẋ`` (None when ``state`` is None, e.g. a kinematic ω(R)) and anything else the caller wants
    from the first stage. The stages move on the group, ``R exp(θ^)`` with ``θ̇ = J_r(θ)⁻¹ ω``
    (classical RK4 on θ, with the state stepped alongside), so R only ever changes by products with
    exact Rodrigues rotations and stays orthonormal to round-off. Returns ``(R, x, extra)`` after
    the step, ``extra`` that of the first stage. Used by the six-cable eye (:func:`eye_plant_sim.
    dynamics.step`, state ω) and by Nori's kinematic eye (:mod:`eye_plant_sim.nori`, no state).
    """
    half = 0.5 * dt_s
    omega1, rate1, extra = rates(rotation, state)
    theta2 = half * omega1
    omega2, rate2, _ = rates(rotation @ exp(theta2), _stepped(state, half, rate1))
    k2 = right_jacobian_inverse_apply(theta2, omega2)
    theta3 = half * k2
    omega3, rate3, _ = rates(rotation @ exp(theta3), _stepped(state, half, rate2))
    k3 = right_jacobian_inverse_apply(theta3, omega3)
    theta4 = dt_s * k3
    omega4, rate4, _ = rates(rotation @ exp(theta4), _stepped(state, dt_s, rate3))
    k4 = right_jacobian_inverse_apply(theta4, omega4)
    new_rotation = rotation @ exp((dt_s / 6.0) * (omega1 + 2.0 * k2 + 2.0 * k3 + k4))
    if state is None:
        return new_rotation, None, extra
    return new_rotation, state + (dt_s / 6.0) * (rate1 + 2.0 * rate2 + 2.0 * rate3 + rate4), extra


def _stepped(state: np.ndarray | None, dt_s: float, rate: np.ndarray | None) -> np.ndarray | None:
    return None if state is None else state + dt_s * rate


def exp_floats(x: float, y: float, z: float) -> list[list[float]]:
    """Rodrigues' formula on plain floats (one rotation's fast path of :func:`exp`, no numpy overhead)."""
    a, b = rodrigues_coefficients(x * x + y * y + z * z)
    return [[1.0 - b * (y * y + z * z), -a * z + b * x * y, a * y + b * x * z],
            [a * z + b * x * y, 1.0 - b * (x * x + z * z), -a * x + b * y * z],
            [-a * y + b * x * z, a * x + b * y * z, 1.0 - b * (x * x + y * y)]]


def right_jacobian_inverse_apply_floats(px, py, pz, vx, vy, vz):
    """``J_r(φ)^{-1} v`` on plain floats (one vector's fast path of :func:`right_jacobian_inverse_apply`,
    no numpy overhead)."""
    coefficient = right_jacobian_inverse_coefficient(px * px + py * py + pz * pz)
    cx, cy, cz = py * vz - pz * vy, pz * vx - px * vz, px * vy - py * vx
    return (vx + 0.5 * cx + coefficient * (py * cz - pz * cy),
            vy + 0.5 * cy + coefficient * (pz * cx - px * cz),
            vz + 0.5 * cz + coefficient * (px * cy - py * cx))


#: Above this angle, rad, :func:`log_floats` hands over to :func:`log`: near π the axis is ill-conditioned in
#: the antisymmetric part alone.
LOG_FLOATS_MAX_ANGLE_RAD = 3.0


def log_floats(rotation) -> tuple[float, float, float]:
    """Rotation vector of one rotation matrix (3×3, orthonormal; nested lists or an array), on plain floats:
    the fast path of :func:`log` for one matrix.

    ``θ = atan2(|w|, (tr R − 1) / 2)`` with ``w = vee(R − Rᵀ) / 2 = sin θ · axis``, so the vector is ``w θ / sin θ``;
    angles above :data:`LOG_FLOATS_MAX_ANGLE_RAD` go to :func:`log`. ``log`` goes through scipy's
    ``Rotation.from_matrix``, whose orthogonalisation of the input dominates its cost for one matrix.
    """
    rows = rotation.tolist() if isinstance(rotation, np.ndarray) else rotation
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rows
    wx, wy, wz = 0.5 * (r21 - r12), 0.5 * (r02 - r20), 0.5 * (r10 - r01)
    sine = math.sqrt(wx * wx + wy * wy + wz * wz)
    angle = math.atan2(sine, 0.5 * (r00 + r11 + r22 - 1.0))
    if angle > LOG_FLOATS_MAX_ANGLE_RAD:
        return tuple(log(np.asarray(rows, dtype=float)).tolist())
    scale = angle / sine if sine > 1e-8 else 1.0 + sine * sine / 6.0
    return wx * scale, wy * scale, wz * scale
