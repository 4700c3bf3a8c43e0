"""ament_python package eye_plant_sim: executables install to lib/eye_plant_sim for `ros2 run`."""

from setuptools import find_packages, setup

PACKAGE = "eye_plant_sim"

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
    description="Six-cable pull-only eye dynamics on SO(3), inverse statics, linearization, Nori's two-tendon model and the synthetic eye camera.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "plant_sim = eye_plant_sim.plant_sim_node:main",
            "eye-sim = eye_plant_sim.cli:main",
            "head_motion = eye_plant_sim.head_motion_node:main",
        ],
    },
)
