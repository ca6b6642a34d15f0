"""Recorder throughput: 640x480 RGB-D at 30 Hz for 60 s, publisher and recorder in two processes.

A synthetic camera (colour rgb8 + aligned depth 16UC1 + both camera_infos, detections at
10 Hz, tf_static; deterministic pixel noise so compression is not flattered) publishes
with the contract's sensor QoS (best effort) or --reliable; ``workcell record`` records
it. Figures: messages published vs received vs written per topic, drops, MB/s written,
recorder CPU, DDS latency (source -> receive timestamps), gaps (``workcell bag info``).
The bag is read back with rosbags (not the library that wrote it) to count what is in it.
Writes benchmarks/results/record_throughput.json and .md.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from workcell.constants import (
    TOPIC_COLOR_IMAGE,
    TOPIC_COLOR_INFO,
    TOPIC_DEPTH_IMAGE,
    TOPIC_DEPTH_INFO,
    TOPIC_GT_OBJECTS,
    TOPIC_TF_STATIC,
)
from workcell.paths import repo_relative

TOPICS = (TOPIC_COLOR_IMAGE, TOPIC_DEPTH_IMAGE, TOPIC_COLOR_INFO, TOPIC_DEPTH_INFO, TOPIC_GT_OBJECTS, TOPIC_TF_STATIC)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--duration", type=float, default=60.0, help="seconds of publishing")
    parser.add_argument("--rate", type=float, default=30.0, help="frames per second")
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--zstd", action="store_true", help="record with zstd chunk compression")
    parser.add_argument("--reliable", action="store_true", help="publish images reliable (default: sensor QoS)")
    parser.add_argument("--no-noise", action="store_true", help="flat synthetic images (compress unrealistically)")
    parser.add_argument("--bag-dir", default="", help="where to write the bag (default: a temporary directory)")
    parser.add_argument("--keep-bag", action="store_true", help="keep the bag afterwards")
    parser.add_argument("--shm-segment-mb", type=int, default=0,
                        help="run both processes with a copy of the shipped Fast DDS profile whose shared-memory "
                             "segment has this size (default: the profile as shipped, 8 MB)")
    parser.add_argument("--results", default="benchmarks/results", help="directory for the figures")
    parser.add_argument("--name", default="record_throughput", help="file name of the figures (.json, .md)")


def _spawn(args: list[str], log: Path, env: dict[str, str]) -> subprocess.Popen:
    return subprocess.Popen(args, stdout=open(log, "w"), stderr=subprocess.STDOUT, env=env)  # noqa: SIM115


def _profile_with_segment(work: Path, megabytes: int) -> Path:
    """A copy of the shipped shared-memory profile with another segment size."""
    import re

    from workcell.env import fastdds_profile_path

    text = fastdds_profile_path().read_text(encoding="utf-8")
    text, n = re.subn(r"<segment_size>\d+</segment_size>", f"<segment_size>{megabytes * 1024 * 1024}</segment_size>",
                      text)
    if n != 1:
        raise RuntimeError("the shipped Fast DDS profile has no single <segment_size> to change")
    path = work / f"fastdds_shm_{megabytes}mb.xml"
    path.write_text(text, encoding="utf-8")
    return path


def _wait_rusage(proc: subprocess.Popen, timeout: float) -> tuple[int, float]:
    """Wait for a child, returning (exit code, user+system CPU seconds)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
        if pid:
            proc.returncode = os.waitstatus_to_exitcode(status)
            return proc.returncode, usage.ru_utime + usage.ru_stime
        time.sleep(0.05)
    proc.kill()
    _, status, usage = os.wait4(proc.pid, 0)
    return -9, usage.ru_utime + usage.ru_stime


def writer_capacity(width: int, height: int, seconds: float, compression: str, work: Path) -> float:
    """MB/s the BagWriter alone sustains (in-process, no DDS) with noisy RGB-D frames."""
    from dataclasses import replace

    from rclpy.serialization import serialize_message

    from workcell.bags.synthetic import SyntheticConfig
    from workcell.bags.synthetic_publisher import frame_messages
    from workcell.bags.writer import BagWriter, BagWriterConfig, TopicInfo

    cfg = replace(SyntheticConfig(), width=width, height_px=height, noise=True)
    frames = [{t: serialize_message(m) for t, m in frame_messages(cfg, i, det_every=0).items()} for i in range(16)]
    path = work / f"capacity_{compression}"
    shutil.rmtree(path, ignore_errors=True)
    types = {TOPIC_COLOR_IMAGE: "sensor_msgs/msg/Image", TOPIC_DEPTH_IMAGE: "sensor_msgs/msg/Image",
             TOPIC_COLOR_INFO: "sensor_msgs/msg/CameraInfo", TOPIC_DEPTH_INFO: "sensor_msgs/msg/CameraInfo"}
    n_bytes, i = 0, 0
    t0 = time.perf_counter()
    with BagWriter(path, BagWriterConfig(compression=compression)) as bag:
        for t, ty in types.items():
            bag.add_topic(TopicInfo(t, ty))
        while time.perf_counter() - t0 < seconds:
            for t, data in frames[i % len(frames)].items():
                bag.write(t, data, time.time_ns())
                n_bytes += len(data)
            i += 1
    elapsed = time.perf_counter() - t0
    shutil.rmtree(path, ignore_errors=True)
    return n_bytes / 1e6 / elapsed


