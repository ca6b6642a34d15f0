"""Checkpoints: ``{"config": dict, "state_dict": ...}`` saved with torch.save, loaded with weights_only=True.

Training checkpoints additionally hold the optimiser state and progress (``train_state``) so a run resumes.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import torch

from dreamup3d_perception.config import PRESETS, DreamUp3DConfig, check_compatible, get_preset
from dreamup3d_perception.model import DreamUp3D
from workcell.errors import CheckpointError
from workcell.paths import package_share


def default_model_dir() -> Path:
    """The shipped model: share/dreamup3d_perception/models/dreamup3d_cpu, found through the ament index."""
    return package_share("dreamup3d_perception") / "models" / "dreamup3d_cpu"


def __getattr__(name: str) -> Path:
    if name == "DEFAULT_MODEL_DIR":  # looked up when first used, not at import
        return default_model_dir()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def save_checkpoint(path: str | Path, model: DreamUp3D, extra: dict[str, Any] | None = None) -> None:
    """Atomically write model.pt (and config.json beside it)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload: dict[str, Any] = {"config": model.cfg.to_dict(), "state_dict": model.state_dict()}
    if extra:
        payload.update(extra)
    tmp = path.with_suffix(".tmp")
    torch.save(payload, tmp)
    os.replace(tmp, path)
    (path.parent / "config.json").write_text(json.dumps(model.cfg.to_dict(), indent=2) + "\n")


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if path.is_dir():
        path = path / "model.pt"
    if not path.is_file():
        raise CheckpointError(f"{path}: no checkpoint file")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 (torch raises many types for corrupt files)
        raise CheckpointError(f"{path}: unreadable checkpoint ({type(exc).__name__}: {exc})") from exc
    if not isinstance(payload, dict) or "config" not in payload or "state_dict" not in payload:
        raise CheckpointError(f"{path}: not a DreamUp3D checkpoint (missing config/state_dict)")
    return payload


def load_model(
    path: str | Path | None = None, preset: str | None = None, overrides: dict[str, Any] | None = None
) -> DreamUp3D:
    """Build the model from a checkpoint; refuse it (CheckpointError) if it does not match its preset.

    overrides: inference-only options, e.g. {"object": {"shape_completion": False}} for the ObPose mode.
    """
    payload = read_checkpoint(path or default_model_dir())
    cfg = DreamUp3DConfig.from_dict(payload["config"])
    claimed = preset or cfg.preset
    if claimed in PRESETS:
        check_compatible(cfg, get_preset(claimed))
    for sec, vals in (overrides or {}).items():
        sub = getattr(cfg, sec)
        for k, v in vals.items():
            if not hasattr(sub, k):
                raise CheckpointError(f"unknown option {sec}.{k}")
            setattr(sub, k, v)
    model = DreamUp3D(cfg)
    try:
        model.load_state_dict(payload["state_dict"])
    except RuntimeError as exc:
        raise CheckpointError(f"checkpoint weights do not fit the {cfg.preset!r} network: {exc}") from exc
    model.eval()
    return model


def set_inference_options(path: str | Path, options: dict[str, Any]) -> dict[str, tuple[Any, Any]]:
    """Change inference-only options (ARCH_EXEMPT fields) stored in a checkpoint; the weights stay.

    Rewrites model.pt (atomically) and config.json. Returns name -> (old, new).
    """
    from dreamup3d_perception.config import ARCH_EXEMPT

    path = Path(path)
    # resolved: the installed model in a venv is a link into models/, and the change belongs to the file itself
    file = (path / "model.pt" if path.is_dir() else path).resolve()
    payload = read_checkpoint(file)
    cfg = payload["config"]
    changed: dict[str, tuple[Any, Any]] = {}
    for name, value in options.items():
        sec = next((s for s, n in ARCH_EXEMPT if n == name), None)
        if sec is None:
            allowed = ", ".join(sorted(n for _, n in ARCH_EXEMPT))
            raise CheckpointError(f"{name!r} is not an inference option; inference options: {allowed}")
        old = cfg[sec].get(name)
        if (
            old is not None
            and not isinstance(value, type(old))
            and not (isinstance(old, float) and isinstance(value, int))
        ):
            raise CheckpointError(f"{name}: expected a {type(old).__name__}, got {value!r}")
        cfg[sec][name] = value
        changed[name] = (old, value)
    DreamUp3DConfig.from_dict(cfg)  # still a valid config
    tmp = file.with_suffix(".tmp")
    torch.save(payload, tmp)
    os.replace(tmp, file)
    (file.parent / "config.json").write_text(json.dumps(cfg, indent=2) + "\n")
    return changed


def main(argv: list[str] | None = None) -> int:
    """``python -m dreamup3d_perception.checkpoint DIR --set name=value ...``"""
    import argparse

    p = argparse.ArgumentParser(
        prog="python -m dreamup3d_perception.checkpoint",
        description="Show a DreamUp3D checkpoint's inference options, or change them (--set); the weights are not touched.",
    )
    p.add_argument(
        "checkpoint",
        nargs="?",
        default=str(default_model_dir()),
        help="checkpoint file or directory (default: shipped)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="an inference option (JSON value), e.g. completion_seeds=2; repeatable",
    )
    args = p.parse_args(argv)
    from dreamup3d_perception.config import ARCH_EXEMPT

    try:
        opts = {}
        for item in args.set:
            name, sep, raw = item.partition("=")
            if not sep:
                raise CheckpointError(f"--set {item!r}: expected NAME=VALUE")
            opts[name.strip()] = json.loads(raw)
        if opts:
            for name, (old, new) in set_inference_options(args.checkpoint, opts).items():
                print(f"{name}: {old} -> {new}")
        cfg = read_checkpoint(args.checkpoint)["config"]
        for sec, name in sorted(ARCH_EXEMPT):
            print(f"{sec}.{name} = {cfg[sec].get(name, '(default)')}")
    except (CheckpointError, json.JSONDecodeError) as exc:
        print(f"error: {exc}")
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
