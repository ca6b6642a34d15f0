"""Shared fixtures. ROS-environment variables are set by scripts/run_tests.sh; when pytest
is run directly, the same defaults are filled in here."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"

os.environ.setdefault("ROS_PYTHON_CHECK_FIELDS", "1")
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(10 + os.getpid() % 200))
os.environ.setdefault("AMENT_PREFIX_PATH", str(REPO / ".venv"))
os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(REPO / "src/workcell/workcell/data/fastdds_shm.xml"))
os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    if not SHARED.exists():
        pytest.skip("../shared is absent")
    return SHARED
