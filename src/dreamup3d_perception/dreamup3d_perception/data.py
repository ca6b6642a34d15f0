"""Training data: tabletop scenes -> a cache of preprocessed inputs and multi-view query pools -> batches.

For each scene and each of its V views the cache holds the model input of that view (N foreground
points, N_bg table points, T_world_table), and per scene the pools from ALL views that the losses
query: surface points with their colours, empty-space points along camera rays, the depth maps
(free-space tests), intrinsics and camera poses. No labels are read (masks/poses stay in the files).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from dreamup3d_perception.config import DreamUp3DConfig, PreprocessConfig
from dreamup3d_perception.model import Batch, Views
from dreamup3d_perception.preprocess import camera_model, frame_points, in_workspace, prepare_input, to_table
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
    return RGBDFrame(rgb=rgb, depth=depth, camera=camera_model(K, rgb.shape[1], rgb.shape[0]), T_world_camera=T)


def _scene_entry(scene: dict, cfg: PreprocessConfig, rng: np.random.Generator) -> dict[str, np.ndarray]:
    V = scene["rgb"].shape[0]
    inputs = []
    surf, surf_rgb, empty = [], [], []
    for v in range(V):
        fr = view_frame(scene, v)
        try:
            mi = prepare_input(fr, cfg, rng, stride=1)
        except InputError:
            mi = None
        inputs.append(mi)
        pts, cols, _ = frame_points(fr, 1)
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
        return np.stack([getattr(mi, attr) if (mi is not None and mi.n_fg > 0) else np.zeros((n, 3), np.float32)
                         for mi in inputs])

    return {
        "ok": ok, "points": pick("points", N).astype(np.float32), "colors": pick("colors", N).astype(np.float16),
        "bg_points": pick("bg_points", Nb).astype(np.float32), "bg_colors": pick("bg_colors", Nb).astype(np.float16),
        "T_world_table": np.stack([mi.T_world_table if mi is not None else np.eye(4) for mi in inputs]),
        "surf": np.concatenate(surf).astype(np.float32), "surf_rgb": np.concatenate(surf_rgb).astype(np.float16),
        "empty": np.concatenate(empty).astype(np.float32), "depth": scene["depth"].astype(np.float16),
        "K": np.asarray(scene["K"], np.float32), "T_world_camera": np.asarray(scene["T_world_camera"], np.float32),
    }


def _build_chunk(args: tuple[list[str], dict, int]) -> list[dict]:
    files, pcfg, seed = args
    cfg = PreprocessConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in pcfg.items()})
    out = []
    for f in files:
        rng = np.random.default_rng([seed, int(Path(f).stem.rsplit("_", 1)[1])])
        with np.load(f, allow_pickle=False) as z:
            scene = {k: z[k] for k in ("rgb", "depth", "K", "T_world_camera")}
        out.append(_scene_entry(scene, cfg, rng))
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


def build_cache(root: str | Path, split: str, cfg: DreamUp3DConfig, limit: int | None = None, workers: int = 1,
                seed: int = 0, desc: str = "cache") -> SceneCache:
    """Preprocess a split (all views) into a SceneCache."""
    files = [str(p) for p in scene_files(root, split)][:limit]
    pcfg = {k: v for k, v in cfg.preprocess.__dict__.items()}
    chunks = [files[i:i + 25] for i in range(0, len(files), 25)]
    entries: list[dict] = []
    if workers > 1:
        import multiprocessing as mp

        with mp.get_context("fork").Pool(workers) as pool:
            for res in tqdm(pool.imap(_build_chunk, [(c, pcfg, seed) for c in chunks]), total=len(chunks), desc=desc):
                entries.extend(res)
    else:
        for c in tqdm(chunks, desc=desc):
            entries.extend(_build_chunk((c, pcfg, seed)))
    keys = entries[0].keys()
    arrays = {}
    for k in keys:
        vals = [e[k] for e in entries]
        if k in ("surf", "surf_rgb", "empty"):  # pools differ in length only if a view saw no workspace
            n = min(len(v) for v in vals)
            vals = [v[:n] for v in vals]
        arrays[k] = np.stack(vals)
    return SceneCache(arrays, files)


def load_or_build_cache(root: str | Path, split: str, cfg: DreamUp3DConfig, out_dir: str | Path, limit: int | None,
                        workers: int) -> SceneCache:
    path = Path(out_dir) / f"cache_{split}_{cfg.preset}_{cfg.preprocess.n_points}_{limit or 'all'}.npz"
    if path.exists():
        return SceneCache.load(path)
    cache = build_cache(root, split, cfg, limit=limit, workers=workers, desc=f"preprocess {split}")
    tmp = str(path) + ".tmp.npz"
    cache.save(tmp)
    os.replace(tmp, path)
    return cache


def make_batch(cache: SceneCache, items: list[tuple[int, int]], cfg: DreamUp3DConfig, rng: np.random.Generator) -> Batch:
    """Batch of (scene, input view) items; queries from all views, in each input view's table frame."""
    a, tc = cache.arrays, cfg.train
    P, C, BP, BC, SU, SR, EM, DE, KK, TV = [], [], [], [], [], [], [], [], [], []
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
    B = len(items)
    sparse = rng.uniform(lo, hi, (B, tc.n_sparsity, 3)).astype(np.float32)
    sparse[:, : tc.n_sparsity // 4, 2] = rng.uniform(lo[2], 0.0, (B, tc.n_sparsity // 4))  # below the table
    t = lambda x: torch.as_tensor(np.stack(x), dtype=torch.float32)  # noqa: E731
    return Batch(points=t(P), colors=t(C), bg_points=t(BP), bg_colors=t(BC),
                 views=Views(depth=t(DE), K=t(KK), T_cam_table=t(TV)), surf=t(SU), surf_rgb=t(SR), empty=t(EM),
                 sparse=torch.as_tensor(sparse))


def valid_items(cache: SceneCache) -> list[tuple[int, int]]:
    ok = cache.arrays["ok"]
    return [(int(s), int(v)) for s, v in zip(*np.nonzero(ok))]
