"""The ``clutter`` dataset kind: cluttered workcell scenes at the camera's 640x480, in the tabletop format.

A scene holds 2-12 objects (6-12 on the test and held-out seed ranges) from a catalogue of the
simulator's objects and procedural shapes (``sim_bridge.core.procedural``). The objects are dropped in
a pile-like arrangement and settled by pybullet physics: most are put next to an earlier one, some
above one (they come to stand or lean on it), some tilted; in most scenes they are then pulled together
for a quarter of a second, so that objects touch, occlude each other and rest on each other. A scene where an object leaves the table area, or that does not come to rest,
is drawn again from the next attempt of its seed. Appearance is randomised per scene: a procedural
texture (``sim_bridge.core.textures``) for every object, the table and the floor; the light direction
(pybullet's renderer casts the shadows along it); the light colour and the ambient level (a colour
gain and offset on the rendered image, since the EGL renderer takes the direction only). The Panda
stands in view at a random arm configuration that touches neither the table, the objects nor itself.
The cameras are the tabletop's four views as a RealSense D435 on a workcell mount, each moved by up to
``jitter_m`` and turned by up to ``jitter_deg`` (and rolled by up to ``roll_deg``) per scene; the sensor
noise model of the simulator applies.

The files hold the tabletop keys (``workcell.datasets.format.KEYS['tabletop']``; robot pixels are 0 in
``mask`` and True in ``robot_mask``) and four more: ``contacts`` (n, n) bool, the object pairs in
contact after settling; ``on_table`` (n,) bool, the objects that touch the table (the others rest
on objects only); and the robot's own state, ``joint_positions`` (9,) and ``T_world_base`` (4, 4), which
is what the live robot publishes on /joint_states and /tf_static (proprioception, so perception may
read it, unlike the masks and poses).
"""

from __future__ import annotations

import zlib
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from sim_bridge.core import catalogue as cat
from sim_bridge.core import mesh as M
from sim_bridge.core import procedural as P
from sim_bridge.core import textures as TX
from sim_bridge.core.camera import CameraConfig, view_gl
from sim_bridge.core.robot import HOME, LOWER, UPPER
from sim_bridge.core.workcell import Workcell, _Body
from workcell.datasets.format import SEED_BASES
from workcell.errors import DatasetError, SimError
from workcell.records import Symmetry

# the tabletop's four camera positions: (azimuth deg, radius m, height m) around the target
MAX_STACK_Z = 0.16  # objects are dropped onto others whose top is below this height (m)
SKIN_TILE = 0.5  # metres of table or floor one texture image covers
SOLVER_ITERATIONS = 15  # enough for objects coming to rest (the workcell's 100 serve grasping)
VIEWS = ((0.0, 0.52, 0.42), (95.0, 0.52, 0.42), (-95.0, 0.52, 0.42), (20.0, 0.28, 0.75))


@dataclass(frozen=True)
class ClutterConfig:
    """Cluttered multi-view RGB-D scenes.

    width/height: image size (the D435 colour stream's 640x480). views/target: as TabletopConfig.
    jitter_deg / jitter_m / roll_deg: per-scene mount variation of every camera (azimuth, eye and
    target position, roll about the optical axis).
    min_objects/max_objects: objects per scene (inclusive); test_min_objects: the lower bound on the
    test and held-out seed ranges. area: (xmin, xmax, ymin, ymax) of the object centres at the drop (m).
    p_next / p_stack / p_tilt: chance that an object is dropped next to an earlier one, above one, in
    a random orientation (otherwise upright with a random yaw). p_pack / pack_steps / pack_accel: in
    this share of the scenes, after the drop, the objects are pulled towards their mean position for
    pack_steps physics steps (240 Hz) with pack_accel (horizontal, m/s^2), so that they slide together. settle_steps: physics steps
    before the rest check; attempts: draws of a scene before a calmer arrangement is drawn (as many
    times again; then the seed is given up).
    p_catalogue_look: chance that a simulator catalogue object keeps its own texture (else a random one).
    n_points: ground-truth surface points per object. noise: the sensor noise model.
    """

    width: int = 640
    height: int = 480
    views: tuple[tuple[float, float, float], ...] = VIEWS
    target: tuple[float, float, float] = (-0.015, 0.0, 0.03)
    jitter_deg: float = 10.0
    jitter_m: float = 0.05
    roll_deg: float = 4.0
    min_objects: int = 2
    max_objects: int = 12
    test_min_objects: int = 6
    area: tuple[float, float, float, float] = (-0.2, 0.16, -0.24, 0.24)
    p_next: float = 0.65
    p_stack: float = 0.25
    p_tilt: float = 0.2
    settle_steps: int = 300
    p_pack: float = 0.75
    pack_steps: int = 60
    pack_accel: float = 9.0
    attempts: int = 8
    p_catalogue_look: float = 0.4
    n_points: int = 2048
    noise: bool = True
    camera_model: str = "d435"

    @property
    def n_views(self) -> int:
        return len(self.views)


