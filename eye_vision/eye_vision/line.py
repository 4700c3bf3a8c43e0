"""The slope of a straight line in an image, by the Hough transform and a sub-pixel edge fit (paper 000).

Paper 000 §II measures cyclotorsion as ``beta = alpha - alpha0``: the change of the slope alpha of a
line painted on a panel in front of the eye camera, found by the Hough transform (Duda & Hart 1972).
The changes are below 2 deg, so the Hough transform's bin size (0.5 deg here) is far too coarse on
its own; this module refines the Hough line:

1. **Hough** (``cv2.HoughLinesWithAccumulator`` on Canny edges): the strongest line ``(rho, theta)``
   with ``x cos(theta) + y sin(theta) = rho``, quantised to the bin size.
2. **Sub-pixel edge fit**: the image is resampled in a strip aligned with the Hough line (bilinear,
   one sample per pixel along and across it). In every row of the strip the edge is located to
   sub-pixel precision by a parabola through the three largest gradient samples across the line; a
   straight line is fitted to these positions by least squares with 3-sigma (MAD) outlier rejection,
   and its slope corrects the Hough angle. A parallel edge of opposite polarity within
   ``pair_max_px`` (the other side of a painted band, or of a pole) is fitted the same way and the two
   angles are averaged: the band's mid-line (its edges converge slightly under perspective).
3. **Band check** (optional, for the painted line): with ``band_width_px`` only a dark band of that
   width, found along most of its length, is accepted, so a frame without the painted line gives no
   estimate rather than the slope of some other edge.

Why this refinement (measured with ``eye-torsion bench``, 640x480, noise sigma 5, 1 px blur, +-5 deg):
Hough alone 0.14 deg RMS (its 0.5 deg bins), Hough + edge fit 0.001 deg RMS, OpenCV's line segment
detector (LSD, the other candidate, :func:`lsd_line_angle`) 0.003 deg RMS at a fraction of the edge
fit's frame rate (eye_vision README, "Measured", gives the rates).

Angles, in rad: ``alpha`` is the angle of the line from the image's upward vertical, positive
counter-clockwise as the image is displayed (x right, y down), in (-pi/2, pi/2]. A camera rolled by
+tau about its optical axis (positive torsion, frames.py) sees a vertical line at ``alpha = +tau``,
so ``beta = alpha - alpha0`` is the torsion with the project's sign. From OpenCV's Hough normal angle
``theta``: ``alpha = -theta`` wrapped. The fit's ``angle_std`` is its standard error from the
residuals (paper 000 reports no uncertainty; this is the quality measure the issue asks for).

What beta measures: the image rotation of the line, which equals the torsion about the line of sight
when the eye is at primary position or on the horizontal or vertical meridian (a vertical line in a
plane through the optical axis stays vertical). At oblique gaze the line also tilts with gaze alone,
by perspective: for the packaged panel, at zero Listing torsion (frames.listing_from_gaze_angles),
0.28 deg at (5 deg, 5 deg), 1.1 deg at (10, 10) and 2.5 deg at (15, 15) of horizontal and vertical
gaze (computed by projecting the panel's line). Paper 000 measures with the motors back at the same
position, where this does not enter; for a full orientation use the markers (eye_vision.markers).
Radial lens distortion does not enter at primary position either: it keeps a line through the
principal point straight, so the line is measured in raw image coordinates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np


def wrap_line_angle(angle):
    """A line's angle wrapped into (-pi/2, pi/2] (a line has no direction), vectorised."""
    wrapped = np.mod(np.asarray(angle, dtype=float) + math.pi / 2, math.pi) - math.pi / 2
    wrapped = np.where(wrapped == -math.pi / 2, math.pi / 2, wrapped)
    return float(wrapped) if np.ndim(wrapped) == 0 else wrapped


def torsion_from_line_angles(alpha, alpha0):
    """Cyclotorsion ``beta = alpha - alpha0`` (paper 000 §II), rad, wrapped into (-pi/2, pi/2]."""
    return wrap_line_angle(np.asarray(alpha, dtype=float) - np.asarray(alpha0, dtype=float))


