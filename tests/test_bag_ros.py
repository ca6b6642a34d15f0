"""Recorder and player over real DDS, in separate processes.

A synthetic camera publisher (images, camera_info, detections, tf_static) runs in one
process, ``workcell record`` in another; the bag is read back with rosbags (a library we
do not write with) and every message is compared with what the publisher sent. Then the
recorder is SIGKILLed mid-recording and ``workcell bag recover`` must give back all but
the chunk being written. Finally ``workcell play`` publishes a bag into a recorder.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from workcell.bags.canonical import CdrCanonicaliser
from workcell.bags.qos_yaml import latched_qos_dict, make_qos, sensor_qos_dict
from workcell.bags.synthetic import SyntheticConfig, stamp_ns
from workcell.bags.synthetic_publisher import frame_messages, static_tf
from workcell.bags.writer import BagWriter, TopicInfo
from workcell.constants import (
    TOPIC_CLOCK,
    TOPIC_COLOR_IMAGE,
    TOPIC_COLOR_INFO,
    TOPIC_DEPTH_IMAGE,
    TOPIC_DEPTH_INFO,
    TOPIC_GT_OBJECTS,
    TOPIC_TF_STATIC,
)
from workcell.env import ros_environment

pytestmark = pytest.mark.ros

BIN = Path(sys.executable).parent
W, H, RATE = 320, 240, 30.0
CFG = replace(SyntheticConfig(), width=W, height_px=H, rate_hz=RATE)
CAMERA = (TOPIC_COLOR_IMAGE, TOPIC_DEPTH_IMAGE, TOPIC_COLOR_INFO, TOPIC_DEPTH_INFO)
EXCLUDE = r"^/(rosout|parameter_events)$"


def start(args: list[str], log: Path) -> subprocess.Popen:
    return subprocess.Popen(args, stdout=open(log, "w"), stderr=subprocess.STDOUT, env=ros_environment())  # noqa: SIM115


def stop(proc: subprocess.Popen, sig: int = signal.SIGINT, timeout: float = 30) -> int:
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        return proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.wait(10)


def publisher_cmd(frames: int, log: Path) -> list[str]:
    return [str(BIN / "python"), "-m", "workcell.bags.synthetic_publisher", "--frames", str(frames),
            "--rate", str(RATE), "--width", str(W), "--height", str(H), "--reliable", "--log", str(log),
            "--wait-subscribers", "30"]


def read_with_rosbags(bag: Path) -> tuple[dict, list]:
    """(connections by topic, [(topic, log time, rosbags-reserialised CDR, raw)]) via rosbags."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        conns = {c.topic: c for c in reader.connections}
        out = []
        for c, t, raw in reader.messages():
            decoded = reader.deserialize(raw, c.msgtype)  # rosbags' decoder, types from the bag's schemas
            out.append((c.topic, t, bytes(reader.typestore.serialize_cdr(decoded, c.msgtype)), bytes(raw)))
    return conns, out


def expected_message(topic: str, raw: bytes, types: dict[str, type]) -> object:
    """What the synthetic publisher sent, rebuilt from the frame index of the stamp."""
    if topic == TOPIC_TF_STATIC:
        return static_tf(CFG)
    msg = deserialize_message(raw, types[topic])
    t = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
    i = int(round((t - CFG.start_ns) * RATE / 1e9))
    assert stamp_ns(CFG, i) == t
    return frame_messages(CFG, i)[topic]


def msg_types() -> dict[str, type]:
    from sensor_msgs.msg import CameraInfo, Image
    from tf2_msgs.msg import TFMessage
    from vision_msgs.msg import Detection3DArray

    return {TOPIC_COLOR_IMAGE: Image, TOPIC_DEPTH_IMAGE: Image, TOPIC_COLOR_INFO: CameraInfo,
            TOPIC_DEPTH_INFO: CameraInfo, TOPIC_GT_OBJECTS: Detection3DArray, TOPIC_TF_STATIC: TFMessage}


def assert_all_equal(messages: list, canon: CdrCanonicaliser, types: dict[str, type]) -> None:
    """Every message, decoded by rosbags and encoded again, equals what was published."""
    for topic, _, rosbags_cdr, raw in messages:
        exp = expected_message(topic, raw, types)
        assert rosbags_cdr == canon.canonical(serialize_message(exp), exp.__class__.__module__.split(".")[0]
                                              + "/msg/" + exp.__class__.__name__), topic
        assert deserialize_message(raw, types[topic]) == exp, topic


