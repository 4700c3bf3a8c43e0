"""The URDF: generated from the description, shipped, and its joint chain is frames.py's Fick convention."""

import xml.etree.ElementTree as ET

import numpy as np
from scipy.spatial.transform import Rotation

from eye_description.description import load_description
from eye_description.frames import MUSCLES, from_gaze_angles
from eye_description.robot_urdf import GAZE_JOINTS, URDF_PATH, generate_urdf


def test_shipped_urdf_is_the_generated_one():
    assert URDF_PATH.read_text(encoding="utf-8") == generate_urdf(load_description())


def _joints(root):
    return {j.get("name"): j for j in root.findall("joint")}


def test_gaze_joints_compose_to_the_fick_rotation():
    root = ET.fromstring(URDF_PATH.read_text(encoding="utf-8"))
    joints = _joints(root)
    angles = {"eye_horizontal": 0.4, "eye_vertical": -0.3, "eye_torsion": 0.2}
    rotation = Rotation.identity()
    link = "head"
    for name, _ in GAZE_JOINTS:                       # walk the chain head → eye
        joint = joints[name]
        assert joint.find("parent").get("link") == link and joint.get("type") == "revolute"
        axis = np.array([float(x) for x in joint.find("axis").get("xyz").split()])
        rotation = rotation * Rotation.from_rotvec(axis * angles[name])
        link = joint.find("child").get("link")
    assert link == "eye"
    expected = from_gaze_angles(angles["eye_horizontal"], angles["eye_vertical"], angles["eye_torsion"])
    np.testing.assert_allclose(rotation.as_matrix(), expected.as_matrix(), atol=1e-12)


def test_cable_and_camera_frames_are_where_the_description_puts_them():
    description = load_description()
    root = ET.fromstring(URDF_PATH.read_text(encoding="utf-8"))
    joints = _joints(root)
    links = {link.get("name") for link in root.findall("link")}
    for m, name in enumerate(MUSCLES):
        insertion = joints[f"insertion_{name}_joint"]
        assert insertion.find("parent").get("link") == "eye"
        xyz = np.array([float(x) for x in insertion.find("origin").get("xyz").split()])
        np.testing.assert_allclose(xyz, description.muscles.insertion_eye_m[m], atol=1e-9)
        origin = joints[f"origin_{name}_joint"]
        assert origin.find("parent").get("link") == "head"
        xyz = np.array([float(x) for x in origin.find("origin").get("xyz").split()])
        np.testing.assert_allclose(xyz, description.muscles.head_point_m[m], atol=1e-9)
    for name, point in zip(description.pulleys.names, description.pulleys.point_m):
        pulley = joints[f"pulley_{name}_joint"]
        assert pulley.find("parent").get("link") == "head" and f"pulley_{name}" in links
        np.testing.assert_allclose([float(x) for x in pulley.find("origin").get("xyz").split()], point, atol=1e-9)
    assert {"head", "eye", "eye_camera_optical"} <= links
    camera = joints["eye_camera_joint"]
    rpy = [float(x) for x in camera.find("origin").get("rpy").split()]
    np.testing.assert_allclose(Rotation.from_euler("xyz", rpy).as_matrix(), description.camera.R_eye_camera, atol=1e-9)
    sphere = root.find("link[@name='eye']/visual/geometry/sphere")
    assert float(sphere.get("radius")) == description.eyeball.radius_m
