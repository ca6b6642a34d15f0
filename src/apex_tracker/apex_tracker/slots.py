"""Slot statistics of a checkpoint on a few videos (diagnostics for docs/apex.md):

  python -m apex_tracker.slots --checkpoint models/apex_cpu/model.pt --data data/pushing --split val --videos 2

Per frame: the background's mask mass, the fraction of object pixels given to a foreground component,
and for every present candidate (p = propagated, d = discovered): q(z_pres), box side, mask mass
(sum of m_k), pixels it holds the majority in (m_k > 1/2), mask maximum and track id.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from apex_tracker.checkpoint import load_model
from apex_tracker.data import VideoFolder
from apex_tracker.readout import labels_from_output


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m apex_tracker.slots", description=__doc__)
    p.add_argument("--checkpoint", type=Path, required=True)
    p.add_argument("--data", type=Path, default=Path("data/pushing"))
    p.add_argument("--split", default="val")
    p.add_argument("--videos", type=int, default=2)
    p.add_argument("--frames", default="0,1,2,5,10,19", help="frame indices to print")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    model = load_model(args.checkpoint)
    P = model.cfg.max_objects
    frames = [int(f) for f in args.frames.split(",")]
    for v in VideoFolder(args.data / args.split, model.cfg.image_size, limit=args.videos).videos:
        x = torch.from_numpy(v.rgb).permute(0, 3, 1, 2).float()[None] / 255.0
        outs = model.infer(x, need_loss=True)
        print(f"== {v.name}: {len(np.unique(v.mask)) - 1} objects, {(v.mask > 0).sum((1, 2)).mean():.0f} object px/frame, "
              f"{v.robot_mask.sum((1, 2)).mean():.0f} robot px/frame")
        for t in frames:
            if t >= len(outs):
                continue
            o = outs[t]
            m = o.masks[0]
            comp, _ = labels_from_output(o)
            om = torch.from_numpy(v.mask[t] > 0)
            fg_obj = (comp[0][om] > 0).float().mean().item() if om.any() else float("nan")
            cells = []
            for k in range(m.shape[0] - 1):
                if o.pres[0, k] > 0.5:
                    b = o.box[0, k]
                    cells.append(f"{'p' if k < P else 'd'}{k} q{o.pres_prob[0, k]:.2f} side{max(b[2], b[3]):.2f} "
                                 f"mass{m[k + 1].sum():.0f} own{(m[k + 1] > 0.5).sum()} max{m[k + 1].max():.2f} id{int(o.ids[0, k])}")
            print(f" t{t:2d} bg mass {m[0].sum():.0f}, fg on objects {fg_obj:.2f} | " + "; ".join(cells))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
