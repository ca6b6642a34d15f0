"""Depth -> point cloud -> model input (thesis 6.3.1), pure numpy/scipy/sklearn.

Steps: deproject the depth with the camera model; fit the table plane by RANSAC; express the
points in a table frame (z = plane normal towards the camera); crop the workspace; keep the
points above the plane as foreground candidates (without the robot's base, where its position is
configured, and without the points on its links, where its joint state is given); remove outliers (statistical kNN test, then
DBSCAN noise); sample N foreground points and N_bg table points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from dreamup3d_perception.config import PreprocessConfig
from dreamup3d_perception.robot_filter import RobotState, panda
from workcell.errors import InputError
from workcell.geometry import deproject_depth
from workcell.records import CameraModel, RGBDFrame


@dataclass
class ModelInput:
    """One frame, ready for the network. All points in the table frame (metres).

    points: (N, 3) foreground candidates; colors: (N, 3) in [0, 1].
    bg_points / bg_colors: (Nb, 3) table points (for the background encoder).
    T_world_table: (4, 4) table frame -> world (or -> camera when the frame has no world pose).
    n_fg: foreground points before sampling (0 = empty scene).
    """

    points: np.ndarray
    colors: np.ndarray
    bg_points: np.ndarray
    bg_colors: np.ndarray
    T_world_table: np.ndarray
    n_fg: int
    pixel_points: np.ndarray | None = None  # (M, 3) every deprojected pixel of the stride grid, table frame
    pixel_index: np.ndarray | None = None  # (M,) their flat indices in the full-resolution image
    stride: int = 1
    point_index: np.ndarray | None = None  # (N,) flat full-resolution pixel index of each of ``points``


def validate_frame(frame: RGBDFrame) -> None:
    """Raise InputError / CameraInfoError for frames the model cannot use."""
    from workcell.errors import CameraInfoError

    rgb, depth, cam = frame.rgb, frame.depth, frame.camera
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise InputError(f"colour image must be (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
    if depth.ndim != 2 or depth.shape != rgb.shape[:2]:
        raise InputError(f"depth {depth.shape} does not match colour {rgb.shape[:2]}")
    if not np.issubdtype(depth.dtype, np.floating):
        raise InputError(f"depth must be float metres, got {depth.dtype}")
    if cam is None or cam.K is None or np.asarray(cam.K).shape != (3, 3):
        raise CameraInfoError("camera intrinsics are missing")
    K = np.asarray(cam.K, float)
    if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise CameraInfoError(f"invalid intrinsics fx={K[0, 0]} fy={K[1, 1]}")
    if (cam.width, cam.height) != (rgb.shape[1], rgb.shape[0]):
        raise CameraInfoError(f"camera_info is {cam.width}x{cam.height} but the image is {rgb.shape[1]}x{rgb.shape[0]}")
    valid = np.isfinite(depth) & (depth > 0)
    if valid.mean() < 0.05:
        raise InputError(f"depth has almost no valid returns ({100 * valid.mean():.1f}% of pixels)")


def fit_plane(pts: np.ndarray, threshold: float, iterations: int, rng: np.random.Generator) -> tuple[np.ndarray, float]:
    """RANSAC plane n.x + d = 0 (|n| = 1) with the most inliers, refined by least squares on them."""
    n_pts = len(pts)
    if n_pts < 3:
        raise InputError("too few points to fit a table plane")
    idx = rng.integers(0, n_pts, size=(iterations, 3))
    a, b, c = pts[idx[:, 0]], pts[idx[:, 1]], pts[idx[:, 2]]
    normals = np.cross(b - a, c - a)  # (I, 3)
    norm = np.linalg.norm(normals, axis=1)
    ok = norm > 1e-9
    normals, a = normals[ok] / norm[ok, None], a[ok]
    d = -np.einsum("ij,ij->i", normals, a)
    sub = pts[rng.choice(n_pts, size=min(n_pts, 4000), replace=False)]
    counts = (np.abs(sub @ normals.T + d) < threshold).sum(axis=0)  # (I,)
    best = int(np.argmax(counts))
    n, dd = normals[best], d[best]
    inl = sub[np.abs(sub @ n + dd) < threshold]
    if len(inl) >= 3:  # least-squares refit (on the voting subset)
        c0 = inl.mean(axis=0)
        _, _, vt = np.linalg.svd(inl - c0, full_matrices=False)
        n = vt[2]
        dd = -float(n @ c0)
    return n, float(dd)


def table_frame(
    n: np.ndarray, d: float, up_hint: np.ndarray, origin_hint: np.ndarray, x_hint: np.ndarray
) -> np.ndarray:
    """(4, 4) table frame -> input frame: z = plane normal (towards up_hint), origin = origin_hint on the plane."""
    if n @ up_hint < 0:
        n, d = -n, -d
    o = origin_hint - (origin_hint @ n + d) * n
    x = x_hint - (x_hint @ n) * n
    if np.linalg.norm(x) < 1e-6:
        x = np.cross(n, [0.0, 1.0, 0.0])
    x = x / np.linalg.norm(x)
    y = np.cross(n, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, n, o
    return T


def frame_points(frame: RGBDFrame, stride: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points (M, 3) in world (or camera) frame, colours (M, 3) in [0, 1], flat pixel indices (M,)."""
    pts_cam, idx = deproject_depth(frame.depth, frame.camera, stride=stride)
    cols = frame.rgb.reshape(-1, 3)[idx].astype(np.float32) / 255.0
    T = frame.T_world_camera
    pts = pts_cam if T is None else pts_cam @ T[:3, :3].T + T[:3, 3]
    return pts.astype(np.float32), cols, idx


