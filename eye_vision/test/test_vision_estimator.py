"""The estimator node's core without ROS: CameraInfo validation and the fusion of line and markers, on
frames of the synthetic eye camera (noise 5 grey levels, 1 px blur)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from eye_description.camera import load_camera_and_panel
from eye_description.frames import from_gaze_angles
from eye_plant_sim.eye_camera import EyeCamera
from eye_vision.estimator import CameraInfoError, EyeCameraEstimator

SETTINGS = dict(hough_bin=math.radians(0.5), max_tilt=math.radians(35.0), min_markers=2, fixed_centre=True)


@pytest.fixture(scope="module")
def description():
    return load_camera_and_panel()


@pytest.fixture(scope="module")
def frames(description):
    """Frames at primary gaze with 0 and 2 deg of torsion."""
    camera = EyeCamera(*description, noise_sigma=5.0, blur_px=1.0, seed=5)
    return [camera.render(from_gaze_angles(0.0, 0.0, math.radians(t))) for t in (0.0, 2.0)]


def _camera_info(camera, **changes):
    info = dict(k=camera.camera_matrix.ravel().tolist(), d=camera.distortion.tolist(), distortion_model="plumb_bob",
                width=camera.width, height=camera.height)
    return {**info, **changes}


def test_camera_info_is_validated_and_only_a_change_rebuilds_the_marker_pose(description):
    camera, panel = description
    estimator = EyeCameraEstimator(camera, panel, **SETTINGS)
    markers = estimator.markers
    assert estimator.set_camera_info(**_camera_info(camera)) is False and estimator.markers is markers
    for bad, why in ((dict(k=[0.0] * 9), "not a camera matrix"), (dict(distortion_model="fisheye"), "not supported"),
                     (dict(d=[0.0] * 6), "6 coefficients"), (dict(d=[math.nan] * 5), "non-finite")):
        with pytest.raises(CameraInfoError, match=why):
            estimator.set_camera_info(**_camera_info(camera, **bad))
        assert estimator.markers is markers                   # the intrinsics in use stay
    assert estimator.set_camera_info(**_camera_info(camera, width=320, height=240)) is True
    assert estimator.intrinsics.size == (320, 240) and estimator.markers is not markers
    assert estimator.set_camera_info(**_camera_info(camera, d=[])) is True       # no distortion: zeros
    np.testing.assert_array_equal(estimator.intrinsics.distortion, np.zeros(5))


def test_markers_give_the_orientation_and_the_line_the_torsion_from_the_first_frame(description, frames):
    estimator = EyeCameraEstimator(*description, **SETTINGS)
    first, second = (estimator.estimate(frame) for frame in frames)
    assert first.torsion_rad == 0.0                           # alpha0 captured from the first frame with a line
    assert math.degrees(second.torsion_rad) == pytest.approx(2.0, abs=0.05)
    assert second.orientation_source == "markers" and second.size_mismatch == ""
    truth = from_gaze_angles(0.0, 0.0, math.radians(2.0))
    assert math.degrees((truth.inv() * second.orientation).magnitude()) < 0.05
    estimator.set_reference(None)                             # re-captured from the next frame
    assert estimator.estimate(frames[1]).torsion_rad == 0.0


def test_without_a_marker_pose_the_line_gives_rx_beta_only_when_asked(description, frames):
    camera, panel = description
    for from_line in (False, True):
        estimator = EyeCameraEstimator(camera, panel, **SETTINGS, orientation_from_line=from_line,
                                       reference_angle=None)
        estimator.estimate(frames[0])
        estimator.set_camera_info(**_camera_info(camera, width=camera.width // 2))  # frames no longer match
        estimate = estimator.estimate(frames[1])
        assert estimate.markers is None and "no marker pose" in estimate.size_mismatch
        assert math.degrees(estimate.torsion_rad) == pytest.approx(2.0, abs=0.05)
        if from_line:
            assert estimate.orientation_source == "line"
            expected = Rotation.from_rotvec([estimate.torsion_rad, 0.0, 0.0])
            assert (expected.inv() * estimate.orientation).magnitude() < 1e-12
        else:
            assert estimate.orientation is None and estimate.orientation_source is None
