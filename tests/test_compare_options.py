"""benchmarks/compare_options.py: candidates from a YAML file scored through `workcell evaluate`'s evaluator, one
table out; here with the cheap deterministic depth_threshold pipeline on a synthetic tabletop split."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _module():  # noqa: ANN202
    spec = importlib.util.spec_from_file_location("compare_options", REPO / "benchmarks" / "compare_options.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture()
def data(tmp_path: Path) -> Path:
    from workcell.datasets.synthetic import write_synthetic_dataset

    write_synthetic_dataset(tmp_path / "data", "tabletop", n=2, res=64, split="val")
    return tmp_path / "data"


def _candidates(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "depth.yaml"
    path.write_text(body)
    return path


CANDIDATES = """
pipeline: depth_threshold
split: val
description: the foreground height, low and high
columns:
  ARI-FG: segmentation.ari_fg.mean
  pose acc@0.5: pose.acc@0.5
  scenes: pose.n_objects/items
candidates:
  - name: low
    options: {min_height_m: 0.005}
  - name: high
    options: {min_height_m: 0.5}
"""


def test_each_candidate_scores_as_workcell_evaluate_does(tmp_path, data):
    from workcell.cli.main import main as workcell

    mod = _module()
    out = tmp_path / "res"
    assert (
        mod.main([str(_candidates(tmp_path, CANDIDATES)), "--data", str(data), "--out", str(out), "--no-progress"]) == 0
    )
    doc = json.loads(out.with_suffix(".json").read_text())
    assert [c["name"] for c in doc["candidates"]] == ["low", "high"] and doc["n_items"] == 2 and doc["split"] == "val"
    low, high = (c["metrics"] for c in doc["candidates"])
    assert low["pose"]["acc@0.5"] > high["pose"]["acc@0.5"]  # nothing stands 0.5 m above the table
    # the row's own command gives the same figures
    ev = tmp_path / "ev"
    assert (
        workcell(
            [
                "evaluate",
                str(data),
                "--pred",
                "depth_threshold",
                "--split",
                "val",
                "--option",
                "min_height_m=0.005",
                "-o",
                str(ev),
                "--no-progress",
                "--figures",
                "0",
            ]
        )
        == 0
    )
    alone = json.loads((ev / "metrics.json").read_text())["metrics"]
    assert alone["segmentation"] == low["segmentation"] and alone["pose"]["acc@0.5"] == low["pose"]["acc@0.5"]
    md = out.with_suffix(".md").read_text()
    assert "| candidate | options | ARI-FG | pose acc@0.5 | scenes |" in md
    assert f"| low | min_height_m=0.005 | {low['segmentation']['ari_fg']['mean']:.3f} |" in md
    assert f"| {low['pose']['n_objects'] / 2:.3f} |" in md  # "/items": per scene
    assert "the foreground height" in md and "--option min_height_m=0.005" in md


def test_lookup_reads_keys_with_dots_and_per_item_figures():
    lookup = _module().lookup
    m = {"pose": {"acc@0.5": 0.25, "curve": [1, 2]}, "tracking": {"num_switches": 6}}
    assert lookup(m, "pose.acc@0.5", 3) == 0.25
    assert lookup(m, "tracking.num_switches/items", 3) == 2.0
    assert lookup(m, "pose.curve", 3) != lookup(m, "pose.curve", 3)  # NaN: not a figure
    assert lookup(m, "pose.nothing", 3) != lookup(m, "pose.nothing", 3)


def test_bad_candidates_are_refused_in_one_line(tmp_path, data, capsys):
    mod = _module()
    bad = CANDIDATES.replace("min_height_m: 0.5", "no_such_option: 1")
    assert (
        mod.main([str(_candidates(tmp_path, bad)), "--data", str(data), "--out", str(tmp_path / "x"), "--no-progress"])
        == 1
    )
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no_such_option" in err
    assert not (tmp_path / "x.json").exists()
    assert (
        mod.main([str(_candidates(tmp_path, "pipeline: depth_threshold\ncandidates: []\n")), "--data", str(data)]) == 1
    )
    assert "non-empty" in capsys.readouterr().err
    assert mod.main([str(_candidates(tmp_path, CANDIDATES)), "--data", str(data), "--only", "medium"]) == 1
    assert "medium" in capsys.readouterr().err


def test_the_shipped_candidates_files_name_registered_pipelines_and_their_options():
    import yaml

    from workcell.pipelines import PIPELINES

    files = sorted((REPO / "benchmarks" / "candidates").glob("*.yaml"))
    assert files
    for path in files:
        spec = _module().load_candidates(path)
        assert spec["pipeline"] in PIPELINES, path.name
        if spec["pipeline"] == "apex":
            from apex_tracker.pipeline import OPTIONS

            for c in yaml.safe_load(path.read_text())["candidates"]:
                assert set(c.get("options") or {}) <= set(OPTIONS), (path.name, c["name"])
