"""A simple deterministic perception pipeline for testing replay and the nodes.

``depth_threshold``: pixels that stand more than ``min_height_m`` above the table
(world z, when the camera pose is known; otherwise nearer than the median depth by that
much) are foreground; 8-connected components of at least ``min_pixels`` pixels are the
objects, numbered 1..n in raster order of their first pixel. Each object gets the
axis-aligned box of its points (in ``world``, or in the optical frame without a pose) and
a 6-D latent (mean colour in [0, 1], box size in metres). No randomness, no learning: the
same frame always gives the same SceneEstimate. Not a baseline: a test fixture.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from workcell.geometry import deproject_depth, transform_points
from workcell.records import ObjectEstimate, Pose, RGBDFrame, SceneEstimate


@dataclass
class DepthThresholdConfig:
    """Thresholds of the depth-threshold pipeline."""

    min_height_m: float = 0.015
    """Foreground: this far above the table plane z = 0 (or nearer than the median depth)."""
    min_pixels: int = 30
    """Components with fewer pixels are noise."""
    max_objects: int = 64
    """Keep at most this many (the largest)."""


class DepthThresholdPipeline:
    """Depth threshold + connected components -> SceneEstimate (see the module docstring)."""

    name = "depth_threshold"

    def __init__(self, config: DepthThresholdConfig | None = None, **options: float) -> None:
        cfg = config or DepthThresholdConfig()
        for key, value in options.items():
            if not hasattr(cfg, key):
                from workcell.errors import ConfigError

                raise ConfigError(f"depth_threshold has no option {key!r}")
            setattr(cfg, key, type(getattr(cfg, key))(value))
        self.config = cfg

    def reset(self) -> None:
        """Stateless: nothing to forget."""

    def process(self, frame: RGBDFrame) -> SceneEstimate:
        t0 = time.perf_counter()
        cfg = self.config
        depth = frame.depth  # (H, W) float32 metres
        H, W = depth.shape
        pts_cam, idx = deproject_depth(depth, frame.camera)  # (N, 3), (N,)
        fg = np.zeros(H * W, dtype=bool)
        if frame.T_world_camera is not None:
            pts = transform_points(frame.T_world_camera, pts_cam)  # (N, 3) world
            fg[idx] = pts[:, 2] > cfg.min_height_m
        else:
            pts = pts_cam
            if pts_cam.shape[0]:
                fg[idx] = pts_cam[:, 2] < float(np.median(pts_cam[:, 2])) - cfg.min_height_m
        point_of = np.full(H * W, -1, dtype=np.int64)
        point_of[idx] = np.arange(idx.size)
        labels, n = ndimage.label(fg.reshape(H, W), structure=np.ones((3, 3), dtype=int))
        sizes = np.bincount(labels.ravel(), minlength=n + 1)
        keep = [k for k in range(1, n + 1) if sizes[k] >= cfg.min_pixels]
        keep = sorted(sorted(keep, key=lambda k: -sizes[k])[: cfg.max_objects])  # raster order
        mask = np.zeros((H, W), dtype=np.uint16)
        objects: list[ObjectEstimate] = []
        for new_id, k in enumerate(keep, start=1):
            sel = labels == k
            mask[sel] = new_id
            p = pts[point_of[sel.ravel()]]  # (P, 3)
            lo, hi = p.min(axis=0), p.max(axis=0)
            if frame.T_world_camera is not None:
                lo[2] = 0.0  # the box stands on the table
            vs, us = np.nonzero(sel)
            u0, u1, v0, v1 = us.min(), us.max() + 1, vs.min(), vs.max() + 1
            colour = frame.rgb[sel].astype(np.float64).mean(axis=0) / 255.0
            size = hi - lo
            objects.append(
                ObjectEstimate(
                    id=str(new_id),
                    mask_id=new_id,
                    score=1.0,
                    pose=Pose((lo + hi) / 2.0, np.array([0.0, 0.0, 0.0, 1.0])),
                    size=size,
                    latent=np.concatenate([colour, size]).astype(np.float32),
                    bbox2d=((u0 + u1) / 2.0, (v0 + v1) / 2.0, float(u1 - u0), float(v1 - v0)),
                    class_id="object",
                )
            )
        return SceneEstimate(
            stamp_ns=frame.stamp_ns,
            instance_mask=mask,
            objects=objects,
            timings={"total": time.perf_counter() - t0},
        )


def make_depth_threshold(**options: float) -> DepthThresholdPipeline:
    """Registry factory (workcell.pipelines.PIPELINES['depth_threshold'])."""
    return DepthThresholdPipeline(**options)
