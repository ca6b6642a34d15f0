"""Small geometry helpers (rotations, transforms, deprojection). Pure numpy/scipy."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from workcell.records import CameraModel


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """(4,) x, y, z, w quaternion -> (3, 3) rotation matrix."""
    return Rotation.from_quat(np.asarray(q, dtype=float)).as_matrix()


def matrix_to_quaternion(R: np.ndarray) -> np.ndarray:
    """(3, 3) rotation matrix -> (4,) x, y, z, w quaternion with w >= 0."""
    q = Rotation.from_matrix(np.asarray(R, dtype=float)).as_quat()
    return q if q[3] >= 0 else -q


def yaw_of_quaternion(q: np.ndarray) -> float:
    """Rotation about world z of a pose, in radians (-pi, pi]."""
    R = quaternion_to_matrix(q)
    return float(np.arctan2(R[1, 0], R[0, 0]))


def quaternion_from_yaw(yaw: float) -> np.ndarray:
    return np.array([0.0, 0.0, np.sin(yaw / 2.0), np.cos(yaw / 2.0)])


def transform_points(T: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Apply a (4, 4) transform to (N, 3) points."""
    return pts @ T[:3, :3].T + T[:3, 3]


def deproject_depth(depth: np.ndarray, camera: CameraModel, stride: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Depth (H, W) metres -> points (N, 3) in the optical frame and their (N,) flat pixel indices.

    Pixels with depth 0 (or non-finite) are skipped.
    """
    H, W = depth.shape
    vs, us = np.mgrid[0:H:stride, 0:W:stride]
    d = depth[vs, us]
    ok = np.isfinite(d) & (d > 0)
    u, v, z = us[ok].astype(np.float64), vs[ok].astype(np.float64), d[ok].astype(np.float64)
    x = (u - camera.cx) * z / camera.fx
    y = (v - camera.cy) * z / camera.fy
    idx = (vs[ok] * W + us[ok]).astype(np.int64)
    return np.stack([x, y, z], axis=1), idx


def geodesic_angle(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """Angle (radians) of the rotation between two (3, 3) rotation matrices."""
    c = (np.trace(Ra.T @ Rb) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))
