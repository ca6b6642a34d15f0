"""Training data: tabletop scenes -> a cache of preprocessed inputs and multi-view query pools -> batches.

For each scene and each of its V views the cache holds the model input of that view (N foreground
points, N_bg table points, T_world_table), and per scene the pools from ALL views that the losses
query: surface points with their colours, empty-space points along camera rays, the depth maps
(free-space tests), intrinsics and camera poses. No labels are read (masks/poses stay in the files).
Large frames (640x480) are read on the pixel grid of the inference (``PreprocessConfig.pixel_stride``) and
their depth maps are kept at ``TrainConfig.cache_depth_stride``. A cache grows by the scenes written to the
split since it was built (``extend_cache``), so training can start while the data are still generated.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from dreamup3d_perception.config import DreamUp3DConfig, PreprocessConfig
from dreamup3d_perception.model import Batch, Views
from dreamup3d_perception.preprocess import camera_model, frame_points, in_workspace, prepare_input, to_table
from workcell.datasets.loader import ROBOT_KEYS, robot_from_sample
from workcell.errors import DatasetError, InputError
from workcell.records import RGBDFrame

SURF_POOL = 1024  # per view
EMPTY_POOL = 512  # per view


def scene_files(root: str | Path, split: str) -> list[Path]:
    d = Path(root) / split
    if not d.is_dir():
        raise DatasetError(f"{d}: no such split directory")
    files = sorted(d.glob("scene_*.npz"), key=lambda p: int(p.stem.rsplit("_", 1)[1]))
    if not files:
        raise DatasetError(f"{d}: no scene_*.npz files")
    return files


def view_frame(scene: dict, v: int) -> RGBDFrame:
    rgb, depth = scene["rgb"][v], scene["depth"][v].astype(np.float32)
    K = scene["K"][v] if np.asarray(scene["K"]).ndim == 3 else scene["K"]
    T = scene["T_world_camera"][v] if np.asarray(scene["T_world_camera"]).ndim == 3 else scene["T_world_camera"]
    cam = camera_model(K, rgb.shape[1], rgb.shape[0])
    return RGBDFrame(rgb=rgb, depth=depth, camera=cam, T_world_camera=T, robot=robot_from_sample(scene, v))


def _scene_entry(
    scene: dict, cfg: PreprocessConfig, rng: np.random.Generator, depth_stride: int = 1
) -> dict[str, np.ndarray]:
    V = scene["rgb"].shape[0]
    stride = cfg.pixel_stride if scene["depth"].shape[2] > 256 else 1  # the inference's grid (prepare_input)
    inputs = []
    surf, surf_rgb, empty = [], [], []
    for v in range(V):
        fr = view_frame(scene, v)
        try:
            mi = prepare_input(fr, cfg, rng, stride=stride, robot=fr.robot)
        except InputError:
            mi = None
        inputs.append(mi)
        pts, cols, _ = frame_points(fr, stride)
        ws = in_workspace(pts, cfg)  # world ~ table frame in the sim (table at z = 0)
        pts, cols = pts[ws], cols[ws]
        if len(pts) == 0:
            continue
        i = rng.choice(len(pts), SURF_POOL, replace=len(pts) < SURF_POOL)
        surf.append(pts[i])
        surf_rgb.append(cols[i])
        cam = fr.T_world_camera[:3, 3]
        j = rng.choice(len(pts), EMPTY_POOL, replace=len(pts) < EMPTY_POOL)
        ray = pts[j] - cam
        L = np.linalg.norm(ray, axis=1, keepdims=True)
        t = rng.uniform(0.0, 1.0, (len(j), 1)) * np.maximum(L - 0.015, 0.0) / L  # stop 1.5 cm before the surface
        e = cam + t * ray
        empty.append(e)
    ok = np.array([mi is not None and mi.n_fg > 0 for mi in inputs])
    N, Nb = cfg.n_points, cfg.n_bg_points

    def pick(attr: str, n: int) -> np.ndarray:
        return np.stack(
            [getattr(mi, attr) if (mi is not None and mi.n_fg > 0) else np.zeros((n, 3), np.float32) for mi in inputs]
        )

    return {
        "ok": ok,
        "points": pick("points", N).astype(np.float32),
        "colors": pick("colors", N).astype(np.float16),
        "bg_points": pick("bg_points", Nb).astype(np.float32),
        "bg_colors": pick("bg_colors", Nb).astype(np.float16),
        "T_world_table": np.stack([mi.T_world_table if mi is not None else np.eye(4) for mi in inputs]),
        "surf": np.concatenate(surf).astype(np.float32),
        "surf_rgb": np.concatenate(surf_rgb).astype(np.float16),
        "empty": np.concatenate(empty).astype(np.float32),
        "depth": scene["depth"][:, ::depth_stride, ::depth_stride].astype(np.float16),
        "K": scaled_intrinsics(np.asarray(scene["K"], np.float32), depth_stride),
        "T_world_camera": np.asarray(scene["T_world_camera"], np.float32),
    }


def scaled_intrinsics(K: np.ndarray, stride: int) -> np.ndarray:
    """Intrinsics (..., 3, 3) of the image ``depth[::stride, ::stride]``: pixel (u, v) there is (stride u, stride v)."""
    if stride == 1:
        return K
    K = K.copy()
    K[..., :2, :] /= stride
    return K


def _build_chunk(args: tuple[list[str], dict, int, int]) -> list[dict | None]:
    """Cache entries of scene files; None for a file that cannot be read (e.g. still being written)."""
    files, pcfg, seed, depth_stride = args
    cfg = PreprocessConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in pcfg.items()})
    out: list[dict | None] = []
    for f in files:
        rng = np.random.default_rng([seed, int(Path(f).stem.rsplit("_", 1)[1])])
        try:
            with np.load(f, allow_pickle=False) as z:
                scene = {k: z[k] for k in ("rgb", "depth", "K", "T_world_camera", *ROBOT_KEYS) if k in z.files}
        except (OSError, ValueError, KeyError, EOFError):
            out.append(None)
            continue
        out.append(_scene_entry(scene, cfg, rng, depth_stride))
    return out


@dataclass
class SceneCache:
    """Stacked per-scene arrays (first axis = scene)."""

    arrays: dict[str, np.ndarray]
    files: list[str]

    def __len__(self) -> int:
        return len(self.files)

    def save(self, path: str | Path) -> None:
        np.savez(path, files=np.array(self.files), **self.arrays)

    @staticmethod
    def load(path: str | Path) -> SceneCache:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files if k != "files"}
            files = [str(s) for s in z["files"]]
        return SceneCache(arrays, files)


def _stack(entries: list[dict]) -> dict[str, np.ndarray]:
    arrays = {}
    for k in entries[0].keys():
        vals = [e[k] for e in entries]
        if k in ("surf", "surf_rgb", "empty"):  # pools differ in length only if a view saw no workspace
            n = min(len(v) for v in vals)
            vals = [v[:n] for v in vals]
        arrays[k] = np.stack(vals)
    return arrays


def _entries(files: list[str], cfg: DreamUp3DConfig, workers: int, seed: int, desc: str) -> list[dict | None]:
    pcfg = {k: v for k, v in cfg.preprocess.__dict__.items()}
    chunks = [files[i : i + 25] for i in range(0, len(files), 25)]
    jobs = [(c, pcfg, seed, cfg.train.cache_depth_stride) for c in chunks]
    entries: list[dict | None] = []
    if workers > 1 and len(chunks) > 1:
        import multiprocessing as mp

        with mp.get_context("fork").Pool(workers) as pool:
            for res in tqdm(pool.imap(_build_chunk, jobs), total=len(chunks), desc=desc):
                entries.extend(res)
    else:
        for job in tqdm(jobs, desc=desc):
            entries.extend(_build_chunk(job))
    return entries


def _settled_files(root: str | Path, split: str, limit: int | None, min_age_s: float) -> list[str]:
    """Scene files of the split (at most ``limit``), without those modified in the last ``min_age_s`` seconds."""
    now = time.time()
    files = [str(p) for p in scene_files(root, split)][:limit]
    return [f for f in files if min_age_s <= 0 or now - os.path.getmtime(f) >= min_age_s]


def build_cache(
    root: str | Path,
    split: str,
    cfg: DreamUp3DConfig,
    limit: int | None = None,
    workers: int = 1,
    seed: int = 0,
    desc: str = "cache",
    min_age_s: float = 0.0,
) -> SceneCache:
    """Preprocess a split (all views) into a SceneCache (unreadable files are left out)."""
    files = _settled_files(root, split, limit, min_age_s)
    entries = _entries(files, cfg, workers, seed, desc)
    kept = [(f, e) for f, e in zip(files, entries) if e is not None]
    if not kept:
        raise DatasetError(f"{Path(root) / split}: no readable scene file")
    return SceneCache(_stack([e for _, e in kept]), [f for f, _ in kept])


def extend_cache(
    cache: SceneCache,
    root: str | Path,
    split: str,
    cfg: DreamUp3DConfig,
    limit: int | None = None,
    workers: int = 1,
    seed: int = 0,
    min_age_s: float = 30.0,
) -> int:
    """Add the split's scenes that are not in the cache yet (files older than ``min_age_s``); returns how many."""
    have = set(cache.files)
    new = [f for f in _settled_files(root, split, limit, min_age_s) if f not in have]
    if not new:
        return 0
    kept = [
        (f, e)
        for f, e in zip(new, _entries(new, cfg, workers, seed, f"preprocess {split} (+{len(new)})"))
        if e is not None
    ]
    if not kept:
        return 0
    add = _stack([e for _, e in kept])
    for k, v in add.items():
        old = cache.arrays[k]
        if k in ("surf", "surf_rgb", "empty"):
            n = min(old.shape[1], v.shape[1])
            old, v = old[:, :n], v[:, :n]
        cache.arrays[k] = np.concatenate([old, v], 0)
    cache.files += [f for f, _ in kept]
    return len(kept)


