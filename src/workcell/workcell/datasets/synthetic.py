"""Analytic ray-cast scenes of boxes on a table, in the tabletop format, for tests without the simulator.

Exact depth (no noise), exact masks and poses: lets the baseline and the evaluation be tested on
scenes whose answer is known, in milliseconds, and without pybullet. Not a training data source.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from workcell.geometry import matrix_to_quaternion


@dataclass(frozen=True)
class SynthBox:
    """A box standing on the table: centre xy, yaw (rad), full size (m), colour RGB 0-255."""

    xy: tuple[float, float]
    yaw: float
    size: tuple[float, float, float]
    colour: tuple[int, int, int] = (200, 40, 40)
    symmetry: str = "none"

    def R(self) -> np.ndarray:
        return Rotation.from_euler("z", self.yaw).as_matrix()

    def center(self) -> np.ndarray:
        return np.array([self.xy[0], self.xy[1], self.size[2] / 2.0])


def look_at(eye, target) -> np.ndarray:
    """T_world_optical (X right, Y down, Z forward) of a camera at eye looking at target."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


def intrinsics(res: int, fx: float | None = None) -> np.ndarray:
    f = fx if fx is not None else 164.0 * res / 128.0  # the sim's D435 at a square crop
    return np.array([[f, 0.0, (res - 1) / 2.0], [0.0, f, (res - 1) / 2.0], [0.0, 0.0, 1.0]])


def render(boxes: list[SynthBox], T_world_camera: np.ndarray, K: np.ndarray, res: int, table_half: float = 0.5):
    """(rgb (H, W, 3) uint8, depth (H, W) float32, mask (H, W) uint16) of the scene."""
    vs, us = np.mgrid[0:res, 0:res]
    dirs_cam = np.stack([(us - K[0, 2]) / K[0, 0], (vs - K[1, 2]) / K[1, 1], np.ones_like(us, float)], -1).reshape(
        -1, 3
    )
    R, o = T_world_camera[:3, :3], T_world_camera[:3, 3]
    dirs = dirs_cam @ R.T  # world direction per pixel, with optical z = 1
    best = np.full(len(dirs), np.inf)
    label = np.zeros(len(dirs), np.uint16)
    colour = np.zeros((len(dirs), 3), np.uint8)
    # table z = 0
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -o[2] / dirs[:, 2]
    hit = (t > 0) & np.isfinite(t)
    p = o + t[:, None] * dirs
    hit &= (np.abs(p[:, 0]) < table_half) & (np.abs(p[:, 1]) < table_half)
    best[hit] = t[hit]
    checker = (np.floor(p[:, 0] / 0.05) + np.floor(p[:, 1] / 0.05)) % 2 == 0
    colour[hit] = np.where(checker[hit, None], [150, 150, 140], [120, 120, 110])
    for k, b in enumerate(boxes, start=1):
        Rb, c, h = b.R(), b.center(), np.asarray(b.size) / 2.0
        lo = (o - c) @ Rb
        ld = dirs @ Rb
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (-h - lo) / ld
            t2 = (h - lo) / ld
        tmin = np.nanmax(np.minimum(t1, t2), axis=1)
        tmax = np.nanmin(np.maximum(t1, t2), axis=1)
        hit = (tmax >= tmin) & (tmin > 0) & (tmin < best)
        best[hit] = tmin[hit]
        label[hit] = k
        colour[hit] = b.colour
    ok = np.isfinite(best)
    depth = np.where(ok, best, 0.0).astype(np.float32)  # t is optical z because dirs have z = 1
    return colour.reshape(res, res, 3), depth.reshape(res, res), label.reshape(res, res)