def catalogue(object_set: str) -> dict[str, object]:
    """name -> spec (catalogue.ObjectSpec or procedural.ProceduralSpec) of the clutter objects of a set:
    the simulator's objects of that set and the procedural objects of the same set (disjoint sets)."""
    sim = cat.object_set(object_set)
    proc = {"train": P.TRAIN, "heldout": P.HELDOUT}[object_set]
    return {**sim, **proc}


@dataclass
class _Entry:
    """A clutter object's geometry, ready to spawn (cached per worker process)."""

    name: str
    class_id: str
    symmetry: Symmetry
    mesh: object
    size: np.ndarray
    mass: float
    friction: float
    visual: Path
    collision: Callable[[], int]
    texture: np.ndarray | None
    colour: tuple[float, float, float]


class ClutterWorkcell(Workcell):
    """A Workcell that builds cluttered scenes and renders them under a chosen light.

    ``light_direction`` goes to pybullet's renderer; ``image_gain`` (3,) and ``image_offset`` (3,)
    (0-255 units) are applied to the rendered colour before the sensor noise model.
    """

    def __init__(self, cfg=None) -> None:
        super().__init__(cfg)
        self.light_direction = (0.4, 0.2, 1.0)
        self.image_gain = np.ones(3)
        self.image_offset = np.zeros(3)
        self._entries: dict[str, _Entry] = {}
        self._tex_count = 0

    # --- rendering ------------------------------------------------------------------------
    def render_raw(self, camera: CameraConfig | None = None, segmentation: bool = True):
        with self.lock:
            import pybullet

            cam = camera or self.cfg.camera
            cam.validate()
            T = self.camera_pose(cam)
            flags = 0 if segmentation else pybullet.ER_NO_SEGMENTATION_MASK
            out = self.client.getCameraImage(
                cam.width,
                cam.height,
                view_gl(T),
                cam.projection_gl(),
                renderer=self._renderer_flag,
                shadow=0,
                flags=flags,
                lightDirection=[float(x) for x in self.light_direction],
            )
            H, W = cam.height, cam.width
            rgb = np.asarray(out[2], dtype=np.uint8).reshape(H, W, 4)[:, :, :3].astype(np.float32)
            rgb = np.clip(rgb * self.image_gain.astype(np.float32) + self.image_offset.astype(np.float32), 0, 255)
            zbuf = np.asarray(out[3], dtype=np.float32).reshape(H, W)
            seg = np.asarray(out[4], dtype=np.int32).reshape(H, W) if segmentation else None
            return rgb.astype(np.uint8), cam.depth_from_buffer(zbuf), seg, T

    # --- scene ----------------------------------------------------------------------------
    def entry(self, spec) -> _Entry:
        """The spawnable geometry of a catalogue or procedural object (cached by name)."""
        if spec.name in self._entries:
            return self._entries[spec.name]
        d = Path(self._tmp.name)
        if isinstance(spec, P.ProceduralSpec):
            shape = P.build(spec)
            col_file = P.write_collision_obj(shape.hulls, d / f"{spec.name}_collision.obj")

            def collision(f=str(col_file)) -> int:
                return self.client.createCollisionShape(self.client.GEOM_MESH, fileName=f)

            e = _Entry(
                spec.name,
                spec.class_id,
                shape.symmetry,
                shape.mesh,
                shape.size,
                P.mass_of(spec, shape),
                spec.friction,
                shape.mesh.write_obj(d / f"{spec.name}.obj"),
                collision,
                None,
                (0.7, 0.7, 0.7),
            )
        else:
            mesh, parts = cat.build_shape(spec)
            lo, hi = mesh.extents()
            size = (hi - lo) if spec.kind == "mesh" else np.asarray(spec.size, float)
            tex = None if spec.kind == "mesh" else cat.texture_image(spec)

            def collision(parts=parts, mesh=mesh) -> int:
                return self._collision(parts, mesh)

            e = _Entry(
                spec.name,
                spec.class_id,
                Symmetry(spec.symmetry),
                mesh,
                np.asarray(size, float),
                spec.mass,
                spec.friction,
                mesh.write_obj(d / f"{spec.name}.obj"),
                collision,
                tex,
                tuple(spec.colour),
            )
        self._entries[spec.name] = e
        return e

    def new_scene(self, seed: int, table: np.ndarray, floor: np.ndarray) -> None:
        """An empty scene (table, floor, Panda at home) for ``seed`` with the table and floor textures
        ``table`` and ``floor``; objects come from ``add``."""
        with self.lock:
            if self.renderer_name == "egl" and self._resets_since_connect >= self.cfg.egl_reconnect_every:
                self._disconnect()  # the EGL plugin keeps the graphics of removed bodies and textures
                self._connect()
            self._resets_since_connect += 1
            self._build_static()
            self.client.setPhysicsEngineParameter(numSolverIterations=SOLVER_ITERATIONS)
            tx, ty = self.cfg.table_size
            # textured skins over the table and the floor (pybullet's renderer draws its own checker on
            # primitive boxes and planes and takes no texture there); the table skin's top lies 1 mm
            # above the table's (z = 0.001), so that the two never fight over the depth buffer
            self.table_skin = self._skin("table", (tx + 0.002, ty + 0.002, 0.052), (0.0, 0.0, -0.025), table)
            self.floor_skin = self._skin("floor", (20.0, 20.0, 0.002), (0.0, 0.0, -0.7495), floor)
            self.bodies = {}
            self.scene_seed = int(seed)
            self.steps = 0
            self._render_count = 0
            self._render_cache = None

    def _skin(self, name: str, size, position, image: np.ndarray) -> int:
        """A static textured box (the texture through the OBJ's material: pybullet's renderer leaves a
        texture set later off large boxes); texture coordinates in metres / SKIN_TILE, so it repeats."""
        from PIL import Image

        self._tex_count += 1
        d = Path(self._tmp.name)
        tex = d / f"skin_{name}_{self._tex_count}.png"
        Image.fromarray(image).save(tex)
        m = M.box(size)
        n, v = m.normals, m.vertices
        top = (np.abs(n[:, 2]) > 0.5)[:, None]
        side_x = (np.abs(n[:, 0]) > 0.5)[:, None]
        m.uvs = np.where(top, v[:, [0, 1]], np.where(side_x, v[:, [1, 2]], v[:, [0, 2]])) / SKIN_TILE
        path = m.write_obj(d / f"skin_{name}_{self._tex_count}.obj", texture=tex)
        vis = self.client.createVisualShape(
            self.client.GEOM_MESH, fileName=str(path), rgbaColor=[1, 1, 1, 1], specularColor=[0.1, 0.1, 0.1]
        )
        col = self.client.createCollisionShape(self.client.GEOM_BOX, halfExtents=[float(x) / 2 for x in size])
        uid = self.client.createMultiBody(0, col, vis, list(map(float, position)))
        for f in (tex, path, path.with_suffix(".mtl")):
            f.unlink(missing_ok=True)
        return uid

    def texture(self, uid: int, image: np.ndarray) -> None:
        """Put ``image`` (S, S, 3) uint8 on body ``uid`` (white base colour)."""
        from PIL import Image

        self._tex_count += 1
        path = Path(self._tmp.name) / f"texture_{self._tex_count}.png"
        Image.fromarray(image).save(path)
        tid = self.client.loadTexture(str(path))
        path.unlink(missing_ok=True)
        self.client.changeVisualShape(uid, -1, textureUniqueId=tid, rgbaColor=[1, 1, 1, 1])

    def add(self, e: _Entry, mask_id: int, position, quaternion, image: np.ndarray | None, specular: float) -> int:
        c = self.client
        vis = c.createVisualShape(
            c.GEOM_MESH,
            fileName=str(e.visual),
            rgbaColor=[1, 1, 1, 1],
            specularColor=[specular] * 3,
            meshScale=[1, 1, 1],
        )
        uid = c.createMultiBody(e.mass, e.collision(), vis, list(map(float, position)), list(map(float, quaternion)))
        c.changeDynamics(
            uid,
            -1,
            lateralFriction=e.friction,
            rollingFriction=0.0005,
            spinningFriction=0.002,
            restitution=0.0,
            linearDamping=0.1,
            angularDamping=0.3,
        )
        if image is not None:
            self.texture(uid, image)
        else:
            c.changeVisualShape(uid, -1, rgbaColor=list(e.colour) + [1])
        spec = _EntrySpec(e.name, e.class_id, e.symmetry)
        self.bodies[e.name] = _Body(uid, spec, mask_id, e.mesh, np.asarray(e.size, float).copy())
        return uid


