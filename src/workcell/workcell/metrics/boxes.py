"""Oriented 3D box IoU, symmetry-aware rotation error and pose accuracy (thesis Table 6.3).

Exact IoU of two oriented boxes: the intersection of two convex polytopes is convex, and its
vertices are (a) corners of one box inside the other and (b) crossings of one box's edges with the
other's faces. Their convex hull (scipy ``ConvexHull``) gives the exact volume. We write this
ourselves because the libraries at hand do not offer it: open3d's boxes have no intersection
volume, trimesh's boolean needs an external engine, and pytorch3d's ``box3d_overlap`` (the same
semantics) is not installed and needs compilation.

Symmetry (records.Symmetry): an object with a continuous symmetry has no unique box orientation.
``symmetric_box_iou`` takes the best IoU over the ground-truth box's symmetric copies: yaw about its
own z axis for ``z`` (a grid then a bounded refinement), the predicted rotation for ``full``.
``rotation_error`` is the geodesic angle for ``none``, the angle between the z axes for ``z`` and
0 for ``full``; with ``box_ambiguity=True`` it is also minimised over the 24 relabellings of a box's
axes (a minimum-volume box says nothing about which of its axes is the object's x).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment, minimize_scalar
from scipy.spatial import ConvexHull, QhullError
from scipy.spatial.transform import Rotation

from workcell.errors import InputError
from workcell.records import Pose, Symmetry

POSE_IOU_THRESHOLDS = (0.3, 0.5, 0.7)  # thesis Table 6.3
_EDGES = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]
_SIGNS = np.array([[(i >> 0) & 1, (i >> 1) & 1, (i >> 2) & 1] for i in range(8)], dtype=float) * 2.0 - 1.0


@dataclass(frozen=True)
class Box3D:
    """An oriented box: centre (3,), rotation R (3, 3) box -> world, size (3,) full extents."""

    center: np.ndarray
    R: np.ndarray
    size: np.ndarray

    @staticmethod
    def from_pose(pose: Pose, size: np.ndarray) -> Box3D:
        return Box3D(np.asarray(pose.position, float), pose.matrix()[:3, :3], np.asarray(size, float))

    def corners(self) -> np.ndarray:
        """(8, 3) corners; corner i has sign bit k of i along axis k."""
        return self.center + (_SIGNS * (self.size / 2.0)) @ self.R.T

    @property
    def volume(self) -> float:
        return float(np.prod(self.size))

    def contains(self, pts: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        local = (pts - self.center) @ self.R
        return np.all(np.abs(local) <= self.size / 2.0 + tol, axis=1)


def _check(b: Box3D) -> None:
    if not (np.all(np.isfinite(b.center)) and np.all(np.isfinite(b.R)) and np.all(np.isfinite(b.size))):
        raise InputError("box has non-finite centre, rotation or size")
    if np.any(np.asarray(b.size) < 0):
        raise InputError(f"box size must be non-negative, got {b.size}")


def _edge_face_crossings(a: Box3D, b: Box3D) -> np.ndarray:
    """Points where edges of a cross the faces (planes) of b and lie inside b."""
    ca = a.corners()
    p0 = ca[[e[0] for e in _EDGES]]  # (12, 3)
    d = ca[[e[1] for e in _EDGES]] - p0
    # b's faces: local coordinate k = +-size_k/2
    lp0 = (p0 - b.center) @ b.R  # (12, 3) in b's frame
    ld = d @ b.R
    half = b.size / 2.0
    out = []
    for k in range(3):
        for s in (-1.0, 1.0):
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (s * half[k] - lp0[:, k]) / ld[:, k]
            ok = np.isfinite(t) & (t >= 0.0) & (t <= 1.0)
            if ok.any():
                out.append(p0[ok] + t[ok, None] * d[ok])
    if not out:
        return np.zeros((0, 3))
    pts = np.concatenate(out)
    return pts[b.contains(pts, tol=1e-9 * max(1.0, float(b.size.max())))]


def intersection_volume(a: Box3D, b: Box3D) -> float:
    """Exact volume of the intersection of two oriented boxes (m^3)."""
    _check(a)
    _check(b)
    if a.volume <= 0 or b.volume <= 0:
        return 0.0
    # quick reject: bounding spheres apart
    if np.linalg.norm(a.center - b.center) > (np.linalg.norm(a.size) + np.linalg.norm(b.size)) / 2.0:
        return 0.0
    scale = max(float(a.size.max()), float(b.size.max()))
    tol = 1e-9 * scale
    ca, cb = a.corners(), b.corners()
    pts = [ca[b.contains(ca, tol)], cb[a.contains(cb, tol)], _edge_face_crossings(a, b), _edge_face_crossings(b, a)]
    P = np.concatenate(pts)
    if len(P) < 4:
        return 0.0
    P = np.unique(np.round(P / (scale * 1e-9)) * (scale * 1e-9), axis=0)
    if len(P) < 4:
        return 0.0
    try:
        vol = float(ConvexHull(P).volume)
    except QhullError:  # flat intersection (touching faces)
        return 0.0
    return min(vol, a.volume, b.volume)


def box_iou(a: Box3D, b: Box3D) -> float:
    """Exact 3D IoU of two oriented boxes."""
    inter = intersection_volume(a, b)
    union = a.volume + b.volume - inter
    return float(inter / union) if union > 0 else 0.0


def _yaw_about_own_z(box: Box3D, yaw: float) -> Box3D:
    return Box3D(box.center, box.R @ Rotation.from_euler("z", yaw).as_matrix(), box.size)


def symmetric_box_iou(gt: Box3D, pred: Box3D, symmetry: Symmetry | str = Symmetry.NONE, grid_deg: float = 3.0) -> float:
    """Best IoU over the ground-truth box's symmetric copies (see module docstring)."""
    sym = Symmetry(symmetry)
    if sym is Symmetry.NONE:
        return box_iou(gt, pred)
    if sym is Symmetry.FULL:
        return max(box_iou(gt, pred), box_iou(Box3D(gt.center, pred.R, gt.size), pred))
    # Z: a box is unchanged by a half turn, so yaw in [0, pi) covers every copy
    yaws = np.deg2rad(np.arange(0.0, 180.0, grid_deg))
    vals = np.array([box_iou(_yaw_about_own_z(gt, y), pred) for y in yaws])
    i = int(np.argmax(vals))
    if vals[i] <= 0.0:
        return 0.0
    step = np.deg2rad(grid_deg)
    res = minimize_scalar(
        lambda y: -box_iou(_yaw_about_own_z(gt, y), pred),
        bounds=(yaws[i] - step, yaws[i] + step),
        method="bounded",
        options={"xatol": 1e-6},
    )
    return float(max(vals[i], -res.fun))


