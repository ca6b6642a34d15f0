"""Benchmark: latency and loss of 640x480 RGB-D frames between two processes over DDS.

One publisher process sends rgb8 colour + 16UC1 depth (the camera contract) at ``rate_hz``;
one subscriber process records, per colour frame, receive time - header stamp (the stamp is
taken just before publishing) and counts lost frames. This is repeated per transport:

- ``shm``: the shipped Fast DDS profile (src/workcell/workcell/data/fastdds_shm.xml,
  shared memory only), what every process started by our tools uses;
- ``default``: Fast DDS defaults (UDP + its small shared-memory segment), what a process
  gets with no profile.

Writes ``<out>.json`` and ``<out>.md`` (default benchmarks/results/ros_transport). The two
processes share the CPU with whatever else runs on the machine, so figures are only
comparable within one run.

    workcell bench transport --seconds 8 --rate 30
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from workcell.env import fastdds_profile_path, ros_environment
from workcell.paths import repo_relative

DEFAULT_OUT = Path("benchmarks/results/ros_transport")
TRANSPORTS = ("shm", "default")


def _env_for(transport: str, domain: int) -> dict[str, str]:
    base = {k: v for k, v in os.environ.items() if k not in ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_BUILTIN_TRANSPORTS")}
    if transport == "shm":
        base["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(fastdds_profile_path())
    else:
        base["FASTDDS_BUILTIN_TRANSPORTS"] = "DEFAULT"  # keeps ros_environment() from adding our profile
    env = ros_environment(base)
    env["ROS_DOMAIN_ID"] = str(domain)
    return env


# --- child processes ----------------------------------------------------------------------------
def _publisher(out_path: str, rate_hz: float, seconds: float, width: int, height: int) -> int:
    import rclpy
    from sensor_msgs.msg import Image

    from workcell.ros.conversions import numpy_to_image
    from workcell.ros.qos import reliable_qos

    rclpy.init()
    node = rclpy.create_node("bench_transport_pub")
    pub_c = node.create_publisher(Image, "bench/color", reliable_qos(10))
    pub_d = node.create_publisher(Image, "bench/depth", reliable_qos(10))
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (height, width, 3), dtype=np.uint8)
    depth = rng.integers(300, 3000, (height, width), dtype=np.uint16)
    color_msg = numpy_to_image(rgb, "rgb8", 0, "camera_color_optical_frame")
    depth_msg = numpy_to_image(depth, "16UC1", 0, "camera_color_optical_frame")
    time.sleep(2.0)  # discovery
    period = 1.0 / rate_hz
    t_next = time.monotonic()
    t_end = t_next + seconds
    sent = 0
    while time.monotonic() < t_end:
        stamp = node.get_clock().now().to_msg()
        color_msg.header.stamp = stamp
        depth_msg.header.stamp = stamp
        pub_c.publish(color_msg)
        pub_d.publish(depth_msg)
        sent += 1
        t_next += period
        time.sleep(max(0.0, t_next - time.monotonic()))
    Path(out_path).write_text(json.dumps({"sent": sent}))
    time.sleep(1.0)  # let the last frames arrive
    node.destroy_node()
    rclpy.shutdown()
    return 0


def _subscriber(out_path: str, seconds: float) -> int:
    import rclpy
    from sensor_msgs.msg import Image

    from workcell.ros.conversions import stamp_to_ns
    from workcell.ros.qos import reliable_qos

    rclpy.init()
    node = rclpy.create_node("bench_transport_sub")
    lat: list[float] = []
    n_depth = [0]

    def on_color(msg: Image) -> None:
        lat.append((time.time_ns() - stamp_to_ns(msg.header.stamp)) / 1e6)

    def on_depth(msg: Image) -> None:
        n_depth[0] += 1

    node.create_subscription(Image, "bench/color", on_color, reliable_qos(10))
    node.create_subscription(Image, "bench/depth", on_depth, reliable_qos(10))
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        rclpy.spin_once(node, timeout_sec=0.05)
    Path(out_path).write_text(json.dumps({"latency_ms": lat, "depth_received": n_depth[0]}))
    node.destroy_node()
    rclpy.shutdown()
    return 0


# --- driver ------------------------------------------------------------------------------------------
def measure(transport: str, seconds: float, rate_hz: float, width: int, height: int, domain: int, tmp: Path) -> dict:
    env = _env_for(transport, domain)
    res = tmp / f"sub_{transport}.json"
    me = [sys.executable, "-m", "workcell.ros.bench_transport"]
    sub = subprocess.Popen([*me, "--_child", "sub", "--_out", str(res), "--seconds", str(seconds + 4.0)], env=env)
    time.sleep(0.5)
    pub_res = tmp / f"pub_{transport}.json"
    pub = subprocess.Popen([*me, "--_child", "pub", "--_out", str(pub_res), "--seconds", str(seconds), "--rate", str(rate_hz),
                            "--width", str(width), "--height", str(height)], env=env)
    pub.wait(timeout=seconds + 60)
    sub.wait(timeout=seconds + 60)
    data = json.loads(res.read_text())
    lat = np.array(data["latency_ms"], dtype=float)
    sent = int(json.loads(pub_res.read_text())["sent"])  # fewer than seconds * rate when the CPU is short
    return {
        "transport": transport,
        "profile": repo_relative(fastdds_profile_path()) if transport == "shm" else "Fast DDS defaults",
        "sent": sent,
        "color_received": int(lat.size),
        "depth_received": int(data["depth_received"]),
        "lost_color": max(0, sent - int(lat.size)),
        "lost_depth": max(0, sent - int(data["depth_received"])),
        "latency_ms": {
            "mean": float(lat.mean()) if lat.size else None,
            "p50": float(np.percentile(lat, 50)) if lat.size else None,
            "p95": float(np.percentile(lat, 95)) if lat.size else None,
            "max": float(lat.max()) if lat.size else None,
        },
    }


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seconds", type=float, default=8.0, help="publishing time per transport (default 8)")
    parser.add_argument("--rate", type=float, default=30.0, help="frames per second (default 30)")
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--transports", default=",".join(TRANSPORTS), help="comma list of: shm, default")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output path without suffix")
    parser.add_argument("--_child", choices=("pub", "sub"), help=argparse.SUPPRESS)
    parser.add_argument("--_out", help=argparse.SUPPRESS)


def run(args: argparse.Namespace) -> int:
    import tempfile

    from tqdm import tqdm

    from workcell.errors import ConfigError

    if args._child == "pub":
        return _publisher(args._out, args.rate, args.seconds, args.width, args.height)
    if args._child == "sub":
        return _subscriber(args._out, args.seconds)
    transports = [t.strip() for t in args.transports.split(",") if t.strip()]
    bad = set(transports) - set(TRANSPORTS)
    if bad or not transports:
        raise ConfigError(f"unknown transports {sorted(bad)}; choose from {list(TRANSPORTS)}")
    if args.seconds <= 0 or args.rate <= 0:
        raise ConfigError("--seconds and --rate must be positive")
    domain = 230 + os.getpid() % 2  # outside the ids the test runner hands out (10..229)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for t in tqdm(transports, desc="transports", unit="transport"):
            rows.append(measure(t, args.seconds, args.rate, args.width, args.height, domain, Path(tmp)))
    result = {
        "benchmark": "ros_transport",
        "command": "workcell bench transport " + " ".join(
            f"--{k} {v}" for k, v in (("seconds", args.seconds), ("rate", args.rate), ("transports", ",".join(transports)))),
        "image": f"{args.width}x{args.height} rgb8 + 16UC1, reliable, keep last 10, two processes",
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "load_avg_1min": os.getloadavg()[0]},
        "results": rows,
        "reference": "measured 4-230 ms mean / up to 1.2 s tails with defaults, 3-4 ms / 4-8 ms p95 with a SHM-only profile",
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(result, indent=2))
    lines = [
        "# ROS 2 transport: 640x480 RGB-D between two processes",
        "",
        f"Command: `{result['command']}`; {result['image']}; load average at the end "
        f"{result['machine']['load_avg_1min']:.1f} on {result['machine']['cpus']} CPUs (shared machine).",
        "",
        "| transport | sent | colour received | depth received | mean ms | p50 ms | p95 ms | max ms |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lm = r["latency_ms"]

        def f(v: float | None) -> str:
            return "-" if v is None else f"{v:.1f}"

        lines.append(f"| {r['transport']} | {r['sent']} | {r['color_received']} | {r['depth_received']} | "
                     f"{f(lm['mean'])} | {f(lm['p50'])} | {f(lm['p95'])} | {f(lm['max'])} |")
    lines += ["", f"Reference (../shared/reference/ros2-from-wheels.md): {result['reference']}."]
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(prog="workcell bench transport", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(parser)
    return run(parser.parse_args())


if __name__ == "__main__":
    sys.exit(main())
