"""Probe nodes: check that large images and detections cross process boundaries intact.

``probe_talker`` publishes, at ``rate_hz``, a ``width`` x ``height`` rgb8 sensor_msgs/Image
with a known pattern and a vision_msgs/Detection3DArray with known boxes, both stamped
with the same time (workcell.tools.probe_pattern computes them from the stamp).

``probe_listener`` subscribes to both, rebuilds the expected messages from each received
stamp and compares every field (pixels byte for byte). It writes a JSON summary to
``result_path`` (atomically, twice a second and at shutdown):
``{"image": {"received", "intact", "corrupt", "missed"}, "detections": {...},
"done": bool, ...}``. ``done`` turns true once ``expect_count`` intact messages of each kind
arrived. A message that is not intact is counted, logged and reported on /diagnostics;
the node keeps running.

Run: ``workcell run workcell probe_talker --ros-args -p rate_hz:=5.0`` or
``workcell launch ros_ws/launch/probe.launch.yaml``.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import Image
from vision_msgs.msg import Detection3DArray

from workcell.constants import ENCODING_COLOR, FRAME_CAMERA_OPTICAL, FRAME_WORLD
from workcell.errors import ConfigError, InputError
from workcell.ros.conversions import numpy_to_image, scene_to_detection3d_array, stamp_to_ns
from workcell.ros.diagnostics import NodeStats, attach_diagnostics
from workcell.ros.params import declare_config
from workcell.ros.qos import describe_qos, reliable_qos, sensor_qos
from workcell.ros.runner import spin_node
from workcell.tools.probe_pattern import probe_image, probe_scene

QOS_CHOICES = ("sensor", "reliable")
MAX_STAMPS = 100_000  # stamps kept per topic for counting missed messages


def missed_between(stamps: list[int]) -> int:
    """Messages missing from a stream of stamps sent at a fixed rate.

    The period is the smallest gap between consecutive stamps; a gap of k periods means
    k - 1 messages were lost (best-effort QoS may drop; the talker's timer jitters well
    below half a period).
    """
    st = sorted(set(stamps))
    gaps = [b - a for a, b in zip(st, st[1:])]
    if not gaps:
        return 0
    period = min(gaps)
    return sum(max(0, round(g / period) - 1) for g in gaps)


@dataclass
class ProbeConfig:
    """Parameters shared by the talker and the listener.

    image_topic: sensor_msgs/Image topic. detections_topic: vision_msgs/Detection3DArray topic.
    width/height: image size in pixels. n_objects: detections per message.
    qos: 'sensor' (best effort, keep last 5, as camera topics) or 'reliable' (keep last 10).
    """

    image_topic: str = "/probe/image"
    detections_topic: str = "/probe/detections"
    width: int = 640
    height: int = 480
    n_objects: int = 3
    qos: str = "sensor"

    def validate(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ConfigError(f"image size must be positive, got {self.width}x{self.height}")
        if self.n_objects < 0:
            raise ConfigError(f"n_objects must be >= 0, got {self.n_objects}")
        if self.qos not in QOS_CHOICES:
            raise ConfigError(f"qos must be one of {QOS_CHOICES}, got {self.qos!r}")

    def profile(self):  # noqa: ANN201 (rclpy QoSProfile)
        return sensor_qos() if self.qos == "sensor" else reliable_qos(10)


@dataclass
class TalkerConfig(ProbeConfig):
    """rate_hz: publishing rate. count: messages to publish, 0 = until shut down."""

    rate_hz: float = 10.0
    count: int = 0

    def validate(self) -> None:
        super().validate()
        if not self.rate_hz > 0:
            raise ConfigError(f"rate_hz must be > 0, got {self.rate_hz}")
        if self.count < 0:
            raise ConfigError(f"count must be >= 0, got {self.count}")


@dataclass
class ListenerConfig(ProbeConfig):
    """result_path: JSON summary file ('' = none). expect_count: intact messages of each kind
    after which the summary says ``done``."""

    result_path: str = ""
    expect_count: int = 5

    def validate(self) -> None:
        super().validate()
        if self.expect_count < 1:
            raise ConfigError(f"expect_count must be >= 1, got {self.expect_count}")


_DESCRIPTIONS = {
    "image_topic": "sensor_msgs/Image topic (rgb8 test pattern)",
    "detections_topic": "vision_msgs/Detection3DArray topic",
    "width": "image width in pixels",
    "height": "image height in pixels",
    "n_objects": "detections per Detection3DArray",
    "qos": "QoS of both topics: 'sensor' (best effort, keep last 5) or 'reliable' (keep last 10)",
    "rate_hz": "publishing rate in Hz",
    "count": "number of frames to publish; 0 = until shut down",
    "result_path": "where the listener writes its JSON summary ('' = nowhere)",
    "expect_count": "intact messages of each kind after which the summary reports done",
}


def _declare(node: Node, cfg_cls: type[ProbeConfig]) -> ProbeConfig:
    """One read-only, described ROS parameter per config field; the validated config."""
    return declare_config(node, cfg_cls, _DESCRIPTIONS)


def _reject_changes(params) -> SetParametersResult:  # noqa: ANN001
    names = ", ".join(p.name for p in params)
    return SetParametersResult(successful=False, reason=f"probe parameters are fixed at start ({names})")


def expected_messages(stamp_ns: int, cfg: ProbeConfig) -> tuple[Image, Detection3DArray]:
    """The image and detections the talker sends for ``stamp_ns``."""
    img = numpy_to_image(probe_image(stamp_ns, cfg.width, cfg.height), ENCODING_COLOR, stamp_ns, FRAME_CAMERA_OPTICAL)
    dets = scene_to_detection3d_array(probe_scene(stamp_ns, cfg.n_objects), FRAME_WORLD, stamp_ns)
    return img, dets


def _differing_fields(got: Image | Detection3DArray, want: Image | Detection3DArray) -> list[str]:
    """Names of the top-level fields that differ (image pixels compared byte for byte).

    Fields, not CDR bytes: the serialiser leaves alignment padding uninitialised, so two
    serialisations of equal messages can differ in a few padding bytes.
    """
    out = []
    for name in got.get_fields_and_field_types():
        a, b = getattr(got, name), getattr(want, name)
        if name == "data" and isinstance(got, Image):
            da, db = memoryview(a).tobytes(), memoryview(b).tobytes()
            if da != db:
                n = sum(x != y for x, y in zip(da, db)) + abs(len(da) - len(db))
                out.append(f"data ({n} of {len(db)} bytes)")
        elif a != b:
            out.append(name)
    return out


class ProbeTalker(Node):
    """Publishes the probe image + detections at ``rate_hz``."""

    def __init__(self, name: str = "probe_talker") -> None:
        super().__init__(name)
        self.cfg: TalkerConfig = _declare(self, TalkerConfig)  # type: ignore[assignment]
        self.add_on_set_parameters_callback(_reject_changes)
        qos = self.cfg.profile()
        self.pub_image = self.create_publisher(Image, self.cfg.image_topic, qos)
        self.pub_dets = self.create_publisher(Detection3DArray, self.cfg.detections_topic, qos)
        self.stats = NodeStats(name=self.get_fully_qualified_name(), hardware_id="probe")
        attach_diagnostics(self, self.stats)
        self.sent = 0
        self.timer = self.create_timer(1.0 / self.cfg.rate_hz, self._tick)
        self.get_logger().info(
            f"publishing {self.cfg.width}x{self.cfg.height} rgb8 on {self.pub_image.topic_name} and "
            f"{self.cfg.n_objects} detections on {self.pub_dets.topic_name} at {self.cfg.rate_hz:g} Hz "
            f"({describe_qos(qos)})"
        )

    def _tick(self) -> None:
        if self.cfg.count and self.sent >= self.cfg.count:
            self.timer.cancel()
            self.get_logger().info(f"sent {self.sent} frames; done")
            return
        t0 = time.monotonic()
        stamp_ns = self.get_clock().now().nanoseconds
        img, dets = expected_messages(stamp_ns, self.cfg)
        self.pub_image.publish(img)
        self.pub_dets.publish(dets)
        self.sent += 1
        self.stats.frame_out(latency_s=time.monotonic() - t0)


@dataclass
class _Tally:
    received: int = 0
    intact: int = 0
    corrupt: int = 0
    missed: int = 0
    last_error: str = ""


class ProbeListener(Node):
    """Checks every probe message byte for byte; writes the JSON summary."""

    def __init__(self, name: str = "probe_listener") -> None:
        super().__init__(name)
        self.cfg: ListenerConfig = _declare(self, ListenerConfig)  # type: ignore[assignment]
        self.add_on_set_parameters_callback(_reject_changes)
        qos = self.cfg.profile()
        self.tally = {"image": _Tally(), "detections": _Tally()}
        self.latency_ms: list[float] = []
        self._stamps: dict[str, list[int]] = {"image": [], "detections": []}  # of intact messages
        self.stats = NodeStats(name=self.get_fully_qualified_name(), hardware_id="probe")
        attach_diagnostics(self, self.stats)
        self.sub_image = self.create_subscription(Image, self.cfg.image_topic, self._on_image, qos)
        self.sub_dets = self.create_subscription(Detection3DArray, self.cfg.detections_topic, self._on_dets, qos)
        self.create_timer(0.5, self.write_result)
        self.get_logger().info(
            f"checking {self.sub_image.topic_name} and {self.sub_dets.topic_name} ({describe_qos(qos)}); "
            f"summary -> {self.cfg.result_path or '(none)'}"
        )

    def _check(self, kind: str, msg: Image | Detection3DArray) -> None:
        tally = self.tally[kind]
        tally.received += 1
        self.stats.frame_in()
        stamp_ns = stamp_to_ns(msg.header.stamp)
        try:
            expected = expected_messages(stamp_ns, self.cfg)[0 if kind == "image" else 1]
            if isinstance(msg, Image) and (msg.width, msg.height) != (self.cfg.width, self.cfg.height):
                raise InputError(f"image is {msg.width}x{msg.height}, expected {self.cfg.width}x{self.cfg.height}")
            differs = _differing_fields(msg, expected)
            if differs:
                raise InputError(f"{kind} stamped {stamp_ns} differs from the sent one in {', '.join(differs)}")
        except InputError as exc:
            tally.corrupt += 1
            tally.last_error = self.stats.rejected(exc)
            self.get_logger().error(str(exc))
            return
        tally.intact += 1
        if len(self._stamps[kind]) < MAX_STAMPS:
            self._stamps[kind].append(stamp_ns)
        latency_s = (self.get_clock().now().nanoseconds - stamp_ns) / 1e9
        if kind == "image":
            self.latency_ms.append(latency_s * 1e3)
        self.stats.frame_out(latency_s=latency_s)

    def _on_image(self, msg: Image) -> None:
        self._check("image", msg)

    def _on_dets(self, msg: Detection3DArray) -> None:
        self._check("detections", msg)

    def done(self) -> bool:
        return all(t.intact >= self.cfg.expect_count for t in self.tally.values())

    def summary(self) -> dict:
        for kind, tally in self.tally.items():
            tally.missed = missed_between(self._stamps[kind])
        lat = sorted(self.latency_ms)
        return {
            "node": self.get_fully_qualified_name(),
            "width": self.cfg.width,
            "height": self.cfg.height,
            "expect_count": self.cfg.expect_count,
            "done": self.done(),
            **{k: asdict(t) for k, t in self.tally.items()},
            "image_latency_ms": {
                "mean": sum(lat) / len(lat) if lat else None,
                "max": lat[-1] if lat else None,
            },
            "pid": os.getpid(),
        }

    def destroy_node(self) -> None:
        self.write_result()  # the final summary, also after Ctrl-C / SIGTERM
        super().destroy_node()

    def write_result(self) -> None:
        if not self.cfg.result_path:
            return
        path = Path(self.cfg.result_path)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(path.name + ".tmp")
            tmp.write_text(json.dumps(self.summary(), indent=1))
            os.replace(tmp, path)
        except OSError as exc:
            self.stats.set_error(f"cannot write {path}: {exc.strerror}")
            self.get_logger().error(f"cannot write {path}: {exc.strerror}")


def talker_main(args: list[str] | None = None) -> int:
    return spin_node(ProbeTalker, args)


def listener_main(args: list[str] | None = None) -> int:
    return spin_node(ProbeListener, args)
