"""Configuration of the DreamUp3D / ObPose model, its preprocessing and its training.

One documented dataclass per component and the named presets in ONE dict (``PRESETS``):
- ``cpu``: what ships, equal to models/dreamup3d_cpu/config.json (the dataclass defaults): a network
  sized for about 2 hours of training on one CPU core, and the shipped inference options. Its
  ``train`` section is the final fine-tuning stage (shape voxels jittered, lr 2e-4);
  scripts/reproduce_models.sh gives the first stage's overrides;
- ``gpu``: the larger, thesis-like network (not trained in this project), otherwise as ``cpu``;
- ``test``: a shrunk network for the unit tests (a few seconds per step on CPU), otherwise as ``cpu``;
- ``clutter_cpu``: cluttered tables (the ``clutter`` data: 2-12 touching and stacked objects, textured
  table, robot in view, 640x480): 12 slots, 1024 foreground points, a colour-aware clustering embedding,
  a finer background plane, the robot's base cut from the input; 6 hours of one-thread training in resumable
  chunks (``train.budget_minutes``);
- ``clutter_gpu``: the larger recipe of the same design for an accelerator;
- ``clutter_test``: ``clutter_cpu``'s design shrunk for the unit tests (12 slots).
Every field added for the clutter presets defaults to the ``cpu`` behaviour.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import asdict, dataclass, field
from typing import Any

from workcell.errors import CheckpointError, ConfigError


@dataclass
class PreprocessConfig:
    """Depth -> point cloud -> the model's input set (thesis 6.3.1)."""

    n_points: int = 512  # N: foreground points fed to the backbone
    n_bg_points: int = 128  # table (plane) points fed to the background encoder
    pixel_stride: int = 2  # deproject every stride-th pixel of large frames (640x480 -> 320x240)
    max_raw_points: int = 40000  # random subset of the deprojected cloud used for plane fitting
    workspace_min: tuple[float, float, float] = (-0.45, -0.45, -0.05)  # crop box in the table frame (m)
    workspace_max: tuple[float, float, float] = (0.45, 0.45, 0.45)
    plane_threshold_m: float = 0.006  # RANSAC inlier distance to the table plane
    plane_iterations: int = 150  # RANSAC hypotheses
    fg_height_m: float = 0.008  # points higher than this above the plane are foreground candidates
    outlier_k: int = 8  # statistical outlier removal: neighbours
    outlier_std: float = 2.5  # ... and the std-ratio threshold
    dbscan_eps_m: float = 0.02  # DBSCAN noise removal on the foreground (noise label -1 is dropped)
    dbscan_min_points: int = 4
    fg_min_points: int = 30  # fewer foreground points than this = an empty scene
    # the robot's base: world position of panda_link0 (its static TF); () = no base cut. Points within
    # robot_base_radius_m of it horizontally (link 0 of the URDF reaches 0.155 m) and below robot_base_height_m
    # above the table (links 0-1 reach 0.39 m) are not input
    robot_base_xyz: tuple[float, ...] = ()
    robot_base_radius_m: float = 0.16
    robot_base_height_m: float = 0.40
    # > 0: with the robot's joint state, points within this of its links (URDF forward kinematics) are not input
    robot_margin_m: float = 0.0


@dataclass
class BackboneConfig:
    """KPConv-style point U-Net (thesis 6.3.1; light version of the ObPose encoder)."""

    channels: tuple[int, ...] = (24, 48, 64)  # per level; level i has N / stride^i points
    stride: int = 4  # farthest-point downsampling factor between levels
    n_neighbors: int = 12  # kNN neighbourhood of each KPConv
    n_kernel_points: int = 15  # one at the centre, the rest on a shell
    radius_m: float = 0.025  # kernel radius at level 0, doubling per level
    out_dim: int = 64  # D of zeta


