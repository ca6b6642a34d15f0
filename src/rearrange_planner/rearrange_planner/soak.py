"""`workcell bench soak`: the whole stack for a long run, its memory, latency, drops and errors over time.

Runs, each in its own process as a user starts them (``workcell run`` / ``workcell record``): the simulated
workcell (sim_bridge, real time), the DreamUp3D and APEX perception nodes on its camera, the recorder (every
topic but the raw images and masks, which would fill the disk at 640x480 x 5 Hz for half an hour), and the
rearrange planner, driven from this process in cycles (a goal layout, set_goal from the camera, a shuffled
start layout, the Rearrange action) for ``--minutes``. Every ``--sample-s`` it reads the resident memory of each
process (psutil); a subscriber here measures the perception latency as receipt time minus the input frame's
stamp (the frame's capture time: stamp to publish plus the DDS hop), and /diagnostics gives the nodes' frame,
drop and rejection counts.

Writes ``--out`` (default benchmarks/results/soak.json), the report beside it (.md) and RSS over time (.png).
The bars: no process dies; the RSS of every process grows less than 5 % over the last 20 minutes (over the
last two thirds of a shorter run); the p99 perception latency is within 2x its median. The report says
which bar is not met and where.

    workcell bench soak --minutes 30
    workcell bench soak --minutes 2 --out /tmp/soak.json
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from workcell.errors import ConfigError, WorkcellError

DEFAULT_OUT = Path("benchmarks/results/soak.json")
GROWTH_WINDOW_S = 20 * 60.0
GROWTH_BAR = 0.05
LATENCY_BAR = 2.0
RECORD_EXCLUDE = r"(image_raw|instance_mask|^/rosout$|^/parameter_events$)"
ERROR_LINE = re.compile(r"\[ERROR\]|Traceback \(most recent call last\)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--minutes", type=float, default=30.0, help="how long the stack runs (default 30)")
    parser.add_argument("--out", default=str(DEFAULT_OUT), help="results JSON; the .md report and .png go beside it")
    parser.add_argument("--sample-s", type=float, default=5.0, help="seconds between memory samples")
    parser.add_argument("--resolution", default="640x480", help="camera resolution of the simulator")
    parser.add_argument("--rate-hz", type=float, default=5.0, help="camera frame rate")
    parser.add_argument(
        "--planner-perception",
        default="geometric",
        help="the planner's in-process perception (a workcell.pipelines name or oracle)",
    )
    parser.add_argument("--work-dir", default="", help="logs and bag of the run (default: a temporary directory)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _processes(work: Path, args: argparse.Namespace) -> dict[str, list[str]]:
    from workcell.paths import package_share

    bin_ = Path(sys.executable).parent / "workcell"

    def config(pkg: str, name: str) -> list[str]:
        for base in (Path("ros_ws/config"), package_share(pkg) / "config"):
            if (base / name).is_file():
                return ["--params-file", str(base / name)]
        return []

    def node(pkg: str, exe: str, cfg: str, **params: object) -> list[str]:
        argv = [str(bin_), "run", pkg, exe, "--ros-args", *config(pkg, cfg)]
        for k, v in params.items():
            argv += ["-p", f"{k}:={v}"]
        return argv

    return {
        "sim_bridge": node(
            "sim_bridge",
            "sim_bridge",
            "sim_bridge.yaml",
            resolution=args.resolution,
            rate_hz=float(args.rate_hz),
            real_time_factor=1.0,
        ),
        "dreamup3d_perception": node("dreamup3d_perception", "dreamup3d_perception", "dreamup3d.yaml"),
        "apex_tracker": node("apex_tracker", "apex_tracker", "apex.yaml"),
        "rearrange_planner": node(
            "rearrange_planner", "rearrange_planner", "rearrange_planner.yaml", perception=args.planner_perception
        ),
        "recorder": [
            str(bin_),
            "record",
            "-o",
            str(work / "bag"),
            "--all",
            "--exclude",
            RECORD_EXCLUDE,
            "--zstd",
            "--stats-period",
            "60",
        ],
    }


class _Watch:
    """The soak's own rclpy node: perception latencies and /diagnostics of every node."""

    def __init__(self) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions
        from vision_msgs.msg import Detection2DArray, Detection3DArray

        from workcell import constants as C
        from workcell.ros.conversions import stamp_to_ns
        from workcell.ros.qos import reliable_qos, sensor_qos

        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("soak_watch", context=self.context)
        self.lock = threading.Lock()
        self.latency: dict[str, list[tuple[float, float]]] = {"dreamup3d": [], "apex": []}
        self.diag: dict[str, dict[str, str]] = {}
        self.diag_errors: dict[str, int] = {}

        def lat(name: str):  # noqa: ANN202
            def cb(msg) -> None:  # noqa: ANN001
                now = time.time_ns()
                with self.lock:
                    self.latency[name].append((time.monotonic(), (now - stamp_to_ns(msg.header.stamp)) / 1e9))

            return cb

        self.node.create_subscription(Detection3DArray, C.TOPIC_PERCEPTION_OBJECTS, lat("dreamup3d"), sensor_qos())
        self.node.create_subscription(Detection2DArray, C.TOPIC_APEX_DETECTIONS, lat("apex"), sensor_qos())

        def on_diag(msg) -> None:  # noqa: ANN001
            with self.lock:
                for s in msg.status:
                    self.diag[s.name] = {kv.key: kv.value for kv in s.values} | {"_message": s.message}
                    if ord(s.level) == 2:
                        self.diag_errors[s.name] = self.diag_errors.get(s.name, 0) + 1

        self.node.create_subscription(DiagnosticArray, C.TOPIC_DIAGNOSTICS, on_diag, reliable_qos(50))
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            try:
                self.executor.spin_once(timeout_sec=0.1)
            except Exception:  # noqa: BLE001 - shutting down
                if self._stop.is_set():
                    return
                raise

    def close(self) -> None:
        import rclpy

        self._stop.set()
        self.thread.join(5)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def _cycles(stop: threading.Event, alive, log: list[dict]) -> None:  # noqa: ANN001
    """Rearrangement cycles until ``stop``: goal layout, set_goal, shuffled start, Rearrange."""
    from rearrange_planner.client import StackClient
    from rearrange_planner.demo import choose_layouts
    from rearrange_planner.tasks import get_task

    task = get_task("two_objects")
    with StackClient("soak_planner_client") as client:
        client.wait_ready(600, alive=alive)
        k = 0
        while not stop.is_set():
            t0 = time.monotonic()
            entry: dict = {"cycle": k, "start_s": t0}
            try:
                _, start_seed, _ = choose_layouts(client, task, task.episode_seed(k))
                client.set_goal(timeout_s=120)
                client.reset_scene(start_seed, list(task.objects))
                res = client.rearrange(timeout_s=900, alive=alive)
                entry.update(status=res.status, success=bool(res.success), steps=int(res.steps))
            except WorkcellError as exc:
                entry.update(status="error", success=False, error=str(exc))
                if not alive():
                    log.append(entry | {"duration_s": time.monotonic() - t0})
                    return
            log.append(entry | {"duration_s": time.monotonic() - t0})
            k += 1


