"""Processes started by `workcell run` and `workcell launch` get the workcell ROS environment.

ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST unless the user set it, AMENT_PREFIX_PATH with the
venv, and the shipped shared-memory Fast DDS profile unless a profile or builtin transports
were chosen.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

from workcell.env import fastdds_profile_path
from workcell.launch.session import workcell_executable

PRINT = "printenv ROS_AUTOMATIC_DISCOVERY_RANGE AMENT_PREFIX_PATH FASTRTPS_DEFAULT_PROFILES_FILE FOO; true"
VENV = str(Path(workcell_executable()).parents[1])


def _bare_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in (
        "ROS_AUTOMATIC_DISCOVERY_RANGE", "AMENT_PREFIX_PATH", "FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_BUILTIN_TRANSPORTS")}
    env.update(extra)
    return env


def test_workcell_run_sets_the_environment() -> None:
    r = subprocess.run([workcell_executable(), "run", "--prefix", f"sh -c '{PRINT}' x", "workcell", "probe_talker"],
                       env=_bare_env(), capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.split()
    assert lines[0] == "LOCALHOST" and VENV in lines[1].split(":") and lines[2] == str(fastdds_profile_path())


def test_workcell_launch_sets_the_environment_and_respects_user_choices(tmp_path: Path) -> None:
    f = tmp_path / "env.launch.yaml"
    f.write_text(f'launch:\n- executable: {{cmd: "sh -c \\"{PRINT}\\"", name: env, env: [{{name: FOO, value: bar}}]}}\n')
    r = subprocess.run([workcell_executable(), "launch", str(f)], env=_bare_env(), capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    got = [line.split("] ", 1)[1] for line in r.stdout.splitlines() if line.startswith("[env] ")]
    assert got[0] == "LOCALHOST" and VENV in got[1].split(":") and got[2] == str(fastdds_profile_path()) and got[3] == "bar"
    r = subprocess.run([workcell_executable(), "launch", str(f)], capture_output=True, text=True, timeout=60,
                       env=_bare_env(ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET", FASTDDS_BUILTIN_TRANSPORTS="UDPv4"))
    got = [line.split("] ", 1)[1] for line in r.stdout.splitlines() if line.startswith("[env] ")]
    assert got[0] == "SUBNET" and "fastdds_shm.xml" not in " ".join(got), got