@dataclass(frozen=True)
class _EntrySpec:
    """What a Workcell body needs of its spec (name, class id, symmetry)."""

    name: str
    class_id: str
    symmetry: Symmetry


# --- scene construction ----------------------------------------------------------------------------


def _random_quaternion(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


def _yaw_quaternion(yaw: float) -> np.ndarray:
    return np.array([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)])


def _rotation(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _n_objects(cfg: ClutterConfig, seed: int, rng: np.random.Generator) -> int:
    lo = cfg.test_min_objects if seed >= SEED_BASES["test"] else cfg.min_objects
    lo, hi = max(1, lo), cfg.max_objects
    if lo > hi:
        raise DatasetError(f"clutter: object counts must satisfy min <= max, got {lo}, {hi}")
    return int(rng.integers(lo, hi + 1))


def _xy_overlap(a: tuple, b: tuple) -> bool:
    return bool(np.all(a[0] < b[1]) and np.all(b[0] < a[1]))


def _drop_objects(wc: ClutterWorkcell, entries: list[_Entry], cfg: ClutterConfig, rng: np.random.Generator) -> None:
    """Spawn the objects above the table, textured: next to an earlier one (moved out along a random
    direction until its box is clear of the others), above one (it falls onto it), or at a free place.
    Boxes never overlap at the spawn, so the drop starts without interpenetration."""
    xmin, xmax, ymin, ymax = cfg.area
    lo_a, hi_a = np.array([xmin, ymin]), np.array([xmax, ymax])
    placed: list[tuple[np.ndarray, np.ndarray, float]] = []  # xy lower corner, xy upper corner, top z

    def base_at(xy: np.ndarray, half: np.ndarray) -> float:
        box = (xy - half[:2], xy + half[:2])
        return max([top for lo, hi, top in placed if _xy_overlap(box, (lo, hi))], default=0.0)

    for k, e in enumerate(entries):
        tilt = rng.uniform() < cfg.p_tilt
        q = _random_quaternion(rng) if tilt else _yaw_quaternion(rng.uniform(-np.pi, np.pi))
        v = e.mesh.vertices @ _rotation(q).T
        half = (v.max(0) - v.min(0)) / 2.0
        centre_off = (v.max(0) + v.min(0)) / 2.0
        u = rng.uniform() if placed else 1.0
        xy = None
        if u < cfg.p_stack:  # above an earlier object whose top is low enough
            low = [p for p in placed if p[2] < MAX_STACK_Z]
            if low:
                lo, hi, _ = low[int(rng.integers(len(low)))]
                c = (lo + hi) / 2.0
                xy = np.clip(c + rng.uniform(-0.3, 0.3, 2) * (hi - lo), lo_a, hi_a)
        elif u < cfg.p_stack + cfg.p_next:  # next to an earlier object, on the table
            lo, hi, _ = placed[int(rng.integers(len(placed)))]
            c = (lo + hi) / 2.0
            for _ in range(6):
                a = rng.uniform(-np.pi, np.pi)
                d = np.array([np.cos(a), np.sin(a)])
                for step in np.arange(0.0, 0.4, 0.004):
                    cand = c + step * d
                    if base_at(cand, half) == 0.0:
                        break
                if np.all(cand >= lo_a) and np.all(cand <= hi_a) and base_at(cand, half) == 0.0:
                    xy = cand
                    break
        if xy is None:  # a free place (or, failing that, the lowest of a few)
            best = None
            for _ in range(30):
                cand = rng.uniform(lo_a, hi_a)
                b = base_at(cand, half)
                if best is None or b < best[0]:
                    best = (b, cand)
                if b == 0.0:
                    break
            xy = best[1]
        z = base_at(xy, half) + half[2] + 0.003
        pos = np.array([xy[0], xy[1], z]) - centre_off
        if e.texture is None or rng.uniform() >= cfg.p_catalogue_look:
            image = TX.object_texture(rng)
        else:
            image = e.texture
        wc.add(e, k + 1, pos, q, image, float(rng.uniform(0.05, 0.6)))
        placed.append((xy - half[:2], xy + half[:2], z + half[2]))


def _pack(wc: ClutterWorkcell, cfg: ClutterConfig, accel: float) -> None:
    """Draw the objects together: for ``pack_steps`` physics steps every object is pulled towards the
    objects' mean position with ``accel`` (horizontal, m/s^2; more than friction can hold), so that
    they slide into one another and touch."""
    c = wc.client
    bodies = list(wc.bodies.values())
    if len(bodies) < 2 or cfg.pack_steps <= 0 or accel <= 0:
        return
    mass = {b.uid: c.getDynamicsInfo(b.uid, -1)[0] for b in bodies}

    def pull() -> None:
        pos = {b.uid: np.asarray(c.getBasePositionAndOrientation(b.uid)[0]) for b in bodies}
        centre = np.mean(list(pos.values()), axis=0)
        for uid, p in pos.items():
            d = centre[:2] - p[:2]
            n = float(np.linalg.norm(d))
            if n > 0.01:
                f = mass[uid] * accel * d / n
                c.applyExternalForce(uid, -1, [float(f[0]), float(f[1]), 0.0], p.tolist(), c.WORLD_FRAME)

    wc.step(cfg.pack_steps, callback=pull)


def _settled(wc: ClutterWorkcell, cfg: ClutterConfig, pack_accel: float) -> bool:
    """Drop, pack (``_pack``), and step until every object rests (speed < 1 cm/s, spin < 0.1 rad/s)."""
    c = wc.client
    wc.step(cfg.settle_steps // 3)  # the drop
    _pack(wc, cfg, pack_accel)
    wc.step(cfg.settle_steps)
    for _ in range(8):
        fast = False
        for b in wc.bodies.values():
            lin, ang = c.getBaseVelocity(b.uid)
            if np.linalg.norm(lin) > 0.01 or np.linalg.norm(ang) > 0.1:
                fast = True
                break
        if not fast:
            return True
        wc.step(cfg.settle_steps // 4)
    return False


def _inside(wc: ClutterWorkcell, cfg: ClutterConfig) -> bool:
    """Every object on the table top and near the drop area (none fell off or rolled away)."""
    xmin, xmax, ymin, ymax = cfg.area
    m = 0.12
    for o in wc.objects():
        x, y, z = o.pose.position
        if not (xmin - m <= x <= xmax + m and ymin - m <= y <= ymax + m) or z < 0.0 or not np.isfinite(z):
            return False
    return True


# the Panda's moving links (the base and link 1 stand on the table)
_MOVING_LINKS = tuple(range(1, 12))


def _touching_pairs(wc: ClutterWorkcell) -> set[tuple[int, int]]:
    c, uid = wc.client, wc.robot.uid
    return {(a, b) for a in range(-1, 12) for b in range(a + 2, 12) if c.getClosestPoints(uid, uid, 0.0, a, b)}


def _pose_arm(wc: ClutterWorkcell, rng: np.random.Generator, tries: int = 30) -> None:
    """A random arm configuration clear of the table, the objects and itself (else the home pose): the
    grasp frame at a random point above the table and the workspace, pointing down within 60 degrees,
    reached by IK from a random rest posture, so that the arm is in the cameras' views."""
    c, robot = wc.client, wc.robot
    others = [wc.table_uid, wc.table_skin] + [b.uid for b in wc.bodies.values()]
    robot.reset(HOME)
    c.performCollisionDetection()
    structural = _touching_pairs(wc)  # link pairs that touch in the home pose too (neighbours in the chain)
    for _ in range(tries):
        target = rng.uniform([-0.35, -0.3, 0.08], [0.15, 0.3, 0.38])
        tilt = rng.uniform(0, np.deg2rad(60))
        a = rng.uniform(-np.pi, np.pi)
        axis = np.array([np.cos(a), np.sin(a), 0.0])
        down = np.array([1.0, 0.0, 0.0, 0.0])  # grasp z pointing down
        half = tilt / 2
        tq = np.array([*(axis * np.sin(half)), np.cos(half)])
        quat = _qmul(tq, _qmul(_yaw_quaternion(rng.uniform(-np.pi, np.pi)), down))
        rest = np.clip(HOME + rng.uniform(-0.5, 0.5, 7), LOWER, UPPER)
        robot.reset(rest)
        q = robot.ik(target, quat, rest=rest)
        robot.reset(q, width=float(rng.uniform(0.0, 0.08)))
        c.performCollisionDetection()
        if any(c.getClosestPoints(robot.uid, o, 0.01, linkIndexA=k) for o in others for k in _MOVING_LINKS):
            continue
        if _touching_pairs(wc) - structural:
            continue
        return
    robot.reset(HOME)


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Quaternion product a * b (xyzw)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ]
    )


CONTACT_DISTANCE = 0.002  # collision shapes closer than this (m) count as touching


def _contacts(wc: ClutterWorkcell) -> tuple[np.ndarray, np.ndarray]:
    """(object pairs touching, objects touching the table top) after settling."""
    c = wc.client
    bodies = sorted(wc.bodies.values(), key=lambda b: b.mask_id)
    n = len(bodies)
    touch = np.zeros((n, n), bool)
    for i in range(n):
        for j in range(i + 1, n):
            near = c.getClosestPoints(bodies[i].uid, bodies[j].uid, CONTACT_DISTANCE)
            touch[i, j] = touch[j, i] = bool(near)
    table = np.array([bool(c.getClosestPoints(b.uid, wc.table_skin, CONTACT_DISTANCE)) for b in bodies], bool)
    return touch, table


def _light(wc: ClutterWorkcell, rng: np.random.Generator) -> None:
    el, az = np.deg2rad(rng.uniform(30, 85)), rng.uniform(-np.pi, np.pi)
    wc.light_direction = (np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el))
    tint = rng.uniform(-1, 1, 3) * np.array([0.12, 0.05, 0.12])  # warm / cool white
    wc.image_gain = rng.uniform(0.75, 1.15) * (1.0 + tint)
    wc.image_offset = rng.uniform(0.0, 18.0) * (1.0 + tint)


