"""Small SO(3) helpers, vectorised over leading axes: hat, exp, right-Jacobian inverse.

Conventions (paper 001 eqs 10, 14, 17): a perturbed orientation is ``R = R̄ · exp(η^)`` with η in
the eye (body) frame; ``Ṙ = R · ω^`` with ω the body angular velocity (paper 001 eq. 3).
"""

from __future__ import annotations

import numpy as np

_SMALL = 1e-6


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


def exp(phi: np.ndarray) -> np.ndarray:
    """Rodrigues' formula: the rotation matrix of rotation vector ``phi`` (..., 3) → (..., 3, 3).

    ``R = I + a φ^ + b (φ φᵀ − |φ|² I)`` with ``a = sin θ / θ``, ``b = (1 − cos θ) / θ²``.
    """
    phi = np.asarray(phi, dtype=float)
    angle2 = np.einsum("...i,...i->...", phi, phi)
    angle = np.sqrt(angle2)
    small = angle < _SMALL
    safe = np.where(small, 1.0, angle)
    a = np.where(small, 1.0 - angle2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - angle2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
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
    angle2 = np.einsum("...i,...i->...", phi, phi)
    angle = np.sqrt(angle2)
    small = angle < 1e-4
    safe = np.where(small, 1.0, angle)
    coefficient = np.where(small, 1.0 / 12.0 + angle2 / 720.0,
                           1.0 / (safe * safe) - (1.0 + np.cos(safe)) / (2.0 * safe * np.sin(safe)))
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
    angle2 = np.einsum("...i,...i->...", phi, phi)
    angle = np.sqrt(angle2)
    small = angle < 1e-4
    safe = np.where(small, 1.0, angle)
    coefficient = np.where(small, 1.0 / 12.0 + angle2 / 720.0,
                           1.0 / (safe * safe) - (1.0 + np.cos(safe)) / (2.0 * safe * np.sin(safe)))
    k = hat(phi)
    return np.eye(3) + 0.5 * k + coefficient[..., None, None] * (k @ k)
