"""`workcell bench sim`: simulator figures, written to benchmarks/results/.

- pick-and-place (sim_pick_place.json + .md): N random test scenes (seeds from 2e6) of
  2-4 catalogue objects; in each, a random object the gripper can take (at most 7.6 cm
  wide) is placed at a random target that is free and reachable (checked by the planner,
  without moving); success = within 2 cm and 10 degrees yaw of the target and upright.
  Failures are counted by reason.
- render (sim_render.json + .md): render + noise time per renderer and resolution, for a
  static scene (render reused, noise fresh) and a moving arm (full render every frame).
- robot mesh fidelity (--fidelity; sim_mesh_fidelity.json + .md + .png): 640x480 renders of
  one scene with robot_meshes decimated and collision against visual (colour, mask, depth
  differences), optionally the render CPU of each setting, interleaved (--mesh-rounds).
- camera rate over ROS (sim_camera_rate.json + .md): the node in its own process
  (sim.launch.yaml of the sim_bridge package), colour/depth/camera_info counted in this process,
  while physics runs idle and while a pick-and-place moves the arm.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from collections import Counter
from pathlib import Path

import numpy as np
from tqdm import tqdm

RESULTS = Path("benchmarks/results")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--pick-place", type=int, default=50, metavar="N", help="pick-and-place attempts (0 = skip)")
    parser.add_argument("--render", action=argparse.BooleanOptionalAction, default=True, help="render timings")
    parser.add_argument("--ros", action=argparse.BooleanOptionalAction, default=True,
                        help="camera topic rate over ROS with the node in its own process")
    parser.add_argument("--figures", action=argparse.BooleanOptionalAction, default=False,
                        help="also write PNG figures (catalogue, a push episode, depth noise)")
    parser.add_argument("--seconds", type=float, default=12.0, help="measuring time per ROS rate case")
    parser.add_argument("--resolutions", default="640x480,424x240", help="resolutions of the ROS rate cases")
    parser.add_argument("--render-threads", default="", metavar="N,N",
                        help="also time the node's 640x480 defaults with these llvmpipe thread counts (-1 = Mesa's default)")
    parser.add_argument("--robot-meshes", default="", metavar="M,M",
                        help="instead of the standard camera-rate rows, time the node's 640x480 defaults with these "
                             "robot_meshes in this order (e.g. visual,decimated,visual,decimated: a paired comparison; "
                             "the first case of a run tends to cost a few ms more per frame)")
    parser.add_argument("--headroom-hz", default="", metavar="R,R",
                        help="also time the node's 640x480 defaults asked for these camera rates (rate_hz, e.g. 20): "
                             "the rate it reaches when asked for more than 15 shows the margin above the bar")
    parser.add_argument("--renderers", default="egl,tiny", help="renderers to time")
    parser.add_argument("--render-frames", type=int, default=10, metavar="N", help="frames per render timing case")
    parser.add_argument("--mesh-rounds", type=int, default=0, metavar="N",
                        help="with --fidelity: also time the CPU of a moving 640x480 frame per robot_meshes setting, "
                             "the settings interleaved N rounds (a paired comparison on a shared machine)")
    parser.add_argument("--fidelity", action=argparse.BooleanOptionalAction, default=False,
                        help="compare 640x480 renders with robot_meshes decimated/collision against visual "
                             "(sim_mesh_fidelity.json + .md, a PNG of the three)")
    parser.add_argument("--seed", type=int, default=2_000_000, help="first scene seed (test range)")
    parser.add_argument("--out", type=Path, default=RESULTS, help="results directory")


def _machine() -> dict:
    return {"cpus": os.cpu_count(), "load_avg_1m_at_start": round(os.getloadavg()[0], 2), "python": platform.python_version(),
            "note": "2-core machine shared with other jobs; load average > cores means the figures are pessimistic"}


def _write(out: Path, name: str, data: dict, md: str) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{name}.json").write_text(json.dumps(data, indent=2) + "\n")
    (out / f"{name}.md").write_text(md)
    print(f"wrote {out / name}.json and .md")


def _reason(message: str) -> str:
    """Planner message without object names and numbers (for counting)."""
    if "occupied" in message or "too close" in message:
        return "place targets occupied"
    if "without the hand touching" in message:
        return "neighbour too close for the hand"
    if "comes within" in message:
        return "every arm configuration passes too close to a neighbour"
    if "no arm configuration" in message:
        return "unreachable"
    return message[:40]


# --- pick and place -----------------------------------------------------------------------------


def bench_pick_place(n: int, seed0: int, out: Path) -> dict:
    from sim_bridge.core import CameraConfig, SimConfig, Workcell
    from sim_bridge.core.catalogue import lookup
    from sim_bridge.core.motions import random_target

    rows, skipped, refused = [], Counter(), Counter()
    t_start = time.perf_counter()
    with Workcell(SimConfig(camera=CameraConfig.d435(128, 128), renderer="tiny")) as wc:
        seed = seed0
        bar = tqdm(total=n, desc="pick-and-place", unit="attempt")
        while len(rows) < n and seed < seed0 + 20 * n:
            rng = np.random.default_rng([seed, 11])
            objects = wc.reset(seed=seed, n_objects=int(rng.integers(2, 5)))
            cands = [o.name for o in objects if lookup(o.name).graspable]
            if not cands:
                skipped["no object narrow enough for the gripper"] += 1
                seed += 1
                continue
            rng.shuffle(cands)
            why: list[str] = []
            for name in cands:  # the first object that can be taken and has a free, reachable target
                target = random_target(wc, name, rng, tries=40, why=why)
                if target is not None:
                    break
            refused.update(_reason(w) for w in why)
            if target is None:
                skipped["no graspable object with a free, reachable target (last: " + _reason(why[-1]) + ")"] += 1
                seed += 1
                continue
            t0 = time.perf_counter()
            res = wc.pick_place(name, place_xy=target[0], place_yaw=target[1])
            rows.append({"seed": seed, "objects": [o.name for o in objects], "object": name,
                         "target_xy": [round(float(x), 4) for x in target[0]], "target_yaw": round(float(target[1]), 4),
                         "success": bool(res.success), "failure": res.failure.name, "message": res.message,
                         "position_error_m": None if not np.isfinite(res.position_error) else round(res.position_error, 5),
                         "yaw_error_deg": None if not np.isfinite(res.yaw_error) else round(float(np.rad2deg(res.yaw_error)), 3),
                         "sim_s": round(res.duration, 2), "wall_s": round(time.perf_counter() - t0, 2)})
            seed += 1
            bar.update(1)
            bar.set_postfix(success=f"{sum(r['success'] for r in rows)}/{len(rows)}")
        bar.close()
    ok = [r for r in rows if r["success"]]
    pe = [r["position_error_m"] for r in ok]
    ye = [r["yaw_error_deg"] for r in ok]
    data = {
        "benchmark": "pick_place", "command": f"workcell bench sim --pick-place {n} --no-render --no-ros",
        "attempts": len(rows), "successes": len(ok), "success_rate": round(len(ok) / max(len(rows), 1), 4),
        "bar": ">= 0.90 over attempts whose target is free and reachable",
        "failures_by_reason": dict(Counter(r["failure"] for r in rows if not r["success"])),
        "scenes_skipped_by_reason": dict(skipped),
        "random_targets_refused_by_planner": dict(refused),
        "position_error_m": {"median": float(np.median(pe)) if pe else None, "max": float(np.max(pe)) if pe else None},
        "yaw_error_deg": {"median": float(np.median(ye)) if ye else None, "max": float(np.max(ye)) if ye else None},
        "objects_attempted": dict(Counter(r["object"] for r in rows)),
        "mean_sim_s_per_attempt": round(float(np.mean([r["sim_s"] for r in rows])), 2) if rows else None,
        "wall_s_total": round(time.perf_counter() - t_start, 1),
        "criteria": "object centre within 2 cm (table plane) and 10 deg yaw (symmetry-aware) of the target, tilt < 10 deg",
        "seeds": [seed0, seed], "machine": _machine(), "attempts_detail": rows,
    }
    fails = "\n".join(f"| {k} | {v} |" for k, v in data["failures_by_reason"].items()) or "| - | 0 |"
    skips = "\n".join(f"| {k} | {v} |" for k, v in skipped.items()) or "| - | 0 |"
    md = f"""# Pick-and-place in simulation

