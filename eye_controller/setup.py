"""ament_python package eye_controller: executables install to lib/eye_controller for `ros2 run`."""

from setuptools import find_packages, setup

PACKAGE = "eye_controller"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="Robotic eye maintainers",
    maintainer_email="eye-robot@users.noreply.github.com",
    description="Optimal-control saccade planner for the six-cable eye (Dias thesis, paper 001).",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "saccade_planner = eye_controller.saccade_planner_node:main",
            "eye-plan = eye_controller.cli:main",
            "gaze_stabilizer = eye_controller.gaze_stabilizer_node:main",
        ],
    },
)
