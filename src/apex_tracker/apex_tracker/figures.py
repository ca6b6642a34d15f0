"""PNG figures of APEX output: input frames, reconstruction, track-id segmentation, ground truth."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from apex_tracker.data import Video
from apex_tracker.model import Apex, model_device
from apex_tracker.readout import labels_from_output, read_video_labels


def _palette(n: int = 4096) -> np.ndarray:
    rng = np.random.default_rng(3)
    pal = rng.integers(40, 255, (n, 3)).astype(np.uint8)
    pal[0] = 0
    return pal


def _ground_truth(video: Video, t: int, pal: np.ndarray) -> np.ndarray:
    """Frame t's ground truth in colour: objects by label, the robot (where no object is) in one colour."""
    gt = video.mask[t].astype(np.int64) * 7
    return pal[np.where(video.robot_mask[t] & (video.mask[t] == 0), 4095, gt) % len(pal)]


def _at(img: np.ndarray, size: int) -> np.ndarray:
    """(s, s[, 3]) image -> (size, size[, 3]), nearest (size a multiple of s)."""
    k = size // img.shape[0]
    return img if k == 1 else np.repeat(np.repeat(img, k, 0), k, 1)


def _save(rows: list[list[np.ndarray]], path: Path | str, scale: int) -> Path:
    from PIL import Image

    img = np.concatenate([np.concatenate(r, 1) for r in rows], 0)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(img).resize((img.shape[1] * scale, img.shape[0] * scale), Image.NEAREST).save(path)
    return path


@torch.no_grad()
def video_figure(model: Apex, video: Video, path: Path | str, frames: int = 10, scale: int = 3, native: Video | None = None) -> Path:
    """Rows: input, reconstruction, predicted tracks (colour = track id), ground truth (objects + robot).
    ``native``: the same video at its own resolution; then the tracks are the published labels (``read_labels``,
    at the checkpoint's readout_size when it sets one) and every row is drawn at that size."""
    model.eval()
    dev = model_device(model)
    x = torch.from_numpy(video.rgb).permute(0, 3, 1, 2).float()[None].to(dev) / 255.0
    outs = [o.to("cpu") for o in model.infer(x, need_loss=True)]
    reads = outs if native is None else [o.to("cpu") for o in model.infer(x)]  # the loss path keeps no means for labels_at
    pal = _palette()
    T = min(frames, len(outs))
    show = video if native is None else native
    S = show.rgb.shape[1]
    rows: list[list[np.ndarray]] = [[], [], [], []]
    full = None if native is None else torch.from_numpy(np.ascontiguousarray(native.rgb[:T])).permute(0, 3, 1, 2).float() / 255.0
    labels = read_video_labels(reads[:T], model.cfg, full)
    for t in range(T):
        o = outs[t]
        track = labels[t][1]
        rows[0].append(show.rgb[t])
        rows[1].append(_at((o.recon[0].float().clamp(0, 1).permute(1, 2, 0).numpy() * 255).astype(np.uint8), S))
        rows[2].append(_at(pal[track[0].numpy() % len(pal)], S))
        rows[3].append(_ground_truth(show, t, pal))
    return _save(rows, path, scale)


@torch.no_grad()
def readout_figure(model: Apex, video: Video, path: Path | str, frames: int = 10, scale: int = 3) -> Path:
    """Rows: input, tracks labelled by the mixing weights m_k (readout "masks"), the same tracks labelled by the
    SGMM posterior (readout "posterior"), ground truth (objects + robot). The model's readout is restored."""
    import dataclasses

    model.eval()
    x = torch.from_numpy(video.rgb).permute(0, 3, 1, 2).float()[None] / 255.0
    keep = model.cfg
    try:
        labelled = []
        for readout in ("masks", "posterior"):
            model.cfg = dataclasses.replace(keep, readout=readout, readout_size=0).validate()
            labelled.append([labels_from_output(o)[1][0].numpy() for o in model.infer(x)])
    finally:
        model.cfg = keep
    pal = _palette()
    T = min(frames, len(labelled[0]))
    rows = [[video.rgb[t] for t in range(T)]] + [[pal[lab[t] % len(pal)] for t in range(T)] for lab in labelled]
    rows.append([_ground_truth(video, t, pal) for t in range(T)])
    return _save(rows, path, scale)


@torch.no_grad()
def resolution_figure(model: Apex, video: Video, native: Video, path: Path | str, frames: int = 10, scale: int = 3) -> Path:
    """Rows (all at the native size): input, the posterior labels read at the model's resolution (readout_size 0),
    the same read at the native resolution (readout_size = native size), ground truth. The tracks are the same;
    only where the label borders fall differs. Needs a posterior readout; the model's config is restored."""
    import dataclasses

    model.eval()
    x = torch.from_numpy(video.rgb).permute(0, 3, 1, 2).float()[None] / 255.0
    full = torch.from_numpy(np.ascontiguousarray(native.rgb)).permute(0, 3, 1, 2).float() / 255.0
    S = native.rgb.shape[1]
    keep = model.cfg
    try:
        model.cfg = dataclasses.replace(keep, readout_size=0).validate()
        outs = model.infer(x)
        low = [labels_from_output(o)[1][0].numpy() for o in outs]
        model.cfg = dataclasses.replace(keep, readout_size=S).validate()
        high = [track[0].numpy() for _, track in read_video_labels(outs, model.cfg, full)]
    finally:
        model.cfg = keep
    pal = _palette()
    T = min(frames, len(outs))
    rows = [[native.rgb[t] for t in range(T)], [_at(pal[low[t] % len(pal)], S) for t in range(T)],
            [pal[high[t] % len(pal)] for t in range(T)], [_ground_truth(native, t, pal) for t in range(T)]]
    return _save(rows, path, scale)


def main(argv: list[str] | None = None) -> int:
    """`python -m apex_tracker.figures`: the labels of the two readouts (mixing weights, posterior) side by side for
    some videos of a split; with --resolution, the posterior read at the model's and at the native resolution."""
    import argparse

    from apex_tracker.checkpoint import load_model
    from apex_tracker.data import VideoFolder, load_video

    p = argparse.ArgumentParser(prog="python -m apex_tracker.figures", description=main.__doc__)
    p.add_argument("--checkpoint", type=Path, default=Path("models/apex_cpu/model.pt"), help="model.pt")
    p.add_argument("--data", type=Path, default=Path("data/pushing"), help="pushing dataset directory")
    p.add_argument("--split", default="val", help="split (default: val)")
    p.add_argument("--videos", default="0", help="comma-separated indices of the split's videos (default: 0)")
    p.add_argument("--frames", type=int, default=10, help="frames per video")
    p.add_argument("--out", type=Path, required=True, help="PNG to write (one per video: _<index> before .png when several)")
    p.add_argument("--resolution", action="store_true", help="resolution_figure instead: labels read at 64x64 and at the native size")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    model = load_model(args.checkpoint)
    idx = [int(i) for i in args.videos.split(",") if i.strip()]
    folder = VideoFolder(args.data / args.split, model.cfg.image_size, limit=max(idx) + 1)
    for i in idx:
        out = args.out if len(idx) == 1 else args.out.with_name(f"{args.out.stem}_{i}{args.out.suffix}")
        if args.resolution:
            native = load_video(folder.dir / f"{folder.videos[i].name}.npz", None)
            print(resolution_figure(model, folder.videos[i], native, out, frames=args.frames))
        else:
            print(readout_figure(model, folder.videos[i], out, frames=args.frames))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
