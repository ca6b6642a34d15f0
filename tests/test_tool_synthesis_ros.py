"""The tool_synthesis node in its own process (through `workcell launch` and ros_ws/launch/tool_synthesis.launch.yaml),
called over real DDS: ~/imagine answers a task image with a closed mesh, the success estimate and the step count,
publishes the morph as markers, refuses a wrong image size or encoding with a clear message (counted on
/diagnostics) and keeps serving."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
LAUNCH = REPO / "ros_ws" / "launch" / "tool_synthesis.launch.yaml"


@pytest.fixture(scope="module")
def small_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A test-preset model (32 x 32 task images), trained for a few steps on a tiny generated split."""
    from tool_synthesis.config import preset
    from tool_synthesis.dataset import ToolsDataConfig, generate_split
    from tool_synthesis.train import train

    root = tmp_path_factory.mktemp("tools_ros")
    small = ToolsDataConfig(task_res=32, tool_res=32, mesh_segments=4)
    generate_split(root / "data", "train", 16, cfg=small, progress=False)
    generate_split(root / "data", "val", 8, cfg=small, progress=False)
    return train(preset("test"), root / "data", root / "run", quiet=True)


@pytest.mark.ros
def test_imagine_service_over_dds(small_checkpoint: Path) -> None:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from visualization_msgs.msg import Marker, MarkerArray
    from workcell_msgs.srv import Imagine

    from tool_synthesis.geometry import Mesh, mesh_problems
    from tool_synthesis.scenarios import Task, task_image
    from workcell import constants as C
    from workcell.env import apply_ros_environment
    from workcell.launch.session import LaunchSession
    from workcell.ros.conversions import numpy_to_image
    from workcell.ros.diagnostics import status_values
    from workcell.ros.qos import reliable_qos

    apply_ros_environment()
    with LaunchSession(LAUNCH, {"checkpoint": str(small_checkpoint)}) as session:
        context = rclpy.Context()
        rclpy.init(context=context)
        try:
            node = rclpy.create_node("tool_synthesis_test", context=context)
            ex = SingleThreadedExecutor(context=context)
            ex.add_node(node)
            markers: list[MarkerArray] = []
            diags: list[dict[str, str]] = []
            node.create_subscription(MarkerArray, "/tool_synthesis/markers", markers.append, reliable_qos(1))

            def on_diag(m: DiagnosticArray) -> None:
                diags.extend(status_values(s) for s in m.status if "tool_synthesis" in s.name)

            node.create_subscription(DiagnosticArray, C.TOPIC_DIAGNOSTICS, on_diag, reliable_qos(10))

            def spin_until(pred, timeout: float) -> bool:  # noqa: ANN001
                deadline = time.monotonic() + timeout
                while not pred() and time.monotonic() < deadline:
                    ex.spin_once(timeout_sec=0.05)
                return pred()

            cli = node.create_client(Imagine, "/tool_synthesis/imagine")
            assert cli.wait_for_service(timeout_sec=120), session.tail()

            def call(req: Imagine.Request) -> Imagine.Response:
                fut = cli.call_async(req)
                assert spin_until(fut.done, 60), session.tail()
                return fut.result()

            task = Task("D", (0.0, 0.7), np.array([[-0.7, 0.2, 0.15, 0.62]]))
            img = task_image(task, 32)
            res = call(Imagine.Request(task_image=numpy_to_image(img, "rgb8"), max_steps=50))
            assert res.success, res.message
            verts = np.array([[p.x, p.y, p.z] for p in res.mesh.vertices])
            faces = np.array([list(t.vertex_indices) for t in res.mesh.triangles])
            assert len(verts) > 0 and mesh_problems(Mesh(verts, faces)) == []
            assert 0.0 <= res.success_estimate <= 1.0 and res.steps <= 50
            assert res.reached_threshold == (res.success_estimate >= 0.997)
            assert spin_until(lambda: markers, 20), "no markers"
            kinds = {m.ns for m in markers[-1].markers}
            assert kinds == {"morph", "tool"} and all(m.type == Marker.TRIANGLE_LIST for m in markers[-1].markers)
            assert all(len(m.points) == 3 * len(faces) for m in markers[-1].markers)

            # bad input: a wrong size and a wrong encoding get an answer that says why; the node keeps serving
            bad = call(Imagine.Request(task_image=numpy_to_image(task_image(task, 64), "rgb8")))
            assert not bad.success and "32x32" in bad.message, bad.message
            mono = call(Imagine.Request(task_image=numpy_to_image(img[..., 0].copy(), "mono8")))
            assert not mono.success and "mono8" in mono.message, mono.message
            assert spin_until(lambda: diags and int(diags[-1].get("rejected", 0)) >= 2, 20), diags[-1:]
            again = call(Imagine.Request(task_image=numpy_to_image(img[..., ::-1].copy(), "bgr8"), max_steps=5))
            assert again.success and again.steps <= 5
            assert session.proc.poll() is None
        finally:
            ex.shutdown()
            node.destroy_node()
            rclpy.shutdown(context=context)
