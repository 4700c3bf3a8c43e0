"""Saccade targets: a gaze direction or a full orientation, and the rule that sets the target torsion.

Conventions are those of :mod:`eye_description.frames` (head frame x forward, y left,
z up; ``R`` maps eye vectors to the head frame; angles in rad). No rclpy here.

Torsion rules for a gaze-direction target (:class:`TorsionRule`)
-----------------------------------------------------------------
- ``listing`` (default): Listing's law from a configurable primary direction ``p``:
  the target is the single rotation from primary position about an axis
  perpendicular to ``p`` (:func:`eye_description.frames.listing_rotation` applied
  after the primary orientation). A primary direction other than straight ahead
  tilts Listing's plane.
- ``listing`` with a **velocity-plane gain** ``g`` (research option): the target is
  reached from the start orientation ``R₀`` (gaze ``d₀``) by a single rotation whose
  axis is perpendicular to ``h = slerp(p, d₀; g)``, the primary direction turned by
  ``g`` times the start's eccentricity toward ``d₀``. ``g = ½`` is the half-angle
  rule; when ``R₀`` obeys Listing's law it gives exactly Listing's law at the target
  (a theorem of rotation kinematics, checked in the tests), so other gains tilt the
  plane of the saccade axes away from Listing's geometry by a controlled amount.
  The rotation is unique: its axis must be perpendicular to ``h`` and to ``d_t − d₀``
  (a rotation keeps the component along its axis), so ``a ∝ h × (d_t − d₀)``.
- ``free``: the planner picks the final torsion itself (see the planner); this
  module only provides the family of orientations that point at the target,
  ``listing(d_t) · Rx(τ)``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy.spatial.transform import Rotation

from eye_description.frames import as_gaze_angles, gaze_direction, listing_rotation

TorsionMode = Literal["listing", "free"]
TORSION_MODES: tuple[str, ...] = ("listing", "free")

_X = np.array([1.0, 0.0, 0.0])

#: Largest gaze eccentricity from the primary direction accepted as a target, rad (the eye cannot look backward).
MAX_TARGET_ECCENTRICITY_RAD = np.deg2rad(89.0)


class TargetError(ValueError):
    """A target that is not a valid orientation or gaze direction (the message says why)."""


@dataclass(frozen=True)
class TorsionRule:
    """How a gaze direction becomes a target orientation (module doc)."""

    mode: TorsionMode = "listing"
    primary_direction: np.ndarray = field(default_factory=lambda: _X.copy())
    velocity_plane_gain: float | None = None

    def __post_init__(self):
        if self.mode not in TORSION_MODES:
            raise ValueError(f"torsion mode must be one of {TORSION_MODES}, got {self.mode!r}")
        primary = np.asarray(self.primary_direction, dtype=float)
        norm = np.linalg.norm(primary)
        if primary.shape != (3,) or not np.isfinite(norm) or norm < 1e-9:
            raise ValueError(f"primary_direction must be a finite non-zero 3-vector, got {self.primary_direction!r}")
        if primary @ _X / norm < np.cos(np.deg2rad(45.0)):
            raise ValueError("primary_direction must lie within 45 deg of straight ahead")
        object.__setattr__(self, "primary_direction", primary / norm)
        gain = self.velocity_plane_gain
        if gain is not None and not (np.isfinite(gain) and 0.0 <= gain <= 1.0):
            raise ValueError(f"velocity_plane_gain must be in [0, 1], got {gain!r}")

    @property
    def primary_orientation(self) -> Rotation:
        """The eye's orientation at primary position (Listing's rotation from straight ahead to ``p``)."""
        return listing_rotation(self.primary_direction)

    def listing_orientation(self, direction_head) -> Rotation:
        """Listing's law from this primary position: ``L_p(d) · R_p``, rotation axis perpendicular to ``p``."""
        return listing_rotation(direction_head, self.primary_direction) * self.primary_orientation

    def target(self, direction_head, start: Rotation | None = None) -> Rotation:
        """The target orientation for a gaze direction (``listing`` mode; raises for ``free``)."""
        if self.mode == "free":
            raise ValueError("in free mode the planner chooses the torsion; use torsion_family()")
        direction = checked_direction(direction_head, self.primary_direction)
        if self.velocity_plane_gain is None or start is None:
            return self.listing_orientation(direction)
        start_direction = gaze_direction(start)
        plane_normal = _slerp_direction(self.primary_direction, start_direction, self.velocity_plane_gain)
        return rotation_about_axis_perpendicular_to(plane_normal, start_direction, direction) * start

    def torsion_family(self, direction_head, torsion_rad) -> Rotation:
        """Orientations pointing at ``direction_head`` with torsion ``τ`` about the line of sight from Listing's."""
        direction = checked_direction(direction_head, self.primary_direction)
        torsion = np.atleast_1d(np.asarray(torsion_rad, dtype=float))
        base = self.listing_orientation(direction)
        return Rotation.concatenate([base * Rotation.from_rotvec(t * _X) for t in torsion])


