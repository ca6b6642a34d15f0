from setuptools import find_packages, setup

package_name = "rearrange_planner"
# the launch and parameter files live in ros_ws/ at the repository root; they are installed into
# share/<package>, where the code finds them through the ament index
REPO = "../.."  # relative to this directory (colcon and pip run setup.py from here)

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "tests"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/launch", [f"{REPO}/ros_ws/launch/demo.launch.yaml"]),
        ("share/" + package_name + "/config", [f"{REPO}/ros_ws/config/rearrange_planner.yaml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="workcell maintainers",
    maintainer_email="workcell@example.org",
    description="Rearrange objects to match a goal scene by latent matching and pick-and-place.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "rearrange_planner = rearrange_planner.node:main",
        ],
    },
)
