"""ament_python package bezier_leap. Build with colcon or install with pip."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "bezier_leap"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=[
        "bezier_leap", "bezier_leap.*",
        "planner_node", "planner_node.*",
        "controller_node", "controller_node.*",
        "hw_bridge", "hw_bridge.*",
        "recorder", "recorder.*",
        "node_kit", "node_kit.*",
    ]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/config", glob("config/*.yaml")),
        ("share/" + PACKAGE + "/config/tasks", glob("config/tasks/*.yaml")),
        ("share/" + PACKAGE + "/launch", glob("launch/*.py")),
    ],
    install_requires=["setuptools"],
    extras_require={"test": ["pytest"]},
    zip_safe=False,
    maintainer="bezier_leap maintainers",
    maintainer_email="maintainers@bezier-leap.org",
    description="Closed-form centroidal-momentum trajectory optimization with Bezier GRFs, "
                "4 kHz controller and MuJoCo/real-driver bridge for a planar five-link robot.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "bezier_leap = bezier_leap.cli:main",
            "planner_node = planner_node.node:main",
            "controller_node = controller_node.node:main",
            "hw_bridge = hw_bridge.node:main",
            "recorder = recorder.node:main",
            "bezier_leap_driver_sim = hw_bridge.driver_sim:main",
        ],
    },
)