def test_record_live_session_round_trip(tmp_path: Path) -> None:
    bag = tmp_path / "session"
    rec = start([str(BIN / "workcell"), "record", "-o", str(bag), "--all", "--exclude", EXCLUDE,
                 "--stats-period", "0"], tmp_path / "rec.log")
    try:
        pub = subprocess.run(publisher_cmd(30, tmp_path / "pub.jsonl"), capture_output=True, text=True,
                             timeout=120, env=ros_environment())
        assert pub.returncode == 0, pub.stderr
        published = json.loads(pub.stdout.strip().splitlines()[-1])["published"]
        time.sleep(0.5)
    finally:
        rc = stop(rec)
    log = (tmp_path / "rec.log").read_text()
    assert rc == 0, log
    assert "Traceback" not in log

    conns, messages = read_with_rosbags(bag)
    # `--all` also subscribes to topics of other processes in the graph (a node of an earlier test that is still
    # leaving it); every published topic is recorded, and messages come from the publisher's topics only
    assert set(published) <= set(conns)
    assert {topic for topic, *_ in messages} == set(published)
    counts = {t: sum(1 for m in messages if m[0] == t) for t in published}
    assert counts == published  # nothing lost, nothing extra
    qos = {t: c.ext.offered_qos_profiles[0] for t, c in conns.items()}
    assert qos[TOPIC_COLOR_IMAGE].reliability.name == "RELIABLE"
    assert qos[TOPIC_GT_OBJECTS].reliability.name == "BEST_EFFORT"
    assert qos[TOPIC_TF_STATIC].durability.name == "TRANSIENT_LOCAL"
    assert all(c.digest.startswith("RIHS01_") for c in conns.values())
    assert_all_equal(messages, CdrCanonicaliser(), msg_types())
    total = sum(published.values())  # 30 x 4 camera + 10 detections + 1 tf_static
    assert total == 131 and f"received {total}, written {total}, dropped 0" in log


