"""The geometric baseline on analytic ray-cast scenes whose boxes are known exactly."""

from __future__ import annotations

import numpy as np
import pytest

from workcell.baseline import GeometricPipeline
from workcell.datasets.loader import frame_from_sample, objects_from_sample
from workcell.datasets.synthetic import SynthBox, scene_sample
from workcell.errors import InputError
from workcell.metrics import Box3D, ari_fg, match_boxes
from workcell.pipelines import make_pipeline
from workcell.records import RGBDFrame

BOXES = [
    SynthBox((0.05, 0.1), 0.3, (0.06, 0.1, 0.08)),
    SynthBox((-0.08, -0.1), -0.5, (0.05, 0.05, 0.12), (40, 200, 40)),
]


@pytest.fixture(scope="module")
def sample():
    return scene_sample(BOXES, res=128, n_views=4)


def test_registry_builds_it():
    p = make_pipeline("geometric", voxel_size=0.005)
    assert isinstance(p, GeometricPipeline) and p.config.voxel_size == 0.005
    with pytest.raises(InputError):
        GeometricPipeline(no_such_option=1)


@pytest.mark.parametrize("view", [0, 1, 2, 3])
def test_recovers_boxes_and_masks(sample, view):
    est = GeometricPipeline().process(frame_from_sample(sample, view))
    assert len(est.objects) == 2
    gt = [Box3D.from_pose(o.pose, o.size) for o in objects_from_sample(sample)]
    pred = [Box3D.from_pose(o.pose, o.size) for o in est.objects]
    for m in match_boxes(gt, pred):
        assert m.iou > 0.9
        assert np.rad2deg(m.rotation_error_rad) < 5.0
        assert m.translation_error_m < 0.01
    # mask labels agree with the objects' mask ids
    assert set(np.unique(est.instance_mask)) == {0} | {o.mask_id for o in est.objects}
    assert ari_fg(sample["mask"][view], est.instance_mask) > 0.7
    assert est.instance_mask.shape == sample["mask"][view].shape and est.instance_mask.dtype == np.uint16
    for o in est.objects:
        assert o.latent is not None and o.latent.shape == (9,) and o.points.shape[1] == 3
        # the box z axis is the one closest to world z (objects stand on the table)
        assert abs(o.pose.matrix()[2, 2]) > 0.99


def test_ids_are_stable_until_reset(sample):
    p = GeometricPipeline()
    first = p.process(frame_from_sample(sample, 0))
    moved = scene_sample([SynthBox((0.07, 0.1), 0.3, (0.06, 0.1, 0.08)), BOXES[1]], res=128, n_views=1)
    second = p.process(frame_from_sample(moved, 0))

    def id_near(est, xy):
        return min(est.objects, key=lambda o: np.hypot(*(o.pose.position[:2] - xy))).id

    assert id_near(first, BOXES[0].xy) == id_near(second, (0.07, 0.1))
    assert id_near(first, BOXES[1].xy) == id_near(second, BOXES[1].xy)
    p.reset()
    third = p.process(frame_from_sample(sample, 0))
    assert sorted(o.id for o in third.objects) == ["1", "2"]


def test_empty_table_and_bad_input(sample):
    empty = scene_sample([], res=64, n_views=1)
    est = GeometricPipeline().process(frame_from_sample(empty, 0))
    assert est.objects == [] and not est.instance_mask.any()
    f = frame_from_sample(sample, 0)
    with pytest.raises(InputError):
        GeometricPipeline().process(RGBDFrame(f.rgb, f.depth, f.camera, None))
    bad = f.depth.copy()
    bad[0, 0] = np.nan
    with pytest.raises(InputError):
        GeometricPipeline().process(RGBDFrame(f.rgb, bad, f.camera, f.T_world_camera))