def cache_path(cfg: DreamUp3DConfig, split: str, out_dir: str | Path, limit: int | None) -> Path:
    return Path(out_dir) / f"cache_{split}_{cfg.preset}_{cfg.preprocess.n_points}_{limit or 'all'}.npz"


def save_cache(cache: SceneCache, path: str | Path) -> None:
    tmp = str(path) + ".tmp.npz"
    cache.save(tmp)
    os.replace(tmp, path)


def load_or_build_cache(
    root: str | Path,
    split: str,
    cfg: DreamUp3DConfig,
    out_dir: str | Path,
    limit: int | None,
    workers: int,
    grow: bool = False,
) -> SceneCache:
    """The run's cache of a split; with ``grow`` a stored cache first takes the scenes written since."""
    path = cache_path(cfg, split, out_dir, limit)
    min_age = 30.0 if grow else 0.0
    if path.exists():
        cache = SceneCache.load(path)
        if grow and extend_cache(cache, root, split, cfg, limit, workers, min_age_s=min_age):
            save_cache(cache, path)
        return cache
    cache = build_cache(root, split, cfg, limit=limit, workers=workers, desc=f"preprocess {split}", min_age_s=min_age)
    save_cache(cache, path)
    return cache


def make_batch(
    cache: SceneCache, items: list[tuple[int, int]], cfg: DreamUp3DConfig, rng: np.random.Generator
) -> Batch:
    """Batch of (scene, input view) items; queries from all views, in each input view's table frame."""
    a, tc = cache.arrays, cfg.train
    P, C, BP, BC, SU, SR, EM, DE, KK, TV, CA = [], [], [], [], [], [], [], [], [], [], []
    lo, hi = np.array(cfg.preprocess.workspace_min), np.array(cfg.preprocess.workspace_max)
    for s, v in items:
        T_wt = a["T_world_table"][s, v].astype(np.float64)
        P.append(a["points"][s, v])
        C.append(a["colors"][s, v].astype(np.float32))
        BP.append(a["bg_points"][s, v])
        BC.append(a["bg_colors"][s, v].astype(np.float32))
        i = rng.choice(a["surf"].shape[1], tc.n_surface, replace=False)
        SU.append(to_table(a["surf"][s, i], T_wt))
        SR.append(a["surf_rgb"][s, i].astype(np.float32))
        j = rng.choice(a["empty"].shape[1], tc.n_empty, replace=False)
        EM.append(to_table(a["empty"][s, j], T_wt))
        DE.append(a["depth"][s].astype(np.float32))
        KK.append(a["K"][s])
        TV.append(np.linalg.inv(a["T_world_camera"][s].astype(np.float64)) @ T_wt)  # (V, 4, 4) table -> camera
        CA.append(to_table(a["T_world_camera"][s, v, :3, 3][None].astype(np.float64), T_wt)[0])  # input camera
    B = len(items)
    sparse = rng.uniform(lo, hi, (B, tc.n_sparsity, 3)).astype(np.float32)
    sparse[:, : tc.n_sparsity // 4, 2] = rng.uniform(lo[2], 0.0, (B, tc.n_sparsity // 4))  # below the table
    t = lambda x: torch.as_tensor(np.stack(x), dtype=torch.float32)  # noqa: E731
    return Batch(
        points=t(P),
        colors=t(C),
        bg_points=t(BP),
        bg_colors=t(BC),
        views=Views(depth=t(DE), K=t(KK), T_cam_table=t(TV)),
        surf=t(SU),
        surf_rgb=t(SR),
        empty=t(EM),
        sparse=torch.as_tensor(sparse),
        cam=t(CA),
    )


def valid_items(cache: SceneCache) -> list[tuple[int, int]]:
    ok = cache.arrays["ok"]
    return [(int(s), int(v)) for s, v in zip(*np.nonzero(ok))]