def estimate_table(pts: np.ndarray, frame: RGBDFrame, cfg: PreprocessConfig, rng: np.random.Generator) -> np.ndarray:
    """RANSAC the table plane and return T_world_table (4, 4)."""
    sub = pts if len(pts) <= cfg.max_raw_points else pts[rng.choice(len(pts), cfg.max_raw_points, replace=False)]
    T = frame.T_world_camera
    if T is not None:
        cam_pos = T[:3, 3]
        # only points near the expected table region vote (the robot and walls are not the table)
        lo, hi = np.array(cfg.workspace_min), np.array(cfg.workspace_max)
        near = np.all((sub[:, :2] > lo[:2] - 0.1) & (sub[:, :2] < hi[:2] + 0.1), axis=1) & (np.abs(sub[:, 2]) < 0.1)
        if near.sum() > 200:
            sub = sub[near]
        n, d = fit_plane(sub, cfg.plane_threshold_m, cfg.plane_iterations, rng)
        return table_frame(
            n,
            d,
            up_hint=np.array([0.0, 0.0, 1.0]) if cam_pos[2] > 0 else cam_pos,
            origin_hint=np.zeros(3),
            x_hint=np.array([1.0, 0.0, 0.0]),
        )
    n, d = fit_plane(sub, cfg.plane_threshold_m, cfg.plane_iterations, rng)
    # camera frame: normal towards the camera (origin), table origin below the median point
    med = np.median(sub, axis=0)
    return table_frame(n, d, up_hint=-med, origin_hint=med, x_hint=np.array([1.0, 0.0, 0.0]))


def remove_outliers(pts: np.ndarray, cfg: PreprocessConfig) -> np.ndarray:
    """Boolean keep-mask: statistical kNN outlier test, then DBSCAN noise removal."""
    keep = np.ones(len(pts), bool)
    if len(pts) > cfg.outlier_k + 1:
        dist, _ = cKDTree(pts).query(pts, k=cfg.outlier_k + 1)
        mean_d = dist[:, 1:].mean(axis=1)
        keep &= mean_d <= mean_d.mean() + cfg.outlier_std * mean_d.std()
    if keep.sum() > cfg.dbscan_min_points:
        sub = np.flatnonzero(keep)
        keep[sub[dbscan_noise(pts[sub], cfg.dbscan_eps_m, cfg.dbscan_min_points)]] = False
    return keep


def dbscan_noise(pts: np.ndarray, eps: float, min_points: int) -> np.ndarray:
    """(P,) True for DBSCAN noise: points that are not core points (>= min_points neighbours within eps,
    themselves included) and have no core point within eps. Same noise set as sklearn's DBSCAN."""
    tree = cKDTree(pts)
    counts = tree.query_ball_point(pts, eps, return_length=True)
    core = counts >= min_points
    noise = ~core
    cand = np.flatnonzero(noise)
    if len(cand) and core.any():
        d, _ = cKDTree(pts[core]).query(pts[cand], k=1, distance_upper_bound=eps * (1 + 1e-9))
        noise[cand[np.isfinite(d)]] = False
    return noise


def to_table(pts: np.ndarray, T_world_table: np.ndarray) -> np.ndarray:
    R, t = T_world_table[:3, :3], T_world_table[:3, 3]
    return ((pts - t) @ R).astype(np.float32)


def robot_base_points(pts_world: np.ndarray, pts_t: np.ndarray, cfg: PreprocessConfig) -> np.ndarray:
    """(M,) True for points of the robot's base: within ``robot_base_radius_m`` (horizontally, world) of the
    configured base position (panda_link0, the robot's static TF) and below ``robot_base_height_m`` above the
    table. All False when no base is configured."""
    if len(cfg.robot_base_xyz) != 3:
        return np.zeros(len(pts_world), bool)
    b = np.asarray(cfg.robot_base_xyz, np.float32)
    d = np.linalg.norm(pts_world[:, :2] - b[:2], axis=1)
    return (d < cfg.robot_base_radius_m) & (pts_t[:, 2] < cfg.robot_base_height_m)


