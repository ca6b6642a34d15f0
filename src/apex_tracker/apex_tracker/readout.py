"""The APEX label readout: one frame's model output -> the published label image.

``ApexConfig.readout`` names the per-pixel weights the labels are the argmax of: "masks", the SGMM mixing weights
m_k (the thesis's segmentation masks), or "posterior", the SGMM's responsibilities given the frame.
``readout_size`` reads the posterior at a higher resolution than the model's (``labels_at``), and the merge
options relabel the segments (apex_tracker.ids). ``read_labels_published`` does all of it for one frame, in the
order the pipeline, the evaluation and the figures share.
"""

from __future__ import annotations

import torch
import torch.nn.functional as Fn
from torch import Tensor

from apex_tracker.config import ApexConfig
from apex_tracker.ids import carry_ids, merge_segments, published_ids
from apex_tracker.model import FrameOutput, sgmm_joint


def argmax_channels(x: Tensor) -> Tensor:
    """``x.argmax(1)`` for (B, K, H, W) with few channels K, the first maximum on ties (as torch's): one pass over the
    channels, which on a CPU is faster than torch's strided reduction over dim 1 when K is small. NaN never wins here (torch's argmax would return it). Returns (B, H, W) long."""
    best, idx = x[:, 0], torch.zeros(x.shape[0], *x.shape[2:], dtype=torch.long, device=x.device)
    for k in range(1, x.shape[1]):
        better = x[:, k] > best
        best = torch.where(better, x[:, k], best)
        idx.masked_fill_(better, k)
    return idx


def track_image(out: FrameOutput, comp: Tensor) -> Tensor:
    """(B, H, W) component indices (0 = background) -> (B, H, W) track ids (0 = background)."""
    ids = torch.cat([torch.zeros_like(out.ids[:, :1]), out.ids.clamp_min(0)], 1)  # (B, 1+K1)
    return torch.gather(ids, 1, comp.flatten(1)).view_as(comp)


def labels_from_output(out: FrameOutput) -> tuple[Tensor, Tensor]:
    """Argmax labels at the model's resolution: of the posterior responsibilities when the frame has them
    (``ApexConfig.readout`` "posterior"), else of the mixing weights m_k. Returns (B, H, W) long component index
    (0 = background, k = candidate k-1) and (B, H, W) long track-id image (0 = background). Absent candidates get no
    pixel."""
    m = (out.resp if out.resp is not None else out.masks).clone()
    absent = out.pres < 0.5  # (B, K1)
    m[:, 1:][absent] = -1.0
    comp = argmax_channels(m)
    return comp, track_image(out, comp)


def labels_at(out: FrameOutput, x_hi: Tensor, cfg: ApexConfig) -> tuple[Tensor, Tensor]:
    """Labels read from the SGMM posterior at the resolution of ``x_hi`` (B, 3, H', W') in [0, 1], the frame at
    a higher resolution than the model's (``ApexConfig.readout_size``): the mixing weights m_k and the colour means
    mu_k are upsampled bilinearly (the weights still sum to one), and r_k = m_k N(x'; mu_k, sigma_k) / sum_j ... is
    evaluated on the sharper frame x', so label borders follow the frame's colour edges instead of the model's
    pixel grid; with ``readout_local`` only among the labels the model-resolution readout gives within one model
    pixel. Needs a frame from a posterior readout (``out.means``). Returns (B, H', W') component indices and track
    ids as ``labels_from_output``."""
    if out.means is None:
        raise ValueError("labels_at needs a frame output with the component means (a posterior readout at inference)")
    B, _, _, h, w = out.means.shape
    size = tuple(x_hi.shape[-2:])
    # only the background and the candidates present in some batch element (the argmax of the posterior is the
    # argmax of log m_k N(x; mu_k, sigma_k) over them): a few of the 1 + K1 components, so less work at H' x W'
    keep = torch.cat([torch.ones_like(out.pres[:, :1]), (out.pres > 0.5).to(out.pres.dtype)], 1) > 0.5  # (B, 1+K1)
    idx = keep.any(0).nonzero().flatten()  # (K',), 0 first
    K = len(idx)
    m = Fn.interpolate(out.masks[:, idx].float(), size=size, mode="bilinear", align_corners=False)
    mu = Fn.interpolate(
        out.means[:, idx].float().reshape(B, K * 3, h, w), size=size, mode="bilinear", align_corners=False
    )
    allowed = keep[:, idx, None, None]  # (B, K', 1, 1)
    if cfg.readout_local:  # only the labels of the model-resolution readout within one model pixel
        low = torch.searchsorted(idx, labels_from_output(out)[0])  # (B, h, w) positions in idx
        near = Fn.max_pool2d(Fn.one_hot(low, K).permute(0, 3, 1, 2).float(), 3, stride=1, padding=1)
        allowed = allowed & (Fn.interpolate(near, size=size, mode="nearest") > 0.5)
    joint = sgmm_joint(x_hi, m, mu.view(B, K, 3, *size), cfg).masked_fill(~allowed, float("-inf"))
    comp = idx[argmax_channels(joint)]  # (B, H', W') component index, 0 = background
    return comp, track_image(out, comp)


