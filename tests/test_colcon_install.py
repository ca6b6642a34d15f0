"""The ROS way: `colcon build` of the ament_python packages into an install space, then the installed
`lib/dreamup3d_perception/dreamup3d_perception` runs from it with its default (installed) checkpoint and
publishes /perception/objects for frames sent over DDS.

The build and the node run outside the project's virtualenv, as on a ROS 2 machine: the venv's
interpreter is not used, and the venv only plays the ROS underlay (what `source /opt/ros/jazzy/setup.bash`
provides there: rclpy, the message packages, the interface packages scripts/setup.sh built, the Python
libraries) through PYTHONPATH, LD_LIBRARY_PATH and AMENT_PREFIX_PATH. The venv's editable installs of our
packages are not seen (their .pth hooks run only for the venv's own interpreter), so every module of
ours, the launch and parameter files and the model come from the install space: the test checks that.

The commands are those of a ROS 2 machine:
    colcon build --base-paths src --install-base install     (no --symlink-install)
    . install/local_setup.sh
    install/lib/dreamup3d_perception/dreamup3d_perception     (what `ros2 run dreamup3d_perception dreamup3d_perception` starts)
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import sysconfig
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
VENV = Path(sys.prefix)
PACKAGES = sorted(p.name for p in (REPO / "src").iterdir() if (p / "package.xml").is_file())

pytest.importorskip("colcon_core")
pytestmark = pytest.mark.ros  # processes over DDS, and a colcon build: run with the other ROS tests


def underlay_env() -> dict[str, str]:
    """The environment of a ROS 2 machine whose underlay is the venv: no venv interpreter, no source tree."""
    site = sysconfig.get_paths()["purelib"]
    libs = [str(VENV / "lib"), *sorted(str(p) for p in Path(site).glob("ros_*.libs"))]
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
    env.update(
        PYTHONPATH=site,
        LD_LIBRARY_PATH=os.pathsep.join(libs + [p for p in env.get("LD_LIBRARY_PATH", "").split(os.pathsep) if p]),
        AMENT_PREFIX_PATH=str(VENV),
        # the wheels' bootstrap (a .pth of the venv) would set LD_LIBRARY_PATH and re-exec; it is set above
        _ROS_WHEELS_BOOTSTRAP_COMPLETE="1",
        PATH=os.pathsep.join(p for p in env.get("PATH", "").split(os.pathsep) if not p.startswith(str(VENV))),
    )
    env.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)  # the installed workcell sets its own shipped profile
    return env


def sourced(env: dict[str, str], install: Path) -> dict[str, str]:
    """``env`` after `. install/local_setup.sh` (colcon's shell script for the install space)."""
    out = subprocess.run(
        ["sh", "-c", f'. "{install}/local_setup.sh" && env -0'], env=env, capture_output=True, check=True, timeout=60
    )
    return dict(item.split("=", 1) for item in out.stdout.decode().split("\0") if "=" in item)


@pytest.fixture(scope="module")
def install(tmp_path_factory) -> tuple[Path, dict[str, str]]:
    root = tmp_path_factory.mktemp("colcon")
    base_python = getattr(sys, "_base_executable", "") or sys.executable
    assert sys.prefix != sys.base_prefix, (
        "run the tests from the venv (its base interpreter builds and runs the install)"
    )
    env = underlay_env()
    env["COLCON_HOME"] = str(root / "colcon_home")
    cmd = [
        base_python,
        "-m",
        "colcon",
        "--log-base",
        str(root / "log"),
        "build",
        "--base-paths",
        str(REPO / "src"),
        "--build-base",
        str(root / "build"),
        "--install-base",
        str(root / "install"),
    ]
    res = subprocess.run(cmd, cwd=root, env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert all(f"Finished <<< {pkg}" in res.stdout for pkg in PACKAGES), res.stdout[-2000:]
    return root / "install", sourced(env, root / "install")


def test_the_install_space_holds_everything_a_node_needs(install) -> None:
    prefix, env = install
    share = prefix / "dreamup3d_perception" / "share" / "dreamup3d_perception"
    model = share / "models" / "dreamup3d_cpu" / "model.pt"
    assert model.is_file() and not model.is_symlink()  # a copy: the install does not lead back to the checkout
    assert model.read_bytes() == (REPO / "models" / "dreamup3d_cpu" / "model.pt").read_bytes()
    assert (share / "launch" / "perception.launch.yaml").is_file() and (share / "config" / "dreamup3d.yaml").is_file()
    assert (prefix / "apex_tracker" / "share" / "apex_tracker" / "models" / "apex_cpu" / "model.pt").is_file()
    assert (prefix / "sim_bridge" / "share" / "sim_bridge" / "launch" / "sim.launch.yaml").is_file()
    for pkg in PACKAGES:
        assert (prefix / pkg / "share" / "ament_index" / "resource_index" / "packages" / pkg).is_file(), pkg
    exe = prefix / "dreamup3d_perception" / "lib" / "dreamup3d_perception" / "dreamup3d_perception"
    assert os.access(exe, os.X_OK) and not exe.read_text().startswith(f"#!{VENV}")

    probe = (
        "import json, sys\n"
        "import workcell, dreamup3d_perception, sim_bridge\n"
        "from dreamup3d_perception.checkpoint import default_model_dir\n"
        "from workcell.paths import package_file\n"
        "print(json.dumps({'modules': [workcell.__file__, dreamup3d_perception.__file__, sim_bridge.__file__],\n"
        "  'model': str(default_model_dir()), 'launch': str(package_file('sim_bridge', 'launch', 'sim.launch.yaml')),\n"
        "  'path': sys.path, 'prefix': sys.prefix}))\n"
    )
    res = subprocess.run(
        [exe.read_text().splitlines()[0][2:], "-c", probe], env=env, capture_output=True, text=True, timeout=120
    )
    assert res.returncode == 0, res.stderr[-3000:]
    seen = json.loads(res.stdout.strip().splitlines()[-1])
    assert all(Path(m).is_relative_to(prefix) for m in seen["modules"]), seen["modules"]
    assert Path(seen["model"]) == share / "models" / "dreamup3d_cpu"
    assert Path(seen["launch"]).is_relative_to(prefix / "sim_bridge")
    assert not [p for p in seen["path"] if p.startswith(str(REPO / "src"))], seen["path"]
    assert Path(seen["prefix"]) != VENV


def test_the_installed_node_publishes_objects_with_its_default_checkpoint(install) -> None:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import CameraInfo, Image
    from tf2_msgs.msg import TFMessage
    from vision_msgs.msg import Detection3DArray

    from sim_bridge.core import CameraConfig, SimConfig, Workcell
    from workcell import constants as C
    from workcell.env import apply_ros_environment
    from workcell.ros.conversions import (
        camera_model_to_info,
        matrix_to_transform_stamped,
        meters_to_depth_image,
        numpy_to_image,
        stamp_to_ns,
    )
    from workcell.ros.qos import latched_qos, sensor_qos

    prefix, env = install
    exe = prefix / "dreamup3d_perception" / "lib" / "dreamup3d_perception" / "dreamup3d_perception"
    cam = CameraConfig.d435(640, 480).look_at((0.62, 0.0, 0.50), (0.0, 0.0, 0.03))
    with Workcell(SimConfig(seed=0)) as wc:
        wc.reset(seed=2_000_321, n_objects=3, object_set="train")
        frame = wc.render(camera=cam, noise=True).frame

    apply_ros_environment()
    node_proc = subprocess.Popen(
        [str(exe)], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True
    )
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("colcon_install_test", context=context)
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(node)
    try:
        got: dict[int, Detection3DArray] = {}
        node.create_subscription(
            Detection3DArray,
            C.TOPIC_PERCEPTION_OBJECTS,
            lambda m: got.__setitem__(stamp_to_ns(m.header.stamp), m),
            sensor_qos(),
        )
        pub_c = node.create_publisher(Image, C.TOPIC_COLOR_IMAGE, sensor_qos())
        pub_d = node.create_publisher(Image, C.TOPIC_DEPTH_IMAGE, sensor_qos())
        pub_i = node.create_publisher(CameraInfo, C.TOPIC_DEPTH_INFO, sensor_qos())
        pub_tf = node.create_publisher(TFMessage, C.TOPIC_TF_STATIC, latched_qos(1))
        pub_tf.publish(
            TFMessage(
                transforms=[matrix_to_transform_stamped(frame.T_world_camera, C.FRAME_WORLD, C.FRAME_CAMERA_OPTICAL, 0)]
            )
        )

        def spin_until(pred, timeout_s: float) -> bool:  # noqa: ANN001
            deadline = time.monotonic() + timeout_s
            while not pred() and time.monotonic() < deadline and node_proc.poll() is None:
                ex.spin_once(timeout_sec=0.05)
            return bool(pred())

        ready = spin_until(lambda: pub_c.get_subscription_count() > 0 and pub_d.get_subscription_count() > 0, 90)
        assert ready, f"the installed node did not subscribe (exit code {node_proc.poll()})"
        stamp = 3_000_000_000_000
        for attempt in range(5):  # best effort: send the same stamped frame again if nothing came back
            st = stamp + attempt
            pub_i.publish(camera_model_to_info(frame.camera, st))
            pub_d.publish(meters_to_depth_image(frame.depth, st, C.FRAME_CAMERA_OPTICAL))
            pub_c.publish(numpy_to_image(frame.rgb, "rgb8", st, C.FRAME_CAMERA_OPTICAL))
            if spin_until(lambda: bool(got), 20):
                break
        assert got, f"no {C.TOPIC_PERCEPTION_OBJECTS} from the installed node (exit code {node_proc.poll()})"
        msg = next(iter(got.values()))
        assert msg.header.frame_id == C.FRAME_WORLD and len(msg.detections) >= 1
        for d in msg.detections:  # boxes on the table, of object size
            c, s = d.bbox.center.position, d.bbox.size
            assert abs(c.x) < 0.5 and abs(c.y) < 0.5 and -0.02 < c.z < 0.4 and 0.005 < max(s.x, s.y, s.z) < 0.5
        assert node_proc.poll() is None
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
        if node_proc.poll() is None:
            os.killpg(node_proc.pid, signal.SIGINT)
        try:
            out, _ = node_proc.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(node_proc.pid, signal.SIGKILL)
            out, _ = node_proc.communicate()
    assert node_proc.returncode == 0, out[-3000:]
    assert "Traceback" not in out, out[-3000:]
