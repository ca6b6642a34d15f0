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

pytestmark = [pytest.mark.ros, pytest.mark.faults]

LIMIT = 4_000_000  # about ten 320x240 RGB-D frames


def _file_size_limit() -> None:
    resource.setrlimit(resource.RLIMIT_FSIZE, (LIMIT, resource.RLIM_INFINITY))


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