def _percentiles(values: list[float]) -> dict[str, float]:
    if not values:
        return {"n": 0, "p50_s": math.nan, "p90_s": math.nan, "p99_s": math.nan, "max_s": math.nan}
    a = np.asarray(values, float)
    return {
        "n": int(a.size),
        "p50_s": float(np.percentile(a, 50)),
        "p90_s": float(np.percentile(a, 90)),
        "p99_s": float(np.percentile(a, 99)),
        "max_s": float(a.max()),
    }


def growth(series: list[tuple[float, float]], window_s: float) -> dict[str, float]:
    """RSS growth over the last ``window_s`` of ``series`` [(t, bytes)]: the median of the window's first minute
    (or first tenth, when shorter) against the median of its last."""
    if len(series) < 4:
        return {"window_s": 0.0, "start_mb": math.nan, "end_mb": math.nan, "growth": math.nan}
    t = np.array([s[0] for s in series])
    v = np.array([s[1] for s in series], float)
    t_end = t[-1]
    t_start = max(t[0], t_end - window_s)
    edge = min(60.0, (t_end - t_start) / 10)
    first = v[(t >= t_start) & (t <= t_start + edge)]
    last = v[t >= t_end - edge]
    start, end = float(np.median(first)), float(np.median(last))
    return {
        "window_s": float(t_end - t_start),
        "start_mb": start / 1e6,
        "end_mb": end / 1e6,
        "growth": (end - start) / start if start else math.nan,
    }


