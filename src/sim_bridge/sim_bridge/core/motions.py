"""Scripted robot motions for data: pushing episodes (as in the thesis's Panda Pushing
Dataset: the end effector moves along a random straight horizontal line through or near
the objects at a low height) and random pick-and-place episodes.

Both render a SimFrame every ``steps_per_frame`` physics steps; object ids (name,
mask_id) are those of the reset and stay the same over the whole video.

```python
with Workcell(SimConfig(camera=CameraConfig.d435(128, 128))) as wc:
    frames = list(push_episode(wc, seed=3))            # 20 SimFrames
    frames, result = pick_place_episode(wc, seed=4)    # SimFrames + PickPlaceResult
```
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from sim_bridge.core.camera import CameraConfig
from sim_bridge.core.catalogue import lookup
from sim_bridge.core.pickplace import PickPlaceResult, _down
from sim_bridge.core.workcell import SimFrame, Workcell
from workcell.errors import SimError
from workcell.records import ObjectState


@dataclass
class PushConfig:
    """A pushing episode.

    n_frames: frames in the video; steps_per_frame: physics steps (240 Hz) between frames.
    push_height: height of the finger tips above the table (m); length: (min, max) of the
    line length (m); through_object: the line passes through a random object's centre,
    offset sideways by N(0, offset_sigma); gripper_width: finger opening while pushing.
    control_every: physics steps per IK update along the line.
    """

    n_frames: int = 20
    steps_per_frame: int = 24
    push_height: float = 0.02
    length: tuple[float, float] = (0.25, 0.45)
    through_object: bool = True
    offset_sigma: float = 0.02
    start_clearance: float = 0.04
    gripper_width: float = 0.0
    control_every: int = 2
    noise: bool = True


def _footprints(objects: list[ObjectState]) -> list[tuple[np.ndarray, float]]:
    return [(o.pose.position[:2].copy(), 0.5 * float(np.hypot(o.size[0], o.size[1]))) for o in objects]


def push_line(objects: list[ObjectState], rng: np.random.Generator, cfg: PushConfig,
              workspace=(-0.18, 0.15, -0.25, 0.25)) -> tuple[np.ndarray, np.ndarray]:
    """(start, end) of a straight horizontal push whose start is clear of every object."""
    feet = _footprints(objects)
    for _ in range(200):
        theta = rng.uniform(-np.pi, np.pi)
        d = np.array([np.cos(theta), np.sin(theta)])
        n = np.array([-d[1], d[0]])
        if cfg.through_object and objects:
            mid = objects[int(rng.integers(len(objects)))].pose.position[:2] + n * rng.normal(0.0, cfg.offset_sigma)
        else:
            xmin, xmax, ymin, ymax = workspace
            mid = np.array([rng.uniform(xmin, xmax), rng.uniform(ymin, ymax)])
        L = rng.uniform(*cfg.length)
        start = mid - d * L * rng.uniform(0.45, 0.6)
        end = start + d * L
        if all(np.linalg.norm(start - c) > r + cfg.start_clearance for c, r in feet) and abs(start[0] + 0.55) > 0.3:
            z = cfg.push_height
            return np.array([start[0], start[1], z]), np.array([end[0], end[1], z])
    raise SimError("no clear start for a push line in this scene")


def push_episode(wc: Workcell, seed: int, cfg: PushConfig | None = None, n_objects: int | None = None,
                 names: list[str] | None = None, object_set: str = "train",
                 camera: CameraConfig | None = None) -> Iterator[SimFrame]:
    """Reset the scene from ``seed`` and yield ``cfg.n_frames`` SimFrames of a push.

    The arm starts (fingers down, closed) at the line's start, clear of the objects, and
    its grasp frame follows the line by IK at the control rate; the first frame is taken
    before it moves."""
    cfg = cfg or PushConfig()
    if cfg.n_frames < 2 or cfg.steps_per_frame < 1:
        raise SimError("a push needs n_frames >= 2 and steps_per_frame >= 1")
    objects = wc.reset(seed=seed, n_objects=n_objects, names=names, object_set=object_set)
    rng = np.random.default_rng([int(seed) & 0x7FFFFFFF, 7])
    start, end = push_line(objects, rng, cfg, wc.cfg.workspace)
    yaw = float(np.arctan2(*(end - start)[1::-1]))  # fingers across the line: a flat pusher
    q = _down(yaw)
    with wc.lock:
        robot = wc.robot
        robot.reset(robot.ik(start + [0, 0, 0.0], q), width=cfg.gripper_width)
        robot.set_gripper(cfg.gripper_width)
        robot.set_arm(robot.ik(start, q, rest=robot.arm_q()))
        wc.step(24)
    total = (cfg.n_frames - 1) * cfg.steps_per_frame
    k = 0
    for t in range(cfg.n_frames):
        if t > 0:
            with wc.lock:
                for _ in range(cfg.steps_per_frame // cfg.control_every):
                    k += cfg.control_every
                    a = min(k / total, 1.0)
                    robot.set_arm(robot.ik((1 - a) * start + a * end, q, rest=robot.arm_q()))
                    wc.step(cfg.control_every)
                rest = cfg.steps_per_frame % cfg.control_every
                if rest:
                    wc.step(rest)
        yield wc.render(camera=camera, noise=cfg.noise)


def random_target(wc: Workcell, name: str, rng: np.random.Generator, tries: int = 30,
                  why: list[str] | None = None) -> tuple[np.ndarray, float] | None:
    """A free and reachable place target (xy, yaw) for object ``name``, or None. The
    planner's message for every refused target is appended to ``why``. Gives up at once
    when the object itself cannot be taken (too wide, a neighbour in the hand's way)."""
    xmin, xmax, ymin, ymax = wc.cfg.workspace
    for _ in range(tries):
        xy = np.array([rng.uniform(xmin, xmax), rng.uniform(ymin, ymax)])
        yaw = float(rng.uniform(-np.pi, np.pi))
        res = wc.pick_place(name, place_xy=xy, place_yaw=yaw, dry_run=True)
        if res.success:
            return xy, yaw
        msg = res.message
        if why is not None:
            why.append(msg)
        if res.stage == "pick":
            break
    return None


def pick_place_episode(wc: Workcell, seed: int, steps_per_frame: int = 24, n_objects: int | None = None,
                       object_set: str = "train", camera: CameraConfig | None = None, noise: bool = True,
                       max_frames: int = 400) -> tuple[list[SimFrame], PickPlaceResult | None]:
    """Reset from ``seed``, pick a random graspable object, place it at a random free and
    reachable target; a SimFrame every ``steps_per_frame`` steps (at most ``max_frames``).
    Returns (frames, result); result is None when the scene had no graspable object or no
    free target (then frames holds the single initial frame)."""
    objects = wc.reset(seed=seed, n_objects=n_objects, object_set=object_set)
    rng = np.random.default_rng([int(seed) & 0x7FFFFFFF, 8])
    frames = [wc.render(camera=camera, noise=noise)]
    cands = [o.name for o in objects if lookup(o.name).graspable]
    rng.shuffle(cands)
    for name in cands:
        target = random_target(wc, name, rng)
        if target is None:
            continue
        count = [0]

        def on_step(count: list[int] = count) -> None:
            count[0] += 1
            if count[0] % steps_per_frame == 0 and len(frames) < max_frames:
                frames.append(wc.render(camera=camera, noise=noise))

        res = wc.pick_place(name, place_xy=target[0], place_yaw=target[1], on_step=on_step)
        frames.append(wc.render(camera=camera, noise=noise))
        return frames, res
    return frames, None