@dataclass
class SegmentationConfig:
    """IC-SBP (thesis 6.3.2 / eq. 5.1-5.3)."""

    n_slots: int = 5  # object slots (besides background m_0 and the redundant scope m_K)
    embed_dim: int = 5  # learned colour-embedding channels (semi-convolution, gate initialised at 0)
    position_scale_m: float = 0.25  # position term of the embedding: (p + offset) / scale
    min_points: int = 20  # slots with fewer (argmax) points are not objects
    color_gate_init: float = 0.1  # start value of the learned colour-embedding gate g_c
    rgb_gate_init: float = (
        0.0  # > 0: the input colour joins the embedding as g_rgb * rgb (a learned gate starting here); 0 = absent
    )
    scope_eps: float = 1e-6
    # the IC-SBP kernel width sigma of alpha = exp(-|c - c_seed|^2 / sigma): 0 = learned (the thesis; it starts
    # at 1 / (K ln 2)); > 0 = fixed at this value, not trained (a learned sigma widens as training goes on and
    # one slot comes to hold several touching objects, docs/dreamup3d.md); an inference option too
    kernel_sigma: float = 0.0


@dataclass
class ObjectConfig:
    """Object/shape/background encoders and tri-plane GRAFs (thesis 6.3.3-6.3.4)."""

    feat_dim: int = 32  # zeta^feat channels
    z_dim: int = 32  # z_k (object latent, a Gaussian)
    e_dim: int = 32  # e_k (shape-completion embedding)
    z_bg_dim: int = 16  # z_bg
    enc_hidden: int = 64  # PointNet-style encoder width
    plane_res: int = 16  # tri-plane resolution R (R x R per plane)
    plane_channels: int = 8  # channels per plane
    dec_hidden: int = 48  # GRAF MLP width
    box_size_m: float = 0.28  # b of eq. 6.1: side of the cube in which an object GRAF lives
    voxels: int = 8  # S: shape voxels per side (S^3 in the object cube) in training
    voxels_infer: int = 12  # ... and at inference: finer than in training needs a shape-GRAF trained between the voxel centres (train.voxel_jitter)
    completion_max_dist_m: float = (
        0.05  # completion voxels farther than this from the observed points are dropped (0 = keep all)
    )
    occupancy_threshold: float = (
        0.8  # phi_T of eq. 6.3 for the shape completion (shape-GRAF voxels that join the box search)
    )
    recon_occupancy_threshold: float = (
        0.5  # phi_T of the reconstruction (object-GRAF occupancy, `reconstruct`), independent of the completion's
    )
    completion_seeds: int = 2  # inference only: shape completions from this many seeds per slot (the IC-SBP seed, the member nearest the slot centroid, then farthest members), occupied voxels united
    box_on_table: bool = True  # add the box cloud's projection onto the table plane (objects rest on it; the geometric baseline's extend_to_table)
    bg_thickness_m: float = 0.008  # the background GRAF is a slab of this half-thickness around the plane
    bg_plane_res: int = 0  # resolution of the background GRAF's colour plane over the table (0 = plane_res); a textured table needs a finer one
    box_on_table_max_gap_m: float = 0.0  # > 0: only a slot whose lowest observed point is within this of the table gets the footprint (a stacked object does not); 0 = every slot
    so3_level_train: int = 1  # HEALPix SO(3) grid level in training (576 rotations)
    so3_level_infer: int = 2  # ... and at inference (4,608 rotations), then a local refinement
    box_beta: float = 0.01  # tolerance of the minimum-volume rule
    box_rotation_from: str = "observed"  # inference: "observed" (rotation from the observed points, the completion sets extents) or "all" (observed + completion points)
    box_refine_steps: int = 4  # local refinement rounds around the chosen grid rotation (0 = off)
    shape_completion: bool = True  # False = the ObPose baseline (box from observed points only)
    drop_observed: float = 0.0  # at inference, drop this fraction of observed points before the box search (Table 6.3)


