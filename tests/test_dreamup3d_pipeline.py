"""DreamUp3D pipeline through the registry: RGBDFrame -> SceneEstimate (mask at the input size, boxes in
world, latents), stable ids over frames of a static scene, reset, clear errors on bad input; the shipped
checkpoint loads with its config check; the render command writes PNGs."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from dreamup3d_perception.checkpoint import DEFAULT_MODEL_DIR, load_model, save_checkpoint
from dreamup3d_perception.config import get_preset
from dreamup3d_perception.data import view_frame
from dreamup3d_perception.model import DreamUp3D
from dreamup3d_perception.synthetic import make_scene, write_split
from workcell.errors import CameraInfoError, InputError
from workcell.pipelines import make_pipeline


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory) -> Path:
    torch.manual_seed(0)
    d = tmp_path_factory.mktemp("ckpt")
    save_checkpoint(d / "model.pt", DreamUp3D(get_preset("test")))
    return d


@pytest.mark.parametrize("name", ["dreamup3d", "obpose"])
def test_pipeline_outputs_and_stable_ids(ckpt, name):
    pipe = make_pipeline(name, checkpoint=str(ckpt), reconstruct=True)
    scene = make_scene(3, n_objects=3, width=96, height=72)
    frame = replace(view_frame(scene, 0), stamp_ns=123)
    est = pipe.process(frame)
    assert est.stamp_ns == 123 and est.instance_mask.shape == (72, 96) and est.instance_mask.dtype == np.uint16
    labels = set(np.unique(est.instance_mask).tolist()) - {0}
    assert labels == {o.mask_id for o in est.objects} and len(est.objects) >= 1
    gt = scene["mask"][0]
    assert ((est.instance_mask > 0) & (gt > 0)).sum() >= 0.8 * (est.instance_mask > 0).sum()  # masks on the objects
    for o in est.objects:
        assert o.pose is not None and o.size.shape == (3,) and np.all(o.size > 0)
        assert np.isclose(np.linalg.norm(o.pose.quaternion), 1.0)
        assert o.latent.shape == (get_preset("test").object.z_dim,) and np.isfinite(o.latent).all()
        assert o.points is not None and o.points.shape[1] == 3
        assert abs(o.pose.position[0]) < 0.5 and abs(o.pose.position[1]) < 0.5 and -0.01 < o.pose.position[2] < 0.3
    again = pipe.process(replace(frame, stamp_ns=124))
    assert {o.id for o in again.objects} & {o.id for o in est.objects}  # ids carried over in a static scene
    pipe.reset()
    fresh = pipe.process(frame)
    assert sorted(int(o.id) for o in fresh.objects) == list(range(1, len(fresh.objects) + 1))


def test_pipeline_bad_input_and_empty_scene(ckpt):
    pipe = make_pipeline("dreamup3d", checkpoint=str(ckpt))
    frame = view_frame(make_scene(4, width=64, height=48), 0)
    with pytest.raises(InputError):
        pipe.process(replace(frame, depth=np.full_like(frame.depth, np.nan)))
    with pytest.raises(CameraInfoError):
        pipe.process(replace(frame, camera=replace(frame.camera, K=np.zeros((3, 3)))))
    # an empty table: no objects, an all-background mask
    empty = make_scene(5, n_objects=0, width=64, height=48)
    est = pipe.process(view_frame(empty, 0))
    assert est.objects == [] and not est.instance_mask.any()


def test_shipped_checkpoint_loads_with_config_check():
    if not (DEFAULT_MODEL_DIR / "model.pt").exists():
        pytest.skip("models/dreamup3d_cpu/model.pt is not shipped yet")
    model = load_model()
    assert model.cfg.preset == "cpu"
    pipe = make_pipeline("dreamup3d")
    est = pipe.process(view_frame(make_scene(6, width=128, height=128), 0))
    assert est.instance_mask.shape == (128, 128)


def test_render_command_writes_pngs(ckpt, tmp_path):
    import argparse

    from dreamup3d_perception import render_cli

    write_split(str(tmp_path / "ds"), "test", range(2), width=64, height=64)
    p = argparse.ArgumentParser()
    render_cli.add_arguments(p)
    out = tmp_path / "r.png"
    args = p.parse_args(["--data", str(tmp_path / "ds"), "--index", "0", "--checkpoint", str(ckpt), "--size", "24",
                         "--samples", "12", "--out", str(out)])
    assert render_cli.run(args) == 0
    assert out.stat().st_size > 1000 and (tmp_path / "r_objects.png").stat().st_size > 500


def test_reconstruction_has_its_own_occupancy_threshold(ckpt):
    """The reconstruction thresholds the object-GRAF at recon_occupancy_threshold, not at the completion's
    occupancy_threshold: changing the completion's threshold leaves the reconstructed voxels of the same box alone."""
    frame = view_frame(make_scene(3, n_objects=2, width=96, height=72), 0)

    def recon_points(**opts) -> int:
        est = make_pipeline("obpose", checkpoint=str(ckpt), reconstruct=True, **opts).process(frame)
        return sum(len(o.points) for o in est.objects)

    base = recon_points()
    assert recon_points(occupancy_threshold=0.99) == base  # obpose: the completion's threshold does not enter at all
    assert recon_points(recon_occupancy_threshold=0.001) > recon_points(recon_occupancy_threshold=0.999)
    shipped = load_model() if (DEFAULT_MODEL_DIR / "model.pt").exists() else None
    if shipped is not None:
        assert shipped.cfg.object.recon_occupancy_threshold == 0.5
