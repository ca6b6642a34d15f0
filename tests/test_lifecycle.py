"""The perception nodes as managed (lifecycle) nodes, each in its own process over real DDS.

dreamup3d_perception starts with autostart:=false and is driven through the standard lifecycle_msgs services by
`workcell lifecycle` (configure -> activate -> deactivate -> activate -> deactivate -> cleanup): it subscribes and publishes only
while active, keeps /diagnostics (with its lifecycle state) in every state, refuses a transition its state does not
have without ending, resets its object ids when a frame stamp goes back, and refuses parameter values outside the
ranges of their descriptors. apex_tracker starts as a plain launch does (autostart) and reports `active`."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import pytest
from faults_support import BIN, CHECKPOINT, CONFIG, Probe, Proc, wait_until, workcell_run

from workcell import constants as C

pytestmark = pytest.mark.ros
REPO = Path(__file__).resolve().parents[1]
APEX_CHECKPOINT = REPO / "models" / "apex_cpu" / "model.pt"


def lifecycle(*args: str, wait: float = 20.0) -> subprocess.CompletedProcess:
    """``workcell lifecycle ARGS`` as a user runs it."""
    return subprocess.run(
        [str(BIN / "workcell"), "lifecycle", *args, "--wait", f"{wait:g}"], capture_output=True, text=True, timeout=180
    )


def render_shot():
    """One noisy 320x240 render of a three-object test-range scene from the dataset's front view."""
    from sim_bridge.core import CameraConfig, SimConfig, Workcell

    cam = CameraConfig.d435(320, 240).look_at((0.62, 0.0, 0.50), (0.0, 0.0, 0.03))
    with Workcell(SimConfig(seed=0)) as wc:
        wc.reset(seed=2_000_321, n_objects=3, object_set="train")
        return wc.render(camera=cam, noise=True)


class Camera:
    """Publishes one rendered RGB-D frame (colour, depth, camera_info) with any stamp, and world <- camera on
    /tf_static, from the probe's node."""

    def __init__(self, probe: Probe, shot) -> None:  # noqa: ANN001
        from sensor_msgs.msg import CameraInfo, Image
        from tf2_msgs.msg import TFMessage

        from workcell.ros.conversions import matrix_to_transform_stamped
        from workcell.ros.qos import latched_qos, sensor_qos

        n = probe.node
        self.shot = shot
        self.color = n.create_publisher(Image, C.TOPIC_COLOR_IMAGE, sensor_qos())
        self.depth = n.create_publisher(Image, C.TOPIC_DEPTH_IMAGE, sensor_qos())
        self.info = n.create_publisher(CameraInfo, C.TOPIC_DEPTH_INFO, sensor_qos())
        self.tf = n.create_publisher(TFMessage, C.TOPIC_TF_STATIC, latched_qos(1))
        T = shot.frame.T_world_camera
        self.tf.publish(
            TFMessage(transforms=[matrix_to_transform_stamped(T, C.FRAME_WORLD, C.FRAME_CAMERA_OPTICAL, 0)])
        )

    def send(self, stamp: int, info: bool = True) -> None:
        from workcell.ros.conversions import camera_model_to_info, meters_to_depth_image, numpy_to_image

        fr = self.shot.frame
        if info:
            self.info.publish(camera_model_to_info(fr.camera, stamp))
        self.depth.publish(meters_to_depth_image(fr.depth, stamp, C.FRAME_CAMERA_OPTICAL))
        self.color.publish(numpy_to_image(fr.rgb, "rgb8", stamp, C.FRAME_CAMERA_OPTICAL))


def feed_until(
    camera: Camera,
    pred,
    timeout: float,
    what: str,
    procs: list[Proc],
    stamp: int,  # noqa: ANN001
    period: float = 0.5,
    info: bool = True,
) -> int:
    """Send a frame every ``period`` (stamps 0.1 s apart from ``stamp``) until ``pred()``; returns the next stamp.
    AssertionError with the logs on timeout or when a process died."""
    deadline = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > deadline or not all(p.alive() for p in procs):
            wait_until(pred, 0, what, *procs)
        camera.send(stamp, info=info)
        stamp += 100_000_000
        end = time.monotonic() + period
        while time.monotonic() < end and not pred():
            time.sleep(0.05)
    return stamp


