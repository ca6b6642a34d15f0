"""The shipped APEX configuration is the code's default: ApexConfig() is the ``cpu`` preset is
models/apex_cpu/config.json, field by field, and the shipped checkpoint loads exactly that config."""

from __future__ import annotations

import json
from dataclasses import fields
from pathlib import Path

import pytest

from apex_tracker.config import ABSENT, DROPPED, INFERENCE_FIELDS, PRESETS, ApexConfig, get_preset
from workcell.errors import ConfigError

SHIPPED = Path(__file__).resolve().parents[1] / "models" / "apex_cpu"


def _diff(ours: dict, theirs: dict, a: str, b: str) -> str:
    keys = sorted(set(ours) | set(theirs))
    return "\n".join(
        f"  {k}: {a} {ours.get(k, '(missing)')!r}, {b} {theirs.get(k, '(missing)')!r}"
        for k in keys
        if ours.get(k, "(missing)") != theirs.get(k, "(missing)")
    )


def test_the_default_and_the_cpu_preset_are_the_shipped_config():
    shipped = json.loads((SHIPPED / "config.json").read_text())
    for name, cfg in (("ApexConfig()", ApexConfig()), ("preset 'cpu'", get_preset("cpu"))):
        diff = _diff(cfg.to_dict(), shipped, name, "config.json")
        assert not diff, f"{name} differs from models/apex_cpu/config.json:\n{diff}"


def test_the_shipped_checkpoint_loads_the_cpu_preset():
    torch = pytest.importorskip("torch")
    from apex_tracker.checkpoint import load_model

    stored = torch.load(SHIPPED / "model.pt", map_location="cpu", weights_only=True)["config"]
    assert set(stored) - {f.name for f in fields(ApexConfig)} <= set(DROPPED)  # only fields that load as "off"
    assert load_model(SHIPPED / "model.pt").cfg == PRESETS["cpu"]


def test_the_other_presets_change_only_size_and_schedule():
    cpu = PRESETS["cpu"].to_dict()
    for name in ("gpu", "test"):
        changed = {k for k, v in PRESETS[name].to_dict().items() if cpu[k] != v}
        assert changed, name
        assert not changed & set(INFERENCE_FIELDS) - {"max_objects", "readout_size"}, (name, changed)
        assert not changed & {"prop_residual", "prop_keep_by_mass", "inclusive_kl", "ablation", "mask_bias_init"}


def test_a_stored_config_without_a_field_loads_it_switched_off():
    full = PRESETS["cpu"].to_dict()
    old = {k: v for k, v in full.items() if k not in ABSENT}
    cfg = ApexConfig.from_dict(old)
    for k, v in ABSENT.items():
        assert getattr(cfg, k) == v, k
    assert cfg.readout == "masks" and cfg.merge_colour == 0.0 and not cfg.prop_residual
    assert ApexConfig.from_dict(full) == PRESETS["cpu"]


def test_dropped_fields_load_only_at_their_off_value():
    full = PRESETS["cpu"].to_dict()
    off = {
        "merge_what": 0.0,
        "readout_sigma_scale": 1.0,
        "disc_dropout": 0.0,
        "keep_floor": 0.0,
        "keep_floor_iters": 1000,
        "bg_mod_size": 0,
    }
    assert set(off) == set(DROPPED)
    assert ApexConfig.from_dict({**full, **off}) == PRESETS["cpu"]
    assert ApexConfig.from_dict({**full, "bg_mod_size": full["image_size"] // 4}) == PRESETS["cpu"]  # H/4, its "0"
    for k, v in (
        ("merge_what", 0.1),
        ("readout_sigma_scale", 0.7),
        ("disc_dropout", 0.2),
        ("keep_floor", 0.5),
        ("bg_mod_size", 4),
    ):
        with pytest.raises(ConfigError, match=k):
            ApexConfig.from_dict({**full, k: v})
    with pytest.raises(ConfigError, match="unknown"):
        ApexConfig.from_dict({**full, "no_such_field": 1})