def run(args: argparse.Namespace) -> int:
    from rosbags.rosbag2 import Reader
    from tqdm import tqdm

    from workcell.bags.info import bag_stats
    from workcell.env import ros_environment

    bin_dir = Path(sys.executable).parent
    work = Path(args.bag_dir) if args.bag_dir else Path(tempfile.mkdtemp(prefix="bench_record_"))
    work.mkdir(parents=True, exist_ok=True)
    bag = work / "bench_bag"
    if bag.exists():
        shutil.rmtree(bag)
    status = work / "status.json"
    frames = int(round(args.duration * args.rate))
    rec_cmd = [str(bin_dir / "workcell"), "record", "-o", str(bag), *TOPICS, "--status-file", str(status),
               "--stats-period", "10"] + (["--zstd"] if args.zstd else [])
    pub_cmd = [str(bin_dir / "python"), "-m", "workcell.bags.synthetic_publisher", "--frames", str(frames),
               "--rate", str(args.rate), "--width", str(args.width), "--height", str(args.height),
               "--wait-subscribers", "60"] + ([] if args.no_noise else ["--noise"]) + (
               ["--reliable"] if args.reliable else [])
    print(f"[bench record] {frames} frames of {args.width}x{args.height} at {args.rate:g} Hz "
          f"({'reliable' if args.reliable else 'sensor QoS'}{', zstd' if args.zstd else ''}) -> {bag}")
    env = ros_environment()
    if args.shm_segment_mb:
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(_profile_with_segment(work, args.shm_segment_mb))
    rec = _spawn(rec_cmd, work / "recorder.log", env)
    pub = _spawn(pub_cmd, work / "publisher.log", env)
    t_start = time.monotonic()
    with tqdm(total=frames, unit="frame", desc="publishing", disable=None) as bar:
        while pub.poll() is None:
            time.sleep(0.5)
            if status.exists():
                try:
                    n = json.loads(status.read_text())["written"].get(TOPIC_COLOR_IMAGE, 0)
                    bar.update(n - bar.n)
                except (ValueError, KeyError):
                    pass
            if time.monotonic() - t_start > args.duration + 180:
                pub.kill()
    wall = time.monotonic() - t_start
    pub_out = (work / "publisher.log").read_text().strip().splitlines()
    pub_summary = json.loads(pub_out[-1]) if pub_out and pub_out[-1].startswith("{") else {}
    published = pub_summary.get("published", {})
    time.sleep(1.0)  # the last messages on their way
    rec.send_signal(signal.SIGINT)
    rec_rc, rec_cpu = _wait_rusage(rec, 120)
    final = json.loads(status.read_text()) if status.exists() else {}

    # read back with rosbags: what is in the bag
    in_bag: dict[str, int] = dict.fromkeys(TOPICS, 0)
    latencies: list[int] = []
    with Reader(bag) as reader:
        for c, _t, _raw in reader.messages():
            in_bag[c.topic] = in_bag.get(c.topic, 0) + 1
    # latency from the MCAP publish (source) and log (receive) times
    from mcap.reader import make_reader

    with open(next(bag.glob("*.mcap")), "rb") as f:
        for _, _ch, m in make_reader(f).iter_messages(topics=[TOPIC_COLOR_IMAGE]):
            latencies.append(m.log_time - m.publish_time)
    stats = bag_stats(bag)
    capacity = {c: writer_capacity(args.width, args.height, 3.0, c, work) for c in ("none", "zstd")}
    colour = next(t for t in stats.topics if t.name == TOPIC_COLOR_IMAGE)
    span = stats.duration_s
    bytes_written = final.get("bytes_written", 0)
    file_size = sum(p.stat().st_size for p in bag.glob("*.mcap"))
    lat = np.asarray(latencies, dtype=np.float64) * 1e-6
    result = {
        "benchmark": "record_throughput",
        "command": "workcell bench record " + " ".join(sys.argv[3:]),
        "config": {"width": args.width, "height": args.height, "rate_hz": args.rate, "duration_s": args.duration,
                   "qos": "reliable" if args.reliable else "sensor (best effort, keep last 5)",
                   "compression": "zstd" if args.zstd else "none", "noise": not args.no_noise},
        "published": published,
        "received_by_recorder": final.get("received", {}),
        "written_by_recorder": final.get("written", {}),
        "in_bag_read_by_rosbags": in_bag,
        "drops": {t: int(published.get(t, 0)) - int(in_bag.get(t, 0)) for t in published},
        "drops_total": int(sum(published.values()) - sum(in_bag.get(t, 0) for t in published)),
        "dropped_in_recorder_queue": final.get("dropped_total", 0),
        "recorded_span_s": span,
        "payload_MB": bytes_written / 1e6,
        "payload_MB_per_s": bytes_written / 1e6 / span if span > 0 else 0.0,
        "file_MB": file_size / 1e6,
        "file_MB_per_s": file_size / 1e6 / span if span > 0 else 0.0,
        "publisher_rate_hz": pub_summary.get("rate_hz", 0.0),
        "colour_rate_hz": colour.frequency_hz,
        "colour_gaps_over_1.5x_median": colour.gaps,
        "colour_max_gap_ms": colour.max_gap_s * 1e3,
        "latency_ms": {"p50": float(np.percentile(lat, 50)) if lat.size else None,
                       "p95": float(np.percentile(lat, 95)) if lat.size else None,
                       "max": float(lat.max()) if lat.size else None},
        "writer_capacity_MB_per_s": capacity,
        "recorder_cpu_s": rec_cpu,
        "recorder_cpu_percent_of_one_core": 100.0 * rec_cpu / wall if wall > 0 else 0.0,
        "recorder_exit_code": rec_rc,
        "fastdds_profile": repo_relative(env["FASTRTPS_DEFAULT_PROFILES_FILE"]) if env.get("FASTRTPS_DEFAULT_PROFILES_FILE") else "",
        "shm_segment_mb": args.shm_segment_mb or "as shipped",
        "niceness": os.nice(0),
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version(),
                    "load_average_at_end": os.getloadavg()},
        "wall_s": wall,
        "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    out = Path(args.results)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{args.name}.json").write_text(json.dumps(result, indent=2) + "\n")
    (out / f"{args.name}.md").write_text(_markdown(result))
    print(_markdown(result))
    if not args.keep_bag:
        shutil.rmtree(bag, ignore_errors=True)
    return 0 if rec_rc == 0 else 1


