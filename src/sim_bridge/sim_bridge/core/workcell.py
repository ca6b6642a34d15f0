"""The simulated workcell: one pybullet client (DIRECT), a table, a Franka Panda, objects
from the catalogue, and a RealSense-like camera. No rclpy here.

```python
with Workcell(SimConfig(seed=0)) as wc:
    objects = wc.reset(seed=7, n_objects=3)
    shot = wc.render()
```
"""

from __future__ import annotations

import os
import pkgutil
import tempfile
import threading
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pybullet
import pybullet_data
from pybullet_utils import bullet_client

from sim_bridge.core import catalogue as cat
from sim_bridge.core.camera import CameraConfig, view_gl
from sim_bridge.core.egl_shadows import set_shadow_map
from sim_bridge.core.noise import NoiseConfig, apply_color_noise, apply_depth_noise, clean_depth
from sim_bridge.core.panda_meshes import decimated_urdf
from sim_bridge.core.robot import EE_LINK, HAND_LINK, NAMES, Panda, PandaConfig, low_poly_urdf
from workcell.errors import ConfigError, SimError
from workcell.records import ObjectState, Pose, RGBDFrame

RENDERERS = ("auto", "egl", "tiny")
ROBOT_MESHES = ("visual", "decimated", "collision")

# pybullet's EGL plugin shares one EGL display per process: unloading it (disconnecting a
# client) breaks every other EGL client. So at most one Workcell per process uses EGL;
# "auto" falls back to the tiny renderer while another one is alive.
_EGL_LOCK = threading.Lock()
_EGL_LIVE = [0]


@dataclass
class SimConfig:
    """Configuration of the simulated workcell.

    seed: base seed of the noise generators (combined with each reset's seed).
    camera/noise: the default camera and sensor noise model.
    renderer: "egl" (pybullet's EGL plugin, hardware OpenGL path; on a machine without a
    GPU Mesa's llvmpipe runs it), "tiny" (pybullet's CPU TinyRenderer) or "auto" (EGL if it
    loads and no other Workcell of this process uses it, else tiny: the plugin shares one
    EGL display per process).
    time_step: physics step (s); 1/240 as pybullet and the thesis data use.
    settle_steps: physics steps after placing objects (they come to rest).
    workspace: (xmin, xmax, ymin, ymax) of object centres on the table, metres in world.
    robot_base: panda_link0 position in world. table_size: (x, y) of the table top.
    n_objects_range: random object count when none is given (inclusive).
    min_gap: clearance between object footprints when placing (m).
    reuse_static_renders: skip the render when nothing moved since the last one at the same
    camera (noise is still drawn fresh); "moved" = a body position/quaternion component or a
    joint changed by more than static_tolerance (1e-4: 0.1 mm, a fifteenth of a 640x480
    pixel at 1 m) since that render (resting objects creep by ~1e-6 per step).
    robot_meshes: "visual" (the URDF's detailed meshes, 115k triangles: the default, what the
    datasets were rendered with), "decimated" (the visual meshes simplified to 20 % of their
    triangles with the same colours, sim_bridge.core.panda_meshes: close to "visual", see
    docs/sim_bridge.md; the sim_bridge node's default) or "collision" (draw the Panda with
    its collision meshes: coarser look, 6-13 ms less per moving 640x480 frame).
    egl_reconnect_every: with the EGL renderer, start a fresh pybullet client every n
    resets (the plugin does not free the graphics of removed bodies).
    egl_shadow_map: keep the EGL plugin's shadow map (True, the default here: the datasets the
    shipped models were trained and evaluated on were rendered with it; the sim_bridge node
    defaults to False for its camera rate. False: switched off, see
    sim_bridge.core.egl_shadows: about half the CPU of a 640x480 llvmpipe frame, no cast
    shadows and no false dark band on the far table; geometry, depth and masks the same
    but for a few silhouette pixels). ``egl_shadows`` on the Workcell says what happened.
    render_threads: llvmpipe rasteriser threads (sets LP_NUM_THREADS before the EGL plugin
    first loads in this process; later workcells share that display and its setting).
    None = leave the environment alone (Mesa's default: one thread per CPU); 0 = rasterise
    in the thread that renders: the least CPU per frame, the better choice when the cores
    are shared; 1-2 lower the wall time of a frame on free cores.
    """

    seed: int = 0
    camera: CameraConfig = field(default_factory=CameraConfig.d435)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    renderer: str = "auto"
    time_step: float = 1.0 / 240.0
    settle_steps: int = 240
    workspace: tuple[float, float, float, float] = (-0.18, 0.15, -0.25, 0.25)
    robot_base: tuple[float, float, float] = (-0.55, 0.0, 0.0)
    table_size: tuple[float, float] = (1.3, 1.2)
    n_objects_range: tuple[int, int] = (2, 4)
    max_objects: int = 6
    min_gap: float = 0.015
    reuse_static_renders: bool = True
    egl_reconnect_every: int = 20
    static_tolerance: float = 1e-4
    robot_meshes: str = "visual"
    egl_shadow_map: bool = True
    render_threads: int | None = None
    panda: PandaConfig = field(default_factory=PandaConfig)

    def validate(self) -> None:
        if self.renderer not in RENDERERS:
            raise ConfigError(f"renderer must be one of {RENDERERS}, got {self.renderer!r}")
        if self.robot_meshes not in ROBOT_MESHES:
            raise ConfigError(f"robot_meshes must be one of {ROBOT_MESHES}, got {self.robot_meshes!r}")
        if self.render_threads is not None and not 0 <= self.render_threads <= 16:
            raise ConfigError(f"render_threads must be None or in [0, 16], got {self.render_threads}")
        if not 0 < self.time_step <= 0.05:
            raise ConfigError("time_step must be in (0, 0.05] s")
        lo, hi = self.n_objects_range
        if not 1 <= lo <= hi <= self.max_objects:
            raise ConfigError(f"n_objects_range must satisfy 1 <= lo <= hi <= {self.max_objects}")
        self.camera.validate()
        self.noise.validate()


