"""`workcell demo` end to end (separate processes over DDS: sim_bridge, rearrange_planner, recorder),
with the geometric perception and two objects to keep it short: it prints the per-object table,
writes the report (PNG + Markdown + result.json) and a bag whose first frame can serve as a goal."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[1]


def test_demo_runs_and_reports(tmp_path):
    from workcell.env import ros_environment

    out = tmp_path / "demo"
    exe = Path(sys.executable).parent / "workcell"
    proc = subprocess.run([str(exe), "demo", "--perception", "geometric", "--objects", "2", "--out", str(out)],
                          env=ros_environment(), capture_output=True, text=True, timeout=570)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    text = proc.stdout
    for needle in ("[1/6]", "[6/6]", "Result per object", "bag    :", "report :"):
        assert needle in text, text[-2000:]
    res = json.loads((out / "result.json").read_text())
    assert {o["name"] for o in res["objects"]} == {"potted_meat_can", "tomato_soup_can"}
    # the closed loop moved the objects towards the goal; full success on this episode is usual, but
    # a plan can end 'stuck' with an object a few cm off (e.g. on a starved CPU): success rates are
    # measured by `workcell bench rearrange`, not here
    assert any(o["success"] for o in res["objects"]), res
    assert res["mean_distance_m"] <= 0.1, res
    for f in ("report.md", "overview.png", "goal_color.png", "final_perception.png", "start_ground_truth.png"):
        assert (out / f).is_file(), f
    assert "| potted_meat_can |" in (out / "report.md").read_text()
    assert "[rearrange_planner]" in (out / "launch.log").read_text()  # the nodes' log, kept for a post-mortem
    # the bag is closed and readable, and its frames can be goal frames (SetGoal SOURCE_BAG)
    assert (out / "bag" / "metadata.yaml").is_file()
    from rearrange_planner.frames import frame_from_bag

    frame = frame_from_bag(out / "bag")
    assert frame.rgb.shape == (480, 640, 3) and frame.T_world_camera is not None
    assert (frame.depth > 0).mean() > 0.5
    # the bag alone reproduces the numbers the live run printed (ground truth at the goal frame and at the end)
    from rearrange_planner.bag_score import score_bag

    offline = {o["name"]: o for o in score_bag(out / "bag")["objects"]}
    for o in res["objects"]:
        assert abs(offline[o["name"]]["distance_m"] - o["distance_m"]) <= 0.002, (o, offline[o["name"]])
        assert np.allclose(offline[o["name"]]["goal_xy"], o["goal_xy"], atol=0.002)


def test_demo_refuses_a_missing_checkpoint(tmp_path):
    from workcell.env import ros_environment

    exe = Path(sys.executable).parent / "workcell"
    proc = subprocess.run([str(exe), "demo", "--perception", "dreamup3d", "--checkpoint", str(tmp_path / "nope.pt"),
                           "--out", str(tmp_path / "d")], env=ros_environment(), capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 1
    assert "checkpoint" in proc.stderr and "is missing" in proc.stderr and "--perception geometric" in proc.stderr
    assert "Traceback" not in proc.stderr
