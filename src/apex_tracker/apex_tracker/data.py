"""Video data for APEX: the `pushing` dataset (docs/ARCHITECTURE.md) resized to the model's size,
and synthetic moving-shape videos for tests and development.

Arrays: rgb (T, S, S, 3) uint8 at the model's size S, mask (T, S, S) uint16 (nearest-resized),
robot_mask (T, S, S) bool. Training never reads masks: they are only used for validation.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as Fn

from workcell.errors import DatasetError


def resize_rgb(rgb: np.ndarray, size: int) -> np.ndarray:
    """(T, H, W, 3) uint8 -> (T, size, size, 3) uint8, area averaging (antialiased)."""
    if rgb.shape[1] == size and rgb.shape[2] == size:
        return rgb
    x = torch.from_numpy(np.ascontiguousarray(rgb)).permute(0, 3, 1, 2).float()
    y = Fn.interpolate(x, size=(size, size), mode="area")
    return y.round().clamp(0, 255).byte().permute(0, 2, 3, 1).numpy()


def resize_labels(mask: np.ndarray, size: int) -> np.ndarray:
    """(T, H, W) integer labels -> (T, size, size), nearest (pixel centres)."""
    T, H, W = mask.shape
    if H == size and W == size:
        return mask
    ys = ((np.arange(size) + 0.5) * H / size).astype(int)
    xs = ((np.arange(size) + 0.5) * W / size).astype(int)
    return mask[:, ys][:, :, xs]


@dataclass
class Video:
    """One video at the model's resolution. ``full_*`` keep the native ground truth for evaluation."""

    name: str
    rgb: np.ndarray  # (T, S, S, 3) uint8
    mask: np.ndarray  # (T, S, S) uint16
    robot_mask: np.ndarray  # (T, S, S) bool


def load_video(path: Path, size: int | None) -> Video:
    """Read one `pushing` video_<seed>.npz, or one of a pack (``apex_tracker.pack``: the frames as WebP), and
    resize it to ``size`` (None: keep its own size)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            if "rgb" in z.files:
                rgb = z["rgb"]
            else:
                from apex_tracker.pack import decode_frames

                rgb = decode_frames(z["rgb_webp"], z["rgb_webp_ends"], tuple(int(v) for v in z["rgb_shape"]))
            mask = z["mask"]
            robot = z["robot_mask"] if "robot_mask" in z.files else np.zeros(mask.shape, bool)
    except (OSError, KeyError, ValueError, EOFError) as exc:
        raise DatasetError(f"{path}: not a readable pushing video ({exc})") from exc
    if rgb.ndim != 4 or rgb.shape[-1] != 3 or rgb.dtype != np.uint8:
        raise DatasetError(f"{path}: rgb must be (T, H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
    if size is None:
        return Video(path.stem, rgb, mask.astype(np.uint16), robot.astype(bool))
    return Video(
        path.stem,
        resize_rgb(rgb, size),
        resize_labels(mask.astype(np.uint16), size),
        resize_labels(robot.astype(np.uint8), size).astype(bool),
    )


class VideoFolder:
    """The videos of one split directory, cached at the model's size; ``rescan()`` picks up new files
    while a dataset is still being generated."""

    def __init__(self, split_dir: Path | str, size: int, limit: int | None = None) -> None:
        self.dir = Path(split_dir)
        if not self.dir.is_dir():
            raise DatasetError(f"{self.dir}: no such split directory")
        self.size = size
        self.limit = limit
        self.videos: list[Video] = []
        self._seen: set[str] = set()
        self.rescan()

    def rescan(self) -> int:
        """Load files not seen before; returns how many were added. Half-written files are skipped."""
        added = 0
        for p in sorted(self.dir.glob("video_*.npz")):
            if self.limit is not None and len(self.videos) >= self.limit:
                break
            if p.name in self._seen:
                continue
            try:
                v = load_video(p, self.size)
            except DatasetError:
                continue  # being written right now; try again on the next rescan
            self._seen.add(p.name)
            self.videos.append(v)
            added += 1
        return added

    @property
    def complete(self) -> bool:
        return (self.dir / "DONE").exists()

    def __len__(self) -> int:
        return len(self.videos)


def sample_clips(videos: list[Video], batch: int, seq_len: int, rng: np.random.Generator) -> torch.Tensor:
    """A random batch of sub-sequences: (B, seq_len, 3, S, S) float in [0, 1]."""
    if not videos:
        raise DatasetError("no training videos available")
    out = []
    for _ in range(batch):
        v = videos[int(rng.integers(len(videos)))]
        T = v.rgb.shape[0]
        L = min(seq_len, T)
        s = int(rng.integers(T - L + 1))
        out.append(v.rgb[s : s + L])
    x = torch.from_numpy(np.stack(out)).permute(0, 1, 4, 2, 3).float() / 255.0
    return x.contiguous(memory_format=torch.contiguous_format)


# ----------------------------------------------------------------------------------------------
# synthetic videos: coloured shapes pushed around a textured table by a moving grey "arm"
# ----------------------------------------------------------------------------------------------
def synthetic_video(seed: int, size: int = 64, T: int = 20, n_objects: int | None = None) -> Video:
    """Moving coloured discs/squares on a smooth background, plus an arm-like bar entering from the top.
    Ground truth: object ids 1..n stable over time; robot_mask for the bar."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 4)) if n_objects is None else n_objects
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32) / size
    base = np.array([0.55, 0.5, 0.45]) + rng.uniform(-0.1, 0.1, 3)
    bg = base[None, None] * (0.9 + 0.1 * yy[..., None])
    pos = rng.uniform(0.2, 0.8, (n, 2))
    vel = rng.uniform(-0.02, 0.02, (n, 2))
    rad = rng.uniform(0.07, 0.14, n)
    col = rng.uniform(0.0, 1.0, (n, 3))
    square = rng.random(n) < 0.5
    arm_x0, arm_x1 = rng.uniform(0.1, 0.9, 2)
    rgb = np.zeros((T, size, size, 3), np.uint8)
    mask = np.zeros((T, size, size), np.uint16)
    robot = np.zeros((T, size, size), bool)
    for t in range(T):
        img = bg.copy()
        lab = np.zeros((size, size), np.uint16)
        for k in range(n):
            d = np.abs(xx - pos[k, 0]), np.abs(yy - pos[k, 1])
            inside = np.maximum(*d) < rad[k] * 0.85 if square[k] else (d[0] ** 2 + d[1] ** 2) < rad[k] ** 2
            shade = 0.85 + 0.15 * (1 - yy[..., None])
            img = np.where(inside[..., None], col[k] * shade, img)
            lab[inside] = k + 1
        ax = arm_x0 + (arm_x1 - arm_x0) * t / max(T - 1, 1)
        arm = (np.abs(xx - ax) < 0.06) & (yy < 0.35 + 0.1 * np.sin(t / 3.0))
        img = np.where(arm[..., None], np.array([0.85, 0.85, 0.88]), img)
        lab[arm] = 0
        rgb[t] = np.clip(img * 255 + rng.normal(0, 2, img.shape), 0, 255).astype(np.uint8)
        mask[t] = lab
        robot[t] = arm
        pos += vel
        bounce = (pos < 0.15) | (pos > 0.85)
        vel[bounce] *= -1
    return Video(f"synthetic_{seed}", rgb, mask, robot)
