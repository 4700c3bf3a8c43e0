"""The measurement behind the calibration's vision model (:mod:`eye_calibration.sensors`).

``eye-calibrate vision-noise`` prints it.

On the nominal robot, at the posture set's orientations (its co-contracted twins left out: they repeat the
views), the offline camera renders each posture and the free-pose pipeline estimates it
(:func:`eye_calibration.procedure.vision_pose_errors`). From the errors:

- their mean and standard deviation per posture (:data:`~eye_calibration.sensors.VISION_POSE_MEAN`,
  :data:`~eye_calibration.sensors.VISION_POSE_SIGMA`), their correlation, and the rotation's standard
  deviation once the centre's error is known (the coupling the fit leaves out of its weights);
- what two views share, in the normalised errors ``w = (e − mean) / σ``: ``E[w_i · w_j] / 6``. The posture set's
  grid is 8° apart, so the share at short range is measured on each posture turned by a small angle
  (:data:`SMALL_TURNS_DEG`, about a random axis): that is the shared fraction ``a``
  (:data:`~eye_calibration.sensors.VISION_SHARED_FRACTION`). Its decay ``exp(−Δ/ℓ)`` is fitted to the
  posture set's pairs up to :data:`DECAY_FIT_DEG` apart with ``a`` held
  (:data:`~eye_calibration.sensors.VISION_CORRELATION_DEG`).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from eye_description.calibration import nominal_calibration
from eye_description.description import EyeDescription

from .postures import posture_set
from .procedure import vision_pose_errors
from .sensors import VISION_POSE_MEAN, VISION_POSE_SIGMA, vision_view_correlation

#: Turns (deg) of each posture at which the short-range share is measured.
SMALL_TURNS_DEG = (0.2, 1.0, 2.0, 4.0)
#: Pairs of postures up to this far apart (deg) fit the share's decay.
DECAY_FIT_DEG = 35.0
#: Separation bands (deg) in which the measured share is set beside the stated one.
BANDS_DEG = ((0.0, 13.0), (13.0, 25.0), (25.0, 180.0))


def _normalised(errors: np.ndarray) -> np.ndarray:
    return (errors - VISION_POSE_MEAN) / VISION_POSE_SIGMA


def measure(nominal: EyeDescription, frames: int, seed: int = 0) -> dict:
    """The vision error's mean, spread, correlation and sharing between views (module doc); deg and mm."""
    postures = posture_set(nominal, nominal_calibration(nominal))
    rotations = postures.rotations[~postures.cocontracted]
    errors = vision_pose_errors(nominal, nominal, rotations, frames)
    if len(errors) != len(rotations):
        raise ValueError(f"the markers were lost at {len(rotations) - len(errors)} of {len(rotations)} postures")
    covariance = np.cov(errors.T)
    given = covariance[:3, :3] - covariance[:3, 3:] @ np.linalg.solve(covariance[3:, 3:], covariance[3:, :3])
    scale = np.concatenate([np.full(3, np.degrees(1.0)), np.full(3, 1e3)])
    normalised = _normalised(errors)
    axes = np.random.default_rng(seed).normal(size=(len(rotations), 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    nearby = {}
    for turn_deg in SMALL_TURNS_DEG:
        turned = Rotation.from_rotvec(np.radians(turn_deg) * axes).as_matrix() @ rotations
        turned_errors = vision_pose_errors(nominal, nominal, turned, frames)
        if len(turned_errors) == len(rotations):
            nearby[turn_deg] = float(np.mean(normalised * _normalised(turned_errors)))
    if not nearby:
        raise ValueError(f"the markers were lost at a posture turned by each of {SMALL_TURNS_DEG} deg")
    shared_fraction = float(np.mean(list(nearby.values())))
    pairs = np.triu_indices(len(rotations), 1)
    products = np.mean(normalised[pairs[0]] * normalised[pairs[1]], axis=1)
    separation_deg = np.degrees((Rotation.from_matrix(rotations[pairs[0]]).inv()
                                 * Rotation.from_matrix(rotations[pairs[1]])).magnitude())
    near = separation_deg < DECAY_FIT_DEG
    decay = least_squares(lambda length: shared_fraction * np.exp(-separation_deg[near] / length) - products[near],
                          [10.0], bounds=([0.5], [180.0]))
    stated = vision_view_correlation(rotations)[pairs]
    bands = [{"separation_deg": [low, high], "pairs": int(np.count_nonzero(band)),
              "measured": float(np.mean(products[band])), "stated": float(np.mean(stated[band]))}
             for low, high in BANDS_DEG for band in [(separation_deg >= low) & (separation_deg < high)]]
    return {"postures": len(errors), "frames_per_posture": frames,
            "mean_deg_mm": (errors.mean(axis=0) * scale).tolist(),
            "sd_deg_mm": (errors.std(axis=0, ddof=1) * scale).tolist(),
            "correlation": np.round(np.corrcoef(errors.T), 3).tolist(),
            "rotation_sd_given_centre_deg": np.degrees(np.sqrt(np.diag(given))).tolist(),
            "stated_variance_mean_square": float(np.mean(normalised ** 2)),
            "shared_by_small_turn": {f"{turn:g}_deg": value for turn, value in nearby.items()},
            "shared_fraction": shared_fraction, "correlation_length_deg": float(decay.x[0]),
            "shared_by_separation": bands}
