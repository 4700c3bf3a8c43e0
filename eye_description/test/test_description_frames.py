"""Gaze-angle conventions (frames.py): the closed forms read off the matrix agree with scipy's Euler angles."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from eye_description.frames import as_gaze_angles, from_gaze_angles, gaze_angles_from_matrix


@pytest.mark.parametrize("convention, order", [("fick", "ZYX"), ("helmholtz", "YZX")])
def test_gaze_angles_from_the_matrix_are_scipys_euler_angles_in_our_signs(convention, order):
    rotations = Rotation.random(500, random_state=1)
    euler = rotations.as_euler(order)
    expected = (np.stack([euler[:, 0], -euler[:, 1], euler[:, 2]], axis=-1) if convention == "fick"
                else np.stack([euler[:, 1], -euler[:, 0], euler[:, 2]], axis=-1))
    np.testing.assert_allclose(gaze_angles_from_matrix(rotations.as_matrix(), convention), expected, atol=1e-12)
    np.testing.assert_allclose(as_gaze_angles(rotations[0], convention), expected[0], atol=1e-12)


def test_angles_round_trip_and_the_signs_are_those_of_the_module_doc():
    angles = np.deg2rad([[20.0, -10.0, 3.0], [-35.0, 25.0, -7.0]])
    for convention in ("fick", "helmholtz"):
        rotations = from_gaze_angles(angles[:, 0], angles[:, 1], angles[:, 2], convention)
        np.testing.assert_allclose(as_gaze_angles(rotations, convention), angles, atol=1e-14)
    # 20 deg horizontal (left) and 10 deg vertical (up): the line of sight points left and up.
    sight = from_gaze_angles(np.deg2rad(20.0), np.deg2rad(10.0)).apply([1.0, 0.0, 0.0])
    assert sight[1] > 0 and sight[2] == pytest.approx(np.sin(np.deg2rad(10.0)))
    with pytest.raises(ValueError, match="convention"):
        gaze_angles_from_matrix(np.eye(3), "listing")