def checked_direction(direction_head, primary_direction=_X) -> np.ndarray:
    """A unit gaze direction, or :class:`TargetError` if not finite, zero, or too far from primary."""
    direction = np.asarray(direction_head, dtype=float)
    if direction.shape != (3,) or not np.all(np.isfinite(direction)):
        raise TargetError(f"gaze direction must be a finite 3-vector, got {direction_head!r}")
    norm = np.linalg.norm(direction)
    if norm < 1e-9:
        raise TargetError("gaze direction has zero length")
    direction = direction / norm
    if np.arccos(np.clip(direction @ primary_direction, -1.0, 1.0)) > MAX_TARGET_ECCENTRICITY_RAD:
        raise TargetError(f"gaze direction {direction.round(4).tolist()} points more than "
                          f"{np.rad2deg(MAX_TARGET_ECCENTRICITY_RAD):.0f} deg from primary (behind the eye)")
    return direction


def check_quaternion(quaternion_xyzw) -> None:
    """:class:`TargetError` unless ``(x, y, z, w)`` are 4 finite numbers of unit norm (within 1e-3)."""
    values = list(quaternion_xyzw)
    if len(values) != 4 or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values):
        raise TargetError(f"quaternion must be 4 finite numbers (x, y, z, w), got {quaternion_xyzw!r}")
    norm = math.sqrt(sum(v * v for v in values))
    if abs(norm - 1.0) > 1e-3:
        raise TargetError(f"quaternion must have unit norm (within 1e-3), has {norm:.6f}")


def checked_quaternion(quaternion_xyzw) -> Rotation:
    """A target orientation from a quaternion ``(x, y, z, w)``; :class:`TargetError` if not finite or not unit."""
    q = np.asarray(quaternion_xyzw, dtype=float)
    if q.shape != (4,):
        raise TargetError(f"quaternion must be 4 finite numbers (x, y, z, w), got {quaternion_xyzw!r}")
    check_quaternion(q.tolist())
    return Rotation.from_quat(q)


def direction_from_angles(horizontal_rad: float, vertical_rad: float) -> np.ndarray:
    """Gaze direction (head frame) for Fick horizontal (+ left) and vertical (+ up) angles."""
    h, v = float(horizontal_rad), float(vertical_rad)
    return np.array([np.cos(v) * np.cos(h), np.cos(v) * np.sin(h), np.sin(v)])


def _slerp_direction(a: np.ndarray, b: np.ndarray, fraction: float) -> np.ndarray:
    """The unit vector a fraction of the way from ``a`` to ``b`` along their great circle."""
    return Rotation.from_rotvec(listing_rotation(b, a).as_rotvec() * fraction).apply(a)


def rotation_about_axis_perpendicular_to(normal: np.ndarray, start: np.ndarray, end: np.ndarray) -> Rotation:
    """The rotation with axis perpendicular to ``normal`` that turns unit ``start`` onto unit ``end``."""
    chord = end - start
    chord_length = np.linalg.norm(chord)
    if chord_length < 1e-9:                       # below a nanoradian: no rotation
        return Rotation.identity()
    axis = np.cross(normal, chord / chord_length)
    norm = np.linalg.norm(axis)
    if norm < 1e-9:
        raise TargetError("the saccade's chord is parallel to the velocity-plane normal: no such rotation")
    axis /= norm
    from_start = start - (axis @ start) * axis
    to_end = end - (axis @ end) * axis
    angle = np.arctan2(axis @ np.cross(from_start, to_end), from_start @ to_end)
    return Rotation.from_rotvec(angle * axis)