def last_status(probe: Probe, name: str, after: float = 0.0):  # noqa: ANN201
    s = probe.statuses(name, after=after)
    return s[-1] if s else None


def test_dreamup3d_lifecycle_over_the_standard_services(tmp_path: Path) -> None:
    if not CHECKPOINT.exists() or not APEX_CHECKPOINT.exists():
        pytest.skip("the shipped checkpoints are not here")
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import DescribeParameters, SetParameters
    from sensor_msgs.msg import Image
    from vision_msgs.msg import Detection3DArray

    shot = render_shot()
    probe = Probe("lifecycle_probe")
    node = workcell_run(
        "dreamup3d_perception",
        "dreamup3d_perception",
        {"checkpoint": str(CHECKPOINT), "threads": 1, "autostart": False},
        tmp_path / "dreamup3d.log",
        CONFIG / "dreamup3d.yaml",
    )
    apex = workcell_run(
        "apex_tracker",
        "apex_tracker",
        {"checkpoint": str(APEX_CHECKPOINT)},
        tmp_path / "apex.log",
        CONFIG / "apex.yaml",
    )
    procs = [node, apex]
    mask_topic = "/perception/instance_mask"
    try:
        probe.watch(mask_topic, Image)
        probe.watch(C.TOPIC_PERCEPTION_OBJECTS, Detection3DArray)
        camera = Camera(probe, shot)

        def state_on_diagnostics(state: str, after: float = 0.0) -> bool:
            s = last_status(probe, "dreamup3d_perception", after)
            return s is not None and s[4].get("lifecycle state") == state

        # unconfigured: /diagnostics already comes, with the state; a transition it lacks is refused in one line
        wait_until(lambda: state_on_diagnostics("unconfigured"), 60, "diagnostics while unconfigured", *procs)
        got = lifecycle("get", "dreamup3d_perception")
        assert got.returncode == 0 and got.stdout.strip() == "unconfigured [1]", (got.stdout, got.stderr)
        bad = lifecycle("set", "dreamup3d_perception", "activate")
        assert bad.returncode == 1 and "no transition 'activate' from state unconfigured" in bad.stderr, bad.stderr
        assert len(bad.stderr.strip().splitlines()) == 1 and node.alive()
        missing = lifecycle("get", "no_such_node", wait=1.0)
        assert missing.returncode == 1 and "no lifecycle node /no_such_node" in missing.stderr, missing.stderr

        # configure loads the model: inactive, nothing subscribed yet (apex_tracker reads the colour topic too)
        out = lifecycle("set", "dreamup3d_perception", "configure")
        assert out.returncode == 0 and out.stdout.strip() == "/dreamup3d_perception: configure -> inactive [2]", (
            out.stdout,
            out.stderr,
            node.tail(),
        )
        assert camera.depth.get_subscription_count() == 0

        # active: frames in, objects out; frames without camera_info before any arrived are rejected, not fatal
        assert lifecycle("set", "dreamup3d_perception", "activate").returncode == 0
        wait_until(lambda: camera.depth.get_subscription_count() > 0, 30, "subscribed on activate", *procs)
        t = time.monotonic()
        stamp = feed_until(
            camera,
            lambda: any(
                "CameraInfoError" in (s[4].get("last rejection") or "")
                for s in probe.statuses("dreamup3d_perception", t)
            ),
            60,
            "a frame without camera_info is rejected",
            procs,
            3_000_000_000_000,
            info=False,
        )
        t = time.monotonic()
        stamp = feed_until(camera, lambda: probe.count(mask_topic, t) > 0, 120, "publishes when active", procs, stamp)

        # inactive: no subscription, no output; /diagnostics says so
        assert lifecycle("set", "dreamup3d_perception", "deactivate").returncode == 0
        wait_until(lambda: camera.depth.get_subscription_count() == 0, 30, "unsubscribed on deactivate", *procs)
        t = time.monotonic()
        for _ in range(6):
            camera.send(stamp)
            stamp += 100_000_000
            time.sleep(0.5)
        assert probe.count(mask_topic, t + 0.5) == 0, "published while inactive"
        wait_until(lambda: state_on_diagnostics("inactive", t), 10, "diagnostics while inactive", *procs)
        assert last_status(probe, "dreamup3d_perception", t)[3] == "inactive"

        # active again: output resumes; a stamp going back resets the object ids, reported once
        assert lifecycle("set", "dreamup3d_perception", "activate").returncode == 0
        t = time.monotonic()
        stamp = feed_until(camera, lambda: probe.count(mask_topic, t) > 0, 120, "publishes again", procs, stamp)
        t = time.monotonic()
        feed_until(
            camera,
            lambda: any(
                int(s[4].get("resets on time jumps", 0)) >= 1 for s in probe.statuses("dreamup3d_perception", t)
            ),
            60,
            "time jump reported",
            procs,
            stamp - 60_000_000_000,
        )
        jump = next(s for s in probe.statuses("dreamup3d_perception", t) if int(s[4].get("resets on time jumps", 0)))
        assert "went back" in jump[4].get("last time jump", ""), jump
        wait_until(lambda: node.text().count("time jump (input stamp went back") == 1, 10, "logged once", *procs)

        # parameters: out-of-range values are refused by their descriptors' ranges, over the parameter service
        def call(cls, name, req):  # noqa: ANN001, ANN202
            cli = probe.node.create_client(cls, name)
            assert cli.wait_for_service(timeout_sec=20), name
            fut = cli.call_async(req)
            wait_until(fut.done, 20, name, *procs)
            return fut.result()

        def value(v):  # noqa: ANN001, ANN202
            if isinstance(v, int):
                return ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=v)
            return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=v)

        srv = "/dreamup3d_perception/set_parameters"
        for name, v in (("threads", 0), ("tf_timeout_s", 120.0), ("stale_after_s", 0.0), ("k_slots", 1000)):
            res = call(SetParameters, srv, SetParameters.Request(parameters=[Parameter(name=name, value=value(v))]))
            assert not res.results[0].successful and "out of range" in res.results[0].reason, (name, res)
        ok = call(
            SetParameters, srv, SetParameters.Request(parameters=[Parameter(name="stale_after_s", value=value(2.0))])
        )
        assert ok.results[0].successful, ok
        desc = call(
            DescribeParameters,
            "/dreamup3d_perception/describe_parameters",
            DescribeParameters.Request(names=["threads", "tf_timeout_s"]),
        ).descriptors
        assert desc[0].integer_range[0].from_value == 1 and desc[1].floating_point_range[0].to_value == 60.0

        # cleanup (from inactive, as the lifecycle graph has it) frees the model: unconfigured, /diagnostics goes on
        assert lifecycle("set", "dreamup3d_perception", "deactivate").returncode == 0
        out = lifecycle("set", "dreamup3d_perception", "cleanup")
        assert out.returncode == 0 and out.stdout.strip().endswith("cleanup -> unconfigured [1]"), (out, node.tail())
        t = time.monotonic()
        wait_until(lambda: state_on_diagnostics("unconfigured", t), 10, "diagnostics after cleanup", *procs)

        # apex_tracker, started as a plain launch starts it, is active
        got = lifecycle("get", "/apex_tracker", wait=60.0)
        assert got.returncode == 0 and got.stdout.strip() == "active [3]", (got.stdout, got.stderr, apex.tail())
        assert node.alive() and apex.alive()
    finally:
        for p in procs:
            p.stop()
        probe.close()