@dataclass
class SimFrame:
    """One rendered frame with its ground truth.

    frame: RGBDFrame (rgb uint8, depth float32 metres after the noise model, T_world_camera).
    depth_clean: (H, W) float32 depth without noise (sensor range applied).
    instance_mask: (H, W) uint16, 0 = background/table/robot, k = ObjectState.mask_id.
    robot_mask: (H, W) bool, pixels of the Panda. objects: ground truth at render time.
    joint_positions: Panda joints (7 arm + 2 fingers) at render time. sim_time: seconds.
    has_masks: False when rendered with segmentation=False (masks are then empty).
    """

    frame: RGBDFrame
    depth_clean: np.ndarray
    instance_mask: np.ndarray
    robot_mask: np.ndarray
    objects: list[ObjectState]
    joint_positions: np.ndarray
    sim_time: float
    has_masks: bool = True


@dataclass
class Capture:
    """What ``Workcell.capture`` took from pybullet; ``finish_render`` turns it into a SimFrame."""

    camera: CameraConfig
    rgb: np.ndarray
    depth: np.ndarray
    seg: np.ndarray | None
    T_world_camera: np.ndarray
    noise_seed: list[int] | None
    noise: NoiseConfig
    mask_ids: dict[int, int]
    robot_uid: int
    objects: list[ObjectState]
    joint_positions: np.ndarray
    sim_time: float


def finish_render(cap: Capture) -> SimFrame:
    """Noise model and masks for a capture (numpy only: thread-safe, deterministic)."""
    cam = cap.camera
    model = cam.model_record()
    clean = clean_depth(cap.depth, cam.depth_min, cam.depth_max)
    if cap.noise_seed is not None:
        rng = np.random.default_rng(cap.noise_seed)
        depth_out = apply_depth_noise(cap.depth, model.K, cap.noise, rng, cam.depth_min, cam.depth_max)
        rgb_out = apply_color_noise(cap.rgb, cap.noise, rng)
    else:
        depth_out, rgb_out = clean, cap.rgb
    seg = cap.seg
    if seg is not None:
        lut = np.zeros(max(list(cap.mask_ids) + [cap.robot_uid]) + 2, np.uint16)
        for uid, mid in cap.mask_ids.items():
            lut[uid + 1] = mid
        mask = lut[np.clip(seg + 1, 0, len(lut) - 1)]
        robot_mask = seg == cap.robot_uid
    else:
        mask = np.zeros(cap.depth.shape, np.uint16)
        robot_mask = np.zeros(cap.depth.shape, bool)
    frame = RGBDFrame(rgb_out, depth_out, model, cap.T_world_camera, int(round(cap.sim_time * 1e9)))
    return SimFrame(frame, clean, mask, robot_mask, cap.objects, cap.joint_positions, cap.sim_time, seg is not None)


