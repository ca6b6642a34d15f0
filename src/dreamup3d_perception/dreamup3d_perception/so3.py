"""Minimum-volume box pose search over a HEALPix-based SO(3) grid (thesis 5.3.1, eq. 5.5).

The grid is the equivolumetric one of the Implicit-PDF work: level L has 12 * 4^L sphere points
(healpy, nside = 2^L) times 6 * 2^L tilts, R = Rz(azimuth) Ry(polar) Rz(tilt).
For a point set, every grid rotation R gives the axis-aligned box of R^T p; all rotations whose
volume is within (1 + beta) of the minimum are kept and the one closest (geodesic angle) to a
reference rotation (identity in the first frame, the previous rotation afterwards) is chosen.
An optional local refinement then shrinks the box around that choice (finer than the grid), and the
final frame is the one of the box's 24 equal-volume axis relabellings that is closest to the reference
(the exact form of the axis-swap ambiguity the tolerance rule addresses; the grid only samples it).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import healpy
import numpy as np
from scipy.spatial import ConvexHull, QhullError
from scipy.spatial.transform import Rotation


def _rz(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    R = np.zeros((len(a), 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
    return R


def _ry(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    R = np.zeros((len(a), 3, 3))
    R[:, 0, 0], R[:, 0, 2], R[:, 2, 0], R[:, 2, 2], R[:, 1, 1] = c, s, -s, c, 1.0
    return R


@lru_cache(maxsize=8)
def healpix_so3_grid(level: int) -> np.ndarray:
    """(12 * 4^L * 6 * 2^L, 3, 3) rotation matrices (level 1: 576, 2: 4,608, 3: 36,864)."""
    nside = 2**level
    npix = healpy.nside2npix(nside)
    x, y, z = healpy.pix2vec(nside, np.arange(npix))
    polar = np.arccos(np.clip(z, -1.0, 1.0))
    azimuth = np.arctan2(y, x)
    n_tilt = 6 * 2**level
    tilts = np.linspace(0.0, 2.0 * np.pi, n_tilt, endpoint=False)
    R1 = _rz(azimuth) @ _ry(polar)  # (npix, 3, 3)
    R = np.einsum("pij,tjk->ptik", R1, _rz(tilts)).reshape(-1, 3, 3)
    R.setflags(write=False)
    return R


@dataclass
class BoxFit:
    """A fitted box: center (3,), R (3, 3) box axes in the points' frame, size (3,) full extents."""

    center: np.ndarray
    R: np.ndarray
    size: np.ndarray

    @property
    def volume(self) -> float:
        return float(np.prod(self.size))


@lru_cache(maxsize=8)
def _flat_transposed(level: int) -> np.ndarray:
    """(G * 3, 3) rows of every R^T, float32, so that one GEMM rotates the points by all of them."""
    R = healpix_so3_grid(level)
    return np.ascontiguousarray(R.transpose(0, 2, 1).reshape(-1, 3).astype(np.float32))


def _extents(pts: np.ndarray, Rs: np.ndarray, flat: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """min and max (G, 3) of R^T p over the points, for every R (G, 3, 3)."""
    if flat is None:
        flat = np.ascontiguousarray(Rs.transpose(0, 2, 1).reshape(-1, 3).astype(np.float32))
    q = (flat @ pts.astype(np.float32).T).reshape(len(Rs), 3, -1)  # (G, 3, P) = R^T p per rotation
    return q.min(axis=2).astype(np.float64), q.max(axis=2).astype(np.float64)


def hull_points(pts: np.ndarray) -> np.ndarray:
    """The convex-hull vertices (the box of a point set only depends on them); all points if degenerate."""
    if len(pts) < 8:
        return pts
    try:
        return pts[ConvexHull(pts).vertices]
    except QhullError:
        return pts


def _local_rotations(step_rad: float) -> np.ndarray:
    g = np.array([-1.0, 0.0, 1.0]) * step_rad
    rv = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    return Rotation.from_rotvec(rv).as_matrix()  # (27, 3, 3)


def min_volume_box(pts: np.ndarray, level: int = 2, beta: float = 0.01, reference: np.ndarray | None = None,
                   refine_steps: int = 4, max_points: int = 600, rng: np.random.Generator | None = None) -> BoxFit:
    """Minimum-volume oriented box of (P, 3) points with the tolerance + closest-to-reference rule."""
    pts = np.asarray(pts, dtype=np.float64)
    if len(pts) > 4 * max_points:
        rng = rng if rng is not None else np.random.default_rng(0)
        pts = pts[rng.choice(len(pts), 4 * max_points, replace=False)]
    sub = hull_points(pts)
    ref = np.eye(3) if reference is None else np.asarray(reference, float)
    Rs = healpix_so3_grid(level)
    lo, hi = _extents(sub, Rs, _flat_transposed(level))
    vol = np.prod(np.maximum(hi - lo, 1e-6), axis=1)  # (G,)
    ok = np.flatnonzero(vol <= vol.min() * (1.0 + beta))
    # geodesic angle to the reference: arccos((tr(R ref^T) - 1) / 2), i.e. the largest trace
    tr = np.einsum("gij,ij->g", Rs[ok], ref)
    R = Rs[ok[int(np.argmax(tr))]]
    step = (8.0 * np.pi**2 / len(Rs)) ** (1.0 / 3.0) / 2.0  # about half the grid spacing
    for _ in range(refine_steps):
        cand = R @ _local_rotations(step)  # (27, 3, 3) perturbations in the box frame
        lo, hi = _extents(sub, cand)
        vol_c = np.prod(np.maximum(hi - lo, 1e-6), axis=1)
        R = cand[int(np.argmin(vol_c))]
        step /= 2.0
    q = sub @ R
    lo, hi = q.min(axis=0), q.max(axis=0)
    center, size = R @ ((lo + hi) / 2.0), hi - lo
    # a box is the same box under its 24 axis permutations/flips (equal volume): keep the one nearest the reference
    P = box_symmetries()
    cand = R @ P  # (24, 3, 3)
    best = int(np.argmax(np.einsum("gij,ij->g", cand, ref)))
    return BoxFit(center=center, R=cand[best], size=np.abs(P[best].T) @ size)


@lru_cache(maxsize=1)
def box_symmetries() -> np.ndarray:
    """(24, 3, 3) proper signed permutation matrices (the rotation group of a box's axis frame)."""
    import itertools

    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            M = np.zeros((3, 3))
            M[perm, range(3)] = signs
            if np.linalg.det(M) > 0:
                out.append(M)
    return np.array(out)


def geodesic(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """Eq. 5.5: arccos((tr(Ra Rb^-1) - 1) / 2)."""
    return float(np.arccos(np.clip((np.trace(Ra @ Rb.T) - 1.0) / 2.0, -1.0, 1.0)))