def test_sigkill_then_recover_loses_at_most_the_open_chunk(tmp_path: Path) -> None:
    bag = tmp_path / "killed"
    status = tmp_path / "status.json"
    flush = 0.25
    rec = start([str(BIN / "workcell"), "record", "-o", str(bag), *CAMERA, TOPIC_TF_STATIC, TOPIC_GT_OBJECTS,
                 "--flush-interval", str(flush), "--status-file", str(status), "--stats-period", "0"],
                tmp_path / "rec.log")
    pub = start(publisher_cmd(240, tmp_path / "pub.jsonl"), tmp_path / "pub.log")
    try:
        deadline = time.monotonic() + 90
        last: dict = {}
        while time.monotonic() < deadline:  # until about 1 s of frames is safely on disk
            if status.exists():
                last = json.loads(status.read_text())
                if last.get("flushed", {}).get(TOPIC_COLOR_IMAGE, 0) >= 30:
                    break
            time.sleep(0.05)
        assert last, "the recorder never flushed a chunk"
        rec.send_signal(signal.SIGKILL)
        kill_ns = time.time_ns()
        rec.wait(10)
        on_disk = json.loads(status.read_text())["flushed"]  # the last status before the kill
    finally:
        stop(rec, signal.SIGKILL)
        stop(pub)
    assert not (bag / "metadata.yaml").exists()

    result = subprocess.run([str(BIN / "workcell"), "bag", "recover", str(bag)], capture_output=True, text=True,
                            timeout=120, env=ros_environment())
    assert result.returncode == 0, result.stderr
    conns, messages = read_with_rosbags(bag)
    counts = {t: sum(1 for m in messages if m[0] == t) for t in conns}
    # every message that was in a closed chunk is back
    for topic, n in on_disk.items():
        assert counts.get(topic, 0) >= n, (topic, counts, on_disk)
    assert_all_equal(messages, CdrCanonicaliser(), msg_types())
    # colour frames form an unbroken run from frame 0
    types = msg_types()
    stamps = sorted(
        deserialize_message(raw, types[TOPIC_COLOR_IMAGE]).header.stamp.nanosec
        + 1_000_000_000 * deserialize_message(raw, types[TOPIC_COLOR_IMAGE]).header.stamp.sec
        for t, _, _, raw in messages if t == TOPIC_COLOR_IMAGE
    )
    assert stamps == [stamp_ns(CFG, i) for i in range(len(stamps))]
    # compared with what the publisher logged before the kill: only the open chunk is lost
    lines = [json.loads(ln) for ln in (tmp_path / "pub.jsonl").read_text().splitlines()]
    sent_before_kill = sum(1 for ln in lines if "frame" in ln and ln["time_ns"] < kill_ns)
    lost = sent_before_kill - len(stamps)
    frame_bytes = W * H * 3 + W * H * 2
    per_chunk = max(1, (1024 * 1024) // frame_bytes + 1)
    assert 0 <= lost <= max(per_chunk, int(flush * RATE)) + 6, (sent_before_kill, len(stamps))
    print(f"published before kill: {sent_before_kill} frames, recovered {len(stamps)}, lost {lost}")


def test_play_publishes_with_timing_and_recorded_qos(tmp_path: Path) -> None:
    src = tmp_path / "src"
    n = 20
    sent: dict[str, list[bytes]] = {TOPIC_COLOR_IMAGE: [], TOPIC_GT_OBJECTS: [], TOPIC_TF_STATIC: []}
    with BagWriter(src) as w:
        w.add_topic(TopicInfo(TOPIC_COLOR_IMAGE, "sensor_msgs/msg/Image", [make_qos("reliable", depth=10)]))
        w.add_topic(TopicInfo(TOPIC_GT_OBJECTS, "vision_msgs/msg/Detection3DArray", [sensor_qos_dict()]))
        w.add_topic(TopicInfo(TOPIC_TF_STATIC, "tf2_msgs/msg/TFMessage", [latched_qos_dict()]))
        data = serialize_message(static_tf(CFG))
        w.write(TOPIC_TF_STATIC, data, CFG.start_ns)
        sent[TOPIC_TF_STATIC].append(data)
        for i in range(n):
            msgs = frame_messages(CFG, i, det_every=5)
            for topic in (TOPIC_COLOR_IMAGE, TOPIC_GT_OBJECTS):
                if topic in msgs:
                    data = serialize_message(msgs[topic])
                    w.write(topic, data, stamp_ns(CFG, i) + 1_000_000)
                    sent[topic].append(data)
    out = tmp_path / "replayed"
    rec = start([str(BIN / "workcell"), "record", "-o", str(out), *sent, TOPIC_CLOCK, "--stats-period", "0"],
                tmp_path / "rec.log")
    try:
        play = subprocess.run([str(BIN / "workcell"), "play", str(src), "--clock", "--delay", "1",
                               "--wait-for-subscribers", "30"],
                              capture_output=True, text=True, timeout=120, env=ros_environment())
        assert play.returncode == 0, play.stderr
        time.sleep(0.5)
    finally:
        assert stop(rec) == 0
    conns, messages = read_with_rosbags(out)
    got = {t: [raw for tt, _, _, raw in messages if tt == t] for t in conns}
    types = msg_types()
    for topic, datas in sent.items():
        assert len(got[topic]) == len(datas), topic  # none lost
        for a, b in zip(got[topic], datas):
            assert deserialize_message(a, types[topic]) == deserialize_message(b, types[topic]), topic
            # the bytes as played; DDS pads a payload to a multiple of 4 bytes with zeros
            assert a[: len(b)] == b and len(a) - len(b) < 4 and not any(a[len(b):]), topic
    qos = {t: c.ext.offered_qos_profiles[0] for t, c in conns.items()}
    assert qos[TOPIC_COLOR_IMAGE].reliability.name == "RELIABLE"
    assert qos[TOPIC_GT_OBJECTS].reliability.name == "BEST_EFFORT"
    assert qos[TOPIC_TF_STATIC].durability.name == "TRANSIENT_LOCAL"
    # original timing: frames arrive about 1/30 s apart
    times = np.array([t for tt, t, _, _ in messages if tt == TOPIC_COLOR_IMAGE], dtype=np.int64)
    assert abs(np.median(np.diff(times)) * 1e-9 - 1 / RATE) < 0.01
    assert (times[-1] - times[0]) * 1e-9 == pytest.approx((n - 1) / RATE, abs=0.25)
    # /clock carried the bag time
    from rosgraph_msgs.msg import Clock

    clocks = [deserialize_message(raw, Clock).clock for tt, _, _, raw in messages if tt == TOPIC_CLOCK]
    assert clocks
    ns = [c.sec * 1_000_000_000 + c.nanosec for c in clocks]
    assert CFG.start_ns <= min(ns) and max(ns) <= stamp_ns(CFG, n - 1) + 1_000_000
    os.sync()


def test_recorder_starts_from_the_launch_file(tmp_path: Path, repo_root: Path) -> None:
    bag = tmp_path / "launched"
    topics = f"{TOPIC_COLOR_IMAGE} {TOPIC_GT_OBJECTS} {TOPIC_TF_STATIC}"
    launch = start([str(BIN / "workcell"), "launch", str(repo_root / "ros_ws/launch/record.launch.yaml"),
                    f"output:={bag}", f"topics:={topics}", "zstd:=true"], tmp_path / "launch.log")
    try:
        pub = subprocess.run(publisher_cmd(10, tmp_path / "pub.jsonl") + ["--wait-topics", *topics.split()],
                             capture_output=True, text=True, timeout=120, env=ros_environment())
        assert pub.returncode == 0, pub.stderr
        time.sleep(0.5)
    finally:
        assert stop(launch) == 0, (tmp_path / "launch.log").read_text()
    conns, messages = read_with_rosbags(bag)
    assert {t: sum(1 for m in messages if m[0] == t) for t in conns} == {
        TOPIC_COLOR_IMAGE: 10, TOPIC_GT_OBJECTS: 4, TOPIC_TF_STATIC: 1}
    assert_all_equal(messages, CdrCanonicaliser(), msg_types())
    from mcap.reader import make_reader

    with open(next(bag.glob("*.mcap")), "rb") as f:
        assert {c.compression for c in make_reader(f).get_summary().chunk_indexes} == {"zstd"}


def test_play_rate_0_with_topic_selection_and_start_offset(tmp_path: Path) -> None:
    src = tmp_path / "src"
    n = 20
    gap_s = 2.0  # the bag's messages lie 2 s apart: played in real time they would take 38 s

    def log_ns(i: int) -> int:
        return CFG.start_ns + int(i * gap_s * 1e9) + 1_000_000

    colour: list[bytes] = []
    with BagWriter(src) as w:
        w.add_topic(TopicInfo(TOPIC_COLOR_IMAGE, "sensor_msgs/msg/Image", [make_qos("reliable", depth=10)]))
        w.add_topic(TopicInfo(TOPIC_TF_STATIC, "tf2_msgs/msg/TFMessage", [latched_qos_dict()]))
        w.write(TOPIC_TF_STATIC, serialize_message(static_tf(CFG)), CFG.start_ns)
        for i in range(n):
            data = serialize_message(frame_messages(CFG, i)[TOPIC_COLOR_IMAGE])
            w.write(TOPIC_COLOR_IMAGE, data, log_ns(i))
            colour.append(data)
    out = tmp_path / "replayed"
    rec = start([str(BIN / "workcell"), "record", "-o", str(out), TOPIC_COLOR_IMAGE, TOPIC_TF_STATIC,
                 "--stats-period", "0"], tmp_path / "rec.log")
    try:
        play = subprocess.run([str(BIN / "workcell"), "play", str(src), "--rate", "0", "--topics", TOPIC_COLOR_IMAGE,
                               "--start", "0.3", "--wait-for-subscribers", "30"],
                              capture_output=True, text=True, timeout=120, env=ros_environment())
        assert play.returncode == 0, play.stderr
        time.sleep(0.5)
    finally:
        assert stop(rec) == 0
    conns, messages = read_with_rosbags(out)
    assert set(conns) == {TOPIC_COLOR_IMAGE}  # /tf_static was not selected: never published
    first = next(i for i in range(n) if log_ns(i) >= CFG.start_ns + 300_000_000)
    got = [raw for _, _, _, raw in messages]
    assert got == colour[first:]  # every frame from 0.3 s on, in order, none lost at full speed
    times = np.array([t for _, t, _, _ in messages], dtype=np.int64)
    # --rate 0 does not wait for the bag's clock: the frames arrive in far less than their 36 s of bag time
    assert (times[-1] - times[0]) * 1e-9 < (n - 1 - first) * gap_s / 4
