"""Checkpoints: one file with the config and the weights of both trained setups.

``model.pt`` = {"format": 1, "config": ToolSynthConfig dict, "setups": {"task_driven": state_dict,
"task_unaware": state_dict}, "meta": {...}}. The shipped model is models/tool_synthesis_cpu/model.pt,
installed into share/tool_synthesis/models/tool_synthesis_cpu and found through the ament index.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from tool_synthesis.config import ToolSynthConfig
from tool_synthesis.model import ToolSynthesisModel
from workcell.errors import CheckpointError

FORMAT = 1
SETUPS = ("task_driven", "task_unaware")


def default_checkpoint() -> Path:
    """The shipped model: share/tool_synthesis/models/tool_synthesis_cpu/model.pt (ament index)."""
    from workcell.paths import package_share

    return package_share("tool_synthesis") / "models" / "tool_synthesis_cpu" / "model.pt"


def save_model(path: Path, cfg: ToolSynthConfig, setups: dict[str, dict], meta: dict[str, Any] | None = None) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".pt.tmp")
    torch.save({"format": FORMAT, "config": cfg.to_dict(), "setups": setups, "meta": meta or {}}, tmp)
    tmp.replace(path)


def load_model(path: Path | None = None) -> tuple[ToolSynthConfig, dict[str, ToolSynthesisModel]]:
    """(config, {setup name: model in eval mode}) of a checkpoint (default: the shipped one)."""
    path = Path(path) if path else default_checkpoint()
    if path.is_dir():
        path = path / "model.pt"
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch raises many types for a corrupt file
        raise CheckpointError(f"{path} is not a readable checkpoint: {exc}") from exc
    if not isinstance(blob, dict) or blob.get("format") != FORMAT or "setups" not in blob:
        raise CheckpointError(f"{path} is not a tool-synthesis checkpoint")
    cfg = ToolSynthConfig.from_dict(blob["config"])
    models = {}
    for name, sd in blob["setups"].items():
        m = ToolSynthesisModel(cfg.model)
        try:
            m.load_state_dict(sd)
        except RuntimeError as exc:
            raise CheckpointError(f"{path}: the {name} weights do not fit its config: {exc}") from exc
        models[name] = m.eval()
    return cfg, models
