from setuptools import find_packages, setup

package_name = "apex_tracker"
# the launch and parameter files live in ros_ws/ and the shipped checkpoint in models/ at the repository root;
# they are installed into share/<package>, where the code finds them through the ament index
REPO = "../.."  # relative to this directory (colcon and pip run setup.py from here)
SHIPPED_MODEL = ("model.pt", "config.json", "MODEL_CARD.md")

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "tests"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/launch", [f"{REPO}/ros_ws/launch/apex.launch.yaml"]),
        ("share/" + package_name + "/config", [f"{REPO}/ros_ws/config/apex.yaml"]),
        ("share/" + package_name + "/models/apex_cpu", [f"{REPO}/models/apex_cpu/{f}" for f in SHIPPED_MODEL]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="workcell maintainers",
    maintainer_email="workcell@example.org",
    description="APEX: unsupervised segmentation and tracking of objects and the robot arm in video, served as a ROS 2 node.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "apex_tracker = apex_tracker.node:main",
        ],
    },
)
