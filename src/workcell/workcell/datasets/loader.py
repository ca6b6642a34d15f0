"""Torch-free loaders: ``load_split(dir, split)`` gives a sequence of dicts of numpy arrays.

    from workcell.datasets import load_split
    ds = load_split("data/tabletop", "train")     # DatasetSplit, len(ds) scenes, lazily loaded
    for sample in ds:                             # dict: rgb, depth, mask, K, T_world_camera, ...
        ...
    frame = frame_from_sample(ds[0], view=0)      # an RGBDFrame for a pipeline
    objects = objects_from_sample(ds[0])          # list[ObjectState] ground truth

A model's torch ``Dataset`` wraps ``DatasetSplit`` (``__len__`` / ``__getitem__``).
"""

from __future__ import annotations

import zipfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from workcell.datasets.format import DONE_MARKER, KEYS, PREFIX, read_meta
from workcell.errors import DatasetError
from workcell.records import CameraModel, ObjectState, Pose, RGBDFrame, RobotState, Symmetry


def read_sample(path: Path, kind: str | None = None) -> dict[str, Any]:
    """One .npz file -> dict of arrays (0-d arrays become Python scalars; strings stay str arrays)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            out = {k: (z[k].item() if z[k].ndim == 0 else z[k]) for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise DatasetError(f"{path}: unreadable scene file ({exc})") from exc
    if kind is not None:
        missing = sorted(set(KEYS[kind]) - set(out))
        if missing:
            raise DatasetError(f"{path}: not a {kind} sample, missing {', '.join(missing)}")
    out["path"] = str(path)
    return out


@dataclass
class DatasetSplit(Sequence):
    """The files of one split, loaded on access. ``meta`` is the dataset's meta.json."""

    root: Path
    split: str
    kind: str
    meta: dict[str, Any]
    files: list[Path] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.files)

    def __getitem__(self, i):  # type: ignore[override]
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(len(self)))]
        return read_sample(self.files[i], self.kind)

    def __iter__(self) -> Iterator[dict[str, Any]]:
        for p in self.files:
            yield read_sample(p, self.kind)

    @property
    def done(self) -> bool:
        return (self.root / self.split / DONE_MARKER).is_file()

    @property
    def seeds(self) -> list[int]:
        return [int(p.stem.rsplit("_", 1)[1]) for p in self.files]


def load_split(root: str | Path, split: str, require_done: bool = False, limit: int | None = None) -> DatasetSplit:
    """The files of ``split`` in dataset ``root``, sorted by seed.

    require_done: refuse a split whose DONE marker is not there yet (generation still running).
    limit: keep only the first ``limit`` scenes.
    """
    root = Path(root)
    meta = read_meta(root)
    kind = meta["kind"]
    d = root / split
    if not d.is_dir():
        have = sorted(p.name for p in root.iterdir() if p.is_dir())
        raise DatasetError(f"{root} has no split {split!r} (has: {', '.join(have) or 'none'})")
    if require_done and not (d / DONE_MARKER).is_file():
        raise DatasetError(f"{d} is incomplete: no {DONE_MARKER} marker (still generating?)")
    files = sorted(d.glob(f"{PREFIX[kind]}_*.npz"))
    if not files:
        raise DatasetError(f"{d} holds no {PREFIX[kind]}_*.npz files")
    if limit is not None:
        files = files[: max(0, int(limit))]
    return DatasetSplit(root, split, kind, meta, files)


def iter_split(root: str | Path, split: str, **kwargs) -> Iterator[dict[str, Any]]:
    """Iterate over the samples of a split (see load_split for the options)."""
    yield from load_split(root, split, **kwargs)


def camera_from_K(K: np.ndarray, width: int, height: int) -> CameraModel:
    return CameraModel(width=int(width), height=int(height), K=np.asarray(K, dtype=float))


def frame_from_sample(sample: dict[str, Any], view: int = 0, t: int | None = None) -> RGBDFrame:
    """The RGBDFrame of one view of a tabletop scene, or of frame ``t`` of a video."""
    rgb, depth, K, T = sample["rgb"], sample["depth"], sample["K"], sample["T_world_camera"]
    if t is not None:  # video: (T, [V,] H, W, ...)
        rgb, depth = rgb[t], depth[t]
        if rgb.ndim == 4:  # video3d with views
            rgb, depth = rgb[view], depth[view]
        stamp = int(t) * 100_000_000  # 10 Hz
    else:
        rgb, depth = rgb[view], depth[view]
        stamp = 0
    if K.ndim == 3:
        K, T = K[view], T[view]
    H, W = depth.shape
    return RGBDFrame(
        rgb=rgb,
        depth=depth.astype(np.float32),
        camera=camera_from_K(K, W, H),
        T_world_camera=T,
        stamp_ns=stamp,
        robot=robot_from_sample(sample, view if t is None else t),
    )


ROBOT_KEYS = ("joint_positions", "T_world_base")  # the robot's own state, where a scene file records it


def robot_from_sample(sample: dict[str, Any], i: int = 0) -> RobotState | None:
    """The robot's joint state and base pose of a scene (or of its view / frame ``i`` where the file keeps one
    per view or frame: (V, J) joint_positions, (V, 4, 4) T_world_base), or None where the file records none."""
    if not all(k in sample for k in ROBOT_KEYS):
        return None
    q, T = np.asarray(sample["joint_positions"], float), np.asarray(sample["T_world_base"], float)
    return RobotState(q[i] if q.ndim == 2 else q, T[i] if T.ndim == 3 else T)


def objects_from_sample(sample: dict[str, Any], t: int | None = None, prefix: str = "") -> list[ObjectState]:
    """Ground-truth ObjectStates of a scene (or of frame ``t`` of a video)."""
    poses = sample[prefix + "poses"]
    if t is not None:
        poses = poses[t]
    names = sample[prefix + "names"]
    sym = sample.get(prefix + "symmetry", np.array(["none"] * len(names)))
    return [
        ObjectState(
            name=str(names[i]),
            class_id=str(sample[prefix + "class_ids"][i]),
            pose=Pose(np.asarray(poses[i][:3], float), np.asarray(poses[i][3:], float)),
            size=np.asarray(sample[prefix + "sizes"][i], float),
            mask_id=int(sample[prefix + "mask_ids"][i]),
            symmetry=Symmetry(str(sym[i])),
        )
        for i in range(len(names))
    ]


def pair_side(sample: dict[str, Any], side: str) -> dict[str, Any]:
    """One scene (``side`` 'a' or 'b') of a ``pairs`` sample, with tabletop keys."""
    if side not in ("a", "b"):
        raise DatasetError(f"pair side must be 'a' or 'b', got {side!r}")
    p = side + "_"
    out = {k[len(p) :]: v for k, v in sample.items() if k.startswith(p)}
    out["seed"] = sample["seed"]
    return out
