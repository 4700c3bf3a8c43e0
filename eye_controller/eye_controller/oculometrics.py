"""Oculometrics: saccades, main sequence and Listing's plane from eye orientations.

Pure numpy/scipy (no rclpy). Shared by the controller's batch experiment and the
bringup analysis report, so that both compute the same figures the same way.

Inputs are eye orientations as :class:`scipy.spatial.transform.Rotation` (or
quaternion arrays ``(N, 4)`` in scalar-last ``(x, y, z, w)`` order, the order of
``geometry_msgs/Quaternion``), with sample times in s. Orientations follow
:mod:`eye_description.frames`: ``R`` maps eye vectors into the head frame
(x forward, y left, z up). All angles are in rad and velocities in rad/s;
the ``as_dict`` methods add the ``_deg`` / ``_dps`` / ``_ms`` keys that reports use.

Definitions (paper 001, the thesis, section "Main Sequence"; human figures in
``../shared/reference/oculomotor.md``, relative to the repository):

- **Angular speed** ``|ω(t_k)|``: the rotation angle between the neighbouring
  samples divided by their time span, ``|rotvec(R_{k+1} R_{k-1}^T)| / (t_{k+1} - t_{k-1})``
  (a central difference on SO(3); one-sided at the ends). It is frame-free: the
  same in head and eye coordinates, and includes torsional velocity.
- **Saccade detection** (two thresholds, the usual velocity criterion): a saccade is
  a maximal stretch in which the speed stays at or above ``boundary_threshold``
  (default 5 °/s) and that contains at least one sample at or above
  ``detection_threshold`` (default 30 °/s). Its **onset** and **offset** are the crossings of
  ``boundary_threshold``, linearly interpolated between samples. Candidates closer
  than ``min_interval`` are merged; those shorter than ``min_duration`` or smaller
  than ``min_amplitude`` are dropped.
- **Amplitude**: the rotation angle between the orientations at onset and offset
  (interpolated by slerp), so torsional components count.
- **Duration**: offset − onset. **Peak velocity**: the highest sampled speed inside.
- **Skewness**: acceleration time over duration, ``(t_peak − onset) / duration``
  (about 0.45 at ≤ 10° and 0.2 at ≥ 50° in humans, Collewijn et al. 1988; the thesis
  shows the lengthening deceleration phase in its Fig. 12).
- **Profile shape** (:func:`profile_shape`), for profiles whose peak is ill-defined: the
  **half-amplitude fraction**, the time from onset until half the amplitude is covered over
  the duration (0.5 for a symmetric profile, below 0.5 when the deceleration phase is the
  longer), and the **plateau fraction**, the share of the duration spent at or above 90 %
  of the peak speed (0.23 for a minimum-jerk profile, more where a speed cap flattens the
  top; the flatter the top, the less the peak's time says about the profile's shape).
- **Main sequence**: ``D = a·A + b`` by least squares with its R², and
  ``V = Vmax·(1 − exp(−A/C))`` by bounded non-linear least squares.
- **Sampling intervals** of the main-sequence fits and of Listing's plane: the bias-corrected
  and accelerated (BCa) bootstrap (Efron & Tibshirani 1993, ch. 14; ``scipy.stats.bootstrap``):
  the saccades (or orientations) resampled with replacement and the fits redone each time. (The
  plain percentile interval held a plane's true SD only 70 % of the time for 50 orientations.)
  Two runs of the same plant agree within sampling noise when their difference is within
  1.96·√(s₁² + s₂²), each ``s`` about a quarter of the run's 95 % interval (width / 3.92).
- **Listing's plane**: the rotation vectors ``r = θ·n`` of the orientations (relative
  to the head's straight-ahead reference) are fitted by the plane that minimises
  the squared orthogonal distances (total least squares, via SVD of the centred
  vectors). The **thickness** is the SD of the signed distances to it, in rad; for
  small eccentricities this distance is the torsion out of the plane.
  The **primary position** follows from the plane's normal ``n``: a Listing plane
  whose primary direction ``p`` is tilted by an angle α from straight ahead has, in
  rotation-vector coordinates taken from straight ahead, a normal tilted by α/2 in
  the same direction (the "half-angle" geometry; derived here from the quaternion
  product ``q_L · q_p`` with the axis of ``q_L`` perpendicular to ``p``: its vector
  part spans a plane through the origin whose normal is ``x`` turned by α/2 toward
  ``p``, and radial rescaling to rotation vectors keeps that plane). So ``p`` is
  ``x`` rotated about ``x × n`` by twice the angle between ``x`` and ``n``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats
from scipy.spatial.transform import Rotation, Slerp

_X = np.array([1.0, 0.0, 0.0])

#: Default speed for detecting a saccade, rad/s (30 °/s).
DEFAULT_DETECTION_THRESHOLD = np.deg2rad(30.0)
#: Default speed that bounds a saccade (onset and offset), rad/s (5 °/s).
DEFAULT_BOUNDARY_THRESHOLD = np.deg2rad(5.0)


def as_rotation(orientations) -> Rotation:
    """A :class:`Rotation` from a Rotation or an ``(N, 4)`` array of ``(x, y, z, w)`` quaternions."""
    if isinstance(orientations, Rotation):
        return orientations
    quaternions = np.asarray(orientations, dtype=float)
    if quaternions.ndim != 2 or quaternions.shape[1] != 4:
        raise ValueError(f"orientations must be a Rotation or an (N, 4) xyzw quaternion array, got shape {quaternions.shape}")
    if not np.all(np.isfinite(quaternions)):
        raise ValueError("orientations contain non-finite quaternions")
    return Rotation.from_quat(quaternions)


def _checked_times(times, count: int) -> np.ndarray:
    t = np.asarray(times, dtype=float)
    if t.shape != (count,):
        raise ValueError(f"times must have shape ({count},), got {t.shape}")
    if count >= 2 and not np.all(np.diff(t) > 0):
        raise ValueError("times must be strictly increasing")
    return t


def angular_speed(times, orientations) -> np.ndarray:
    """Angular speed ``|ω|`` in rad/s at every sample (central difference on SO(3), see module doc)."""
    rotation = as_rotation(orientations)
    t = _checked_times(times, len(rotation))
    if len(rotation) < 2:
        return np.zeros(len(rotation))
    before = np.r_[0, np.arange(len(rotation) - 1)]
    after = np.r_[np.arange(1, len(rotation)), len(rotation) - 1]
    angle = (rotation[after] * rotation[before].inv()).magnitude()
    return angle / (t[after] - t[before])


@dataclass(frozen=True)
class Saccade:
    """One detected saccade; times in s, angles in rad, velocities in rad/s."""

    onset_s: float
    offset_s: float
    amplitude_rad: float
    peak_velocity_rad_s: float
    peak_time_s: float
    start: Rotation
    end: Rotation

    @property
    def duration_s(self) -> float:
        return self.offset_s - self.onset_s

    @property
    def acceleration_s(self) -> float:
        """The acceleration phase, onset to peak speed."""
        return self.peak_time_s - self.onset_s

    @property
    def deceleration_s(self) -> float:
        """The deceleration phase, peak speed to offset."""
        return self.offset_s - self.peak_time_s

    @property
    def skewness(self) -> float:
        """Acceleration time over duration, ``(t_peak − onset) / duration``."""
        return self.acceleration_s / self.duration_s

    def as_dict(self) -> dict:
        return {
            "onset_s": self.onset_s,
            "offset_s": self.offset_s,
            "duration_ms": 1e3 * self.duration_s,
            "acceleration_ms": 1e3 * self.acceleration_s,
            "deceleration_ms": 1e3 * self.deceleration_s,
            "amplitude_deg": float(np.rad2deg(self.amplitude_rad)),
            "peak_velocity_dps": float(np.rad2deg(self.peak_velocity_rad_s)),
            "skewness": self.skewness,
        }


def _crossing(t0: float, t1: float, v0: float, v1: float, level: float) -> float:
    """Time where the speed, linear between two samples, crosses ``level``."""
    if v1 == v0:
        return 0.5 * (t0 + t1)
    return t0 + (level - v0) / (v1 - v0) * (t1 - t0)


def detect_saccades(times, orientations, *,
                    detection_threshold: float = DEFAULT_DETECTION_THRESHOLD,
                    boundary_threshold: float = DEFAULT_BOUNDARY_THRESHOLD,
                    min_duration: float = 0.005,
                    min_interval: float = 0.010,
                    min_amplitude: float = np.deg2rad(0.5)) -> list[Saccade]:
    """Saccades in an orientation time series (the two-threshold rule of the module doc).

    Thresholds in rad/s, durations and intervals in s, amplitude in rad. Needs
    sampling fast enough to resolve the velocity profile (≥ 500 Hz for small saccades).
    """
    if not 0 < boundary_threshold <= detection_threshold:
        raise ValueError("need 0 < boundary_threshold <= detection_threshold")
    rotation = as_rotation(orientations)
    t = _checked_times(times, len(rotation))
    if len(rotation) < 3:
        return []
    speed = angular_speed(t, rotation)
    above = speed >= boundary_threshold
    edges = np.flatnonzero(np.diff(np.r_[0, above.astype(np.int8), 0]))
    runs = [(start, stop - 1) for start, stop in zip(edges[::2], edges[1::2])
            if speed[start:stop].max() >= detection_threshold]
    merged: list[list[int]] = []
    for first, last in runs:
        if merged and t[first] - t[merged[-1][1]] < min_interval:
            merged[-1][1] = last
        else:
            merged.append([first, last])
    slerp = Slerp(t, rotation)
    saccades = []
    for first, last in merged:
        onset = t[first] if first == 0 else _crossing(t[first - 1], t[first], speed[first - 1], speed[first], boundary_threshold)
        offset = (t[last] if last == len(t) - 1
                  else _crossing(t[last], t[last + 1], speed[last], speed[last + 1], boundary_threshold))
        if offset - onset < min_duration:
            continue
        ends = slerp([onset, offset])
        amplitude = float((ends[1] * ends[0].inv()).magnitude())
        if amplitude < min_amplitude:
            continue
        peak = first + int(np.argmax(speed[first:last + 1]))
        saccades.append(Saccade(float(onset), float(offset), amplitude, float(speed[peak]), float(t[peak]),
                                ends[0], ends[1]))
    return saccades


def profile_shape(times, orientations, saccade: Saccade, plateau_level: float = 0.9) -> dict[str, float]:
    """``half_amplitude_fraction`` and ``plateau_fraction`` of one detected saccade (module doc).

    ``times`` and ``orientations`` are the samples the saccade was detected in. The angle
    travelled is measured from the orientation at onset, through the samples inside, to the
    amplitude at offset; the plateau share weights each sample inside the saccade by its share
    of the sampling (``numpy.gradient`` of the times).
    """
    if not 0.0 < plateau_level < 1.0:
        raise ValueError(f"plateau_level must be in (0, 1), got {plateau_level}")
    rotation = as_rotation(orientations)
    t = _checked_times(times, len(rotation))
    inside = (t >= saccade.onset_s) & (t <= saccade.offset_s)
    if len(t) < 2 or not inside.any():
        raise ValueError("no sample lies inside the saccade")
    speed = angular_speed(t, rotation)[inside]
    spacing = np.gradient(t)[inside]
    at_plateau = speed >= plateau_level * saccade.peak_velocity_rad_s
    plateau = float(np.sum(spacing[at_plateau]) / np.sum(spacing))
    travelled = np.r_[0.0, (saccade.start.inv() * rotation[inside]).magnitude(), saccade.amplitude_rad]
    sample_times = np.r_[saccade.onset_s, t[inside], saccade.offset_s]
    k = int(np.argmax(travelled >= 0.5 * saccade.amplitude_rad))      # ≥ 1: travelled[0] = 0, travelled[-1] = A
    half_time = _crossing(sample_times[k - 1], sample_times[k], travelled[k - 1], travelled[k],
                          0.5 * saccade.amplitude_rad)
    return {"half_amplitude_fraction": float((half_time - saccade.onset_s) / saccade.duration_s),
            "plateau_fraction": min(plateau, 1.0)}


@dataclass(frozen=True)
class DurationFit:
    """Main-sequence duration fit ``D = slope·A + intercept`` (s/rad, s) with its R²."""

    slope_s_per_rad: float
    intercept_s: float
    r2: float
    count: int

    def predict(self, amplitude_rad) -> np.ndarray:
        return self.slope_s_per_rad * np.asarray(amplitude_rad, dtype=float) + self.intercept_s

    def as_dict(self) -> dict:
        return {
            "duration_slope_ms_per_deg": 1e3 * self.slope_s_per_rad * np.pi / 180.0,
            "duration_intercept_ms": 1e3 * self.intercept_s,
            "duration_r2": self.r2,
            "count": self.count,
        }


def fit_duration(amplitudes_rad, durations_s) -> DurationFit:
    """Least-squares fit of ``D = a·A + b`` with R² (amplitudes in rad, durations in s)."""
    a = np.asarray(amplitudes_rad, dtype=float)
    d = np.asarray(durations_s, dtype=float)
    if a.shape != d.shape or a.ndim != 1 or len(a) < 3:
        raise ValueError("need at least three (amplitude, duration) pairs of equal length")
    if np.ptp(a) == 0:
        raise ValueError("amplitudes must not all be equal")
    slope, intercept = _line_fit(a, d)
    residual = d - (slope * a + intercept)
    total = np.sum((d - d.mean()) ** 2)
    r2 = 1.0 - np.sum(residual ** 2) / total if total > 0 else 1.0
    return DurationFit(float(slope), float(intercept), float(r2), len(a))


def _line_fit(x: np.ndarray, y: np.ndarray):
    """Least-squares slope and intercept of ``y = slope·x + intercept`` over the last axis (NaN if x is constant)."""
    x_mean, y_mean = x.mean(axis=-1, keepdims=True), y.mean(axis=-1, keepdims=True)
    spread = np.sum((x - x_mean) ** 2, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = np.where(spread > 0, np.sum((x - x_mean) * (y - y_mean), axis=-1) / spread, np.nan)
    return slope, y_mean[..., 0] - slope * x_mean[..., 0]


@dataclass(frozen=True)
class VelocityFit:
    """Main-sequence velocity fit ``V = vmax·(1 − exp(−A/amp_constant))`` (rad/s, rad) with its R²."""

    vmax_rad_s: float
    amp_constant_rad: float
    r2: float
    count: int

    def predict(self, amplitude_rad) -> np.ndarray:
        return _saturating(np.asarray(amplitude_rad, dtype=float), self.vmax_rad_s, self.amp_constant_rad)

    def as_dict(self) -> dict:
        return {
            "vmax_dps": float(np.rad2deg(self.vmax_rad_s)),
            "amp_constant_deg": float(np.rad2deg(self.amp_constant_rad)),
            "velocity_r2": self.r2,
            "count": self.count,
        }


def _saturating(amplitude, vmax, constant):
    return vmax * (1.0 - np.exp(-amplitude / constant))


#: The velocity fit's range of the amplitude constant C, rad.
AMP_CONSTANT_BOUNDS_RAD = (1e-6, 100.0)


def _velocity_fit(a: np.ndarray, v: np.ndarray):
    """Least squares of ``V = Vmax·(1 − e^(−A/C))`` over the last axis, with C in :data:`AMP_CONSTANT_BOUNDS_RAD`.

    Variable projection (Golub & Pereyra, SIAM J. Numer. Anal. 10, 1973): for a given C the model is
    linear in Vmax, so ``Vmax(C) = Σvf / Σf²`` with ``f = 1 − e^(−A/C)`` and the residual is a
    function of C alone. Its minimum is bracketed
    on a grid of 64 points in log C and refined by golden-section search to 1e-12 in log C.
    Vectorised over leading axes (a bootstrap's resamples); returns ``(vmax, C)``.
    """
    a, v = a[..., None, :], v[..., None, :]

    def profile(log_c):
        f = 1.0 - np.exp(-a / np.exp(log_c)[..., None])
        vmax = np.sum(v * f, axis=-1) / np.sum(f * f, axis=-1)
        return np.sum((v - vmax[..., None] * f) ** 2, axis=-1), vmax

    low, high = np.log(AMP_CONSTANT_BOUNDS_RAD)
    grid = np.linspace(low, high, 64)
    residual, _ = profile(np.broadcast_to(grid, a.shape[:-2] + grid.shape))
    best = np.argmin(residual, axis=-1)
    step = grid[1] - grid[0]
    lo = np.maximum(grid[best] - step, low)
    hi = np.minimum(grid[best] + step, high)
    ratio = (np.sqrt(5.0) - 1.0) / 2.0
    x1, x2 = hi - ratio * (hi - lo), lo + ratio * (hi - lo)
    f1, f2 = profile(x1[..., None])[0][..., 0], profile(x2[..., None])[0][..., 0]
    while np.max(hi - lo) > 1e-12:
        left = f1 < f2                                 # the minimum lies in [lo, x2]
        hi, lo = np.where(left, x2, hi), np.where(left, lo, x1)
        x2_new = np.where(left, x1, lo + ratio * (hi - lo))
        x1_new = np.where(left, hi - ratio * (hi - lo), x2)
        fresh = profile(np.where(left, x1_new, x2_new)[..., None])[0][..., 0]
        f1, f2 = np.where(left, fresh, f2), np.where(left, f1, fresh)
        x1, x2 = x1_new, x2_new
    log_c = 0.5 * (lo + hi)
    _, vmax = profile(log_c[..., None])
    return vmax[..., 0], np.exp(log_c)


def fit_peak_velocity(amplitudes_rad, peak_velocities_rad_s) -> VelocityFit:
    """Fit ``V = Vmax·(1 − e^(−A/C))`` by least squares (rad, rad/s; :func:`_velocity_fit`).

    If the data do not saturate, C grows toward its bound (100 rad) and Vmax with
    it: the fit is then only the initial slope ``Vmax/C``; check ``amp_constant_rad``.
    """
    a = np.asarray(amplitudes_rad, dtype=float)
    v = np.asarray(peak_velocities_rad_s, dtype=float)
    if a.shape != v.shape or a.ndim != 1 or len(a) < 3:
        raise ValueError("need at least three (amplitude, peak velocity) pairs of equal length")
    if np.any(a <= 0) or np.any(v <= 0):
        raise ValueError("amplitudes and peak velocities must be positive")
    vmax, constant = (float(x) for x in _velocity_fit(a, v))
    residual = v - _saturating(a, vmax, constant)
    total = np.sum((v - v.mean()) ** 2)
    r2 = 1.0 - np.sum(residual ** 2) / total if total > 0 else 1.0
    return VelocityFit(vmax, constant, float(r2), len(a))


def _bootstrap(data: tuple[np.ndarray, ...], statistic, keys: tuple[str, ...], resamples: int, level: float,
               seed: int, vectorized: bool = False) -> dict:
    """BCa bootstrap intervals of a vector ``statistic`` of paired samples (``scipy.stats.bootstrap``).

    A ``vectorized`` statistic takes the samples along ``axis`` and returns ``(len(keys), ...)``.
    """
    if not 0.0 < level < 1.0 or resamples < 10:
        raise ValueError("need 0 < level < 1 and at least 10 resamples")
    result = stats.bootstrap(data, statistic, paired=True, vectorized=vectorized, n_resamples=resamples,
                             confidence_level=level, method="BCa", rng=np.random.default_rng(seed))
    low, high = np.atleast_1d(result.confidence_interval.low), np.atleast_1d(result.confidence_interval.high)
    return {**{key: [float(a), float(b)] for key, a, b in zip(keys, low, high)},
            "level": level, "resamples": resamples, "method": "BCa"}


def main_sequence_intervals(amplitudes_rad, durations_s, peak_velocities_rad_s, *, resamples: int = 1000,
                            level: float = 0.95, seed: int = 0) -> dict:
    """Bootstrap intervals of the main-sequence fits (module doc), in report units.

    Returns ``{key: [low, high]}`` for ``duration_slope_ms_per_deg``, ``duration_intercept_ms``,
    ``vmax_dps`` and ``amp_constant_deg``, plus ``level``, ``resamples`` and ``method``. Seeded:
    the same saccades give the same intervals. The fits run on all resamples at once
    (:func:`_line_fit`, :func:`_velocity_fit`, the same as :func:`fit_duration` and
    :func:`fit_peak_velocity`).
    """
    a = np.asarray(amplitudes_rad, dtype=float)
    d = np.asarray(durations_s, dtype=float)
    v = np.asarray(peak_velocities_rad_s, dtype=float)
    if not (a.shape == d.shape == v.shape and a.ndim == 1 and len(a) >= 3):
        raise ValueError("need at least three (amplitude, duration, peak velocity) triples of equal length")

    def coefficients(amplitude, duration, velocity, axis=-1):
        amplitude, duration, velocity = (np.moveaxis(x, axis, -1) for x in (amplitude, duration, velocity))
        slope, intercept = _line_fit(amplitude, duration)
        vmax, constant = _velocity_fit(amplitude, velocity)
        return np.stack([1e3 * np.deg2rad(slope), 1e3 * intercept, np.rad2deg(vmax), np.rad2deg(constant)])

    return _bootstrap((a, d, v), coefficients, ("duration_slope_ms_per_deg", "duration_intercept_ms", "vmax_dps",
                                                "amp_constant_deg"), resamples, level, seed, vectorized=True)


@dataclass(frozen=True)
class Plane:
    """A plane in rotation-vector space, ``normal · r = offset`` (normal unit, offset in rad)."""

    normal: np.ndarray
    offset_rad: float

    def distance(self, orientations) -> np.ndarray:
        """Signed distance in rad of each orientation's rotation vector from the plane."""
        return as_rotation(orientations).as_rotvec().reshape(-1, 3) @ self.normal - self.offset_rad

    @property
    def primary_direction(self) -> np.ndarray:
        """The primary gaze direction (head frame) whose Listing's plane this is (half-angle rule, module doc)."""
        return _primary_directions(self.normal)


def _primary_directions(normal: np.ndarray) -> np.ndarray:
    """Primary gaze directions (..., 3) of Listing's planes with unit normals (..., 3): x turned by twice
    the normal's tilt from x, about ``x × normal`` (the half-angle rule)."""
    sin_tilt = np.hypot(normal[..., 1], normal[..., 2])
    double = 2.0 * np.arctan2(sin_tilt, normal[..., 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(sin_tilt < 1e-15, 0.0, np.sin(double) / sin_tilt)
    return np.stack([np.where(sin_tilt < 1e-15, 1.0, np.cos(double)), scale * normal[..., 1],
                     scale * normal[..., 2]], axis=-1)


def _plane_fits(rotvec: np.ndarray):
    """Total-least-squares planes through rotation vectors (..., n, 3): unit normals toward +x (..., 3),
    offsets (...), RMS distances (...), and whether the points span less than a plane (...)."""
    centre = rotvec.mean(axis=-2)
    centred = rotvec - centre[..., None, :]
    if centred.shape[-2] < 3:  # e.g. a jackknife of three: zero rows leave the directions as they are
        centred = np.concatenate([centred, np.zeros(centred.shape[:-2] + (3 - centred.shape[-2], 3))], axis=-2)
    _, singular, vt = np.linalg.svd(centred, full_matrices=False)
    degenerate = singular[..., 1] <= 1e-12 * np.maximum(singular[..., 0], 1e-300)
    normal = np.where((vt[..., 2, :] @ _X >= 0)[..., None], vt[..., 2, :], -vt[..., 2, :])
    offset = np.einsum("...i,...i->...", centre, normal)
    distance = np.einsum("...ni,...i->...n", rotvec, normal) - offset[..., None]
    return normal, offset, np.sqrt(np.mean(distance ** 2, axis=-1)), degenerate


@dataclass(frozen=True)
class ListingFit:
    """Listing's plane fitted to orientations (module doc): the plane, its thickness and primary position."""

    plane: Plane
    sd_rad: float
    count: int

    @property
    def primary_direction(self) -> np.ndarray:
        return self.plane.primary_direction

    def as_dict(self) -> dict:
        primary = self.primary_direction
        return {
            "sd_deg": float(np.rad2deg(self.sd_rad)),
            "normal": [float(c) for c in self.plane.normal],
            "offset_deg": float(np.rad2deg(self.plane.offset_rad)),
            "primary_direction": [float(c) for c in primary],
            "primary_horizontal_deg": float(np.rad2deg(np.arctan2(primary[1], primary[0]))),
            "primary_vertical_deg": float(np.rad2deg(np.arcsin(np.clip(primary[2], -1.0, 1.0)))),
            "count": self.count,
        }


def fit_listing_plane(orientations) -> ListingFit:
    """Total-least-squares plane through the orientations' rotation vectors (module doc).

    The normal's sign is chosen toward +x (forward). Needs at least three
    orientations whose gaze directions are not all collinear.
    """
    rotvec = as_rotation(orientations).as_rotvec().reshape(-1, 3)
    if len(rotvec) < 3:
        raise ValueError("need at least three orientations to fit Listing's plane")
    normal, offset, sd, degenerate = _plane_fits(rotvec)
    if degenerate:
        raise ValueError("orientations span less than a plane: gaze directions are degenerate")
    return ListingFit(Plane(normal, float(offset)), float(sd), len(rotvec))


def listing_plane_intervals(orientations, *, resamples: int = 1000, level: float = 0.95, seed: int = 0) -> dict:
    """Bootstrap intervals (module doc) of Listing's plane thickness and primary position.

    Returns ``{"sd_deg": [low, high], "primary_horizontal_deg": [...], "primary_vertical_deg": [...],
    "level", "resamples", "method"}``. Seeded. The planes of all resamples are fitted at once
    (:func:`_plane_fits`, as :func:`fit_listing_plane` does); a degenerate resample gives NaN.
    """
    rotvec = as_rotation(orientations).as_rotvec().reshape(-1, 3)
    if len(rotvec) < 3:
        raise ValueError("need at least three orientations to fit Listing's plane")

    def figures(x, y, z, axis=-1):
        points = np.stack([np.moveaxis(c, axis, -1) for c in (x, y, z)], axis=-1)
        normal, _, sd, degenerate = _plane_fits(points)
        primary = _primary_directions(normal)
        values = np.stack([np.rad2deg(sd), np.rad2deg(np.arctan2(primary[..., 1], primary[..., 0])),
                           np.rad2deg(np.arcsin(np.clip(primary[..., 2], -1.0, 1.0)))])
        return np.where(degenerate, np.nan, values)

    return _bootstrap(tuple(rotvec.T), figures, ("sd_deg", "primary_horizontal_deg", "primary_vertical_deg"),
                      resamples, level, seed, vectorized=True)


def plane_deviation(orientations, plane: Plane) -> np.ndarray:
    """Absolute distance in rad of each orientation from ``plane`` (e.g. a trajectory from Listing's plane)."""
    return np.abs(plane.distance(orientations))

