"""The synthetic eye camera: what the camera inside the eyeball sees of the calibration panel.

Rendering is by inverse mapping, vectorised: every (sub)pixel's ray, fixed in the camera's optical
frame, is turned into the panel's frame for the eye orientation, intersected with the panel plane, and
the panel's reflectance is sampled there (bilinear). For an ideal pinhole that mapping is a homography
and one ``cv2.warpPerspective`` does it; with lens distortion each precomputed ray is intersected and
sampled with ``cv2.remap``. The panel texture is rasterised once with exact area coverage for the
markers' cells and the painted line, so edges sit where the description puts them to a small
fraction of a texel. Each pixel averages ``supersample`` x
``supersample`` rays (box anti-aliasing, like a sensor's fill factor of 1). Then the optics and the
sensor: Gaussian blur of ``blur_px`` (sigma, px), gain ``exposure`` (1 maps white paper to
``255 * paper_reflectance``), Gaussian read noise of ``noise_sigma`` grey levels, 8-bit quantisation.

Geometry (frames.py): the eye rotates about the head origin; ``R_head_eye`` is the given rotation;
the camera sits at ``t_eye_camera`` with ``R_eye_camera``, so
``R_head_camera = R_head_eye R_eye_camera`` and ``t_head_camera = R_head_eye t_eye_camera``.
Lens distortion (plumb_bob) is applied by undistorting the pixel grid once (``cv2.undistortPoints``,
iterated to 1e-10) into the normalised rays that the distorted pixels see.

No rclpy here: the plant node wraps :meth:`EyeCamera.render` and :meth:`EyeCamera.camera_info`
into ``sensor_msgs/Image`` and ``sensor_msgs/CameraInfo``.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from eye_description.camera import CameraSpec, PanelSpec
from eye_description.frames import CAMERA_OPTICAL_FRAME

ENCODINGS = ("mono8", "rgb8")


def _interval_coverage(edges: np.ndarray, first_texel: int, n_texels: int, texel: float) -> np.ndarray:
    """Fraction of each texel covered by each interval ``[edges[k], edges[k+1]]``, shape (K, n_texels).

    Texel ``j`` spans ``[(first_texel + j) * texel, (first_texel + j + 1) * texel]`` (m).
    """
    lo = (first_texel + np.arange(n_texels)) * texel
    hi = lo + texel
    overlap = np.minimum(edges[1:, None], hi[None, :]) - np.maximum(edges[:-1, None], lo[None, :])
    return np.clip(overlap / texel, 0.0, 1.0)


def panel_texture(panel: PanelSpec, texel: float) -> np.ndarray:
    """The panel's reflectance, float32 (rows top to bottom, columns left to right as seen from the eye).

    Texel (row r, column c) covers panel x in ``[-W/2 + c t, -W/2 + (c+1) t]`` and y in
    ``[H/2 - (r+1) t, H/2 - r t]``. Marker cells are rasterised with exact area coverage (separable
    interval overlaps); the painted line with the clipped signed distance of each texel's centre,
    exact for an axis-aligned line and within a small fraction of a texel otherwise.
    """
    width, height = panel.size
    n_cols, n_rows = int(math.ceil(width / texel - 1e-9)), int(math.ceil(height / texel - 1e-9))
    blackness = np.zeros((n_rows, n_cols), dtype=np.float64)
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, panel.marker_dictionary))
    n_cells = dictionary.markerSize + 2  # one black border cell each side
    for marker_id, (cx, cy) in zip(panel.marker_ids, panel.marker_centers):
        bits = cv2.aruco.generateImageMarker(dictionary, int(marker_id), n_cells, borderBits=1)
        black = (bits < 128).astype(np.float64)          # rows top to bottom
        # Distances measured from the panel's left edge (x) and top edge (y, downward), in m.
        left, top = cx - 0.5 * panel.marker_side + 0.5 * width, 0.5 * height - (cy + 0.5 * panel.marker_side)
        edges_x = left + np.linspace(0.0, panel.marker_side, n_cells + 1)
        edges_y = top + np.linspace(0.0, panel.marker_side, n_cells + 1)
        c0, c1 = int(math.floor(edges_x[0] / texel)), int(math.ceil(edges_x[-1] / texel))
        r0, r1 = int(math.floor(edges_y[0] / texel)), int(math.ceil(edges_y[-1] / texel))
        cover_x = _interval_coverage(edges_x, c0, c1 - c0, texel)
        cover_y = _interval_coverage(edges_y, r0, r1 - r0, texel)
        blackness[r0:r1, c0:c1] += cover_y.T @ black @ cover_x
    # The painted line: signed distances of texel centres across and along it.
    x = -0.5 * width + (np.arange(n_cols) + 0.5) * texel
    y = 0.5 * height - (np.arange(n_rows) + 0.5) * texel
    direction = panel.line_direction_panel
    dx = x[None, :] - panel.line_center_x
    dy = y[:, None]
    along = dx * direction[0] + dy * direction[1]
    across = dx * direction[1] - dy * direction[0]
    cover_across = np.clip((0.5 * panel.line_width - np.abs(across)) / texel + 0.5, 0.0, 1.0)
    cover_along = np.clip((0.5 * panel.line_length - np.abs(along)) / texel + 0.5, 0.0, 1.0)
    blackness += cover_across * cover_along
    blackness = np.clip(blackness, 0.0, 1.0)
    paper, ink = panel.paper_reflectance, panel.ink_reflectance
    return (paper - (paper - ink) * blackness).astype(np.float32)


class EyeCamera:
    """Renders the eye camera's image of the panel for an eye orientation (scipy Rotation, eye in head).

    ``noise_sigma``: Gaussian sensor noise, grey levels (std). ``blur_px``: Gaussian optical blur, sigma
    in px (0: none). ``exposure``: gain, 1 maps white paper to 255 * its reflectance. ``encoding``:
    "mono8" or "rgb8" (grey replicated). ``seed``: for the noise. ``supersample``: rays per pixel
    side. ``texel``: panel texture resolution, m (0.25 mm is about half a pixel at 0.25 m).

    An ideal pinhole renders by one homography warp, a distorted camera by a per-ray remap (several
    times dearer); the cost per frame is measured by ``eye-torsion bench`` (``fps_render``) and
    given in the eye_plant_sim README, "Measured".
    """

    def __init__(self, camera: CameraSpec, panel: PanelSpec, *, noise_sigma: float = 0.0,
                 blur_px: float = 0.0, exposure: float = 1.0, encoding: str = "mono8",
                 seed: int | None = None, supersample: int = 3, texel: float = 0.25e-3):
        if encoding not in ENCODINGS:
            raise ValueError(f"encoding must be one of {ENCODINGS}, got {encoding!r}")
        for name, value in (("noise_sigma", noise_sigma), ("blur_px", blur_px), ("exposure", exposure)):
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        if int(supersample) != supersample or supersample < 1:
            raise ValueError(f"supersample must be a positive integer, got {supersample!r}")
        if not (texel > 0.0):
            raise ValueError(f"texel must be > 0, got {texel!r}")
        self.camera, self.panel = camera, panel
        self.noise_sigma, self.blur_px, self.exposure = float(noise_sigma), float(blur_px), float(exposure)
        self.encoding, self.supersample, self.texel = encoding, int(supersample), float(texel)
        self._rng = np.random.default_rng(seed)
        self._texture = panel_texture(panel, self.texel)
        # Distorted cameras render by per-ray remap; an ideal pinhole by one homography warp.
        self._rays = self._optical_rays() if camera.has_distortion else None

    def _optical_rays(self) -> np.ndarray:
        """Unit-z rays (x/z, y/z, 1) in the optical frame for every subpixel, shape (H*s, W*s, 3), float32."""
        s, cam = self.supersample, self.camera
        offsets = (np.arange(s) + 0.5) / s - 0.5
        u = (np.arange(cam.width)[:, None] + offsets[None, :]).ravel()
        v = (np.arange(cam.height)[:, None] + offsets[None, :]).ravel()
        uu, vv = np.meshgrid(u, v)
        pixels = np.stack([uu.ravel(), vv.ravel()], axis=-1).reshape(-1, 1, 2)
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10)
        normalised = cv2.undistortPoints(pixels, cam.camera_matrix, cam.distortion, None, None, None,
                                         criteria).reshape(-1, 2)
        rays = np.column_stack([normalised, np.ones(len(normalised))])
        return rays.reshape(cam.height * s, cam.width * s, 3).astype(np.float32)

    def camera_pose_head(self, rotation: Rotation) -> tuple[np.ndarray, np.ndarray]:
        """``(R_head_camera, t_head_camera)`` for the eye orientation ``rotation`` (eye in head)."""
        R_head_eye = rotation.as_matrix()
        return R_head_eye @ self.camera.R_eye_camera, R_head_eye @ self.camera.t_eye_camera

    def project(self, rotation: Rotation, points_head) -> np.ndarray:
        """Pixel coordinates (N, 2) of head-frame points, with the camera's distortion (OpenCV model)."""
        R_head_camera, t_head_camera = self.camera_pose_head(rotation)
        R_camera_head = R_head_camera.T
        rvec = Rotation.from_matrix(R_camera_head).as_rotvec()
        tvec = -R_camera_head @ t_head_camera
        points = np.asarray(points_head, dtype=np.float64).reshape(-1, 1, 3)
        pixels, _ = cv2.projectPoints(points, rvec, tvec, self.camera.camera_matrix, self.camera.distortion)
        return pixels.reshape(-1, 2)

    def radiance(self, rotation: Rotation) -> np.ndarray:
        """The noiseless, unblurred image in units of reflectance (float32, H x W), before the sensor."""
        if not isinstance(rotation, Rotation) or not rotation.single:
            raise ValueError("rotation must be a single scipy Rotation (eye in head)")
        panel = self.panel
        R_head_camera, t_head_camera = self.camera_pose_head(rotation)
        R_panel_camera = panel.R_head_panel.T @ R_head_camera
        centre = panel.R_head_panel.T @ (t_head_camera - panel.t_head_panel)   # camera in the panel frame
        # Panel (x, y) to texture coordinates; texel centres sit at integer coordinates.
        to_texture = np.array([[1.0 / self.texel, 0.0, 0.5 * panel.size[0] / self.texel - 0.5],
                               [0.0, -1.0 / self.texel, 0.5 * panel.size[1] / self.texel - 0.5],
                               [0.0, 0.0, 1.0]])
        background = float(panel.background_reflectance)
        if self._rays is None:
            fine = self._warp_pinhole(R_panel_camera, centre, to_texture, background)
        else:
            rays = self._rays @ R_panel_camera.T.astype(np.float32)
            with np.errstate(divide="ignore", invalid="ignore"):
                distance = -centre[2] / rays[..., 2]
            hits = distance > 0.0
            x = centre[0] + distance * rays[..., 0]
            y = centre[1] + distance * rays[..., 1]
            map_x = np.where(hits, to_texture[0, 0] * x + to_texture[0, 2], -1e6).astype(np.float32)
            map_y = np.where(hits, to_texture[1, 1] * y + to_texture[1, 2], -1e6).astype(np.float32)
            fine = cv2.remap(self._texture, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                             borderValue=background)
        if self.supersample == 1:
            return fine
        return cv2.resize(fine, (self.camera.width, self.camera.height), interpolation=cv2.INTER_AREA)

    def _warp_pinhole(self, R_panel_camera: np.ndarray, centre: np.ndarray, to_texture: np.ndarray,
                      background: float) -> np.ndarray:
        """Without distortion, subpixel -> panel is a homography: one ``cv2.warpPerspective``.

        A normalised ray ``d`` meets the panel plane (z = 0 in its frame) at ``c + s R d`` with
        ``s = -c_z / (R d)_z``, i.e. ``[X w, Y w, w] = G R d`` with ``G = [[-c_z, 0, c_x], [0, -c_z, c_y],
        [0, 0, 1]]`` (derived here). Rays with ``(R d)_z >= 0`` point away from the panel; they see the
        background, found from that linear function of the pixel coordinates.
        """
        s, k = self.supersample, self.camera.camera_matrix
        # Subpixel (u_s, v_s) -> full-resolution pixel ((u_s + 0.5)/s - 0.5) -> normalised ray.
        to_ray = np.array([[1.0 / (s * k[0, 0]), 0.0, (0.5 / s - 0.5 - k[0, 2]) / k[0, 0]],
                           [0.0, 1.0 / (s * k[1, 1]), (0.5 / s - 0.5 - k[1, 2]) / k[1, 1]],
                           [0.0, 0.0, 1.0]])
        towards_panel = R_panel_camera @ to_ray            # its last row: (R d)_z as a function of (u_s, v_s)
        plane = np.array([[-centre[2], 0.0, centre[0]], [0.0, -centre[2], centre[1]], [0.0, 0.0, 1.0]])
        homography = to_texture @ plane @ towards_panel
        size = (self.camera.width * s, self.camera.height * s)
        fine = cv2.warpPerspective(self._texture, homography, size, flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                   borderMode=cv2.BORDER_CONSTANT, borderValue=background)
        corners = np.array([[0, 0, 1], [size[0] - 1, 0, 1], [0, size[1] - 1, 1], [size[0] - 1, size[1] - 1, 1]])
        if np.any(corners @ towards_panel[2] >= 0.0):
            u, v = np.meshgrid(np.arange(size[0]), np.arange(size[1]))
            away = towards_panel[2, 0] * u + towards_panel[2, 1] * v + towards_panel[2, 2] >= 0.0
            fine[away] = background
        return fine

    def render(self, rotation: Rotation) -> np.ndarray:
        """The image for eye orientation ``rotation``: uint8, (H, W) for mono8 or (H, W, 3) for rgb8."""
        grey = self.radiance(rotation) * np.float32(255.0 * self.exposure)
        if self.blur_px > 0.0:
            grey = cv2.GaussianBlur(grey, (0, 0), self.blur_px, borderType=cv2.BORDER_REPLICATE)
        if self.noise_sigma > 0.0:
            grey += np.float32(self.noise_sigma) * self._rng.standard_normal(grey.shape, dtype=np.float32)
        image = np.clip(np.rint(grey), 0, 255).astype(np.uint8)
        return np.repeat(image[..., None], 3, axis=-1) if self.encoding == "rgb8" else image

    def camera_info(self) -> dict:
        """The ``sensor_msgs/CameraInfo`` content for this camera (the images are not rectified).

        ``p`` is ``[K | 0]``: a monocular camera whose rectified image keeps the intrinsics K.
        """
        k = self.camera.camera_matrix
        projection = np.hstack([k, np.zeros((3, 1))])
        return {
            "frame_id": CAMERA_OPTICAL_FRAME,
            "width": self.camera.width,
            "height": self.camera.height,
            "distortion_model": self.camera.distortion_model,
            "d": [float(value) for value in self.camera.distortion],
            "k": [float(value) for value in k.ravel()],
            "r": [float(value) for value in np.eye(3).ravel()],
            "p": [float(value) for value in projection.ravel()],
        }
