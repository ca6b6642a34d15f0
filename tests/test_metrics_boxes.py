"""Oriented 3D box IoU, symmetry-aware errors and pose accuracy against known answers."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from workcell.errors import InputError
from workcell.metrics import Box3D, box_iou, match_boxes, pose_accuracy, rotation_error, symmetric_box_iou
from workcell.records import Symmetry


def _box(center=(0, 0, 0), size=(1, 1, 1), euler_zyx=(0, 0, 0)) -> Box3D:
    R = Rotation.from_euler("ZYX", euler_zyx).as_matrix()
    return Box3D(np.array(center, float), R, np.array(size, float))


def test_identical_disjoint_contained():
    a = _box(size=(0.1, 0.2, 0.3), euler_zyx=(0.3, 0.2, 0.1))
    assert box_iou(a, a) == pytest.approx(1.0, abs=1e-9)
    assert box_iou(a, _box(center=(5, 0, 0))) == 0.0
    big, small = _box(size=(2, 2, 2)), _box(center=(0.2, 0.1, 0), size=(1, 1, 1), euler_zyx=(0.7, 0, 0))
    assert box_iou(big, small) == pytest.approx(1 / 8)


@pytest.mark.parametrize(
    ("offset", "expected"),
    [((0.5, 0, 0), 0.5 / 1.5), ((0.5, 0.5, 0), 0.25 / 1.75), ((0.5, 0.5, 0.5), 0.125 / 1.875), ((1.0, 0, 0), 0.0)],
)
def test_offset_unit_cubes(offset, expected):
    assert box_iou(_box(), _box(center=offset)) == pytest.approx(expected, abs=1e-9)


def test_cube_rotated_45_degrees_about_z():
    # intersection of a unit square and itself turned 45 deg: a regular octagon of area 2(sqrt2 - 1)
    a = 2 * (np.sqrt(2) - 1)
    assert box_iou(_box(), _box(euler_zyx=(np.pi / 4, 0, 0))) == pytest.approx(a / (2 - a), abs=1e-9)


def test_matches_monte_carlo_on_random_boxes():
    rng = np.random.default_rng(0)
    n = 200_000
    for _ in range(3):
        a = Box3D(rng.normal(0, 0.02, 3), Rotation.random(random_state=rng).as_matrix(), rng.uniform(0.05, 0.15, 3))
        b = Box3D(rng.normal(0, 0.02, 3), Rotation.random(random_state=rng).as_matrix(), rng.uniform(0.05, 0.15, 3))
        pts = a.center + (rng.uniform(-0.5, 0.5, (n, 3)) * a.size) @ a.R.T
        inter = b.contains(pts).mean() * a.volume
        mc = inter / (a.volume + b.volume - inter)
        assert box_iou(a, b) == pytest.approx(mc, abs=0.01)
        assert box_iou(a, b) == pytest.approx(box_iou(b, a), abs=1e-9)


def test_box_symmetry_and_axis_relabelling_give_iou_one():
    a = _box(size=(0.1, 0.2, 0.3))
    # a half turn about any box axis is the same box
    assert box_iou(a, _box(size=(0.1, 0.2, 0.3), euler_zyx=(np.pi, 0, 0))) == pytest.approx(1.0, abs=1e-9)
    # the same box described with x and y swapped (size permuted, rotated 90 deg)
    assert box_iou(a, _box(size=(0.2, 0.1, 0.3), euler_zyx=(np.pi / 2, 0, 0))) == pytest.approx(1.0, abs=1e-9)


def test_z_symmetric_object_rotated_about_its_axis():
    can = _box(center=(0.1, 0.0, 0.05), size=(0.06, 0.06, 0.1), euler_zyx=(0, 0.2, 0))  # tilted can
    R_spin = can.R @ Rotation.from_euler("z", np.deg2rad(31)).as_matrix()
    spun = Box3D(can.center, R_spin, can.size)
    assert box_iou(can, spun) < 0.9
    assert symmetric_box_iou(can, spun, Symmetry.Z) == pytest.approx(1.0, abs=1e-6)
    assert rotation_error(can.R, spun.R, Symmetry.Z) == pytest.approx(0.0, abs=1e-9)
    assert rotation_error(can.R, spun.R, Symmetry.NONE) == pytest.approx(np.deg2rad(31), abs=1e-9)
    # tilting the axis is an error even for a z-symmetric object
    tilted = can.R @ Rotation.from_euler("x", np.deg2rad(20)).as_matrix()
    assert rotation_error(can.R, tilted, Symmetry.Z) == pytest.approx(np.deg2rad(20), abs=1e-9)


def test_fully_symmetric_object():
    ball = _box(size=(0.07, 0.07, 0.07))
    turned = Box3D(ball.center, Rotation.from_euler("xyz", [0.3, 0.5, 0.9]).as_matrix(), ball.size)
    assert box_iou(ball, turned) < 0.95
    assert symmetric_box_iou(ball, turned, Symmetry.FULL) == pytest.approx(1.0, abs=1e-9)
    assert rotation_error(ball.R, turned.R, Symmetry.FULL) == 0.0


def test_rotation_error_box_ambiguity():
    R = Rotation.from_euler("xyz", [0.1, 0.2, 0.3]).as_matrix()
    quarter = R @ Rotation.from_euler("z", np.pi / 2).as_matrix()
    assert rotation_error(R, quarter) == pytest.approx(np.pi / 2)
    assert rotation_error(R, quarter, box_ambiguity=True) == pytest.approx(0.0, abs=1e-7)
    off = quarter @ Rotation.from_euler("x", np.deg2rad(10)).as_matrix()
    assert rotation_error(R, off, box_ambiguity=True) == pytest.approx(np.deg2rad(10), abs=1e-7)


def test_pose_accuracy_thresholds():
    acc = pose_accuracy(np.array([0.2, 0.4, 0.6, 0.8]))
    assert acc == {"acc@0.3": 0.75, "acc@0.5": 0.5, "acc@0.7": 0.25}


def test_match_boxes_assigns_and_counts_missing():
    g = [_box(center=(0, 0, 0), size=(0.1, 0.1, 0.1)), _box(center=(1, 0, 0), size=(0.1, 0.2, 0.1))]
    p = [_box(center=(1.02, 0, 0), size=(0.1, 0.2, 0.1))]  # only the second object, slightly off
    m = match_boxes(g, p)
    assert m[0].pred_index is None and m[0].iou == 0.0
    assert m[1].pred_index == 0
    assert m[1].iou == pytest.approx((0.08 * 0.2 * 0.1) / (2 * 0.002 - 0.08 * 0.2 * 0.1))
    assert m[1].translation_error_m == pytest.approx(0.02)


def test_bad_boxes_are_refused():
    with pytest.raises(InputError):
        box_iou(_box(), Box3D(np.zeros(3), np.eye(3), np.array([np.nan, 1, 1])))
