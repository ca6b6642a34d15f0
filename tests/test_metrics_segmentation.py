"""Segmentation metrics against hand-computed cases."""

from __future__ import annotations

import numpy as np
import pytest

from workcell.errors import InputError
from workcell.metrics import ari, ari_fg, background_iou, msc, segmentation_scores, to_labels


def _scene() -> np.ndarray:
    g = np.zeros((4, 4), dtype=np.uint16)
    g[:, :2] = 1  # left half: object 1 (8 px); right half: background (8 px)
    g[0, 3] = 2  # one pixel of object 2
    return g


def test_perfect_and_permuted_labels_score_one():
    g = _scene()
    perm = np.choose(g.astype(int), [5, 9, 3])  # relabel 0->5, 1->9, 2->3
    for p in (g, perm):
        s = segmentation_scores(g, p)
        assert s.ari == pytest.approx(1.0)
        assert s.ari_fg == pytest.approx(1.0)
        assert s.msc == pytest.approx(1.0)
        assert s.msc_fg == pytest.approx(1.0)


def test_all_in_one_cluster():
    g = np.zeros((4, 4), dtype=np.uint16)
    g[:, :2] = 1
    one = np.zeros_like(g)
    assert ari(g, one) == pytest.approx(0.0)
    # each GT segment (8 px) is covered by the single predicted segment (16 px): IoU 0.5
    assert msc(g, one) == pytest.approx(0.5)
    assert msc(g, one, foreground_only=True) == pytest.approx(0.5)
    # predicted background is everything: IoU with the 8 GT background pixels = 8/16
    assert background_iou(g, one) == pytest.approx(0.5)


def test_fg_variant_ignores_background_pixels():
    g = np.zeros((4, 4), dtype=np.uint16)
    g[:, 0] = 1
    g[:, 1] = 2
    p = g.copy()
    p[:, 2:] = 1  # background merged with object 1 in the prediction
    assert ari_fg(g, p) == pytest.approx(1.0)
    assert ari(g, p) < 1.0
    # MSC-FG: object 1 (4 px) vs predicted label 1 (12 px): IoU 4/12; object 2 exact: 1
    assert msc(g, p, foreground_only=True) == pytest.approx((4 / 12 + 1.0) / 2)
    # pixel-weighted: both segments have 4 px, so the same
    assert msc(g, p, foreground_only=True, weighted=True) == pytest.approx((4 / 12 + 1.0) / 2)
    # background: GT bg 8 px, predicted bg 0 px -> IoU 0
    assert background_iou(g, p) == pytest.approx(0.0)


def test_msc_split_object_by_hand():
    g = np.zeros((4, 4), dtype=np.uint16)
    g[:, :2] = 1
    p = np.zeros_like(g)
    p[:2, :2] = 1
    p[2:, :2] = 2
    # bg exact (1.0), object split in two halves: best IoU 4/8
    assert msc(g, p) == pytest.approx(0.75)
    assert msc(g, p, foreground_only=True) == pytest.approx(0.5)
    assert ari_fg(g, p) == pytest.approx(0.0)  # two equal halves of one segment: ARI 0


def test_weighted_msc_by_hand():
    g = np.zeros((4, 4), dtype=np.uint16)
    g[:, :3] = 1  # 12 px
    g[:, 3] = 2  # 4 px
    p = np.zeros_like(g)
    p[:, :3] = 1
    p[:, 3] = 1  # object 2 merged into 1: IoU(1)=12/16, IoU(2)=4/16
    assert msc(g, p, foreground_only=True) == pytest.approx((0.75 + 0.25) / 2)
    assert msc(g, p, foreground_only=True, weighted=True) == pytest.approx((12 * 0.75 + 4 * 0.25) / 16)


def test_no_foreground_gives_nan():
    g = np.zeros((3, 3), dtype=np.uint16)
    assert np.isnan(ari_fg(g, g))
    assert np.isnan(msc(g, g, foreground_only=True))
    assert background_iou(g, g) == 1.0


def test_soft_masks_are_argmaxed():
    g = _scene()
    soft = np.stack([(g == k).astype(np.float32) * 0.9 + 0.05 for k in range(3)])
    assert np.array_equal(to_labels(soft), g)
    assert ari(g, soft) == pytest.approx(1.0)


def test_bad_input_is_refused():
    with pytest.raises(InputError):
        ari(np.zeros((4, 4), int), np.zeros((4, 5), int))
    with pytest.raises(InputError):
        to_labels(np.zeros((4, 4), float))
    with pytest.raises(InputError):
        to_labels(-np.ones((2, 2), int))
