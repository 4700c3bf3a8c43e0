"""ament_python package eye_calibration: executables install to lib/eye_calibration for `ros2 run`."""

from setuptools import find_packages, setup

PACKAGE = "eye_calibration"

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
    description="Calibration of the robotic eye from recorded data: posture set, sensor models, prior-weighted "
                "nonlinear least squares, identifiability.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "eye-calibrate = eye_calibration.cli:main",
        ],
    },
)