@dataclass
class LossConfig:
    """Weights of the loss terms (thesis eq. 6.6-6.9 + sparsity + KL)."""

    sigma_std: float = 0.1  # colour likelihood std (rgb in [0, 1])
    w_obs: float = 1.0
    w_empty: float = 1.0
    w_shape: float = 1.0
    w_att: float = 5.0
    w_sparsity: float = 0.1
    w_kl: float = 1e-3
    w_scope: float = 0.5  # leftover scope penalty (ObPose eq. 5.12)
    w_boundary: float = 0.0  # > 0: neighbouring points share an IC-SBP slot as the surface cue says (dreamup3d_perception.boundary)
    rho_empty: float = 1.0  # density of the empty-space samples (uniform along the ray)


@dataclass
class TrainConfig:
    """Optimisation schedule and sampling of the training queries."""

    batch_size: int = 4
    lr: float = 2e-4
    max_iters: int = 20000
    n_surface: int = 512  # surface queries per sample, drawn from ALL views of the scene
    n_empty: int = 256  # empty-space queries along camera rays, all views
    n_sparsity: int = 128  # random workspace points for the sparsity loss
    bf16: bool = (
        True  # autocast the backbone and GRAFs in bf16 on a CPU with native bf16 (workcell.numerics; IC-SBP stays fp32)
    )
    threads: int = 1
    seed: int = 0
    val_every_s: float = 300.0
    ckpt_every_s: float = 180.0
    val_scenes: int = 20
    grad_clip: float = 5.0
    voxel_jitter: bool = True  # draw the shape voxels uniformly inside their cells each step (not at the centres), so a finer voxels_infer grid can be used
    budget_minutes: float = 0.0  # > 0: training stops once its wall time over all resumed chunks reaches this
    cache_depth_stride: int = 1  # the training cache keeps every n-th depth pixel of each view for the free-space tests (640x480 -> 160x120 at 4)
    rescan_every_s: float = 0.0  # > 0: the training split is re-read this often and scenes written since join the cache


@dataclass
class DreamUp3DConfig:
    """Everything that defines one model (saved in checkpoints and checked on load)."""

    preset: str = "cpu"
    preprocess: PreprocessConfig = field(default_factory=PreprocessConfig)
    backbone: BackboneConfig = field(default_factory=BackboneConfig)
    segmentation: SegmentationConfig = field(default_factory=SegmentationConfig)
    object: ObjectConfig = field(default_factory=ObjectConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict[str, Any]) -> DreamUp3DConfig:
        try:
            parts = {}
            for f in dataclasses.fields(DreamUp3DConfig):
                if f.name == "preset":
                    continue
                cls = {
                    "preprocess": PreprocessConfig,
                    "backbone": BackboneConfig,
                    "segmentation": SegmentationConfig,
                    "object": ObjectConfig,
                    "loss": LossConfig,
                    "train": TrainConfig,
                }[f.name]
                sub = dict(d.get(f.name, {}))
                for k, v in list(sub.items()):
                    if isinstance(v, list):
                        sub[k] = tuple(v)
                parts[f.name] = cls(**sub)
            return DreamUp3DConfig(preset=str(d.get("preset", "custom")), **parts)
        except (TypeError, KeyError) as exc:
            raise CheckpointError(f"checkpoint config is not a DreamUp3D config: {exc}") from exc


# Fields that change the network's tensors: a checkpoint must agree on these with the preset it claims.
ARCH_SECTIONS = ("backbone", "segmentation", "object")
ARCH_EXEMPT = {
    ("object", "shape_completion"),
    ("object", "drop_observed"),
    ("object", "so3_level_infer"),
    ("object", "voxels_infer"),
    ("object", "occupancy_threshold"),
    ("object", "recon_occupancy_threshold"),
    ("object", "box_on_table"),
    ("object", "completion_max_dist_m"),
    ("object", "box_refine_steps"),
    ("object", "box_beta"),
    ("object", "completion_seeds"),
    ("object", "box_rotation_from"),
    ("segmentation", "min_points"),
    ("segmentation", "kernel_sigma"),
    ("object", "box_on_table_max_gap_m"),
    ("preprocess", "pixel_stride"),
}


