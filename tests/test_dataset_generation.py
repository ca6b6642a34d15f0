"""Dataset generation with the real simulator (tiny sizes), the on-disk format and the loader."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sim_bridge.datasets.generate import GenerateRequest, generate
from workcell.datasets import KEYS, SEED_BASES, load_split, read_meta
from workcell.datasets.loader import frame_from_sample, objects_from_sample
from workcell.errors import DatasetError

SMALL = {"resolution": 48, "n_points": 64}


def _check_keys(sample: dict, kind: str) -> None:
    assert set(KEYS[kind]) <= set(sample), set(KEYS[kind]) - set(sample)


@pytest.fixture(scope="module")
def tabletop(tmp_path_factory):
    out = tmp_path_factory.mktemp("tabletop")
    entry = generate(GenerateRequest("tabletop", out, "test", 2, workers=1, overrides=SMALL, progress=False))
    return out, entry


def test_tabletop_format(tabletop):
    out, entry = tabletop
    assert entry["complete"] and (out / "test" / "DONE").is_file()
    ds = load_split(out, "test", require_done=True)
    assert len(ds) == 2 and ds.seeds == [SEED_BASES["test"], SEED_BASES["test"] + 1]
    s = ds[0]
    _check_keys(s, "tabletop")
    V, n = 4, len(s["names"])
    assert 2 <= n <= 4
    assert s["rgb"].shape == (V, 48, 48, 3) and s["rgb"].dtype == np.uint8
    assert s["depth"].shape == (V, 48, 48) and s["depth"].dtype == np.float32 and np.all(np.isfinite(s["depth"]))
    assert s["mask"].dtype == np.uint16 and set(np.unique(s["mask"])) <= {0, *s["mask_ids"].tolist()}
    assert s["K"].shape == (V, 3, 3) and s["T_world_camera"].shape == (V, 4, 4)
    assert s["poses"].shape == (n, 7) and s["sizes"].shape == (n, 3) and s["gt_points"].shape == (n, 64, 3)
    # ground-truth surface points lie inside their object's box
    from workcell.metrics import Box3D

    for o, pts in zip(objects_from_sample(s), s["gt_points"]):
        assert Box3D.from_pose(o.pose, o.size).contains(pts.astype(float), tol=2e-3).mean() > 0.99
    f = frame_from_sample(s, view=2)
    assert f.camera.width == 48 and np.allclose(f.T_world_camera, s["T_world_camera"][2])
    meta = read_meta(out)
    assert meta["kind"] == "tabletop" and meta["generator"]["resolution"] == 48 and "apple" in meta["catalogue"]


def test_resume_skips_existing_and_refuses_other_config(tabletop):
    out, _ = tabletop
    before = {p: p.stat().st_mtime_ns for p in (out / "test").glob("*.npz")}
    entry = generate(GenerateRequest("tabletop", out, "test", 2, workers=1, overrides=SMALL, progress=False))
    assert entry["runs"][-1]["generated"] == 2  # the last run is still the first one: nothing new was made
    assert len(entry["runs"]) == 1
    assert {p: p.stat().st_mtime_ns for p in (out / "test").glob("*.npz")} == before
    with pytest.raises(DatasetError):
        generate(GenerateRequest("tabletop", out, "test", 2, workers=1, overrides={"resolution": 32}, progress=False))


def test_same_seed_same_scene(tabletop, tmp_path):
    out, _ = tabletop
    generate(GenerateRequest("tabletop", tmp_path, "test", 1, workers=1, overrides=SMALL, progress=False))
    a, b = load_split(out, "test")[0], load_split(tmp_path, "test")[0]
    for k in ("rgb", "depth", "mask", "poses", "gt_points"):
        assert np.array_equal(a[k], b[k]), k


def test_pushing_two_workers_and_heldout(tmp_path):
    over = {"resolution": 32, "n_frames": 4}
    generate(GenerateRequest("pushing", tmp_path / "p", "train", 2, workers=2, overrides=over, progress=False))
    ds = load_split(tmp_path / "p", "train", require_done=True)
    assert ds.seeds == [0, 1]
    s = ds[1]
    _check_keys(s, "pushing")
    n = len(s["names"])
    assert 1 <= n <= 3
    assert s["rgb"].shape == (4, 32, 32, 3) and s["mask"].shape == (4, 32, 32) and s["poses"].shape == (4, n, 7)
    assert s["K"].shape == (3, 3) and s["robot_mask"].any()
    # held-out objects, held-out seeds
    generate(
        GenerateRequest("pushing", tmp_path / "h", "test", 1, workers=1, heldout=True, overrides=over, progress=False)
    )
    h = load_split(tmp_path / "h", "test")
    meta = json.loads((tmp_path / "h" / "meta.json").read_text())
    assert h.seeds == [SEED_BASES["heldout"]] and meta["object_set"] == "heldout"
    assert set(h[0]["class_ids"]) <= set(meta["catalogue"]) and "duck" in meta["catalogue"]


def test_bad_requests_and_paths(tmp_path):
    with pytest.raises(DatasetError):
        load_split(tmp_path, "train")  # no meta.json
    with pytest.raises(DatasetError):
        generate(GenerateRequest("nope", tmp_path, "train", 1, progress=False))
    with pytest.raises(DatasetError):
        generate(GenerateRequest("tabletop", tmp_path, "train", 1, seed_offset=999_999 + 1, progress=False))
    with pytest.raises(DatasetError):
        generate(GenerateRequest("tabletop", tmp_path, "train", 1, heldout=True, progress=False))


def test_pairs_have_the_same_objects_in_new_places(tmp_path):
    from workcell.datasets import pair_side

    generate(
        GenerateRequest(
            "pairs", tmp_path, "test", 1, workers=1, overrides={"resolution": 32, "n_points": 16}, progress=False
        )
    )
    s = load_split(tmp_path, "test")[0]
    _check_keys(s, "pairs")
    a, b = pair_side(s, "a"), pair_side(s, "b")
    assert sorted(a["class_ids"]) == sorted(b["class_ids"])
    pa = {c: p[:3] for c, p in zip(a["class_ids"], a["poses"])}
    pb = {c: p[:3] for c, p in zip(b["class_ids"], b["poses"])}
    assert max(np.linalg.norm(pa[c] - pb[c]) for c in pa) > 0.02  # moved


def test_video3d_with_two_views(tmp_path):
    generate(
        GenerateRequest(
            "video3d",
            tmp_path,
            "val",
            1,
            workers=1,
            overrides={"resolution": 32, "n_frames": 3, "n_views": 2},
            progress=False,
        )
    )
    s = load_split(tmp_path, "val")[0]
    assert s["rgb"].shape == (3, 2, 32, 32, 3) and s["K"].shape == (2, 3, 3) and s["T_world_camera"].shape == (2, 4, 4)
    f = frame_from_sample(s, view=1, t=2)
    assert np.allclose(f.T_world_camera, s["T_world_camera"][1])


def test_info_and_bench_read_the_recorded_timings(tabletop, tmp_path, capsys):
    from workcell.cli.main import main

    out, _ = tabletop
    assert main(["dataset", "info", str(out)]) == 0
    text = capsys.readouterr().out
    assert "kind=tabletop" in text and "test: 2/2 files" in text and "done=True" in text
    assert main(["bench", "dataset", "--from", str(out), "--split", "test", "-o", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / "dataset_generation.json").read_text())
    r = doc["results"][0]
    assert r["kind"] == "tabletop" and r["scenes_timed"] == 2 and r["s_per_scene_wall"] > 0
    assert r["projected_2000_s"] == pytest.approx(2000 * r["s_per_scene_wall"], rel=0.01)
    assert (tmp_path / "dataset_generation.md").read_text().startswith("# Dataset generation time")
    assert main(["dataset", "info", str(tmp_path)]) == 1  # not a dataset: one-line error, exit 1


def test_the_workcell_command_generates_through_the_simulator_package(tmp_path, capsys):
    from workcell.cli.main import COMMANDS, main

    assert COMMANDS["dataset"][0]["generate"][0] == "sim_bridge.datasets.cli_generate"
    args = ["dataset", "generate", "tabletop", "--out", str(tmp_path), "--split", "val", "--scenes", "1",
            "--workers", "1", "--resolution", "32", "--set", "n_points=16", "--no-progress"]
    assert main(args) == 0
    assert "val: 1 files, complete=True" in capsys.readouterr().out
    s = load_split(tmp_path, "val", require_done=True)[0]
    assert s["rgb"].shape[1:] == (32, 32, 3) and s["gt_points"].shape[1] == 16
