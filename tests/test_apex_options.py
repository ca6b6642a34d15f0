"""The APEX inference options (apex_tracker.config.INFERENCE_FIELDS) are honoured or refused, the same way
through make_apex, `workcell evaluate --option` and the node's parameters; the merge changes what is published."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from apex_tracker.checkpoint import save_model
from apex_tracker.config import INFERENCE_FIELDS, MODEL_ALONE, get_preset
from apex_tracker.model import Apex
from apex_tracker.pipeline import OPTIONS, make_apex
from workcell.errors import ConfigError
from workcell.records import CameraModel, RGBDFrame


@pytest.fixture(autouse=True)
def _threads():
    torch.set_num_threads(1)
    torch.manual_seed(0)


@pytest.fixture()
def checkpoint(tmp_path):
    path = tmp_path / "model.pt"
    save_model(Apex(get_preset("test")), path)
    return path


def test_make_apex_applies_the_options_on_top_of_the_checkpoints_config(checkpoint):
    shipped = make_apex(checkpoint)
    assert shipped.cfg == get_preset("test")  # no option: the checkpoint's config as stored
    alone = make_apex(checkpoint, readout="masks", readout_size=0, merge_colour=0, merge_keep_id="false")
    assert alone.cfg.readout == "masks" and alone.cfg.readout_size == 0 and alone.cfg.merge_keep_id is False
    assert alone.cfg.merge_colour == 0.0 and isinstance(alone.cfg.merge_colour, float)  # JSON 0 -> the field's float
    assert alone.cfg.pres_threshold == shipped.cfg.pres_threshold  # the options not given stay the checkpoint's
    assert make_apex(checkpoint, **MODEL_ALONE).cfg == get_preset("test", **MODEL_ALONE)
    for bad in (
        {"readout": "best"},
        {"readout_size": "large"},
        {"readout_size": 2.5},
        {"merge_keep_id": "maybe"},
        {"readout": "masks"},
    ):  # the last: readout_size 64 needs the posterior readout
        with pytest.raises(ConfigError):
            make_apex(checkpoint, **bad)


def test_an_unknown_option_is_refused_with_the_valid_keys(checkpoint):
    with pytest.raises(ConfigError) as err:
        make_apex(checkpoint, no_such_option=1)
    msg = str(err.value)
    assert "no_such_option" in msg and "\n" not in msg
    assert all(k in msg for k in OPTIONS) and set(INFERENCE_FIELDS) < set(OPTIONS)
    with pytest.raises(ConfigError, match="image_size"):
        make_apex(checkpoint, image_size=64)  # a field of the network is not an inference option


def test_workcell_evaluate_refuses_an_unknown_option_in_one_line(tmp_path, capsys):
    from workcell.cli.main import main
    from workcell.datasets.synthetic import write_synthetic_dataset

    write_synthetic_dataset(tmp_path / "data", "pushing", n=1, res=32)
    rc = main(
        [
            "evaluate",
            str(tmp_path / "data"),
            "--pred",
            "apex",
            "--option",
            "no_such_option=1",
            "-o",
            str(tmp_path / "out"),
            "--no-progress",
        ]
    )
    err = capsys.readouterr().err.strip()
    assert rc != 0 and len(err.splitlines()) == 1
    assert "no_such_option" in err and all(k in err for k in INFERENCE_FIELDS)
    assert not (tmp_path / "out" / "metrics.json").exists()


def _push(n_frames: int = 2) -> list[RGBDFrame]:
    """The first frames of a rendered push (the pushing dataset's camera, 128x128), as the pipeline sees them."""
    from sim_bridge.core import CameraConfig, SimConfig, Workcell
    from sim_bridge.core.motions import PushConfig, push_episode

    S = 128
    cam = CameraConfig.d435(S, S).look_at((0.70, 0.0, 0.70), (-0.15, 0.0, 0.0))
    K = CameraModel(S, S, np.array([[S, 0, S / 2], [0, S, S / 2], [0, 0, 1.0]]))
    frames = []
    with Workcell(SimConfig(seed=0)) as wc:
        for t, shot in enumerate(push_episode(wc, 2_000_123, PushConfig(push_height=0.035), n_objects=2, camera=cam)):
            frames.append(RGBDFrame(shot.frame.rgb, np.zeros((S, S), np.float32), K, None, stamp_ns=t * 10**8))
            if len(frames) == n_frames:
                break
    return frames


def _touching_pairs_of_one_colour(labels: np.ndarray, rgb: np.ndarray, max_dist: float, min_border: int) -> set:
    """Pairs of foreground labels that share >= min_border 4-neighbour edges and whose mean colours (RGB in [0, 1])
    lie within max_dist: what merge_colour joins, counted here without the package's code."""
    col = {k: rgb[labels == k].mean(0) / 255.0 for k in np.unique(labels) if k}
    edges: dict[tuple[int, int], int] = {}
    for a, b in ((labels[:, 1:], labels[:, :-1]), (labels[1:], labels[:-1])):
        touch = (a != b) & (a > 0) & (b > 0)
        for x, y in zip(a[touch].tolist(), b[touch].tolist()):
            key = (min(x, y), max(x, y))
            edges[key] = edges.get(key, 0) + 1
    return {k for k, n in edges.items() if n >= min_border and np.linalg.norm(col[k[0]] - col[k[1]]) <= max_dist}


def test_merge_colour_0_publishes_the_touching_segments_of_one_colour_apart():
    """The shipped model on a rendered push: read without the merge, two touching segments of one colour exist;
    the shipped read publishes them under one id (each shipped segment a union of unmerged ones, fewer of them)."""
    shipped, unmerged = make_apex(), make_apex(merge_colour=0)
    cfg = shipped.cfg
    assert cfg.merge_colour > 0 and unmerged.cfg.merge_colour == 0.0
    seen = 0
    for frame in _push():
        a, b = shipped.process(frame).instance_mask, unmerged.process(frame).instance_mask
        pairs = _touching_pairs_of_one_colour(b.astype(np.int64), frame.rgb, cfg.merge_colour, cfg.merge_min_border)
        if not pairs:
            continue
        seen += 1
        assert not np.array_equal(a, b)
        for x, y in pairs:  # one published id over both
            assert len(np.unique(a[(b == x) | (b == y)])) == 1
        for k in np.unique(b):  # merging only joins: every unmerged segment lies inside one shipped segment
            assert len(np.unique(a[b == k])) == 1
        assert len(np.unique(a)) < len(np.unique(b))
    assert seen, "no frame with two touching segments of one colour: the case this test is about"


@pytest.fixture()
def ros_context():
    import rclpy

    from workcell.env import apply_ros_environment

    apply_ros_environment()
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.shutdown(context=ctx)


def test_node_parameters_set_the_options_at_start_and_at_run_time(checkpoint, ros_context):
    from rclpy.parameter import Parameter

    from apex_tracker.node import ApexNode

    def node(*params: str) -> ApexNode:
        return ApexNode(
            make_apex(checkpoint), context=ros_context, cli_args=["--ros-args", *sum((["-p", p] for p in params), [])]
        )

    n = node("readout:=masks", "readout_size:=0", "merge_colour:=0")
    try:
        assert (
            n.pipeline.cfg.readout == "masks"
            and n.pipeline.cfg.readout_size == 0
            and n.pipeline.cfg.merge_colour == 0.0
        )
        assert n.get_parameter("pres_threshold").value == get_preset("test").pres_threshold  # the checkpoint's
        assert n.set_parameters([Parameter("merge_colour", value=0.3)])[0].successful
        assert n.pipeline.cfg.merge_colour == 0.3
        bad = n.set_parameters([Parameter("readout_size", value=48)])[0]  # with the masks readout: refused
        assert not bad.successful and "readout_size" in bad.reason and n.pipeline.cfg.readout_size == 0
    finally:
        n.destroy_node()
    with pytest.raises(ConfigError, match="readout"):
        node("readout:=best")
