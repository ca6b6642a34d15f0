"""The reaching trial: can the tool, held from behind the boundary, touch the target without touching an obstacle?

This is the geometric applicability check of thesis section 3.7, done exactly in 2D on the tool's
top-down footprint (the union of the projections of its mesh's up-facing triangles, so the same test
judges a generated tool and a decoded mesh alike):

- contact points: the corners of the footprint's convex hull (the tool's extremities) and about
  ``n_samples`` points of a regular grid inside the footprint (the thesis samples 100 interior points;
  a grid makes the trial a deterministic function of the footprint, whatever its triangulation);
- for each contact point and each rotation of the tool between -60 and +60 degrees from the y axis
  (``n_angles`` steps), the tool is placed rigidly so that the contact point lies on the target centre;
- the pose is a success when part of the tool lies behind the boundary line (y <= 0: the robot, which
  stays outside the workspace, can hold it there) and no footprint triangle overlaps an obstacle
  (separating-axis test of each triangle against each axis-aligned obstacle rectangle, exact).

The trial succeeds when any pose succeeds; it returns that pose. Touching an obstacle edge without
overlap (less than ``tolerance``) is not a collision.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tool_synthesis.geometry import Mesh, footprint_triangles
from tool_synthesis.scenarios import BOUNDARY_Y, Task


@dataclass(frozen=True)
class TrialConfig:
    """n_samples: interior contact points (about). n_angles: rotations in [-max_angle, max_angle].
    tolerance: overlap (m) below which a contact with an obstacle is not a collision.
    """

    n_samples: int = 100
    n_angles: int = 49
    max_angle_deg: float = 60.0
    tolerance: float = 1e-6
    chunk: int = 256  # poses tested at once


@dataclass(frozen=True)
class TrialResult:
    """success; pose (angle_deg, tx, ty) of the first successful placement (tool frame -> task frame)."""

    success: bool
    angle_deg: float = float("nan")
    translation: tuple[float, float] = (float("nan"), float("nan"))
    poses_tested: int = 0


def _hull(points: np.ndarray) -> np.ndarray:
    """Convex hull vertices (Andrew's monotone chain), without collinear points."""
    pts = np.unique(np.round(points, 9), axis=0)
    if len(pts) < 3:
        return pts

    def half(seq: np.ndarray) -> list:
        out: list = []
        for p in seq:
            while len(out) >= 2:
                (ax, ay), (bx, by) = out[-2], out[-1]
                if (bx - ax) * (p[1] - ay) - (by - ay) * (p[0] - ax) > 1e-9:
                    break
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])


def inside_footprint(points: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """(N,) True where a point lies in (or on) any footprint triangle."""
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]  # (T, 2)
    p = points[:, None]  # (N, 1, 2)

    def cross(u: np.ndarray, v: np.ndarray, q: np.ndarray) -> np.ndarray:
        return (v[..., 0] - u[..., 0]) * (q[..., 1] - u[..., 1]) - (v[..., 1] - u[..., 1]) * (q[..., 0] - u[..., 0])

    c0, c1, c2 = cross(a, b, p), cross(b, c, p), cross(c, a, p)
    eps = 1e-12
    return (((c0 >= -eps) & (c1 >= -eps) & (c2 >= -eps)) | ((c0 <= eps) & (c1 <= eps) & (c2 <= eps))).any(1)


def _area(tris: np.ndarray, lo: np.ndarray, hi: np.ndarray, cell: float = 0.01) -> float:
    """The footprint's area, counted on a grid of ``cell`` (overlapping triangles count once)."""
    xs = np.arange(lo[0] + cell / 2, hi[0], cell)
    ys = np.arange(lo[1] + cell / 2, hi[1], cell)
    grid = np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2)
    return max(float(inside_footprint(grid, tris).sum()) * cell * cell, cell * cell)


def contact_points(tris: np.ndarray, n_samples: int) -> np.ndarray:
    """Candidate contact points of a footprint: its convex hull's corners (the tool's extremities) and the
    points of a regular grid inside it, spaced so that about ``n_samples`` fall inside; the grid is
    anchored at the footprint's bounding box, so the points depend on the footprint, not on its
    triangulation: (C, 2)."""
    verts = tris.reshape(-1, 2)
    hull = _hull(verts)
    if n_samples <= 0 or len(tris) == 0:
        return hull
    lo, hi = verts.min(0), verts.max(0)
    area = _area(tris, lo, hi)
    h = max(float(np.sqrt(area / n_samples)), 1e-4)
    xs = np.arange(lo[0] + h / 2, hi[0], h)
    ys = np.arange(lo[1] + h / 2, hi[1], h)
    grid = np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2)
    return np.concatenate([hull, grid[inside_footprint(grid, tris)]])