def _markdown(r: dict) -> str:
    c = r["config"]
    lines = [
        f"# Recorder throughput ({r['time_utc']})",
        "",
        f"`{r['command'].strip()}`: {c['width']}x{c['height']} RGB-D at {c['rate_hz']:g} Hz for {c['duration_s']:g} s, "
        f"QoS {c['qos']}, compression {c['compression']}; publisher and recorder in separate processes "
        f"on {r['machine']['cpus']} CPUs shared with other work (load average at the end "
        f"{r['machine']['load_average_at_end'][0]:.1f}; niceness {r['niceness']}; Fast DDS profile "
        f"`{Path(r['fastdds_profile']).name or 'default'}`).",
        "",
        "| topic | published | received | written | in bag (rosbags) | dropped |",
        "|---|---|---|---|---|---|",
    ]
    for t in r["published"]:
        lines.append(f"| `{t}` | {r['published'][t]} | {r['received_by_recorder'].get(t, 0)} | "
                     f"{r['written_by_recorder'].get(t, 0)} | {r['in_bag_read_by_rosbags'].get(t, 0)} | "
                     f"{r['drops'][t]} |")
    lat = r["latency_ms"]
    lines += [
        "",
        f"- drops in total: **{r['drops_total']}** (of which in the recorder's queue: {r['dropped_in_recorder_queue']})",
        f"- written: {r['payload_MB']:.0f} MB of messages in {r['recorded_span_s']:.1f} s = "
        f"**{r['payload_MB_per_s']:.1f} MB/s** (file {r['file_MB']:.0f} MB, {r['file_MB_per_s']:.1f} MB/s)",
        f"- publisher's achieved frame rate {r['publisher_rate_hz']:.2f} Hz; colour rate in the bag"
        f" {r['colour_rate_hz']:.2f} Hz, gaps > 1.5x median: {r['colour_gaps_over_1.5x_median']},"
        f" largest {r['colour_max_gap_ms']:.0f} ms",
        f"- DDS latency (source -> received) colour: p50 {lat['p50']:.1f} ms, p95 {lat['p95']:.1f} ms, "
        f"max {lat['max']:.1f} ms" if lat["p50"] is not None else "- latency: n/a",
        f"- recorder CPU: {r['recorder_cpu_s']:.1f} s = {r['recorder_cpu_percent_of_one_core']:.0f}% of one core",
        f"- BagWriter alone (in-process, no DDS, same frames): {r['writer_capacity_MB_per_s']['none']:.0f} MB/s "
        f"uncompressed, {r['writer_capacity_MB_per_s']['zstd']:.0f} MB/s zstd "
        f"(the stream needs {c['width'] * c['height'] * 5 * c['rate_hz'] / 1e6:.0f} MB/s)",
        "",
    ]
    return "\n".join(lines)
