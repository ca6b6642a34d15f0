"""Published ids of the APEX label image: merged segments and the id bookkeeping between frames.

APEX gives every present component a track id (``FrameOutput.ids``). The published labels are these ids, except
where the inference options of ``ApexConfig`` ask for more (a post-process of the labels, not part of the thesis):

- ``merge_colour``: touching segments of one colour are published as one (``merge_segments``);
- ``merge_keep_id``: a merged segment keeps the id it was published under in the previous frame;
- ``merge_carry_id``: a merged segment keeps publishing its id after the track that owned it has left
  (``carry_ids``).

The previous frame's ids come in as ``published``: per batch element {track id: the id it was published under}
(``published_ids``). No rclpy and no network here: tensors in, tensors out.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from torch import Tensor

from apex_tracker.config import ApexConfig


def component_values(comp: Tensor, values: Tensor, n: int) -> Tensor:
    """comp (H, W) component indices in [0, n), values (H, W) one value per component (every pixel of a component
    holds the same) -> (n,) that value per component (0 for components without pixels)."""
    return torch.zeros(n, dtype=values.dtype, device=values.device).scatter_(0, comp.flatten(), values.flatten())


def merge_segments(
    comp: Tensor, frame: Tensor, ids: Tensor, cfg: ApexConfig, published: list[dict[int, int]] | None = None
) -> Tensor:
    """Fragments of one thing published as one segment (``ApexConfig.merge_colour``): comp (B, H, W) component
    indices (0 = background), frame (B, 3, H, W) in [0, 1] at the same size, ids (B, K1) track ids. Two foreground
    segments touching along >= ``merge_min_border`` 4-neighbour pixel edges with mean frame colours within
    ``merge_colour`` (Euclidean, RGB) join one group (single linkage); each group is relabelled to its member with
    the smallest track id (the oldest track). With ``merge_keep_id`` and ``published`` (the previous frame's
    ``published_ids``), a group holding a track published under its own id is relabelled to that member instead
    (the oldest such). Returns (B, H, W) component indices."""
    K = ids.shape[1] + 1
    out = comp.clone()
    for b in range(comp.shape[0]):
        c = comp[b]
        flat = c.flatten()
        n = torch.bincount(flat, minlength=K).clamp_min(1)
        col = torch.zeros(K, 3, dtype=frame.dtype, device=frame.device).index_add_(0, flat, frame[b].reshape(3, -1).T)
        col = col / n[:, None]  # (K, 3) mean colour of each segment
        a = torch.cat([c[:, 1:].flatten(), c[1:].flatten()])
        o = torch.cat([c[:, :-1].flatten(), c[:-1].flatten()])
        edge = (a != o) & (a > 0) & (o > 0)
        lo, hi = torch.minimum(a[edge], o[edge]), torch.maximum(a[edge], o[edge])
        border = torch.bincount(lo * K + hi, minlength=K * K).view(K, K)  # (K, K) shared edges, upper triangle
        i, j = (border >= cfg.merge_min_border).nonzero().unbind(1)
        near = (col[i] - col[j]).norm(dim=1) <= cfg.merge_colour  # touching pairs of one colour
        if not bool(near.any()):
            continue  # nothing merged
        i, j = i[near].cpu().numpy(), j[near].cpu().numpy()
        _, group = connected_components(coo_matrix((np.ones(len(i)), (i, j)), shape=(K, K)), directed=False)
        tid = ids[b].cpu().numpy()
        tid = np.where(tid > 0, tid, np.iinfo(np.int64).max)  # (K1,) absent candidates never represent a group
        group = group[1:]
        was = np.zeros(K - 1, bool)  # members published under their own id in the previous frame come first
        if cfg.merge_keep_id and published is not None:
            was = np.isin(tid, list(published[b].values()))
        order = np.lexsort((tid, ~was, group))  # by group, then the published first, then the oldest track
        first = order[np.r_[True, group[order][1:] != group[order][:-1]]]
        rep = np.empty(K - 1, np.int64)
        rep[order] = first[np.searchsorted(group[first], group[order])]
        lut = torch.as_tensor(np.r_[0, rep + 1], dtype=comp.dtype, device=comp.device)
        out[b] = lut[c]
    return out


def published_ids(members: Tensor, track: Tensor, ids: Tensor) -> list[dict[int, int]]:
    """members (B, H, W) component indices before any merge (0 = background), track (B, H, W) the published ids,
    ids (B, K1) track ids -> per batch element {track id of each component with pixels: the id published on them}
    (one per component: a merge publishes a whole group under one id)."""
    res = []
    for b in range(members.shape[0]):
        lab = component_values(members[b], track[b], ids.shape[1] + 1)
        k = torch.unique(members[b])
        k = k[k > 0]
        k = k[ids[b, k - 1] > 0]  # a component without a track id (not present by mass) is published as background
        res.append(dict(zip(ids[b, k - 1].tolist(), lab[k].tolist())))
    return res


def carry_ids(members: Tensor, comp: Tensor, ids: Tensor, published: list[dict[int, int]]) -> Tensor:
    """``ApexConfig.merge_carry_id``: members (B, H, W) component indices before the merge, comp (B, H, W) after it
    (each group under its representative), ids (B, K1), published the previous frame's ``published_ids``. Each
    segment is published under its representative's track id, except that a segment whose representative was not
    published under its own id takes the oldest id that one of its members was published under, if no present track
    owns that id and no other segment took it first (segments in the order of their oldest member). Returns the
    (B, H, W) published ids."""
    lab = torch.cat([torch.zeros_like(ids[:, :1]), ids.clamp_min(0)], 1)  # (B, 1+K1) component -> published id
    for b in range(comp.shape[0]):
        prev = published[b]
        rep_of = component_values(members[b], comp[b], ids.shape[1] + 1)  # component -> its group's representative
        k = [c for c in torch.unique(members[b]).tolist() if c > 0 and int(ids[b, c - 1]) > 0]  # with a track id
        own = {int(ids[b, c - 1]) for c in k}  # the present tracks' own ids: never carried to another segment
        groups: dict[int, list[int]] = {}
        for c in k:
            groups.setdefault(int(rep_of[c]), []).append(int(ids[b, c - 1]))
        taken: set[int] = set()
        for r, m in sorted(groups.items(), key=lambda g: min(g[1])):
            rid = int(ids[b, r - 1])
            if prev.get(rid) == rid:
                continue  # published under its own id before: it keeps it
            cands = sorted({prev[t] for t in m if prev.get(t, 0) > 0} - own - taken)
            if cands:
                lab[b, r] = cands[0]
                taken.add(cands[0])
    return torch.gather(lab, 1, comp.flatten(1)).view_as(comp)