`{data['command']}` (scene seeds {seed0}..{seed - 1}, test range; {data['wall_s_total']} s wall)

| attempts | successes | success rate | bar |
|---|---|---|---|
| {len(rows)} | {len(ok)} | {data['success_rate']:.2f} | >= 0.90 |

Success: {data['criteria']}. Position error of successes: median
{1000 * (data['position_error_m']['median'] or 0):.1f} mm, max {1000 * (data['position_error_m']['max'] or 0):.1f} mm;
yaw error median {data['yaw_error_deg']['median'] or 0:.2f} deg.

Failures by reason:

| reason | count |
|---|---|
{fails}

Scenes skipped before an attempt (no attempt counted):

| reason | scenes |
|---|---|
{skips}

Random targets the planner refused before an attempt (not free or not reachable):
{', '.join(f"{k}: {v}" for k, v in refused.items()) or 'none'}.

Grasp: top-down, fingers close with a force limit; the grasp counts only when both finger
pads touch the object (pybullet contacts), then a fixed constraint hand-object holds it
until release (see docs/sim_bridge.md).
"""
    _write(out, "sim_pick_place", data, md)
    return data


# --- render timings -----------------------------------------------------------------------------


def bench_render(renderers: list[str], out: Path, frames: int = 10) -> dict:
    from sim_bridge.core import CameraConfig, SimConfig, Workcell

    rows = []
    machine = _machine()  # the load before the cases run
    cases = [(r, w, h, "visual", False) for r in renderers for w, h in ((640, 480), (424, 240), (320, 240), (128, 128))]
    cases += [(r, 640, 480, m, False) for r in renderers for m in ("decimated", "collision")]
    if "egl" in renderers:  # the EGL plugin's own default: its 4096x4096 shadow map on
        cases += [("egl", 640, 480, "visual", True), ("egl", 128, 128, "visual", True)]
    for renderer, w, h, meshes, shadow_map in cases:
            cam = CameraConfig.d435(w, h)
            with Workcell(SimConfig(camera=cam, renderer=renderer, robot_meshes=meshes, egl_shadow_map=shadow_map)) as wc:
                if renderer == "egl" and wc.renderer_name != "egl":
                    rows.append({"renderer": renderer, "resolution": f"{w}x{h}", "error": "EGL did not load"})
                    continue
                wc.reset(seed=2_000_000, n_objects=4)
                wc.render()
                t0 = time.perf_counter()
                for _ in range(frames):
                    wc.render()
                static = (time.perf_counter() - t0) / frames
                q = wc.robot.arm_q()
                t_render = []
                t0, c0 = time.perf_counter(), time.process_time()
                for i in range(frames):
                    q[0] = 0.3 * np.sin(i / 3)
                    wc.robot.set_arm(q)
                    wc.step(16)  # 15 Hz frame period of physics
                    t1 = time.perf_counter()
                    wc.render()
                    t_render.append(time.perf_counter() - t1)
                moving = (time.perf_counter() - t0) / frames
                moving_cpu = (time.process_time() - c0) / frames
                t1 = time.perf_counter()
                for _ in range(frames):
                    wc.render_raw()
                raw_static = (time.perf_counter() - t1) / frames
                rows.append({"renderer": wc.renderer_name, "resolution": f"{w}x{h}", "robot_meshes": meshes,
                             "shadow_map": wc.egl_shadows,
                             "static_frame_ms": round(1000 * static, 1), "moving_frame_ms": round(1000 * moving, 1),
                             "moving_render_plus_noise_ms": round(1000 * float(np.median(t_render)), 1),
                             "noise_and_masks_ms": round(1000 * (static - raw_static), 1),
                             "moving_fps": round(1 / moving, 1), "static_fps": round(1 / static, 1),
                             "moving_cpu_ms_per_frame": round(1000 * moving_cpu, 1),
                             "moving_fps_if_cpu_free": round(1 / max(moving_cpu, 1e-6), 1),
                             "load_avg_1m": round(os.getloadavg()[0], 2)})
                print(rows[-1])
    cmd = "workcell bench sim --pick-place 0 --no-ros" + (f" --render-frames {frames}" if frames != 10 else "")
    data = {"benchmark": "render", "command": cmd, "frames": frames,
            "rows": rows, "machine": machine,
            "explain": "static: nothing moved, the last render is reused and only noise is drawn; moving: the arm moves "
                       "and 16 physics steps (one 15 Hz period) run between renders; cpu ms = CPU time of this process "
                       "(all threads, llvmpipe included) per moving frame, which does not depend on what else runs on "
                       "the machine: 1000 / cpu ms is the rate with the cores to itself (an upper bound when llvmpipe "
                       "uses both cores); llvmpipe threads: Mesa's default (one per CPU); shadow map: the EGL plugin's "
                       "4096x4096 shadow pass (off = switched off by sim_bridge.core.egl_shadows, the default; on = the plugin's own default)"}
    table = "\n".join(f"| {r['renderer']} | {r.get('shadow_map', '-')} | {r['resolution']} | {r.get('robot_meshes', '-')} | {r.get('moving_frame_ms', '-')} | {r.get('moving_fps', '-')} | "
                      f"{r.get('moving_cpu_ms_per_frame', '-')} | {r.get('moving_fps_if_cpu_free', '-')} | "
                      f"{r.get('static_frame_ms', '-')} | {r.get('static_fps', '-')} | {r.get('noise_and_masks_ms', '-')} | "
                      f"{r.get('load_avg_1m', '-')} |" for r in rows)
    md = f"""# Simulator render timings

