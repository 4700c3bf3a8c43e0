"""What the robot's sensors report, as the calibration's measurement models (no rclpy).

- **Vision.** The calibration reads the panel's markers with the free 6-DoF pose of
  :mod:`eye_vision.markers` (``fixed_centre=False``): the camera's pose relative to the panel,
  which the panel's printed layout fixes whatever the panel's pose in the head and the camera's
  mount in the eye. The estimator turns it into an eye orientation with the camera and panel it
  assumes (``R_head_eye = R_head_panel R_camera_panelᵀ R_eye_cameraᵀ``, the nominal ones), so with
  a real mount ``R_eye_camera exp(c^)`` and a real panel ``exp(q^) R_head_panel``, ``t_head_panel + d``
  it reports exactly ``exp(−q^) R exp((R_eye_camera c)^)`` and the camera's centre in the panel frame
  ``(exp(q^) R_head_panel)ᵀ (R t_eye_camera − t_head_panel − d)`` (:class:`VisionModel`). The
  fixed-centre estimator, which the vision node uses by default and which is more precise on a
  calibrated robot, is not used here: on a robot whose panel is 5 mm off, its view cannot be
  explained with the nominal panel at all (3–6 px RMS; the node then rejects every frame).
  Its error (``eye-calibrate vision-noise``, :mod:`eye_calibration.vision_noise`: the nominal robot at
  the posture set's 68 orientations, each the mean of 6 frames, noise 2 grey levels and 0.7 px blur as
  the plant node renders) is 0.008°, 0.031°, 0.031° about the eye's x, y, z and 0.16, 0.13, 0.09 mm in
  the camera's centre (:data:`VISION_POSE_SIGMA`). It is mostly a bias that depends on the view (the
  frames of one posture agree within 0.004°), so averaging a posture's frames does not shrink it:
  - it has a mean (:data:`VISION_POSE_MEAN`: 0.004° about y, 0.03–0.04 mm; the same within 0.03 mm on
    five perturbed robots, whose camera and panel are off), which the fit takes off;
  - postures near each other share part of it: 0.34 of it (each component over its σ) for views
    0.2–4° apart, decaying as ``exp(−Δ/9.6°)`` (:func:`vision_view_correlation`; about 0.2 for the
    posture set's pairs within 13°, nothing beyond 25°), so the fit whitens all postures together;
  - the rotation about y and z is 0.96 correlated with the centre along the panel's x and y (a turn
    of the camera and a shift across the view move the image almost alike; :mod:`eye_vision.markers`):
    given the centre, the rotation's error is 0.008° about every axis. The fit does not weigh by that
    coupling. Weighted by it, the fit trusts ``rotation − B·centre`` to 0.008°, which the other errors
    in the residual do not respect (they turn the eye and leave the centre: the encoders, the settled
    eye against the statics); measured on five perturbed robots, calibrations weighted by it landed
    worse beyond their postures and held the truth less often (eye_calibration/README.md). The
    variances alone (:data:`VISION_POSE_VARIANCE`) are the weights.
  The fit rescales them to its own residuals (:mod:`eye_calibration.fit`, variance components).
- **Encoders**: Present Position in whole pulses (4096 a turn): a uniform error of ±½ pulse,
  ``σ = pulse/√12`` (:data:`ENCODER_SIGMA_RAD`, 0.025°). The fit takes the spindle angles as measured
  and carries their error into the vision's residuals through the statics (the rest orientation's
  sensitivity to each spindle angle: 0.007–0.009° of eye rotation per axis, the median over a
  perturbed robot's calibration run). Beyond that, the settled eye rests 0.008° per axis from the
  statics at its window's spindle angles (:data:`SETTLED_ROTATION_SIGMA_RAD`; its causes not
  separated: the eye may creep within the extraction's tolerance, an encoder toggle in the window):
  measured at the truth on five perturbed robots' calibration runs, ``rotation − B·centre`` (what the
  vision's coupling leaves of its error, 0.008°) had 0.013–0.015° per axis, where the vision and the
  encoders give 0.011°). The transients' rows, rotation alone, use :data:`VISION_ROTATION_SIGMA_RAD`,
  measured with the encoders' effect inside: on a perturbed robot's calibration run (59 settled
  postures against the truth) RMS 0.019°, 0.034°, 0.030° about the eye's x, y, z.
- **Currents**: Present Current in units of 2.69 mA, and between current and tension the motor
  model's Coulomb friction (:mod:`eye_plant_sim.motor`). A servo at rest holds its load with a
  friction anywhere in its band ``±τc``; it sits at the band's limit against its last motion only
  if that motion was a real slide into the stop. The schedule makes it one: every motor enters
  every hold sliding from a known side (:mod:`eye_calibration.postures`, "Approach"). Then
  ``t = c·i − s·τc/r_s``, with ``s`` the sign of the spindle's last motion (+ winding in) and
  ``τc/r_s`` 1.3 N (0.02 N·m at the 15 mm spindle). Measured against the plant's tensions on a
  perturbed robot's calibration run (123 postures, 738 readings): ``c·i − t − s·τc/r_s`` has a
  standard deviation of 0.067 N and at most 0.16 N, the register's resolution (0.234 N a unit,
  0.068 N RMS), so :data:`CURRENT_TENSION_SIGMA_N` is 0.07 N with the approach known and
  ``τc/r_s`` when it is not. Without the approach (each posture reached by the ramp alone), the
  motors whose goal moved less than the band did not move, their friction stayed where earlier
  loads had left it, and the same comparison gave 0.57 N RMS with 5 % of readings 1.5–2.7 N off:
  every stiffness came out 8–16 N/m low (eye_calibration/README.md). With it, a motor can still
  rest with its friction on the other side (a reading 2 ``τc/r_s`` off, 37 σ; one of 546 fitted
  readings of a perturbed robot): the fit takes the approach of a reading more than ``τc/r_s``
  off as unknown (:meth:`eye_calibration.fit.StaticResiduals.release_approach`).
"""

