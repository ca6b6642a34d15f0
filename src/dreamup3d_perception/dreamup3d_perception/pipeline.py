"""DreamUp3D / ObPose as a perception pipeline: RGBDFrame -> SceneEstimate.

    from workcell.pipelines import make_pipeline
    pipe = make_pipeline("dreamup3d")            # loads models/dreamup3d_cpu/model.pt
    est = pipe.process(frame)                    # instance mask (input size), boxes in world, z_k latents

Object ids are stable over the frames of a static scene: each frame's objects are matched to the
previous frame's (Hungarian on box-centre distance, then latent cosine) until ``reset()``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from dreamup3d_perception.checkpoint import load_model
from dreamup3d_perception.model import Batch, DreamUp3D, Views, occupancy
from dreamup3d_perception.preprocess import ModelInput, in_workspace, prepare_input, validate_frame
from dreamup3d_perception.robot_filter import RobotState
from workcell.records import ObjectEstimate, Pose, RGBDFrame, SceneEstimate


@dataclass
class PipelineConfig:
    """Inference options of the pipeline (the network itself is fixed by the checkpoint)."""

    label_radius_m: float = 0.02  # a foreground pixel takes the label of the nearest model point within this
    pixel_fg_height_m: float = 0.004  # pixels this high above the table (and near a model point) are labelled
    hole_fill_px_at_128: float = 3.0  # pixels without depth take the nearest label within this (scaled by width / 128)
    min_pixels: int = 30  # objects with fewer mask pixels are dropped
    match_radius_m: float = 0.06  # id matching: largest centre displacement between frames
    reconstruct: bool = False  # also decode each object's occupied voxels (ObjectEstimate.points)
    recon_voxels: int = 24  # voxels per side of the decoded box
    seed: int = 0  # seeds of IC-SBP are sampled from a generator seeded with this at every frame
    seed_radius_m: float = 0.03  # a previous frame's seed is reused if a current point lies this close
    threads: int = 1


def frame_batch(mi: ModelInput, frame: RGBDFrame) -> Batch:
    t = lambda x: torch.as_tensor(np.asarray(x, np.float32))[None]  # noqa: E731
    T_wc = frame.T_world_camera if frame.T_world_camera is not None else np.eye(4)
    T_ct = np.linalg.inv(T_wc) @ mi.T_world_table
    views = Views(depth=t(frame.depth)[:, None], K=t(frame.camera.K)[:, None], T_cam_table=t(T_ct)[:, None])
    return Batch(
        points=t(mi.points), colors=t(mi.colors), bg_points=t(mi.bg_points), bg_colors=t(mi.bg_colors), views=views
    )


class DreamUp3DPipeline:
    """process(frame) -> SceneEstimate; reset() forgets the object ids."""

    def __init__(self, model: DreamUp3D, mode: str = "dreamup3d", config: PipelineConfig | None = None):
        self.model = model
        self.name = mode
        self.cfg = config or PipelineConfig()
        self._prev: list[tuple[str, np.ndarray, np.ndarray]] = []  # (id, centre world, latent)
        self._next_id = 1
        self._seeds_world: np.ndarray | None = None  # (F, 3) IC-SBP seed positions of the previous frame

    def reset(self) -> None:
        self._prev = []
        self._next_id = 1
        self._seeds_world = None

    def _fixed_seeds(self, mi: ModelInput) -> torch.Tensor | None:
        """Previous frame's seeds -> the nearest current points (within seed_radius_m), as ObPose reuses seeds."""
        if self._seeds_world is None or not len(self._seeds_world):
            return None
        R, t = mi.T_world_table[:3, :3], mi.T_world_table[:3, 3]
        p = (self._seeds_world - t) @ R
        d, j = cKDTree(mi.points).query(p, k=1)
        j = np.where(d <= self.cfg.seed_radius_m, j, -1)
        return torch.as_tensor(j[None], dtype=torch.long)

    # -------------------------------------------------------------- ids
    def _assign_ids(self, centres: list[np.ndarray], latents: list[np.ndarray]) -> list[str]:
        ids: list[str | None] = [None] * len(centres)
        if self._prev and centres:
            C = np.array([[np.linalg.norm(c - p[1]) for p in self._prev] for c in centres])
            L = np.array(
                [
                    [1.0 - float(z @ p[2] / (np.linalg.norm(z) * np.linalg.norm(p[2]) + 1e-9)) for p in self._prev]
                    for z in latents
                ]
            )
            cost = C + 0.02 * L
            rows, cols = linear_sum_assignment(cost)
            for r, c in zip(rows, cols):
                if C[r, c] <= self.cfg.match_radius_m:
                    ids[r] = self._prev[c][0]
        for i in range(len(ids)):
            if ids[i] is None:
                ids[i] = str(self._next_id)
                self._next_id += 1
        self._prev = [(i, c, z) for i, c, z in zip(ids, centres, latents)]
        return [str(i) for i in ids]

    # -------------------------------------------------------------- main
    def process(self, frame: RGBDFrame, robot: RobotState | None = None) -> SceneEstimate:
        """One frame -> SceneEstimate. robot: the robot's joint state and base pose at the frame (from
        /joint_states and TF; ``frame.robot`` where None), so that the points on its links are not taken for
        objects (the presets with a ``robot_margin_m``)."""
        torch.set_num_threads(self.cfg.threads)
        t0 = time.perf_counter()
        validate_frame(frame)
        pcfg = self.model.cfg.preprocess
        rng = np.random.default_rng(self.cfg.seed)
        mi = prepare_input(frame, pcfg, rng, robot=robot if robot is not None else frame.robot)
        timings = {"preprocess": time.perf_counter() - t0}
        H, W = frame.depth.shape
        mask = np.zeros((H, W), np.uint16)
        if mi.n_fg == 0:
            timings["total"] = time.perf_counter() - t0
            return SceneEstimate(stamp_ns=frame.stamp_ns, instance_mask=mask, objects=[], timings=timings)
        batch = frame_batch(mi, frame)
        g = torch.Generator().manual_seed(self.cfg.seed)
        t1 = time.perf_counter()
        out = self.model.infer(batch, g, fixed_seeds=self._fixed_seeds(mi))
        timings["model"] = time.perf_counter() - t1
        t2 = time.perf_counter()
        labels = out["labels"][0].copy()  # (N,) slot index 1..S, 0 = background
        poses = out["poses"]
        # points left to the redundant scope or to a slot too small to be an object join the nearest object
        orphan = (labels == 0) & (out["raw_labels"][0] != 0)
        if orphan.any() and (labels > 0).any():
            _, j = cKDTree(mi.points[labels > 0]).query(mi.points[orphan], k=1)
            labels[orphan] = labels[labels > 0][j]
        # label every foreground pixel of the preprocessing grid (stride 1 at 128 px, 2 at 640 px) by its
        # nearest model point, fill depth holes, and upsample the label grid to the input size
        st = mi.stride
        pt, idx = mi.pixel_points, mi.pixel_index
        fg = in_workspace(pt, pcfg) & (pt[:, 2] > self.cfg.pixel_fg_height_m)
        d, nn = cKDTree(mi.points).query(pt[fg], k=1, distance_upper_bound=self.cfg.label_radius_m)
        hit = np.isfinite(d)
        Hs, Ws = (H + st - 1) // st, (W + st - 1) // st
        grid = np.zeros(Hs * Ws, np.int64)
        fg_idx = idx[np.flatnonzero(fg)[hit]]
        grid[(fg_idx // W) // st * Ws + (fg_idx % W) // st] = labels[nn[hit]]
        grid = self._fill_holes(grid.reshape(Hs, Ws), frame.depth[::st, ::st])
        slot_img = np.repeat(np.repeat(grid, st, 0), st, 1)[:H, :W].reshape(-1)
        objects: list[ObjectEstimate] = []
        centres, latents, slots = [], [], []
        S = self.model.cfg.segmentation.n_slots
        counts = np.bincount(slot_img, minlength=S + 2)
        for s in range(1, S + 1):
            if not poses.valid[0, s - 1] or counts[s] < self.cfg.min_pixels:
                slot_img[slot_img == s] = 0
                continue
            T_to = np.eye(4)
            T_to[:3, :3], T_to[:3, 3] = poses.R[0, s - 1], poses.T[0, s - 1]
            T_wo = mi.T_world_table @ T_to
            c_obs = mi.points[labels == s].mean(axis=0) if (labels == s).any() else poses.T[0, s - 1]
            centres.append(mi.T_world_table[:3, :3] @ c_obs + mi.T_world_table[:3, 3])  # id matching: observed centroid
            latents.append(out["z"][0, s - 1].astype(np.float32))
            slots.append((s, T_wo))
        ids = self._assign_ids(centres, latents)
        seed_idx = [out["seeds"][0, s - 1] for s, _ in slots]
        sp = mi.points[seed_idx] if seed_idx else np.zeros((0, 3))
        self._seeds_world = sp @ mi.T_world_table[:3, :3].T + mi.T_world_table[:3, 3]
        recon = self.reconstruct(out, mi) if self.cfg.reconstruct else {}
        remap = np.zeros(S + 2, np.uint16)
        for k, ((s, T_wo), oid) in enumerate(zip(slots, ids)):
            # the perception contract (CONVENTIONS.md): mask value = the detection's numeric id
            mask_id = int(oid) if oid.isdigit() and 0 < int(oid) <= 65535 else k + 1
            remap[s] = mask_id
            objects.append(
                ObjectEstimate(
                    id=oid,
                    mask_id=mask_id,
                    score=float((labels == s).mean()),
                    pose=Pose.from_matrix(T_wo),
                    size=poses.size[0, s - 1].astype(float),
                    latent=latents[k],
                    class_id="",
                    points=recon.get(s),
                )
            )
        mask = remap[slot_img].reshape(H, W)
        timings["postprocess"] = time.perf_counter() - t2
        timings["total"] = time.perf_counter() - t0
        extras = {"T_world_table": mi.T_world_table}
        if self.cfg.reconstruct:
            extras["observed_points"] = self.observed_points(out, mi, [s for s, _ in slots])
        return SceneEstimate(
            stamp_ns=frame.stamp_ns, instance_mask=mask, objects=objects, timings=timings, extras=extras
        )

    def _fill_holes(self, lab: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """Pixels with no depth return take the label of the nearest labelled pixel within a small radius."""
        from scipy.ndimage import distance_transform_edt

        holes = ~(np.isfinite(depth) & (depth > 0))
        if not holes.any() or not (lab > 0).any():
            return lab
        r = self.cfg.hole_fill_px_at_128 * lab.shape[1] / 128.0
        dist, (iy, ix) = distance_transform_edt(lab == 0, return_indices=True)
        fill = holes & (dist <= r)
        out = lab.copy()
        out[fill] = lab[iy[fill], ix[fill]]
        return out

    @torch.no_grad()
    def reconstruct(self, out: dict[str, Any], mi: ModelInput) -> dict[int, np.ndarray]:
        """The model's predicted surface of each slot: the occupied voxels (phi > recon_occupancy_threshold) of its
        object-GRAF in its box (x1.3), in world. The observed points are not part of it (``observed_points``)."""
        m, ob = self.model, self.model.cfg.object
        poses = out["poses"]
        n = self.cfg.recon_voxels
        g = (np.arange(n) + 0.5) / n - 0.5
        grid = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)  # (n^3, 3) in [-0.5, 0.5]
        res: dict[int, np.ndarray] = {}
        for s in range(1, m.cfg.segmentation.n_slots + 1):
            if not poses.valid[0, s - 1]:
                continue
            R, T, size = poses.R[0, s - 1], poses.T[0, s - 1], np.maximum(poses.size[0, s - 1], 0.02)
            q = (grid * size * 1.3) @ R.T + T  # table frame
            q = q[q[:, 2] > 0.0]
            qt = torch.as_tensor(q, dtype=torch.float32)[None]
            z = out["z_t"][:, s - 1 : s]
            logit, _ = m.graf(m.obj_graf, z, m._canon(qt, out["T_t"][:, s - 1 : s], out["R_t"][:, s - 1 : s]))
            occ = occupancy(logit[0, 0]).numpy() > ob.recon_occupancy_threshold
            res[s] = (q[occ] @ mi.T_world_table[:3, :3].T + mi.T_world_table[:3, 3]).astype(np.float32)
        return res

    @staticmethod
    def observed_points(out: dict[str, Any], mi: ModelInput, slots: list[int]) -> np.ndarray:
        """The observed foreground points of ``slots`` in world: merged with the predicted surface, they make the
        product's object cloud (scored as a separate figure)."""
        keep = np.isin(out["labels"][0], slots)
        return (mi.points[keep] @ mi.T_world_table[:3, :3].T + mi.T_world_table[:3, 3]).astype(np.float32)


def _make(
    mode: str,
    checkpoint: str | Path | None = None,
    n_points: int | None = None,
    n_slots: int | None = None,
    drop_observed: float | None = None,
    reconstruct: bool = False,
    seed: int = 0,
    threads: int = 1,
    **options: Any,
) -> DreamUp3DPipeline:
    """options: inference-time fields of ObjectConfig / SegmentationConfig (e.g. voxels_infer=8,
    completion_max_dist_m=0.04, min_points=20); anything else is refused."""
    from dreamup3d_perception.config import ARCH_EXEMPT
    from workcell.errors import ConfigError

    overrides: dict[str, dict[str, Any]] = {"object": {"shape_completion": mode == "dreamup3d"}}
    for k, v in options.items():
        sec = next((sec for sec, name in ARCH_EXEMPT if name == k and name != "shape_completion"), None)
        if sec is None:
            allowed = sorted(name for _, name in ARCH_EXEMPT)
            raise ConfigError(f"unknown {mode} option {k!r}; inference options: {', '.join(allowed)}")
        overrides.setdefault(sec, {})[k] = v
    if drop_observed is not None:
        overrides["object"]["drop_observed"] = float(drop_observed)
    if n_points:
        overrides.setdefault("preprocess", {})["n_points"] = int(n_points)
    model = load_model(checkpoint, overrides=overrides)
    if n_slots and n_slots != model.cfg.segmentation.n_slots:
        model.cfg.segmentation.n_slots = int(n_slots)  # IC-SBP has no per-slot weights: K may change at inference
    return DreamUp3DPipeline(model, mode, PipelineConfig(reconstruct=reconstruct, seed=seed, threads=threads))


def make_dreamup3d(**options: Any) -> DreamUp3DPipeline:
    """The DreamUp3D pipeline (shape completion before the box search)."""
    return _make("dreamup3d", **options)


def make_obpose(**options: Any) -> DreamUp3DPipeline:
    """The ObPose baseline: the same trained network, boxes from the observed points only."""
    return _make("obpose", **options)
