"""The ``tool_synthesis`` node: a service that imagines a tool for a task image, and the morph as markers.

Service ``~/imagine`` (workcell_msgs/srv/Imagine): task image in (rgb8 / bgr8, the model's task size),
optional start tool; out: the imagined mesh (shape_msgs/Mesh, tool frame), the success estimate, the
number of steps. ``~/markers`` (visualization_msgs/MarkerArray): after each call, the tool at
``morph_frames`` points of the morph as TRIANGLE_LIST markers in ``frame_id``, side by side along +x
(namespace ``morph``, one id per frame) and the final tool (namespace ``tool``). Bad input gets
``success = false`` with the reason in ``message``, is counted on /diagnostics, and the node keeps running.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from geometry_msgs.msg import Point
from rclpy.node import Node
from shape_msgs.msg import Mesh as MeshMsg
from shape_msgs.msg import MeshTriangle
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray
from workcell_msgs.srv import Imagine

from tool_synthesis.geometry import Mesh
from workcell.errors import ConfigError, InputError
from workcell.ros.conversions import image_to_numpy


@dataclass
class NodeConfig:
    """Parameters of the node (each a read-only ROS parameter)."""

    checkpoint: str = field(
        default="",
        metadata={"help": "model.pt; empty = the shipped model (share/tool_synthesis/models/tool_synthesis_cpu)"},
    )
    setup: str = field(
        default="task_driven", metadata={"help": "task_driven | task_unaware: which trained setup imagines"}
    )
    threads: int = field(default=1, metadata={"help": "torch threads"})
    max_steps: int = field(
        default=10000, metadata={"help": "largest number of activation-maximisation steps (thesis 10,000)"}
    )
    threshold: float = field(
        default=0.997, metadata={"help": "stop when the success estimate reaches this (thesis 0.997)"}
    )
    lr: float = field(default=0.01, metadata={"help": "step size eta (thesis 0.01)"})
    optimizer: str = field(default="adam", metadata={"help": "adam | sgd"})
    morph_frames: int = field(default=8, metadata={"help": "meshes of the morph published as markers"})
    frame_id: str = field(default="world", metadata={"help": "frame of the markers"})
    marker_spacing_m: float = field(default=0.6, metadata={"help": "distance between the morph's markers along +x"})

    def validate(self) -> None:
        if self.setup not in ("task_driven", "task_unaware"):
            raise ConfigError(f"parameter 'setup' must be task_driven or task_unaware, got {self.setup!r}")
        if self.optimizer not in ("adam", "sgd"):
            raise ConfigError(f"parameter 'optimizer' must be adam or sgd, got {self.optimizer!r}")
        if self.max_steps < 0 or self.threads < 1 or self.morph_frames < 2 or not 0 < self.threshold < 1:
            raise ConfigError("parameters: max_steps >= 0, threads >= 1, morph_frames >= 2, 0 < threshold < 1")


def image_msg_to_rgb(msg) -> np.ndarray:  # noqa: ANN001 - sensor_msgs/Image
    """sensor_msgs/Image rgb8 / bgr8 -> (H, W, 3) uint8 RGB (InputError otherwise)."""
    a = image_to_numpy(msg, expected_encodings=("rgb8", "bgr8"))
    return np.ascontiguousarray(a[..., ::-1]) if msg.encoding == "bgr8" else a


def mesh_to_msg(mesh: Mesh) -> MeshMsg:
    return MeshMsg(
        triangles=[MeshTriangle(vertex_indices=[int(i) for i in f]) for f in mesh.faces],
        vertices=[Point(x=float(v[0]), y=float(v[1]), z=float(v[2])) for v in mesh.vertices],
    )


def mesh_marker(mesh: Mesh, ns: str, marker_id: int, frame_id: str, offset_x: float, rgba: tuple, stamp) -> Marker:  # noqa: ANN001
    """A TRIANGLE_LIST marker of ``mesh`` moved by ``offset_x`` along x."""
    m = Marker()
    m.header.frame_id = frame_id
    m.header.stamp = stamp
    m.ns, m.id, m.type, m.action = ns, marker_id, Marker.TRIANGLE_LIST, Marker.ADD
    m.pose.position.x = float(offset_x)
    m.pose.orientation.w = 1.0
    m.scale.x = m.scale.y = m.scale.z = 1.0
    m.color = ColorRGBA(r=float(rgba[0]), g=float(rgba[1]), b=float(rgba[2]), a=float(rgba[3]))
    v = mesh.vertices
    m.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in v[mesh.faces.reshape(-1)]]
    return m


class ToolSynthesisNode(Node):
    """Serves ``~/imagine`` and publishes ``~/markers``; loads the model once at start."""

    def __init__(self, **kwargs) -> None:  # noqa: ANN003
        super().__init__("tool_synthesis", **kwargs)
        import torch

        from tool_synthesis.config import ImagineConfig
        from tool_synthesis.imagine import Imaginer
        from workcell.ros.diagnostics import NodeStats, attach_diagnostics
        from workcell.ros.params import declare_config

        self.cfg = declare_config(self, NodeConfig)
        torch.set_num_threads(self.cfg.threads)
        self.stats = NodeStats(name=self.get_fully_qualified_name(), hardware_id="tool_synthesis")
        attach_diagnostics(self, self.stats)
        imagine = ImagineConfig(
            lr=self.cfg.lr,
            max_steps=self.cfg.max_steps,
            threshold=self.cfg.threshold,
            optimizer=self.cfg.optimizer,
            morph_frames=self.cfg.morph_frames,
        )
        self.imaginer = Imaginer.from_checkpoint(self.cfg.checkpoint or None, self.cfg.setup, imagine)
        self.stats.set_value("setup", self.cfg.setup)
        self.stats.set_value("task image size", self.imaginer.cfg.model.task_res)
        self.markers = self.create_publisher(MarkerArray, "~/markers", 1)
        self.create_service(Imagine, "~/imagine", self._on_imagine)
        self.get_logger().info(
            f"ready: {self.cfg.setup} model, task images {self.imaginer.cfg.model.task_res}x"
            f"{self.imaginer.cfg.model.task_res} rgb8, up to {self.cfg.max_steps} steps"
        )

    def _on_imagine(self, request, response):  # noqa: ANN001, ANN202
        from dataclasses import replace

        t0 = time.monotonic()
        self.stats.frame_in()
        try:
            task = image_msg_to_rgb(request.task_image)
            start = None
            if request.start_tool_image.width or request.start_tool_silhouette.width:
                from workcell.ros.conversions import image_to_numpy

                start = (
                    image_msg_to_rgb(request.start_tool_image),
                    image_to_numpy(request.start_tool_silhouette, expected_encodings=("mono8",)),
                )
            imaginer = self.imaginer
            if request.max_steps:
                imaginer.imagine_cfg = replace(self.imaginer.imagine_cfg, max_steps=int(request.max_steps))
            try:
                result = imaginer.imagine(task, start)
            finally:
                imaginer.imagine_cfg = replace(imaginer.imagine_cfg, max_steps=self.cfg.max_steps)
        except InputError as exc:
            reason = self.stats.rejected(exc)
            self.get_logger().warning(f"imagine: rejected: {reason}")
            response.success, response.message = False, str(exc)
            return response
        response.success = True
        response.mesh = mesh_to_msg(result.mesh)
        response.success_estimate = float(result.success_estimate)
        response.reached_threshold = bool(result.success_estimate >= self.imaginer.imagine_cfg.threshold)
        response.steps = int(result.steps)
        response.message = f"success estimate {result.success_estimate:.4f} after {result.steps} steps"
        self._publish_morph(result)
        self.stats.frame_out(latency_s=time.monotonic() - t0)
        return response

    def _publish_morph(self, result) -> None:  # noqa: ANN001
        stamp = self.get_clock().now().to_msg()
        arr = MarkerArray()
        n = len(result.morph)
        for i, (mesh, s) in enumerate(zip(result.morph, result.morph_success)):
            rgba = (1.0 - s, s, 0.2, 0.9)  # red (unsuitable) to green (suitable)
            arr.markers.append(
                mesh_marker(
                    mesh, "morph", i, self.cfg.frame_id, (i - (n - 1) / 2) * self.cfg.marker_spacing_m, rgba, stamp
                )
            )
        arr.markers.append(mesh_marker(result.mesh, "tool", 0, self.cfg.frame_id, 0.0, (0.2, 0.6, 0.9, 1.0), stamp))
        self.markers.publish(arr)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``tool_synthesis`` console script."""
    from workcell.ros.runner import spin_node

    return spin_node(ToolSynthesisNode, argv)


if __name__ == "__main__":
    import sys

    sys.exit(main())