from __future__ import annotations

import numpy as np

from eye_description.camera import CameraSpec, PanelSpec
from eye_description.description import EyeDescription
from eye_dynamixel_driver import units
from eye_plant_sim import so3

#: Standard deviations of the free-pose error per posture (module doc): rotation about the eye's x, y, z (rad),
#: camera centre along the panel's x, y, z (m).
VISION_POSE_SIGMA = np.concatenate([np.radians([0.0076, 0.0309, 0.0309]), [0.160e-3, 0.133e-3, 0.092e-3]])
#: Their mean, the estimator's bias, in the same order (module doc).
VISION_POSE_MEAN = np.concatenate([np.radians([-0.0003, -0.0041, -0.0021]), [-0.036e-3, -0.030e-3, 0.039e-3]])
#: Their variances, the fit's weights, in the same order (module doc: the rotation's coupling to the centre is
#: measured and left out of the weights).
VISION_POSE_VARIANCE = VISION_POSE_SIGMA ** 2
#: Fraction of the free-pose error that a posture shares with views near it, and the eye rotation over which
#: that share decays, ``exp(−Δ/ℓ)`` (deg): the error is a smooth function of the view besides its local part.
VISION_SHARED_FRACTION = 0.34
VISION_CORRELATION_DEG = 9.6
#: Standard deviation of the orientation alone, with the encoders' effect, rad, about the eye's x, y, z
#: (the transients' rows).
VISION_ROTATION_SIGMA_RAD = np.radians([0.019, 0.034, 0.030])
#: Standard deviation of a settled posture's eye orientation about the statics at its window's spindle angles, rad,
#: per axis, beyond the encoders' rounding (module doc).
SETTLED_ROTATION_SIGMA_RAD = np.radians(0.008)
#: Standard deviation of a spindle angle read from Present Position at rest, rad: ±½ pulse, uniform.
ENCODER_SIGMA_RAD = units.RAD_PER_PULSE / np.sqrt(12.0)


#: Standard deviation of a tension read from Present Current at rest with the approach known, N (module doc).
CURRENT_TENSION_SIGMA_N = 0.07