`{data['command']}`; load average at start {data['machine']['load_avg_1m_at_start']} on {data['machine']['cpus']} cores.

| renderer | shadow map | resolution | robot meshes | moving: wall ms/frame (incl. 16 physics steps) | moving fps | moving: CPU ms/frame | fps with free CPU | static: ms/frame | static fps | noise + masks ms | load avg |
|---|---|---|---|---|---|---|---|---|---|---|---|
{table}

{data['explain']}.
"""
    _write(out, "sim_render", data, md)
    return data


# --- robot mesh fidelity ------------------------------------------------------------------------

FIDELITY_VIEWS = {  # name: (camera eye, target): the node's stand camera and one that sees the whole arm
    "stand": ([0.85, 0.0, 0.65], [0.0, 0.0, 0.0]),
    "side": ([0.6, 0.9, 0.8], [-0.35, 0.0, 0.35]),
}


def _mesh_fidelity_row(ref, other) -> dict:
    """Image differences of two clean SimFrames of the same scene (``ref``: visual meshes)."""
    d = np.abs(ref.frame.rgb.astype(np.int16) - other.frame.rgb.astype(np.int16))  # (H, W, 3)
    robot = ref.robot_mask | other.robot_mask
    both = ref.robot_mask & other.robot_mask
    dz = np.abs(ref.depth_clean.astype(np.float64) - other.depth_clean.astype(np.float64))[both]
    return {"mean_abs_colour_diff": round(float(d.mean()), 3),
            "mean_abs_colour_diff_robot_px": round(float(d[robot].mean()), 2),
            "frac_px_differing": round(float((d.max(-1) > 0).mean()), 4),
            "frac_px_differing_gt8": round(float((d.max(-1) > 8).mean()), 4),
            "robot_px_ref": int(ref.robot_mask.sum()),
            "robot_mask_iou": round(float(both.sum() / max(robot.sum(), 1)), 4),
            "depth_abs_diff_robot_mm_median": round(1000 * float(np.median(dz)), 2),
            "depth_abs_diff_robot_mm_p95": round(1000 * float(np.percentile(dz, 95)), 2),
            "depth_abs_diff_robot_mm_mean": round(1000 * float(dz.mean()), 2)}


def _mesh_cpu_round(meshes: str, frames: int, seed: int) -> dict:
    """CPU ms per moving 640x480 frame from the node's stand camera, node settings (EGL,
    shadow map off, llvmpipe in the rendering thread), the arm swinging over the table."""
    from sim_bridge.core import CameraConfig, SimConfig, Workcell

    cam = CameraConfig.d435(640, 480).look_at(*FIDELITY_VIEWS["stand"])
    cfg = SimConfig(camera=cam, renderer="egl", robot_meshes=meshes, egl_shadow_map=False, render_threads=0)
    with Workcell(cfg) as wc:
        wc.reset(seed=seed, n_objects=3)
        q0 = wc.robot.ik([0.05, 0.1, 0.2], [1.0, 0.0, 0.0, 0.0])
        wc.robot.reset(q0)
        wc.render(segmentation=False)
        out = {}
        for seg in (False, True):
            cpu = []
            for i in range(frames):
                q = q0.copy()
                q[0] += 0.25 * np.sin(i / 3)
                wc.robot.set_arm(q)
                wc.step(16)
                c0 = time.process_time()
                wc.render(segmentation=seg)
                cpu.append(time.process_time() - c0)
            out["with_masks" if seg else "no_masks"] = 1000 * float(np.median(cpu))
    return out


def bench_mesh_fidelity(out: Path, seed: int = 2_000_003, rounds: int = 0, frames: int = 10) -> dict:
    """640x480 clean renders (EGL, shadow map off as in the node) of one scene with the arm
    reaching over the table, robot_meshes visual vs decimated vs collision; with ``rounds``,
    also the render CPU per moving frame of each setting, interleaved ``rounds`` times."""
    from PIL import Image

    from sim_bridge.core import CameraConfig, SimConfig, Workcell
    from sim_bridge.core.panda_meshes import triangle_counts

    shots: dict = {}
    for view, (eye, target) in FIDELITY_VIEWS.items():
        for meshes in ("visual", "decimated", "collision"):
            cam = CameraConfig.d435(640, 480).look_at(eye, target)
            with Workcell(SimConfig(camera=cam, renderer="egl", robot_meshes=meshes, egl_shadow_map=False)) as wc:
                c0 = time.process_time()
                wc.reset(seed=seed, n_objects=3)
                reset_cpu = time.process_time() - c0
                wc.robot.reset(wc.robot.ik([0.05, 0.1, 0.15], [1.0, 0.0, 0.0, 0.0]))
                shots[view, meshes] = (wc.render(noise=False), reset_cpu)
    rows = [{"view": view, "robot_meshes": m, **_mesh_fidelity_row(shots[view, "visual"][0], shots[view, m][0])}
            for view in FIDELITY_VIEWS for m in ("decimated", "collision")]
    timing: dict[str, list] = {m: [] for m in ("visual", "decimated", "collision")}
    for _ in tqdm(range(rounds), desc="mesh CPU rounds", disable=not rounds):
        for m in timing:
            timing[m].append(_mesh_cpu_round(m, frames, seed))
    cpu = {m: {k: round(float(np.median([r[k] for r in v])), 1) for k in ("no_masks", "with_masks")}
           for m, v in timing.items() if v}
    cpu_rounds = {m: [{k: round(x, 1) for k, x in r.items()} for r in v] for m, v in timing.items() if v}
    before, after = triangle_counts()
    cmd = "workcell bench sim --fidelity --no-render --no-ros --pick-place 0"
    if rounds:
        cmd += f" --mesh-rounds {rounds}" + (f" --render-frames {frames}" if frames != 10 else "")
    data = {"benchmark": "mesh_fidelity", "command": cmd,
            "render_cpu_ms_per_moving_frame": cpu, "render_cpu_rounds": cpu_rounds, "frames_per_round": frames,
            "machine": _machine(),
            "visual_mesh_triangles": before, "decimated_mesh_triangles": after,
            "first_reset_cpu_s": {m: round(shots["stand", m][1], 2) for m in ("visual", "decimated", "collision")},
            "rows": rows,
            "explain": "one scene (seed 2000003, 3 objects), the arm by IK over the table, clean renders (no noise) at "
                       "640x480 with the EGL renderer, shadow map off (the node's setting); differences against "
                       "robot_meshes='visual': colour = mean |RGB difference| over all pixels (and over the pixels "
                       "of either robot mask), fraction of pixels whose colour differs at all (and by more than 8), "
                       "robot mask IoU, |depth difference| on the pixels both masks call robot; triangles = the "
                       "visual meshes of the URDF (finger twice; links 0 and 7 are drawn with collision meshes in "
                       "all settings); first_reset_cpu_s = CPU of the first reset (the decimated meshes are built "
                       "there, once per process)"}
    table = "\n".join(f"| {r['view']} | {r['robot_meshes']} | {r['mean_abs_colour_diff']} | {r['mean_abs_colour_diff_robot_px']} | "
                      f"{r['frac_px_differing']} | {r['frac_px_differing_gt8']} | {r['robot_mask_iou']} | "
                      f"{r['depth_abs_diff_robot_mm_median']} | {r['depth_abs_diff_robot_mm_p95']} |" for r in rows)
    timing_md = (f"\nRender CPU ms per moving 640x480 frame (stand camera, node settings, median of {frames} frames, "
                 f"median over {rounds} interleaved rounds; without / with the mask pass): {cpu}; load average at the "
                 f"end {round(os.getloadavg()[0], 2)}.\n" if rounds else "")
    md = f"""# Robot meshes: image fidelity against the visual meshes

