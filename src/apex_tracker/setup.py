from setuptools import find_packages, setup

package_name = "apex_tracker"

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
    description="APEX: unsupervised segmentation and tracking of objects and the robot arm in video, served as a ROS 2 node.",
    license="Apache License 2.0",
    entry_points={
        "console_scripts": [
            "apex_tracker = apex_tracker.node:main",
        ],
    },
)
