"""One eye-camera frame → torsion and orientation: the ``torsion_estimator`` node's core (no rclpy).

:class:`EyeCameraEstimator` holds the painted-line tracker (:class:`~eye_vision.line.LineTorsion`,
paper 000 §II: ``beta = alpha - alpha0``), the marker pose (:class:`~eye_vision.markers.MarkerOrientation`)
and the intrinsics in use, and fuses them in :meth:`EyeCameraEstimator.estimate`:

- the torsion comes from the line when one is found;
- the orientation comes from the markers when the frame has the intrinsics' size and enough
  markers are seen; otherwise, with ``orientation_from_line``, it is the torsion-only ``Rx(beta)``
  of the line (valid at primary position only: at oblique gaze the line's image tilts by
  perspective too, see :mod:`eye_vision.line`).

:meth:`EyeCameraEstimator.set_camera_info` validates a CameraInfo's contents (a camera matrix, a
supported distortion model, a usable coefficient count) and raises :class:`CameraInfoError`,
naming what is wrong, for anything else; the intrinsics in use then stay.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from eye_description.camera import CameraSpec, PanelSpec

from .line import LineEstimate, LineTorsion, painted_line_detector
from .markers import MarkerEstimate, MarkerOrientation

#: CameraInfo distortion models whose coefficients OpenCV takes as they are.
DISTORTION_MODELS = ("plumb_bob", "rational_polynomial")
#: Distortion coefficient counts OpenCV accepts.
_DISTORTION_COUNTS = (4, 5, 8, 12, 14)


class CameraInfoError(ValueError):
    """A CameraInfo that cannot be used for the marker pose (the message says why)."""

    reason = "camera_info"


@dataclass(frozen=True)
class Intrinsics:
    """The camera model in use: K (3, 3), distortion coefficients and the image size (width, height) px."""

    camera_matrix: np.ndarray
    distortion: np.ndarray
    size: tuple[int, int]

    @classmethod
    def from_camera_info(cls, k, d, distortion_model: str, width: int, height: int) -> "Intrinsics":
        """From a CameraInfo's ``k`` (9), ``d``, ``distortion_model``, ``width`` and ``height``;
        :class:`CameraInfoError` if K is no camera matrix (e.g. an uncalibrated driver's all zeros) or
        the distortion is not usable."""
        camera_matrix = np.array(k, dtype=float).reshape(3, 3)
        if not (np.all(np.isfinite(camera_matrix)) and camera_matrix[0, 0] > 0 and camera_matrix[1, 1] > 0
                and camera_matrix[2, 2] == 1.0):
            raise CameraInfoError(f"CameraInfo K is not a camera matrix: {list(k)}")
        if distortion_model not in DISTORTION_MODELS and len(d) > 0:
            raise CameraInfoError(f"CameraInfo distortion model {distortion_model!r} is not supported "
                                  f"({', '.join(DISTORTION_MODELS)})")
        distortion = np.array(d, dtype=float) if len(d) else np.zeros(5)
        if len(distortion) not in _DISTORTION_COUNTS or not np.all(np.isfinite(distortion)):
            raise CameraInfoError(f"CameraInfo D has {len(distortion)} coefficients or non-finite ones")
        return cls(camera_matrix, distortion, (int(width), int(height)))

    def same_as(self, other: "Intrinsics") -> bool:
        return (self.size == other.size and np.array_equal(self.camera_matrix, other.camera_matrix)
                and np.array_equal(self.distortion, other.distortion))


@dataclass(frozen=True)
class FrameEstimate:
    """What one frame gave: the line and its torsion (rad), the marker pose, and the orientation to publish.

    ``orientation`` is the markers' (``orientation_source`` "markers"), the line's ``Rx(beta)``
    ("line") or None; ``size_mismatch`` says why no marker pose was tried (the frame's size differs
    from the intrinsics'), else it is empty.
    """

    line: LineEstimate | None
    torsion_rad: float | None
    markers: MarkerEstimate | None
    orientation: Rotation | None
    orientation_source: str | None
    size_mismatch: str = ""


class EyeCameraEstimator:
    """The line tracker, the marker pose and their fusion for one camera and panel (module doc).

    Angles in rad: ``hough_bin`` and ``max_tilt`` of the line detector, ``reference_angle`` alpha0
    (None: captured from the first frame with a line).
    """

    def __init__(self, camera: CameraSpec, panel: PanelSpec, *, hough_bin: float, max_tilt: float,
                 reference_angle: float | None = None, min_markers: int = 2, fixed_centre: bool = True,
                 orientation_from_line: bool = False):
        self.camera, self.panel = camera, panel
        self.intrinsics = Intrinsics(camera.camera_matrix, camera.distortion, (camera.width, camera.height))
        self.line = LineTorsion(painted_line_detector(camera, panel, hough_bin=hough_bin, max_tilt=max_tilt),
                                reference_angle)
        self.min_markers, self.fixed_centre = min_markers, fixed_centre
        self.orientation_from_line = orientation_from_line
        self.markers = self._marker_pose()

    def _marker_pose(self) -> MarkerOrientation:
        return MarkerOrientation(self.intrinsics.camera_matrix, self.intrinsics.distortion, self.panel,
                                 self.camera.R_eye_camera, self.camera.t_eye_camera, min_markers=self.min_markers,
                                 fixed_centre=self.fixed_centre)

    def configure(self, *, hough_bin: float, max_tilt: float, min_markers: int, fixed_centre: bool,
                  orientation_from_line: bool) -> None:
        """New detector and marker settings; a captured alpha0 stays (:meth:`set_reference` changes it)."""
        self.line.detector = painted_line_detector(self.camera, self.panel, hough_bin=hough_bin, max_tilt=max_tilt)
        self.min_markers, self.fixed_centre = min_markers, fixed_centre
        self.orientation_from_line = orientation_from_line
        self.markers = self._marker_pose()

    def set_reference(self, reference_angle: float | None) -> None:
        """alpha0 (rad), or None to capture it from the next frame with a line."""
        self.line.reset(reference_angle)

    def set_camera_info(self, k, d, distortion_model: str, width: int, height: int) -> bool:
        """Use a CameraInfo's intrinsics (:meth:`Intrinsics.from_camera_info`); True if they changed."""
        intrinsics = Intrinsics.from_camera_info(k, d, distortion_model, width, height)
        if intrinsics.same_as(self.intrinsics):
            return False
        self.intrinsics = intrinsics
        self.markers = self._marker_pose()
        return True

    def estimate(self, grey: np.ndarray) -> FrameEstimate:
        """Torsion and orientation of one grey frame (rows × columns), fused as the module doc says."""
        line, torsion = self.line.measure(grey)
        height, width = grey.shape[:2]
        markers, mismatch = None, ""
        if (width, height) != self.intrinsics.size:
            mismatch = (f"image is {width}x{height} but the intrinsics are for "
                        f"{self.intrinsics.size[0]}x{self.intrinsics.size[1]}: no marker pose")
        else:
            markers = self.markers.estimate(grey)
        if markers is not None:
            return FrameEstimate(line, torsion, markers, markers.rotation, "markers", mismatch)
        if line is not None and self.orientation_from_line:
            return FrameEstimate(line, torsion, None, Rotation.from_rotvec([torsion, 0.0, 0.0]), "line", mismatch)
        return FrameEstimate(line, torsion, None, None, None, mismatch)
