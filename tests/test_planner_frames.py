"""Goal frames from image files: a simulated frame written by save_frame_files reads back the
same (colour exact, depth to the millimetre, camera and pose exact), parses into the same goal,
and bad files are refused with errors that name the file."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rearrange_planner.frames import frame_from_files, save_frame_files
from workcell.errors import InputError


@pytest.fixture(scope="module")
def sim_frame():
    from sim_bridge.core import SimConfig, Workcell

    with Workcell(SimConfig()) as wc:
        wc.reset(seed=2_100_000, names=["potted_meat_can", "tomato_soup_can"])
        return wc.render(noise=True).frame


def test_frame_files_round_trip_and_same_goal(sim_frame, tmp_path):
    from rearrange_planner.core import PipelinePerception, goal_from_frame
    from workcell.pipelines import make_pipeline

    c, d, j = save_frame_files(sim_frame, tmp_path, "goal")
    back = frame_from_files(c, d, j)
    np.testing.assert_array_equal(back.rgb, sim_frame.rgb)
    assert np.abs(back.depth - sim_frame.depth).max() <= 0.0005 + 1e-6
    np.testing.assert_allclose(back.camera.K, sim_frame.camera.K)
    np.testing.assert_allclose(back.T_world_camera, sim_frame.T_world_camera)
    perception = PipelinePerception(make_pipeline("geometric"), frames=lambda: sim_frame)
    a = goal_from_frame(perception, sim_frame, "live")
    perception.pipeline.reset()
    b = goal_from_frame(perception, back, "files")
    assert len(a.objects) == len(b.objects) == 2
    for oa, ob in zip(sorted(a.objects, key=lambda o: o.xy[1]), sorted(b.objects, key=lambda o: o.xy[1])):
        assert np.linalg.norm(oa.xy - ob.xy) < 0.003


def test_bad_goal_files_are_refused_with_the_file_named(sim_frame, tmp_path):
    c, d, j = save_frame_files(sim_frame, tmp_path, "g")
    with pytest.raises(InputError, match="missing.png: no such image file"):
        frame_from_files(tmp_path / "missing.png", d, j)
    (tmp_path / "bad.png").write_bytes(b"not a png")
    with pytest.raises(InputError, match="bad.png: not a readable image"):
        frame_from_files(c, tmp_path / "bad.png", j)
    with pytest.raises(InputError, match="does not match colour"):
        frame_from_files(c, tmp_path / "small.npy", j) if np.save(tmp_path / "small.npy", np.ones((4, 4))) is None else None
    cam = json.loads(j.read_text())
    del cam["T_world_camera"]
    (tmp_path / "cam.json").write_text(json.dumps(cam))
    with pytest.raises(InputError, match="T_world_camera"):
        frame_from_files(c, d, tmp_path / "cam.json")
