from setuptools import find_packages, setup

package_name = "sim_bridge"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "tests"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="workcell maintainers",
    maintainer_email="workcell@example.org",
    description="pybullet Franka Panda workcell with a RealSense-like RGB-D camera, ground truth and a pick-and-place action.",
    license="Apache License 2.0",
    entry_points={
        "console_scripts": [
            "sim_bridge = sim_bridge.node:main",
        ],
    },
)
