"""Procedural textures (numpy images) for randomised object and table appearance.

``object_texture(rng)`` and ``surface_texture(rng)`` return (S, S, 3) uint8 images: plain colours with
shading noise, stripes, checkers, dots, smooth value noise, labels and wood grain for objects; wood,
tiles, speckled laminate, cloth and plain matte for the table and the floor. Colours are drawn in HSV
with a bias towards the moderate saturations of household objects.
"""

from __future__ import annotations

import colorsys
from collections.abc import Callable

import numpy as np

SIZE = 128


def random_colour(
    rng: np.random.Generator, sat: tuple[float, float] = (0.15, 0.95), val: tuple[float, float] = (0.25, 0.98)
) -> np.ndarray:
    """An RGB colour in [0, 1]; a tenth of the draws are near-grey (white, black, grey objects)."""
    h = rng.uniform()
    s = rng.uniform(0.0, 0.12) if rng.uniform() < 0.1 else rng.uniform(*sat)
    return np.array(colorsys.hsv_to_rgb(h, s, rng.uniform(*val)))


def value_noise(rng: np.random.Generator, size: int, cells: int) -> np.ndarray:
    """Smooth noise in [0, 1]: a random ``cells`` x ``cells`` grid, bilinearly upsampled (tileable)."""
    g = rng.random((cells, cells))
    t = np.arange(size) * cells / size
    i0 = np.floor(t).astype(int)
    f = t - i0
    f = f * f * (3 - 2 * f)
    i1 = (i0 + 1) % cells
    rows = g[i0] * (1 - f)[:, None] + g[i1] * f[:, None]
    return rows[:, i0] * (1 - f)[None] + rows[:, i1] * f[None]


def _grid(size: int) -> tuple[np.ndarray, np.ndarray]:
    v, u = np.mgrid[0:size, 0:size] / float(size)
    return u, v


def _mix(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
    return a[None, None] * (1 - w[..., None]) + b[None, None] * w[..., None]


def _plain(rng, size, c1, c2):
    return _mix(c1, c1 * 0.85, value_noise(rng, size, 8))


def _stripes(rng, size, c1, c2):
    u, v = _grid(size)
    a = rng.uniform(0, np.pi)
    f = rng.integers(2, 10)
    w = (np.sin(2 * np.pi * f * (np.cos(a) * u + np.sin(a) * v)) > rng.uniform(-0.5, 0.5)).astype(float)
    return _mix(c1, c2, w)


def _checker(rng, size, c1, c2):
    u, v = _grid(size)
    n = rng.integers(2, 9)
    return _mix(c1, c2, ((np.floor(u * n) + np.floor(v * n)) % 2).astype(float))


def _dots(rng, size, c1, c2):
    u, v = _grid(size)
    n = rng.integers(3, 9)
    r = rng.uniform(0.15, 0.4)
    d = np.hypot((u * n) % 1 - 0.5, (v * n) % 1 - 0.5)
    return _mix(c1, c2, (d < r).astype(float))


def _blotches(rng, size, c1, c2):
    w = value_noise(rng, size, int(rng.integers(3, 10)))
    return _mix(c1, c2, np.clip((w - 0.5) * rng.uniform(2, 8) + 0.5, 0, 1))


def _label(rng, size, c1, c2):
    u, v = _grid(size)
    img = _plain(rng, size, c1, c2)
    lo = rng.uniform(0.2, 0.5)
    band = (v > lo) & (v < lo + rng.uniform(0.2, 0.4))
    img[band] = c2
    c3 = random_colour(rng)
    for _ in range(int(rng.integers(2, 7))):
        u0, v0 = rng.uniform(0.05, 0.8), rng.uniform(lo, lo + 0.15)
        blk = (u > u0) & (u < u0 + rng.uniform(0.05, 0.2)) & (v > v0) & (v < v0 + rng.uniform(0.02, 0.06))
        img[blk] = c3
    return img


def _wood(rng, size, c1, c2, scale: float = 1.0):
    u, v = _grid(size)
    warp = value_noise(rng, size, 4) * rng.uniform(2, 6)
    rings = np.sin(2 * np.pi * (v * np.round(rng.uniform(4, 14) * scale) + warp))  # whole periods: tileable * 0.5 + 0.5
    fine = value_noise(rng, size, 32) * 0.25
    return _mix(c1, c1 * 0.6, np.clip(rings * 0.7 + fine, 0, 1))


def _tiles(rng, size, c1, c2):
    u, v = _grid(size)
    n = rng.integers(6, 14)
    grout = ((u * n) % 1 < 0.04) | ((v * n) % 1 < 0.04)
    img = _mix(c1, c1 * 0.9, value_noise(rng, size, 16))
    img[grout] = c2 * 0.8
    return img


def _speckle(rng, size, c1, c2):
    img = _mix(c1, c1 * 0.9, value_noise(rng, size, 8))
    sp = rng.random((size, size)) < rng.uniform(0.02, 0.12)
    img[sp] = c2
    return img


def _cloth(rng, size, c1, c2):
    u, v = _grid(size)
    n = rng.integers(40, 120)
    w = 0.5 + 0.25 * np.sin(2 * np.pi * n * u) * np.sin(2 * np.pi * n * v)
    return _mix(c1 * 0.85, c1, w)


OBJECT_PATTERNS: dict[str, Callable] = {
    "plain": _plain,
    "stripes": _stripes,
    "checker": _checker,
    "dots": _dots,
    "blotches": _blotches,
    "label": _label,
    "wood": _wood,
}
SURFACE_PATTERNS: dict[str, Callable] = {
    "wood": lambda rng, size, c1, c2: _wood(rng, size, c1, c2, scale=4.0),
    "tiles": _tiles,
    "speckle": _speckle,
    "cloth": _cloth,
    "plain": _plain,
}


def _finish(img: np.ndarray) -> np.ndarray:
    return np.clip(img * 255.0, 0, 255).astype(np.uint8)


def object_texture(rng: np.random.Generator, size: int = SIZE) -> np.ndarray:
    """A random object texture; half of them plain, the rest patterned in two colours."""
    c1, c2 = random_colour(rng), random_colour(rng)
    names = list(OBJECT_PATTERNS)
    p = np.array([0.4] + [0.6 / (len(names) - 1)] * (len(names) - 1))
    name = names[int(rng.choice(len(names), p=p))]
    return _finish(OBJECT_PATTERNS[name](rng, size, c1, c2))


def surface_texture(rng: np.random.Generator, size: int = 512) -> np.ndarray:
    """A random table or floor texture (mostly muted colours)."""
    c1 = random_colour(rng, sat=(0.0, 0.6), val=(0.2, 0.95))
    c2 = random_colour(rng, sat=(0.0, 0.5), val=(0.2, 0.95))
    names = list(SURFACE_PATTERNS)
    name = names[int(rng.integers(len(names)))]
    return _finish(SURFACE_PATTERNS[name](rng, size, c1, c2))