def _straight_line_fit(s: np.ndarray, p: np.ndarray) -> tuple[float, float]:
    """Least-squares ``p = intercept + slope * s``: ``(slope, intercept)``."""
    s_mean, p_mean = s.mean(), p.mean()
    ds = s - s_mean
    slope = float(ds @ (p - p_mean) / (ds @ ds))
    return slope, float(p_mean - slope * s_mean)


def _robust_inliers(s: np.ndarray, p: np.ndarray, min_inliers: int, floor: float) -> np.ndarray | None:
    """Inliers of a straight-line fit ``p(s)``: iterated 3-sigma rejection, sigma from the MAD.

    ``floor`` (px) is the smallest rejection threshold: it keeps quantised positions (whole pixels,
    where the MAD can be 0) from rejecting everything.
    """
    inliers = np.ones(len(s), dtype=bool)
    for _ in range(5):
        slope, intercept = _straight_line_fit(s[inliers], p[inliers])
        residual = p - (intercept + slope * s)
        deviation = np.abs(residual[inliers] - np.median(residual[inliers]))
        updated = np.abs(residual) <= max(3.0 * 1.4826 * float(np.median(deviation)), floor)
        if updated.sum() < min_inliers:
            return None
        if np.array_equal(updated, inliers):
            break
        inliers = updated
    return inliers


@dataclass(frozen=True)
class EdgeFit:
    """One straight edge fitted to sub-pixel edge points (px, rad)."""

    theta: float            # OpenCV normal angle of the fitted edge
    rho: float              # px
    angle_std: float        # standard error of theta from the residuals, rad
    rms_residual_px: float  # of the inliers, perpendicular to the edge
    inliers: int
    polarity: int           # +1: dark to bright along the normal (cos theta, sin theta), -1: bright to dark
    samples: int            # strip rows searched (the line's length inside the image, px)
    middle: tuple[float, float]  # the fitted edge's point at the middle of the strip, px

    @property
    def coverage(self) -> float:
        """Fraction of the searched length where this edge was found."""
        return self.inliers / self.samples


@dataclass(frozen=True)
class LineEstimate:
    """The line's slope and the quality of its measurement.

    ``angle``: the refined alpha (rad). ``hough_angle``: alpha of the plain Hough peak at its bin size.
    ``point``: the middle of the measured segment (px; on the mid-line of two edges). ``rho``, ``theta``:
    the line in OpenCV's normal form through ``point``. ``edges``: 1 or 2 edges fitted.
    """

    angle: float
    hough_angle: float
    hough_votes: int
    hough_bin: float
    angle_std: float
    rms_residual_px: float
    inliers: int
    edges: int
    point: tuple[float, float]
    rho: float
    theta: float

    @property
    def quality(self) -> dict:
        """Quality measures: standard error (rad), perpendicular RMS residual (px), inlier edge points."""
        return {"angle_std": self.angle_std, "rms_residual_px": self.rms_residual_px,
                "inliers": self.inliers, "edges": self.edges, "hough_votes": self.hough_votes}