def _rotations(angles_deg: np.ndarray) -> np.ndarray:
    a = np.deg2rad(angles_deg)
    c, s = np.cos(a), np.sin(a)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # (A, 2, 2)


def _overlaps(tris: np.ndarray, rects: np.ndarray, tol: float) -> np.ndarray:
    """tris (N, T, 3, 2) posed triangles, rects (K, 4): (N,) True where any triangle overlaps any rect."""
    lo, hi = tris.min(2), tris.max(2)  # (N, T, 2)
    r0, r1 = rects[:, :2], rects[:, 2:]  # (K, 2)
    # axes x and y (the rectangle's): interval overlap deeper than tol on both
    box = (np.minimum(hi[:, :, None], r1[None, None]) - np.maximum(lo[:, :, None], r0[None, None]) > tol).all(-1)
    if not box.any():
        return np.zeros(tris.shape[0], dtype=bool)
    n, t = np.nonzero(box.any(-1))  # candidate triangles only
    tri = tris[n, t]  # (M, 3, 2)
    corners = np.stack([rects[:, [0, 1]], rects[:, [2, 1]], rects[:, [2, 3]], rects[:, [0, 3]]], 1)  # (K, 4, 2)
    hit = box[n, t]  # (M, K)
    for k in range(3):
        edge = tri[:, (k + 1) % 3] - tri[:, k]
        normal = np.stack([-edge[:, 1], edge[:, 0]], -1)
        normal /= np.linalg.norm(normal, axis=1, keepdims=True).clip(1e-12)
        pt = np.einsum("mvd,md->mv", tri, normal)  # (M, 3)
        pr = np.einsum("kcd,md->mkc", corners, normal)  # (M, K, 4)
        depth = np.minimum(pt.max(1)[:, None], pr.max(2)) - np.maximum(pt.min(1)[:, None], pr.min(2))
        hit &= depth > tol
    out = np.zeros(tris.shape[0], dtype=bool)
    np.logical_or.at(out, n, hit.any(1))
    return out


def check_footprint(tris: np.ndarray, task: Task, cfg: TrialConfig | None = None) -> TrialResult:
    """The trial for a footprint given as 2D triangles (T, 3, 2) in the tool frame."""
    cfg = cfg or TrialConfig()
    tris = np.asarray(tris, dtype=np.float64)
    if len(tris) == 0:
        return TrialResult(False)
    contacts = contact_points(tris, cfg.n_samples)  # (C, 2)
    angles = np.linspace(-cfg.max_angle_deg, cfg.max_angle_deg, cfg.n_angles)
    angles = angles[np.argsort(np.abs(angles), kind="stable")]  # upright poses first: early exit
    rots = _rotations(angles)  # (A, 2, 2)
    verts = tris.reshape(-1, 2)
    target = np.asarray(task.target, dtype=np.float64)
    rects = np.asarray(task.obstacles, dtype=np.float64).reshape(-1, 4)
    # behind the boundary: lowest posed vertex y <= boundary; posed = R v + (target - R c)
    rv_y = np.einsum("aj,vj->av", rots[:, 1], verts).min(1)  # (A,) min over vertices of (R v).y
    rc = np.einsum("aij,cj->aci", rots, contacts)  # (A, C, 2)
    ty = target[1] - rc[..., 1]
    behind = rv_y[:, None] + ty <= BOUNDARY_Y
    a_idx, c_idx = np.nonzero(behind)
    tested = 0
    for start in range(0, len(a_idx), cfg.chunk):
        ai, ci = a_idx[start : start + cfg.chunk], c_idx[start : start + cfg.chunk]
        trans = target[None] - rc[ai, ci]  # (N, 2)
        tested += len(ai)
        if len(rects) == 0:
            free = np.ones(len(ai), dtype=bool)
        else:
            posed = np.einsum("nij,tvj->ntvi", rots[ai], tris) + trans[:, None, None]  # (N, T, 3, 2)
            free = ~_overlaps(posed, rects, cfg.tolerance)
        if free.any():
            k = int(np.argmax(free))
            return TrialResult(True, float(angles[ai[k]]), (float(trans[k, 0]), float(trans[k, 1])), tested)
    return TrialResult(False, poses_tested=tested)


def check(mesh: Mesh, task: Task, cfg: TrialConfig | None = None) -> TrialResult:
    """The trial for a tool mesh (tool frame, as built by geometry.tool_mesh or decoded by the model)."""
    return check_footprint(footprint_triangles(mesh), task, cfg)
