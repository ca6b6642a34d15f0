"""Synthetic table-top scenes by ray casting (numpy): coloured boxes on a table, seen by 4 cameras.

Used by the unit tests and the shrunk `test` preset, so that the model can be exercised without
the simulator. It writes the same arrays as the `tabletop` dataset format (docs/ARCHITECTURE.md).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray | None = None) -> np.ndarray:
    """(4, 4) optical frame (x right, y down, z forward) -> world."""
    up = np.array([0.0, 0.0, 1.0]) if up is None else up
    z = target - eye
    z = z / np.linalg.norm(z)
    x = np.cross(z, up)
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


def intrinsics(width: int, height: int, fov_deg: float = 55.0) -> np.ndarray:
    f = 0.5 * width / np.tan(np.deg2rad(fov_deg) / 2.0)
    return np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]])


def _ray_box(o: np.ndarray, d: np.ndarray, center: np.ndarray, R: np.ndarray, half: np.ndarray) -> np.ndarray:
    """(P,) ray parameter of the first hit of rays (P, 3) with an oriented box, inf where none."""
    ol = (o - center) @ R
    dl = d @ R
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-half - ol) / dl
        t2 = (half - ol) / dl
    tmin = np.nanmax(np.minimum(t1, t2), axis=1)
    tmax = np.nanmin(np.maximum(t1, t2), axis=1)
    hit = (tmax >= tmin) & (tmax > 0)
    return np.where(hit, np.where(tmin > 0, tmin, np.inf), np.inf)


def make_scene(seed: int, n_objects: int | None = None, width: int = 64, height: int = 64, n_views: int = 4,
               n_gt: int = 512) -> dict[str, np.ndarray]:
    """One scene in the tabletop format (boxes resting on the table at z = 0)."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 4)) if n_objects is None else n_objects
    centers, Rs, sizes, colors = [], [], [], []
    tries = 0
    while len(centers) < n and tries < 200:
        tries += 1
        size = rng.uniform([0.04, 0.04, 0.04], [0.12, 0.10, 0.14])
        xy = rng.uniform(-0.18, 0.18, 2)
        if any(np.linalg.norm(xy - c[:2]) < 0.12 for c in centers):
            continue
        centers.append(np.array([xy[0], xy[1], size[2] / 2.0]))
        Rs.append(Rotation.from_euler("z", rng.uniform(-np.pi, np.pi)).as_matrix())
        sizes.append(size)
        colors.append(rng.uniform(0.1, 0.95, 3))
    K = intrinsics(width, height)
    out: dict[str, list] = {k: [] for k in ("rgb", "depth", "mask", "K", "T_world_camera")}
    for v in range(n_views):
        az = 2 * np.pi * v / n_views + rng.uniform(-0.3, 0.3)
        eye = np.array([0.65 * np.cos(az), 0.65 * np.sin(az), rng.uniform(0.45, 0.6)])
        T = look_at(eye, np.array([0.0, 0.0, 0.04]))
        us, vs = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
        dirs_c = np.stack([(us - K[0, 2]) / K[0, 0], (vs - K[1, 2]) / K[1, 1], np.ones_like(us)], -1).reshape(-1, 3)
        d = dirs_c @ T[:3, :3].T
        o = np.broadcast_to(T[:3, 3], d.shape)
        t_best = np.where(d[:, 2] < 0, -o[:, 2] / d[:, 2], np.inf)  # the table plane z = 0
        hit_xy = o + t_best[:, None] * d
        t_best = np.where(np.all(np.abs(hit_xy[:, :2]) < 0.6, axis=1), t_best, np.inf)
        label = np.zeros(len(d), np.uint16)
        for i, (c, R, s) in enumerate(zip(centers, Rs, sizes)):
            t = _ray_box(o, d, c, R, s / 2.0)
            closer = t < t_best
            t_best = np.where(closer, t, t_best)
            label[closer] = i + 1
        hit = np.isfinite(t_best)
        z = np.where(hit, t_best, 0.0)  # depth along the optical axis: t * (d_cam . z) with d_cam z = 1
        rgb = np.tile(np.array([0.55, 0.5, 0.45]), (len(d), 1)) + rng.normal(0, 0.02, (len(d), 3))
        for i, col in enumerate(colors):
            rgb[label == i + 1] = col + rng.normal(0, 0.02, ((label == i + 1).sum(), 3))
        rgb[~hit] = 0.1
        out["rgb"].append((np.clip(rgb, 0, 1) * 255).astype(np.uint8).reshape(height, width, 3))
        out["depth"].append(z.astype(np.float32).reshape(height, width))
        out["mask"].append(label.reshape(height, width))
        out["K"].append(K)
        out["T_world_camera"].append(T)
    gt = []
    for c, R, s in zip(centers, Rs, sizes):  # surface samples of each box
        p = rng.uniform(-0.5, 0.5, (n_gt, 3))
        ax = rng.integers(0, 3, n_gt)
        p[np.arange(n_gt), ax] = np.sign(p[np.arange(n_gt), ax]) * 0.5
        gt.append((p * s) @ R.T + c)
    scene = {k: np.stack(v) for k, v in out.items()}
    m = len(centers)
    scene.update(
        names=np.array([f"box{i}" for i in range(m)]), class_ids=np.array(["box"] * m),
        mask_ids=np.arange(1, m + 1), sizes=np.array(sizes),
        poses=np.array([np.concatenate([c, Rotation.from_matrix(R).as_quat()]) for c, R in zip(centers, Rs)]),
        symmetry=np.array(["none"] * m), gt_points=np.array(gt, dtype=np.float32),
        robot_mask=np.zeros_like(scene["mask"], dtype=bool),
    )
    return scene


def write_split(directory: str, split: str, seeds: range, **kwargs) -> None:
    """Write scene_<seed>.npz files (tabletop format) and a DONE marker."""
    import os

    d = os.path.join(directory, split)
    os.makedirs(d, exist_ok=True)
    for s in seeds:
        np.savez_compressed(os.path.join(d, f"scene_{s}.npz"), **make_scene(s, **kwargs))
    open(os.path.join(d, "DONE"), "w").close()
