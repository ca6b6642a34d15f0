"""The closed-loop rearrangement demo (what `make demo` runs).

Starts the simulated workcell (sim_bridge), the rearrange_planner node (perception in-process,
DreamUp3D by default) and the bag recorder as separate processes (ros_ws/launch/demo.launch.yaml),
then, over ROS: builds a scene (the goal layout), captures its camera frame as the goal image,
shuffles the same objects (the simulator rebuilds the scene with them in new places), and asks
the planner to put them back. It prints what happens at each step, a per-object table (ground
truth: distance to goal, yaw error, success), the bag path and a report (PNG + Markdown) with the
goal / start / final images and masks.

Perception: ``--perception dreamup3d`` (default, the shipped checkpoint), ``geometric`` (the
classical baseline) or ``oracle`` (the simulator's ground-truth objects). A missing checkpoint is
an error: the demo never falls back to another perception on its own.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

from rearrange_planner.report import ObjectRow, format_table, write_report
from rearrange_planner.tasks import task_for_objects
from workcell.errors import CheckpointError, ConfigError, WorkcellError
from workcell.paths import package_file, package_share


def default_checkpoint() -> Path:
    """The shipped DreamUp3D model, installed in share/dreamup3d_perception (ament index)."""
    return package_share("dreamup3d_perception") / "models" / "dreamup3d_cpu" / "model.pt"


PERCEPTIONS = ("dreamup3d", "geometric", "oracle")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--perception", choices=PERCEPTIONS, default="dreamup3d",
                        help="the planner's perception (default dreamup3d with the shipped checkpoint)")
    parser.add_argument("--checkpoint", default="", help="DreamUp3D checkpoint (default: models/dreamup3d_cpu)")
    parser.add_argument("--objects", type=int, default=3, choices=(2, 3, 4), help="objects in the scene (task)")
    parser.add_argument("--episode", type=int, default=0, help="which held-out scenario of the task (layout seeds)")
    parser.add_argument("--out", default="", help="output directory (default runs/demo_<UTC time>)")
    parser.add_argument("--no-record", action="store_true", help="do not record a bag")
    parser.add_argument("--timeout", type=float, default=540.0, help="seconds allowed for the rearrangement")
    parser.add_argument("--echo", action="store_true", help="also print the nodes' own log lines")


def say(msg: str) -> None:
    print(msg, flush=True)


def check_perception(args: argparse.Namespace) -> str:
    """The checkpoint the demo will use; an error (never a silent fallback) when it is missing."""
    if args.perception != "dreamup3d":
        return ""
    ckpt = Path(args.checkpoint) if args.checkpoint else default_checkpoint()
    if ckpt.is_dir():
        ckpt = ckpt / "model.pt"
    if not ckpt.is_file():
        raise CheckpointError(
            f"the DreamUp3D checkpoint {ckpt} is missing, so the demo cannot run with DreamUp3D perception. "
            "Train it with `workcell train dreamup3d --config cpu ...` (see docs), give one with --checkpoint, "
            "or choose another perception explicitly: `workcell demo --perception geometric` (classical baseline) "
            "or `--perception oracle` (simulator ground truth)")
    return str(ckpt)


def _yaw_error_deg(name: str, goal_q: np.ndarray, final_q: np.ndarray) -> float:
    from sim_bridge.core.catalogue import lookup
    from workcell.geometry import yaw_of_quaternion
    from workcell.records import Symmetry

    if lookup(name).symmetry in (Symmetry.Z, Symmetry.FULL):
        return 0.0
    d = yaw_of_quaternion(final_q) - yaw_of_quaternion(goal_q)
    return abs(math.degrees((d + math.pi / 2) % math.pi - math.pi / 2))  # modulo the box's half turn


def _states(res) -> list:  # noqa: ANN001 (ResetScene.Response) -> list[ObjectState]
    from sim_bridge.core.catalogue import lookup
    from workcell.records import ObjectState
    from workcell.ros.conversions import msg_to_pose

    return [ObjectState(n, c, msg_to_pose(p), np.array([s.x, s.y, s.z]), k + 1, lookup(n).symmetry)
            for k, (n, c, p, s) in enumerate(zip(res.object_ids, res.class_ids, res.poses, res.sizes))]


def choose_layouts(client, task, seed: int):  # noqa: ANN001, ANN201
    """As rearrange_planner.sim.choose_layouts, over ROS: the first graspable start layout, then the
    first graspable goal layout, each among its own replacement seeds. Leaves the simulator in the
    goal layout; returns (goal seed, start seed, goal ResetScene response)."""
    from rearrange_planner.tasks import LAYOUT_ATTEMPTS, layout_graspable

    start_seed = next((s for s in (task.layout_seeds(seed, k)[1] for k in range(LAYOUT_ATTEMPTS))
                       if layout_graspable(_states(client.reset_scene(s, list(task.objects))))), None)
    if start_seed is not None:
        for attempt in range(LAYOUT_ATTEMPTS):
            goal_seed = task.layout_seeds(seed, attempt)[0]
            goal = client.reset_scene(goal_seed, list(task.objects))
            if layout_graspable(_states(goal)):
                return goal_seed, start_seed, goal
    raise WorkcellError(f"no graspable layout pair for episode seed {seed} in {LAYOUT_ATTEMPTS} attempts")


def run(args: argparse.Namespace) -> int:
    ckpt = check_perception(args)
    task = task_for_objects(args.objects)
    seed = task.episode_seed(args.episode)
    stamp = time.strftime("%Y%m%d_%H%M%S", time.gmtime())
    out = Path(args.out) if args.out else Path("runs") / f"demo_{stamp}"
    out.mkdir(parents=True, exist_ok=True)
    bag = out / "bag"
    if bag.exists():
        raise ConfigError(f"{bag} exists already: choose another --out")
    t0 = time.monotonic()
    say("=" * 78)
    say("Rearrangement demo: the robot puts the objects back where a goal image shows them")
    say("(thesis ch. 4.4.3 / Fig. 6.7; simulated Franka Panda, RealSense-like camera)")
    say("=" * 78)
    say(f"perception : {args.perception}" + (f" (checkpoint {ckpt})" if ckpt else ""))
    say(f"task       : {task.name}: {', '.join(task.objects)}")
    say(f"output     : {out}")
    launch_args = {"perception": args.perception, "checkpoint": ckpt, "record": "false" if args.no_record else "true",
                   "output": str(bag), "real_time_factor": "0.0", "rate_hz": "2.0"}
    from rearrange_planner.client import StackClient, init_ros
    from workcell.launch.session import LaunchSession
    from workcell.metrics.rearrangement import TableExtent, rearrangement_errors

    log_lines: list[str] = []

    def note(msg: str) -> None:
        log_lines.append(msg)
        say(msg)

    say("\n[1/6] starting the simulator, the planner and the recorder as separate ROS 2 processes ...")
    launch = package_file("rearrange_planner", "launch", "demo.launch.yaml")
    with LaunchSession(launch, launch_args, echo=args.echo) as session:
        owns = init_ros()
        try:
            with StackClient() as client:
                try:
                    client.wait_ready(300, alive=session.running)
                except WorkcellError as exc:
                    tail = "\n".join(line for line in session.tail(30).splitlines() if "error" in line.lower()
                                     or "Error" in line)
                    raise WorkcellError(f"{exc}\n{tail}") from None
                say(f"      ready after {time.monotonic() - t0:.0f} s "
                    f"(nodes: {', '.join(session.child_pids()) or 'see log'})")
                say("\n[2/6] building the goal scene ...")
                goal_seed, start_seed, goal_layout = choose_layouts(client, task, seed)
                say(f"      layout seeds: goal {goal_seed}, start {start_seed}")
                goal_gt = {n: p for n, p in zip(goal_layout.object_ids, goal_layout.poses)}
                for n, p in goal_gt.items():
                    say(f"      {n:<18} at x {p.position.x:+.3f}  y {p.position.y:+.3f} m")
                goal_snap = client.snapshot()
                say("\n[3/6] capturing the camera frame as the goal image and parsing it with perception ...")
                t_goal = time.monotonic()
                g = client.set_goal()
                from workcell.ros.conversions import stamp_to_ns

                goal_view = client.planner_view(after=t_goal, stamp_ns=stamp_to_ns(g.stamp))
                goal_snap.update(client.frame_at(stamp_to_ns(g.stamp)) or {})  # the image the goal was parsed from
                note(f"      {g.message}")
                say(f"\n[4/6] shuffling: the simulator rebuilds the scene with the same objects in new places "
                    f"(layout seed {start_seed}) ...")
                client.reset_scene(start_seed, list(task.objects))
                start_snap = client.snapshot()
                say("\n[5/6] rearranging: each step re-perceives the scene, matches the objects to the goal by their "
                    "latents,\n      and moves one object with the pick-and-place action (or clears a blocker to the "
                    "table edge)")
                t_run = time.monotonic()
                start_frame: dict = {}

                def on_fb(f) -> None:  # noqa: ANN001
                    if not start_frame:  # the first perception of the run precedes the first feedback
                        v = client.planner_view(after=t_run, first=True, wait_s=0.0)
                        if v["stamp_ns"] is not None:
                            start_frame.update(client.frame_at(v["stamp_ns"], wait_s=0.0) or {"missing": True})
                    if f.phase == "moving":
                        say(f"      step {f.step}/{f.max_steps}: moving object {f.object_id} ...")
                    else:
                        where = f"to its goal ({f.goal_id})" if f.action == "place" else "to a buffer place at the table edge"
                        what = "done" if f.phase == "moved" else f"FAILED ({f.message}); the planner will retry or work around it"
                        note(f"      step {f.step}/{f.max_steps}: {f.action} {f.object_id} {where}: {what} "
                             f"[{f.n_placed}/{f.n_goal} at their goals before this move]")

                try:
                    result = client.rearrange(on_feedback=on_fb, timeout_s=args.timeout, alive=session.stack_running)
                except WorkcellError as exc:  # which process ended, with its exit code, from the launcher's log
                    raise WorkcellError(f"{exc}\n{session.tail(15)}") from None
                time.sleep(0.5)  # the planner's last perception may still be in flight when the result arrives
                start_view = client.planner_view(after=t_run, first=True)
                final_view = client.planner_view(after=t_run)
                final_snap = client.snapshot()
                if final_view["stamp_ns"] is not None:
                    final_snap.update(client.frame_at(final_view["stamp_ns"], wait_s=0.5) or {})
                if start_view["stamp_ns"] is not None and start_frame.get("stamp_ns") == start_view["stamp_ns"]:
                    start_snap.update(start_frame)  # the image of the planner's first perception
                note(f"      planner: {result.status} ({result.message}) after {result.steps} pick-and-place attempts")
        finally:
            say("\n[6/6] stopping the processes (the recorder closes the bag) ...")
            session.stop()
            (out / "launch.log").write_text(session.output + "\n")  # every node's log lines, for a post-mortem
            import rclpy

            if owns and rclpy.ok():
                rclpy.shutdown()
    # --- ground-truth table -----------------------------------------------------------------
    table = TableExtent()
    rows = []
    for n, gp in goal_gt.items():
        f = final_snap["gt"].get(n)
        fxy = np.array([f.pose.position[0], f.pose.position[1], f.pose.position[2]]) if f is not None \
            else np.array([9.0, 9.0, -9.0])
        gxyz = np.array([gp.position.x, gp.position.y, gp.position.z])
        err = float(rearrangement_errors(fxy[None], gxyz[None], table)[0])
        gq = np.array([gp.orientation.x, gp.orientation.y, gp.orientation.z, gp.orientation.w])
        yerr = _yaw_error_deg(n, gq, f.pose.quaternion) if f is not None else 180.0
        on = bool(table.on_table(fxy)[0])
        rows.append(ObjectRow(n, gxyz[:2], fxy[:2], err, yerr, on, on and err <= 0.02 and yerr <= 15.0))
    stages = {
        "goal": {"rgb": goal_snap["rgb"], "mask": goal_view["mask"], "gt_mask": goal_snap["gt_mask"]},
        "start": {"rgb": start_snap["rgb"], "mask": start_view["mask"], "gt_mask": start_snap["gt_mask"]},
        "final": {"rgb": final_snap["rgb"], "mask": final_view["mask"], "gt_mask": final_snap["gt_mask"]},
    }
    meta = {"perception": args.perception, "goal_seed": goal_seed, "start_seed": start_seed, "status": result.status,
            "message": result.message, "steps": result.steps, "tol_cm": 2, "tol_deg": 15,
            "bag": "none (--no-record)" if args.no_record else str(bag), "wall_s": time.monotonic() - t0}
    report = write_report(out, stages, rows, meta, log_lines)
    import json

    (out / "result.json").write_text(json.dumps({
        **{k: (str(v) if isinstance(v, Path) else v) for k, v in meta.items()},
        "objects": [{"name": r.name, "goal_xy": r.goal_xy.tolist(), "final_xy": r.final_xy.tolist(),
                     "distance_m": r.distance_m, "yaw_error_deg": r.yaw_error_deg, "on_table": r.on_table,
                     "success": r.success} for r in rows],
        "mean_distance_m": float(np.mean([r.distance_m for r in rows])),
    }, indent=1))
    say("\nResult per object (ground truth from the simulator; success = within 2 cm and 15 deg of the goal):\n")
    say(format_table(rows))
    mean = float(np.mean([r.distance_m for r in rows]))
    say(f"\nmean final distance to goal: {mean:.3f} m (thesis Table 4.4 metric; APEX {['0.04', '0.06', '0.09'][len(rows) - 2]} m "
        f"on the {len(rows)}-object task)")
    say(f"bag    : {meta['bag']}" + ("" if args.no_record else
        f"\n         (score it offline: python -m rearrange_planner.bag_score {bag}; inspect: workcell bag info {bag})"))
    say(f"report : {report}   (images: {out}/overview.png)")
    say(f"took {time.monotonic() - t0:.0f} s")
    return 0


def main() -> int:  # pragma: no cover - `workcell demo` is the entry point
    parser = argparse.ArgumentParser(prog="rearrange-demo", description=__doc__)
    add_arguments(parser)
    try:
        return run(parser.parse_args())
    except WorkcellError as exc:
        print(f"demo: error: {exc}", file=sys.stderr)
        return 1
