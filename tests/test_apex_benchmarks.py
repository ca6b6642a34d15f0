"""The APEX diagnostics in benchmarks/: the resolution ceiling, the per-object error counts, the arm's extent, the
step time and the kinds of ID switches, on small synthetic ground truth (no dataset)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def _module(name: str):  # noqa: ANN202
    spec = importlib.util.spec_from_file_location(name, REPO / "benchmarks" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _video(tmp_path: Path) -> Path:
    """One 2-frame 16x16 video: frame 0 one object with an odd-pixel border, frame 1 two objects; an arm strip."""
    mask = np.zeros((2, 16, 16), np.uint16)
    mask[0, 4:9, 4:9] = 1  # 5x5: its last row and column fall off the 8x8 read (pixel centres 1, 3, ..., 15)
    mask[1, 2:6, 2:6] = 1
    mask[1, 10:14, 10:14] = 2
    robot = np.zeros((2, 16, 16), bool)
    robot[:, :, 15] = True
    split = tmp_path / "val"
    split.mkdir()
    np.savez(split / "video_0.npz", rgb=np.zeros((2, 16, 16, 3), np.uint8), mask=mask, robot_mask=robot)
    return split


def test_ceiling_is_perfect_at_the_native_size_and_loses_one_object_frames_below(tmp_path):
    ceiling = _module("apex_resolution_ceiling").ceiling
    split = _video(tmp_path)
    full = ceiling(split, 16)
    assert full["ari_fg"] == 1.0 and full["msc_fg"] == 1.0 and full["mot_mota"] == 100.0
    half = ceiling(split, 8)
    assert half["frames_one_object"] == 1.0 and half["frames_two_plus"] == 1.0
    assert half["ari_fg_one_object"] == 0.0  # border pixels read as background: the one-object frame scores 0
    assert half["ari_fg_two_plus"] > 0.5  # the two aligned 4x4 objects survive the 8x8 read


def test_object_error_rows():
    rows_of = _module("apex_object_errors").instance_rows
    mask = np.zeros((8, 8), np.int64)
    mask[1:5, 1:5] = 1  # 16 pixels
    robot = np.zeros((8, 8), bool)
    robot[:, 6:] = True
    pred = np.zeros((8, 8), np.int64)
    pred[1:5, 1:4] = 7  # 12 of the object's pixels
    pred[1:5, 4:8] = 9  # 4 of its pixels + 8 on the arm + 4 elsewhere
    (r,) = rows_of(mask, robot, pred)
    assert r["pixels"] == 16 and r["side"] == 4 and r["labels"] == 2
    assert r["main_share"] == 12 / 16 and r["second_share"] == 4 / 16 and r["bg_share"] == 0.0
    assert r["matched"] == 1.0 and r["main_on_arm"] == 0.0 and r["second_on_arm"] == 8 / 16


def test_one_object_frame_rows():
    mod = _module("apex_object_errors")
    mask = np.zeros((8, 8), np.int64)
    mask[1:6, 1:6] = 3  # 25 pixels, 9 of them inside (not on the one-pixel border)
    pred = np.full((8, 8), 5, np.int64)
    pred[1, 1:6] = 0  # 5 border pixels labelled background
    pred[3, 3] = 6  # one inner pixel with another label
    r = mod.one_object_row(mask, pred)
    assert r == {"pixels": 25.0, "off": 6.0, "off_bg": 5.0, "off_inside": 1.0}
    two = mask.copy()
    two[7, 7] = 4
    assert mod.one_object_row(two, pred) is None  # only frames with exactly one object
    clean = mod.one_object_row(mask, np.full((8, 8), 5, np.int64))
    s = mod.summarise_one_object([r, clean])
    assert s["frames"] == 2 and s["one_label"] == 0.5 and s["off_median"] == 6.0
    assert s["off_bg_share"] == 5 / 6 and s["off_inside_share"] == 1 / 6 and s["off_at_most_3"] == 0.0


def test_arm_extent_measures_the_arm_box(tmp_path):
    """An arm 2 pixels wide and 12 high in frame 0 (24 pixels), too small to count in frame 1 (4 pixels)."""
    robot = np.zeros((2, 16, 16), bool)
    robot[0, 2:14, 6:8] = True
    robot[1, 0:2, 0:2] = True
    split = tmp_path / "val"
    split.mkdir()
    np.savez(split / "video_0.npz", rgb=np.zeros((2, 16, 16, 3), np.uint8), mask=np.zeros((2, 16, 16), np.uint16), robot_mask=robot)
    out = tmp_path / "arm"
    assert _module("apex_arm_extent").main(["--data", str(tmp_path), "--split", "val", "--every", "1", "--out", str(out)]) == 0
    import json

    res = json.loads(out.with_suffix(".json").read_text())
    assert res["frames"] == 1 and res["image_side"] == 16
    assert res["width_median"] == 2.0 and res["height_median"] == 12.0 and res["pixels_median"] == 24.0
    assert res["share_larger_than_0.3"] == 1.0 and res["share_larger_than_0.5"] == 1.0  # 12 > 4.8 and > 8
    assert "| 1 | 1 | 16 |" in out.with_suffix(".md").read_text()


def test_step_time_writes_each_variant_and_restores_the_bf16_mode(tmp_path, monkeypatch):
    """benchmarks/apex_step_time.py: one row per variant asked for (at its image size, with an inference time),
    the CPU named, WORKCELL_BF16 and the thread count as they were."""
    import json

    import pytest

    from workcell import numerics

    mod = _module("apex_step_time")
    monkeypatch.setenv(numerics.BF16_ENV, "auto")
    numerics.bf16_mode.cache_clear()
    out = tmp_path / "st"
    import torch

    threads = torch.get_num_threads()
    assert mod.main(["--variants", "fp32,fp32_threads2,fp32_128", "--steps", "1", "--warmup", "0", "--out", str(out)]) == 0
    res = json.loads(out.with_suffix(".json").read_text())
    assert [(r["variant"], r["threads"], r["image_size"]) for r in res["rows"]] == [
        ("fp32", 1, 64), ("fp32_threads2", 2, 64), ("fp32_128", 1, 128)]
    assert all(r["seconds_per_step_median"] > 0 and r["infer_ms_per_frame"] > 0 for r in res["rows"]) and res["cpu"]
    md = out.with_suffix(".md").read_text()
    assert "| fp32_threads2 | 64 | 2 |" in md and "| fp32_128 | 128 | 1 |" in md
    assert numerics.bf16_mode() == "auto" and torch.get_num_threads() == threads
    with pytest.raises(SystemExit):
        mod.main(["--variants", "fp16", "--out", str(out)])


def test_id_switches_are_sorted_by_what_happened_to_the_two_ids():
    from workcell.metrics.tracking import MOTEvaluator

    classify = _module("apex_id_switches").classify_switches
    a, b = np.zeros((8, 8), np.uint16), np.zeros((8, 8), np.uint16)
    a[0:4, 0:4], b[4:8, 4:8] = 1, 1  # the pixels of two objects

    def run(preds: list[np.ndarray], gts: list[np.ndarray] | None = None) -> list[tuple[str, bool]]:
        ev = MOTEvaluator(min_pixels=0)
        ev.start_video()
        for t, p in enumerate(preds):
            ev.add_label_frame(a + 2 * b if gts is None else gts[t], p)
        return classify(ev.acc.mot_events)

    same = (a * 3 + b * 5).astype(np.uint16)
    assert run([same, same, same]) == []
    # object 1's id 3 disappears and a new id 7 covers it
    assert run([same, (a * 7 + b * 5).astype(np.uint16)]) == [("old id gone, new id new", False)]
    # ... an id published before (8, on the background in frame 0) takes it over
    first = same.copy()
    first[7, 0] = 8
    first[6, 0] = 8
    assert run([first, (a * 8 + b * 5).astype(np.uint16)]) == [("old id gone, new id older", False)]
    # the two ids swap: each object's old id is still published
    assert sorted(run([same, (a * 5 + b * 3).astype(np.uint16)])) == [("old id still published", False)] * 2
    # object 1 out of view for a frame, then back under a new id
    assert run([same, (b * 5).astype(np.uint16), (a * 9 + b * 5).astype(np.uint16)],
               [a + 2 * b, 2 * b, a + 2 * b]) == [("old id gone, new id new", True)]
