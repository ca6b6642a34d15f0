"""RealSense-like sensor noise for the simulated RGB-D camera.

Depth (applied to the clean optical-frame Z image, in this order):
1. missing returns at grazing angles: a pixel whose surface normal makes an angle
   theta with the viewing ray is dropped with probability clip((theta - grazing_start) /
   (grazing_end - grazing_start), 0, 1) (normals from central differences of the
   deprojected points on a 2x-subsampled image);
2. missing returns at depth edges: a pixel next to a depth jump larger than edge_jump is
   dropped with probability edge_drop (stereo matching fails at occlusion boundaries);
3. random speckle dropouts with probability dropout;
4. axial noise: Gaussian with sigma(z) = axial_a + axial_b * z^2 (metres), the quadratic
   growth of stereo depth error with distance;
5. returns outside [depth_min, depth_max] are 0;
6. quantisation to ``quantum`` (1 mm: the 16UC1 unit).
Colour: a per-frame gain N(1, gain_sigma) and per-pixel Gaussian noise with sigma
``color_sigma`` (in 0-255 units, rounded to integers), clipped to uint8.

Every random number comes from the numpy Generator passed in, so the same seed gives
bit-identical images. Gaussian draws are windows of a fixed table of 2^22 standard normals
at an offset drawn from the generator (one draw per image instead of one per pixel: 640x480
colour noise in about 2 ms instead of 11 ms); windows at different offsets are independent
samples.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from workcell.errors import ConfigError


@dataclass
class NoiseConfig:
    """Parameters of the sensor noise model (see the module docstring). Units: metres, radians."""

    axial_a: float = 0.0008
    axial_b: float = 0.0018
    grazing_start: float = np.deg2rad(72.0)
    grazing_end: float = np.deg2rad(86.0)
    edge_jump: float = 0.02
    edge_drop: float = 0.5
    dropout: float = 0.002
    quantum: float = 0.001
    color_sigma: float = 2.0
    gain_sigma: float = 0.02

    def validate(self) -> None:
        for name in ("axial_a", "axial_b", "edge_jump", "quantum", "color_sigma", "gain_sigma"):
            if getattr(self, name) < 0:
                raise ConfigError(f"noise.{name} must be >= 0")
        for name in ("edge_drop", "dropout"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"noise.{name} must be in [0, 1]")
        if not 0 < self.grazing_start < self.grazing_end <= np.pi / 2:
            raise ConfigError("noise: need 0 < grazing_start < grazing_end <= pi/2")


_TABLE_SIZE = 1 << 22
_tables: dict[str, np.ndarray] = {}


def _normal_table() -> np.ndarray:
    if "normal" not in _tables:
        _tables["normal"] = np.random.default_rng(20240601).standard_normal(_TABLE_SIZE, dtype=np.float32)
    return _tables["normal"]


def _color_table(sigma: float) -> np.ndarray:
    key = f"color{sigma!r}"
    if key not in _tables:
        _tables[key] = np.rint(_normal_table() * np.float32(sigma)).astype(np.int16)
    return _tables[key]


def _window(table: np.ndarray, shape: tuple[int, ...], rng: np.random.Generator) -> np.ndarray:
    n = int(np.prod(shape))
    if n > table.size // 2:
        raise ValueError(f"image of {n} values is too large for the noise table")
    off = int(rng.integers(0, table.size - n))
    return table[off:off + n].reshape(shape)


@functools.lru_cache(maxsize=8)
def _rays(H: int, W: int, fx: float, fy: float, cx: float, cy: float) -> tuple[np.ndarray, np.ndarray]:
    """(1, W) and (H, 1) float32 ray slopes (u - cx) / fx and (v - cy) / fy; they depend
    only on the intrinsics, so they are made once per camera (read-only)."""
    u = ((np.arange(W, dtype=np.float32) - cx) / fx)[None, :]
    v = ((np.arange(H, dtype=np.float32) - cy) / fy)[:, None]
    u.flags.writeable = False
    v.flags.writeable = False
    return u, v


def _cos_incidence(z: np.ndarray, fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """|cos| of the angle between the surface normal (from central differences of the
    deprojected points) and the viewing ray, per pixel; 1 at the image border.
    (Same arithmetic, in the same order, as the plain formulas in the comments: only the
    temporaries are reused.)"""
    H, W = z.shape
    u, v = _rays(H, W, float(fx), float(fy), float(cx), float(cy))
    X = z * u
    Y = z * v
    c = np.ones((H, W), np.float32)
    # central differences on the interior: a = d/du, b = d/dv of (X, Y, z)
    ax = X[1:-1, 2:] - X[1:-1, :-2]
    ay = Y[1:-1, 2:] - Y[1:-1, :-2]
    az = z[1:-1, 2:] - z[1:-1, :-2]
    bx = X[2:, 1:-1] - X[:-2, 1:-1]
    by = Y[2:, 1:-1] - Y[:-2, 1:-1]
    bz = z[2:, 1:-1] - z[:-2, 1:-1]
    t = np.empty_like(ax)
    # n = a x b
    nx = ay * bz
    nx -= np.multiply(az, by, out=t)
    ny = az * bx
    ny -= np.multiply(ax, bz, out=t)
    nz = np.multiply(ax, by, out=ax)
    nz -= np.multiply(ay, bx, out=t)
    px, py, pz = X[1:-1, 1:-1], Y[1:-1, 1:-1], z[1:-1, 1:-1]
    # num = |n . p|, den = sqrt(|n|^2 |p|^2)
    num = nx * px
    num += np.multiply(ny, py, out=t)
    num += np.multiply(nz, pz, out=t)
    np.abs(num, out=num)
    nn = np.multiply(nx, nx, out=nx)
    nn += np.multiply(ny, ny, out=ny)
    nn += np.multiply(nz, nz, out=nz)
    pp = np.multiply(px, px, out=ay)
    pp += np.multiply(py, py, out=t)
    pp += np.multiply(pz, pz, out=t)
    den = np.multiply(nn, pp, out=nn)
    np.sqrt(den, out=den)
    inner = c[1:-1, 1:-1]
    with np.errstate(invalid="ignore", divide="ignore"):
        np.divide(num, den, out=inner)
    inner[~(den > 0)] = 1.0
    return c


def apply_depth_noise(depth: np.ndarray, K: np.ndarray, cfg: NoiseConfig, rng: np.random.Generator,
                      depth_min: float, depth_max: float) -> np.ndarray:
    """Noisy float32 depth (metres, 0 = no return) from a clean optical-Z image."""
    z = depth.astype(np.float32)
    valid = z > 0
    fx, fy, cx, cy = float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])
    # incidence angles on a 2x-subsampled image (a smooth quantity), used at full size
    H, W = z.shape
    half = H >= 64 and W >= 64
    zs = np.ascontiguousarray(z[::2, ::2]) if half else z
    f = 2.0 if half else 1.0
    cos_t = _cos_incidence(zs, fx / f, fy / f, (cx + 0.5) / f - 0.5, (cy + 0.5) / f - 0.5)
    p_small = np.zeros(zs.shape, np.float32)
    steep = cos_t < np.cos(cfg.grazing_start)  # arccos only where it matters
    theta = np.arccos(np.clip(cos_t[steep], 0.0, 1.0))
    p_small[steep] = np.clip((theta - cfg.grazing_start) / (cfg.grazing_end - cfg.grazing_start), 0.0, 1.0)
    if half:  # each subsampled value on its 2x2 block
        h, w = p_small.shape
        p_drop = np.empty((2 * h, 2 * w), np.float32)
        p_drop[0::2, 0::2] = p_small
        p_drop[0::2, 1::2] = p_small
        p_drop[1::2] = p_drop[0::2]
        p_drop = p_drop[:H, :W]
    else:
        p_drop = p_small
    # depth edges: jump to any 4-neighbour larger than edge_jump
    jump = np.zeros(z.shape, dtype=bool)
    dx = np.abs(np.subtract(z[:, 1:], z[:, :-1])) > cfg.edge_jump
    dy = np.abs(np.subtract(z[1:], z[:-1])) > cfg.edge_jump
    jump[:, 1:] |= dx
    jump[:, :-1] |= dx
    jump[1:, :] |= dy
    jump[:-1, :] |= dy
    np.maximum(p_drop, cfg.edge_drop, out=p_drop, where=jump)
    np.maximum(p_drop, cfg.dropout, out=p_drop)
    u = rng.random(z.shape, dtype=np.float32)
    keep = np.greater_equal(u, p_drop, out=jump)
    keep &= valid
    # out = z + N(0, 1) * (axial_a + axial_b * z^2), evaluated as ((b * z) * z + a) * n + z
    out = np.multiply(z, np.float32(cfg.axial_b), out=u)
    out *= z
    out += np.float32(cfg.axial_a)
    out *= _window(_normal_table(), z.shape, rng)
    out += z
    keep &= out >= depth_min
    keep &= out <= depth_max
    if cfg.quantum > 0:
        q = np.float32(cfg.quantum)
        np.divide(out, q, out=out)
        np.rint(out, out=out)
        out *= q
    np.logical_not(keep, out=keep)
    out[keep] = 0.0
    return out


def clean_depth(depth: np.ndarray, depth_min: float, depth_max: float, quantum: float = 0.0) -> np.ndarray:
    """The noise-free image: only the sensor range (and optionally quantisation) applied."""
    z = depth.astype(np.float32)
    if quantum > 0:
        z = (np.round(z / quantum) * quantum).astype(np.float32)
    return np.where((z >= depth_min) & (z <= depth_max), z, 0.0).astype(np.float32)


def apply_color_noise(rgb: np.ndarray, cfg: NoiseConfig, rng: np.random.Generator) -> np.ndarray:
    gain = 1.0 + cfg.gain_sigma * float(rng.standard_normal())
    # the gain as a lookup table on the 256 grey levels, then the integer per-pixel noise
    lut = np.clip(np.rint(np.arange(256) * gain), 0, 255).astype(np.uint8)
    a = np.ascontiguousarray(rgb, dtype=np.uint8)
    if a.size % 2 == 0 and np.little_endian:
        # the same table on byte pairs (a uint16 view: lo + 256 * hi -> lut[lo] + 256 * lut[hi]),
        # half the lookups
        pairs = (lut[:, None].astype(np.uint16) << 8 | lut[None, :]).reshape(-1)
        gained = np.take(pairs, a.reshape(-1).view(np.uint16)).view(np.uint8).reshape(a.shape)
    else:
        gained = np.take(lut, a)
    noisy = gained.astype(np.int16)
    noisy += _window(_color_table(cfg.color_sigma), rgb.shape, rng)
    np.clip(noisy, 0, 255, out=noisy)
    return noisy.astype(np.uint8)