def run(args: argparse.Namespace) -> int:
    if args.minutes <= 0:
        raise ConfigError(f"--minutes must be > 0, got {args.minutes}")
    if args.sample_s <= 0:
        raise ConfigError(f"--sample-s must be > 0, got {args.sample_s}")
    import psutil
    from tqdm import tqdm

    from workcell.env import apply_ros_environment, ros_environment

    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    work = Path(args.work_dir) if args.work_dir else Path(tempfile.mkdtemp(prefix="soak_"))
    work.mkdir(parents=True, exist_ok=True)
    if (work / "bag").exists():
        raise ConfigError(f"{work / 'bag'} exists already: choose another --work-dir")
    apply_ros_environment()
    env = ros_environment()
    procs: dict[str, subprocess.Popen] = {}
    logs: dict[str, Path] = {}
    for name, argv in _processes(work, args).items():
        logs[name] = work / f"{name}.log"
        procs[name] = subprocess.Popen(argv, stdout=open(logs[name], "wb"), stderr=subprocess.STDOUT, env=env)  # noqa: SIM115
    handles = {n: psutil.Process(p.pid) for n, p in procs.items()}
    handles["soak (client + watch)"] = psutil.Process(os.getpid())
    rss: dict[str, list[tuple[float, float]]] = {n: [] for n in handles}
    died: dict[str, dict] = {}
    cycles: list[dict] = []
    stop = threading.Event()
    t_stop = math.inf
    log_bytes: dict[str, int] = {}

    def alive() -> bool:
        return all(p.poll() is None for p in procs.values())

    watch = None
    t_start = time.monotonic()
    # Ctrl-C / SIGTERM end the soak early, with its results up to then (rclpy's own handlers would only shut
    # the contexts down and leave the sampling loop running)
    interrupted = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: interrupted.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        import rclpy
        from rclpy.signals import SignalHandlerOptions

        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        watch = _Watch()
        driver = threading.Thread(target=_cycles, args=(stop, alive, cycles), daemon=True)
        driver.start()
        duration = args.minutes * 60.0
        bar = tqdm(total=int(duration), unit="s", desc="soak", disable=args.no_progress, file=sys.stderr)
        while (elapsed := time.monotonic() - t_start) < duration and not interrupted.is_set():
            for name, h in handles.items():
                if name in procs and procs[name].poll() is not None:
                    died.setdefault(name, {"at_s": elapsed, "exit_code": procs[name].returncode})
                    continue
                try:
                    rss[name].append((elapsed, float(h.memory_info().rss)))
                except psutil.Error:
                    pass
            bar.n = int(elapsed)
            bar.set_postfix(cycles=len(cycles), died=len(died))
            interrupted.wait(args.sample_s)
        bar.close()
    finally:
        # what the logs hold up to here is the soak's; the shutdown that follows (SIGINT in mid-motion) is not
        t_stop = time.monotonic()
        log_bytes = {n: path.stat().st_size if path.exists() else 0 for n, path in logs.items()}
        stop.set()
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in procs.values():
            try:
                p.wait(60)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(10)
        if watch is not None:
            watch.close()
        import rclpy

        if rclpy.ok():
            rclpy.shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    total_s = t_stop - t_start  # the soak itself, without the shutdown after it
    window = min(GROWTH_WINDOW_S, total_s * 2 / 3)
    for c in cycles:
        if c["start_s"] + c["duration_s"] >= t_stop - 1.0 and c.get("status") == "error":
            c["status"] = "interrupted"  # by the end of the soak, not a failure
    results = _results(args, work, logs, log_bytes, rss, died, cycles, watch, window, total_s)
    out.write_text(json.dumps(results, indent=2, allow_nan=True) + "\n", encoding="utf-8")
    _write_markdown(results, out.with_suffix(".md"))
    _plot(rss, out.with_suffix(".png"), window, total_s)
    print(f"wrote {out}, {out.with_suffix('.md')}, {out.with_suffix('.png')} (logs and bag in {work})")
    return 0


