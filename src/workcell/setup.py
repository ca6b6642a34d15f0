from setuptools import find_packages, setup

package_name = "workcell"
# the launch and parameter files live in ros_ws/ at the repository root; they are installed into
# share/<package>, where the code finds them through the ament index
REPO = "../.."  # relative to this directory (colcon and pip run setup.py from here)

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "tests"]),
    package_data={"workcell": ["data/*"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        (
            "share/" + package_name + "/launch",
            [f"{REPO}/ros_ws/launch/{f}" for f in ("probe.launch.yaml", "record.launch.yaml", "workcell.launch.yaml")],
        ),
        ("share/" + package_name + "/config", [f"{REPO}/ros_ws/config/probe.yaml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="workcell maintainers",
    maintainer_email="workcell@example.org",
    description="Shared library of the workcell stack: constants of the ROS contract, typed records, message conversions, metrics, datasets, bags, launch and the workcell command.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "workcell = workcell.cli.main:main",
            "recorder = workcell.bags.recorder_node:main",
            "player = workcell.bags.player_node:main",
            "probe_talker = workcell.tools.probe_nodes:talker_main",
            "probe_listener = workcell.tools.probe_nodes:listener_main",
        ],
    },
)
