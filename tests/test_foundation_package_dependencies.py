"""Every package.xml declares what its package imports, and nothing it does not.

Each package's modules and launch files are parsed (``ast``, lazy imports inside functions
included) for the top-level modules they import; each third-party module maps to its rosdep key
(:data:`ROSDEP_KEYS`, the keys of ros/rosdistro's ``rosdep/python.yaml``, ``-pip`` where rosdistro has
no key and the library comes from ``requirements-jazzy.txt``). The package's ``exec_depend`` /
``depend`` must be exactly the keys of its run-time imports, plus the packages whose executables
its profiles start; its ``test_depend`` exactly those its tests import beyond them.
"""

from __future__ import annotations

import ast
import sys
import xml.etree.ElementTree as ElementTree
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
WORKSPACE_SRC = REPO / "ros_ws" / "src"
PACKAGES = sorted(path.name for path in WORKSPACE_SRC.iterdir() if (path / "package.xml").is_file())

#: Third-party import → rosdep key. ROS packages (rclpy, launch, *_msgs, *_srvs, *_interfaces, ...) are
#: their own key, as are this repository's packages.
ROSDEP_KEYS = {
    "numpy": "python3-numpy", "scipy": "python3-scipy", "yaml": "python3-yaml", "cv2": "python3-opencv",
    "serial": "python3-serial", "tqdm": "python3-tqdm", "matplotlib": "python3-matplotlib",
    "pytest": "python3-pytest", "hypothesis": "python3-hypothesis", "rosbags": "python3-rosbags-pip",
    "mcap": "python3-mcap-pip", "osqp": "python3-osqp-pip", "clarabel": "python3-clarabel-pip",
    "daqp": "python3-daqp-pip", "threadpoolctl": "python3-threadpoolctl-pip", "dynamixel_sdk": "dynamixel_sdk",
}
ROS_PACKAGES = {"rclpy", "launch", "launch_ros", "ament_index_python", "rosidl_runtime_py"}
ROS_SUFFIXES = ("_msgs", "_srvs", "_interfaces")


def imported_modules(paths) -> set[str]:
    """The top-level modules the files import (absolute imports, also inside functions)."""
    modules = set()
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                modules |= {alias.name.split(".")[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                modules.add(node.module.split(".")[0])
    return modules


def rosdep_key(module: str) -> str:
    if module in ROSDEP_KEYS:
        return ROSDEP_KEYS[module]
    if module in ROS_PACKAGES or module.endswith(ROS_SUFFIXES) or (WORKSPACE_SRC / module).is_dir():
        return module
    raise AssertionError(f"no rosdep key known for the import {module!r}: add it to ROSDEP_KEYS")


def keys_of(modules: set[str], package: str) -> set[str]:
    return {rosdep_key(m) for m in modules if m not in sys.stdlib_module_names and m != package}


def started_packages(source: Path) -> set[str]:
    """The packages whose executables this package's graph profiles start."""
    packages = set()
    for profile in (source / source.name / "profiles").glob("*.yaml"):
        packages |= {node["package"] for node in yaml.safe_load(profile.read_text()).get("nodes", [])}
    return packages


def declared(manifest: ElementTree.Element, *tags: str) -> set[str]:
    return {element.text.strip() for tag in tags for element in manifest.iter(tag)}


@pytest.mark.parametrize("package", PACKAGES)
def test_package_xml_declares_exactly_what_the_package_imports(package):
    source = WORKSPACE_SRC / package
    manifest = ElementTree.parse(source / "package.xml").getroot()
    runtime = keys_of(imported_modules([*(source / package).rglob("*.py"), *(source / "launch").glob("*.py")]),
                      package) | (started_packages(source) - {package})
    tests = keys_of(imported_modules((source / "test").rglob("*.py")), package) - runtime
    exec_declared = declared(manifest, "exec_depend", "depend")
    test_declared = declared(manifest, "test_depend")
    assert exec_declared == runtime, (f"{package}/package.xml exec_depend: missing {sorted(runtime - exec_declared)}, "
                                      f"not imported {sorted(exec_declared - runtime)}")
    assert test_declared == tests, (f"{package}/package.xml test_depend: missing {sorted(tests - test_declared)}, "
                                    f"not imported by the tests {sorted(test_declared - tests)}")


def test_the_scan_sees_lazy_imports_and_knows_every_key(tmp_path):
    module = tmp_path / "lazy.py"
    module.write_text("import os\nfrom scipy import sparse\n\ndef f():\n    import cv2\n    from . import sibling\n")
    assert imported_modules([module]) == {"os", "scipy", "cv2"}
    assert keys_of({"os", "scipy", "cv2", "sensor_msgs", "mine"}, "mine") == {"python3-scipy", "python3-opencv",
                                                                              "sensor_msgs"}
    with pytest.raises(AssertionError, match="no rosdep key"):
        rosdep_key("some_unknown_library")


def _pins(path: Path) -> dict[str, str]:
    pins = {}
    for line in path.read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            name, _, version = line.partition("==")
            assert version, f"{path.name}: {line!r} is not pinned to an exact version"
            pins[name.split("[")[0].lower()] = version
    return pins


def test_the_apt_ros_requirements_are_pinned_ros_free_and_agree_with_the_venvs():
    """requirements-jazzy.txt: exact pins, no ROS wheels, nothing apt ROS provides (numpy, setuptools, ...), and the
    versions of requirements.txt where both pin a library, but OpenCV (5.x needs numpy 2, apt has 1.26)."""
    venv, jazzy = _pins(REPO / "requirements.txt"), _pins(REPO / "requirements-jazzy.txt")
    assert not [name for name in jazzy if name.startswith("ros-") or name.startswith("colcon")]
    assert not set(jazzy) & {"numpy", "scipy", "setuptools", "matplotlib", "pyyaml", "tqdm", "pytest"}
    shared = set(venv) & set(jazzy) - {"opencv-python-headless"}
    assert {name: jazzy[name] for name in shared} == {name: venv[name] for name in shared}
    # Every library the packages import that rosdep cannot give is in the apt ROS list.
    pip_keys = {key for key in ROSDEP_KEYS.values() if key.endswith("-pip")}
    assert {key.removeprefix("python3-").removesuffix("-pip") for key in pip_keys} <= set(jazzy)

