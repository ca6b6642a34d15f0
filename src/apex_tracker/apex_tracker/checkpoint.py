"""Shipped checkpoints: ``{"config": dict, "state_dict": ...}`` loaded with ``weights_only=True``."""

from __future__ import annotations

from pathlib import Path

import torch

from apex_tracker.config import PRESETS, ApexConfig
from apex_tracker.model import Apex
from workcell.errors import CheckpointError


def save_model(model: Apex, path: Path | str, extra: dict | None = None) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"config": model.cfg.to_dict(), "state_dict": model.state_dict(), **(extra or {})}
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(payload, tmp)
    tmp.replace(path)


def load_model(path: Path | str, preset: str | None = None) -> Apex:
    """Load a model checkpoint. With ``preset``, refuse one whose architecture differs from that preset's."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
        cfg = ApexConfig.from_dict(payload["config"])
    except Exception as exc:  # noqa: BLE001 - torch.load raises many types (UnpicklingError, RuntimeError, ...)
        raise CheckpointError(f"{path}: not an APEX checkpoint ({exc})") from exc
    if preset is not None:
        if preset not in PRESETS:
            raise CheckpointError(f"{path}: unknown preset {preset!r}")
        want = PRESETS[preset]
        arch = ("image_size", "enc_channels", "feat_channels", "grid", "max_objects", "z_what_dim", "z_bg_dim", "rnn_hidden", "feat_glimpse", "obj_glimpse", "bg_mod_size", "ablation")
        diff = [k for k in arch if getattr(want, k) != getattr(cfg, k)]
        if diff:
            raise CheckpointError(f"{path}: trained with another config than preset {preset!r} (differs in {diff})")
    model = Apex(cfg)
    try:
        model.load_state_dict(payload["state_dict"])
    except RuntimeError as exc:
        raise CheckpointError(f"{path}: weights do not fit the config it claims ({exc})") from exc
    model.eval()
    return model
