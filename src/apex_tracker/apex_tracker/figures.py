"""PNG figures of APEX output: input frames, reconstruction, track-id segmentation, ground truth."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from apex_tracker.data import Video
from apex_tracker.model import Apex, labels_from_output


def _palette(n: int = 4096) -> np.ndarray:
    rng = np.random.default_rng(3)
    pal = rng.integers(40, 255, (n, 3)).astype(np.uint8)
    pal[0] = 0
    return pal


@torch.no_grad()
def video_figure(model: Apex, video: Video, path: Path | str, frames: int = 10, scale: int = 3) -> Path:
    """Rows: input, reconstruction, predicted tracks (colour = track id), ground truth (objects + robot)."""
    from PIL import Image

    model.eval()
    x = torch.from_numpy(video.rgb).permute(0, 3, 1, 2).float()[None] / 255.0
    outs = model.infer(x, need_loss=True)
    pal = _palette()
    T = min(frames, len(outs))
    rows: list[list[np.ndarray]] = [[], [], [], []]
    for t in range(T):
        o = outs[t]
        _, track = labels_from_output(o)
        rows[0].append(video.rgb[t])
        rows[1].append((o.recon[0].float().clamp(0, 1).permute(1, 2, 0).numpy() * 255).astype(np.uint8))
        rows[2].append(pal[track[0].numpy() % len(pal)])
        gt = video.mask[t].astype(np.int64) * 7
        gt = np.where(video.robot_mask[t] & (video.mask[t] == 0), 4095, gt)
        rows[3].append(pal[gt % len(pal)])
    img = np.concatenate([np.concatenate(r, 1) for r in rows], 0)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(img).resize((img.shape[1] * scale, img.shape[0] * scale), Image.NEAREST).save(path)
    return path
