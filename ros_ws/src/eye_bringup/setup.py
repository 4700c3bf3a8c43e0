"""ament_python package eye_bringup: executables install to lib/eye_bringup for `ros2 run`."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "eye_bringup"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/launch", sorted(glob("launch/*.launch.py"))),
        ("share/" + PACKAGE + "/profiles", sorted(glob(PACKAGE + "/profiles/*.yaml"))),
    ],
    package_data={PACKAGE: ["profiles/*.yaml"]},
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="Robotic eye maintainers",
    maintainer_email="eye-robot@users.noreply.github.com",
    description="Launch files, parameters, graph runner, rosbag2 recorder and player, analysis report and demo for the six-cable robotic eye.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "topic_monitor = eye_bringup.topic_monitor:main",
            "recorder = eye_bringup.recorder_node:main",
            "player = eye_bringup.player_node:main",
            "eye-analyze = eye_bringup.analyze_cli:main",
            "eye-graph = eye_bringup.graph_cli:main",
            "eye-bag = eye_bringup.bag_cli:main",
            "eye-demo = eye_bringup.demo:main",
            "eye-calibrate-graph = eye_bringup.calibration_graph:main",
        ],
    },
)
