"""The classical geometric baseline: RANSAC table plane + DBSCAN clusters + minimum-volume boxes (open3d).

A BASELINE to compare the learned models against, never the product's perception. Per frame:

1. depth -> points in ``world`` (needs ``T_world_camera``), all valid pixels;
2. the table plane by RANSAC (``segment_plane``) on a voxel-downsampled copy;
3. points more than ``min_height`` above the plane and inside the workspace are object candidates;
4. DBSCAN (``cluster_dbscan``) on the voxel-downsampled candidates; every candidate pixel takes the
   label of its nearest clustered voxel (so the instance mask is at full image resolution);
5. per cluster, the minimum-volume oriented box (``get_minimal_oriented_bounding_box``) of its points,
   optionally with the points' projection onto the table added (an object rests on the table, so its
   unseen lower part reaches down to it), its axes relabelled so that the box z is the axis closest to
   world z;
6. ids kept between frames by nearest centroid (Hungarian, within ``track_radius``) until ``reset()``.

The latent of each object is a hand-made descriptor (sorted box extents and colour statistics), so the
same matching code that scores the models' latents can score the baseline.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np
import open3d as o3d
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from workcell.errors import InputError
from workcell.geometry import deproject_depth, matrix_to_quaternion, transform_points
from workcell.records import ObjectEstimate, Pose, RGBDFrame, SceneEstimate


@dataclass
class GeometricConfig:
    """Tunables of the geometric baseline (metres unless noted).

    voxel_size: down-sampling voxel for RANSAC and DBSCAN.
    depth_min/depth_max: depth range kept.
    plane_distance: RANSAC inlier distance; plane_iterations: RANSAC iterations.
    min_height: a point must be this far above the table plane to be an object candidate.
    max_height: candidates above this height (walls, the robot's upper links) are dropped.
    workspace_xy: half extents (x, y) of the region around the world origin where objects may be.
    dbscan_eps/dbscan_min_points: DBSCAN neighbourhood radius and core size; the radius grows to
    ``eps_pixels`` pixel footprints at the median depth when the image is coarse (and the voxel
    with it), so that a 64x64 image does not fall apart into single pixels.
    min_cluster_points: clusters with fewer pixels are dropped; max_cluster_extent: clusters wider
    than this (the robot arm, a wall) are dropped.
    extend_to_table: add each cluster's projection onto the plane before fitting the box.
    track_radius: the largest centroid motion between frames that keeps an id.
    seed: RANSAC seed (open3d's global random generator), for repeatable results.
    """

    voxel_size: float = 0.004
    depth_min: float = 0.1
    depth_max: float = 3.0
    plane_distance: float = 0.006
    plane_iterations: int = 300
    min_height: float = 0.008
    max_height: float = 0.40
    workspace_xy: tuple[float, float] = (0.45, 0.45)
    dbscan_eps: float = 0.012
    eps_pixels: float = 2.5
    dbscan_min_points: int = 6
    min_cluster_points: int = 20
    max_cluster_extent: float = 0.40
    extend_to_table: bool = True
    track_radius: float = 0.06
    seed: int = 0


@dataclass
class _Track:
    id: str
    centroid: np.ndarray


class GeometricPipeline:
    """Pipeline protocol (workcell.pipelines): ``process(RGBDFrame) -> SceneEstimate``, ``reset()``.

    ``GeometricPipeline(**options)`` takes GeometricConfig fields as keyword options (what
    ``make_pipeline("geometric", voxel_size=0.005)`` passes).
    """

    def __init__(self, config: GeometricConfig | None = None, **options) -> None:
        cfg = config or GeometricConfig()
        if options:
            known = set(GeometricConfig.__dataclass_fields__)
            bad = sorted(set(options) - known)
            if bad:
                raise InputError(f"geometric pipeline: unknown option(s) {', '.join(bad)}")
            cfg = replace(cfg, **options)
        self.config = cfg
        self.name = "geometric"
        self._tracks: list[_Track] = []
        self._next_id = 1

    def reset(self) -> None:
        self._tracks = []
        self._next_id = 1

    # -- stages ------------------------------------------------------------------------------
    def _world_points(self, frame: RGBDFrame) -> tuple[np.ndarray, np.ndarray]:
        depth = np.asarray(frame.depth, dtype=np.float32)
        if depth.ndim != 2:
            raise InputError(f"depth must be (H, W), got {depth.shape}")
        if not np.all(np.isfinite(depth)):
            raise InputError("depth contains NaN or inf (records use 0 for no return)")
        if frame.T_world_camera is None:
            raise InputError("the geometric baseline needs T_world_camera (the camera pose) to find the table")
        d = np.where((depth >= self.config.depth_min) & (depth <= self.config.depth_max), depth, 0.0)
        pts_cam, idx = deproject_depth(d, frame.camera)
        return transform_points(np.asarray(frame.T_world_camera, float), pts_cam), idx

    def _plane(self, pts: np.ndarray) -> np.ndarray:
        cfg = self.config
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts)).voxel_down_sample(cfg.voxel_size)
        if len(pcd.points) < 50:
            raise InputError("too few depth points to find the table plane")
        o3d.utility.random.seed(cfg.seed)
        model, _ = pcd.segment_plane(cfg.plane_distance, 3, cfg.plane_iterations)
        n = np.asarray(model, float)
        n /= np.linalg.norm(n[:3])
        if n[2] < 0:  # normal pointing up (world z)
            n = -n
        return n

    def _box(self, pts: np.ndarray, plane: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        cfg = self.config
        if cfg.extend_to_table:
            h = pts @ plane[:3] + plane[3]
            pts = np.vstack([pts, pts - h[:, None] * plane[:3]])
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
        try:
            obb = pcd.get_minimal_oriented_bounding_box(robust=True)
        except RuntimeError:
            obb = pcd.get_axis_aligned_bounding_box().get_oriented_bounding_box()
        R = np.asarray(obb.R, float).copy()
        ext = np.asarray(obb.extent, float).copy()
        # relabel axes: box z = the axis closest to world z, x/y keep a right-handed frame
        k = int(np.argmax(np.abs(R[2, :])))
        order = [i for i in range(3) if i != k] + [k]
        R, ext = R[:, order], ext[order]
        if R[2, 2] < 0:
            R[:, 2] *= -1
            R[:, 0] *= -1
        if np.linalg.det(R) < 0:
            R[:, 0] *= -1
        return np.asarray(obb.center, float), R, ext

    # -- pipeline ----------------------------------------------------------------------------
    def process(self, frame: RGBDFrame) -> SceneEstimate:
        cfg = self.config
        t0 = time.perf_counter()
        H, W = np.asarray(frame.depth).shape
        rgb = np.asarray(frame.rgb)
        if rgb.shape[:2] != (H, W):
            raise InputError(f"colour {rgb.shape[:2]} and depth {(H, W)} differ in size")
        pts, idx = self._world_points(frame)
        mask = np.zeros((H, W), dtype=np.uint16)
        timings: dict[str, float] = {}
        if len(pts) < 50:
            self._tracks = []
            return SceneEstimate(frame.stamp_ns, mask, [], {"total": time.perf_counter() - t0})
        plane = self._plane(pts)
        timings["plane"] = time.perf_counter() - t0
        height = pts @ plane[:3] + plane[3]
        cand = (
            (height > cfg.min_height)
            & (height < cfg.max_height)
            & (np.abs(pts[:, 0]) < cfg.workspace_xy[0])
            & (np.abs(pts[:, 1]) < cfg.workspace_xy[1])
        )
        cpts, cidx = pts[cand], idx[cand]
        footprint = float(np.median(frame.depth[frame.depth > 0])) / frame.camera.fx
        eps = max(cfg.dbscan_eps, cfg.eps_pixels * footprint)
        voxel = max(cfg.voxel_size, 0.5 * footprint)
        objects: list[ObjectEstimate] = []
        clusters: list[tuple[np.ndarray, np.ndarray]] = []
        if len(cpts) >= cfg.min_cluster_points:
            t1 = time.perf_counter()
            pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cpts))
            down = pcd.voxel_down_sample(voxel)
            dpts = np.asarray(down.points)
            labels = np.asarray(down.cluster_dbscan(eps, cfg.dbscan_min_points, print_progress=False))
            timings["dbscan"] = time.perf_counter() - t1
            keep = labels >= 0
            if keep.any():
                dist, nn = cKDTree(dpts[keep]).query(cpts, k=1, distance_upper_bound=eps)
                ok = np.isfinite(dist)
                plabel = np.full(len(cpts), -1)
                plabel[ok] = labels[keep][nn[ok]]
                for lab in np.unique(plabel[plabel >= 0]):
                    sel = plabel == lab
                    p = cpts[sel]
                    if sel.sum() < cfg.min_cluster_points:
                        continue
                    if np.max(np.ptp(p[:, :2], axis=0)) > cfg.max_cluster_extent:
                        continue
                    clusters.append((p, cidx[sel]))
        t2 = time.perf_counter()
        ids = self._assign_ids([p.mean(axis=0) for p, _ in clusters])
        flat = mask.reshape(-1)
        for k, ((p, pix), oid) in enumerate(zip(clusters, ids), start=1):
            center, R, ext = self._box(p, plane)
            flat[pix] = k
            colours = rgb.reshape(-1, 3)[pix].astype(np.float32) / 255.0
            latent = np.concatenate([np.sort(ext)[::-1], colours.mean(0), colours.std(0)]).astype(np.float32)
            vs, us = np.divmod(pix, W)
            bbox2d = (
                float((us.min() + us.max()) / 2),
                float((vs.min() + vs.max()) / 2),
                float(us.max() - us.min() + 1),
                float(vs.max() - vs.min() + 1),
            )
            objects.append(
                ObjectEstimate(
                    id=oid,
                    mask_id=k,
                    score=1.0,
                    pose=Pose(center, matrix_to_quaternion(R)),
                    size=ext,
                    latent=latent,
                    bbox2d=bbox2d,
                    points=p.astype(np.float32),
                )
            )
        timings["boxes"] = time.perf_counter() - t2
        timings["total"] = time.perf_counter() - t0
        return SceneEstimate(frame.stamp_ns, mask, objects, timings, {"table_plane": plane})

    def _assign_ids(self, centroids: list[np.ndarray]) -> list[str]:
        cfg = self.config
        ids: list[str | None] = [None] * len(centroids)
        if self._tracks and centroids:
            D = np.linalg.norm(
                np.array([t.centroid for t in self._tracks])[:, None] - np.array(centroids)[None], axis=2
            )
            rows, cols = linear_sum_assignment(D)
            for r, c in zip(rows, cols):
                if D[r, c] <= cfg.track_radius:
                    ids[c] = self._tracks[r].id
        for i in range(len(ids)):
            if ids[i] is None:
                ids[i] = str(self._next_id)
                self._next_id += 1
        self._tracks = [_Track(str(i), c) for i, c in zip(ids, centroids)]
        return [str(i) for i in ids]
