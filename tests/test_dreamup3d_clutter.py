"""DreamUp3D's clutter presets: the shrunk `clutter_test` preset (12 slots, the input colour in the clustering
embedding, a finer background plane) has the shapes and gradients of its design and its loss falls; the
training cache takes 640x480-style frames on the inference's pixel grid and grows by the scenes written
since; a run resumes from its last state and stops at the preset's time budget; the robot-base cut, the
robot's self-filter (URDF forward kinematics of its joint state) and the footprint rule for stacked objects
act as documented."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from dreamup3d_perception.config import get_preset
from dreamup3d_perception.data import build_cache, extend_cache, make_batch, valid_items, view_frame
from dreamup3d_perception.model import Batch, DreamUp3D, Views
from dreamup3d_perception.preprocess import prepare_input
from dreamup3d_perception.synthetic import make_scene, write_split

W, H = 320, 240  # wider than 256 px: read on the preset's pixel grid, as a 640x480 frame is


@pytest.fixture(scope="module")
def cfg():
    return get_preset("clutter_test")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    d = tmp_path_factory.mktemp("clutter_synth")
    write_split(str(d), "train", range(5), width=W, height=H, n_objects=4)
    write_split(str(d), "val", range(100, 102), width=W, height=H, n_objects=4)
    return d


def test_clutter_presets_keep_the_design(cfg):
    for name in ("clutter_cpu", "clutter_gpu"):
        c = get_preset(name)
        assert c.segmentation.n_slots >= 12 and c.preprocess.n_points >= 1024
        assert c.segmentation.rgb_gate_init > 0 and c.object.bg_plane_res > c.object.plane_res
        assert 0 < c.train.budget_minutes <= 360 and c.train.ckpt_every_s <= 600
    assert cfg.segmentation.n_slots == 12
    # the clutter fields default to the shipped behaviour: the cpu network has no colour gate of its own, and no
    # surface-cue term
    assert "gate_rgb" not in dict(DreamUp3D(get_preset("cpu")).named_parameters())
    assert get_preset("cpu").loss.w_boundary == 0 and all(get_preset(n).loss.w_boundary > 0 for n in ("clutter_cpu", "clutter_gpu"))


def test_cache_reads_the_inference_grid_and_grows(dataset, cfg, tmp_path):
    cache = build_cache(dataset, "train", cfg, limit=3)
    assert len(cache) == 3
    s = cfg.train.cache_depth_stride
    assert cache.arrays["depth"].shape[2:] == (H // s, W // s)
    K0 = make_scene(0, width=W, height=H, n_objects=4)["K"][0]
    assert np.allclose(cache.arrays["K"][0, 0, :2], K0[:2] / s, atol=1e-5) and cache.arrays["K"][0, 0, 2, 2] == 1
    assert extend_cache(cache, dataset, "train", cfg, min_age_s=0) == 2 and len(cache) == 5
    assert extend_cache(cache, dataset, "train", cfg, min_age_s=0) == 0
    assert all(v.shape[0] == 5 for v in cache.arrays.values())
    (tmp_path / "train").mkdir()
    (tmp_path / "train" / "scene_7.npz").write_bytes(b"half a file")  # still being written
    assert extend_cache(cache, tmp_path, "train", cfg, min_age_s=0) == 0


def test_clutter_test_preset_shapes_gradients_and_loss_falls(dataset, cfg):
    torch.manual_seed(0)
    cache = build_cache(dataset, "train", cfg)
    items = valid_items(cache)
    model = DreamUp3D(cfg)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.train.lr)
    rng = np.random.default_rng(0)
    fixed = [
        make_batch(cache, [items[i] for i in rng.choice(len(items), 2, replace=False)], cfg, rng) for _ in range(2)
    ]
    S, N = cfg.segmentation.n_slots, cfg.preprocess.n_points
    emb = model.embed(fixed[0], torch.Generator().manual_seed(0))
    assert emb["masks"].shape == (2, N, S + 2) and emb["seeds"].shape == (2, S)
    assert emb["c"].shape == (2, N, 3 + cfg.segmentation.embed_dim + 3)  # position, learned embedding, input colour
    assert torch.allclose(emb["masks"].sum(-1), torch.ones(2, N), atol=1e-5)

    def eval_loss() -> float:
        with torch.no_grad():
            return float(np.mean([float(model(b, torch.Generator().manual_seed(5))["loss"]) for b in fixed]))

    g = torch.Generator().manual_seed(0)
    before = eval_loss()
    for step in range(14):
        out = model(fixed[step % 2], g)
        assert all(torch.isfinite(out[k]) for k in ("obs", "empty", "shape", "att", "sparsity", "kl", "scope"))
        assert cfg.loss.w_boundary > 0 and 0 < float(out["boundary"]) < 20  # the surface cue term is on and bounded
        opt.zero_grad()
        out["loss"].backward()
        if step == 0:
            for name in ("gate_rgb", "gate_color"):
                assert getattr(model, name).grad is not None and getattr(model, name).grad.abs().sum() > 0, name
            assert model.log_sigma.grad is None  # the clutter presets fix the kernel width
            for name in ("backbone", "seg_head", "obj_graf", "shape_graf", "bg_enc", "bg_graf"):
                assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in getattr(model, name).parameters()), (
                    name
                )
        opt.step()
    after = eval_loss()
    assert after < before - 0.05 * abs(before), (before, after)
    model.eval()
    res = model.infer(fixed[0], torch.Generator().manual_seed(0))
    assert res["labels"].shape == (2, N) and res["z"].shape == (2, S, cfg.object.z_dim)
    assert res["labels"].max() <= S


def _train_args(dataset, out, *extra: str) -> argparse.Namespace:
    from dreamup3d_perception import train

    p = argparse.ArgumentParser()
    train.add_arguments(p)
    return p.parse_args(
        [
            "--config",
            "clutter_test",
            "--data",
            str(dataset),
            "--out",
            str(out),
            "--workers",
            "1",
            "--threads",
            "1",
            *extra,
        ]
    )


def test_training_resumes_from_its_last_state_and_stops_at_the_budget(dataset, tmp_path):
    from dreamup3d_perception import train
    from dreamup3d_perception.checkpoint import read_checkpoint

    out = tmp_path / "run"
    assert train.run(_train_args(dataset, out, "--max-iters", "3")) == 0
    first = read_checkpoint(out / "last.pt")["train_state"]
    assert first["iteration"] == 3
    assert train.run(_train_args(dataset, out, "--max-iters", "5", "--resume")) == 0
    second = read_checkpoint(out / "last.pt")["train_state"]
    assert second["iteration"] == 5 and second["elapsed_s"] > first["elapsed_s"]
    assert (out / "last.pt").stat().st_size < 40e6
    # a budget already spent: the resumed run stops without another step
    spent = f"train.budget_minutes={second['elapsed_s'] / 120.0}"
    assert train.run(_train_args(dataset, out, "--max-iters", "50", "--resume", "--set", spent)) == 0
    assert read_checkpoint(out / "last.pt")["train_state"]["iteration"] == 5
    log = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    assert any("val" in rec for rec in log)


def test_robot_base_cut_drops_the_points_around_the_configured_base(cfg):
    scene = make_scene(3, width=W, height=H, n_objects=3)
    fr = view_frame(scene, 0)
    pc = cfg.preprocess
    free = prepare_input(fr, type(pc)(**{**pc.__dict__, "robot_base_xyz": ()}), np.random.default_rng(0))
    base = scene["poses"][0, :3]  # pretend the robot stands where box 0 is
    cut = prepare_input(fr, type(pc)(**{**pc.__dict__, "robot_base_xyz": tuple(base)}), np.random.default_rng(0))

    def near(mi) -> float:
        pw = mi.points @ mi.T_world_table[:3, :3].T + mi.T_world_table[:3, 3]
        return float((np.linalg.norm(pw[:, :2] - base[:2], axis=1) < pc.robot_base_radius_m).mean())

    assert near(free) > 0.05 and near(cut) == 0.0


def test_a_stacked_object_gets_no_footprint(cfg):
    """box_on_table_max_gap_m: a slot whose lowest point is 10 cm above the table keeps its own height; with the
    rule off (0, the cpu preset) its box reaches down to the table."""
    rng = np.random.default_rng(0)
    low = rng.uniform([-0.03, -0.03, 0.0], [0.03, 0.03, 0.05], (64, 3))
    high = rng.uniform([0.1, -0.03, 0.10], [0.16, 0.03, 0.14], (64, 3))
    pts = torch.tensor(np.concatenate([low, high])[None], dtype=torch.float32)
    views = Views(torch.zeros(1, 1, 4, 4), torch.eye(3)[None, None], torch.eye(4)[None, None])
    batch = Batch(points=pts, colors=torch.zeros_like(pts), bg_points=pts[:, :4], bg_colors=pts[:, :4], views=views)
    S = cfg.segmentation.n_slots
    members = torch.zeros(1, S, 128, dtype=torch.bool)
    members[0, 0, :64] = True
    members[0, 1, 64:] = True
    seeds = torch.tensor([[0, 64] + [0] * (S - 2)])
    bottoms = {}
    for gap in (0.0, 0.02):
        c = get_preset("clutter_test")
        c.object.box_on_table_max_gap_m = gap
        poses = DreamUp3D(c).fit_poses(batch, members, seeds, None, level=1, refine=2)
        R, T, size = poses.R[0, :2], poses.T[0, :2], poses.size[0, :2]
        bottoms[gap] = T[:, 2] - (np.abs(R[:, 2, :]) * size).sum(-1) / 2  # lowest corner of each box
    assert bottoms[0.0][1] < 0.005 and bottoms[0.02][0] < 0.005  # boxes reach the table ...
    assert bottoms[0.02][1] > 0.09  # ... except the stacked one under the rule


def test_card_of_a_clutter_run_names_its_data_and_the_clutter_bars(tmp_path):
    from dreamup3d_perception.card import main
    from dreamup3d_perception.checkpoint import save_checkpoint

    run = tmp_path / "run"
    info = {"iteration": 9, "elapsed_s": 600.0, "threads": 1, "val_ari_fg": 0.8}
    save_checkpoint(run / "best" / "model.pt", DreamUp3D(get_preset("clutter_test")), {"train_info": info})
    ev = tmp_path / "dreamup3d_clutter_test"
    ev.mkdir()
    metrics = {"segmentation": {"ari_fg": {"mean": 0.92}, "msc_fg": {"mean": 0.7}}, "pose": {"acc@0.7": 0.25}}
    (ev / "metrics.json").write_text(json.dumps({"metrics": metrics}))
    out = tmp_path / "dreamup3d_clutter_cpu"
    args = ["--run", str(run), "--which", "best", "--out", str(out), "--data", "data/clutter", "--kind", "clutter"]
    assert main([*args, "--eval", str(ev)]) == 0
    card = (out / "MODEL_CARD.md").read_text()
    assert "`workcell dataset generate clutter`" in card and "| iterations | 9 (batch 2) |" in card
    assert "**bar: ARI-FG >= 0.90** | met (0.92)" in card and "**bar: MSC-FG >= 0.80** | NOT met (0.7)" in card
    assert "**bar: box IoU accuracy at 0.7 >= 0.2** | met (0.25)" in card


def test_robot_forward_kinematics_matches_the_simulator_and_marks_points_on_its_links():
    """The self-filter's URDF forward kinematics gives pybullet's link frames for random joint states, and
    near() marks points 1 cm off the link surfaces but not points 10 cm away from every link."""
    import pybullet
    import pybullet_data
    from scipy.spatial import cKDTree

    from dreamup3d_perception.robot_filter import RobotState, panda

    model = panda()
    client = pybullet.connect(pybullet.DIRECT)
    try:
        uid = pybullet.loadURDF(
            str(Path(pybullet_data.getDataPath()) / "franka_panda" / "panda.urdf"),
            [-0.55, 0.0, 0.0],
            useFixedBase=True,
            physicsClientId=client,
        )
        info = [
            pybullet.getJointInfo(uid, j, physicsClientId=client)
            for j in range(pybullet.getNumJoints(uid, physicsClientId=client))
        ]
        joint = {i[1].decode(): i[0] for i in info}
        rng = np.random.default_rng(0)
        T = np.eye(4)
        T[:3, 3] = [-0.55, 0.0, 0.0]
        for _ in range(3):
            q = np.r_[rng.uniform(-1.5, 1.5, 7), rng.uniform(0.0, 0.04, 2)]
            for name, v in zip(model.joint_names, q):
                pybullet.resetJointState(uid, joint[name], v, physicsClientId=client)
            poses = model.link_poses(RobotState(q, T))
            for i in info:
                s = pybullet.getLinkState(uid, i[0], computeForwardKinematics=True, physicsClientId=client)
                assert np.allclose(poses[i[12].decode()][:3, 3], s[4], atol=1e-5)
    finally:
        pybullet.disconnect(client)
    state = RobotState(q, T)
    surf = model.surface(state)
    normal_ish = rng.normal(size=surf[:50].shape)
    near = surf[:50] + 0.01 * normal_ish / np.linalg.norm(normal_ish, axis=1, keepdims=True)
    far = rng.uniform(-0.4, 0.4, (400, 3)) + [0.3, 0.0, 0.2]
    far = far[cKDTree(surf).query(far)[0] > 0.1]
    assert model.near(near, state, 0.02).all() and not model.near(far, state, 0.02).any() and len(far)


def test_a_fixed_kernel_width_is_used_and_not_trained(dataset, cfg):
    import copy
    import math

    assert cfg.segmentation.kernel_sigma == pytest.approx(1 / (12 * math.log(2)))  # the learned kernel's start
    fixed_cfg = copy.deepcopy(cfg)
    fixed_cfg.segmentation.kernel_sigma = 0.05
    torch.manual_seed(0)
    model = DreamUp3D(fixed_cfg)
    cache = build_cache(dataset, "train", fixed_cfg)
    items = valid_items(cache)
    batch = make_batch(cache, items[:2], fixed_cfg, np.random.default_rng(0))
    assert float(model.kernel_log_sigma()) == pytest.approx(math.log(0.05))
    out = model(batch, torch.Generator().manual_seed(0))
    out["loss"].backward()
    assert model.log_sigma.grad is None  # the parameter stays in the state dict, untrained
    assert model.gate_color.grad is not None and model.gate_color.grad.abs().sum() > 0
    assert float(out["sigma"]) == pytest.approx(0.05)
    # a narrower kernel gives each seed a smaller share of the scene than the learned one at its start
    learned_cfg = copy.deepcopy(cfg)
    learned_cfg.segmentation.kernel_sigma = 0.0
    learned = DreamUp3D(learned_cfg)
    learned.load_state_dict(model.state_dict())
    with torch.no_grad():
        m_fixed = model.embed(batch, torch.Generator().manual_seed(1))["masks"]
        m_learned = learned.embed(batch, torch.Generator().manual_seed(1))["masks"]
    assert m_fixed[..., 1].sum() < m_learned[..., 1].sum()
