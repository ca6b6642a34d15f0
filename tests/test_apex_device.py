"""APEX off the CPU (checked here without an accelerator): every tensor the model makes follows its input's
device, the --device option, the WebP pack that carries the data to a lent accelerator, and the
`python -m apex_tracker.train` entry point that the device script calls."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from apex_tracker.config import get_preset
from apex_tracker.data import VideoFolder, load_video, synthetic_video
from apex_tracker.model import Apex, model_device
from apex_tracker.pack import decode_frames, encode_frames
from apex_tracker.pack import main as pack_main
from apex_tracker.readout import read_labels
from apex_tracker.train import main as train_main
from apex_tracker.train import resolve_device
from workcell.errors import ConfigError, DatasetError


@pytest.fixture(autouse=True)
def _threads():
    torch.set_num_threads(1)
    torch.manual_seed(0)


def test_no_tensor_is_made_on_the_default_device():
    """With the default device set to 'meta', a tensor made without ``device=`` lands there and the first op
    that mixes it with the CPU input raises: the model must run as on CUDA, where such a tensor would sit on the CPU."""
    cfg = get_preset("test", readout="posterior", readout_size=64, readout_local=True, prop_residual=True,
                     prop_keep_by_mass=True, inclusive_kl=True, filter_min_mass=1.0)
    model = Apex(cfg)
    x = torch.rand(2, 3, 3, 32, 32)
    frame = torch.rand(1, 3, 64, 64)
    torch.set_default_device("meta")
    try:
        # the detector works: a tensor made without device= cannot meet the CPU input
        with pytest.raises(RuntimeError, match="device"):
            _ = torch.zeros(3) + torch.ones(3, device="cpu")
        terms = model(x, tau=0.7)
        terms["loss"].backward()
        model.eval()
        outs = model.infer(x[:1])
        comp, track = read_labels(outs[-1], cfg, frame)
    finally:
        torch.set_default_device("cpu")
    assert terms["loss"].device.type == "cpu" and torch.isfinite(terms["loss"])
    assert comp.device.type == "cpu" and track.shape == (1, 64, 64)
    assert all(p.grad is None or torch.isfinite(p.grad).all() for p in model.parameters())
    assert model_device(model).type == "cpu"
    cpu = outs[-1].to("cpu")
    assert cpu.masks.device.type == "cpu" and torch.equal(cpu.masks, outs[-1].masks)


def test_resolve_device():
    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    with pytest.raises(ConfigError, match="not a torch device"):
        resolve_device("gpu0")
    with pytest.raises(ConfigError, match="only cpu and cuda"):
        resolve_device("meta")
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match="no CUDA device"):
            resolve_device("cuda")


def _write_split(d, seeds, size=32, T=4):
    d.mkdir(parents=True)
    for s in seeds:
        v = synthetic_video(s, size, T=T)
        np.savez_compressed(d / f"video_{s:07d}.npz", rgb=v.rgb, mask=v.mask, robot_mask=v.robot_mask, seed=np.int64(s))
    (d / "DONE").write_text("done\n")


def test_pack_roundtrip_keeps_labels_and_is_close(tmp_path):
    rgb = synthetic_video(3, 32, T=5).rgb
    data, ends = encode_frames(rgb, 90)
    assert ends.shape == (5,) and data.dtype == np.uint8 and ends[-1] == len(data)
    back = decode_frames(data, ends, rgb.shape)
    assert back.shape == rgb.shape and back.dtype == np.uint8
    assert np.abs(back.astype(int) - rgb).mean() < 8  # lossy, but close (measured 2.4 / 255 on the pushing data)

    _write_split(tmp_path / "data" / "val", [1, 2])
    rc = pack_main([str(tmp_path / "data"), "--out", str(tmp_path / "pack"), "--splits", "val", "--quiet"])
    assert rc == 0
    meta = json.loads((tmp_path / "pack" / "meta.json").read_text())
    assert meta["quality"] == 90 and meta["splits"]["val"]["videos"] == 2
    assert (tmp_path / "pack" / "val" / "DONE").exists()
    for s in (1, 2):
        name = f"video_{s:07d}.npz"
        a, b = load_video(tmp_path / "data" / "val" / name, None), load_video(tmp_path / "pack" / "val" / name, None)
        assert np.array_equal(a.mask, b.mask) and np.array_equal(a.robot_mask, b.robot_mask)
        assert np.abs(a.rgb.astype(int) - b.rgb).mean() < 8
    assert len(VideoFolder(tmp_path / "pack" / "val", 16)) == 2
    # too large for the device tool -> a clear failure, nothing half-claimed
    assert pack_main([str(tmp_path / "data"), "--out", str(tmp_path / "pack2"), "--splits", "val", "--quiet",
                      "--max-mib", "0.0001"]) == 1
    # a second split packed into the same pack keeps the first one's record; another quality is refused
    _write_split(tmp_path / "data" / "test", [5])
    assert pack_main([str(tmp_path / "data"), "--out", str(tmp_path / "pack"), "--splits", "test", "--quiet"]) == 0
    assert set(json.loads((tmp_path / "pack" / "meta.json").read_text())["splits"]) == {"val", "test"}
    with pytest.raises(SystemExit, match="quality 90"):
        pack_main([str(tmp_path / "data"), "--out", str(tmp_path / "pack"), "--splits", "test", "--quiet", "--quality", "80"])
    with pytest.raises(DatasetError, match="no video"):
        pack_main([str(tmp_path / "data"), "--out", str(tmp_path / "pack3"), "--splits", "train", "--quiet"])


def test_train_module_entry_point_trains_on_a_pack(tmp_path, capsys):
    _write_split(tmp_path / "data" / "train", [1, 2, 3])
    _write_split(tmp_path / "data" / "val", [10])
    assert pack_main([str(tmp_path / "data"), "--out", str(tmp_path / "pack"), "--quiet"]) == 0
    out = tmp_path / "run"
    rc = train_main(["--config", "test", "--data", str(tmp_path / "pack"), "--out", str(out), "--iterations", "3",
                     "--train-videos", "2", "--device", "auto", "--quiet", "--set", "val_every=3", "--set", "val_videos=1"])
    assert rc == 0 and (out / "best.pt").exists()
    ck = torch.load(out / "best.pt", weights_only=True)
    assert all(v.device.type == "cpu" for v in ck["state_dict"].values())
    last = torch.load(out / "last.pt", weights_only=True)
    assert last["iteration"] == 3 and all(v.device.type == "cpu" for v in last["state_dict"].values())
    assert any('"val"' in line for line in (out / "log.jsonl").read_text().splitlines())
    r = subprocess.run([sys.executable, "-m", "apex_tracker.train", "--help"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "--device" in r.stdout and "--train-videos" in r.stdout