def friction_tension_n(description: EyeDescription) -> float:
    """The band of dry friction between current and tension at rest, ``τc / r_s`` (N)."""
    return description.motor.coulomb_friction_n_m / description.cables.spindle_radius_m


def current_tension_sigma_n(description: EyeDescription, approach: np.ndarray) -> np.ndarray:
    """Standard deviation of each tension read from Present Current (module doc), N, by approach sign."""
    return np.where(np.asarray(approach) != 0, CURRENT_TENSION_SIGMA_N, friction_tension_n(description))


def tension_from_current(description: EyeDescription, current_to_tension, current_a, approach) -> np.ndarray:
    """Tensions (N) of motors at rest from their currents: ``c·i − s·τc/r_s`` (module doc)."""
    return np.asarray(current_to_tension) * current_a - np.asarray(approach) * friction_tension_n(description)


class VisionModel:
    """The free-pose marker estimator's report for true eye orientations (module doc).

    ``camera`` and ``panel`` are those the estimator assumes (the nominal description). ``mean_error`` (6,),
    rotation (rad) and centre (m) as :data:`VISION_POSE_MEAN`, is the estimator's bias the report includes
    (none: the geometry alone).
    """

    def __init__(self, camera: CameraSpec, panel: PanelSpec, mean_error=None):
        self.camera, self.panel = camera, panel
        self.mean_error = np.zeros(6) if mean_error is None else np.asarray(mean_error, dtype=float)
        self._bias_rotation = so3.exp(self.mean_error[:3])

    def predict(self, rotations: np.ndarray, mount_rotation, panel_rotation, panel_position):
        """Reported orientations (P, 3, 3) and camera centres in the panel frame (P, 3), m, for eye
        orientations (P, 3, 3), the mount's rotation vector ``c`` (optical frame), the panel's rotation
        vector ``q`` and move ``d`` (head frame)."""
        rotations = np.asarray(rotations, dtype=float)
        mount = so3.exp(self.camera.R_eye_camera @ np.asarray(mount_rotation, dtype=float))
        turn = so3.exp(np.asarray(panel_rotation, dtype=float))
        reported = turn.T @ rotations @ mount @ self._bias_rotation
        R_head_panel = turn @ self.panel.R_head_panel
        centre = rotations @ self.camera.t_eye_camera - self.panel.t_head_panel - np.asarray(panel_position, dtype=float)
        return reported, centre @ R_head_panel + self.mean_error[3:]


    def true_orientation(self, reported: np.ndarray, calibration) -> np.ndarray:
        """The eye orientations (P, 3, 3) that :meth:`predict` reports as ``reported`` under ``calibration``'s
        camera mount and panel rotation (its inverse)."""
        mount = so3.exp(self.camera.R_eye_camera @ np.asarray(calibration.value("camera.mount_rotation"), dtype=float))
        turn = so3.exp(np.asarray(calibration.value("panel.rotation_correction"), dtype=float))
        return turn @ np.asarray(reported, dtype=float) @ self._bias_rotation.T @ mount.T


def vision_view_correlation(rotations: np.ndarray) -> np.ndarray:
    """Correlation (P, P) of the free-pose errors of postures at eye orientations (P, 3, 3): ``1`` on the
    diagonal, ``a exp(−Δ/ℓ)`` between two postures ``Δ`` apart (:data:`VISION_SHARED_FRACTION`,
    :data:`VISION_CORRELATION_DEG`; module doc)."""
    rotations = np.asarray(rotations, dtype=float)
    cosine = np.clip((np.einsum("pij,qij->pq", rotations, rotations) - 1.0) / 2.0, -1.0, 1.0)   # tr(R_pᵀ R_q)
    shared = VISION_SHARED_FRACTION * np.exp(-np.degrees(np.arccos(cosine)) / VISION_CORRELATION_DEG)
    return shared + (1.0 - VISION_SHARED_FRACTION) * np.eye(len(rotations))


def camera_in_panel(R_camera_panel: np.ndarray, t_camera_panel: np.ndarray) -> np.ndarray:
    """The camera's centre in the panel frame from a panel pose in the camera (solvePnP's), m."""
    return -np.asarray(R_camera_panel).T @ np.asarray(t_camera_panel)
