"""The environment every process started by our tools gets.

- ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST unless the user set it;
- AMENT_PREFIX_PATH including the venv (ament_index_python needs it);
- FASTRTPS_DEFAULT_PROFILES_FILE pointing at the shipped shared-memory transport
  profile (large images over the default UDP transport give 100s of ms tails and drops),
  unless the user chose a profile or set FASTDDS_BUILTIN_TRANSPORTS.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from workcell.constants import DEFAULT_DISCOVERY_RANGE, ENV_DISCOVERY_RANGE

PROFILE_NAME = "fastdds_shm.xml"


def venv_prefix() -> str:
    return sys.prefix


def fastdds_profile_path() -> Path:
    """The shipped Fast DDS profile (package data of `workcell`)."""
    return Path(__file__).resolve().parent / "data" / PROFILE_NAME


def ros_environment(base: dict[str, str] | None = None) -> dict[str, str]:
    """A copy of ``base`` (default os.environ) with the workcell's ROS settings filled in."""
    env = dict(os.environ if base is None else base)
    env.setdefault(ENV_DISCOVERY_RANGE, DEFAULT_DISCOVERY_RANGE)
    prefix = venv_prefix()
    parts = [p for p in env.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if prefix not in parts:
        parts.insert(0, prefix)
    env["AMENT_PREFIX_PATH"] = os.pathsep.join(parts)
    if "FASTRTPS_DEFAULT_PROFILES_FILE" not in env and "FASTDDS_BUILTIN_TRANSPORTS" not in env:
        profile = fastdds_profile_path()
        if profile.exists():
            env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(profile)
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    return env


def apply_ros_environment() -> None:
    """Fill in the defaults in this process's environment (call before rclpy.init)."""
    os.environ.update(ros_environment())
