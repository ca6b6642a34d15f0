"""Shipped checkpoints: ``{"config": dict, "state_dict": ...}`` loaded with ``weights_only=True``."""

from __future__ import annotations

import json
from pathlib import Path

import torch

from apex_tracker.config import INFERENCE_FIELDS, PRESETS, ApexConfig, coerce_option, with_options
from apex_tracker.model import Apex
from workcell.errors import CheckpointError, ConfigError

__all__ = ["INFERENCE_FIELDS", "compare_weights", "cpu_state_dict", "load_model", "parse_inference_options",
           "save_model", "set_inference_options"]


def cpu_state_dict(model: torch.nn.Module) -> dict[str, torch.Tensor]:
    """The model's weights as CPU tensors, whatever its device (what every checkpoint file holds)."""
    return {k: v.detach().cpu() for k, v in model.state_dict().items()}


def save_model(model: Apex, path: Path | str, extra: dict | None = None) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"config": model.cfg.to_dict(), "state_dict": cpu_state_dict(model), **(extra or {})}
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
        arch = ("image_size", "enc_channels", "feat_channels", "grid", "z_what_dim", "z_bg_dim", "rnn_hidden", "feat_glimpse", "obj_glimpse", "ablation")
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


def parse_inference_options(items: list[str]) -> dict[str, float | int | str | bool]:
    """``KEY=VALUE`` strings -> {field: value} for INFERENCE_FIELDS (typed as the field, config.coerce_option);
    anything else is refused (ConfigError)."""
    new: dict[str, float | int | str | bool] = {}
    for item in items:
        key, sep, val = item.partition("=")
        if not sep or key not in INFERENCE_FIELDS:
            raise ConfigError(f"--set {item!r}: expected KEY=VALUE with KEY one of {', '.join(INFERENCE_FIELDS)}")
        try:
            new[key] = coerce_option(key, val)
        except ConfigError as exc:
            raise ConfigError(f"--set {item!r}: {exc}") from exc
    return new


def set_inference_options(model: Apex, items: list[str] | dict[str, object]) -> None:
    """Change inference-time fields of a loaded model's config (``KEY=VALUE`` strings, or {field: value}; the
    config is frozen, and the submodules read their sizes at construction only, so replacing it is enough)."""
    new = parse_inference_options(items) if isinstance(items, list) else dict(items)
    model.cfg = with_options(model.cfg, new)


def compare_weights(a: Path | str, b: Path | str) -> list[str]:
    """The tensors in which two checkpoints differ (name and largest absolute difference), [] when every weight is
    bit-identical; the inference options are not compared."""
    sa, sb = load_model(a).state_dict(), load_model(b).state_dict()
    diff = [f"{k}: only in one" for k in sorted(set(sa) ^ set(sb))]
    for k in sorted(set(sa) & set(sb)):
        if sa[k].shape != sb[k].shape:
            diff.append(f"{k}: shape {tuple(sa[k].shape)} vs {tuple(sb[k].shape)}")
        elif not torch.equal(sa[k], sb[k]):
            diff.append(f"{k}: max |difference| {float((sa[k].float() - sb[k].float()).abs().max()):.3g}")
    return diff


def main(argv: list[str] | None = None) -> int:
    """``python -m apex_tracker.checkpoint MODEL.pt [--set KEY=VALUE ...]``, ``... --compare A.pt B.pt``"""
    import argparse

    p = argparse.ArgumentParser(
        prog="python -m apex_tracker.checkpoint",
        description="Show an APEX checkpoint's inference options, or change them in the file (--set; also its "
                    "config.json beside it); the weights are not touched.")
    p.add_argument("checkpoint", type=Path, help="model.pt")
    p.add_argument("--compare", type=Path, default=None, metavar="OTHER",
                   help="only compare the weights with OTHER's: exit 0 when bit-identical, 1 when not (lists the tensors)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help=f"an inference option, one of {', '.join(INFERENCE_FIELDS)}; repeatable")
    args = p.parse_args(argv)
    try:
        if args.compare is not None:
            diff = compare_weights(args.checkpoint, args.compare)
            print(f"{args.checkpoint} and {args.compare}: " + ("the same weights, bit for bit" if not diff else
                  f"{len(diff)} tensors differ\n  " + "\n  ".join(diff)))
            return 1 if diff else 0
        model = load_model(args.checkpoint)  # checks the file before anything is written
        old = {k: getattr(model.cfg, k) for k in INFERENCE_FIELDS}
        set_inference_options(model, args.set)
        if args.set:
            payload = torch.load(args.checkpoint, map_location="cpu", weights_only=True)
            save_model(model, args.checkpoint, {k: v for k, v in payload.items() if k not in ("config", "state_dict")})
            side = args.checkpoint.parent / "config.json"
            if side.is_file():
                side.write_text(json.dumps(model.cfg.to_dict(), indent=2) + "\n")
            for k in INFERENCE_FIELDS:
                if getattr(model.cfg, k) != old[k]:
                    print(f"{k}: {old[k]} -> {getattr(model.cfg, k)}")
            model = load_model(args.checkpoint)
        for k in INFERENCE_FIELDS:
            print(f"{k} = {getattr(model.cfg, k)}")
    except (CheckpointError, ConfigError) as exc:
        print(f"error: {exc}")
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