def _results(args, work, logs, log_bytes, rss, died, cycles, watch, window, total_s) -> dict:  # noqa: ANN001
    lat = {}
    if watch is not None:
        with watch.lock:
            for name, series in watch.latency.items():
                lat[name] = _percentiles([v for _, v in series])
            diag = dict(watch.diag)
            diag_errors = dict(watch.diag_errors)
    else:
        diag, diag_errors = {}, {}
    nodes = {}
    for status, values in diag.items():
        if any(k in status for k in ("dreamup3d", "apex", "sim_bridge", "rearrange_planner")):
            nodes[status] = {k: values.get(k) for k in ("frames in", "frames out", "dropped", "rejected")}
    error_lines = {}
    for name, path in logs.items():
        with open(path, "rb") as f:
            text = f.read(log_bytes[name]).decode(errors="replace")
        error_lines[name] = [ln for ln in text.splitlines() if ERROR_LINE.search(ln)][:20]
    recorder_tail = [
        ln
        for ln in (logs["recorder"].read_text(errors="replace").splitlines() if logs["recorder"].exists() else [])
        if "closed" in ln
    ][-1:]
    mem = {name: growth(series, window) | {"samples": len(series)} for name, series in rss.items()}
    bars = {
        "no process died": {"met": not died, "where": sorted(died)},
        f"RSS growth < {GROWTH_BAR:.0%} over the last {window / 60:.0f} min": {
            "met": all(m["growth"] < GROWTH_BAR for m in mem.values() if not math.isnan(m["growth"])),
            "where": sorted(n for n, m in mem.items() if not math.isnan(m["growth"]) and m["growth"] >= GROWTH_BAR),
        },
        f"p99 latency <= {LATENCY_BAR:g}x median": {
            "met": all(v["p99_s"] <= LATENCY_BAR * v["p50_s"] for v in lat.values() if v["n"]),
            "where": sorted(n for n, v in lat.items() if v["n"] and v["p99_s"] > LATENCY_BAR * v["p50_s"]),
        },
    }
    return {
        "command": f"workcell bench soak --minutes {args.minutes:g}"
        + ("" if args.out == str(DEFAULT_OUT) else f" --out {args.out}"),
        "minutes": args.minutes,
        "ran_s": total_s,
        "growth_window_s": window,
        "setup": {
            "resolution": args.resolution,
            "rate_hz": args.rate_hz,
            "planner_perception": args.planner_perception,
            "recorded": f"every topic but {RECORD_EXCLUDE}",
            "sample_s": args.sample_s,
        },
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "load_average_end": list(os.getloadavg())},
        "memory": mem,
        "rss_series": {n: [(round(t, 1), int(v)) for t, v in s] for n, s in rss.items()},
        "latency": lat,
        "nodes": nodes,
        "diagnostics_error_statuses": diag_errors,
        "died": died,
        "error_lines": error_lines,
        "recorder": recorder_tail[0] if recorder_tail else "",
        "cycles": {
            "n": len(cycles),
            "succeeded": sum(1 for c in cycles if c.get("success")),
            "errors": [c.get("error", "") for c in cycles if c.get("status") == "error"][:20],
            "statuses": sorted({c.get("status", "") for c in cycles}),
        },
        "bars": bars,
        "work_dir": str(work),
    }


