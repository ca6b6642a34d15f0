from setuptools import find_packages, setup

package_name = "rearrange_planner"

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
    description="Rearrange objects to match a goal scene by latent matching and pick-and-place.",
    license="Apache License 2.0",
    entry_points={
        "console_scripts": [
            "rearrange_planner = rearrange_planner.node:main",
        ],
    },
)
