"""One default per topic: every tool and node reads the camera topics of workcell.constants.

An RGB-D consumer (the dreamup3d_perception node, the planner's camera, `workcell replay`, frames from bags,
the synchronizer example) reads TOPIC_RGBD_INFO, the aligned depth's camera_info, beside TOPIC_COLOR_IMAGE and
TOPIC_DEPTH_IMAGE; the colour-only APEX node reads TOPIC_COLOR_INFO. The parameter files carry the same
values, and no module spells a camera topic itself.
"""

from __future__ import annotations

import argparse
import ast
from pathlib import Path

import pytest
import yaml

from workcell import constants as C

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / "src"


def _declared_default(node_file: Path, parameter: str) -> str:
    """The value of ``declare_parameter(parameter, NAME, ...)`` in a node file, NAME read from workcell.constants."""
    for call in ast.walk(ast.parse(node_file.read_text())):
        if (
            isinstance(call, ast.Call)
            and getattr(call.func, "attr", "") == "declare_parameter"
            and isinstance(call.args[0], ast.Constant)
            and call.args[0].value == parameter
        ):
            default = call.args[1]
            assert isinstance(default, ast.Name), f"{node_file.name}: {parameter} is not a workcell.constants name"
            return getattr(C, default.id)
    raise AssertionError(f"{node_file.name} declares no {parameter}")


def _params(config: str, node: str) -> dict:
    return yaml.safe_load((REPO / "ros_ws" / "config" / config).read_text())[f"/**/{node}"]["ros__parameters"]


def test_rgbd_consumers_read_the_aligned_depth_camera_info() -> None:
    from workcell.bags import cli_replay
    from workcell.bags.frames import FrameConfig
    from workcell.bags.replay import ReplayConfig

    assert C.TOPIC_RGBD_INFO == C.TOPIC_DEPTH_INFO == "/camera/camera/aligned_depth_to_color/camera_info"
    parser = argparse.ArgumentParser()
    cli_replay.add_arguments(parser)
    replay_cli = parser.parse_args(["bag", "--through", "geometric", "-o", "out"])
    frames, replay = FrameConfig(), ReplayConfig(pipeline="geometric", output="out")
    for color, depth, info in (
        (frames.color_topic, frames.depth_topic, frames.info_topic),
        (replay.color_topic, replay.depth_topic, replay.info_topic),
        (replay_cli.color_topic, replay_cli.depth_topic, replay_cli.info_topic),
    ):
        assert (color, depth, info) == (C.TOPIC_COLOR_IMAGE, C.TOPIC_DEPTH_IMAGE, C.TOPIC_RGBD_INFO)

    node = SRC / "dreamup3d_perception" / "dreamup3d_perception" / "node.py"
    params = _params("dreamup3d.yaml", "dreamup3d_perception")
    for name, value in (
        ("color_topic", C.TOPIC_COLOR_IMAGE),
        ("depth_topic", C.TOPIC_DEPTH_IMAGE),
        ("camera_info_topic", C.TOPIC_RGBD_INFO),
    ):
        assert _declared_default(node, name) == params[name] == value, name


def test_the_colour_only_apex_node_reads_the_colour_camera_info() -> None:
    node = SRC / "apex_tracker" / "apex_tracker" / "node.py"
    params = _params("apex.yaml", "apex_tracker")
    assert _declared_default(node, "color_topic") == params["color_topic"] == C.TOPIC_COLOR_IMAGE
    assert _declared_default(node, "camera_info_topic") == params["camera_info_topic"] == C.TOPIC_COLOR_INFO


def test_the_planner_camera_subscribes_the_rgbd_topics() -> None:
    text = (SRC / "rearrange_planner" / "rearrange_planner" / "ros_io.py").read_text()
    assert "C.TOPIC_RGBD_INFO" in text and "TOPIC_COLOR_INFO" not in text


# the only modules that use TOPIC_COLOR_INFO: the camera's publishers (simulator, synthetic camera),
# benchmarks that count both camera_infos, and the colour-only APEX node
COLOR_INFO_USERS = {
    "workcell/workcell/constants.py",
    "sim_bridge/sim_bridge/node.py",
    "sim_bridge/sim_bridge/bench.py",
    "workcell/workcell/bags/synthetic_publisher.py",
    "workcell/workcell/bags/bench.py",
    "apex_tracker/apex_tracker/node.py",
}
MODULES = sorted(SRC.rglob("*.py"))


@pytest.mark.parametrize("path", MODULES, ids=[str(p.relative_to(SRC)) for p in MODULES])
def test_camera_topics_come_from_the_constants(path: Path) -> None:
    tree = ast.parse(path.read_text())
    docstrings = {
        id(n.body[0].value)
        for n in ast.walk(tree)
        if isinstance(n, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef)
        and n.body
        and isinstance(n.body[0], ast.Expr)
        and isinstance(n.body[0].value, ast.Constant)
    }
    rel = str(path.relative_to(SRC))
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings:
            assert rel == "workcell/workcell/constants.py" or "/camera/camera/" not in node.value, (
                f"{rel}:{node.lineno} spells a camera topic: use workcell.constants"
            )
        if (
            isinstance(node, ast.Name | ast.Attribute)
            and getattr(node, "id", getattr(node, "attr", "")) == "TOPIC_COLOR_INFO"
        ):
            assert rel in COLOR_INFO_USERS, (
                f"{rel}:{node.lineno} reads the colour camera_info; RGB-D tools read TOPIC_RGBD_INFO"
            )