def _views(cfg: ClutterConfig, rng: np.random.Generator) -> list[CameraConfig]:
    """The tabletop's jittered camera ring (``kinds.ring_views``), each camera rolled about its axis."""
    from sim_bridge.datasets.kinds import ring_views

    preset = CameraConfig.d435 if cfg.camera_model == "d435" else CameraConfig.d415
    base = preset(cfg.width, cfg.height)
    out = []
    for eye, target in ring_views(cfg, rng):
        cam = base.look_at(tuple(float(x) for x in eye), tuple(float(x) for x in target))
        roll = np.deg2rad(rng.uniform(-cfg.roll_deg, cfg.roll_deg))
        Rz = np.eye(4)
        Rz[:2, :2] = [[np.cos(roll), -np.sin(roll)], [np.sin(roll), np.cos(roll)]]
        out.append(replace(cam, T_world_camera=cam.T_world_camera @ Rz))
    return out


def build_scene(wc: ClutterWorkcell, seed: int, cfg: ClutterConfig, object_set: str) -> int:
    """Build and settle the scene of ``seed``; returns the attempt that gave a valid scene. After
    ``cfg.attempts`` failed draws, as many draws of a calmer arrangement follow (nothing stacked,
    tilted or pulled together), so that a seed practically never fails."""
    pool = catalogue(object_set)
    keys = sorted(pool)
    calm = replace(cfg, p_stack=0.0, p_tilt=0.0, p_pack=0.0)
    for attempt in range(2 * cfg.attempts):
        rng = np.random.default_rng([seed & 0x7FFFFFFFFFFFFFFF, 28, attempt])
        cfg_a = cfg if attempt < cfg.attempts else calm
        n = min(_n_objects(cfg, seed, rng), len(keys))
        names = [keys[i] for i in rng.choice(len(keys), size=n, replace=False)]
        wc.new_scene(seed, TX.surface_texture(rng), TX.surface_texture(rng))
        _drop_objects(wc, [wc.entry(pool[k]) for k in names], cfg_a, rng)
        accel = cfg.pack_accel if rng.uniform() < cfg_a.p_pack else 0.0
        if not _settled(wc, cfg, accel) or not _inside(wc, cfg):
            continue
        _pose_arm(wc, rng)
        _light(wc, rng)
        return attempt
    raise DatasetError(f"clutter scene {seed}: no valid arrangement in {2 * cfg.attempts} attempts")


