"""Reconstruction distance, object matching and rearrangement error against hand-computed cases."""

from __future__ import annotations

import numpy as np
import pytest

from workcell.errors import InputError
from workcell.metrics import (
    TableExtent,
    match_objects,
    matching_accuracy,
    rearrangement_errors,
    reconstruction_scores,
)


def test_reconstruction_shifted_points():
    gt = np.stack([np.linspace(0, 1, 101), np.zeros(101), np.zeros(101)], 1)
    rec = gt + np.array([0, 0.01, 0])
    s = reconstruction_scores(gt, rec)
    assert s.gt_to_recon_mean_m == pytest.approx(0.01)
    assert s.gt_to_recon_max_m == pytest.approx(0.01)


def test_reconstruction_is_directed():
    gt = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    rec = np.array([[0.0, 0, 0], [5.0, 5, 5]])  # an "imagined" extra point costs nothing
    s = reconstruction_scores(gt, rec)
    assert s.gt_to_recon_mean_m == pytest.approx(0.5)  # (0 + 1) / 2
    assert s.gt_to_recon_max_m == pytest.approx(1.0)
    assert reconstruction_scores(gt, np.vstack([gt, rec])).gt_to_recon_max_m == 0.0


def test_reconstruction_of_nothing_is_infinite_and_bad_shape_refused():
    assert np.isinf(reconstruction_scores(np.zeros((3, 3)), np.zeros((0, 3))).gt_to_recon_mean_m)
    with pytest.raises(InputError):
        reconstruction_scores(np.zeros((3, 2)), np.zeros((3, 3)))


def test_matching_permuted_latents():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(4, 8))
    perm = np.array([2, 0, 3, 1])
    b = np.empty_like(a)
    b[perm] = a * 3.0  # scaled: cosine does not care
    truth = perm
    assert matching_accuracy(match_objects(a, b, "cosine"), truth) == 1.0
    assert matching_accuracy(match_objects(a, b + 0.01, "l2", one_to_one=True), truth) == pytest.approx(1.0)


def test_matching_one_to_one_vs_nearest():
    a = np.array([[1.0, 0.0], [0.9, 0.1]])
    b = np.array([[1.0, 0.0], [0.0, 1.0]])
    assert list(match_objects(a, b, "cosine", one_to_one=False)) == [0, 0]
    assert list(match_objects(a, b, "cosine", one_to_one=True)) == [0, 1]
    assert matching_accuracy(np.array([0, 0]), np.array([0, 1])) == 0.5


def test_rearrangement_penalty():
    goal = np.array([[0.0, 0.0, 0.02], [0.1, 0.1, 0.02], [0.2, 0.0, 0.02]])
    final = np.array([[0.03, 0.04, 0.02], [0.1, 0.1, 0.05], [0.9, 0.0, -0.3]])  # last one fell off
    e = rearrangement_errors(final, goal, TableExtent(x_min=-0.5, x_max=0.5, y_min=-0.5, y_max=0.5))
    assert e == pytest.approx([0.05, 0.0, 1.0])
    e3 = rearrangement_errors(final, goal, TableExtent(x_min=-0.5, x_max=0.5, y_min=-0.5, y_max=0.5), planar=False)
    assert e3[1] == pytest.approx(0.03)