def read_labels(
    out: FrameOutput, cfg: ApexConfig, frame: Tensor | None = None, published: list[dict[int, int]] | None = None
) -> tuple[Tensor, Tensor]:
    """The published labels of one frame: at ``cfg.readout_size`` (``labels_at`` on ``frame``, the colour frame
    (B, 3, H', W') in [0, 1] at any resolution, area-resized to readout_size) when that is set and the frame is
    given, else at the model's resolution (``labels_from_output``); with ``cfg.merge_colour`` and a frame, touching
    segments of one colour merged (``ids.merge_segments``; ``published``: the previous frame's ``published_ids``,
    for ``merge_keep_id`` and ``merge_carry_id``). Returns (component indices, published ids), each (B, H, W)."""
    comp, track, _ = read_labels_published(out, cfg, frame, published)
    return comp, track


def read_labels_published(
    out: FrameOutput, cfg: ApexConfig, frame: Tensor | None = None, published: list[dict[int, int]] | None = None
) -> tuple[Tensor, Tensor, list[dict[int, int]] | None]:
    """``read_labels`` and, with ``merge_keep_id`` or ``merge_carry_id``, per batch element {track id of each present
    track: the id it is published under} (``ids.published_ids``), what the next frame's call takes as ``published``
    (else None)."""
    keep = cfg.merge_keep_id or cfg.merge_carry_id
    if frame is None or not (cfg.readout_size or cfg.merge_colour > 0):
        comp, track = labels_from_output(out)
        return comp, track, published_ids(comp, track, out.ids) if keep else None
    S = cfg.readout_size or cfg.image_size
    if tuple(frame.shape[-2:]) != (S, S):
        frame = Fn.interpolate(frame.float(), size=(S, S), mode="area")
    members = labels_at(out, frame, cfg)[0] if cfg.readout_size else labels_from_output(out)[0]
    comp = merge_segments(members, frame, out.ids, cfg, published) if cfg.merge_colour > 0 else members
    if cfg.merge_colour > 0 and cfg.merge_carry_id and published is not None:
        track = carry_ids(members, comp, out.ids, published)
    else:
        track = track_image(out, comp)
    return comp, track, published_ids(members, track, out.ids) if keep else None


def read_video_labels(
    outs: list[FrameOutput], cfg: ApexConfig, frames: Tensor | None = None
) -> list[tuple[Tensor, Tensor]]:
    """``read_labels`` over the frames of one video in order, each told the previous frame's published ids;
    frames (T, 3, H', W') in [0, 1] or None. Returns per frame (component indices, track ids), each (1, ., .)."""
    res, published = [], None
    for t, o in enumerate(outs):
        comp, track, published = read_labels_published(o, cfg, None if frames is None else frames[t : t + 1], published)
        res.append((comp, track))
    return res
