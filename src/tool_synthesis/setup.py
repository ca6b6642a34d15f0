import os

from setuptools import find_packages, setup

package_name = "tool_synthesis"
# the launch and parameter files live in ros_ws/ and the shipped checkpoint in models/ at the repository root;
# they are installed into share/<package>, where the code finds them through the ament index
REPO = "../.."  # relative to this directory (colcon and pip run setup.py from here)
SHIPPED_MODEL = ("model.pt", "config.json", "MODEL_CARD.md")
MODEL_DIR = f"{REPO}/models/tool_synthesis_cpu"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "tests"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/launch", [f"{REPO}/ros_ws/launch/tool_synthesis.launch.yaml"]),
        ("share/" + package_name + "/config", [f"{REPO}/ros_ws/config/tool_synthesis.yaml"]),
        (
            "share/" + package_name + "/models/tool_synthesis_cpu",
            [
                f"{MODEL_DIR}/{f}"
                for f in SHIPPED_MODEL
                if os.path.exists(os.path.join(os.path.dirname(__file__) or ".", MODEL_DIR, f))
            ],
        ),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="workcell maintainers",
    maintainer_email="workcell@example.org",
    description="Tool synthesis (thesis ch. 3): imagine the 3D mesh of a tool that solves a reaching task, by activation maximisation in a learned tool latent space, served as a ROS 2 node.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "tool_synthesis = tool_synthesis.node:main",
        ],
        # `workcell dataset generate tools ...` runs this module (workcell.cli.main reads the group)
        "workcell.dataset_kinds": [
            "tools = tool_synthesis.cli_generate",
        ],
    },
)