def box_surface_points(b: SynthBox, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 3) points uniformly on the box surface, in world."""
    s = np.asarray(b.size)
    areas = np.array([s[1] * s[2], s[1] * s[2], s[0] * s[2], s[0] * s[2], s[0] * s[1], s[0] * s[1]])
    face = rng.choice(6, size=n, p=areas / areas.sum())
    u = rng.uniform(-0.5, 0.5, (n, 3)) * s
    axis, sign = face // 2, np.where(face % 2 == 0, -0.5, 0.5)
    u[np.arange(n), axis] = sign * s[axis]
    return (u @ b.R().T + b.center()).astype(np.float32)


def scene_sample(boxes: list[SynthBox], seed: int = 0, res: int = 64, n_views: int = 4, n_points: int = 512) -> dict:
    """A tabletop-format sample (see format.KEYS['tabletop']) of the given boxes."""
    rng = np.random.default_rng(seed)
    rgbs, depths, masks, Ks, Ts = [], [], [], [], []
    for v in range(n_views):
        az = 2 * np.pi * v / n_views
        T = look_at((0.6 * np.cos(az), 0.6 * np.sin(az), 0.5), (0.0, 0.0, 0.03))
        K = intrinsics(res)
        rgb, depth, mask = render(boxes, T, K, res)
        rgbs.append(rgb), depths.append(depth), masks.append(mask), Ks.append(K), Ts.append(T)
    n = len(boxes)
    return {
        "rgb": np.stack(rgbs),
        "depth": np.stack(depths),
        "mask": np.stack(masks),
        "robot_mask": np.zeros((n_views, res, res), bool),
        "K": np.stack(Ks),
        "T_world_camera": np.stack(Ts),
        "names": np.array([f"box_{i}" for i in range(n)]),
        "class_ids": np.array([f"box_{i}" for i in range(n)]),
        "mask_ids": np.arange(1, n + 1, dtype=np.int32),
        "poses": np.array([np.concatenate([b.center(), matrix_to_quaternion(b.R())]) for b in boxes]).reshape(-1, 7),
        "sizes": np.array([b.size for b in boxes], float).reshape(-1, 3),
        "symmetry": np.array([b.symmetry for b in boxes]),
        "gt_points": np.stack([box_surface_points(b, n_points, rng) for b in boxes])
        if n
        else np.zeros((0, n_points, 3)),
        "seed": np.int64(seed),
    }


def random_boxes(rng: np.random.Generator, n: int) -> list[SynthBox]:
    """n non-overlapping random boxes near the table centre."""
    out: list[SynthBox] = []
    while len(out) < n:
        size = tuple(rng.uniform([0.04, 0.05, 0.05], [0.08, 0.12, 0.14]))
        xy = tuple(rng.uniform(-0.15, 0.15, 2))
        if all(np.hypot(xy[0] - b.xy[0], xy[1] - b.xy[1]) > 0.11 for b in out):
            colour = tuple(int(c) for c in rng.integers(30, 230, 3))
            out.append(SynthBox(xy, float(rng.uniform(-np.pi, np.pi)), size, colour))
    return out


def video_sample(
    boxes: list[SynthBox], velocity_xy: np.ndarray, seed: int = 0, res: int = 64, n_frames: int = 6
) -> dict:
    """A pushing-format video: the boxes slide by ``velocity_xy`` (n, 2) metres per frame, front camera."""
    T = look_at((0.6, 0.0, 0.5), (0.0, 0.0, 0.03))
    K = intrinsics(res)
    frames, poses = [], []
    for t in range(n_frames):
        moved = [
            SynthBox((b.xy[0] + t * v[0], b.xy[1] + t * v[1]), b.yaw, b.size, b.colour)
            for b, v in zip(boxes, velocity_xy)
        ]
        frames.append(render(moved, T, K, res))
        poses.append([np.concatenate([b.center(), matrix_to_quaternion(b.R())]) for b in moved])
    n = len(boxes)
    return {
        "rgb": np.stack([f[0] for f in frames]),
        "depth": np.stack([f[1] for f in frames]),
        "mask": np.stack([f[2] for f in frames]),
        "robot_mask": np.zeros((n_frames, res, res), bool),
        "K": K,
        "T_world_camera": T,
        "names": np.array([f"box_{i}" for i in range(n)]),
        "class_ids": np.array([f"box_{i}" for i in range(n)]),
        "mask_ids": np.arange(1, n + 1, dtype=np.int32),
        "poses": np.array(poses).reshape(n_frames, n, 7),
        "sizes": np.array([b.size for b in boxes], float).reshape(-1, 3),
        "symmetry": np.array([b.symmetry for b in boxes]),
        "push_start": np.zeros(3),
        "push_end": np.zeros(3),
        "ee_positions": np.zeros((n_frames, 3)),
        "seed": np.int64(seed),
    }


def write_synthetic_dataset(
    root, kind: str = "tabletop", n: int = 4, split: str = "test", res: int = 64, seed: int = 0
) -> None:
    """A small complete dataset directory of analytic scenes (tabletop, pairs or pushing), for tests."""
    from pathlib import Path

    from workcell.datasets.format import (
        DONE_MARKER,
        FORMAT_VERSION,
        META_FILE,
        SEED_BASES,
        scene_path,
        write_json_atomic,
        write_npz_atomic,
    )

    root = Path(root)
    rng = np.random.default_rng(seed)
    write_json_atomic(
        root / META_FILE,
        {
            "kind": kind,
            "format_version": FORMAT_VERSION,
            "object_set": "synthetic",
            "generator": {"synthetic": True},
            "catalogue": [],
            "seed_ranges": {},
            "splits": {split: {"first_seed": SEED_BASES[split], "count": n}},
        },
    )
    for i in range(n):
        s = SEED_BASES[split] + i
        boxes = random_boxes(rng, int(rng.integers(2, 4)))
        if kind == "tabletop":
            sample = scene_sample(boxes, seed=s, res=res, n_views=2, n_points=256)
        elif kind == "pairs":
            a = scene_sample(boxes, seed=s, res=res, n_views=1, n_points=64)
            order = rng.permutation(len(boxes))
            moved = [
                SynthBox(tuple(-np.array(boxes[k].xy)), boxes[k].yaw + 0.5, boxes[k].size, boxes[k].colour)
                for k in range(len(boxes))
            ]
            b = scene_sample([moved[k] for k in order], seed=s, res=res, n_views=1, n_points=64)
            b["names"], b["class_ids"] = a["names"][order], a["class_ids"][order]
            sample = {
                **{f"a_{k}": v for k, v in a.items() if k != "seed"},
                **{f"b_{k}": v for k, v in b.items() if k != "seed"},
                "seed": np.int64(s),
            }
        elif kind == "pushing":
            vel = np.zeros((len(boxes), 2))
            vel[0] = rng.uniform(-0.01, 0.01, 2)
            sample = video_sample(boxes, vel, seed=s, res=res)
        else:
            raise ValueError(f"no synthetic {kind}")
        write_npz_atomic(scene_path(root, split, kind, s), sample)
    (root / split / DONE_MARKER).write_text(f"{n}\n")
