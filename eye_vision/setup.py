"""ament_python package eye_vision: executables install to lib/eye_vision for `ros2 run`."""

from setuptools import find_packages, setup

PACKAGE = "eye_vision"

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
    description="Torsion and orientation of the eye from the eye camera's images (Hough line slope, fiducial markers).",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "torsion_estimator = eye_vision.torsion_estimator_node:main",
            "eye-torsion = eye_vision.cli:main",
            "orientation_fusion = eye_vision.orientation_fusion_node:main",
        ],
    },
)
