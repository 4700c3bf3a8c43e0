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
  Its noise (:data:`VISION_ROTATION_SIGMA_RAD`, :data:`VISION_POSITION_SIGMA_M`) is mostly a bias
  that depends on the posture (the frames of one posture agree within 0.004°), so averaging a
  posture's frames does not shrink it, and the fit uses it per posture. Measured against the truth
  of a perturbed robot's calibration run (59 settled postures, each the mean of 6–7 frames, noise 2
  grey levels and 0.7 px blur as the plant node renders; it includes the encoders' rounding of
  the spindle angles the fit takes as exact): RMS 0.019°, 0.034°, 0.030° about the eye's x, y, z
  axes, and 0.14 mm in position (on 40 single frames of the nominal robot over the workspace:
  0.011°, 0.031°, 0.026° and 0.12–0.16 mm). The fit rescales them to its own residuals
  (:mod:`eye_calibration.fit`, variance components).
- **Encoders**: Present Position in whole pulses (4096 a turn): a uniform error of ±½ pulse,
  ``σ = pulse/√12`` (0.025°), which the fit takes as exact (its effect is inside the vision's figures above).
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
  every stiffness came out 8–16 N/m low (eye_calibration/README.md).
"""

from __future__ import annotations

import numpy as np

from eye_description.camera import CameraSpec, PanelSpec
from eye_description.description import EyeDescription
from eye_plant_sim import so3

#: Standard deviation of the free-pose marker orientation per posture, rad, about the eye's x, y, z axes.
VISION_ROTATION_SIGMA_RAD = np.radians([0.019, 0.034, 0.030])
#: Standard deviation of the camera's centre in the panel frame per posture, m (each axis).
VISION_POSITION_SIGMA_M = 0.16e-3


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

    ``camera`` and ``panel`` are those the estimator assumes (the nominal description).
    """

    def __init__(self, camera: CameraSpec, panel: PanelSpec):
        self.camera, self.panel = camera, panel

    def predict(self, rotations: np.ndarray, mount_rotation, panel_rotation, panel_position):
        """Reported orientations (P, 3, 3) and camera centres in the panel frame (P, 3), m, for eye
        orientations (P, 3, 3), the mount's rotation vector ``c`` (optical frame), the panel's rotation
        vector ``q`` and move ``d`` (head frame)."""
        rotations = np.asarray(rotations, dtype=float)
        mount = so3.exp(self.camera.R_eye_camera @ np.asarray(mount_rotation, dtype=float))
        turn = so3.exp(np.asarray(panel_rotation, dtype=float))
        reported = turn.T @ rotations @ mount
        R_head_panel = turn @ self.panel.R_head_panel
        centre = rotations @ self.camera.t_eye_camera - self.panel.t_head_panel - np.asarray(panel_position, dtype=float)
        return reported, centre @ R_head_panel


    def true_orientation(self, reported: np.ndarray, calibration) -> np.ndarray:
        """The eye orientations (P, 3, 3) that :meth:`predict` reports as ``reported`` under ``calibration``'s
        camera mount and panel rotation (its inverse)."""
        mount = so3.exp(self.camera.R_eye_camera @ np.asarray(calibration.value("camera.mount_rotation"), dtype=float))
        turn = so3.exp(np.asarray(calibration.value("panel.rotation_correction"), dtype=float))
        return turn @ np.asarray(reported, dtype=float) @ mount.T


def camera_in_panel(R_camera_panel: np.ndarray, t_camera_panel: np.ndarray) -> np.ndarray:
    """The camera's centre in the panel frame from a panel pose in the camera (solvePnP's), m."""
    return -np.asarray(R_camera_panel).T @ np.asarray(t_camera_panel)