def _cpu() -> DreamUp3DConfig:
    # the dataclass defaults: models/dreamup3d_cpu/config.json (tests/test_shipped_presets.py)
    return DreamUp3DConfig(preset="cpu")


def _gpu() -> DreamUp3DConfig:
    # thesis-like sizes (ObPose release: 16k points, 16-32-64-64 KPConv, z 32+32; 8-layer NeRF 128 wide);
    # every field not named here is the cpu preset's
    return DreamUp3DConfig(
        preset="gpu",
        preprocess=PreprocessConfig(n_points=4096, n_bg_points=1024, pixel_stride=1),
        backbone=BackboneConfig(channels=(64, 128, 128, 256), stride=4, n_neighbors=24, out_dim=128),
        segmentation=SegmentationConfig(n_slots=6, embed_dim=8),
        object=ObjectConfig(
            feat_dim=64,
            z_dim=64,
            e_dim=64,
            z_bg_dim=32,
            enc_hidden=256,
            plane_res=32,
            plane_channels=32,
            dec_hidden=128,
            voxels=24,
            voxels_infer=24,
            so3_level_train=2,
            so3_level_infer=3,
        ),
        train=TrainConfig(
            batch_size=8,
            max_iters=100000,
            n_surface=4096,
            n_empty=2048,
            n_sparsity=1024,
            bf16=False,
            threads=8,
            val_every_s=1800.0,
            ckpt_every_s=900.0,
            val_scenes=200,
        ),
    )


def _test() -> DreamUp3DConfig:
    # a shrunk network that trains in seconds; every field not named here is the cpu preset's
    return DreamUp3DConfig(
        preset="test",
        preprocess=PreprocessConfig(n_points=256, n_bg_points=64, fg_min_points=10),
        backbone=BackboneConfig(channels=(16, 32), stride=4, n_neighbors=8, n_kernel_points=7, out_dim=32),
        segmentation=SegmentationConfig(n_slots=3, embed_dim=3, min_points=5),
        object=ObjectConfig(
            feat_dim=16,
            z_dim=8,
            e_dim=8,
            z_bg_dim=4,
            enc_hidden=32,
            plane_res=8,
            plane_channels=4,
            dec_hidden=16,
            voxels=6,
            voxels_infer=6,
            so3_level_train=0,
            so3_level_infer=1,
            box_refine_steps=1,
        ),
        train=TrainConfig(
            batch_size=2,
            lr=2e-3,
            max_iters=20,
            n_surface=128,
            n_empty=64,
            n_sparsity=32,
            bf16=False,
            val_every_s=1e9,
            ckpt_every_s=1e9,
            val_scenes=2,
        ),
    )


# the clutter presets fix the IC-SBP kernel at the learned one's start, 1 / (K ln 2): learned, it widens over
# training while the slots in use fall from 9 to under 5 per scene (docs/dreamup3d.md, Decisions)
CLUTTER_KERNEL_SIGMA = {k: 1.0 / (k * math.log(2.0)) for k in (12, 16)}
# ... and train neighbouring points to share a slot, or not across a concave crease: with the kernel fixed, the
# slots in use still fall, because a slot that covers two touching objects satisfies the objective
CLUTTER_W_BOUNDARY = 1.0


def _clutter_cpu() -> DreamUp3DConfig:
    # cluttered tables on one CPU thread (docs/dreamup3d.md, Decisions); every field not named here is the cpu preset's
    return DreamUp3DConfig(
        preset="clutter_cpu",
        preprocess=PreprocessConfig(
            n_points=1024,
            n_bg_points=512,
            pixel_stride=4,
            fg_height_m=0.005,
            robot_base_xyz=(-0.55, 0.0, 0.0),
            robot_margin_m=0.02,
        ),
        segmentation=SegmentationConfig(
            n_slots=12, embed_dim=8, color_gate_init=0.5, rgb_gate_init=0.5, kernel_sigma=CLUTTER_KERNEL_SIGMA[12]
        ),
        object=ObjectConfig(bg_plane_res=64, box_on_table_max_gap_m=0.02, so3_level_infer=1, box_refine_steps=6),
        loss=LossConfig(w_boundary=CLUTTER_W_BOUNDARY),
        train=TrainConfig(
            lr=3e-4,
            max_iters=200000,
            budget_minutes=360.0,
            ckpt_every_s=300.0,
            val_every_s=600.0,
            val_scenes=20,
            cache_depth_stride=4,
            rescan_every_s=1200.0,
            voxel_jitter=True,
        ),
    )