def in_workspace(pts_t: np.ndarray, cfg: PreprocessConfig) -> np.ndarray:
    lo, hi = np.array(cfg.workspace_min), np.array(cfg.workspace_max)
    return np.all((pts_t >= lo) & (pts_t <= hi), axis=1)


def sample_rows(n_have: int, n_want: int, rng: np.random.Generator) -> np.ndarray:
    if n_have == 0:
        return np.zeros(0, dtype=np.int64)
    if n_have > 8 * n_want:  # a permutation of a large set is slow; repeats are then rare and harmless
        return rng.integers(0, n_have, size=n_want)
    return rng.choice(n_have, size=n_want, replace=n_have < n_want)


def prepare_input(
    frame: RGBDFrame,
    cfg: PreprocessConfig,
    rng: np.random.Generator | None = None,
    stride: int | None = None,
    robot: RobotState | None = None,
) -> ModelInput:
    """The whole preprocessing of one frame. Raises InputError on unusable frames.

    robot: the robot's joint state and base pose at the frame (its proprioception); with
    ``cfg.robot_margin_m`` > 0 the points on its links are not input."""
    rng = rng if rng is not None else np.random.default_rng(0)
    validate_frame(frame)
    stride = stride if stride is not None else (cfg.pixel_stride if frame.depth.shape[1] > 256 else 1)
    pts, cols, pix = frame_points(frame, stride)
    if len(pts) < 100:
        raise InputError("depth has too few valid points")
    T_wt = estimate_table(pts, frame, cfg, rng)
    pt = to_table(pts, T_wt)
    ws = in_workspace(pt, cfg)
    if frame.T_world_camera is not None and len(cfg.robot_base_xyz) == 3:
        ws &= ~robot_base_points(pts, pt, cfg)
    if robot is not None and cfg.robot_margin_m > 0 and frame.T_world_camera is not None:
        near = np.flatnonzero(ws)
        ws[near[panda().near(pts[near], robot, cfg.robot_margin_m)]] = False
    h = pt[:, 2]
    fg = ws & (h > cfg.fg_height_m)
    bg = ws & (np.abs(h) <= cfg.plane_threshold_m)
    fg_idx = np.flatnonzero(fg)
    if len(fg_idx) > 6 * cfg.n_points:  # thin out before the O(n log n) outlier tests
        fg_idx = rng.choice(fg_idx, 6 * cfg.n_points, replace=False)
    if len(fg_idx):
        fg_idx = fg_idx[remove_outliers(pt[fg_idx], cfg)]
    bg_idx = np.flatnonzero(bg)
    n_fg = len(fg_idx) if len(fg_idx) >= cfg.fg_min_points else 0
    if n_fg:
        sel = fg_idx[sample_rows(len(fg_idx), cfg.n_points, rng)]
    else:  # empty scene: a placeholder the caller must not use (n_fg = 0)
        sel = np.zeros(cfg.n_points, dtype=np.int64)
    bsel = (
        bg_idx[sample_rows(len(bg_idx), cfg.n_bg_points, rng)] if len(bg_idx) else np.zeros(cfg.n_bg_points, np.int64)
    )
    return ModelInput(
        points=pt[sel],
        colors=cols[sel].astype(np.float32),
        bg_points=pt[bsel],
        bg_colors=cols[bsel].astype(np.float32),
        T_world_table=T_wt,
        n_fg=n_fg,
        pixel_points=pt,
        pixel_index=pix,
        stride=stride,
        point_index=pix[sel],
    )


def free_space_mask(
    points_world: np.ndarray, depth: np.ndarray, K: np.ndarray, T_world_camera: np.ndarray, margin_m: float = 0.01
) -> np.ndarray:
    """(P,) True where a point lies in observed empty space: in front of the observed depth by > margin."""
    T_cw = np.linalg.inv(T_world_camera)
    pc = points_world @ T_cw[:3, :3].T + T_cw[:3, 3]
    z = pc[:, 2]
    H, W = depth.shape
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.round(K[0, 0] * pc[:, 0] / z + K[0, 2]).astype(np.int64)
        v = np.round(K[1, 1] * pc[:, 1] / z + K[1, 2]).astype(np.int64)
    ok = (z > 0.05) & (u >= 0) & (u < W) & (v >= 0) & (v < H)
    out = np.zeros(len(points_world), bool)
    d = depth[v[ok], u[ok]]
    out[ok] = (d > 0) & (z[ok] < d - margin_m)
    return out


def camera_model(K: np.ndarray, width: int, height: int) -> CameraModel:
    return CameraModel(width=int(width), height=int(height), K=np.asarray(K, float))
