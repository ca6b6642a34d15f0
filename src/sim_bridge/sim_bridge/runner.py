"""The simulation loop behind the node (no rclpy): physics in real time, frames at the
camera rate, scene resets and pick-and-place run between physics steps.

One thread owns the Workcell. Requests from other threads (ROS service and action
callbacks) are queued as jobs and run in that thread; a pick-and-place job keeps the
camera and joint states publishing while the arm moves, because the motion calls
``tick()`` after every physics step. A second thread finishes each captured frame (noise
model, masks) and hands it to ``on_frame`` while the sim thread goes on with physics and
the next render (pybullet releases the GIL while it renders).

```python
runner = SimRunner(BridgeConfig(), on_frame=print)
runner.start(); runner.reset(seed=3).result(); runner.stop()
```
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, field

import numpy as np

from sim_bridge.core import CameraConfig, NoiseConfig, SimConfig, Workcell
from sim_bridge.core.camera import RESOLUTIONS, parse_resolution
from sim_bridge.core.catalogue import OBJECT_SETS, lookup
from sim_bridge.core.workcell import RENDERERS, ROBOT_MESHES, SimFrame, finish_render
from workcell.errors import ConfigError, SimError


@dataclass
class BridgeConfig:
    """Parameters of the sim_bridge node (each is a ROS parameter of the same name).

    rate_hz: camera frame rate (simulated time; Hz). joint_rate_hz: /joint_states rate.
    resolution: "640x480" | "424x240" | "320x240" or any "WxH". camera_model: d435 | d415.
    camera_mount: "stand" (at camera_eye looking at camera_target, world metres) or "hand".
    noise: apply the depth/colour noise model. seed: noise seed. scene_seed, object_count,
    object_names, object_set: the scene built at start (object_count 0 = random 2-4).
    real_time_factor: simulated seconds per wall second (0 = as fast as possible).
    renderer: auto | egl | tiny. publish_ground_truth: the /sim/ground_truth/* topics.
    ground_truth_on_demand: render the segmentation (a second render pass) and publish the
    ground truth only while a /sim/ground_truth/* topic has a subscriber (the first frames
    after a subscriber appears may come without it, until discovery matched).
    ground_truth_every: render the segmentation (and publish the ground truth) on every
    n-th frame only; the mask pass costs 25-40 ms of CPU per 640x480 EGL frame, so 2-3 buys rate.
    render_scale: render at this fraction of the resolution and upsample (nearest).
    robot_meshes: "decimated" (the default: the visual meshes simplified to 20 % of their
    triangles, 21k instead of 102k, same colours; see sim_bridge.core.panda_meshes), "visual"
    (the URDF's detailed meshes, what the datasets were rendered with) or "collision"
    (coarse Panda, the cheapest to draw).
    egl_shadow_map: keep the EGL plugin's 4096x4096 shadow map (off by default: about half
    the CPU of a frame on llvmpipe; see sim_bridge.core.egl_shadows).
    render_threads: Mesa llvmpipe rasteriser threads for the EGL renderer (LP_NUM_THREADS):
    -1 = Mesa's default (one per CPU), 0 = rasterise in the rendering thread (the default: it
    costs the least CPU when other jobs keep the cores busy, and on the idle machine the count
    made no difference beyond noise); see docs/sim_bridge.md for the measurements.
    home_after_pick_place: after every pick-and-place that got past planning, the arm goes back
    to its home pose, out of the stand camera's view, before the action returns.
    """

    rate_hz: float = 15.0
    joint_rate_hz: float = 30.0
    resolution: str = "640x480"
    camera_model: str = "d435"
    camera_mount: str = "stand"
    camera_eye: list[float] = field(default_factory=lambda: [0.85, 0.0, 0.65])
    camera_target: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    noise: bool = True
    seed: int = 0
    scene_seed: int = 0
    object_count: int = 3
    object_names: list[str] = field(default_factory=list)
    object_set: str = "train"
    real_time_factor: float = 1.0
    renderer: str = "auto"
    publish_ground_truth: bool = True
    ground_truth_on_demand: bool = True
    ground_truth_every: int = 1
    render_scale: float = 1.0
    robot_meshes: str = "decimated"
    egl_shadow_map: bool = False
    render_threads: int = 0
    home_after_pick_place: bool = True

    def validate(self) -> None:
        if not 0.5 <= self.rate_hz <= 90.0:
            raise ConfigError(f"rate_hz must be in [0.5, 90], got {self.rate_hz}")
        if not 1.0 <= self.joint_rate_hz <= 240.0:
            raise ConfigError(f"joint_rate_hz must be in [1, 240], got {self.joint_rate_hz}")
        parse_resolution(self.resolution)
        CameraConfig.preset(self.camera_model, self.resolution)
        if self.camera_mount not in ("stand", "hand"):
            raise ConfigError(f"camera_mount must be 'stand' or 'hand', got {self.camera_mount!r}")
        for name in ("camera_eye", "camera_target"):
            v = list(getattr(self, name))
            if len(v) != 3 or not all(np.isfinite(v)):
                raise ConfigError(f"{name} must be 3 finite numbers (x, y, z metres), got {v}")
        if np.linalg.norm(np.subtract(self.camera_eye, self.camera_target)) < 0.05:
            raise ConfigError("camera_eye and camera_target must be at least 5 cm apart")
        if not 0 <= self.object_count <= 6:
            raise ConfigError(f"object_count must be in [0, 6] (0 = random 2-4), got {self.object_count}")
        if self.object_set not in OBJECT_SETS:
            raise ConfigError(f"object_set must be one of {sorted(OBJECT_SETS)}, got {self.object_set!r}")
        for n in self.object_names:
            try:
                lookup(n)
            except SimError as exc:
                raise ConfigError(str(exc)) from exc
        if not 0.0 <= self.real_time_factor <= 20.0:
            raise ConfigError(f"real_time_factor must be in [0, 20] (0 = as fast as possible), got {self.real_time_factor}")
        if not 1 <= self.ground_truth_every <= 100:
            raise ConfigError(f"ground_truth_every must be in [1, 100], got {self.ground_truth_every}")
        if not 0.1 <= self.render_scale <= 1.0:
            raise ConfigError(f"render_scale must be in [0.1, 1], got {self.render_scale}")
        if self.robot_meshes not in ROBOT_MESHES:
            raise ConfigError(f"robot_meshes must be one of {ROBOT_MESHES}, got {self.robot_meshes!r}")
        if self.renderer not in RENDERERS:
            raise ConfigError(f"renderer must be one of {RENDERERS}, got {self.renderer!r}")
        if not -1 <= self.render_threads <= 16:
            raise ConfigError(f"render_threads must be in [-1, 16] (-1 = Mesa's default), got {self.render_threads}")

    def camera(self) -> CameraConfig:
        cam = CameraConfig.preset(self.camera_model, self.resolution, render_scale=float(self.render_scale))
        if self.camera_mount == "hand":
            return cam.on_hand()
        return cam.look_at(self.camera_eye, self.camera_target)

    def sim_config(self) -> SimConfig:
        return SimConfig(seed=int(self.seed), camera=self.camera(), noise=NoiseConfig(), renderer=self.renderer,
                         robot_meshes=self.robot_meshes,
                         egl_shadow_map=bool(self.egl_shadow_map),
                         render_threads=None if self.render_threads < 0 else int(self.render_threads))


PARAMETER_HELP: dict[str, str] = {
    "rate_hz": "camera frame rate in Hz of simulated time (0.5-90)",
    "joint_rate_hz": "/joint_states rate in Hz of simulated time (1-240)",
    "resolution": f"camera resolution: one of {', '.join(RESOLUTIONS)} or any WxH (intrinsics scaled)",
    "camera_model": "intrinsics preset: d435 or d415",
    "camera_mount": "'stand' (fixed at camera_eye looking at camera_target) or 'hand' (on the Panda hand)",
    "camera_eye": "camera position [x, y, z] in world, metres (stand mount)",
    "camera_target": "point the camera looks at [x, y, z] in world, metres (stand mount)",
    "noise": "apply the RealSense-like depth and colour noise model",
    "seed": "seed of the sensor noise generators",
    "scene_seed": "seed of the scene built at start",
    "object_count": "objects in the scene built at start (0 = random 2-4)",
    "object_names": "catalogue names of the objects at start (overrides object_count)",
    "object_set": "object set for random scenes: train or heldout",
    "real_time_factor": "simulated seconds per wall second (0 = as fast as possible)",
    "renderer": "auto (EGL if it loads, else tiny), egl or tiny",
    "publish_ground_truth": "publish /sim/ground_truth/instance_mask and /sim/ground_truth/objects",
    "ground_truth_on_demand": "render the segmentation and publish the ground truth only while a /sim/ground_truth "
                              "topic has a subscriber (saves the mask pass otherwise)",
    "egl_shadow_map": "keep the EGL renderer's shadow map (cast shadows; about twice the CPU per frame on llvmpipe)",
    "render_threads": "llvmpipe rasteriser threads of the EGL renderer (LP_NUM_THREADS; -1 = Mesa default, one per "
                      "CPU; 0 = in the rendering thread, least CPU per frame); the first EGL workcell of the process "
                      "sets it",
    "render_scale": "render at this fraction of the resolution and upsample (nearest) to it: faster, less detail "
                    "(1 = full resolution)",
    "robot_meshes": "draw the Panda with its 'decimated' (visual meshes simplified to 20 % of their triangles, "
                    "same colours: the default), 'visual' (detailed, 115k triangles) or 'collision' (coarse, "
                    "fastest) meshes",
    "home_after_pick_place": "after a pick-and-place the arm returns to its home pose, out of the stand camera's view",
    "ground_truth_every": "segmentation and ground truth on every n-th frame only (1 = every frame; the mask pass "
                          "costs 25-40 ms of CPU per 640x480 EGL frame)",
}


class SimRunner:
    """Owns the Workcell in one thread; see the module docstring.

    on_frame(shot, wall_ns): a rendered frame (finisher thread; wall_ns = capture time).
    on_joints(names, q, dq, effort, wall_ns): joint states (sim thread). Neither may block
    for long. want_ground_truth(): whether anyone takes the ground truth now (asked once per
    frame when ground_truth_on_demand; None = always).
    """

    def __init__(self, cfg: BridgeConfig, on_frame: Callable[[SimFrame, int], None] | None = None,
                 on_joints: Callable[..., None] | None = None, clock_ns: Callable[[], int] = time.time_ns,
                 want_ground_truth: Callable[[], bool] | None = None) -> None:
        cfg.validate()
        self.cfg = cfg
        self.want_ground_truth = want_ground_truth
        self.on_frame = on_frame
        self.on_joints = on_joints
        self.clock_ns = clock_ns
        self.wc: Workcell | None = None  # made in the sim thread: an EGL context belongs to its thread
        self.camera = cfg.sim_config().camera
        self._jobs: queue.Queue = queue.Queue()
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._start_error: BaseException | None = None
        self._thread: threading.Thread | None = None
        self.frames = 0
        self.frame_times: list[float] = []
        self.render_s: list[float] = []
        self.error: str = ""
        self._pace_wall0 = 0.0
        self._pace_sim0 = 0.0
        self._next_frame = 0.0
        self._next_joint = 0.0
        self.busy = ""
        self._captures = 0
        self._post: queue.Queue = queue.Queue(maxsize=1)
        self._finisher: threading.Thread | None = None

    # --- thread -------------------------------------------------------------------------------
    def start(self, timeout: float = 120.0) -> None:
        """Start the sim thread, build the workcell and the first scene in it; raises what
        that raised (e.g. SimError for an impossible scene)."""
        self._finisher = threading.Thread(target=self._finish_loop, name="sim-finish", daemon=True)
        self._finisher.start()
        self._thread = threading.Thread(target=self._run, name="sim", daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout):
            raise SimError(f"the simulator did not start within {timeout:.0f} s")
        if self._start_error is not None:
            raise self._start_error

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10.0)
        if self._finisher is not None:
            self._finisher.join(timeout=5.0)

    def _finish_loop(self) -> None:
        while not self._stop.is_set():
            try:
                cap, stamp = self._post.get(timeout=0.1)
            except queue.Empty:
                continue
            try:
                shot = finish_render(cap)
                if self.on_frame is not None:
                    self.on_frame(shot, stamp)
            except Exception as exc:  # noqa: BLE001 - reported on /diagnostics, the loop keeps going
                self.error = f"{type(exc).__name__}: {exc}"
                continue
            self.frames += 1
            self.frame_times.append(time.monotonic())
            if len(self.frame_times) > 300:
                del self.frame_times[:100]
                del self.render_s[: max(0, len(self.render_s) - 200)]

    def _run(self) -> None:
        cfg = self.cfg
        try:
            self.wc = Workcell(cfg.sim_config())
            self.wc.reset(seed=cfg.scene_seed, n_objects=cfg.object_count or None,
                          names=list(cfg.object_names) or None, object_set=cfg.object_set)
        except BaseException as exc:  # noqa: BLE001 - re-raised in start()
            self._start_error = exc
            self._ready.set()
            if self.wc is not None:
                self.wc.close()
            return
        self._ready.set()
        try:
            self._loop()
        finally:
            self.wc.close()

    def submit(self, fn: Callable[[Workcell], object]) -> Future:
        """Run ``fn(workcell)`` in the sim thread; returns a Future of its result."""
        fut: Future = Future()
        if self._stop.is_set():
            fut.set_exception(SimError("the simulator is shutting down"))
            return fut
        self._jobs.put((fn, fut))
        return fut

    def _restart_clock(self) -> None:
        self._pace_wall0 = time.monotonic()
        self._pace_sim0 = self.wc.sim_time
        self._next_frame = self.wc.sim_time
        self._next_joint = self.wc.sim_time

    def _loop(self) -> None:
        self._restart_clock()
        while not self._stop.is_set():
            try:
                fn, fut = self._jobs.get_nowait()
            except queue.Empty:
                fn = None
            if fn is not None:
                if fut.set_running_or_notify_cancel():
                    try:
                        fut.set_result(fn(self.wc))
                    except Exception as exc:  # noqa: BLE001 - handed to the caller through the future
                        fut.set_exception(exc)
                self._restart_clock()
                continue
            try:
                self.wc.step(1)
                self.tick()
            except Exception as exc:  # noqa: BLE001 - reported on /diagnostics, loop keeps going
                self.error = f"{type(exc).__name__}: {exc}"
                time.sleep(0.05)

    def tick(self) -> None:
        """After a physics step: publish what is due, then keep to the real-time factor."""
        t = self.wc.sim_time
        if t + 1e-9 >= self._next_joint:
            self._next_joint += 1.0 / self.cfg.joint_rate_hz
            if self.on_joints is not None:
                names, q, dq, eff = self.wc.joint_state()
                self.on_joints(names, q, dq, eff, self.clock_ns())
        if t + 1e-9 >= self._next_frame:
            period = 1.0 / self.cfg.rate_hz
            self._next_frame += period
            if self._next_frame < t:  # fell behind by more than a period: skip, do not burst
                self._next_frame = t + period
            t0 = time.perf_counter()
            seg = self._ground_truth_due()
            cap = self.wc.capture(noise=self.cfg.noise, segmentation=seg)
            stamp = self.clock_ns()
            self._captures += 1
            self.render_s.append(time.perf_counter() - t0)
            # noise, masks and publishing run in the finisher thread while physics and the next
            # render go on (pybullet releases the GIL while it renders); at most one frame waits
            while not self._stop.is_set():
                try:
                    self._post.put((cap, stamp), timeout=0.1)
                    break
                except queue.Full:
                    continue
        rtf = self.cfg.real_time_factor
        if rtf > 0:
            target = self._pace_wall0 + (self.wc.sim_time - self._pace_sim0) / rtf
            lag = target - time.monotonic()
            if lag > 0:
                time.sleep(lag)
            elif lag < -0.25:  # cannot keep up: run slower than real time rather than burst
                self._pace_wall0 = time.monotonic()
                self._pace_sim0 = self.wc.sim_time

    def _ground_truth_due(self) -> bool:
        """Render the segmentation for this frame? (publish_ground_truth, every n-th frame,
        and, on demand, only while someone takes it)."""
        cfg = self.cfg
        if not cfg.publish_ground_truth or self._captures % cfg.ground_truth_every != 0:
            return False
        return not (cfg.ground_truth_on_demand and self.want_ground_truth is not None) or bool(self.want_ground_truth())

    def frame_rate(self, window_s: float = 3.0) -> float:
        now = time.monotonic()
        ts = [t for t in self.frame_times if now - t <= window_s]
        return (len(ts) - 1) / (ts[-1] - ts[0]) if len(ts) > 2 else 0.0

    # --- requests ------------------------------------------------------------------------------
    def reset(self, seed: int, names: list[str] | None = None, n_objects: int | None = None,
              object_set: str = "train") -> Future:
        def job(wc: Workcell):
            objs = wc.reset(seed=seed, names=names or None, n_objects=n_objects or None, object_set=object_set or "train")
            self.tick()  # a frame of the new scene right away
            return objs

        return self.submit(job)

    def pick_place(self, *, feedback=None, should_abort=None, **kw) -> Future:
        def job(wc: Workcell):
            self.busy = "pick_place"
            try:
                res = wc.pick_place(feedback=feedback, on_step=self.tick, should_abort=should_abort, **kw)
                if self.cfg.home_after_pick_place and res.phases[-1:] != ["plan"]:
                    from sim_bridge.core.pickplace import go_home

                    go_home(wc, on_step=self.tick)
                return res
            finally:
                self.busy = ""

        return self.submit(job)
