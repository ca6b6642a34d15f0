"""Security basics (docs/reliability.md, "Security"): checkpoints never run pickled code, nothing in src/ unpickles
or evaluates data, and the processes our tools start keep discovery on this machine unless the user opens it."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"


class _Payload:
    """Unpickling this object would create the file it names (what a malicious checkpoint does)."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __reduce__(self):  # noqa: ANN204
        return (Path.touch, (self.path,))


@pytest.mark.parametrize("package", ["apex_tracker", "dreamup3d_perception", "tool_synthesis"])
def test_a_checkpoint_with_pickled_code_is_refused_and_never_run(tmp_path: Path, package: str) -> None:
    import importlib

    import torch

    from workcell.errors import CheckpointError

    marker = tmp_path / "ran"
    ckpt = tmp_path / "model.pt"
    torch.save({"config": {}, "state_dict": {}, "format": "x", "setups": {}, "payload": _Payload(marker)}, ckpt)
    load_model = importlib.import_module(f"{package}.checkpoint").load_model
    with pytest.raises(CheckpointError):
        load_model(ckpt)
    assert not marker.exists()


def test_no_pickle_eval_or_unsafe_loads_of_data_in_src() -> None:
    """Every hit is a finding, except the launch files' literal-only $(eval) (an AST allow-list, no names)."""
    patterns = {
        "pickle": re.compile(r"^\s*(import|from)\s+(c?pickle|dill|shelve)\b|pickle\.loads?\("),
        "weights_only=False": re.compile(r"weights_only\s*=\s*False"),
        "allow_pickle=True": re.compile(r"allow_pickle\s*=\s*True"),
        "yaml.load": re.compile(r"yaml\.(load|unsafe_load|full_load)\("),
        "eval/exec": re.compile(r"(?<![\w.])(eval|exec)\("),
    }
    allowed = {("workcell/launch/substitutions.py", "eval/exec")}
    found = []
    for path in SRC.rglob("*.py"):
        rel = path.relative_to(SRC).as_posix().split("/", 1)[1]
        for n, line in enumerate(path.read_text().splitlines(), 1):
            if line.lstrip().startswith("#"):
                continue
            for what, rx in patterns.items():
                if rx.search(line) and (rel, what) not in allowed:
                    found.append(f"{rel}:{n}: {what}: {line.strip()}")
    assert not found, "\n".join(found)


def test_the_launch_eval_accepts_literals_only() -> None:
    from workcell.errors import ConfigError
    from workcell.launch.substitutions import _safe_eval

    assert _safe_eval("2 * 3 + 1") == "7"
    for expr in ("__import__('os').system('true')", "open('/etc/passwd')", "(1).__class__"):
        with pytest.raises(ConfigError):
            _safe_eval(expr)


def test_discovery_is_localhost_unless_the_user_opens_it() -> None:
    from workcell.env import ros_environment

    assert ros_environment({})["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert ros_environment({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"})["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"
