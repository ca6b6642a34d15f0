"""Mask-based MOT metrics on sequences whose events are known."""

from __future__ import annotations

import numpy as np
import pytest

from workcell.metrics import MOTEvaluator, mot_scores


def _square(x0: int, y0: int, s: int = 4, shape=(16, 16)) -> np.ndarray:
    m = np.zeros(shape, bool)
    m[y0 : y0 + s, x0 : x0 + s] = True
    return m


def test_perfect_tracking():
    ev = MOTEvaluator()
    ev.start_video()
    for t in range(5):
        a, b = _square(t, 0), _square(8, 8)
        ev.add_frame({"A": a, "B": b}, {10: a, 11: b})
    s = ev.summary()
    assert s.mota == pytest.approx(100.0)
    assert s.motp == pytest.approx(100.0)
    assert s.matches == pytest.approx(100.0)
    assert s.id_switches == 0 and s.false_positives == 0 and s.misses == 0
    assert s.mostly_tracked == pytest.approx(100.0) and s.mostly_detected == pytest.approx(100.0)
    assert s.num_objects == 10


def test_known_id_switch():
    # one object over 4 frames; the track id changes from 1 to 7 at frame 2
    ev = MOTEvaluator()
    ev.start_video()
    for t in range(4):
        m = _square(2 + t, 2)
        ev.add_frame({"A": m}, {1 if t < 2 else 7: m})
    s = ev.summary()
    assert s.num_switches == 1
    assert s.id_switches == pytest.approx(25.0)
    assert s.matches == pytest.approx(75.0)  # MATCH events only; the switch frame is a SWITCH
    assert s.mota == pytest.approx(75.0)  # 1 - (0 FP + 0 miss + 1 switch) / 4
    assert s.mostly_detected == pytest.approx(100.0)  # detected in 4/4 frames
    assert s.mostly_tracked == pytest.approx(0.0)  # tracked (MATCH) in 3/4 < 80%


def test_iou_at_threshold_is_no_match_and_motp_is_mean_iou():
    gt = _square(0, 0, s=4)  # 16 px
    half = np.zeros_like(gt)
    half[0:4, 0:2] = True  # 8 px inside: IoU 0.5 -> not a match
    good = np.zeros_like(gt)
    good[0:4, 0:4] = True
    good[4, 0:4] = True  # 20 px containing gt: IoU 16/20 = 0.8
    s = mot_scores([(gt[None].astype(np.uint16), half[None].astype(np.uint16))])
    assert s.num_matches == 0 and s.num_misses == 1 and s.num_false_positives == 1
    assert s.mota == pytest.approx(-100.0)
    s = mot_scores([(gt[None].astype(np.uint16), good[None].astype(np.uint16))])
    assert s.num_matches == 1
    assert s.motp == pytest.approx(80.0)


def test_small_masks_are_dropped():
    gt = np.zeros((1, 16, 16), np.uint16)
    gt[0, :4, :4] = 1
    gt[0, 10, 10:15] = 2  # 5 px: dropped, so no miss
    pred = np.zeros_like(gt)
    pred[0, :4, :4] = 3
    pred[0, 12, 0:3] = 4  # 3 px false detection: dropped, so no FP
    s = mot_scores([(gt, pred)])
    assert s.num_objects == 1 and s.num_misses == 0 and s.num_false_positives == 0


def test_ids_reused_across_videos_are_different_objects():
    # same ids in two videos; the second video's track id differs: no switch across videos
    m = _square(0, 0)
    v1 = (np.stack([m, m]).astype(np.uint16), np.stack([m, m]).astype(np.uint16))
    v2 = (np.stack([m, m]).astype(np.uint16), (np.stack([m, m]) * 2).astype(np.uint16))
    s = mot_scores([v1, v2])
    assert s.num_switches == 0
    assert s.num_unique_objects == 2


def test_misses_and_false_positives_counted_per_frame():
    a, b = _square(0, 0), _square(8, 8)
    ev = MOTEvaluator()
    ev.start_video()
    ev.add_frame({"A": a, "B": b}, {1: a})  # B missed
    ev.add_frame({"A": a, "B": b}, {1: a, 2: b, 3: _square(0, 10)})  # one FP
    s = ev.summary()
    assert (s.num_matches, s.num_misses, s.num_false_positives) == (3, 1, 1)
    assert s.mota == pytest.approx(100.0 * (1 - 2 / 4))
    assert s.misses == pytest.approx(25.0) and s.false_positives == pytest.approx(25.0)