def _write_markdown(r: dict, path: Path) -> None:
    lines = [
        f"# Soak: the whole stack for {r['ran_s'] / 60:.1f} minutes",
        "",
        f"Command: `{r['command']}`. Simulator {r['setup']['resolution']} at {r['setup']['rate_hz']:g} Hz "
        f"(real time), DreamUp3D and APEX nodes on its camera, the planner ({r['setup']['planner_perception']}) "
        f"in rearrangement cycles, the recorder ({r['setup']['recorded']}).",
        f"Machine: {r['machine']['cpus']} CPUs, load average at the end {r['machine']['load_average_end']}.",
        "",
        "## Bars",
        "",
        "| bar | met | where not |",
        "|---|---|---|",
    ]
    for name, b in r["bars"].items():
        lines.append(f"| {name} | {'yes' if b['met'] else 'NO'} | {', '.join(b['where']) or '-'} |")
    lines += [
        "",
        f"## Resident memory (growth over the last {r['growth_window_s'] / 60:.1f} min)",
        "",
        "| process | start MB | end MB | growth | samples |",
        "|---|---|---|---|---|",
    ]
    for name, m in r["memory"].items():
        lines.append(
            f"| {name} | {m['start_mb']:.0f} | {m['end_mb']:.0f} | {m['growth'] * 100:+.1f} % | {m['samples']} |"
        )
    lines += [
        "",
        "## Perception latency (input frame stamp to receipt here)",
        "",
        "| node | outputs | p50 ms | p90 ms | p99 ms | max ms | p99 / p50 |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, v in r["latency"].items():
        ratio = v["p99_s"] / v["p50_s"] if v["n"] else math.nan
        lines.append(
            f"| {name} | {v['n']} | {v['p50_s'] * 1e3:.0f} | {v['p90_s'] * 1e3:.0f} | {v['p99_s'] * 1e3:.0f} | "
            f"{v['max_s'] * 1e3:.0f} | {ratio:.2f} |"
        )
    lines += [
        "",
        "## Frames, drops and errors",
        "",
        "| node (/diagnostics) | frames in | frames out | dropped | rejected |",
        "|---|---|---|---|---|",
    ]
    for name, v in r["nodes"].items():
        lines.append(f"| {name} | {v['frames in']} | {v['frames out']} | {v['dropped']} | {v['rejected']} |")
    c = r["cycles"]
    lines += [
        "",
        f"Planner cycles: {c['n']}, succeeded {c['succeeded']} (statuses: {', '.join(c['statuses']) or '-'}); "
        f"cycle errors: {len(c['errors'])}.",
        f"Recorder: {r['recorder'] or '(no closing line)'}.",
        "Processes that died: "
        + (", ".join(f"{n} at {d['at_s']:.0f} s (exit {d['exit_code']})" for n, d in r["died"].items()) or "none")
        + ".",
        "ERROR lines in the logs until the stop (the shutdown after it is not counted): "
        + (", ".join(f"{n} {len(v)}" for n, v in r["error_lines"].items() if v) or "none")
        + "; /diagnostics ERROR statuses: "
        + (", ".join(f"{n} {k}" for n, k in r["diagnostics_error_statuses"].items()) or "none")
        + ".",
        "",
    ]
    for name, errs in r["error_lines"].items():
        for e in errs[:3]:
            lines.append(f"- {name}: `{e.strip()[:200]}`")
    for e in c["errors"][:5]:
        lines.append(f"- cycle error: `{e[:200]}`")
    lines += ["", f"RSS over time: {path.with_suffix('.png').name}.", ""]
    path.write_text("\n".join(lines), encoding="utf-8")


def _plot(rss: dict[str, list[tuple[float, float]]], path: Path, window: float, total_s: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 4.5))
    for name, series in rss.items():
        if series:
            ax.plot([t / 60 for t, _ in series], [v / 1e6 for _, v in series], label=name)
    ax.axvspan((total_s - window) / 60, total_s / 60, color="0.9", zorder=0, label="growth window")
    ax.set_xlabel("minutes")
    ax.set_ylabel("RSS (MB)")
    ax.set_title("Resident memory per process during the soak")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
