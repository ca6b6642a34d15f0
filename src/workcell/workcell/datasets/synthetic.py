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
