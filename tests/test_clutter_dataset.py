"""The clutter dataset kind with the real simulator: two 640x480 test-split scenes, their format, their
ground truth, and the held-out catalogue."""

from __future__ import annotations

import numpy as np
import pytest

from dreamup3d_perception.preprocess import frame_points
from dreamup3d_perception.robot_filter import panda
from sim_bridge.core import procedural
from sim_bridge.datasets.clutter import catalogue
from sim_bridge.datasets.generate import GenerateRequest, generate
from workcell.datasets import KEYS, SEED_BASES, load_split, read_meta
from workcell.datasets.loader import frame_from_sample, objects_from_sample
from workcell.metrics import Box3D


@pytest.fixture(scope="module")
def clutter(tmp_path_factory):
    out = tmp_path_factory.mktemp("clutter")
    entry = generate(GenerateRequest("clutter", out, "test", 2, workers=1, overrides={"n_points": 256}, progress=False))
    return out, entry


def test_clutter_format_and_ground_truth(clutter):
    out, entry = clutter
    assert entry["complete"] and (out / "test" / "DONE").is_file()
    ds = load_split(out, "test", require_done=True)
    assert len(ds) == 2 and ds.seeds == [SEED_BASES["test"], SEED_BASES["test"] + 1]
    meta = read_meta(out)
    assert meta["kind"] == "clutter" and meta["object_set"] == "train"
    assert {"bowl_0", "mug_0", "banana_0", "plate_0", "book_0", "apple"} <= set(meta["catalogue"])
    any_contact = False
    for s in ds:
        assert set(KEYS["clutter"]) <= set(s)
        V, n = 4, len(s["names"])
        assert 6 <= n <= 12  # the test split's object counts
        assert len(set(s["names"].tolist())) == n and set(s["names"].tolist()) <= set(meta["catalogue"])
        assert s["rgb"].shape == (V, 480, 640, 3) and s["rgb"].dtype == np.uint8
        assert s["depth"].shape == (V, 480, 640) and s["depth"].dtype == np.float32
        assert s["mask"].shape == (V, 480, 640) and s["mask"].dtype == np.uint16
        assert s["robot_mask"].shape == (V, 480, 640) and s["robot_mask"].any()
        assert not (s["robot_mask"] & (s["mask"] > 0)).any()  # robot pixels are no object's
        assert set(np.unique(s["mask"])) <= {0, *s["mask_ids"].tolist()}
        # every object is seen in some view, with depth where its mask is
        for k in s["mask_ids"]:
            seen = s["mask"] == k
            assert seen.any()
            assert (s["depth"][seen] > 0).mean() > 0.5  # the noise model drops edges and grazing pixels
        # poses on the table, surface points inside their boxes
        assert np.all(s["poses"][:, 2] > 0) and s["gt_points"].shape == (n, 256, 3)
        for o, pts in zip(objects_from_sample(s), s["gt_points"]):
            assert Box3D.from_pose(o.pose, o.size).contains(pts.astype(float), tol=3e-3).mean() > 0.99
        c = s["contacts"]
        assert c.shape == (n, n) and np.array_equal(c, c.T) and not c.diagonal().any()
        assert s["on_table"].shape == (n,) and s["on_table"].sum() >= 1
        any_contact |= bool(c.any())
        f = frame_from_sample(s, view=1)
        assert (f.camera.width, f.camera.height) == (640, 480)
        # the robot's proprioception travels with the frame, and its self-filter finds the arm's pixels
        assert f.robot is not None and f.robot.joint_positions.shape == (9,)
        assert np.allclose(f.robot.T_world_base[:3, :3], np.eye(3))
        for v in range(V):
            pts, _, idx = frame_points(frame_from_sample(s, view=v), 4)
            on_robot = panda().near(pts, f.robot, margin_m=0.02)
            robot_px = s["robot_mask"][v].reshape(-1)[idx]
            assert on_robot[~robot_px].mean() < 0.02
            if robot_px.sum() > 100:
                assert on_robot[robot_px].mean() > 0.9
    assert any_contact


def test_heldout_catalogue_is_disjoint():
    train, held = catalogue("train"), catalogue("heldout")
    assert len(held) >= 12 and len(train) >= 30  # enough for 12 distinct objects a scene
    assert not set(train) & set(held)
    fam = {s.family for s in procedural.TRAIN.values()}
    assert not fam & {s.family for s in procedural.HELDOUT.values()}
    # every procedural object builds: a closed-enough mesh and convex parts around it
    for spec in [*procedural.TRAIN.values(), *procedural.HELDOUT.values()]:
        shape = procedural.build(spec)
        lo, hi = shape.mesh.extents()
        assert np.allclose((lo + hi) / 2, 0, atol=1e-6) and np.all(shape.size > 0.005)
        parts = np.concatenate(shape.hulls)
        assert np.all(parts.min(0) >= lo - 0.01) and np.all(parts.max(0) <= hi + 0.01)