def _clutter_gpu() -> DreamUp3DConfig:
    # the clutter design at the gpu preset's sizes
    g = _gpu()
    return DreamUp3DConfig(
        preset="clutter_gpu",
        preprocess=PreprocessConfig(
            n_points=4096,
            n_bg_points=2048,
            pixel_stride=2,
            fg_height_m=0.005,
            robot_base_xyz=(-0.55, 0.0, 0.0),
            robot_margin_m=0.02,
        ),
        backbone=g.backbone,
        segmentation=SegmentationConfig(
            n_slots=16, embed_dim=8, color_gate_init=0.5, rgb_gate_init=0.5, kernel_sigma=CLUTTER_KERNEL_SIGMA[16]
        ),
        object=dataclasses.replace(g.object, bg_plane_res=128, box_on_table_max_gap_m=0.02),
        loss=dataclasses.replace(g.loss, w_boundary=CLUTTER_W_BOUNDARY),
        train=dataclasses.replace(
            g.train,
            budget_minutes=360.0,
            cache_depth_stride=2,
            rescan_every_s=1200.0,
            ckpt_every_s=600.0,
            val_every_s=900.0,
            val_scenes=50,
        ),
    )


def _clutter_test() -> DreamUp3DConfig:
    # clutter_cpu's design shrunk for the unit tests: 12 slots
    t = _test()
    c = _clutter_cpu()
    return DreamUp3DConfig(
        preset="clutter_test",
        preprocess=dataclasses.replace(
            t.preprocess,
            fg_height_m=c.preprocess.fg_height_m,
            robot_base_xyz=c.preprocess.robot_base_xyz,
            robot_margin_m=c.preprocess.robot_margin_m,
        ),
        backbone=t.backbone,
        segmentation=dataclasses.replace(
            t.segmentation, n_slots=12, color_gate_init=0.5, rgb_gate_init=0.5, kernel_sigma=CLUTTER_KERNEL_SIGMA[12]
        ),
        object=dataclasses.replace(t.object, bg_plane_res=16, box_on_table_max_gap_m=0.02),
        loss=dataclasses.replace(t.loss, w_boundary=CLUTTER_W_BOUNDARY),
        train=dataclasses.replace(t.train, cache_depth_stride=2),
    )


PRESETS: dict[str, Any] = {
    "cpu": _cpu,
    "gpu": _gpu,
    "test": _test,
    "clutter_cpu": _clutter_cpu,
    "clutter_gpu": _clutter_gpu,
    "clutter_test": _clutter_test,
}


def get_preset(name: str) -> DreamUp3DConfig:
    """A fresh copy of a named preset."""
    if name not in PRESETS:
        raise ConfigError(f"unknown dreamup3d preset {name!r}; known: {', '.join(PRESETS)}")
    return PRESETS[name]()


def check_compatible(saved: DreamUp3DConfig, expected: DreamUp3DConfig) -> None:
    """Raise CheckpointError when two configs disagree on anything that shapes the network."""
    a, b = saved.to_dict(), expected.to_dict()
    diffs = []
    for sec in ARCH_SECTIONS:
        for k, v in b[sec].items():
            if (sec, k) in ARCH_EXEMPT:
                continue
            va = a[sec].get(k)
            if isinstance(va, list):
                va = tuple(va)
            if isinstance(v, list):
                v = tuple(v)
            if va != v:
                diffs.append(f"{sec}.{k}: checkpoint {va!r} vs preset {v!r}")
    if diffs:
        raise CheckpointError(
            f"checkpoint was trained with another config than preset {expected.preset!r}: " + "; ".join(diffs)
        )