def make_clutter(wc: ClutterWorkcell, seed: int, cfg: ClutterConfig, object_set: str) -> dict:
    """The arrays of one clutter scene (tabletop keys, plus contacts and on_table)."""
    from sim_bridge.datasets.kinds import _object_arrays, _pose7, _stack_shots

    if not isinstance(wc, ClutterWorkcell):
        raise SimError("clutter scenes need a ClutterWorkcell")
    attempt = build_scene(wc, seed, cfg, object_set)
    rng = np.random.default_rng([seed & 0x7FFFFFFFFFFFFFFF, 29, attempt])
    out = _stack_shots([wc.render(camera=cam, noise=cfg.noise) for cam in _views(cfg, rng)])
    objects = wc.objects()
    out.update(_object_arrays(objects))
    out["poses"] = np.array([_pose7(o.pose) for o in objects]).reshape(-1, 7)
    out["gt_points"] = np.stack(
        [
            np.asarray(wc.surface_points(o.name, n=cfg.n_points, seed=zlib.crc32(o.name.encode())), np.float32)
            for o in objects
        ]
    )
    out["contacts"], out["on_table"] = _contacts(wc)
    # the robot's proprioception (its /joint_states and static TF on the live topic), which perception may read
    out["joint_positions"] = wc.robot.joint_positions().astype(np.float64)
    T_world_base = np.eye(4)
    T_world_base[:3, 3] = wc.robot.base_position
    out["T_world_base"] = T_world_base
    out["seed"] = np.int64(seed)
    return out
