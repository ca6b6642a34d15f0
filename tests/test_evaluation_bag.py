"""`workcell evaluate BAG --pred /perception`: perception topics scored against ground truth in the same bag."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("rclpy")

from workcell import constants as C  # noqa: E402
from workcell.cli.main import main  # noqa: E402
from workcell.records import ObjectEstimate, Pose, SceneEstimate  # noqa: E402


def _write_bag(path, frames):
    from rclpy.serialization import serialize_message

    from workcell.bags.writer import BagWriter, TopicInfo
    from workcell.ros.conversions import mask_to_image, scene_to_detection3d_array

    with BagWriter(path) as bag:
        for topic, typ in (
            (C.TOPIC_GT_INSTANCE_MASK, "sensor_msgs/msg/Image"),
            (C.TOPIC_GT_OBJECTS, "vision_msgs/msg/Detection3DArray"),
            ("/perception/instance_mask", "sensor_msgs/msg/Image"),
            (C.TOPIC_PERCEPTION_OBJECTS, "vision_msgs/msg/Detection3DArray"),
        ):
            bag.add_topic(TopicInfo(topic, typ))
        for stamp, gt_mask, gt_scene, pred_mask, pred_scene in frames:
            bag.write(
                C.TOPIC_GT_INSTANCE_MASK,
                serialize_message(mask_to_image(gt_mask, stamp, "camera_color_optical_frame")),
                stamp,
            )
            bag.write(C.TOPIC_GT_OBJECTS, serialize_message(scene_to_detection3d_array(gt_scene, "world")), stamp)
            bag.write(
                "/perception/instance_mask",
                serialize_message(mask_to_image(pred_mask, stamp, "camera_color_optical_frame")),
                stamp + 1,
            )
            bag.write(
                C.TOPIC_PERCEPTION_OBJECTS,
                serialize_message(scene_to_detection3d_array(pred_scene, "world")),
                stamp + 1,
            )


def test_bag_scores(tmp_path):
    frames = []
    for t in range(4):
        stamp = 1_000_000_000 + t * 100_000_000
        gt = np.zeros((32, 32), np.uint16)
        gt[4:12, 4 + t : 12 + t] = 1
        gt[20:28, 20:28] = 2
        pred = np.where(gt == 1, 7, np.where(gt == 2, 9, 0)).astype(np.uint16)  # relabelled, stable ids
        box = lambda x: Pose(np.array([x, 0.0, 0.05]), np.array([0.0, 0.0, 0.0, 1.0]))  # noqa: E731
        gt_scene = SceneEstimate(
            stamp,
            gt,
            [
                ObjectEstimate("apple", 1, 1.0, box(0.0), np.array([0.07, 0.07, 0.07]), class_id="apple"),
                ObjectEstimate("sugar_box", 2, 1.0, box(0.3), np.array([0.04, 0.09, 0.17]), class_id="sugar_box"),
            ],
        )
        pred_scene = SceneEstimate(
            stamp,
            pred,
            [
                ObjectEstimate("7", 7, 0.9, box(0.0), np.array([0.07, 0.07, 0.07])),
                ObjectEstimate("9", 9, 0.9, box(0.32), np.array([0.04, 0.09, 0.17])),
            ],
        )
        frames.append((stamp, gt, gt_scene, pred, pred_scene))
    bag = tmp_path / "run"
    _write_bag(bag, frames)
    out = tmp_path / "rep"
    assert main(["evaluate", str(bag), "--pred", "/perception", "-o", str(out), "--no-progress"]) == 0
    m = json.loads((out / "metrics.json").read_text())["metrics"]
    assert m["frames"]["paired"] == 4
    assert m["segmentation"]["ari_fg"]["mean"] == pytest.approx(1.0)
    assert m["tracking"]["mota"] == pytest.approx(100.0) and m["tracking"]["num_switches"] == 0
    # the second box is 2 cm off along x (of 4 cm): IoU 2/6 -> passes 0.3 only
    assert m["pose"]["acc@0.3"] == pytest.approx(1.0) and m["pose"]["acc@0.5"] == pytest.approx(0.5)
    assert "Thesis Table 4.2" in (out / "report.md").read_text()


def test_bag_without_perception_topics_is_refused(tmp_path, capsys):
    from workcell.bags.writer import BagWriter, TopicInfo

    with BagWriter(tmp_path / "empty") as bag:
        bag.add_topic(TopicInfo(C.TOPIC_GT_INSTANCE_MASK, "sensor_msgs/msg/Image"))
    assert main(["evaluate", str(tmp_path / "empty"), "--pred", "/perception", "-o", str(tmp_path / "r")]) == 1
    assert "no /perception/instance_mask" in capsys.readouterr().err


def test_ground_truth_symmetries_come_from_the_installed_catalogues() -> None:
    """Bag evaluation asks the object catalogues registered as entry points (the simulator's), by class id."""
    import importlib.metadata

    from workcell.evaluation.bag_eval import SYMMETRY_ENTRY_POINTS, _symmetry
    from workcell.records import Symmetry

    registered = {ep.value for ep in importlib.metadata.entry_points(group=SYMMETRY_ENTRY_POINTS)}
    assert registered == {"sim_bridge.core.catalogue:symmetry_of"}
    assert _symmetry("master_chef_can") is Symmetry.Z  # a cylinder: its yaw is not scored
    assert _symmetry("cracker_box") is Symmetry.NONE
    assert _symmetry("no_such_object") is Symmetry.NONE  # unknown to every catalogue: scored without symmetry
