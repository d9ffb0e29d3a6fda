"""ament_python build description of delay_comp_ros (colcon build, pip install)."""

import os
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "delay_comp_ros"


def _files(pattern: str) -> list[str]:
    """Regular files matching a glob pattern, sorted (directories and caches left out)."""
    return sorted(p for p in glob(pattern) if os.path.isfile(p) and not p.endswith(".py"))


setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "bench", "bench.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", sorted(glob("config/*.yaml"))),
        (f"share/{PACKAGE}/launch", sorted(glob("launch/*.py"))),
        (f"share/{PACKAGE}/models", _files(f"{PACKAGE}/models/*")),
    ],
    package_data={PACKAGE: ["models/*"]},
    include_package_data=False,
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="delay_comp_ros maintainers",
    maintainer_email="maintainers@delay-comp-ros.invalid",
    description="Predictor feedback for distinct input delays: core, ROS 2 nodes, neural nets",
    license="Apache-2.0",
    python_requires=">=3.10",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            f"simulator_node = {PACKAGE}.nodes.simulator_node:main",
            f"predictor_node = {PACKAGE}.nodes.predictor_node:main",
            f"logger_node = {PACKAGE}.nodes.logger_node:main",
            f"bag_player_node = {PACKAGE}.nodes.bag_player_node:main",
            f"command_buffer_node = {PACKAGE}.nodes.command_buffer_node:main",
            f"fleet_predictor_node = {PACKAGE}.nodes.fleet_predictor_node:main",
            f"fleet_simulator_node = {PACKAGE}.nodes.fleet_simulator_node:main",
            f"delay-comp = {PACKAGE}.cli:main",
        ],
    },
)
