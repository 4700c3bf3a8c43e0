"""The seven packages are real ament_python packages that colcon builds and `ros2 run` can find.

`ros2 run <package> <executable>` looks the package up in the ament index
(AMENT_PREFIX_PATH) and runs ``<prefix>/lib/<package>/<executable>``. This test
builds ros_ws/ with colcon exactly as on a real Jazzy install, sources the
resulting ``install/setup.bash``, and checks that ament_index_python finds every
package and that every declared executable sits where `ros2 run` needs it.
"""

from __future__ import annotations

import json
import subprocess
import sys
import xml.etree.ElementTree as ElementTree
from importlib import metadata
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
WORKSPACE_SRC = REPO / "ros_ws" / "src"
PACKAGES = ("eye_description", "eye_plant_sim", "eye_controller", "eye_vision", "eye_dynamixel_driver", "eye_calibration",
            "eye_bringup")


def declared_executables(package: str) -> list[str]:
    return sorted(ep.name for ep in metadata.distribution(package).entry_points if ep.group == "console_scripts")


@pytest.mark.parametrize("package", PACKAGES)
def test_package_manifest_is_format_3_ament_python(package):
    source = WORKSPACE_SRC / package
    assert source.is_dir(), f"ros_ws/src/{package} is missing"
    manifest = ElementTree.parse(source / "package.xml").getroot()
    assert manifest.get("format") == "3"
    assert manifest.findtext("name") == package
    assert manifest.findtext("export/build_type") == "ament_python"
    assert (source / "resource" / package).is_file(), "the ament index marker is missing"
    depends = {element.text for element in manifest.iter() if element.tag.endswith("depend")}
    assert depends, "package.xml declares no dependencies"


def test_the_core_packages_are_linked_from_the_workspace():
    for package in PACKAGES[:-1]:
        link = WORKSPACE_SRC / package
        assert link.is_symlink() and link.resolve() == (REPO / package).resolve()


@pytest.mark.slow
def test_colcon_build_installs_every_executable_where_ros2_run_looks(tmp_path):
    build = subprocess.run(
        [str(Path(sys.executable).parent / "colcon"), "--log-base", str(tmp_path / "log"), "build",
         "--symlink-install", "--base-paths", str(WORKSPACE_SRC),
         "--build-base", str(tmp_path / "build"), "--install-base", str(tmp_path / "install")],
        cwd=tmp_path, capture_output=True, text=True, timeout=600,
    )
    assert build.returncode == 0, build.stdout + build.stderr
    assert f"{len(PACKAGES)} packages finished" in build.stdout

    query = (
        "import json; from ament_index_python.packages import get_packages_with_prefixes;"
        "print(json.dumps(get_packages_with_prefixes()))"
    )
    script = f'source "{tmp_path}/install/setup.bash" && "{sys.executable}" -c "{query}"'
    found = subprocess.run(["bash", "-c", script], capture_output=True, text=True, timeout=120)
    assert found.returncode == 0, found.stderr
    prefixes = json.loads(found.stdout)
    for package in PACKAGES:
        assert package in prefixes, f"ament index does not know {package}"
        prefix = Path(prefixes[package])
        assert (prefix / "share" / package / "package.xml").is_file()
        for executable in declared_executables(package):
            path = prefix / "lib" / package / executable
            assert path.is_file(), f"ros2 run {package} {executable}: {path} is missing"
            assert path.stat().st_mode & 0o111, f"{path} is not executable"

    # One executable really runs from the install space, as `ros2 run eye_bringup topic_monitor --help` would.
    run = subprocess.run(
        ["bash", "-c", f'source "{tmp_path}/install/setup.bash" && '
                       f'"{prefixes["eye_bringup"]}/lib/eye_bringup/topic_monitor" --help'],
        capture_output=True, text=True, timeout=120,
    )
    assert run.returncode == 0 and "--topic" in run.stdout, run.stdout + run.stderr


def test_every_package_declares_its_executables_for_ros2_run():
    for package in PACKAGES:
        setup_cfg = (WORKSPACE_SRC / package / "setup.cfg").read_text()
        assert f"script_dir=$base/lib/{package}" in setup_cfg
        assert f"install_scripts=$base/lib/{package}" in setup_cfg
