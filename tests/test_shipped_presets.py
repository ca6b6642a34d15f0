"""The shipped configuration is the code's default: every model in models/ (models/<package>_<preset>/) is
its package's preset of that name, field by field, and its config.json is the config its checkpoint loads."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[1]
MODEL_DIRS = sorted(p.parent for p in (REPO / "models").glob("*/config.json"))


def _dreamup3d_preset(name: str) -> dict[str, Any]:
    from dreamup3d_perception.config import get_preset

    return get_preset(name).to_dict()


def _dreamup3d_loaded(stored: dict[str, Any]) -> dict[str, Any]:
    from dreamup3d_perception.config import DreamUp3DConfig

    return DreamUp3DConfig.from_dict(stored).to_dict()


def _apex_preset(name: str) -> dict[str, Any]:
    from apex_tracker.config import get_preset

    return get_preset(name).to_dict()


def _apex_loaded(stored: dict[str, Any]) -> dict[str, Any]:
    from apex_tracker.config import ApexConfig

    return ApexConfig.from_dict(stored).to_dict()


def _tool_synthesis_preset(name: str) -> dict[str, Any]:
    from tool_synthesis.config import preset

    return preset(name).to_dict()


def _tool_synthesis_loaded(stored: dict[str, Any]) -> dict[str, Any]:
    from tool_synthesis.config import ToolSynthConfig

    return ToolSynthConfig.from_dict(stored).to_dict()


# model directory prefix -> (preset by name as a dict, a checkpoint's stored config as its package loads it)
PACKAGES: dict[str, tuple[Callable[[str], dict[str, Any]], Callable[[dict[str, Any]], dict[str, Any]]]] = {
    "dreamup3d": (_dreamup3d_preset, _dreamup3d_loaded),
    "apex": (_apex_preset, _apex_loaded),
    "tool_synthesis": (_tool_synthesis_preset, _tool_synthesis_loaded),
}


def _package(model_dir: Path) -> tuple[str, str]:
    """models/dreamup3d_cpu -> ("dreamup3d", "cpu"); models/dreamup3d_clutter_cpu -> ("dreamup3d", "clutter_cpu")."""
    known = [p for p in PACKAGES if model_dir.name.startswith(p + "_")]
    package = max(known, key=len) if known else model_dir.name.rpartition("_")[0]
    preset = model_dir.name[len(package) + 1 :]
    assert package in PACKAGES, (
        f"{model_dir.name}: no package registered for it in {__file__} (known: {', '.join(PACKAGES)})"
    )
    return package, preset


def _flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def config_diff(ours: dict[str, Any], shipped: dict[str, Any], ours_name: str) -> list[str]:
    """One line per field that differs, is missing or is extra (JSON values: tuples compare as lists)."""
    a = _flatten(json.loads(json.dumps(ours)))
    b = _flatten(json.loads(json.dumps(shipped)))
    lines = []
    for key in sorted(a.keys() | b.keys()):
        if key not in b:
            lines.append(f"  {key}: {ours_name} {a[key]!r}, not in config.json")
        elif key not in a:
            lines.append(f"  {key}: config.json {b[key]!r}, not in {ours_name}")
        elif a[key] != b[key]:
            lines.append(f"  {key}: {ours_name} {a[key]!r}, config.json {b[key]!r}")
    return lines


def test_every_package_with_a_model_ships_one():
    assert MODEL_DIRS, "no models/*/config.json found"
    assert {_package(d)[0] for d in MODEL_DIRS} == set(PACKAGES)


def test_config_diff_names_every_differing_field():
    ours = {"preset": "cpu", "object": {"voxels": 8, "ws": (0.1, 0.2), "only_ours": 1}}
    shipped = {"preset": "cpu", "object": {"voxels": 12, "ws": [0.1, 0.2], "only_shipped": True}}
    assert config_diff(ours, shipped, "preset") == [
        "  object.only_ours: preset 1, not in config.json",
        "  object.only_shipped: config.json True, not in preset",
        "  object.voxels: preset 8, config.json 12",
    ]
    assert config_diff(ours, json.loads(json.dumps(ours)), "preset") == []


@pytest.mark.parametrize("model_dir", MODEL_DIRS, ids=lambda p: p.name)
def test_the_preset_named_for_the_model_is_its_shipped_config(model_dir: Path):
    package, preset = _package(model_dir)
    ours = PACKAGES[package][0](preset)
    shipped = json.loads((model_dir / "config.json").read_text())
    diff = config_diff(ours, shipped, f"preset {preset!r}")
    assert not diff, f"{package} preset {preset!r} differs from {model_dir.name}/config.json:\n" + "\n".join(diff)


@pytest.mark.parametrize("model_dir", MODEL_DIRS, ids=lambda p: p.name)
def test_config_json_is_the_config_the_checkpoint_loads(model_dir: Path):
    import torch

    package, _ = _package(model_dir)
    payload = torch.load(model_dir / "model.pt", map_location="cpu", weights_only=True)
    loaded = PACKAGES[package][1](payload["config"])
    shipped = json.loads((model_dir / "config.json").read_text())
    diff = config_diff(loaded, shipped, "model.pt")
    assert not diff, f"{model_dir.name}: model.pt's config differs from config.json:\n" + "\n".join(diff)
