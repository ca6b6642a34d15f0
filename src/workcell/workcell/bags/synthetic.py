"""A deterministic synthetic RGB-D stream for tests and benchmarks (pure numpy, no rclpy).

A camera looks straight down at the table from ``height`` metres; ``n_boxes`` coloured
boxes slide slowly across it. Frame ``i`` is a pure function of (config, i), so a test
can regenerate exactly what a publisher sent. Depth is 16UC1 millimetres.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from workcell.geometry import matrix_to_quaternion


@dataclass(frozen=True)
class SyntheticConfig:
    """Size, rate and content of the stream."""

    width: int = 640
    height_px: int = 480
    rate_hz: float = 30.0
    camera_height_m: float = 0.8
    n_boxes: int = 3
    box_height_m: float = 0.06
    noise: bool = False
    """Add deterministic per-frame pixel noise (makes compression realistic)."""
    start_ns: int = 1_700_000_000_000_000_000
    """Stamp of frame 0 (the stream's time base)."""


def intrinsics(cfg: SyntheticConfig) -> np.ndarray:
    f = 0.9 * cfg.width  # ~ a D435's 69 deg horizontal field of view
    return np.array([[f, 0.0, cfg.width / 2.0], [0.0, f, cfg.height_px / 2.0], [0.0, 0.0, 1.0]])


def T_world_camera(cfg: SyntheticConfig) -> np.ndarray:
    """Optical frame looking down: x_c = x_w, y_c = -y_w, z_c = -z_w, at (0, 0, h)."""
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[2, 3] = cfg.camera_height_m
    return T


def camera_quaternion(cfg: SyntheticConfig) -> np.ndarray:
    return matrix_to_quaternion(T_world_camera(cfg)[:3, :3])


def stamp_ns(cfg: SyntheticConfig, i: int) -> int:
    return cfg.start_ns + int(round(i * 1e9 / cfg.rate_hz))


def frame(cfg: SyntheticConfig, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rgb (H, W, 3) uint8, depth (H, W) uint16 mm, mask (H, W) uint16) of frame ``i``."""
    H, W = cfg.height_px, cfg.width
    rgb = np.empty((H, W, 3), np.uint8)
    rgb[:] = (120, 110, 100)
    depth = np.full((H, W), int(round(cfg.camera_height_m * 1000)), np.uint16)
    mask = np.zeros((H, W), np.uint16)
    colours = [(200, 40, 40), (40, 160, 60), (40, 60, 200), (200, 180, 40), (160, 40, 160)]
    for k in range(cfg.n_boxes):
        bw, bh = W // 8, H // 6
        u0 = int((W * (0.15 + 0.25 * k) + 2 * i) % (W - bw))
        v0 = int(H * (0.3 + 0.15 * (k % 2)))
        rgb[v0 : v0 + bh, u0 : u0 + bw] = colours[k % len(colours)]
        depth[v0 : v0 + bh, u0 : u0 + bw] = int(round((cfg.camera_height_m - cfg.box_height_m * (1 + k % 2)) * 1000))
        mask[v0 : v0 + bh, u0 : u0 + bw] = k + 1
    if cfg.noise:
        n_rgb, n_depth = _noise(H, W, i % NOISE_PATTERNS)
        np.bitwise_xor(rgb, n_rgb, out=rgb)  # flips the 3 low bits: +-7 levels, cheap
        depth += n_depth  # 0..3 mm
    return rgb, depth, mask


NOISE_PATTERNS = 16
"""Distinct noise images, cycled (drawing fresh noise per frame costs a publisher ~20 ms)."""


@lru_cache(maxsize=NOISE_PATTERNS)
def _noise(H: int, W: int, k: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(k)
    return rng.integers(0, 8, (H, W, 3), dtype=np.uint8), rng.integers(0, 4, (H, W), dtype=np.uint16)
