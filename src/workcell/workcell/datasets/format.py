"""On-disk dataset format: directories, seed ranges, keys, atomic writes, ``meta.json`` and ``DONE``.

A dataset is one directory::

    DIR/meta.json             kind, format version, generator config, catalogue, seed ranges, per-split status
    DIR/<split>/<prefix>_<seed>.npz   one compressed scene / video per file, named by its seed
    DIR/<split>/DONE          written when the split is complete (consumers may poll for it)

Splits come from disjoint seed ranges, so no test scene shares a seed with a training scene.
The full list of arrays per kind is in ``KEYS`` and in docs/datasets.md.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from workcell.errors import DatasetError

FORMAT_VERSION = 1
SPLITS = ("train", "val", "test")
# split -> first seed of its range; each range is SEED_RANGE_SIZE long
SEED_BASES: dict[str, int] = {"train": 0, "val": 1_000_000, "test": 2_000_000, "heldout": 3_000_000}
SEED_RANGE_SIZE = 1_000_000
DONE_MARKER = "DONE"
META_FILE = "meta.json"

# kind -> file prefix
PREFIX: dict[str, str] = {
    "tabletop": "scene",
    "pairs": "pair",
    "pushing": "video",
    "video3d": "video",
    "clutter": "scene",
}

# kind -> (key -> description); checked by the loader and the tests
KEYS: dict[str, dict[str, str]] = {
    "tabletop": {
        "rgb": "(V, H, W, 3) uint8",
        "depth": "(V, H, W) float32 metres after the sensor noise model, 0 = no return",
        "mask": "(V, H, W) uint16 instance labels, 0 = background/table/robot, k = mask_ids",
        "robot_mask": "(V, H, W) bool",
        "K": "(V, 3, 3) float64 intrinsics",
        "T_world_camera": "(V, 4, 4) float64 optical frame -> world",
        "names": "(n,) str object names (unique in the scene)",
        "class_ids": "(n,) str catalogue names",
        "mask_ids": "(n,) int32 labels in mask",
        "poses": "(n, 7) float64 world xyz + quaternion xyzw",
        "sizes": "(n, 3) float64 full box extents in the object frame, metres",
        "symmetry": "(n,) str none|z|full",
        "gt_points": "(n, P, 3) float32 world points on the whole object surface",
        "seed": "() int64",
    },
    "pushing": {
        "rgb": "(T, H, W, 3) uint8",
        "depth": "(T, H, W) float32 metres, 0 = no return",
        "mask": "(T, H, W) uint16 instance labels, ids stable over the video",
        "robot_mask": "(T, H, W) bool",
        "K": "(3, 3) float64",
        "T_world_camera": "(4, 4) float64",
        "names": "(n,) str",
        "class_ids": "(n,) str",
        "mask_ids": "(n,) int32",
        "poses": "(T, n, 7) float64",
        "sizes": "(n, 3) float64",
        "symmetry": "(n,) str",
        "ee_positions": "(T, 3) float64 world end-effector (grasp frame) position per frame",
        "push_start": "(3,) float64 end-effector position at the first frame",
        "push_end": "(3,) float64 end-effector position at the last frame",
        "seed": "() int64",
    },
}
KEYS["video3d"] = {
    **{
        k: v.replace("(T,", "(T, V,") if k in ("rgb", "depth", "mask", "robot_mask") else v
        for k, v in KEYS["pushing"].items()
    },
    "K": "(V, 3, 3) float64",
    "T_world_camera": "(V, 4, 4) float64",
}
# clutter: tabletop scenes at 640x480 with 2-12 touching objects and the robot in view, plus contact facts
KEYS["clutter"] = {
    **KEYS["tabletop"],
    "contacts": "(n, n) bool object pairs in contact after settling",
    "on_table": "(n,) bool objects touching the table (the others rest on objects only)",
    "joint_positions": "(9,) float64 the robot's joints (panda_joint1..7, fingers), as on /joint_states",
    "T_world_base": "(4, 4) float64 the robot's base, panda_link0 in world, as on /tf_static",
}
# pairs: two tabletop scenes of the same objects in new places; keys of tabletop prefixed a_ / b_
KEYS["pairs"] = {
    **{f"a_{k}": v for k, v in KEYS["tabletop"].items() if k != "seed"},
    **{f"b_{k}": v for k, v in KEYS["tabletop"].items() if k != "seed"},
    "seed": "() int64",
}


def seed_range(split: str) -> tuple[int, int]:
    """[start, end) seeds of a split."""
    if split not in SEED_BASES:
        raise DatasetError(f"unknown split {split!r}; known: {', '.join(SEED_BASES)}")
    b = SEED_BASES[split]
    return b, b + SEED_RANGE_SIZE


def scene_path(root: Path, split: str, kind: str, seed: int) -> Path:
    return Path(root) / split / f"{PREFIX[kind]}_{seed:07d}.npz"


def write_npz_atomic(path: Path, arrays: dict[str, np.ndarray]) -> int:
    """Write a compressed .npz so that a reader never sees half a file; returns its size in bytes."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.stem + ".", suffix=".npz.tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez_compressed(f, **arrays)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path.stat().st_size


def write_json_atomic(path: Path, obj: Any) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    with os.fdopen(fd, "w") as f:
        json.dump(obj, f, indent=2, sort_keys=True, default=_json_default)
        f.write("\n")
    os.replace(tmp, path)


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o)}")


def read_meta(root: Path) -> dict[str, Any]:
    p = Path(root) / META_FILE
    if not p.is_file():
        raise DatasetError(f"{root} is not a dataset: {META_FILE} is missing")
    try:
        meta = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise DatasetError(f"{p} is unreadable: {exc}") from exc
    if meta.get("format_version") != FORMAT_VERSION:
        raise DatasetError(f"{root}: format version {meta.get('format_version')} is not {FORMAT_VERSION}")
    if meta.get("kind") not in KEYS:
        raise DatasetError(f"{root}: unknown dataset kind {meta.get('kind')!r}")
    return meta
