"""`workcell evaluate` end to end on small analytic datasets (no simulator): files, values, errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from workcell.cli.main import main
from workcell.datasets import load_split
from workcell.datasets.synthetic import write_synthetic_dataset
from workcell.evaluation import thesis
from workcell.evaluation.dataset_eval import EvalOptions, evaluate_pairs, evaluate_tabletop, evaluate_video
from workcell.records import ObjectEstimate, SceneEstimate


class Oracle:
    """Returns the ground truth it is given: every metric must come out perfect."""

    name = "oracle"

    def __init__(self, sample_for):
        self.sample_for = sample_for  # stamp -> (mask, objects, points)
        self.reset_calls = 0

    def reset(self):
        self.reset_calls += 1

    def process(self, frame):
        mask, objects, points = self.sample_for(frame)
        est = [
            ObjectEstimate(
                id=o.name, mask_id=o.mask_id, score=1.0, pose=o.pose, size=o.size, latent=np.eye(8)[k], points=points[k]
            )
            for k, o in enumerate(objects)
        ]
        return SceneEstimate(frame.stamp_ns, mask.astype(np.uint16), est)


@pytest.fixture(scope="module")
def tabletop_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("tt")
    write_synthetic_dataset(d, "tabletop", n=4, res=64)
    return d


def test_geometric_on_tabletop_writes_report(tabletop_dir, tmp_path):
    out = tmp_path / "rep"
    rc = main(
        ["evaluate", str(tabletop_dir), "--pred", "geometric", "--split", "test", "-o", str(out), "--no-progress"]
    )
    assert rc == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["kind"] == "tabletop" and m["n_items"] == 4 and len(m["per_item"]) == 4
    pose = m["metrics"]["pose"]
    assert set(pose) >= {"acc@0.3", "acc@0.5", "acc@0.7", "mean_iou", "curve"}
    assert pose["acc@0.3"] >= pose["acc@0.5"] >= pose["acc@0.7"]
    assert pose["acc@0.3"] > 0.6  # exact depth, separated boxes: the baseline finds most of them
    seg = m["metrics"]["segmentation"]
    assert seg["ari_fg"]["n"] == 4 and 0.5 < seg["ari_fg"]["mean"] <= 1.0
    assert m["metrics"]["reconstruction"]["gt_to_recon_mean_m"]["mean"] < 0.05
    report = (out / "report.md").read_text()
    assert "Thesis Table 6.3" in report and "**geometric (ours)**" in report and "Thesis Table 6.1" in report
    for fig in ("examples.png", "pose_accuracy_vs_iou.png"):
        assert (out / fig).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _oracle_for(ds, kind):
    by_stamp = {}
    samples = list(ds)

    def lookup(frame):
        from workcell.datasets.loader import objects_from_sample

        for s in samples:
            if kind == "tabletop" and np.array_equal(s["depth"][0], frame.depth):
                return s["mask"][0], objects_from_sample(s), list(s["gt_points"])
            if kind == "pushing":
                for t in range(s["depth"].shape[0]):
                    if np.array_equal(s["depth"][t], frame.depth):
                        return s["mask"][t], objects_from_sample(s, t=t), [np.zeros((1, 3))] * len(s["names"])
            if kind == "pairs":
                for side in ("a_", "b_"):
                    if np.array_equal(s[side + "depth"][0], frame.depth):
                        objs = objects_from_sample(s, prefix=side)
                        # the latent names the object: one-hot of its class id
                        order = sorted(s["a_class_ids"])
                        est = [(o, np.eye(8)[order.index(o.class_id)]) for o in objs]
                        return s[side + "mask"][0], [o for o, _ in est], [lat for _, lat in est]
        raise AssertionError("frame not found")

    return lookup, by_stamp


def test_oracle_scores_perfectly_on_tabletop(tabletop_dir):
    ds = load_split(tabletop_dir, "test")
    lookup, _ = _oracle_for(ds, "tabletop")
    oracle = Oracle(lookup)
    r = evaluate_tabletop(ds, oracle, EvalOptions(progress=False, figures=0))
    assert oracle.reset_calls == len(ds)
    assert r.metrics["pose"]["acc@0.7"] == pytest.approx(1.0)
    assert r.metrics["pose"]["mean_iou"] == pytest.approx(1.0, abs=1e-6)
    assert r.metrics["segmentation"]["ari_fg"]["mean"] == pytest.approx(1.0)
    assert r.metrics["segmentation"]["msc"]["mean"] == pytest.approx(1.0)
    assert r.metrics["reconstruction"]["gt_to_recon_mean_m"]["mean"] == pytest.approx(0.0)


def test_oracle_tracks_perfectly_and_geometric_tracks_well(tmp_path):
    write_synthetic_dataset(tmp_path, "pushing", n=2, res=64)
    ds = load_split(tmp_path, "test")
    lookup, _ = _oracle_for(ds, "pushing")
    r = evaluate_video(ds, Oracle(lookup), EvalOptions(progress=False, figures=0))
    tr = r.metrics["tracking"]
    assert tr["mota"] == pytest.approx(100.0) and tr["motp"] == pytest.approx(100.0) and tr["num_switches"] == 0
    assert tr["mostly_tracked"] == pytest.approx(100.0)
    out = tmp_path / "rep"
    assert main(["evaluate", str(tmp_path), "--pred", "geometric", "-o", str(out), "--no-progress"]) == 0
    m = json.loads((out / "metrics.json").read_text())["metrics"]
    assert m["tracking"]["mota"] > 50.0 and m["tracking"]["num_switches"] == 0
    assert "Thesis Table 4.2" in (out / "report.md").read_text() and (out / "tracking_examples.png").is_file()


def test_matching_on_pairs(tmp_path):
    write_synthetic_dataset(tmp_path, "pairs", n=3, res=64)
    ds = load_split(tmp_path, "test")
    lookup, _ = _oracle_for(ds, "pairs")

    class LatentOracle(Oracle):
        def process(self, frame):
            mask, objects, latents = self.sample_for(frame)
            est = [
                ObjectEstimate(id=o.name, mask_id=o.mask_id, score=1.0, latent=lat) for o, lat in zip(objects, latents)
            ]
            return SceneEstimate(0, mask.astype(np.uint16), est)

    r = evaluate_pairs(ds, LatentOracle(lookup), EvalOptions(progress=False))
    assert r.metrics["matching"]["accuracy_cosine_pct"] == pytest.approx(100.0)
    out = tmp_path / "rep"
    assert main(["evaluate", str(tmp_path), "--pred", "geometric", "-o", str(out), "--no-progress"]) == 0
    m = json.loads((out / "metrics.json").read_text())["metrics"]["matching"]
    assert 0.0 <= m["accuracy_cosine_pct"] <= 100.0 and m["n_objects"] > 0


def test_matching_counts_a_detection_of_no_object_against_the_accuracy(tmp_path):
    """Every detection takes part: a spurious detection whose latent is the nearest to an object's takes
    its match, the object counts as a miss, and the detection is counted as unmatched."""
    write_synthetic_dataset(tmp_path, "pairs", n=3, res=64)
    ds = load_split(tmp_path, "test")
    lookup, _ = _oracle_for(ds, "pairs")
    samples = list(ds)

    class SpuriousInB(Oracle):
        def process(self, frame):
            mask, objects, latents = self.sample_for(frame)
            mask = mask.astype(np.uint16).copy()
            est = [
                ObjectEstimate(id=o.name, mask_id=o.mask_id, score=1.0, latent=lat) for o, lat in zip(objects, latents)
            ]
            if any(np.array_equal(x["b_depth"][0], frame.depth) for x in samples):  # scene B: a detection on the table
                free = np.argwhere(mask == 0)[:9]
                mask[free[:, 0], free[:, 1]] = 999
                # the spurious detection carries the first object's latent, the object itself a far one
                est.append(ObjectEstimate(id="ghost", mask_id=999, score=1.0, latent=est[0].latent.copy()))
                est[0] = ObjectEstimate(id=est[0].id, mask_id=est[0].mask_id, score=1.0, latent=-est[0].latent)
            return SceneEstimate(frame.stamp_ns, mask, est)

    r = evaluate_pairs(ds, SpuriousInB(lookup), EvalOptions(progress=False))
    m = r.metrics["matching"]
    n_pairs = len(ds)
    assert m["unmatched_detections"] == n_pairs  # one ghost per scene B
    assert m["n_detections"] == 2 * m["n_objects"] + n_pairs
    # the first object of each pair is matched to the ghost: a miss
    assert m["accuracy_cosine_pct"] == pytest.approx(100.0 * (m["n_objects"] - n_pairs) / m["n_objects"])


def test_tabletop_scores_box_variants_and_the_model_surface_apart_from_observed_points(tabletop_dir):
    ds = load_split(tabletop_dir, "test")
    lookup, _ = _oracle_for(ds, "tabletop")

    class ShiftedBoxes(Oracle):
        """Boxes 5 cm off; surface points 2 cm off; the true points returned as 'observed'."""

        def process(self, frame):
            mask, objects, points = self.sample_for(frame)
            est = []
            for k, o in enumerate(objects):
                pose = type(o.pose)(o.pose.position + np.array([0.05, 0.0, 0.0]), o.pose.quaternion)
                est.append(
                    ObjectEstimate(
                        id=o.name,
                        mask_id=o.mask_id,
                        score=1.0,
                        pose=pose,
                        size=o.size,
                        points=points[k] + np.array([0.0, 0.0, 0.02]),
                    )
                )
            observed = np.concatenate(points)
            return SceneEstimate(frame.stamp_ns, mask.astype(np.uint16), est, extras={"observed_points": observed})

    opts = EvalOptions(progress=False, figures=0, box_variants={"thesis_box": Oracle(lookup)})
    r = evaluate_tabletop(ds, ShiftedBoxes(lookup), opts)
    pose, rec = r.metrics["pose"], r.metrics["reconstruction"]
    assert pose["mean_iou"] < 0.9 and pose["thesis_box"]["mean_iou"] == pytest.approx(1.0, abs=1e-6)
    assert pose["thesis_box"]["acc@0.7"] == pytest.approx(1.0)
    assert 0.005 < rec["gt_to_recon_mean_m"]["mean"] <= 0.02 + 1e-6  # the model's own (shifted) surface
    assert rec["with_observed_points"]["gt_to_recon_mean_m"]["mean"] == pytest.approx(0.0)


def test_thesis_tables_are_copied_faithfully():
    assert thesis.TABLE_6_3.rows["ObPose (obs. pclds only)"]["acc@0.5"] == (0.61, None)
    assert thesis.TABLE_4_2.rows["APEX"]["mota"] == (50.5, 4.0)
    assert thesis.TABLE_4_1.rows["APEX"]["ari_fg"] == (0.89, 0.02)
    assert thesis.TABLE_6_1.rows["DreamUp3D"]["gt_to_recon_mean_m"] == (0.0075, 0.0010)
    assert thesis.TABLE_6_2.rows["DreamUp3D (cosine distance)"]["accuracy_pct"] == (57.6, None)


def test_bad_targets_exit_nonzero(tmp_path, capsys):
    assert main(["evaluate", str(tmp_path), "--pred", "geometric", "-o", str(tmp_path / "r")]) == 1
    assert "neither a dataset" in capsys.readouterr().err
    write_synthetic_dataset(tmp_path / "d", "tabletop", n=1)
    (tmp_path / "d" / "test" / "DONE").unlink()
    assert main(["evaluate", str(tmp_path / "d"), "--pred", "geometric", "-o", str(tmp_path / "r")]) == 1
    assert "incomplete" in capsys.readouterr().err
    assert (
        main(["evaluate", str(tmp_path / "d"), "--pred", "nope", "--allow-incomplete", "-o", str(tmp_path / "r")]) == 1
    )