`{data['command']}`. Visual meshes {before} triangles, decimated {after}.

| view | robot meshes | mean abs colour diff (all px) | mean abs colour diff (robot px) | px differing | px differing > 8 | robot mask IoU | depth diff robot median mm | depth diff robot p95 mm |
|---|---|---|---|---|---|---|---|---|
{table}

First reset CPU s (builds the robot; decimated: the meshes too, once per process): {data['first_reset_cpu_s']}.
{timing_md}
{data['explain']}. Figure: sim_mesh_fidelity.png (visual, decimated, collision; side view).
"""
    _write(out, "sim_mesh_fidelity", data, md)
    strip = np.concatenate([shots["side", m][0].frame.rgb for m in ("visual", "decimated", "collision")], axis=1)
    Image.fromarray(strip).save(out / "sim_mesh_fidelity.png")
    return data


# --- camera rate over ROS -------------------------------------------------------------------------


def _cpu_s(pid: int) -> float:
    """utime + stime of a process (all threads), seconds."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return float("nan")


def free_target(poses: list, index: int, min_other: float = 0.22) -> np.ndarray:
    """A grid point of the workspace far from every object but ``index`` (for the demo goal)."""
    pts = [np.array([p.position.x, p.position.y]) for p in poses]
    for x in np.linspace(-0.15, 0.12, 7):
        for y in np.linspace(-0.22, 0.22, 9):
            xy = np.array([x, y])
            if all(np.linalg.norm(xy - p) > min_other for i, p in enumerate(pts) if i != index) and \
                    np.linalg.norm(xy - pts[index]) > 0.1:
                return xy
    return np.array([0.0, -0.2])


