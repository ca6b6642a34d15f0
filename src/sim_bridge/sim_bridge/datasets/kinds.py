"""The dataset kinds, registered by name: a documented config and a function seed -> arrays.

Each ``make(wc, seed, cfg, object_set)`` gets a live ``sim_bridge.core.Workcell`` owned by its worker
process and returns the dict of arrays of one file (keys in ``format.KEYS[kind]``). Everything random
is drawn from ``numpy.random.default_rng(seed)`` and the sim's own seeded reset, so a seed gives the
same scene on every run and machine.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from sim_bridge.datasets.clutter import ClutterConfig, make_clutter
from sim_bridge.datasets.clutter import catalogue as clutter_catalogue
from workcell.errors import ConfigError, DatasetError

# --- configs ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class TabletopConfig:
    """Static multi-view RGB-D scenes (DreamUp3D / ObPose static setting).

    resolution: square image size (ObPose uses 128).
    views: one (azimuth deg, radius m, height m) per camera around the workspace centre; view 0 is
    the front view (+x side, facing the robot). The robot stands at -x, so no camera is put behind
    it: two side views and a high front view complete the four.
    target: the point every camera looks at (the centre of the sim's object workspace, world m).
    jitter_deg / jitter_m: random perturbation of each view's azimuth and eye/target position.
    min_objects/max_objects: objects per scene (inclusive).
    n_points: ground-truth surface points per object. noise: apply the sim's sensor noise model.
    camera_model: d435 | d415 intrinsics.
    """

    resolution: int = 128
    views: tuple[tuple[float, float, float], ...] = (
        (0.0, 0.52, 0.42),
        (95.0, 0.52, 0.42),
        (-95.0, 0.52, 0.42),
        (20.0, 0.28, 0.75),
    )
    target: tuple[float, float, float] = (-0.015, 0.0, 0.03)
    jitter_deg: float = 8.0
    jitter_m: float = 0.03
    min_objects: int = 2
    max_objects: int = 4
    n_points: int = 2048
    noise: bool = True
    camera_model: str = "d435"

    @property
    def n_views(self) -> int:
        return len(self.views)


@dataclass(frozen=True)
class PushingConfig:
    """Panda Pushing Dataset-like videos (APEX, thesis ch. 4), from the sim's ``motions.push_episode``.

    resolution: square image size (P2D: 128). n_frames: frames per video (P2D: 20).
    min_objects/max_objects: objects per video (P2D: up to 3). camera_eye/camera_target: the
    fixed front camera (world, m). push_height: finger-tip height above the table (m).
    push_length: (min, max) length of the straight horizontal line (m). push_through_object:
    the line passes (near) a random object's centre so that something moves. steps_per_frame:
    physics steps (240 Hz) between frames (24: 10 frames per second). control_every: physics steps
    per IK update along the line (6: four per frame; the sim's default of 2 costs 3x the IK time
    for a line that is already straight). noise: sensor noise model.
    """

    resolution: int = 128
    n_frames: int = 20
    min_objects: int = 1
    max_objects: int = 3
    camera_eye: tuple[float, float, float] = (0.70, 0.0, 0.70)
    camera_target: tuple[float, float, float] = (-0.15, 0.0, 0.0)
    push_height: float = 0.02
    push_length: tuple[float, float] = (0.25, 0.45)
    push_through_object: bool = True
    steps_per_frame: int = 24
    control_every: int = 6
    noise: bool = True
    camera_model: str = "d435"


@dataclass(frozen=True)
class Video3DConfig:
    """RGB-D videos of pushed objects for the ObPose video setting: PushingConfig plus optional
    extra views from TabletopConfig's view list (n_views = 1 keeps the front camera only)."""

    pushing: PushingConfig = PushingConfig(n_frames=10)
    n_views: int = 1


@dataclass(frozen=True)
class PairsConfig:
    """Two tabletop scenes of the same objects in new places (object matching, thesis Table 6.2).

    scene: the TabletopConfig of both scenes (n_views may be reduced: matching uses view 0).
    """

    scene: TabletopConfig = TabletopConfig(views=((0.0, 0.52, 0.42),))


# --- helpers ---------------------------------------------------------------------------------


def _camera(model: str, res: int, eye, target):
    from sim_bridge.core import CameraConfig

    base = CameraConfig.d435(res, res) if model == "d435" else CameraConfig.d415(res, res)
    return base.look_at(tuple(float(x) for x in eye), tuple(float(x) for x in target))


def ring_views(cfg: TabletopConfig, rng: np.random.Generator) -> list[tuple[np.ndarray, np.ndarray]]:
    """(eye, target) of each view, jittered."""
    out = []
    c = np.asarray(cfg.target, float)
    for az_deg, radius, height in cfg.views:
        az = np.deg2rad(az_deg + rng.uniform(-cfg.jitter_deg, cfg.jitter_deg))
        eye = np.array([c[0] + radius * np.cos(az), c[1] + radius * np.sin(az), height])
        eye += rng.uniform(-cfg.jitter_m, cfg.jitter_m, 3)
        target = c + rng.uniform(-cfg.jitter_m, cfg.jitter_m, 3) * [1, 1, 0.3]
        out.append((eye, target))
    return out


def _pose7(pose) -> np.ndarray:
    return np.concatenate([np.asarray(pose.position, float), np.asarray(pose.quaternion, float)])


def _object_arrays(objects) -> dict[str, np.ndarray]:
    return {
        "names": np.array([o.name for o in objects], dtype=str),
        "class_ids": np.array([o.class_id for o in objects], dtype=str),
        "mask_ids": np.array([o.mask_id for o in objects], dtype=np.int32),
        "sizes": np.array([np.asarray(o.size, float) for o in objects]).reshape(-1, 3),
        "symmetry": np.array([str(getattr(o.symmetry, "value", o.symmetry)) for o in objects], dtype=str),
    }


def _shots(wc, cams, noise: bool) -> dict[str, np.ndarray]:
    return _stack_shots([wc.render(camera=cam, noise=noise) for cam in cams])


def _stack_shots(shots) -> dict[str, np.ndarray]:
    rgb, depth, mask, robot, K, T = [], [], [], [], [], []
    for shot in shots:
        rgb.append(shot.frame.rgb)
        depth.append(shot.frame.depth.astype(np.float32))
        mask.append(shot.instance_mask.astype(np.uint16))
        robot.append(shot.robot_mask.astype(bool))
        K.append(np.asarray(shot.frame.camera.K, float))
        T.append(np.asarray(shot.frame.T_world_camera, float))
    return {
        "rgb": np.stack(rgb),
        "depth": np.stack(depth),
        "mask": np.stack(mask),
        "robot_mask": np.stack(robot),
        "K": np.stack(K),
        "T_world_camera": np.stack(T),
    }


def _n_objects(rng: np.random.Generator, lo: int, hi: int) -> int:
    if not 1 <= lo <= hi:
        raise ConfigError(f"object counts must satisfy 1 <= min <= max, got {lo}, {hi}")
    return int(rng.integers(lo, hi + 1))


# --- generators ------------------------------------------------------------------------------


def make_tabletop(wc, seed: int, cfg: TabletopConfig, object_set: str, names: list[str] | None = None) -> dict:
    rng = np.random.default_rng([seed, 1])
    if names is None:
        objects = wc.reset(
            seed=seed, n_objects=_n_objects(rng, cfg.min_objects, cfg.max_objects), object_set=object_set
        )
    else:
        objects = wc.reset(seed=seed, names=names, object_set=object_set)
    cams = [_camera(cfg.camera_model, cfg.resolution, e, t) for e, t in ring_views(cfg, rng)]
    out = _shots(wc, cams, cfg.noise)
    objects = wc.objects() if hasattr(wc, "objects") else objects
    out.update(_object_arrays(objects))
    out["poses"] = np.array([_pose7(o.pose) for o in objects]).reshape(-1, 7)
    out["gt_points"] = np.stack([np.asarray(wc.surface_points(o.name, n=cfg.n_points), np.float32) for o in objects])
    out["seed"] = np.int64(seed)
    return out


def make_pairs(wc, seed: int, cfg: PairsConfig, object_set: str) -> dict:
    a = make_tabletop(wc, seed, cfg.scene, object_set)
    names = [str(n) for n in a["class_ids"]]
    # the same objects, in new places: a second reset with the same names and another seed
    b = make_tabletop(wc, seed + SECOND_SCENE_SEED_SHIFT, cfg.scene, object_set, names=names)
    if sorted(b["class_ids"]) != sorted(a["class_ids"]):
        raise DatasetError(f"pair {seed}: the second scene has other objects than the first")
    out = {f"a_{k}": v for k, v in a.items() if k != "seed"}
    out.update({f"b_{k}": v for k, v in b.items() if k != "seed"})
    out["seed"] = np.int64(seed)
    return out


SECOND_SCENE_SEED_SHIFT = 500_000  # the second scene of a pair uses seed + this (same split range)


def make_pushing(wc, seed: int, cfg: PushingConfig, object_set: str, extra_cams: list | None = None) -> dict:
    from sim_bridge.core.motions import PushConfig, push_episode

    rng = np.random.default_rng([seed, 2])
    n = _n_objects(rng, cfg.min_objects, cfg.max_objects)
    cam = _camera(cfg.camera_model, cfg.resolution, cfg.camera_eye, cfg.camera_target)
    push = PushConfig(
        n_frames=cfg.n_frames,
        steps_per_frame=cfg.steps_per_frame,
        push_height=cfg.push_height,
        length=tuple(cfg.push_length),
        through_object=cfg.push_through_object,
        noise=cfg.noise,
        control_every=cfg.control_every,
    )
    frames: list[dict[str, np.ndarray]] = []
    poses: list[np.ndarray] = []
    ee: list[np.ndarray] = []
    objects = None
    for shot in push_episode(wc, seed, push, n_objects=n, object_set=object_set, camera=cam):
        if objects is None:
            objects = shot.objects
            by_name = {o.name: i for i, o in enumerate(objects)}
        views = [shot] + [wc.render(camera=c, noise=cfg.noise) for c in (extra_cams or [])]
        frames.append(_stack_shots(views))
        p = np.zeros((len(objects), 7))
        for o in shot.objects:
            p[by_name[o.name]] = _pose7(o.pose)
        poses.append(p)
        ee.append(np.asarray(wc.ee_pose(), float)[:3, 3])
    if len(frames) != cfg.n_frames or objects is None:
        raise DatasetError(f"video {seed}: the push gave {len(frames)} frames, not {cfg.n_frames}")
    out = {k: np.stack([f[k] for f in frames]) for k in frames[0]}
    out["K"], out["T_world_camera"] = out["K"][0], out["T_world_camera"][0]
    if extra_cams is None:  # single view: no view axis
        out = {k: (v[:, 0] if k not in ("K", "T_world_camera") else v[0]) for k, v in out.items()}
    out.update(_object_arrays(objects))
    out["poses"] = np.stack(poses)
    out["ee_positions"] = np.stack(ee)
    out["push_start"], out["push_end"] = ee[0], ee[-1]
    out["seed"] = np.int64(seed)
    return out


def make_video3d(wc, seed: int, cfg: Video3DConfig, object_set: str) -> dict:
    rng = np.random.default_rng([seed, 3])
    ring = TabletopConfig()
    ring = replace(ring, views=ring.views[: max(1, min(cfg.n_views, len(ring.views)))])
    extra = [_camera(cfg.pushing.camera_model, cfg.pushing.resolution, e, t) for e, t in ring_views(ring, rng)[1:]]
    return make_pushing(wc, seed, cfg.pushing, object_set, extra_cams=extra if cfg.n_views > 1 else None)


# --- registry --------------------------------------------------------------------------------


@dataclass(frozen=True)
class KindSpec:
    """One dataset kind: its config class, generator, and what the Workcell needs."""

    config: type
    make: Callable[..., dict]
    description: str
    objects: Callable[[str], dict] | None = None  # object set -> catalogue; None: the simulator's sets
    workcell: str = "sim_bridge.core.workcell:Workcell"  # the Workcell class its workers run

    def sim_options(self, cfg: Any) -> dict[str, Any]:
        return {}

    def catalogue(self, object_set: str) -> list[str]:
        from sim_bridge.core.catalogue import object_set as _set

        return sorted((self.objects or _set)(object_set))

    def new_workcell(self, sim_cfg: Any) -> Any:
        import importlib

        module, _, name = self.workcell.partition(":")
        return getattr(importlib.import_module(module), name)(sim_cfg)


KINDS: dict[str, KindSpec] = {
    "tabletop": KindSpec(TabletopConfig, make_tabletop, "static 4-view RGB-D scenes of 2-4 objects (DreamUp3D/ObPose)"),
    "pairs": KindSpec(PairsConfig, make_pairs, "two tabletop scenes of the same objects in new places (matching)"),
    "pushing": KindSpec(PushingConfig, make_pushing, "20-frame 128x128 Panda pushing videos (APEX, P2D-like)"),
    "video3d": KindSpec(Video3DConfig, make_video3d, "RGB-D pushing videos, optional extra views (ObPose video)"),
    "clutter": KindSpec(
        ClutterConfig,
        make_clutter,
        "640x480 4-view workcell scenes of 2-12 touching, stacked, textured objects (6-12 on test)",
        objects=clutter_catalogue,
        workcell="sim_bridge.datasets.clutter:ClutterWorkcell",
    ),
}


def kind_config(kind: str, overrides: dict[str, Any]) -> Any:
    """The kind's default config with ``overrides`` (field -> value; 'resolution' reaches nested configs)."""
    cfg = KINDS[kind].config()
    known = _field_names(cfg)
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ConfigError(
            f"{kind}: unknown generator option(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}"
        )
    return _apply(cfg, dict(overrides))


def _field_names(cfg: Any) -> set[str]:
    out = set()
    for f in fields(cfg):
        sub = getattr(cfg, f.name)
        out |= _field_names(sub) if hasattr(sub, "__dataclass_fields__") else {f.name}
    return out


def _apply(cfg: Any, overrides: dict[str, Any]) -> Any:
    names = {f.name for f in fields(cfg)}
    mine = {k: v for k, v in overrides.items() if k in names and not hasattr(getattr(cfg, k), "__dataclass_fields__")}
    cfg = replace(cfg, **mine)
    for f in fields(cfg):
        sub = getattr(cfg, f.name)
        if hasattr(sub, "__dataclass_fields__"):
            cfg = replace(cfg, **{f.name: _apply(sub, overrides)})
    return cfg
