"""PNG figures of the simulator for docs/sim_bridge.md (`workcell bench sim --figures`):
the catalogue and held-out objects, one pushing episode, and a noisy vs clean depth frame."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _grid(images: list[np.ndarray], labels: list[str], cols: int, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = int(np.ceil(len(images) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(2.0 * cols, 2.0 * rows + 0.4))
    for ax in np.atleast_1d(axes).ravel():
        ax.axis("off")
    for ax, img, lab in zip(np.atleast_1d(axes).ravel(), images, labels):
        ax.imshow(img)
        ax.set_title(lab, fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def catalogue_figure(out: Path) -> Path:
    from sim_bridge.core import CATALOGUE, HELDOUT, CameraConfig, SimConfig, Workcell

    cam = CameraConfig.d435(160, 160).look_at((0.28, 0.0, 0.22), (0.0, 0.0, 0.05))
    images, labels = [], []
    with Workcell(SimConfig(camera=cam, workspace=(0.0, 0.0, 0.0, 0.0))) as wc:
        for name in list(CATALOGUE) + list(HELDOUT):
            wc.reset(seed=0, names=[name])
            images.append(wc.render(noise=False).frame.rgb)
            labels.append(name + (" (held out)" if name in HELDOUT else ""))
    path = out / "sim_catalogue.png"
    _grid(images, labels, 7, path, "sim_bridge catalogue (18 YCB-like) and held-out set (9 pybullet_data meshes)")
    return path


def push_figure(out: Path) -> Path:
    from sim_bridge.core import CameraConfig, SimConfig, Workcell
    from sim_bridge.core.motions import push_episode

    cam = CameraConfig.d435(128, 128).look_at((0.55, 0.0, 0.55), (-0.05, 0.0, 0.0))
    with Workcell(SimConfig(camera=cam)) as wc:
        frames = list(push_episode(wc, seed=3, n_objects=3))
    sel = frames[::4]
    images = [f.frame.rgb for f in sel] + [f.instance_mask * 60 for f in sel]
    labels = [f"t={4 * i}" for i in range(len(sel))] + ["mask" for _ in sel]
    path = out / "sim_push.png"
    _grid(images, labels, len(sel), path, "push_episode(seed=3): 128x128, 24 physics steps between frames; mask ids stable")
    return path


def depth_figure(out: Path) -> Path:
    from sim_bridge.core import SimConfig, Workcell

    with Workcell(SimConfig()) as wc:
        wc.reset(seed=2_000_003, n_objects=4)
        shot = wc.render(noise=True)
    path = out / "sim_depth_noise.png"
    _grid([shot.frame.rgb, shot.depth_clean, shot.frame.depth, (shot.frame.depth == 0) & (shot.depth_clean > 0)],
          ["colour (noisy)", "depth, no noise", "depth after noise model", "dropped returns"], 4, path,
          "640x480 D435 frame: axial noise, grazing-angle and edge dropouts, 1 mm quantisation")
    return path
