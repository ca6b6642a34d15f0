"""Pack `pushing` splits small enough to travel with the working tree to an accelerator machine.

  python -m apex_tracker.pack data/pushing --out devpack --splits train,val [--quality 90] [--max-mib 48]

The device tool copies at most 64 MiB (the repository included) to the machine it lends, and that machine
reaches no package index and no dataset: the 800 training videos (841 MB as npz) must travel compressed. Each
video keeps its file name and its arrays except ``rgb``, which becomes lossy WebP frames (``rgb_webp``: the
frames' bytes one after the other, ``rgb_webp_ends``: where each frame's bytes end, ``rgb_shape``); the labels
(``mask``, ``robot_mask``) stay lossless. WebP at quality 90 is about 55 kB per 20-frame 128x128 video and
changes a pixel by 2.4 / 255 on average (measured on video 0 of the train split; the likelihood's
sigma_bg is 0.04 = 10 / 255), so a model trained on a pack sees slightly noisier frames than the npz split it
is evaluated on. ``apex_tracker.data.load_video`` reads both formats. The pack's meta.json records the
quality and the mean absolute error of every split.
"""

from __future__ import annotations

import argparse
import io
import json
import shutil
from pathlib import Path

import numpy as np
from tqdm import tqdm

from workcell.errors import DatasetError

KEEP = ("mask", "robot_mask", "names", "class_ids", "mask_ids", "seed")  # arrays a pack keeps (APEX reads the first two)


def encode_frames(rgb: np.ndarray, quality: int) -> tuple[np.ndarray, np.ndarray]:
    """(T, H, W, 3) uint8 -> (bytes as uint8 (N,), end offsets (T,) int64), one lossy WebP image per frame."""
    from PIL import Image

    chunks = []
    for frame in rgb:
        buf = io.BytesIO()
        Image.fromarray(np.ascontiguousarray(frame)).save(buf, "WEBP", quality=quality, method=6)
        chunks.append(np.frombuffer(buf.getvalue(), np.uint8))
    return np.concatenate(chunks), np.cumsum([len(c) for c in chunks]).astype(np.int64)


def decode_frames(data: np.ndarray, ends: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """The inverse of ``encode_frames``: -> (T, H, W, 3) uint8 of ``shape``."""
    from PIL import Image

    out = np.empty(shape, np.uint8)
    start = 0
    for t, end in enumerate(ends):
        img = Image.open(io.BytesIO(data[start:int(end)].tobytes())).convert("RGB")
        out[t] = np.asarray(img)
        start = int(end)
    return out


def pack_split(src: Path, dst: Path, quality: int, limit: int | None = None, quiet: bool = False) -> dict:
    """Pack the videos of one split directory; returns its figures (videos, bytes, mean absolute error)."""
    files = sorted(src.glob("video_*.npz"))[:limit]
    if not files:
        raise DatasetError(f"{src}: no video_*.npz files to pack")
    dst.mkdir(parents=True, exist_ok=True)
    err, n_bytes = 0.0, 0
    for p in tqdm(files, desc=f"pack {src.name}", disable=quiet):
        with np.load(p, allow_pickle=False) as z:
            rgb = z["rgb"]
            keep = {k: z[k] for k in KEEP if k in z.files}
        data, ends = encode_frames(rgb, quality)
        err += float(np.abs(decode_frames(data, ends, rgb.shape).astype(np.int16) - rgb).mean())
        out = dst / p.name
        np.savez_compressed(out, rgb_webp=data, rgb_webp_ends=ends, rgb_shape=np.array(rgb.shape), **keep)
        n_bytes += out.stat().st_size
    if (src / "DONE").exists():
        shutil.copy(src / "DONE", dst / "DONE")
    return {"videos": len(files), "bytes": n_bytes, "mean_abs_error_255": err / len(files)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m apex_tracker.pack", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    p.add_argument("data", type=Path, help="pushing dataset directory (with train/, val/, ...)")
    p.add_argument("--out", type=Path, required=True, help="pack directory (one sub-directory per split)")
    p.add_argument("--splits", default="train,val", help="comma-separated splits to pack (default: train,val)")
    p.add_argument("--quality", type=int, default=90, help="WebP quality, 1-100 (default: 90)")
    p.add_argument("--limit", type=int, default=None, help="at most this many videos per split")
    p.add_argument("--max-mib", type=float, default=48.0,
                   help="fail if the pack is larger than this (default 48: the device tool's 64 MiB minus the repository)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    if not 1 <= args.quality <= 100:
        raise SystemExit("--quality must be in 1..100")
    meta_path = args.out / "meta.json"
    meta: dict = {"format": "rgb as lossy WebP frames (apex_tracker.pack)", "quality": args.quality,
                  "source": str(args.data), "splits": {}}
    if meta_path.exists():  # another split packed before into the same pack: keep its record
        old = json.loads(meta_path.read_text())
        if old.get("quality") != args.quality:
            raise SystemExit(f"{args.out} holds a pack of quality {old.get('quality')}, not {args.quality}: use another --out")
        meta["splits"] = old.get("splits", {})
    for split in [s for s in args.splits.split(",") if s]:
        meta["splits"][split] = pack_split(args.data / split, args.out / split, args.quality, args.limit, args.quiet)
        print(f"{split}: {json.dumps(meta['splits'][split])}")
    total = sum(s["bytes"] for s in meta["splits"].values())
    meta["total_mib"] = total / 2**20
    meta_path.write_text(json.dumps(meta, indent=2) + "\n")
    print(f"pack: {total / 2**20:.1f} MiB in {args.out}")
    if total / 2**20 > args.max_mib:
        print(f"error: the pack is larger than --max-mib {args.max_mib}")
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
