"""DreamUp3D model: shapes and gradients of every module, IC-SBP, the box search, preprocessing,
checkpoints, and the shrunk `test` preset whose loss falls in a few CPU steps (synthetic scenes)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from dreamup3d_perception.checkpoint import load_model, save_checkpoint
from dreamup3d_perception.config import get_preset
from dreamup3d_perception.data import build_cache, make_batch, valid_items, view_frame
from dreamup3d_perception.model import DreamUp3D, free_space
from dreamup3d_perception.nets import KPConv, PlaneGRAF, PointEncoder, PointUNet, TriplaneGRAF, icsbp, knn
from dreamup3d_perception.preprocess import fit_plane, prepare_input
from dreamup3d_perception.so3 import healpix_so3_grid, min_volume_box
from dreamup3d_perception.synthetic import make_scene, write_split
from workcell.errors import CameraInfoError, CheckpointError, InputError


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    d = tmp_path_factory.mktemp("synth")
    write_split(str(d), "train", range(8))
    write_split(str(d), "val", range(100, 102))
    return d


@pytest.fixture(scope="module")
def cfg():
    return get_preset("test")


def test_kpconv_and_unet_shapes_and_gradients():
    torch.manual_seed(0)
    pts = torch.rand(2, 64, 3) * 0.2
    f = torch.rand(2, 64, 4, requires_grad=True)
    conv = KPConv(4, 8, radius=0.05, n_kernel=7)
    out = conv(pts, pts, f, knn(pts, pts, 8))
    assert out.shape == (2, 64, 8)
    out.sum().backward()
    assert f.grad is not None and f.grad.abs().sum() > 0 and conv.weight.grad.abs().sum() > 0
    net = PointUNet((8, 16), stride=4, k=8, n_kernel=7, radius=0.03, out_dim=12)
    rgb = torch.rand(2, 64, 3, requires_grad=True)
    zeta = net(pts, rgb)
    assert zeta.shape == (2, 64, 12)
    zeta.pow(2).mean().backward()
    assert rgb.grad.abs().sum() > 0


def test_kpconv_is_translation_invariant():
    torch.manual_seed(0)
    pts = torch.rand(1, 50, 3) * 0.2
    f = torch.rand(1, 50, 4)
    conv = KPConv(4, 6, radius=0.05, n_kernel=7)
    nbr = knn(pts, pts, 8)
    a = conv(pts, pts, f, nbr)
    b = conv(pts + 1.0, pts + 1.0, f, nbr)
    assert torch.allclose(a, b, atol=1e-4)


def test_icsbp_masks_sum_to_one_and_gradients_flow():
    torch.manual_seed(0)
    c = torch.randn(3, 100, 5, requires_grad=True)
    p_bg = torch.rand(3, 100)
    log_sigma = torch.tensor(0.0, requires_grad=True)
    m, seeds, active = icsbp(c, 1 - p_bg, 4, log_sigma, torch.Generator().manual_seed(1))
    masks = torch.cat([p_bg[..., None], m], -1)
    assert masks.shape == (3, 100, 6) and seeds.shape == (3, 4) and active.shape == (3, 4)
    assert torch.allclose(masks.sum(-1), torch.ones(3, 100), atol=1e-5)
    assert (masks >= 0).all()
    (m[..., 0] * torch.arange(100.0)).sum().backward()
    assert c.grad.abs().sum() > 0 and log_sigma.grad is not None


def test_icsbp_seed_comes_from_the_scope():
    c = torch.randn(1, 50, 3)
    scope = torch.zeros(1, 50)
    scope[0, 7] = 1.0  # only one point is unexplained: every seed must be it
    _, seeds, active = icsbp(c, scope, 3, torch.tensor(0.0), torch.Generator().manual_seed(0))
    assert int(seeds[0, 0]) == 7 and active[0, 0] == 1


def test_encoders_and_grafs_shapes_and_gradients():
    torch.manual_seed(0)
    enc = PointEncoder(c_feat=6, hidden=16, out=8)
    p, rgb, f = torch.rand(4, 30, 3), torch.rand(4, 30, 3), torch.rand(4, 30, 6, requires_grad=True)
    mu, lv = enc(p, rgb, f, torch.rand(4, 30))
    assert mu.shape == (4, 8) and lv.shape == (4, 8)
    graf = TriplaneGRAF(8, res=8, channels=4, hidden=16, color=True)
    logit, col = graf(mu, torch.rand(4, 20, 3) * 2 - 1)
    assert logit.shape == (4, 20) and col.shape == (4, 20, 3)
    (logit.sum() + col.sum()).backward()
    assert f.grad.abs().sum() > 0 and graf.to_planes.weight.grad.abs().sum() > 0
    outside, _ = graf(mu.detach(), torch.full((4, 5, 3), 1.5))
    assert torch.all(outside == -10.0)  # an object GRAF is empty outside its cube
    bg = PlaneGRAF(8, res=8, channels=4, hidden=16, thickness=0.01, extent=0.5)
    q = torch.tensor([[[0.0, 0.0, 0.0], [0.0, 0.0, 0.2], [0.0, 0.0, -0.2]]])
    bl, bc = bg(torch.rand(1, 8), q)
    assert bl[0, 0] > 0 > bl[0, 1] and bl[0, 2] < 0 and bc.shape == (1, 3, 3)  # only the table plane is occupied


def test_healpix_grid_sizes_and_orthonormal():
    assert len(healpix_so3_grid(1)) == 576 and len(healpix_so3_grid(2)) == 4608
    R = healpix_so3_grid(1)
    assert np.allclose(R @ R.transpose(0, 2, 1), np.eye(3), atol=1e-9) and np.allclose(np.linalg.det(R), 1.0)


def _cuboid(rng, size, n=1500):
    p = rng.uniform(-0.5, 0.5, (n, 3))
    ax = rng.integers(0, 3, n)
    p[np.arange(n), ax] = np.sign(p[np.arange(n), ax]) * 0.5
    return p * size


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_box_search_recovers_rotation_up_to_symmetry(seed):
    rng = np.random.default_rng(seed)
    size = np.array([0.05, 0.11, 0.2])
    R0 = Rotation.random(random_state=seed).as_matrix()
    pts = _cuboid(rng, size) @ R0.T + [0.1, -0.05, 0.1]
    fit = min_volume_box(pts, level=2, beta=0.01)
    M = fit.R.T @ R0  # must be a signed permutation (the box's symmetry group)
    assert np.allclose(np.abs(M).max(axis=1), 1.0, atol=0.02)
    assert np.allclose(np.sort(fit.size), np.sort(size), atol=0.006)
    assert np.allclose(fit.center, [0.1, -0.05, 0.1], atol=0.004)


def test_box_search_picks_the_rotation_closest_to_the_reference():
    rng = np.random.default_rng(3)
    pts = _cuboid(rng, np.array([0.1, 0.1, 0.1]))  # a cube: 24 equal-volume solutions
    fit = min_volume_box(pts, level=2, beta=0.01)
    assert np.degrees(np.arccos(np.clip((np.trace(fit.R) - 1) / 2, -1, 1))) < 5.0


def test_plane_ransac_and_preprocessing():
    rng = np.random.default_rng(0)
    table = np.c_[rng.uniform(-0.3, 0.3, (2000, 2)), rng.normal(0, 0.001, 2000)]
    n, d = fit_plane(table, 0.005, 100, rng)
    assert abs(abs(n[2]) - 1) < 1e-3 and abs(d) < 2e-3
    scene = make_scene(0, width=64, height=64)
    mi = prepare_input(view_frame(scene, 0), get_preset("test").preprocess, rng)
    assert mi.points.shape == (256, 3) and mi.n_fg > 0
    assert mi.points[:, 2].min() > 0.005  # foreground only: above the table plane
    assert np.abs(mi.bg_points[:, 2]).max() < 0.01


def test_bad_frames_raise_clear_errors():
    scene = make_scene(0, width=32, height=32)
    fr = view_frame(scene, 0)
    cfg = get_preset("test").preprocess
    from dataclasses import replace

    with pytest.raises(InputError, match="depth"):
        prepare_input(replace(fr, depth=np.zeros_like(fr.depth)), cfg)
    with pytest.raises(InputError, match="does not match"):
        prepare_input(replace(fr, depth=fr.depth[:-1]), cfg)
    with pytest.raises(CameraInfoError):
        prepare_input(replace(fr, camera=replace(fr.camera, width=99)), cfg)
    with pytest.raises(InputError, match="uint8"):
        prepare_input(replace(fr, rgb=fr.rgb.astype(np.float32)), cfg)


def test_free_space_test():
    scene = make_scene(1, width=48, height=48)
    from dreamup3d_perception.model import Views

    T_ct = np.linalg.inv(scene["T_world_camera"][0])
    views = Views(torch.tensor(scene["depth"][:1][None]), torch.tensor(scene["K"][:1][None], dtype=torch.float32),
                  torch.tensor(T_ct[None, None], dtype=torch.float32))
    eye = scene["T_world_camera"][0][:3, 3]
    pts = torch.tensor([[eye * 0.8, [0.0, 0.0, -0.1]]], dtype=torch.float32)  # near the camera; under the table
    free = free_space(pts, views)
    assert free.tolist() == [[True, False]]


def test_test_preset_trains_and_loss_falls(dataset, cfg, tmp_path):
    torch.manual_seed(0)
    cache = build_cache(dataset, "train", cfg)
    items = valid_items(cache)
    model = DreamUp3D(cfg)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.train.lr)
    rng = np.random.default_rng(0)
    fixed = [make_batch(cache, [items[i] for i in rng.choice(len(items), 2, replace=False)], cfg, rng) for _ in range(2)]
    g = torch.Generator().manual_seed(0)

    def eval_loss() -> float:
        with torch.no_grad():
            return float(np.mean([float(model(b, torch.Generator().manual_seed(5))["loss"]) for b in fixed]))

    before = eval_loss()
    for step in range(14):
        out = model(fixed[step % 2], g)
        for k in ("obs", "empty", "shape", "att", "sparsity", "kl", "scope"):
            assert torch.isfinite(out[k]), k
        opt.zero_grad()
        out["loss"].backward()
        opt.step()
    after = eval_loss()
    assert after < before - 0.05 * abs(before), (before, after)
    # every trainable module received gradient
    for name in ("backbone", "seg_head", "feat_head", "obj_enc", "obj_graf", "shape_enc", "shape_graf", "bg_enc", "bg_graf"):
        mod = getattr(model, name)
        assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in mod.parameters()), name
    # inference: labels, poses, latents
    model.eval()
    res = model.infer(fixed[0], torch.Generator().manual_seed(0))
    assert res["labels"].shape == (2, cfg.preprocess.n_points) and res["z"].shape == (2, cfg.segmentation.n_slots, cfg.object.z_dim)
    # checkpoint round trip and a refused mismatching config
    save_checkpoint(tmp_path / "m" / "model.pt", model)
    again = load_model(tmp_path / "m")
    for (k, a), b in zip(model.state_dict().items(), again.state_dict().values()):
        assert torch.equal(a, b), k
    bad = get_preset("test")
    bad.backbone.channels = (8, 8)
    save_checkpoint(tmp_path / "bad" / "model.pt", DreamUp3D(bad))
    with pytest.raises(CheckpointError, match="another config"):
        load_model(tmp_path / "bad")
    with pytest.raises(CheckpointError):
        load_model(tmp_path / "missing")


def test_alternative_completion_seeds_are_members_and_add_completion_voxels(dataset, cfg):
    """completion_seeds > 1: the extra seeds are member points of their slot (first the one nearest
    the slot centroid), deterministic, and their voxel grids join the box cloud."""
    torch.manual_seed(0)
    cache = build_cache(dataset, "train", cfg)
    items = valid_items(cache)
    batch = make_batch(cache, items[:2], cfg, np.random.default_rng(0))
    model = DreamUp3D(cfg).eval()
    N = batch.points.shape[1]
    S = cfg.segmentation.n_slots
    members = torch.zeros(2, S, N, dtype=torch.bool)
    members[:, 0, : N // 2] = True  # slot 0 owns the first half of the points, the others nothing
    seeds = torch.zeros(2, S, dtype=torch.long)
    alts = model.alternative_seeds(batch, members, seeds, 2)
    assert len(alts) == 2
    for alt in alts:
        assert bool(members[0, 0, alt[0, 0]]) and bool(members[1, 0, alt[1, 0]])
        assert torch.equal(alt[:, 1:], seeds[:, 1:])  # slots without members keep their seed
    centroid = batch.points[0, : N // 2].mean(0)
    d = torch.linalg.norm(batch.points[0, : N // 2] - centroid, dim=-1)
    assert int(alts[0][0, 0]) == int(d.argmin())
    assert all(torch.equal(a, b) for a, b in zip(alts, model.alternative_seeds(batch, members, seeds, 2)))
    # the union of completions: occupied voxels of every grid join the cloud
    V = model.grid().shape[0]
    logits = torch.full((2, S, V), 10.0)  # "everything occupied"
    one = model.fit_poses(batch, members, seeds, logits, level=1, refine=0)
    two = model.fit_poses(batch, members, seeds, logits, level=1, refine=0, extra_completions=[(logits, alts[0])])
    assert two.n_comp[0, 0] >= one.n_comp[0, 0]
    # box_rotation_from="observed": the rotation of the observed points' box, extents over every point
    model.cfg.object.box_rotation_from = "observed"
    obs_only = model.fit_poses(batch, members, seeds, None, level=1, refine=0)
    mixed = model.fit_poses(batch, members, seeds, logits, level=1, refine=0)
    assert np.allclose(mixed.R[0, 0], obs_only.R[0, 0])
    assert np.all(mixed.size[0, 0] >= obs_only.size[0, 0] - 1e-9)
    assert np.allclose(mixed.R[0, 0] @ mixed.R[0, 0].T, np.eye(3), atol=1e-9)


def test_inference_options_of_a_checkpoint_can_be_changed_and_others_are_refused(cfg, tmp_path):
    from dreamup3d_perception.checkpoint import main, read_checkpoint, set_inference_options

    model = DreamUp3D(cfg)
    save_checkpoint(tmp_path / "m" / "model.pt", model)
    changed = set_inference_options(tmp_path / "m", {"completion_max_dist_m": 0.05, "completion_seeds": 3})
    assert changed["completion_max_dist_m"][1] == 0.05
    again = load_model(tmp_path / "m")
    assert again.cfg.object.completion_seeds == 3 and again.cfg.object.completion_max_dist_m == 0.05
    for (k, a), b in zip(model.state_dict().items(), again.state_dict().values()):
        assert torch.equal(a, b), k  # weights untouched
    assert read_checkpoint(tmp_path / "m")["config"]["object"]["completion_seeds"] == 3
    with pytest.raises(CheckpointError, match="not an inference option"):
        set_inference_options(tmp_path / "m", {"z_dim": 8})
    assert main([str(tmp_path / "m"), "--set", "voxels=4"]) == 2
    assert main([str(tmp_path / "m"), "--set", "completion_seeds=1"]) == 0
    assert load_model(tmp_path / "m").cfg.object.completion_seeds == 1


def test_fine_tune_from_a_checkpoint_with_jittered_shape_voxels(dataset, cfg, tmp_path):
    """`workcell train dreamup3d --init CKPT`: a checkpoint trained with the shape voxels at their centres
    (``--set train.voxel_jitter=false``) is fine-tuned from its weights with the preset's jittered voxels (drawn
    inside their cells, so the shape logits differ from the centres'); malformed or unknown --set items are refused."""
    import argparse
    from dataclasses import replace

    from dreamup3d_perception import train
    from workcell.errors import ConfigError

    torch.manual_seed(0)
    assert cfg.train.voxel_jitter is True  # the preset's (shipped) training
    centred = replace(cfg, train=replace(cfg.train, voxel_jitter=False))
    save_checkpoint(tmp_path / "init" / "model.pt", DreamUp3D(centred))
    p = argparse.ArgumentParser()
    train.add_arguments(p)
    args = p.parse_args(["--config", "test", "--data", str(dataset), "--out", str(tmp_path / "ft"), "--init",
                         str(tmp_path / "init"), "--max-iters", "3", "--workers", "1"])
    assert train.run(args) == 0
    assert load_model(tmp_path / "init").cfg.train.voxel_jitter is False
    tuned = load_model(tmp_path / "ft" / "last.pt")
    assert tuned.cfg.train.voxel_jitter is True and tuned.cfg.train.max_iters == 3
    # the jitter: one point inside each voxel, never outside its cell
    cache = build_cache(dataset, "train", cfg)
    batch = make_batch(cache, valid_items(cache)[:1], cfg, np.random.default_rng(0))
    model = DreamUp3D(cfg)
    emb = model.embed(batch, torch.Generator().manual_seed(0))
    w = emb["masks"][..., 1:cfg.segmentation.n_slots + 1].permute(0, 2, 1)
    g = model.voxel_grid + (torch.rand(model.voxel_grid.shape) - 0.5) * (2.0 / cfg.object.voxels)
    centres, _ = model.shape_completion(batch, emb["feat"], w, emb["seeds"])
    jittered, _ = model.shape_completion(batch, emb["feat"], w, emb["seeds"], g)
    assert centres.shape == jittered.shape and not torch.allclose(centres, jittered)
    for bad in (["train.voxel_jitter=maybe"], ["nosuch.field=1"], ["train.lr"], ["object.nosuch=2"]):
        c = get_preset("test")
        with pytest.raises(ConfigError):
            train.apply_overrides(c, bad)
    c = get_preset("test")
    train.apply_overrides(c, ["train.lr=4e-4", "train.voxel_jitter=false", "object.voxels_infer=12", "backbone.channels=8,16"])
    assert c.train.lr == 4e-4 and c.train.voxel_jitter is False and c.object.voxels_infer == 12
    assert c.backbone.channels == (8, 16)
