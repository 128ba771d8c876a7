"""Packaging for shear_cell (ament_python layout).

Executables land in ``lib/shear_cell/`` (see setup.cfg) so that
``ros2 run shear_cell <exe>`` finds them; data files (scenes, config,
launch, msg_docs) land under ``share/shear_cell/``.
"""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "shear_cell"

NODES = {
    "motor": "shear_cell.nodes.motor:main",
    "plate_sim": "shear_cell.nodes.plate_sim:main",
    "encoder": "shear_cell.nodes.encoder:main",
    "torque_estimator": "shear_cell.nodes.torque_estimator:main",
    "statistics": "shear_cell.nodes.statistics:main",
    "recorder": "shear_cell.nodes.recorder:main",
}

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "bench"]),
    package_data={PACKAGE: ["scenes/*.yaml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/scenes", glob("shear_cell/scenes/*.yaml")),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
        (f"share/{PACKAGE}/msg_docs", glob("msg_docs/*")),
        # the user-facing CLI on PATH (the node executables stay in lib/shear_cell for ros2 run)
        ("bin", ["scripts/bin/shear-cell"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="shear_cell developers",
    maintainer_email="shear-cell@example.org",
    description="Granular shear-cell stick-slip model, ROS 2 nodes, rosbag2 analysis.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [f"{exe} = {target}" for exe, target in NODES.items()]
        + ["shear-cell = shear_cell.cli.main:main"],
    },
)
