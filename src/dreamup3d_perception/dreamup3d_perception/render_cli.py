"""Render the scene DreamUp3D infers from ONE RGB-D view from other viewpoints (thesis Fig. 6.4).

    workcell render --data data/tabletop --split test --index 0 --view 0 --out reports/render_0.png

The model sees view --view of the scene; the composed object- and background-GRAFs are ray-marched
from the scene's other cameras (so the prediction sits next to the real image of that camera) and
from a top-down camera. Rows: RGB, depth; then each object alone (RGB) from the first novel view.
Occupancy is used as the per-sample opacity (alpha_i = phi_scene(p_i); weights alpha_i prod_j<i (1 - alpha_j)).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from dreamup3d_perception.checkpoint import load_model
from dreamup3d_perception.data import scene_files, view_frame
from dreamup3d_perception.pipeline import DreamUp3DPipeline, frame_batch
from dreamup3d_perception.preprocess import prepare_input
from dreamup3d_perception.synthetic import intrinsics, look_at


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", required=True, help="tabletop dataset directory")
    p.add_argument("--split", default="test", help="split (default test)")
    p.add_argument("--index", type=int, default=0, help="scene index in the split")
    p.add_argument("--view", type=int, default=0, help="the single view the model sees")
    p.add_argument("--checkpoint", default=None, help="model.pt (default: models/dreamup3d_cpu)")
    p.add_argument("--size", type=int, default=96, help="rendered image size (pixels)")
    p.add_argument("--samples", type=int, default=64, help="samples per ray")
    p.add_argument("--out", required=True, help="PNG path")


@torch.no_grad()
def march(model, res: dict, T_world_table: np.ndarray, T_wc: np.ndarray, K: np.ndarray, H: int, W: int,
          n_samples: int, only: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Ray-march the composed scene (or one object slot) -> rgb (H, W, 3) in [0, 1], depth (H, W) m (0 = none)."""
    us, vs = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    d_cam = np.stack([(us - K[0, 2]) / K[0, 0], (vs - K[1, 2]) / K[1, 1], np.ones_like(us)], -1).reshape(-1, 3)
    T_tc = np.linalg.inv(T_world_table) @ T_wc  # camera -> table frame
    o = T_tc[:3, 3]
    d = d_cam @ T_tc[:3, :3].T  # (R, 3), z-depth parameterisation: p = o + t d, t = depth along the optical axis
    t = np.linspace(0.15, 1.3, n_samples)
    pts = o + t[None, :, None] * d[:, None, :]  # (R, S, 3)
    R_ = pts.shape[0]
    q = torch.as_tensor(pts.reshape(1, -1, 3), dtype=torch.float32)
    valid = torch.as_tensor(res["poses"].valid)
    if only is not None:
        mask = torch.zeros_like(valid)
        mask[:, only] = valid[:, only]
        valid = mask
    phi, rgb, _ = model.query_scene(res["z_t"], res["R_t"], res["T_t"], valid, res["z_bg"], q)
    if only is not None:  # drop the background component
        obj_logit, obj_rgb = model.graf(model.obj_graf, res["z_t"][:, only:only + 1],
                                        model._canon(q, res["T_t"][:, only:only + 1], res["R_t"][:, only:only + 1]))
        phi = torch.tanh(torch.nn.functional.softplus(obj_logit[:, 0]))
        rgb = obj_rgb[:, 0]
    alpha = phi.view(R_, -1).numpy()
    col = rgb.view(R_, -1, 3).numpy()
    trans = np.cumprod(np.concatenate([np.ones((R_, 1)), 1 - alpha[:, :-1]], 1), 1)
    w = alpha * trans  # (R, S)
    acc = w.sum(1)
    img = (w[..., None] * col).sum(1) + (1 - acc)[:, None] * 1.0
    depth = np.where(acc > 0.5, (w * t).sum(1) / np.maximum(acc, 1e-6), 0.0)
    return img.reshape(H, W, 3).clip(0, 1), depth.reshape(H, W)


def run(args: argparse.Namespace) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    torch.set_num_threads(1)
    model = load_model(args.checkpoint)
    f = scene_files(args.data, args.split)[args.index]
    with np.load(f, allow_pickle=False) as z:
        scene = {k: z[k] for k in ("rgb", "depth", "K", "T_world_camera")}
    frame = view_frame(scene, args.view)
    mi = prepare_input(frame, model.cfg.preprocess, np.random.default_rng(0))
    res = model.infer(frame_batch(mi, frame), torch.Generator().manual_seed(0))
    est = DreamUp3DPipeline(model).process(frame)
    V = scene["rgb"].shape[0]
    others = [v for v in range(V) if v != args.view]
    S = args.size
    cams = []
    for v in others:
        K = scene["K"][v].copy()
        K[:2] *= S / scene["rgb"].shape[1]
        cams.append((f"view {v} (novel)", scene["T_world_camera"][v], K, scene["rgb"][v]))
    cams.append(("top-down (novel)", look_at(np.array([0.0, -0.05, 0.75]), np.zeros(3), up=np.array([0.0, 1.0, 0.0])),
                 intrinsics(S, S, 55.0), None))
    n_obj = int(res["poses"].valid[0].sum())
    cols = len(cams) + 1
    fig, ax = plt.subplots(3, cols, figsize=(2.4 * cols, 7.5))
    ax[0, 0].imshow(frame.rgb)
    ax[0, 0].set_title(f"input (view {args.view})")
    ax[1, 0].imshow(frame.depth, cmap="viridis")
    ax[1, 0].set_title("input depth")
    ax[2, 0].imshow(est.instance_mask, cmap="tab10", interpolation="nearest")
    ax[2, 0].set_title(f"segmentation ({len(est.objects)} obj.)")
    for j, (name, T, K, real) in enumerate(cams, start=1):
        img, dep = march(model, res, mi.T_world_table, T, K, S, S, args.samples)
        ax[0, j].imshow(img)
        ax[0, j].set_title(name)
        ax[1, j].imshow(dep, cmap="viridis")
        ax[1, j].set_title("rendered depth")
        if real is not None:
            ax[2, j].imshow(real)
            ax[2, j].set_title("real image, same camera")
    valid = np.flatnonzero(res["poses"].valid[0])
    name, T, K, _ = cams[0]
    fig2, ax2 = plt.subplots(1, max(n_obj, 1), figsize=(2.4 * max(n_obj, 1), 2.6), squeeze=False)
    for j, s in enumerate(valid):
        img, _ = march(model, res, mi.T_world_table, T, K, S, S, args.samples, only=int(s))
        ax2[0, j].imshow(img)
        ax2[0, j].set_title(f"object slot {s + 1}, {name}")
    for a in list(ax.ravel()) + list(ax2.ravel()):
        a.axis("off")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    fig2.tight_layout()
    fig2.savefig(out.with_name(out.stem + "_objects.png"), dpi=110)
    print(f"wrote {out} and {out.with_name(out.stem + '_objects.png')}")
    return 0
