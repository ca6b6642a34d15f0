"""Where installed files are found, and how result files write paths.

- ``package_share(package)``: ``<prefix>/share/<package>`` through the ament index, the way ``ros2 launch``
  and ``ros2 run`` find a package. Launch files, parameter files and the shipped models are installed
  there: by ``colcon build`` (setup.py ``data_files``) on a ROS 2 machine, and as links into ``.venv/share``
  by scripts/setup.sh for the editable install in the project's virtualenv. Code never finds an installed
  file through the source tree.
- ``repo_relative(path)``: a path as a result file writes it, relative to the repository checkout, so that
  no machine's prefix lands in a committed benchmark or evaluation file.
"""

from __future__ import annotations

import os
from pathlib import Path

from workcell.errors import ResourceError

# The checkout this module was loaded from (src/workcell/workcell/paths.py -> four levels up). Only meaningful
# for an editable install, and used only to shorten paths in result files (repo_relative) and for the default
# output folders of the benchmarks; never to find an installed file.
REPO_ROOT = Path(__file__).resolve().parents[3]


def repo_relative(path: str | Path) -> str:
    """``path`` relative to the repository when inside it, else unchanged."""
    p = Path(path).resolve()
    return str(p.relative_to(REPO_ROOT)) if p.is_relative_to(REPO_ROOT) else str(path)


def package_share(package: str) -> Path:
    """``<prefix>/share/<package>`` of an installed package (ament index; the venv is searched too)."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    from workcell.env import ros_environment

    os.environ["AMENT_PREFIX_PATH"] = ros_environment()["AMENT_PREFIX_PATH"]
    try:
        return Path(get_package_share_directory(package))
    except PackageNotFoundError as exc:
        raise ResourceError(
            f"package {package!r} is not installed in the ament index (AMENT_PREFIX_PATH="
            f"{os.environ['AMENT_PREFIX_PATH']}); build it with colcon and source install/setup.bash, "
            "or run scripts/setup.sh for the project's virtualenv"
        ) from exc


def package_file(package: str, *parts: str) -> Path:
    """A file installed under ``share/<package>`` (e.g. ``package_file("sim_bridge", "launch", "sim.launch.yaml")``)."""
    path = package_share(package).joinpath(*parts)
    if not path.exists():
        raise ResourceError(f"{path} is not installed (package {package!r}); rebuild the package")
    return path