@dataclass
class _Body:
    uid: int
    spec: cat.ObjectSpec
    mask_id: int
    mesh: object  # mesh.Mesh in the object frame
    size: np.ndarray


class Workcell:
    """The simulated workcell. Owns one ``BulletClient`` (DIRECT). Thread-safe through
    ``self.lock`` (an RLock every public method takes)."""

    def __init__(self, cfg: SimConfig | None = None) -> None:
        self.cfg = cfg or SimConfig()
        self.cfg.validate()
        self.lock = threading.RLock()
        self._tmp = tempfile.TemporaryDirectory(prefix="workcell_sim_")
        self._shapes: dict[str, tuple] = {}
        self._connect()
        self.bodies: dict[str, _Body] = {}
        self.robot: Panda | None = None
        self.scene_seed = 0
        self.steps = 0
        self._render_count = 0
        self._render_cache: tuple | None = None
        self._closed = False

    # --- lifetime -----------------------------------------------------------------------
    def _connect(self) -> None:
        self.client = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
        self.client.setAdditionalSearchPath(pybullet_data.getDataPath())
        self.renderer_name = "tiny"
        self.egl_shadows = "n/a (tiny renderer)"
        self._renderer_flag = pybullet.ER_TINY_RENDERER
        self._resets_since_connect = 0
        if self.cfg.renderer in ("auto", "egl"):
            self._load_egl()

    def _load_egl(self) -> None:
        with _EGL_LOCK:
            if _EGL_LIVE[0] > 0:
                if self.cfg.renderer == "egl":
                    self.client.disconnect()
                    raise SimError("another Workcell in this process already uses the EGL renderer (pybullet's EGL "
                                   "plugin allows one); close it or use renderer='tiny'")
                return
            egl = pkgutil.get_loader("eglRenderer")
            plugin = -1
            if self.cfg.render_threads is not None:  # read by Mesa when the plugin makes its EGL display
                os.environ["LP_NUM_THREADS"] = str(int(self.cfg.render_threads))
            if egl is not None:
                plugin = self.client.loadPlugin(egl.get_filename(), "_eglRendererPlugin")
            if plugin < 0:
                if self.cfg.renderer == "egl":
                    self.client.disconnect()
                    raise SimError("the EGL renderer plugin did not load (no EGL/OpenGL on this machine); "
                                   "use renderer='tiny'")
                return
            _EGL_LIVE[0] += 1
            # set both ways: the loaded plugin keeps the flag an earlier Workcell wrote
            want = bool(self.cfg.egl_shadow_map)
            done, why = set_shadow_map(egl.get_filename(), want)
            self.egl_shadows = ("on" if want else "off") if done else f"unknown, left as loaded ({why})"
        self.renderer_name = "egl"
        self._renderer_flag = pybullet.ER_BULLET_HARDWARE_OPENGL

    def _disconnect(self) -> None:
        try:
            self.client.disconnect()
        except pybullet.error:
            pass
        if self.renderer_name == "egl":
            with _EGL_LOCK:
                _EGL_LIVE[0] -= 1
            self.renderer_name = "closed"

    def close(self) -> None:
        with self.lock:
            if self._closed:
                return
            self._closed = True
            self._disconnect()
            self._tmp.cleanup()

    def __enter__(self) -> Workcell:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass

    # --- scene --------------------------------------------------------------------------
    @property
    def sim_time(self) -> float:
        return self.steps * self.cfg.time_step

    def _build_static(self) -> None:
        c = self.client
        c.resetSimulation()
        c.setGravity(0, 0, -9.81)
        c.setTimeStep(self.cfg.time_step)
        c.setPhysicsEngineParameter(numSolverIterations=100, deterministicOverlappingPairs=1)
        tx, ty = self.cfg.table_size
        th = 0.05
        col = c.createCollisionShape(c.GEOM_BOX, halfExtents=[tx / 2, ty / 2, th / 2])
        vis = c.createVisualShape(c.GEOM_BOX, halfExtents=[tx / 2, ty / 2, th / 2], rgbaColor=[0.72, 0.60, 0.45, 1])
        self.table_uid = c.createMultiBody(0, col, vis, [0.0, 0.0, -th / 2])
        c.changeDynamics(self.table_uid, -1, lateralFriction=0.6)
        self.floor_uid = c.loadURDF("plane.urdf", [0, 0, -0.75])
        urdf = "franka_panda/panda.urdf"
        if self.cfg.robot_meshes == "collision":
            urdf = low_poly_urdf(self._tmp.name)
        elif self.cfg.robot_meshes == "decimated":
            urdf = decimated_urdf(self._tmp.name)
        self.robot = Panda(c, np.array(self.cfg.robot_base), self.cfg.panda, urdf=urdf)

    def _shape(self, spec: cat.ObjectSpec) -> tuple:
        """(mesh, collision parts, size, texture path, OBJ path) of an object, cached per name."""
        if spec.name not in self._shapes:
            mesh, parts = cat.build_shape(spec)
            lo, hi = mesh.extents()
            size = (hi - lo) if spec.kind == "mesh" else np.asarray(spec.size, float)
            tex = None
            if spec.kind != "mesh":
                from PIL import Image

                tex = Path(self._tmp.name) / f"{spec.name}.png"
                Image.fromarray(cat.texture_image(spec)).save(tex)
            obj = mesh.write_obj(Path(self._tmp.name) / f"{spec.name}.obj", texture=tex)
            self._shapes[spec.name] = (mesh, parts, np.asarray(size, float), tex, obj)
        return self._shapes[spec.name]

    def _spawn(self, spec: cat.ObjectSpec, mask_id: int, position, yaw: float) -> _Body:
        c = self.client
        mesh, parts, size, tex, obj = self._shape(spec)
        vis = c.createVisualShape(c.GEOM_MESH, rgbaColor=[1, 1, 1, 1] if tex else list(spec.colour) + [1],
                                  specularColor=[0.2, 0.2, 0.2], fileName=str(obj), meshScale=[1, 1, 1])
        col = self._collision(parts, mesh)
        q = [0.0, 0.0, float(np.sin(yaw / 2)), float(np.cos(yaw / 2))]
        uid = c.createMultiBody(spec.mass, col, vis, list(map(float, position)), q)
        c.changeDynamics(uid, -1, lateralFriction=spec.friction, rollingFriction=0.0005, spinningFriction=0.002,
                         restitution=0.0, linearDamping=0.04, angularDamping=0.04)
        return _Body(uid, spec, mask_id, mesh, size)

    def _collision(self, parts: list[cat.CollisionPart], mesh) -> int:
        c = self.client
        if len(parts) == 1:
            p = parts[0]
            pos = list(p.position)
            if p.kind == "box":
                return c.createCollisionShape(c.GEOM_BOX, halfExtents=[d / 2 for d in p.dims], collisionFramePosition=pos)
            if p.kind == "cylinder":
                return c.createCollisionShape(c.GEOM_CYLINDER, radius=p.dims[0], height=p.dims[1], collisionFramePosition=pos)
            if p.kind == "sphere":
                return c.createCollisionShape(c.GEOM_SPHERE, radius=p.dims[0], collisionFramePosition=pos)
            if p.kind == "hull":
                verts = mesh.vertices
                if len(verts) > 2000:
                    verts = verts[np.random.default_rng(0).choice(len(verts), 2000, replace=False)]
                return c.createCollisionShape(c.GEOM_MESH, vertices=verts.tolist())
        types, radii, halves, lengths, poss, orns = [], [], [], [], [], []
        for p in parts:
            kind = {"box": c.GEOM_BOX, "cylinder": c.GEOM_CYLINDER, "sphere": c.GEOM_SPHERE}.get(p.kind)
            if kind is None:
                raise SimError(f"compound collision part of kind {p.kind!r} is not supported")
            types.append(kind)
            radii.append(p.dims[0] if p.kind != "box" else 0.0)
            halves.append([d / 2 for d in p.dims] if p.kind == "box" else [0.0, 0.0, 0.0])
            lengths.append(p.dims[1] if p.kind == "cylinder" else 0.0)
            poss.append(list(p.position))
            orns.append(list(c.getQuaternionFromEuler([0.0, p.pitch, p.yaw])))
        return c.createCollisionShapeArray(types, radii=radii, halfExtents=halves, lengths=lengths,
                                           collisionFramePositions=poss, collisionFrameOrientations=orns)

    def reset(self, seed: int = 0, n_objects: int | None = None, names: list[str] | None = None,
              object_set: str = "train") -> list[ObjectState]:
        """Build a new scene from ``seed``: table, Panda at home, objects in free upright
        poses, settled by physics. ``names`` chooses the objects (any set); otherwise
        ``n_objects`` (default: random in n_objects_range) are drawn from ``object_set``.
        The whole simulation is rebuilt, so a scene depends only on its seed and arguments."""
        with self.lock:
            seed = int(seed)
            rng = np.random.default_rng(seed & 0x7FFFFFFFFFFFFFFF)
            if names:
                names = list(names)
                if len(set(names)) != len(names):
                    raise SimError(f"object names repeat: {names}")
                specs = [cat.lookup(n) for n in names]
            else:
                pool = cat.object_set(object_set or "train")
                if n_objects is None or n_objects == 0:
                    lo, hi = self.cfg.n_objects_range
                    n_objects = int(rng.integers(lo, hi + 1))
                if not 1 <= n_objects <= min(self.cfg.max_objects, len(pool)):
                    raise SimError(f"n_objects must be in [1, {min(self.cfg.max_objects, len(pool))}], got {n_objects}")
                keys = sorted(pool)
                specs = [pool[keys[i]] for i in rng.choice(len(keys), size=n_objects, replace=False)]
            if len(specs) > self.cfg.max_objects:
                raise SimError(f"at most {self.cfg.max_objects} objects, got {len(specs)}")
            if self.renderer_name == "egl" and self._resets_since_connect >= self.cfg.egl_reconnect_every:
                # the EGL plugin keeps the graphics of removed bodies (~7 MB per scene):
                # a fresh client frees them; the scene is rebuilt from scratch either way
                self._disconnect()
                self._connect()
            self._resets_since_connect += 1
            self._build_static()
            self.bodies = {}
            self.scene_seed = seed
            self.steps = 0
            self._render_count = 0
            self._render_cache = None
            placed: list[tuple[float, float, float]] = []
            xmin, xmax, ymin, ymax = self.cfg.workspace
            for k, spec in enumerate(specs):
                size = self._shape(spec)[2]
                r = 0.5 * float(np.hypot(size[0], size[1]))
                for _ in range(500):
                    x, y = rng.uniform(xmin, xmax), rng.uniform(ymin, ymax)
                    if all(np.hypot(x - px, y - py) > r + pr + self.cfg.min_gap for px, py, pr in placed):
                        break
                else:
                    raise SimError(f"no free place for {spec.name} on the table with seed {seed}")
                placed.append((x, y, r))
                yaw = float(rng.uniform(-np.pi, np.pi))
                self.bodies[spec.name] = self._spawn(spec, k + 1, (x, y, size[2] / 2 + 0.002), yaw)
            self.step(self.cfg.settle_steps)
            return self.objects()

    # --- state --------------------------------------------------------------------------
    def step(self, n: int = 1, callback: Callable[[], None] | None = None) -> None:
        """Advance physics ``n`` steps of ``time_step`` (robot motors keep their targets).
        ``callback`` (if given) runs after every step, under the lock."""
        with self.lock:
            if self.robot is None:
                raise SimError("call reset() before step()")
            for _ in range(int(n)):
                self.client.stepSimulation()
                self.steps += 1
                if callback is not None:
                    callback()

    def _state(self, b: _Body) -> ObjectState:
        pos, orn = self.client.getBasePositionAndOrientation(b.uid)
        return ObjectState(b.spec.name, b.spec.class_id, Pose(np.array(pos), np.array(orn)), b.size.copy(), b.mask_id,
                           b.spec.symmetry)

    def objects(self) -> list[ObjectState]:
        """Ground truth of every object (pose of its box centre in world), by mask_id."""
        with self.lock:
            return [self._state(b) for b in sorted(self.bodies.values(), key=lambda b: b.mask_id)]

    def object(self, name: str) -> ObjectState:
        with self.lock:
            return self._state(self._body(name))

    def _body(self, name: str) -> _Body:
        if name not in self.bodies:
            raise SimError(f"no object {name!r} in the scene; present: {', '.join(self.bodies) or 'none'}")
        return self.bodies[name]

    def surface_points(self, name: str, n: int = 2048, seed: int | None = None) -> np.ndarray:
        """(n, 3) float32 world points on the whole surface of object ``name`` (also the
        sides no camera sees), uniform by area, at the object's current pose."""
        with self.lock:
            b = self._body(name)
            rng = np.random.default_rng(zlib.crc32(name.encode()) if seed is None else seed)
            pts = b.mesh.sample(int(n), rng)
            T = self._state(b).pose.matrix()
            return (pts @ T[:3, :3].T + T[:3, 3]).astype(np.float32)

    def joint_state(self) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray]:
        """(names, positions, velocities, efforts) of the Panda's 7 arm + 2 finger joints."""
        with self.lock:
            r = self._robot()
            return list(NAMES), r.joint_positions(), r.joint_velocities(), r.joint_efforts()

    def _robot(self) -> Panda:
        if self.robot is None:
            raise SimError("call reset() first")
        return self.robot

    def hand_pose(self) -> np.ndarray:
        """T_world_hand (panda_hand link), 4x4."""
        with self.lock:
            p, q = self._robot().link_pose(HAND_LINK)
            return Pose(p, q).matrix()

    def ee_pose(self) -> np.ndarray:
        """T_world_grasptarget (between the finger tips), 4x4."""
        with self.lock:
            p, q = self._robot().link_pose(EE_LINK)
            return Pose(p, q).matrix()

    def camera_pose(self, camera: CameraConfig | None = None) -> np.ndarray:
        """T_world_camera (optical frame -> world) of ``camera`` now."""
        cam = camera or self.cfg.camera
        if cam.mount == "hand":
            return self.hand_pose() @ cam.T_hand_camera
        return np.asarray(cam.T_world_camera, float)

    # --- rendering ------------------------------------------------------------------------
    def _scene_key(self, cam: CameraConfig, T: np.ndarray) -> tuple[bytes, np.ndarray]:
        """(camera key, state vector of every body pose and joint) for reusing renders."""
        cam_key = T.tobytes() + repr((cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy, cam.near, cam.far)).encode()
        parts = []
        for b in self.bodies.values():
            pos, orn = self.client.getBasePositionAndOrientation(b.uid)
            parts.append(pos + orn)
        state = np.concatenate([np.ravel(parts), self._robot().joint_positions()])
        return cam_key, state

    def _cache_hit(self, key: tuple[bytes, np.ndarray]) -> bool:
        if self._render_cache is None:
            return False
        (cam_key, state), _ = self._render_cache
        return (cam_key == key[0] and state.shape == key[1].shape
                and float(np.max(np.abs(state - key[1]), initial=0.0)) < self.cfg.static_tolerance)

    def render_raw(self, camera: CameraConfig | None = None, segmentation: bool = True
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray]:
        """(rgb uint8, clean depth float32 m (0 = nothing within far), segmentation int32
        (pybullet body uid, -1 none; None when not asked for), T_world_camera) without noise.
        The segmentation is a second render pass on the EGL path (25-40 ms of CPU per 640x480
        frame on llvmpipe with the detailed Panda in view)."""
        with self.lock:
            cam = camera or self.cfg.camera
            cam.validate()
            T = self.camera_pose(cam)
            key = self._scene_key(cam, T) if self.cfg.reuse_static_renders else None
            if key is not None and self._cache_hit(key):
                cached = self._render_cache[1]
                if cached[2] is not None or not segmentation:
                    return cached
            flags = 0 if segmentation else pybullet.ER_NO_SEGMENTATION_MASK
            rcam = cam
            if cam.render_scale < 1.0:
                rcam = cam.resized(max(8, round(cam.width * cam.render_scale)), max(8, round(cam.height * cam.render_scale)))
            out = self.client.getCameraImage(rcam.width, rcam.height, view_gl(T), rcam.projection_gl(),
                                             renderer=self._renderer_flag, shadow=0, flags=flags,
                                             lightDirection=[0.4, 0.2, 1.0])
            H, W = rcam.height, rcam.width
            rgb = np.asarray(out[2], dtype=np.uint8).reshape(H, W, 4)[:, :, :3].copy()
            zbuf = np.asarray(out[3], dtype=np.float32).reshape(H, W)
            seg = np.asarray(out[4], dtype=np.int32).reshape(H, W) if segmentation else None
            depth = rcam.depth_from_buffer(zbuf)
            if rcam is not cam:  # nearest-neighbour upsampling to the published size
                iv = np.minimum(((np.arange(cam.height) + 0.5) * H / cam.height).astype(int), H - 1)
                iu = np.minimum(((np.arange(cam.width) + 0.5) * W / cam.width).astype(int), W - 1)
                rgb, depth = rgb[iv][:, iu], depth[iv][:, iu]
                seg = seg[iv][:, iu] if seg is not None else None
            res = (rgb, depth, seg, T)
            if key is not None:
                self._render_cache = (key, res)
            return res

    def render(self, camera: CameraConfig | None = None, noise: bool = True, segmentation: bool = True) -> SimFrame:
        """Render colour, depth (after the noise model when ``noise``) and ground truth.

        Noise is drawn from a generator seeded by (SimConfig.seed, scene seed, index of
        this render since reset), so the same calls give bit-identical images.
        ``segmentation=False`` skips the mask pass: instance_mask and robot_mask are then
        all zero / False (SimFrame.has_masks False). Same as
        ``finish_render(capture(...))``."""
        return finish_render(self.capture(camera, noise, segmentation))

    def capture(self, camera: CameraConfig | None = None, noise: bool = True, segmentation: bool = True) -> Capture:
        """The pybullet half of ``render``: images without noise and the ground truth now.
        ``finish_render(capture)`` (pure numpy, any thread) makes the SimFrame, so a caller
        can render the next frame while the last one is finished (the node does)."""
        with self.lock:
            cam = camera or self.cfg.camera
            rgb, depth, seg, T = self.render_raw(cam, segmentation)
            seed = [self.cfg.seed & 0x7FFFFFFF, self.scene_seed & 0x7FFFFFFFFFFFFFFF, self._render_count]
            self._render_count += 1
            robot_uid = self._robot().uid
            uids = {b.uid: b.mask_id for b in self.bodies.values()}
            return Capture(cam, rgb, depth, seg, T.copy(), seed if noise else None, self.cfg.noise, uids, robot_uid,
                           self.objects(), self._robot().joint_positions(), self.sim_time)

    # --- robot ----------------------------------------------------------------------------
    def pick_place(self, name: str | None = None, place_xy=(0.0, 0.0), place_yaw: float = 0.0, *,
                   pick_pose: Pose | None = None, size=None, obstacles=None,
                   feedback: Callable[[str, float], None] | None = None, on_step: Callable[[], None] | None = None,
                   dry_run: bool = False, should_abort: Callable[[], bool] | None = None):
        """Pick the object whose perceived box is ``pick_pose`` and ``size`` and place it with its
        centre at ``place_xy`` and yaw ``place_yaw`` (world), planning around the perceived
        ``obstacles`` (the other objects' boxes; None: none known); ``name`` is the goal's object id
        (messages, error reporting). Without a pick pose, object ``name`` is taken with the goal
        its ground truth gives (the scripted oracle: the true boxes, see
        ``pickplace.ground_truth_request``). Returns a PickPlaceResult; see
        sim_bridge.core.pickplace. ``feedback(phase, progress)`` is called at each phase;
        ``on_step()`` after every physics step (under the lock: the node renders from it).
        ``dry_run`` only plans."""
        from sim_bridge.core.pickplace import pick_place, pick_place_object

        kw = {"feedback": feedback, "on_step": on_step, "dry_run": dry_run, "should_abort": should_abort}
        if pick_pose is None and name:
            return pick_place_object(self, name, place_xy, place_yaw, obstacles=obstacles, **kw)
        return pick_place(self, name, place_xy, place_yaw, pick_pose=pick_pose, size=size, obstacles=obstacles or (),
                          **kw)