def _ros_rate_case(resolution: str, seconds: float, rate_hz: float, gt_every: int, robot_meshes: str = "decimated",
                   gt_subscriber: bool = False, shadow_map: bool = False, render_threads: int = 0) -> dict:
    """One node configuration: idle and arm-moving rates. ``gt_subscriber``: this process
    also subscribes to /sim/ground_truth/* (the node renders the masks only then)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import CameraInfo, Image
    from vision_msgs.msg import Detection3DArray
    from workcell_msgs.action import PickPlace
    from workcell_msgs.srv import ResetScene

    from workcell import constants as C
    from workcell.geometry import quaternion_from_yaw
    from workcell.launch.session import LaunchSession
    from workcell.paths import package_file
    from workcell.records import Pose
    from workcell.ros.action_client import SafeActionClient as ActionClient
    from workcell.ros.conversions import pose_to_msg, stamp_to_ns
    from workcell.ros.qos import sensor_qos

    launch = package_file("sim_bridge", "launch", "sim.launch.yaml")
    args = {"resolution": resolution, "rate_hz": str(rate_hz), "scene_seed": "2000003", "object_count": "3",
            "ground_truth_every": str(gt_every), "robot_meshes": robot_meshes,
            "egl_shadow_map": "true" if shadow_map else "false", "render_threads": str(render_threads)}
    out: dict = {"resolution": resolution, "rate_hz_requested": rate_hz, "ground_truth_every": gt_every,
                 "robot_meshes": robot_meshes, "ground_truth_subscribed": gt_subscriber,
                 "egl_shadow_map": shadow_map, "render_threads": render_threads}
    with LaunchSession(launch, args, extra=[]) as s:
        ctx = rclpy.Context()
        rclpy.init(context=ctx)
        try:
            node = rclpy.create_node("sim_rate_bench", context=ctx)
            ex = SingleThreadedExecutor(context=ctx)
            ex.add_node(node)
            got: dict[str, list] = {"color": [], "depth": [], "cinfo": [], "gt_mask": []}
            for kind, typ, topic in (("color", Image, C.TOPIC_COLOR_IMAGE), ("depth", Image, C.TOPIC_DEPTH_IMAGE),
                                     ("cinfo", CameraInfo, C.TOPIC_COLOR_INFO)):
                node.create_subscription(typ, topic, lambda m, k=kind: got[k].append((time.monotonic(), stamp_to_ns(m.header.stamp))),
                                         sensor_qos())
            if gt_subscriber:
                node.create_subscription(Image, C.TOPIC_GT_INSTANCE_MASK,
                                         lambda m: got["gt_mask"].append((time.monotonic(), stamp_to_ns(m.header.stamp))),
                                         sensor_qos())
                node.create_subscription(Detection3DArray, C.TOPIC_GT_OBJECTS, lambda m: None, sensor_qos())

            def spin_for(sec, pred=None):
                end = time.monotonic() + sec
                while time.monotonic() < end and not (pred and pred()):
                    ex.spin_once(timeout_sec=0.02)

            cli = node.create_client(ResetScene, C.SERVICE_RESET_SCENE)
            spin_for(90, cli.service_is_ready)
            fut = cli.call_async(ResetScene.Request(seed=2_000_003, object_names=["sugar_box", "apple", "bowl"]))
            spin_for(60, fut.done)
            res = fut.result()
            spin_for(3.0)

            pid = s.child_pids().get("sim_bridge", -1)

            def measure(sec, pred=None):
                for v in got.values():
                    v.clear()
                t0, cpu0 = time.monotonic(), _cpu_s(pid)
                spin_for(sec, pred)
                dt = time.monotonic() - t0
                cpu = _cpu_s(pid) - cpu0
                c = got["color"]
                rate = (len(c) - 1) / (c[-1][0] - c[0][0]) if len(c) > 2 else 0.0
                both = len({st for _, st in got["color"]} & {st for _, st in got["depth"]} & {st for _, st in got["cinfo"]})
                gaps = np.diff([t for t, _ in c]) if len(c) > 2 else np.array([0.0])
                cpu_per_frame = cpu / max(len(c), 1)
                g = got["gt_mask"]
                gt_rate = (len(g) - 1) / (g[-1][0] - g[0][0]) if len(g) > 2 else 0.0
                return {"seconds": round(dt, 2), "color_msgs": len(c), "color_hz": round(rate, 2),
                        "gt_mask_hz": round(gt_rate, 2),
                        "node_cpu_s": round(cpu, 2), "node_cpu_ms_per_frame": round(1000 * cpu_per_frame, 1),
                        "hz_if_cpu_free": round(min(rate_hz, 1.0 / max(cpu_per_frame, 1e-6)), 1),
                        "load_avg_1m": round(os.getloadavg()[0], 2),
                        "synced_triples": both, "max_gap_ms": round(1000 * float(gaps.max()), 1),
                        "median_gap_ms": round(1000 * float(np.median(gaps)), 1)}

            out["idle"] = measure(seconds)
            ac = ActionClient(node, PickPlace, C.ACTION_PICK_PLACE)
            spin_for(30, ac.server_is_ready)
            xy = free_target(list(res.poses), 0)
            goal = PickPlace.Goal(object_id="sugar_box", pick_pose=res.poses[0], object_size=res.sizes[0],
                                  place_pose=pose_to_msg(Pose(np.array([xy[0], xy[1], 0.0]), quaternion_from_yaw(0.5))))
            send = ac.send_goal_async(goal)
            spin_for(30, send.done)
            rfut = send.result().get_result_async()
            out["arm_moving"] = measure(120, rfut.done)
            r = rfut.result().result if rfut.done() else None
            out["pick_place"] = {"success": bool(r.success), "message": r.message} if r else {"success": False,
                                                                                              "message": "no result"}
            ex.shutdown()
            node.destroy_node()
        finally:
            rclpy.shutdown(context=ctx)
        s.stop()
        log = s.output
    import re

    m = re.search(r"renderer (egl|tiny)", log)
    out["renderer"] = m.group(1) if m else "unknown"
    m = re.search(r"shadow map ([^)]*)\)", log)
    out["shadow_map_state"] = m.group(1) if m else "unknown"
    print(out)
    return out


def bench_ros_rate(resolutions: list[str], seconds: float, out: Path, thread_counts: tuple[int, ...] = (),
                   meshes: tuple[str, ...] = (), headroom: tuple[float, ...] = ()) -> dict:
    from workcell.env import apply_ros_environment

    apply_ros_environment()
    machine = _machine()  # the load before the cases run
    if meshes:  # only the node's 640x480 defaults with these robot meshes, in this order
        cases = [_ros_rate_case("640x480", seconds, 15.0, 1, m) for m in meshes]
    else:
        cases = [_ros_rate_case(res, seconds, 15.0, 1) for res in resolutions]  # the node's defaults
    if "640x480" in resolutions and not meshes:
        cases.append(_ros_rate_case("640x480", seconds, 15.0, 1, gt_subscriber=True))
        # the settings before the shadow map and the thread count were tuned (the earlier 9.4 Hz)
        cases.append(_ros_rate_case("640x480", seconds, 15.0, 1, "visual", gt_subscriber=True, shadow_map=True,
                                    render_threads=-1))
        # the node's defaults but the detailed meshes (the default before robot_meshes="decimated")
        cases.append(_ros_rate_case("640x480", seconds, 15.0, 1, "visual"))
        cases.append(_ros_rate_case("640x480", seconds, 15.0, 3, "collision", gt_subscriber=True))
        # the node's defaults with other llvmpipe thread counts (--render-threads)
        cases += [_ros_rate_case("640x480", seconds, 15.0, 1, render_threads=n) for n in thread_counts]
    # the node's defaults asked for more than the bar (--headroom-hz)
    cases += [_ros_rate_case("640x480", seconds, float(r), 1) for r in headroom]
    cmd = f"workcell bench sim --pick-place 0 --no-render --resolutions {','.join(resolutions)}"
    if thread_counts:
        cmd += " --render-threads " + ",".join(str(n) for n in thread_counts)
    if meshes:
        cmd += " --robot-meshes " + ",".join(meshes)
    if headroom:
        cmd += " --headroom-hz " + ",".join(f"{r:g}" for r in headroom)
    data = {"benchmark": "camera_rate", "command": cmd,
            "target_hz": 15.0, "cases": cases, "machine": machine,
            "explain": "the node (own process) renders at the requested rate_hz (15 unless said) of simulated time with real_time_factor 1; this "
                       "process counts colour messages (and colour/depth/camera_info triples with equal stamps) and, "
                       "where 'GT subscribed', also subscribes to /sim/ground_truth/* (the node renders the "
                       "segmentation only while someone does: ground_truth_on_demand); node CPU ms/frame = CPU time "
                       "of the node process (all threads) per published frame, and 1000 / that (capped at the requested rate) is the "
                       "rate when the node has one core to itself (other jobs may have shared the two cores: see the "
                       "load average); renderer egl = pybullet's EGL plugin on Mesa "
                       "llvmpipe (software OpenGL), shadow map = the plugin's 4096x4096 shadow pass, llvmpipe threads "
                       "= LP_NUM_THREADS (-1 = Mesa's default, one per CPU)"}
    table = "\n".join(
        f"| {c['resolution']} | {c['rate_hz_requested']:g} | {'yes, every ' + str(c['ground_truth_every']) if c['ground_truth_subscribed'] else 'no'} | "
        f"{c['robot_meshes']} | {c['renderer']} | {'on' if c['egl_shadow_map'] else 'off'} | {c['render_threads']} | "
        f"{c['idle']['color_hz']} | {c['arm_moving']['color_hz']} | {c['arm_moving']['gt_mask_hz']} | "
        f"{c['arm_moving']['node_cpu_ms_per_frame']} | {c['arm_moving']['hz_if_cpu_free']} | "
        f"{c['arm_moving']['max_gap_ms']} | {c['idle']['synced_triples']}/{c['idle']['color_msgs']} | "
        f"{c['pick_place']['success']} | {c['arm_moving']['load_avg_1m']} |" for c in cases)
    md = f"""# Camera topic rate over ROS