def _turned_gaze(rng: np.random.Generator, rotation: Rotation, direction: np.ndarray, min_amp_deg: float,
                 max_amp_deg: float) -> tuple[np.ndarray, float]:
    """``direction`` turned by an amplitude uniform in [min, max] deg toward a heading uniform in [0, 2π).

    The heading is measured in the plane perpendicular to the line of sight of ``rotation`` (0 = up);
    returns the new direction and the amplitude, rad.
    """
    amplitude = math.radians(rng.uniform(min_amp_deg, max_amp_deg))
    heading = rng.uniform(0.0, 2.0 * math.pi)
    axis = rotation.apply([0.0, -math.sin(heading), math.cos(heading)])
    return Rotation.from_rotvec(amplitude * axis).apply(direction), amplitude


def _fick_eccentricity(orientation: Rotation) -> float:
    """The larger of the horizontal and vertical Fick angles' magnitudes, rad (:func:`as_gaze_angles`)."""
    horizontal, vertical, _ = as_gaze_angles(orientation)
    return max(abs(float(horizontal)), abs(float(vertical)))


def random_saccades(feasible: Callable[[Rotation], bool], count: int, min_amp_deg: float, max_amp_deg: float,
                    seed: int, eccentricity_deg: float = 30.0,
                    max_tries: int = 200) -> list[tuple[Rotation, np.ndarray]]:
    """Seeded random (start orientation, target direction) pairs of Listing's-law saccades (``eye-plan batch``).

    Each start has Fick angles uniform within ±``eccentricity_deg``; its saccade turns the gaze by an
    amplitude uniform in [min, max] deg toward a uniform random heading, and is kept when the target
    lies within ±(``eccentricity_deg`` + amplitude) and ``feasible`` holds at both ends (their
    no-slack equilibria exist).
    """
    rng = np.random.default_rng(seed)
    listing = TorsionRule()
    pairs = []
    while len(pairs) < count:
        for _ in range(max_tries):
            start = listing.target(direction_from_angles(*np.deg2rad(rng.uniform(-eccentricity_deg, eccentricity_deg,
                                                                                 2))))
            direction, amplitude = _turned_gaze(rng, start, gaze_direction(start), min_amp_deg, max_amp_deg)
            target = listing.target(direction)
            if _fick_eccentricity(target) > math.radians(eccentricity_deg) + amplitude:
                continue
            if feasible(start) and feasible(target):
                pairs.append((start, direction))
                break
        else:
            raise RuntimeError("could not draw a feasible saccade; the workspace is smaller than the sampling box")
    return pairs


def saccade_walk(feasible: Callable[[Rotation], bool], count: int, min_amp_deg: float, max_amp_deg: float,
                 seed: int, eccentricity_deg: float = 30.0, max_tries: int = 500) -> list[Rotation]:
    """A seeded random walk of Listing's-law targets from primary position (``make demo``'s programme).

    Each step turns the gaze by an amplitude drawn uniformly in [min, max] deg toward a uniform
    random heading; a step is kept when the target's Fick angles lie within ±``eccentricity_deg``
    and ``feasible(target)`` (its no-slack equilibrium exists). Each target is the next saccade's start.
    """
    rng = np.random.default_rng(seed)
    listing = TorsionRule()
    direction = gaze_direction(listing.primary_orientation)
    targets = []
    while len(targets) < count:
        for _ in range(max_tries):
            candidate, _ = _turned_gaze(rng, listing.target(direction), direction, min_amp_deg, max_amp_deg)
            target = listing.target(candidate)
            if _fick_eccentricity(target) > math.radians(eccentricity_deg):
                continue
            if feasible(target):
                targets.append(target)
                direction = candidate
                break
        else:
            raise RuntimeError(f"no feasible saccade of {min_amp_deg}-{max_amp_deg} deg found from gaze {direction}")
    return targets
