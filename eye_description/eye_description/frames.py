"""Frames and orientation conventions shared by every package (REP-103).

Frames
------
- ``head`` (:data:`HEAD_FRAME`): fixed to the robot's head, origin at the eye's
  centre of rotation; x forward (straight-ahead gaze), y left, z up.
- ``eye`` (:data:`EYE_FRAME`): fixed to the eyeball, same origin; at primary
  position it coincides with ``head``, and its x axis is the line of sight.
- ``eye_camera_optical`` (:data:`CAMERA_OPTICAL_FRAME`): the camera inside the
  eyeball, REP-103 optical convention: z along the line of sight, x right,
  y down in the image.

An eye orientation is the rotation ``R`` that maps eye-frame vectors into the
head frame (``v_head = R @ v_eye``); messages carry it as the quaternion of
the eye frame in the head frame (``QuaternionStamped`` with frame_id ``head``).

Angles, in rad
--------------
- horizontal: positive to the left (about +z, REP-103 yaw). For the right eye,
  leftward is nasal, so positive horizontal is **adduction**.
- vertical: positive **up** (elevation). Note that this is a rotation about
  -y in REP-103.
- torsion: positive about the line of sight +x (REP-103 roll): the top of the
  eye moves toward -y (to the right). For the right eye that is **extorsion**;
  intorsion is negative.

Conventions for composing the three angles (see :func:`from_gaze_angles`):
Fick (horizontal about the head's z, then vertical about the eye's new y,
then torsion), Helmholtz (vertical first, then horizontal), and the
rotation vector (Listing's coordinates: ``R = exp([r]x)`` with ``r`` in rad).
Listing's law (zero torsion) means a rotation vector with zero x component
when the primary position is straight ahead.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from scipy.spatial.transform import Rotation

HEAD_FRAME = "head"
EYE_FRAME = "eye"
CAMERA_OPTICAL_FRAME = "eye_camera_optical"

#: The six extraocular muscles, one cable and one motor each, in this order everywhere.
MUSCLES: tuple[str, ...] = ("MR", "LR", "SR", "IR", "SO", "IO")

#: Rotation from the camera optical frame to the eye frame (columns: optical x, y, z in eye axes).
R_EYE_FROM_CAMERA_OPTICAL = np.array([[0.0, 0.0, 1.0],
                                      [-1.0, 0.0, 0.0],
                                      [0.0, -1.0, 0.0]])

AngleConvention = Literal["fick", "helmholtz"]

_LINE_OF_SIGHT = np.array([1.0, 0.0, 0.0])


def from_gaze_angles(horizontal, vertical, torsion=0.0, convention: AngleConvention = "fick") -> Rotation:
    """Eye orientation from gaze angles in rad (vectorised over equal-shaped arrays).

    Fick: ``R = Rz(h) · Ry(-v) · Rx(t)``; Helmholtz: ``R = Ry(-v) · Rz(h) · Rx(t)``.
    """
    h, v, t = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (horizontal, vertical, torsion)))
    order = {"fick": "ZYX", "helmholtz": "YZX"}[convention]
    angles = np.stack([h, -v, t], axis=-1) if convention == "fick" else np.stack([-v, h, t], axis=-1)
    return Rotation.from_euler(order, angles)


def as_gaze_angles(rotation: Rotation, convention: AngleConvention = "fick") -> np.ndarray:
    """The inverse of :func:`from_gaze_angles`: ``[..., (horizontal, vertical, torsion)]`` in rad."""
    return gaze_angles_from_matrix(rotation.as_matrix(), convention)


def gaze_angles_from_matrix(matrix, convention: AngleConvention = "fick") -> np.ndarray:
    """:func:`as_gaze_angles` of rotation matrices ``(..., 3, 3)``, read off their entries.

    Fick, ``R = Rz(h) Ry(-v) Rx(t)``: the line of sight (first column) is ``(cos h cos v,
    sin h cos v, sin v)``, so ``h = atan2(R10, R00)``, ``v = asin(R20)``, and ``t = atan2(R21, R22)``.
    Helmholtz, ``R = Ry(-v) Rz(h) Rx(t)``: ``h = asin(R10)``, ``v = atan2(R20, R00)``,
    ``t = atan2(-R12, R11)``. (Derived here; the tests hold them to scipy's Euler angles.)
    """
    m = np.asarray(matrix, dtype=float)
    if convention == "fick":
        angles = (np.arctan2(m[..., 1, 0], m[..., 0, 0]), np.arcsin(np.clip(m[..., 2, 0], -1.0, 1.0)),
                  np.arctan2(m[..., 2, 1], m[..., 2, 2]))
    elif convention == "helmholtz":
        angles = (np.arcsin(np.clip(m[..., 1, 0], -1.0, 1.0)), np.arctan2(m[..., 2, 0], m[..., 0, 0]),
                  np.arctan2(-m[..., 1, 2], m[..., 1, 1]))
    else:
        raise ValueError(f"convention must be 'fick' or 'helmholtz', got {convention!r}")
    return np.stack(angles, axis=-1)


def gaze_direction(rotation: Rotation) -> np.ndarray:
    """Unit line of sight in the head frame, ``R @ x``, shape ``(..., 3)``."""
    return rotation.apply(_LINE_OF_SIGHT)


def listing_rotation(direction_head, primary_direction=_LINE_OF_SIGHT) -> Rotation:
    """The rotation obeying Listing's law that turns ``primary_direction`` onto ``direction_head``.

    Listing's law: the eye reaches every gaze direction from primary position by a
    single rotation about an axis perpendicular to the primary direction, so its
    rotation vector lies in Listing's plane. The axis is ``p × d`` and the angle
    ``acos(p · d)`` (vectorised over ``(..., 3)`` directions).
    """
    d = np.asarray(direction_head, dtype=float)
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    p = np.asarray(primary_direction, dtype=float)
    p = p / np.linalg.norm(p)
    axis = np.cross(p, d)
    sin_angle = np.linalg.norm(axis, axis=-1, keepdims=True)
    angle = np.arctan2(sin_angle, np.sum(p * d, axis=-1, keepdims=True))
    with np.errstate(invalid="ignore", divide="ignore"):
        unit_axis = np.where(sin_angle > 1e-15, axis / sin_angle, 0.0)
    return Rotation.from_rotvec(unit_axis * angle)


def listing_from_gaze_angles(horizontal, vertical, convention: AngleConvention = "fick") -> Rotation:
    """Listing's-law orientation for the gaze direction that the (h, v) angles point to."""
    return listing_rotation(gaze_direction(from_gaze_angles(horizontal, vertical, 0.0, convention)))


def torsion_from_listing(rotation: Rotation, primary_direction=_LINE_OF_SIGHT) -> np.ndarray:
    """Signed torsion in rad of ``rotation`` relative to the Listing orientation with the same gaze.

    ``R = L · Rx(τ)``, with L the Listing rotation for R's gaze direction; τ > 0 is
    about the line of sight (extorsion for the right eye).
    """
    listing = listing_rotation(gaze_direction(rotation), primary_direction)
    residual = listing.inv() * rotation
    return residual.as_rotvec()[..., 0]
