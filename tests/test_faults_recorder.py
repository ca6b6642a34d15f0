"""Fault injection on the recorder: the disk fills up while recording.

``workcell record`` records a synthetic 320x240 RGB-D stream (a publisher in another process, over DDS) onto a
target that runs out of room: a file-size limit on the recorder's process (``RLIMIT_FSIZE``: a write past it fails
with EFBIG, as a full disk fails with ENOSPC), or the recorder's own ``--max-bytes`` size budget."""

from __future__ import annotations

import resource
import subprocess
from pathlib import Path

import pytest
from faults_support import BIN, Proc, wait_until
from rclpy.serialization import deserialize_message

from workcell.constants import TOPIC_COLOR_IMAGE, TOPIC_DEPTH_IMAGE
from workcell.env import ros_environment

pytestmark = pytest.mark.faults

LIMIT = 4_000_000  # about ten 320x240 RGB-D frames


def _file_size_limit() -> None:
    resource.setrlimit(resource.RLIMIT_FSIZE, (LIMIT, resource.RLIM_INFINITY))


@pytest.mark.ros
@pytest.mark.parametrize("target", ["file_size_limit", "max_bytes"])
def test_disk_full_stops_the_recorder_cleanly_with_a_readable_bag(tmp_path: Path, target: str) -> None:
    """After the disk fills up, the recorder stops by itself with exit code 1 and one line saying why; the bag holds
    an unbroken run of frames from the first one and opens as it is (no `workcell bag recover`) in rosbags, the MCAP
    library the recorder does not write with."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    from sensor_msgs.msg import Image

    bag = tmp_path / "bag"
    argv = [
        str(BIN / "workcell"),
        "record",
        "-o",
        str(bag),
        TOPIC_COLOR_IMAGE,
        TOPIC_DEPTH_IMAGE,
        "--stats-period",
        "0",
        "--flush-interval",
        "0.2",
        "--chunk-size",
        "262144",
    ]
    if target == "max_bytes":
        argv += ["--max-bytes", str(LIMIT)]
    rec = Proc(argv, tmp_path / "rec.log", preexec_fn=_file_size_limit if target == "file_size_limit" else None)
    pub = Proc(
        [
            str(BIN / "python"),
            "-m",
            "workcell.bags.synthetic_publisher",
            "--frames",
            "150",
            "--rate",
            "15",
            "--width",
            "320",
            "--height",
            "240",
            "--reliable",
            "--wait-subscribers",
            "60",
            "--wait-topics",
            TOPIC_COLOR_IMAGE,
            TOPIC_DEPTH_IMAGE,
        ],
        tmp_path / "pub.log",
    )
    try:
        wait_until(lambda: not rec.alive(), 120, "the recorder stops when the target is full", pub)
    finally:
        rc = rec.stop()
        pub.stop()
    log = rec.text()
    assert rc == 1, log
    errors = [ln for ln in log.splitlines() if ln.startswith("workcell: error:")]
    assert len(errors) == 1 and "recording stopped" in errors[0], log
    assert ("File too large" if target == "file_size_limit" else f"size limit of {LIMIT} bytes") in errors[0]
    assert "Traceback" not in log
    mcap = next(bag.glob("*.mcap"))
    assert mcap.stat().st_size <= LIMIT
    assert (bag / "metadata.yaml").exists()

    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        stamps = {t: [] for t in (TOPIC_COLOR_IMAGE, TOPIC_DEPTH_IMAGE)}
        for conn, _, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)  # every message decodes
            m = deserialize_message(bytes(raw), Image)
            stamps[conn.topic].append(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec)
        total = reader.message_count
    held = int(errors[0].split("holds the ")[1].split()[0])
    assert total == held == sum(len(v) for v in stamps.values()) >= 4
    # the frames in the bag are the first ones, none missing in between
    from workcell.bags.synthetic import SyntheticConfig, stamp_ns

    colour = sorted(stamps[TOPIC_COLOR_IMAGE])
    assert colour == [stamp_ns(SyntheticConfig(rate_hz=15.0), i) for i in range(len(colour))]
    info = subprocess.run(
        [str(BIN / "workcell"), "bag", "info", str(bag)],
        capture_output=True,
        text=True,
        timeout=60,
        env=ros_environment(),
    )
    assert info.returncode == 0, info.stderr


def test_writer_ends_the_bag_at_its_last_chunk_when_a_write_fails(tmp_path: Path) -> None:
    """In one process, no ROS: a session whose writes fail past a file-size limit (EFBIG, run in a child process so
    the limit stays there) stops, says why, and leaves a bag that rosbags and mcap open as it is, with every message
    of the closed chunks, also when the log times of two topics interleave out of order and with zstd chunks."""
    import json
    import sys

    code = """
import json, os, resource, sys, time
from rclpy.serialization import serialize_message
from std_msgs.msg import String
from workcell.bags.session import RecordingSession
from workcell.bags.writer import BagWriterConfig, TopicInfo
resource.setrlimit(resource.RLIMIT_FSIZE, (400_000, resource.RLIM_INFINITY))
out = {}
for compression in ("none", "zstd"):
    s = RecordingSession(sys.argv[1] + "_" + compression, BagWriterConfig(chunk_size=64 * 1024, compression=compression)).start()
    s.add_topic(TopicInfo("/a", "std_msgs/msg/String"))
    s.add_topic(TopicInfo("/b", "std_msgs/msg/String"))
    for i in range(400):
        data = serialize_message(String(data=os.urandom(2500).hex()))
        s.submit("/a" if i % 2 else "/b", data, 10**9 + i * 1000 - (500 if i % 2 else 0))
        time.sleep(0.001)
    s.stopped.wait(10)
    out[compression] = [s.stopped.is_set(), s.stop_reason, s.bag.messages_flushed]
    s.close()
print(json.dumps(out))
"""
    run = subprocess.run(
        [sys.executable, "-c", code, str(tmp_path / "bag")], capture_output=True, text=True, timeout=120
    )
    assert run.returncode == 0, run.stderr
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader

    for compression, (stopped, reason, flushed) in json.loads(run.stdout.splitlines()[-1]).items():
        assert stopped and "File too large" in reason and f"holds the {flushed} messages" in reason, reason
        bag = tmp_path / f"bag_{compression}"
        with AnyReader([bag]) as reader:
            assert reader.message_count == flushed == sum(1 for _ in reader.messages()) > 0
        with open(next(bag.glob("*.mcap")), "rb") as f:
            assert sum(1 for _ in make_reader(f).iter_messages()) == flushed