@dataclass
class LineDetector:
    """Finds the strongest straight line in a grey image and measures its angle alpha (see module doc).

    ``hough_bin``: theta bin of the Hough accumulator (rad). ``canny_low``/``canny_high``: Canny
    hysteresis thresholds on the 3x3 Sobel gradient magnitude of the contrast-stretched Hough image
    (its 1st..99th grey-level percentiles mapped to 0..255). ``min_votes``: Hough votes (edge
    pixels on the line) needed to accept a line. ``max_tilt``: if set, only lines within that angle
    of the image's vertical are considered (rad). ``band_px``: half-width of the strip searched for the
    edge around the Hough line. ``pair_max_px``: farthest parallel edge paired with the first one.
    ``min_inliers``: edge points needed for a fit. ``min_edge_contrast``: smallest edge step
    (grey levels) kept as an edge point. ``hough_scale``: the Hough stage runs on the image resized by
    this factor (area averaging), 4x fewer edge pixels at 0.5; the refinement uses full resolution.
    ``refine_passes``: strip fits, each re-centred on the previous one. ``pair_max_angle``: largest angle
    between paired edges (they converge under perspective). ``band_width_px``: if set, only a dark band
    (paper 000's painted line) counts: two edges of opposite polarity, dark between them, separated by
    a width in this range (px), each found along at least ``min_coverage`` of the line's length in the
    image; anything else (a marker column's edges, the panel's border) gives no estimate.
    ``max_rms_px``: an edge whose points scatter more than this about their straight line (px) is no
    straight edge (random points in the strip scatter by about ``band_px / sqrt(3)``).
    """

    hough_bin: float = math.radians(0.5)
    canny_low: float = 60.0
    canny_high: float = 180.0
    min_votes: int = 100
    max_tilt: float | None = None
    band_px: int = 4
    pair_max_px: int = 40
    min_inliers: int = 50
    min_edge_contrast: float = 20.0
    hough_scale: float = 0.5
    refine_passes: int = 2
    pair_max_angle: float = math.radians(3.0)
    band_width_px: tuple[float, float] | None = None
    min_coverage: float = 0.6
    max_rms_px: float = 1.0

    def __post_init__(self):
        if not (0.0 < self.hough_bin <= math.radians(5.0)):
            raise ValueError(f"hough_bin must be in (0, 5 deg], got {self.hough_bin!r} rad")
        if self.max_tilt is not None and not (0.0 < self.max_tilt < math.pi / 2):
            raise ValueError(f"max_tilt must be in (0, pi/2) rad, got {self.max_tilt!r}")
        if not (0.1 <= self.hough_scale <= 1.0):
            raise ValueError(f"hough_scale must be in [0.1, 1], got {self.hough_scale!r}")
        if self.band_width_px is not None:
            low, high = self.band_width_px
            if not (0.0 < low < high <= self.pair_max_px):
                raise ValueError(f"band_width_px must satisfy 0 < low < high <= pair_max_px, got {self.band_width_px!r}")
        if not (0.0 < self.min_coverage <= 1.0):
            raise ValueError(f"min_coverage must be in (0, 1], got {self.min_coverage!r}")
        if self.refine_passes < 1:
            raise ValueError(f"refine_passes must be >= 1, got {self.refine_passes!r}")
        if self.band_px < 2 or self.pair_max_px <= self.band_px:
            raise ValueError("band_px must be >= 2 and pair_max_px > band_px")

    # -- Hough -----------------------------------------------------------------------------------------
    def hough(self, grey: np.ndarray) -> tuple[float, float, int] | None:
        """The strongest Hough line ``(rho, theta, votes)`` in full-resolution image coordinates, or None.

        ``votes`` counts edge pixels at the Hough stage's resolution (``hough_scale``).
        """
        scale = self.hough_scale
        if scale < 1.0:
            grey = cv2.resize(grey, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        # Contrast stretch (1st to 99th percentile to 0..255), so the Canny thresholds hold at any exposure.
        low, high = np.percentile(grey[::4, ::4], (1.0, 99.0))
        if high - low >= self.min_edge_contrast:
            grey = cv2.convertScaleAbs(grey, alpha=255.0 / (high - low), beta=-255.0 * low / (high - low))
        peak = self._hough_peak(cv2.Canny(grey, self.canny_low, self.canny_high, L2gradient=True),
                                max(3, int(round(self.min_votes * scale))))
        if peak is None:
            return None
        rho, theta, votes = peak
        # A pixel centre x_s of the resized image sits at x = (x_s + 0.5) / scale - 0.5 in the full image.
        rho = rho / scale + 0.5 * (1.0 / scale - 1.0) * (math.cos(theta) + math.sin(theta))
        return rho, theta, votes

    def _hough_peak(self, edges: np.ndarray, min_votes: int) -> tuple[float, float, int] | None:
        if self.max_tilt is None:
            found = cv2.HoughLinesWithAccumulator(edges, 1.0, self.hough_bin, min_votes)
            if found is None or found.size == 0:
                return None
            rho, theta, votes = found.reshape(-1, 3)[0]
            return float(rho), float(theta), int(votes)
        # Near-vertical lines only: in the transposed image they are near-horizontal (theta ~ pi/2),
        # a single contiguous theta window; x and y swap, so theta maps to pi/2 - theta'.
        window = self.hough_bin * math.ceil(self.max_tilt / self.hough_bin)
        found = cv2.HoughLinesWithAccumulator(np.ascontiguousarray(edges.T), 1.0, self.hough_bin,
                                              min_votes, min_theta=math.pi / 2 - window,
                                              max_theta=math.pi / 2 + window)
        if found is None or found.size == 0:
            return None
        rho, theta_t, votes = found.reshape(-1, 3)[0]
        theta = math.pi / 2 - float(theta_t)
        if theta < 0.0:
            theta, rho = theta + math.pi, -rho
        return float(rho), theta, int(votes)

    # -- sub-pixel refinement --------------------------------------------------------------------------
    def _strip(self, image: np.ndarray, rho: float, theta: float, half_width: int):
        """Bilinear samples along the line ``(rho, theta)``: (rows along, columns across), and row positions."""
        height, width = image.shape
        normal = np.array([math.cos(theta), math.sin(theta)])
        along = np.array([-math.sin(theta), math.cos(theta)])
        foot = rho * normal
        # Extent of the line inside the image, margin half_width + 1 px.
        margin = half_width + 1.0
        lo, hi = -math.inf, math.inf
        for axis, size in ((0, width), (1, height)):
            if abs(along[axis]) < 1e-12:
                if not (margin <= foot[axis] <= size - 1 - margin):
                    return None
                continue
            a = (margin - foot[axis]) / along[axis]
            b = (size - 1 - margin - foot[axis]) / along[axis]
            lo, hi = max(lo, min(a, b)), min(hi, max(a, b))
        if not hi - lo > self.min_inliers:
            return None
        s = np.arange(math.ceil(lo), math.floor(hi) + 1, dtype=np.float32)
        v = np.arange(-half_width, half_width + 1, dtype=np.float32)
        map_x = np.add.outer(foot[0] + s * along[0], v * normal[0]).astype(np.float32)
        map_y = np.add.outer(foot[1] + s * along[1], v * normal[1]).astype(np.float32)
        strip = cv2.remap(image, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        return strip, s, v

    def _fit_edge(self, image: np.ndarray, rho: float, theta: float, polarity: int | None) -> EdgeFit | None:
        """Sub-pixel edge points in a strip around ``(rho, theta)`` and a robust straight-line fit."""
        sampled = self._strip(image, rho, theta, self.band_px + 1)
        if sampled is None:
            return None
        strip, s, v = sampled
        gradient = 0.5 * (strip[:, 2:] - strip[:, :-2])          # d/dv at v[1:-1]
        if polarity is None:
            profile = gradient.mean(axis=0)
            polarity = 1 if profile[np.argmax(np.abs(profile))] > 0 else -1
        signed = polarity * gradient
        peak = np.argmax(signed[:, 1:-1], axis=1) + 1             # keep one neighbour each side
        rows = np.arange(len(s))
        g0, g1, g2 = signed[rows, peak - 1], signed[rows, peak], signed[rows, peak + 1]
        curvature = g0 - 2.0 * g1 + g2
        good = (g1 >= self.min_edge_contrast * 0.5) & (curvature < 0.0)
        offset = np.where(good, 0.5 * (g0 - g2) / np.where(curvature < 0.0, curvature, -1.0), 0.0)
        position = v[1:-1][peak] + offset
        good &= np.abs(offset) <= 1.0
        if np.count_nonzero(good) < self.min_inliers:
            return None
        s_good, p_good = s[good].astype(np.float64), position[good].astype(np.float64)
        inliers = _robust_inliers(s_good, p_good, self.min_inliers, floor=0.05)
        if inliers is None:
            return None
        s_in, p_in = s_good[inliers], p_good[inliers]
        slope, intercept = _straight_line_fit(s_in, p_in)
        residual = p_in - (intercept + slope * s_in)
        n = len(s_in)
        sigma = math.sqrt(float(residual @ residual) / max(n - 2, 1))
        spread = float(np.sum((s_in - s_in.mean()) ** 2))
        # The edge is foot + s*along + (intercept + slope*s)*normal; its direction along + slope*normal
        # is the strip's direction turned by -atan(slope) in theta.
        new_theta = theta - math.atan(slope)
        point = (rho + intercept) * np.array([math.cos(theta), math.sin(theta)])
        new_rho = float(point @ np.array([math.cos(new_theta), math.sin(new_theta)]))
        angle_std = sigma / math.sqrt(spread) / (1.0 + slope * slope) if spread > 0 else math.inf
        rms = math.sqrt(float(residual @ residual) / n) * math.cos(math.atan(slope))
        if rms > self.max_rms_px:
            return None
        s_middle = 0.5 * float(s[0] + s[-1])
        middle = point + s_middle * np.array([-math.sin(theta), math.cos(theta)]) \
            + slope * s_middle * np.array([math.cos(theta), math.sin(theta)])
        return EdgeFit(new_theta, new_rho, angle_std, rms, n, polarity, len(s), (float(middle[0]), float(middle[1])))

    def _paired_edge(self, image: np.ndarray, first: EdgeFit) -> EdgeFit | None:
        """The edge of opposite polarity within ``pair_max_px`` of ``first``, if it is strong.

        In band mode (``band_width_px``) only the side where the band is dark is searched: beyond a
        bright-to-dark edge (polarity -1) along the normal, before a dark-to-bright one.
        """
        sampled = self._strip(image, first.rho, first.theta, self.pair_max_px)
        if sampled is None:
            return None
        strip, s, v = sampled
        gradient = first.polarity * 0.5 * (strip[:, 2:] - strip[:, :-2])
        offsets = v[1:-1]
        main = gradient[:, np.abs(offsets) <= 1].max(axis=1)
        allowed = np.abs(offsets) > self.band_px
        if self.band_width_px is not None:
            allowed &= (offsets > 0) if first.polarity < 0 else (offsets < 0)
        opposite = np.where(allowed[None, :], -gradient, -np.inf)
        peak = np.argmax(opposite, axis=1)
        strong = opposite[np.arange(len(s)), peak] >= 0.5 * np.median(main)
        if np.count_nonzero(strong) < max(self.min_inliers, 0.5 * len(s)):
            return None
        # A seed line through the per-row peaks (it may converge with the first edge), then the full fit.
        s_strong, p_strong = s[strong].astype(np.float64), offsets[peak[strong]].astype(np.float64)
        inliers = _robust_inliers(s_strong, p_strong, self.min_inliers, floor=1.0)
        if inliers is None:
            return None
        slope, intercept = _straight_line_fit(s_strong[inliers], p_strong[inliers])
        theta = first.theta - math.atan(slope)
        point = (first.rho + intercept) * np.array([math.cos(first.theta), math.sin(first.theta)])
        rho = float(point @ np.array([math.cos(theta), math.sin(theta)]))
        return self._refined_edge(image, rho, theta, -first.polarity)

    def _refined_edge(self, image: np.ndarray, rho: float, theta: float, polarity: int | None) -> EdgeFit | None:
        """:meth:`_fit_edge`, re-centred ``refine_passes`` times on its own result.

        Each pass resamples the strip along the previous fit, so the edge points used no longer depend
        on where the Hough bin put the first strip.
        """
        fit = self._fit_edge(image, rho, theta, polarity)
        for _ in range(self.refine_passes - 1):
            if fit is None:
                return None
            fit = self._fit_edge(image, fit.rho, fit.theta, fit.polarity)
        return fit

    def _is_band(self, fits: list[EdgeFit]) -> bool:
        """Two edges found along most of the line, their separation within ``band_width_px``."""
        if len(fits) != 2 or min(fit.coverage for fit in fits) < self.min_coverage:
            return False
        first, second = fits
        # Distance of the second edge from the first edge's middle point.
        separation = abs(np.array(first.middle) @ np.array([math.cos(second.theta), math.sin(second.theta)])
                         - second.rho)
        low, high = self.band_width_px
        return low <= separation <= high

    def detect(self, grey: np.ndarray) -> LineEstimate | None:
        """The line's slope in a 2-D uint8 grey image, or None when no line (in band mode: no band) is found."""
        if grey.ndim != 2 or grey.dtype != np.uint8:
            raise ValueError(f"expected a 2-D uint8 grey image, got {grey.dtype} of shape {grey.shape}")
        peak = self.hough(grey)
        if peak is None:
            return None
        rho, theta, votes = peak
        image = grey.astype(np.float32)
        first = self._refined_edge(image, rho, theta, None)
        if first is None:
            return None
        fits = [first]
        second = self._paired_edge(image, first)
        if second is not None and abs(wrap_line_angle(second.theta - first.theta)) <= self.pair_max_angle:
            fits.append(second)
        if self.band_width_px is not None and not self._is_band(fits):
            return None
        # Two edges: the band's mid-line (under perspective its edges converge, so average them equally).
        thetas = np.array([first.theta + wrap_line_angle(fit.theta - first.theta) for fit in fits])
        theta_mean = float(thetas.mean())
        angle_std = float(math.sqrt(sum(fit.angle_std ** 2 for fit in fits)) / len(fits))
        inliers = sum(fit.inliers for fit in fits)
        rms = math.sqrt(sum(fit.rms_residual_px ** 2 * fit.inliers for fit in fits) / inliers)
        point = np.mean([fit.middle for fit in fits], axis=0)          # on the band's mid-line
        rho_mean = float(point @ np.array([math.cos(theta_mean), math.sin(theta_mean)]))
        return LineEstimate(angle=wrap_line_angle(-theta_mean), hough_angle=wrap_line_angle(-theta),
                            hough_votes=votes, hough_bin=self.hough_bin, angle_std=angle_std,
                            rms_residual_px=rms, inliers=inliers, edges=len(fits),
                            point=(float(point[0]), float(point[1])), rho=rho_mean, theta=theta_mean)


class LineTorsion:
    """Cyclotorsion ``beta = alpha - alpha0`` from a line detector (paper 000 §II).

    ``reference_angle`` is alpha0 in rad; with None, alpha0 is captured from the first frame in which
    a line is found (that frame's torsion is 0 by definition). :meth:`reset` starts over.
    """

    def __init__(self, detector: LineDetector, reference_angle: float | None = None):
        self.detector = detector
        self.reset(reference_angle)

    def reset(self, reference_angle: float | None = None) -> None:
        """Use ``reference_angle`` (rad) as alpha0, or capture it from the next frame with a line."""
        if reference_angle is not None and not math.isfinite(reference_angle):
            raise ValueError(f"reference_angle must be finite, got {reference_angle!r}")
        self.reference_angle = None if reference_angle is None else wrap_line_angle(reference_angle)

    def measure(self, grey: np.ndarray) -> tuple[LineEstimate | None, float | None]:
        """``(line, beta)`` for one grey frame; ``(None, None)`` without a line."""
        line = self.detector.detect(grey)
        if line is None:
            return None, None
        if self.reference_angle is None:
            self.reference_angle = line.angle
        return line, torsion_from_line_angles(line.angle, self.reference_angle)


def painted_line_detector(camera, panel, **options) -> LineDetector:
    """A :class:`LineDetector` for the panel's painted line (eye_description.camera specs).

    Band mode, with the width the pinhole predicts at primary position, ``f * width / distance``
    (about 20 px for the packaged description), accepted from 0.5x to 1.8x of it (nearer or farther
    parts of the panel when the eye turns, and blur); near-vertical lines only (within 35 deg, beyond
    the robot's +-30 deg torsion range, paper 003). ``options`` override any field.
    """
    distance = float(-panel.normal_head @ (panel.t_head_panel - camera.t_eye_camera))
    width_px = float(camera.camera_matrix[0, 0]) * panel.line_width / distance
    settings = {"max_tilt": math.radians(35.0), "band_width_px": (0.5 * width_px, 1.8 * width_px),
                "pair_max_px": int(math.ceil(2.0 * width_px))}
    settings.update(options)
    return LineDetector(**settings)


def lsd_line_angle(grey: np.ndarray, max_tilt: float = math.radians(35.0), min_length_px: float = 100.0):
    """The comparison method: alpha (rad) as the length-weighted mean angle of the long, near-vertical
    segments of OpenCV's line segment detector (LSD, von Gioi et al. 2012), or None.

    Not used for measurements: ``eye-torsion bench`` reports it beside the Hough + edge-fit method, as
    the measured reason for choosing the latter (similar accuracy, several times slower).
    """
    segments = cv2.createLineSegmentDetector().detect(grey)[0]
    if segments is None:
        return None
    segments = segments.reshape(-1, 4).astype(np.float64)
    delta = segments[:, 2:] - segments[:, :2]
    delta = np.where((delta[:, 1] > 0)[:, None], -delta, delta)      # point each segment upward
    angles = np.arctan2(-delta[:, 0], -delta[:, 1])
    lengths = np.hypot(delta[:, 0], delta[:, 1])
    keep = (lengths >= min_length_px) & (np.abs(angles) <= max_tilt)
    if not np.any(keep):
        return None
    return float(lengths[keep] @ angles[keep] / lengths[keep].sum())