`{data['command']}`; load average at start {data['machine']['load_avg_1m_at_start']} on {data['machine']['cpus']} cores.
Target: 15 Hz at 640x480 while physics runs.

| resolution | requested Hz | GT subscribed | robot meshes | renderer | shadow map | llvmpipe threads | idle Hz | arm moving Hz | GT mask Hz (moving) | node CPU ms/frame (moving) | Hz with one free core (moving) | max gap moving ms | synced triples (idle) | pick-place ok | load avg |
|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|
{table}

{data['explain']}.
"""
    _write(out, "sim_camera_rate", data, md)
    return data


def run(args: argparse.Namespace) -> int:
    from sim_bridge.core.workcell import ROBOT_MESHES
    from workcell.errors import ConfigError

    if args.pick_place < 0 or args.seconds <= 0 or args.render_frames < 1:
        raise ConfigError("--pick-place must be >= 0, --seconds > 0 and --render-frames >= 1")
    if args.figures:
        from sim_bridge.figures import catalogue_figure, depth_figure, push_figure

        args.out.mkdir(parents=True, exist_ok=True)
        for make in (catalogue_figure, push_figure, depth_figure):
            print("wrote", make(args.out))
    if args.fidelity:
        bench_mesh_fidelity(args.out, rounds=args.mesh_rounds, frames=args.render_frames)
    if args.render:
        bench_render([r for r in args.renderers.split(",") if r], args.out, frames=args.render_frames)
    if args.pick_place:
        bench_pick_place(args.pick_place, args.seed, args.out)
    if args.ros:
        threads = tuple(int(n) for n in args.render_threads.split(",") if n.strip())
        meshes = tuple(m.strip() for m in args.robot_meshes.split(",") if m.strip())
        if any(m not in ROBOT_MESHES for m in meshes):
            raise ConfigError(f"--robot-meshes: each must be one of {ROBOT_MESHES}, got {args.robot_meshes!r}")
        try:
            headroom = tuple(float(r) for r in args.headroom_hz.split(",") if r.strip())
        except ValueError as exc:
            raise ConfigError(f"--headroom-hz: comma-separated rates in Hz, got {args.headroom_hz!r}") from exc
        if any(r <= 0 for r in headroom):
            raise ConfigError("--headroom-hz: rates must be > 0")
        bench_ros_rate([r for r in args.resolutions.split(",") if r], args.seconds, args.out, threads, meshes, headroom)
    return 0
