"""workcell.ros.params.declare_config: dataclass config <-> ROS parameters of a real rclpy node."""

from __future__ import annotations

from dataclasses import dataclass, field

import pytest

from workcell.errors import ConfigError


@dataclass
class Inner:
    gain: float = 0.5


@dataclass
class Cfg:
    """A config as components write them."""

    checkpoint: str = ""
    threads: int = 1
    rate_hz: float = 10.0
    enabled: bool = True
    topics: list[str] = field(default_factory=list)
    sizes: tuple[float, ...] = (0.1, 0.2)
    inner: Inner = field(default_factory=Inner)
    note: str = field(default="x", metadata={"help": "from metadata"})

    def validate(self) -> None:
        if self.threads < 1:
            raise ConfigError(f"threads must be >= 1, got {self.threads}")


@pytest.fixture()
def make_node():
    import rclpy
    from rclpy.node import Node

    from workcell.env import apply_ros_environment

    apply_ros_environment()
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    nodes = []

    def make(*params: str) -> Node:
        n = Node(f"params_test_{len(nodes)}", context=ctx, cli_args=["--ros-args", *sum((["-p", p] for p in params), [])])
        nodes.append(n)
        return n

    yield make
    for n in nodes:
        n.destroy_node()
    rclpy.shutdown(context=ctx)


def test_defaults_overrides_and_descriptions(make_node) -> None:  # noqa: ANN001
    from workcell.ros.params import declare_config

    node = make_node()
    cfg = declare_config(node, Cfg, {"threads": "torch threads", "inner.gain": "the gain"})
    assert cfg == Cfg()
    assert node.describe_parameter("threads").description == "torch threads"
    assert node.describe_parameter("inner.gain").description == "the gain"
    assert node.describe_parameter("note").description == "from metadata"
    assert node.describe_parameter("rate_hz").read_only

    node = make_node("rate_hz:=5", "threads:=3", "topics:=[/a, /b]", "sizes:=[1.5, 2.5]", "inner.gain:=2.0",
                     "enabled:=false", "checkpoint:=models/x")
    cfg = declare_config(node, Cfg)
    assert cfg.rate_hz == 5.0 and isinstance(cfg.rate_hz, float)
    assert (cfg.threads, cfg.topics, cfg.sizes, cfg.inner.gain, cfg.enabled, cfg.checkpoint) == (
        3, ["/a", "/b"], (1.5, 2.5), 2.0, False, "models/x")
    from rclpy.parameter import Parameter

    res = node.set_parameters([Parameter("threads", value=4)])
    assert not res[0].successful  # read-only


@pytest.mark.parametrize(
    "param,match",
    [("threads:=abc", "'threads' must be an integer"), ("rate_hz:=fast", "'rate_hz' must be a number"),
     ("threads:=0", "threads must be >= 1"), ("enabled:=3", "'enabled' must be a bool")],
)
def test_bad_values_give_one_line_config_errors(make_node, param: str, match: str) -> None:  # noqa: ANN001
    from workcell.ros.params import declare_config

    with pytest.raises(ConfigError, match=match):
        declare_config(make_node(param), Cfg)
