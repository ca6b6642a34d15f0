"""APEX core: module shapes and gradients, mask normalisation (eq. 4.7-4.12), the context term
(eq. 4.18), the shrunk preset's loss falling, checkpoints, the pipeline and the training command."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from apex_tracker.checkpoint import load_model, save_model
from apex_tracker.config import ABLATIONS, MODEL_ALONE, PRESETS, get_preset
from apex_tracker.data import sample_clips, synthetic_video
from apex_tracker.model import Apex, context_term, crop, place
from apex_tracker.pipeline import DEFAULT_CHECKPOINT, REPO_ROOT, ApexPipeline
from apex_tracker.readout import labels_from_output
from workcell.errors import CheckpointError, ConfigError, InputError
from workcell.paths import repo_relative
from workcell.records import CameraModel, RGBDFrame


@pytest.fixture(autouse=True)
def _threads():
    torch.set_num_threads(1)
    torch.manual_seed(0)


def _video(cfg, B=2, T=3, seed=0):
    vids = [synthetic_video(seed + i, cfg.image_size, T=T) for i in range(B)]
    return sample_clips(vids, B, T, np.random.default_rng(seed))


def test_step_shapes_and_gradients():
    cfg = get_preset("test")
    model = Apex(cfg)
    B, T, S = 2, 3, cfg.image_size
    x = _video(cfg, B, T)
    assert x.shape == (B, T, 3, S, S)
    state = model.init_state(B)
    out, state = model.step(x[:, 0], state, tau=0.5)
    K1 = cfg.max_objects + cfg.num_cells
    assert out.masks.shape == (B, 1 + K1, S, S)
    assert out.recon.shape == (B, 3, S, S)
    assert out.box.shape == (B, K1, 4) and out.z_what.shape == (B, K1, cfg.z_what_dim)
    assert out.pres_prob.shape == (B, K1) and out.ids.shape == (B, K1)
    assert state.box.shape == (B, cfg.max_objects, 4) and state.lstm[0].shape == (B, cfg.feat_channels, S // 4, S // 4)
    terms = model(x, tau=0.5)
    assert all(torch.isfinite(v) for v in terms.values())
    terms["loss"].backward()
    for name in ("encoder.lstm.gates.weight", "decoder.fc.weight", "disc_where.weight", "rnn_what.weight_ih",
                 "background.dec_fc.weight", "disc_proposal.0.weight"):
        g = dict(model.named_parameters())[name].grad
        assert g is not None and torch.isfinite(g).all() and g.abs().sum() > 0, name
    # propagation RNNs get gradients once an object is carried over from frame 1 to frame 2
    g = model.rnn_where.weight_ih.grad
    assert g is not None and torch.isfinite(g).all()


def test_mask_normalisation_sums_to_one_and_respects_presence():
    cfg = get_preset("test")
    model = Apex(cfg)
    c = cfg.mask_c
    B, K1, H = 2, 5, 16
    alpha = c * torch.tanh(torch.randn(B, K1, H, H) * 2)  # eq. 4.7 range
    softplus_img = torch.nn.functional.softplus(alpha)
    z_pres = torch.tensor([[1.0, 1.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 0.0, 0.0]])
    masks, m_fg = model.normalise(alpha, softplus_img, z_pres)
    m_bg = 1.0 - m_fg
    total = m_bg + masks.sum(1)
    torch.testing.assert_close(total, torch.ones_like(total))
    assert (masks >= 0).all() and (m_fg <= 1).all()
    # eq. 4.9: present logits lie in [c, 3c], absent ones in [-c, c]: at every pixel an absent
    # component's share is at most the smallest present share (ties only where a present alpha = -c,
    # where m_fg itself is tiny), so absent masks stay ~0
    share = masks[0] / m_fg[0].clamp_min(1e-12)
    assert (share[2:4].max(0).values <= share[[0, 1, 4]].min(0).values + 1e-5).all()
    assert masks[0, 2:4].max() < 0.01
    far = alpha[0, [0, 1, 4]].min(0).values > 0  # where every present alpha > 0, absent shares are < e^-c
    assert masks[0, 2:4][:, far].max() < math.exp(-c)
    # nothing present -> all background
    assert masks[1].abs().max() == 0 and torch.allclose(m_bg[1], torch.ones(H, H))
    # one present component alone: m_1 = m_fg = tanh(softplus(alpha_1)) (eq. 4.8 with one term)
    only = torch.tensor([[1.0, 0, 0, 0, 0]])
    a1 = alpha[:1].clone()
    a1[0, 0] = (a1[0, 0].abs() + 1.0).clamp(max=c)  # present logit >= 2c + 1 beats absent ones (<= c) by >= c + 1
    sp1 = torch.nn.functional.softplus(a1)
    m1, fg1 = model.normalise(a1, sp1, only)
    torch.testing.assert_close(fg1[0], torch.tanh(sp1[0, 0]))
    assert (m1[0, 0] - fg1[0]).abs().max() < (K1 - 1) * math.exp(-(c + 1))


def test_scalor_norm_ablation_is_a_partition():
    cfg = get_preset("test", ablation="scalor_norm")
    model = Apex(cfg)
    alpha = torch.randn(1, 4, 8, 8) * 3
    masks, m_fg = model.normalise(alpha, torch.nn.functional.softplus(alpha), torch.tensor([[1.0, 1.0, 0.0, 1.0]]))
    assert (masks.sum(1) <= 1 + 1e-6).all() and masks[0, 2].abs().max() == 0


def test_context_term_suppresses_rediscovery():
    # scope = 1 - m_prop: a propagated object explains the left half
    scope = torch.ones(1, 8, 8)
    scope[:, :, :4] = 0.0
    sp = torch.zeros(1, 3, 8, 8)
    sp[0, 0, 2:6, 0:4] = 5.0  # proposal entirely on the explained half
    sp[0, 1, 2:6, 4:8] = 5.0  # entirely on the unexplained half
    sp[0, 2, 2:6, 2:6] = 5.0  # half and half
    ctx = context_term(scope, sp)
    torch.testing.assert_close(ctx, torch.tensor([[0.0, 1.0, 0.5]]))


def test_stn_crop_and_place_are_inverse():
    img = torch.zeros(1, 1, 32, 32)
    img[:, :, 8:16, 16:24] = 1.0  # a square at pixels x 16..23, y 8..15
    box = torch.tensor([[0.25, -0.25, 0.25, 0.25]])  # centre x = 20 px, y = 12 px, side 8 px
    g = crop(img, box, 8)
    assert g.mean() > 0.9
    back = place(g, box, 32)
    assert (back[:, :, 8:16, 16:24] > 0.5).float().mean() > 0.9 and back[:, :, :, :12].abs().max() == 0


def test_all_ablations_run():
    for ab in ABLATIONS:
        model = Apex(get_preset("test", ablation=ab, **MODEL_ALONE))  # the gaussian ones have no posterior readout
        terms = model(_video(model.cfg, 1, 2))
        assert torch.isfinite(terms["loss"]), ab
    with pytest.raises(ConfigError):
        get_preset("test", ablation="nonsense")
    with pytest.raises(ConfigError):
        get_preset("nope")
    assert set(PRESETS) == {"cpu", "gpu", "test"}


def test_image_size_must_be_a_power_of_two():
    # 96 passed the old "multiple of 16" check and then failed inside the background encoder
    for bad in (16, 48, 96):
        with pytest.raises(ConfigError, match="power of two"):
            get_preset("test", image_size=bad)
    model = Apex(get_preset("test", image_size=64))
    assert torch.isfinite(model(_video(model.cfg, 1, 2))["loss"])


def test_test_preset_loss_falls():
    cfg = get_preset("test")
    model = Apex(cfg)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    vids = [synthetic_video(i, cfg.image_size, T=6) for i in range(6)]
    rng = np.random.default_rng(0)
    losses = []
    for _ in range(30):
        terms = model(sample_clips(vids, cfg.batch_size, cfg.seq_len, rng), tau=1.0)
        opt.zero_grad()
        terms["loss"].backward()
        opt.step()
        losses.append(float(terms["loss"].detach()))
    assert np.mean(losses[-8:]) < np.mean(losses[:8]) - 0.1, losses


def test_checkpoint_roundtrip_and_refusal(tmp_path):
    model = Apex(get_preset("test"))
    save_model(model, tmp_path / "m.pt")
    loaded = load_model(tmp_path / "m.pt", preset="test")
    for (k, a), b in zip(model.state_dict().items(), loaded.state_dict().values()):
        assert torch.equal(a, b), k
    with pytest.raises(CheckpointError):
        load_model(tmp_path / "m.pt", preset="cpu")
    with pytest.raises(CheckpointError):
        load_model(tmp_path / "missing.pt")
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError):
        load_model(tmp_path / "bad.pt")


def test_inference_options_change_in_the_file_and_in_memory(tmp_path, capsys):
    """`python -m apex_tracker.checkpoint M --set pres_threshold=0.7` rewrites the config (file and config.json),
    keeps the weights, refuses anything but the inference fields; `set_inference_options` does it in memory."""
    import json

    from apex_tracker.checkpoint import main, set_inference_options

    model = Apex(get_preset("test"))
    save_model(model, tmp_path / "model.pt")
    (tmp_path / "config.json").write_text(json.dumps(model.cfg.to_dict()))
    assert main([str(tmp_path / "model.pt"), "--set", "pres_threshold=0.7"]) == 0
    again = load_model(tmp_path / "model.pt", preset="test")
    assert again.cfg.pres_threshold == 0.7 and json.loads((tmp_path / "config.json").read_text())["pres_threshold"] == 0.7
    for (k, a), b in zip(model.state_dict().items(), again.state_dict().values()):
        assert torch.equal(a, b), k
    for bad in ("z_what_dim=3", "pres_threshold", "pres_threshold=high", "max_objects=many"):
        assert main([str(tmp_path / "model.pt"), "--set", bad]) == 2
    assert "error" in capsys.readouterr().out
    set_inference_options(model, ["filter_min_mass=12", "pres_threshold=0.6"])
    assert model.cfg.filter_min_mass == 12.0 and model.cfg.pres_threshold == 0.6
    with pytest.raises(ConfigError):
        set_inference_options(model, ["grid=8"])
    # the carried slots P size only the recurrent state: more of them than trained with step and carry P slots
    set_inference_options(model, [f"max_objects={model.cfg.max_objects + 2}"])
    P = model.cfg.max_objects
    with torch.no_grad():
        x = torch.rand(1, 3, model.cfg.image_size, model.cfg.image_size)
        out, state = model.step(x, model.init_state(1), sample=False, need_loss=False)
        out, state = model.step(x, state, sample=False, need_loss=False)
    assert state.box.shape == (1, P, 4) and state.ids.shape == (1, P)
    assert out.masks.shape[1] == 1 + P + model.cfg.num_cells


def _frames(S=48, T=6):
    v = synthetic_video(5, S, T=T, n_objects=2)
    cam = CameraModel(S, S, np.array([[S, 0, S / 2], [0, S, S / 2], [0, 0, 1.0]]))
    return v, [RGBDFrame(v.rgb[t], np.zeros((S, S), np.float32), cam, None, stamp_ns=t * 10**8) for t in range(T)]


def _eager(model: Apex) -> Apex:
    """An untrained model made to find objects: every discovery proposed, with strong masks (the shipped filter by
    mask mass drops an untrained model's faint ones), so that its outputs hold present tracks."""
    with torch.no_grad():
        model.disc_proposal[2].bias.fill_(6.0)
        model.decoder.net[-1].bias[3].fill_(3.0)
    return model


def test_pipeline_records_and_state():
    model = _eager(Apex(get_preset("test")))
    pipe = ApexPipeline(model)
    _, frames = _frames()
    ests = [pipe.process(f) for f in frames]
    assert all(est.objects for est in ests)
    for f, est in zip(frames, ests):
        assert est.instance_mask.shape == (48, 48) and est.instance_mask.dtype == np.uint16
        assert est.stamp_ns == f.stamp_ns
        labels = set(np.unique(est.instance_mask).tolist()) - {0}
        assert {o.mask_id for o in est.objects} == labels
        for o in est.objects:
            assert o.latent.shape == (model.cfg.z_what_dim,) and len(o.bbox2d) == 4 and o.id == str(o.mask_id)
    assert pipe.state is not None and pipe.frames_since_reset == len(frames)
    # the same frames after reset() give the same result (state really restarted)
    pipe.reset()
    again = [pipe.process(f) for f in frames]
    for a, b in zip(ests, again):
        assert np.array_equal(a.instance_mask, b.instance_mask)
    with pytest.raises(InputError):
        pipe.process(RGBDFrame(np.zeros((48, 48), np.uint8), np.zeros((48, 48), np.float32), frames[0].camera, None))
    with pytest.raises(InputError):
        pipe.process(RGBDFrame(np.zeros((48, 48, 3), np.float32), np.zeros((48, 48), np.float32), frames[0].camera, None))


def test_pipeline_with_merged_segments_boxes_cover_them():
    import dataclasses

    # merge_colour 2 > sqrt(3), the largest RGB distance: every pair of touching segments merges
    cfg = dataclasses.replace(get_preset("test"), merge_colour=2.0, merge_min_border=1).validate()
    model = _eager(Apex(cfg))
    _, frames = _frames()
    model.cfg = dataclasses.replace(cfg, merge_keep_id=True)
    pipe = ApexPipeline(model)
    merged = pipe.process(frames[0])
    # for merge_keep_id next frame: every present track and the id published on it (its group's)
    assert set(pipe.published[0].values()) == set(np.unique(merged.instance_mask).tolist()) - {0}
    assert {o.mask_id for o in merged.objects} == set(pipe.published[0].values())
    pipe.reset()
    assert pipe.published is None
    model.cfg = dataclasses.replace(cfg, merge_keep_id=True, merge_carry_id=True)
    pipe = ApexPipeline(model)
    for f in frames:  # carried ids: every published label is one detection's, the detections' ids are distinct
        est = pipe.process(f)
        labels = set(np.unique(est.instance_mask).tolist()) - {0}
        assert sorted(o.mask_id for o in est.objects) == sorted(labels)
        assert all(o.id == str(o.mask_id) for o in est.objects)
    model.cfg = dataclasses.replace(cfg, merge_colour=0.0)
    plain = ApexPipeline(model).process(frames[0])
    assert len(np.unique(merged.instance_mask)) <= len(np.unique(plain.instance_mask))
    assert {o.mask_id for o in merged.objects} == set(np.unique(merged.instance_mask).tolist()) - {0}
    for o in merged.objects:
        ys, xs = np.nonzero(merged.instance_mask == o.mask_id)
        cx, cy, w, h = o.bbox2d
        assert cx - w / 2 <= xs.min() + 1e-4 and xs.max() + 1 <= cx + w / 2 + 1e-4
        assert cy - h / 2 <= ys.min() + 1e-4 and ys.max() + 1 <= cy + h / 2 + 1e-4


def test_labels_from_output_uses_track_ids():
    model = _eager(Apex(get_preset("test"))).eval()
    v, _ = _frames(32, 2)
    x = torch.from_numpy(v.rgb).permute(0, 3, 1, 2).float()[None] / 255.0
    out = model.infer(x)[0]
    full = model.infer(x, need_loss=True)[0]  # the inference shortcut gives the same masks
    torch.testing.assert_close(out.masks, full.masks)
    comp, track = labels_from_output(out)
    assert comp.shape == track.shape == (1, 32, 32)
    present_ids = set(out.ids[0][out.ids[0] > 0].tolist())
    assert present_ids and set(torch.unique(track).tolist()) - {0} <= present_ids


def test_posterior_readout_is_the_sgmm_posterior():
    """readout="posterior": responsibilities sum to one, are m_k N(x; mu_k, sigma_k) normalised (the same with the
    loss computed or not), give absent candidates nothing, and the labels are their argmax; masks and tracks of
    the default readout are unchanged."""
    import dataclasses

    from apex_tracker.checkpoint import set_inference_options

    torch.manual_seed(0)
    model = _eager(Apex(get_preset("test", **MODEL_ALONE))).eval()
    v, _ = _frames(32, 3)
    x = torch.from_numpy(v.rgb).permute(0, 3, 1, 2).float()[None] / 255.0
    base = model.infer(x)
    assert all(o.resp is None for o in base)
    set_inference_options(model, ["readout=posterior"])
    assert model.cfg.readout == "posterior"
    fast, full = model.infer(x), model.infer(x, need_loss=True)
    for b, o, f in zip(base, fast, full):
        torch.testing.assert_close(o.masks, b.masks)
        assert torch.equal(o.ids, b.ids)
        assert o.resp.shape == o.masks.shape
        torch.testing.assert_close(o.resp.sum(1), torch.ones_like(o.resp[:, 0]))
        torch.testing.assert_close(o.resp, f.resp, atol=1e-4, rtol=1e-4)
        absent = (o.pres[0] < 0.5).nonzero().flatten()
        assert len(absent) == 0 or float(o.resp[0, 1 + absent].max()) == 0.0
        comp, _ = labels_from_output(o)
        r = o.resp.clone()
        r[:, 1:][o.pres < 0.5] = -1.0
        assert torch.equal(comp, r.argmax(1))
    for bad in ("readout=best", "readout=posterior_filter"):
        with pytest.raises(ConfigError):
            set_inference_options(model, [bad])
    with pytest.raises(ConfigError):
        dataclasses.replace(get_preset("test"), ablation="gaussian", readout="posterior").validate()


def test_labels_at_a_higher_resolution():
    """readout_size: the posterior read on a sharper frame. At the model's own size it gives the posterior
    readout's labels exactly; at twice the size the labels are (B, 2S, 2S), absent candidates get no pixel, and
    the pipeline's mask keeps the input's size. A readout_size below the model's or with the mask readout is refused."""
    import dataclasses

    from apex_tracker.checkpoint import set_inference_options
    from apex_tracker.readout import labels_at, read_labels

    model = _eager(Apex(get_preset("test", **MODEL_ALONE))).eval()
    S = model.cfg.image_size
    v, frames = _frames(S, 3)
    x = torch.from_numpy(v.rgb).permute(0, 3, 1, 2).float()[None] / 255.0
    assert all(o.means is None for o in model.infer(x))
    with pytest.raises(ValueError):
        labels_at(model.infer(x)[0], x[:, 0], model.cfg)
    set_inference_options(model, ["readout=posterior"])
    outs = model.infer(x)
    for t, o in enumerate(outs):
        assert o.means.shape == (1, o.masks.shape[1], 3, S, S)
        same = labels_at(o, x[:, t], model.cfg)
        assert all(torch.equal(a, b) for a, b in zip(same, labels_from_output(o)))
        assert all(torch.equal(a, b) for a, b in zip(read_labels(o, model.cfg, x[:, t]), labels_from_output(o)))  # readout_size 0
    set_inference_options(model, [f"readout_size={2 * S}"])
    assert model.cfg.readout_size == 2 * S and isinstance(model.cfg.readout_size, int)
    hi = torch.nn.functional.interpolate(x[:, 0], size=(2 * S, 2 * S), mode="bilinear", align_corners=False)
    comp, track = read_labels(outs[0], model.cfg, hi)
    assert comp.shape == track.shape == (1, 2 * S, 2 * S)
    absent = (outs[0].pres[0] < 0.5).nonzero().flatten() + 1
    assert not bool(torch.isin(comp, absent).any())
    assert set(torch.unique(track).tolist()) - {0} <= set(outs[0].ids[0][outs[0].ids[0] > 0].tolist())
    est = ApexPipeline(model).process(frames[0])
    assert est.instance_mask.shape == frames[0].rgb.shape[:2]
    # readout_local: each label at 2S is one the S x S read gives within one model pixel
    set_inference_options(model, ["readout_local=true"])
    assert model.cfg.readout_local is True
    local, _ = read_labels(outs[0], model.cfg, hi)
    low, _ = labels_from_output(outs[0])
    for yy in range(0, 2 * S, 3):
        for xx in range(0, 2 * S, 3):
            y0, x0 = yy // 2, xx // 2
            near = low[0, max(y0 - 1, 0) : y0 + 2, max(x0 - 1, 0) : x0 + 2]
            assert int(local[0, yy, xx]) in set(near.flatten().tolist())
    with pytest.raises(ConfigError):
        set_inference_options(model, ["readout_local=maybe"])
    set_inference_options(model, ["readout_local=false"])  # without merges, read_labels is labels_at at readout_size
    assert torch.equal(read_labels(outs[0], model.cfg, hi)[0], labels_at(outs[0], hi, model.cfg)[0])
    for bad in ({"readout_size": S // 2, "readout": "posterior"}, {"readout_size": 2 * S, "readout": "masks"}):
        with pytest.raises(ConfigError):
            dataclasses.replace(get_preset("test"), **bad).validate()


def test_train_command_runs_and_resumes(tmp_path):
    from workcell.cli.main import main

    out = tmp_path / "run"
    rc = main(["train", "apex", "--config", "test", "--synthetic", "4", "--out", str(out), "--iterations", "4", "--quiet"])
    assert rc == 0 and (out / "last.pt").exists() and (out / "best.pt").exists()
    assert not list(out.glob("val_*.pt"))  # only with --keep-val-checkpoints
    ck = torch.load(out / "last.pt", weights_only=True)
    assert ck["iteration"] == 4
    rc = main(["train", "apex", "--config", "test", "--synthetic", "4", "--out", str(out), "--iterations", "6", "--resume", "--quiet"])
    assert rc == 0
    assert torch.load(out / "last.pt", weights_only=True)["iteration"] == 6
    lines = (out / "log.jsonl").read_text().splitlines()
    assert any('"val"' in line for line in lines)
    load_model(out / "best.pt", preset="test")
    assert math.isfinite(float(ck["best"]))


def test_train_keeps_the_weights_of_every_validation(tmp_path):
    from workcell.cli.main import main

    out = tmp_path / "run"
    rc = main(["train", "apex", "--config", "test", "--synthetic", "4", "--out", str(out), "--iterations", "4",
               "--set", "val_every=2", "--keep-val-checkpoints", "--quiet"])
    assert rc == 0
    assert sorted(f.name for f in out.glob("val_*.pt")) == ["val_00002.pt", "val_00004.pt"]
    kept = torch.load(out / "val_00004.pt", weights_only=True)
    last = torch.load(out / "last.pt", weights_only=True)
    assert kept["iteration"] == 4 and "ari_fg" in kept["val"]
    assert all(torch.equal(kept["state_dict"][k], v) for k, v in last["state_dict"].items())  # the weights at that validation
    load_model(out / "val_00002.pt", preset="test")


def test_train_init_reinit_restores_the_construction_init(tmp_path, capsys):
    """--init --reinit puts a submodule back as a new model builds it: the residual heads at zero."""
    from workcell.cli.main import main

    base = ["train", "apex", "--config", "test", "--synthetic", "4", "--quiet", "--set", "prop_residual=true"]
    assert main([*base, "--out", str(tmp_path / "a"), "--iterations", "4"]) == 0
    src = torch.load(tmp_path / "a" / "best.pt", weights_only=True)["state_dict"]
    assert src["prop_what_head.weight"].abs().sum() > 0  # trained away from its zero init
    # lr 0: the one fine-tuning step leaves the weights as initialised
    rc = main([*base, "--out", str(tmp_path / "b"), "--iterations", "1", "--lr", "0", "--init", str(tmp_path / "a" / "best.pt"),
               "--reinit", "prop_what_head"])
    assert rc == 0
    sd = torch.load(tmp_path / "b" / "last.pt", weights_only=True)["state_dict"]
    Dw = get_preset("test").z_what_dim
    assert torch.all(sd["prop_what_head.weight"] == 0) and torch.all(sd["prop_what_head.bias"][:Dw] == 0)
    assert torch.allclose(sd["prop_what_head.bias"][Dw:], torch.full((Dw,), -2.0))
    assert torch.equal(sd["prop_where_head.weight"], src["prop_where_head.weight"])  # not re-initialised
    rc = main([*base, "--out", str(tmp_path / "c"), "--iterations", "1", "--init", str(tmp_path / "a" / "best.pt"), "--reinit", "nope"])
    assert rc != 0 and "no such submodule" in capsys.readouterr().err


def test_train_init_from_another_image_size(tmp_path, capsys):
    """--init with weights of another resolution (e.g. a 128x128 fine-tune of 64x64 weights): the convolutions
    carry over, the static background is re-set at the new size, and the background encoder's extra layer and its
    decoder's upsampling stack start new; weights of another architecture are still refused."""
    from workcell.cli.main import main

    base = ["train", "apex", "--config", "test", "--synthetic", "4", "--quiet", "--iterations", "1"]
    assert main([*base, "--out", str(tmp_path / "a")]) == 0  # 32x32 (the test preset)
    src = torch.load(tmp_path / "a" / "best.pt", weights_only=True)["state_dict"]
    size = 2 * get_preset("test").image_size
    rc = main([*base, "--out", str(tmp_path / "b"), "--lr", "0", "--init", str(tmp_path / "a" / "best.pt"),
               "--set", f"image_size={size}"])
    assert rc == 0
    sd = torch.load(tmp_path / "b" / "last.pt", weights_only=True)["state_dict"]
    assert sd["background.static"].shape[-1] == size
    shared = [k for k in src if k in sd and src[k].shape == sd[k].shape and not k.startswith("background.")]
    assert shared and all(torch.equal(sd[k], src[k]) for k in shared)  # lr 0: carried over unchanged
    assert any(k.startswith("background.enc.") and k not in src for k in sd)  # the new downsampling layer
    assert any(k.startswith("background.dec.") and k not in src for k in sd)  # the decoder's longer stack
    assert torch.equal(sd["background.enc.0.0.weight"], src["background.enc.0.0.weight"])  # the rest carried over
    rc = main([*base, "--out", str(tmp_path / "c"), "--init", str(tmp_path / "a" / "best.pt"), "--set", "feat_channels=24"])
    assert rc != 0 and "do not fit this config" in capsys.readouterr().err


def _filter_inputs(model, B=1):
    """Hand-made candidates for ``Apex._next_state``: P propagated + D discovered, all present (q = 0.9)."""
    cfg = model.cfg
    P, D, Dw, R = cfg.max_objects, cfg.num_cells, cfg.z_what_dim, cfg.rnn_hidden
    K1 = P + D
    S = cfg.image_size
    state = model.init_state(B)
    state.ids[:] = torch.arange(1, P + 1)
    state.next_id[:] = P + 1
    q_p = torch.full((B * P,), 0.9)
    q_d = torch.full((B, D), 0.9)
    box_p = torch.zeros(B, P, 4) + 0.2
    box_d = torch.zeros(B, D, 4) + 0.2
    z_pres = torch.ones(B, K1)
    h = torch.zeros(B * P, R)
    args = (torch.zeros(B, 3, S, S), state, state.lstm, q_p, q_d, box_p, box_d, torch.zeros(B * P, Dw),
            torch.zeros(B * D, Dw), z_pres, h, h, h, torch.zeros(B * D, R))
    return args, K1


def test_object_filtering_by_mask_mass():
    """filter_min_mass: a present slot whose mask explains no pixel is dropped (no id, not carried); the
    carried slots are the present ones explaining the most pixels; 0 keeps the presence-only filter."""
    cfg = get_preset("test", filter_min_mass=3.0)
    P, D = cfg.max_objects, cfg.num_cells
    model = Apex(cfg)
    args, K1 = _filter_inputs(model)
    owned = torch.zeros(1, K1)
    owned[0, 0] = 10.0  # propagated slot 0 holds the majority in 10 pixels; the other propagated slots in none
    owned[0, P + 1] = 20.0  # one discovery in 20 pixels
    new_state, ids, _, _, _ = model._next_state(*args, owned)
    assert ids[0, 0] == 1 and (ids[0, 1:P] == -1).all()  # the empty propagated slots lose their ids
    assert ids[0, P + 1] == P + 1 and (ids[0, P:][torch.arange(D) != 1] == -1).all()  # one new track
    assert new_state.pres[0, :2].tolist() == [1.0, 1.0] and (new_state.pres[0, 2:] == 0).all()
    assert new_state.ids[0, :2].tolist() == [P + 1, 1]  # ranked by the pixels they explain
    # presence alone (filter_min_mass 0, the thesis's filter): every present candidate gets an id / a slot
    model0 = Apex(get_preset("test", filter_min_mass=0.0, prop_keep_by_mass=False))
    args0, _ = _filter_inputs(model0)
    _, ids0, _, _, _ = model0._next_state(*args0, owned)
    assert (ids0[0] > 0).all()


def test_config_overrides():
    from apex_tracker.train import _parse_set

    o = _parse_set(["max_scale=0.5", "readout_size=0", "bf16=false", "enc_channels=8,16,16", "filter_min_mass=4"])
    assert o == {"max_scale": 0.5, "readout_size": 0, "bf16": False, "enc_channels": (8, 16, 16), "filter_min_mass": 4.0}
    with pytest.raises(ConfigError):
        _parse_set(["no_such_field=1"])
    with pytest.raises(ConfigError):
        _parse_set(["bg_mod_size=4"])  # not an option of this model


def test_residual_propagation_starts_by_repeating_the_object():
    """prop_residual: before training, a carried object keeps its box and z_what (posterior means) and its
    latents cost no KL against the residual prior, so carrying is not dearer than re-discovering."""
    cfg = get_preset("test", prop_residual=True)
    P = cfg.max_objects
    model = Apex(cfg).eval()
    x = _video(cfg, 1, 2)
    with torch.no_grad():
        state = model.init_state(1)
        _, state = model.step(x[:, 0], state, sample=False)
        state.pres = torch.ones_like(state.pres)  # every slot carried
        out, _ = model.step(x[:, 1], state, sample=False)
        assert torch.allclose(out.box[:, :P], state.box, atol=1e-6)
        assert torch.allclose(out.z_what[:, :P], state.z_what, atol=1e-6)
        from apex_tracker.model import gaussian_kl, split_gaussian

        h = torch.randn(3, cfg.rnn_hidden)
        w_mu, w_std = split_gaussian(model.prop_where_head(h))
        q_mu, q_std = split_gaussian(model.prop_what_head(h))
        zw = torch.randn(3, cfg.z_what_dim)
        p_mu, p_std = split_gaussian(model.prior_prop_res(torch.cat([zw, torch.rand(3, 4)], -1)))
        p_mu = p_mu + torch.cat([torch.zeros(3, 4), zw], -1)
        kl = gaussian_kl(torch.cat([w_mu, zw + q_mu], -1), torch.cat([w_std, q_std], -1), p_mu, p_std, False)
        assert kl.abs().max() < 1e-5


def test_propagated_presence_by_mask_mass():
    """prop_keep_by_mass: a carried object is present (q = 1) whatever the presence RNN says; only the
    mask-mass filter can drop it. Refused without a mass filter."""
    with pytest.raises(ConfigError):
        get_preset("test", prop_keep_by_mass=True, filter_min_mass=0.0)
    cfg = get_preset("test", prop_keep_by_mass=True, filter_min_mass=1.0, prop_residual=True)
    P = cfg.max_objects
    model = Apex(cfg).eval()
    with torch.no_grad():
        model.pres_head.weight.zero_()
        model.pres_head.bias.fill_(-20.0)  # the presence RNN says: gone
        x = _video(cfg, 1, 2)
        state = model.init_state(1)
        _, state = model.step(x[:, 0], state, sample=False)
        state.pres = torch.tensor([[1.0] + [0.0] * (P - 1)])
        out, _ = model.step(x[:, 1], state, sample=False)
    assert out.pres_prob[0, 0] == 1.0 and (out.pres_prob[0, 1:P] == 0).all()


def test_repo_relative_paths_in_result_files(tmp_path):
    assert repo_relative(DEFAULT_CHECKPOINT) == "models/apex_cpu/model.pt"
    assert repo_relative(REPO_ROOT / "runs" / "x" / ".." / "y" / "best.pt") == "runs/y/best.pt"
    outside = tmp_path / "best.pt"
    assert repo_relative(outside) == str(outside)


def test_drop_arm_segments_removes_only_segments_mostly_on_the_arm():
    """The MOT breakdown `mot_arm_ignored`: a predicted segment with > 50 % of its pixels on the arm is removed
    (as MOT16 removes predictions matched to distractors); one mostly off the arm stays whole."""
    from apex_tracker.evaluate import drop_arm_segments

    pred = np.zeros((1, 8, 8), np.int64)
    robot = np.zeros((1, 8, 8), bool)
    robot[0, :, :4] = True
    pred[0, 0:2, 0:4] = 3  # all on the arm
    pred[0, 4:6, 2:8] = 5  # a third on the arm
    out = drop_arm_segments(pred, robot)
    assert not (out == 3).any() and (out == 5).sum() == (pred == 5).sum()
    assert pred[0, 0, 0] == 3  # the input is not changed


def test_readout_figure_writes_both_readouts_and_restores_the_config(tmp_path):
    from PIL import Image

    from apex_tracker.figures import readout_figure

    model = Apex(get_preset("test")).eval()
    v, _ = _frames(32, 3)
    before = model.cfg
    path = readout_figure(model, v, tmp_path / "r.png", frames=3, scale=1)
    assert model.cfg is before
    assert Image.open(path).size == (3 * 32, 4 * 32)  # frames across; input, two readouts, ground truth down


def test_bf16_autocast_only_where_the_device_has_it(monkeypatch):
    """A config's bf16 request turns autocast on only on a device with native bf16 (workcell.numerics): on a CPU
    without it the pipeline's step runs in fp32 (emulated bf16 was about 9x slower there), and the labels are
    the fp32 model's, whatever the config asks."""
    from workcell import numerics

    assert not numerics.bf16_autocast(False, "cpu") and not numerics.bf16_autocast(True, "no-such-device")
    assert numerics.bf16_autocast(True, "cpu") == numerics.native_bf16("cpu")
    try:  # WORKCELL_BF16 overrides the check: on (emulated where not native), off (fp32); a typo is refused
        for mode, expect in (("off", False), ("on", True), ("AUTO", numerics.native_bf16("cpu"))):
            monkeypatch.setenv("WORKCELL_BF16", mode)
            numerics.bf16_mode.cache_clear()
            assert numerics.bf16_autocast(True, "cpu") is expect and not numerics.bf16_autocast(False, "cpu")
        monkeypatch.setenv("WORKCELL_BF16", "fast")
        numerics.bf16_mode.cache_clear()
        with pytest.raises(ConfigError, match="WORKCELL_BF16"):
            numerics.bf16_autocast(True, "cpu")
    finally:
        monkeypatch.delenv("WORKCELL_BF16", raising=False)
        numerics.bf16_mode.cache_clear()
    # native on a CPU: oneDNN's kernels AND bf16 instructions (AVX512-BF16 or AMX); AVX-512 alone is emulated
    kernels = numerics.torch.ops.mkldnn._is_mkldnn_bf16_supported()
    try:
        for flags, expect in ((frozenset({"avx512f", "avx512bw"}), False), (frozenset({"avx512f", "avx512_bf16"}), kernels),
                              (frozenset({"amx_bf16"}), kernels), (None, kernels)):
            monkeypatch.setattr(numerics, "cpu_flags", lambda flags=flags: flags)
            numerics.native_bf16.cache_clear()
            assert numerics.native_bf16("cpu") is bool(expect)
    finally:
        monkeypatch.undo()
        numerics.native_bf16.cache_clear()
    _, frames = _frames()
    labels = {}
    for native in (False, True):
        monkeypatch.setattr(numerics, "native_bf16", lambda device_type, native=native: native)
        for bf16 in (False, True):
            torch.manual_seed(0)
            model = _eager(Apex(get_preset("test", bf16=bf16)))
            pipe = ApexPipeline(model)
            seen = []
            monkeypatch.setattr(model, "step", _recording_step(model.step, seen))
            labels[native, bf16] = [pipe.process(f).instance_mask for f in frames[:2]]
            assert seen == [native and bf16] * 2
    for key in [(False, True), (True, False)]:  # fp32 either way: the same labels as the plain fp32 model
        assert all(np.array_equal(a, b) for a, b in zip(labels[key], labels[False, False]))


def _recording_step(step, seen):
    def wrapped(*args, **kwargs):
        seen.append(torch.is_autocast_enabled("cpu"))
        return step(*args, **kwargs)

    return wrapped


def test_merge_segments_joins_touching_fragments_of_one_colour():
    import dataclasses

    from apex_tracker.ids import merge_segments

    cfg = dataclasses.replace(get_preset("test"), merge_colour=0.15, merge_min_border=3, merge_keep_id=False).validate()
    # components 1 and 2: two halves of one red block (shades 0.05 apart) touching along 6 edges; component 3: a
    # white block touching 2 along 6 edges; component 4: red, but apart from the others
    comp = torch.zeros(1, 10, 12, dtype=torch.long)
    comp[0, 2:8, 1:4], comp[0, 2:8, 4:6], comp[0, 2:8, 6:9], comp[0, 0:2, 10:12] = 1, 2, 3, 4
    frame = torch.zeros(1, 3, 10, 12)
    frame[0, 0][comp[0] == 1], frame[0, 0][comp[0] == 2], frame[0, 0][comp[0] == 4] = 0.8, 0.85, 0.8
    frame[0, :, comp[0] == 3] = 0.9
    ids = torch.tensor([[7, 3, 5, 9]])  # track ids of components 1..4
    merged = merge_segments(comp, frame, ids, cfg)
    assert torch.equal(merged[0][comp[0] == 1].unique(), torch.tensor([2]))  # joined under the older track (id 3)
    assert torch.equal(merged[0][comp[0] == 2].unique(), torch.tensor([2]))
    assert torch.equal(merged[0][comp[0] == 3].unique(), torch.tensor([3]))  # another colour: kept apart
    assert torch.equal(merged[0][comp[0] == 4].unique(), torch.tensor([4]))  # the same colour, not touching
    assert torch.equal(merged[0][comp[0] == 0].unique(), torch.tensor([0]))
    # a border shorter than merge_min_border joins nothing
    assert torch.equal(merge_segments(comp, frame, ids, dataclasses.replace(cfg, merge_min_border=7)), comp)
    # merge_keep_id: the group keeps the id published in the previous frame (7, component 1), not the oldest (3)
    kept = merge_segments(comp, frame, ids, dataclasses.replace(cfg, merge_keep_id=True), published=[{7: 7, 5: 5}])
    assert torch.equal(kept[0][comp[0] == 2].unique(), torch.tensor([1]))
    assert torch.equal(merge_segments(comp, frame, ids, cfg, published=[{7: 7}]), merged)  # off: the oldest
    for bad in ({"merge_colour": -0.1}, {"merge_min_border": 0}):
        with pytest.raises(ConfigError):
            dataclasses.replace(get_preset("test"), **bad).validate()


def test_argmax_channels_is_torchs_argmax():
    from apex_tracker.readout import argmax_channels

    x = torch.randn(2, 7, 9, 11)
    x[:, 3] = x[:, 1]  # ties: the first maximum, as torch's
    x[0, 5, 0, 0] = float("-inf")
    assert torch.equal(argmax_channels(x), x.argmax(1))
    assert torch.equal(argmax_channels(x.round()), x.round().argmax(1))


def test_carry_ids_keeps_a_merged_segments_id_after_its_owner_left():
    from apex_tracker.ids import carry_ids, published_ids

    # frame t: tracks 3 and 5 (components 1, 2) merged, published as 3; track 8 (component 3) alone
    ids = torch.tensor([[3, 5, 8]])
    members = torch.zeros(1, 4, 6, dtype=torch.long)
    members[0, :, 0:2], members[0, :, 2:4], members[0, :, 4:6] = 1, 2, 3
    comp = members.clone()
    comp[members == 2] = 1  # the group under its representative (component 1, track 3)
    track = torch.tensor([[0, 3, 3, 8]])[0][comp]
    pub = published_ids(members, track, ids)
    assert pub == [{3: 3, 5: 3, 8: 8}]
    # frame t+1: track 3 has left; track 5 (now component 1) is alone, track 8 too, track 9 is new
    ids1 = torch.tensor([[5, 8, 9]])
    members1 = torch.zeros(1, 4, 6, dtype=torch.long)
    members1[0, :, 0:3], members1[0, :, 3:5], members1[0, :, 5:6] = 1, 2, 3
    track1 = torch.tensor([[0, 5, 8, 9]])[0][members1]
    assert torch.equal(carry_ids(members1, members1, ids1, [{}]), track1)  # nothing published before: own ids
    carried = carry_ids(members1, members1, ids1, pub)
    assert torch.equal(carried[members1 == 1].unique(), torch.tensor([3]))  # 5 keeps publishing its group's id
    assert torch.equal(carried[members1 == 2].unique(), torch.tensor([8]))  # published under its own id before
    assert torch.equal(carried[members1 == 3].unique(), torch.tensor([9]))  # new: its own id
    assert published_ids(members1, carried, ids1) == [{5: 3, 8: 8, 9: 9}]  # and remembers it next frame
    # the owner back in the frame (track 3 present again) keeps its id; 5 falls back to its own
    ids2 = torch.tensor([[3, 5, 8]])
    track2 = torch.tensor([[0, 3, 5, 8]])[0][members]
    again = carry_ids(members, members, ids2, [{3: 3, 5: 3, 8: 8}])
    assert torch.equal(again, track2)
    # two segments that both were published as 3 (a group split after 3 left): the older one carries it
    ids3 = torch.tensor([[5, 6]])
    members3 = torch.zeros(1, 2, 2, dtype=torch.long)
    members3[0, :, 0], members3[0, :, 1] = 1, 2
    track3 = torch.tensor([[0, 5, 6]])[0][members3]
    split = carry_ids(members3, members3, ids3, [{5: 3, 6: 3}])
    assert torch.equal(split[members3 == 2], track3[members3 == 2])
    assert torch.equal(split[members3 == 1].unique(), torch.tensor([3]))
    assert torch.equal(split[members3 == 2].unique(), torch.tensor([6]))
    # a component with no track id (-1: not present by mass) joined to the group is background in the track image;
    # it is left out of published_ids and never hands the group the background's 0
    ids4 = torch.tensor([[5, -1]])
    comp4 = members3.clone()
    comp4[members3 == 2] = 1
    track4 = torch.tensor([[0, 5, 0]])[0][comp4]
    assert published_ids(members3, track4, ids4) == [{5: 5}]
    held = carry_ids(members3, comp4, ids4, [{5: 3, -1: 0}])
    assert torch.equal(held.unique(), torch.tensor([3]))