def _cube_group() -> np.ndarray:
    """The 24 proper rotations that map the coordinate axes onto themselves (signed permutations)."""
    mats = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            M = np.zeros((3, 3))
            for r, (c, s) in enumerate(zip(perm, signs)):
                M[r, c] = s
            if np.linalg.det(M) > 0:
                mats.append(M)
    return np.array(mats)


CUBE_GROUP = _cube_group()


def rotation_error(
    R_gt: np.ndarray, R_pred: np.ndarray, symmetry: Symmetry | str = Symmetry.NONE, box_ambiguity: bool = False
) -> float:
    """Symmetry-aware rotation error in radians (see module docstring)."""
    sym = Symmetry(symmetry)
    if sym is Symmetry.FULL:
        return 0.0
    cands = [R_pred @ G for G in CUBE_GROUP] if box_ambiguity else [np.asarray(R_pred, float)]
    if sym is Symmetry.Z:
        z = np.asarray(R_gt, float)[:, 2]
        return float(min(np.arccos(np.clip(np.dot(z, c[:, 2]), -1.0, 1.0)) for c in cands))
    Rg = np.asarray(R_gt, float)
    return float(min(np.arccos(np.clip((np.trace(Rg.T @ c) - 1.0) / 2.0, -1.0, 1.0)) for c in cands))


@dataclass
class PoseMatch:
    """One ground-truth object with the prediction assigned to it (or none)."""

    gt_index: int
    pred_index: int | None
    iou: float
    rotation_error_rad: float
    translation_error_m: float


def match_boxes(
    gt: list[Box3D], pred: list[Box3D], symmetries: list[Symmetry | str] | None = None, box_ambiguity: bool = True
) -> list[PoseMatch]:
    """Assign predictions to ground-truth boxes maximising total (symmetry-aware) IoU (Hungarian).

    Every ground-truth box gets a PoseMatch; one without a prediction, or whose assigned
    prediction does not overlap it, has IoU 0 and NaN errors.
    """
    syms = list(symmetries) if symmetries is not None else [Symmetry.NONE] * len(gt)
    if len(syms) != len(gt):
        raise InputError("one symmetry per ground-truth box is needed")
    iou = np.zeros((len(gt), len(pred)))
    for i, g in enumerate(gt):
        for j, p in enumerate(pred):
            iou[i, j] = symmetric_box_iou(g, p, syms[i])
    out = [PoseMatch(i, None, 0.0, float("nan"), float("nan")) for i in range(len(gt))]
    if len(gt) and len(pred):
        rows, cols = linear_sum_assignment(-iou)
        for i, j in zip(rows, cols):
            if iou[i, j] > 0:
                out[i] = PoseMatch(
                    int(i),
                    int(j),
                    float(iou[i, j]),
                    rotation_error(gt[i].R, pred[j].R, syms[i], box_ambiguity=box_ambiguity),
                    float(np.linalg.norm(gt[i].center - pred[j].center)),
                )
    return out


def pose_accuracy(ious: np.ndarray, thresholds: tuple[float, ...] = POSE_IOU_THRESHOLDS) -> dict[str, float]:
    """Fraction of ground-truth objects whose matched box has IoU >= each threshold ('mIoU (t)' of Table 6.3)."""
    v = np.asarray(ious, float)
    if v.size == 0:
        return {f"acc@{t:g}": float("nan") for t in thresholds}
    return {f"acc@{t:g}": float(np.mean(v >= t)) for t in thresholds}
