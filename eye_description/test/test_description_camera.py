"""The eye camera and calibration panel description: geometry, provenance and validation."""

import math

import numpy as np
import pytest

from eye_description.camera import default_camera_file, load_camera_and_panel
from eye_description.fields import DescriptionError
from eye_description.frames import R_EYE_FROM_CAMERA_OPTICAL


@pytest.fixture(scope="module")
def camera_and_panel():
    return load_camera_and_panel()


def test_every_value_has_a_source(camera_and_panel):
    camera, panel = camera_and_panel
    provenance = camera.provenance
    assert provenance is panel.provenance
    for path in ("camera.focal_length", "camera.distortion_model", "camera.mount.translation",
                 "panel.position", "panel.line.width", "panel.markers.dictionary"):
        assert provenance[path].source
    assert all(entry.source.strip() for entry in provenance.values())


def test_camera_is_a_vga_pinhole_inside_the_eyeball_on_the_line_of_sight(camera_and_panel):
    camera, _ = camera_and_panel
    assert (camera.width, camera.height) == (640, 480)
    horizontal, vertical = camera.field_of_view
    assert math.degrees(horizontal) == pytest.approx(60.0, abs=0.01)
    assert math.degrees(vertical) == pytest.approx(2 * math.degrees(math.atan(240 / 554.2563)), abs=1e-6)
    np.testing.assert_allclose(camera.R_eye_camera, R_EYE_FROM_CAMERA_OPTICAL)
    # Paper 003: an 8 cm eyeball, so the camera lies within its 4 cm radius, on the eye's x axis.
    assert 0.0 < camera.t_eye_camera[0] < 0.04
    assert camera.t_eye_camera[1:] == pytest.approx([0.0, 0.0])
    assert camera.distortion_model == "plumb_bob" and not camera.has_distortion


def test_panel_faces_the_eye_with_a_vertical_line_through_the_straight_ahead_point(camera_and_panel):
    _, panel = camera_and_panel
    np.testing.assert_allclose(panel.normal_head, [-1.0, 0.0, 0.0], atol=1e-12)
    # Panel x is to the eye's right (head -y), panel y is up (head +z).
    np.testing.assert_allclose(panel.panel_to_head([[0.1, 0.2, 0.0]]), [[0.25, -0.1, 0.2]], atol=1e-12)
    ends = panel.panel_to_head(panel.line_endpoints_panel())
    np.testing.assert_allclose(ends[:, :2], [[0.25, 0.0], [0.25, 0.0]], atol=1e-12)
    assert ends[1, 2] - ends[0, 2] == pytest.approx(panel.line_length)


def test_markers_are_unique_inside_the_panel_and_clear_of_the_line(camera_and_panel):
    _, panel = camera_and_panel
    corners = panel.marker_corners_panel()
    assert len(np.unique(panel.marker_ids)) == len(panel.marker_ids) == len(corners) > 100
    half = 0.5 * panel.size
    assert np.all(np.abs(corners[..., 0]) <= half[0] + 1e-12) and np.all(np.abs(corners[..., 1]) <= half[1] + 1e-12)
    assert np.all(np.abs(corners[..., 0] - panel.line_center_x) >= 0.05 - 1e-12)
    # ArUco order: top-left, top-right, bottom-right, bottom-left, seen from the front (y up).
    side = corners[:, 1] - corners[:, 0]
    down = corners[:, 3] - corners[:, 0]
    np.testing.assert_allclose(side[:, :2], np.tile([panel.marker_side, 0.0], (len(corners), 1)), atol=1e-12)
    np.testing.assert_allclose(down[:, :2], np.tile([0.0, -panel.marker_side], (len(corners), 1)), atol=1e-12)
    # No two markers overlap.
    centres = panel.marker_centers
    gaps = np.abs(centres[:, None, :] - centres[None, :, :]).max(axis=-1) + np.eye(len(centres))
    assert gaps.min() >= panel.marker_side


def test_panel_stays_in_view_over_30_degrees_of_rotation(camera_and_panel):
    """At +-30 deg horizontal and vertical the line of sight meets the panel with room for markers around."""
    from eye_description.frames import from_gaze_angles, gaze_direction

    camera, panel = camera_and_panel
    angles = np.radians([(h, v) for h in (-30, 0, 30) for v in (-30, 0, 30)])
    rotations = from_gaze_angles(angles[:, 0], angles[:, 1])
    origins = rotations.apply(np.array(camera.t_eye_camera))
    directions = gaze_direction(rotations)
    normal = panel.normal_head
    distance = ((panel.t_head_panel - origins) @ normal) / (directions @ normal)
    assert np.all(distance > 0)
    hits = (origins + distance[:, None] * directions - panel.t_head_panel) @ panel.R_head_panel
    # Half the image's height (the smaller field) at 0.25 m is about 0.11 m: markers fill the view.
    assert np.all(0.5 * panel.size - np.abs(hits[:, :2]) > 0.1)


@pytest.mark.parametrize("change, field", [
    (lambda d: d["camera"].pop("focal_length"), "camera.focal_length"),
    (lambda d: d["camera"]["focal_length"].update(unit="mm"), "camera.focal_length.unit"),
    (lambda d: d["camera"]["focal_length"].update(value=[float("nan"), 500.0]), "camera.focal_length.value"),
    (lambda d: d["camera"]["width"].update(value=640.5), "camera.width.value"),
    (lambda d: d["camera"]["distortion_model"].update(value="fisheye"), "camera.distortion_model.value"),
    (lambda d: d["camera"]["distortion"].update(value=[0.0, 0.0, 0.0]), "camera.distortion.value"),
    (lambda d: d["panel"]["reflectance"]["ink"].update(value=0.95), "panel.reflectance.ink.value"),
    (lambda d: d["panel"]["markers"]["dictionary"].update(source=""), "panel.markers.dictionary.source"),
    (lambda d: d["panel"]["markers"]["pitch"].update(value=0.02), "panel.markers.pitch.value"),
    (lambda d: d["panel"].update(position={"value": [-0.25, 0.0, 0.0], "unit": "m", "source": "x"}), "panel.position"),
])
def test_bad_fields_are_named(modified_yaml, change, field):
    with pytest.raises(DescriptionError) as raised:
        load_camera_and_panel(modified_yaml(default_camera_file(), change))
    assert raised.value.field_path == field
