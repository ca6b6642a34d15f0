"""A surface cue for the IC-SBP embedding: which neighbouring input points lie on one convex or smooth surface,
and which across a concave crease (where two touching objects meet).

Objects that touch on a table meet along a concave crease: a mug against a box, a banana in a bowl, a book on a
plate. A single object's surface is convex or smooth between close neighbours. This is the local-convexity
criterion of LCCP (Stein et al., CVPR 2014): for neighbours i, j with unit normals n_i, n_j (oriented towards the
camera) and d = (p_i - p_j) / |p_i - p_j|, the connection is concave when (n_i - n_j) . d < 0, and it is cut when
the normals also differ by more than ``CONCAVE_DEG``. No labels are read: the cue comes from the input points
alone, and the IC-SBP masks are trained to agree with it (``LossConfig.w_boundary``: neighbours joined by the cue
share a slot, neighbours cut by it do not) where the rest of the objective is indifferent (a slot that covers two
touching objects explains both of them equally well; docs/dreamup3d.md).
Pairs farther apart than ``radius_m`` carry no cue. The normals come from the PCA of the ``k_normal`` nearest
input points; benchmarks/dreamup3d_boundary_cue.py measures the cue against the val split's masks.
"""

from __future__ import annotations

import math

import torch

CONCAVE_DEG = 35.0


def point_normals(points: torch.Tensor, nbr: torch.Tensor, cam: torch.Tensor) -> torch.Tensor:
    """Unit normals (B, N, 3) of points (B, N, 3) from the PCA of their neighbours nbr (B, N, k) (indices,
    the point itself included), oriented towards the camera centre cam (B, 3)."""
    B, N, k = nbr.shape
    flat = nbr.reshape(B, N * k)
    q = torch.gather(points, 1, flat[..., None].expand(B, N * k, 3)).view(B, N, k, 3)
    q = q - q.mean(2, keepdim=True)
    cov = torch.einsum("bnki,bnkj->bnij", q, q) / k
    _, vec = torch.linalg.eigh(cov + 1e-9 * torch.eye(3, dtype=cov.dtype))
    n = vec[..., 0]  # the eigenvector of the smallest eigenvalue
    flip = ((cam[:, None] - points) * n).sum(-1) < 0
    return torch.where(flip[..., None], -n, n)


@torch.no_grad()
def surface_pairs(
    points: torch.Tensor, cam: torch.Tensor, k: int = 8, radius_m: float = 0.025, k_normal: int = 16
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Neighbour pairs of the input points and their cue.

    points (B, N, 3) table frame, cam (B, 3) the camera centre in the same frame. Returns nbr (B, N, k) the k
    nearest other points, join (B, N, k) bool (one smooth or convex surface) and cut (B, N, k) bool (a concave
    crease); pairs farther than radius_m are neither.
    """
    points = points.float()
    B, N, _ = points.shape
    kk = min(max(k, k_normal) + 1, N)
    d = torch.cdist(points, points)  # (B, N, N)
    dist, idx = d.topk(kk, dim=-1, largest=False)  # the point itself first
    normals = point_normals(points, idx[..., : min(k_normal + 1, N)], cam.float())
    nbr, dist = idx[..., 1 : k + 1], dist[..., 1 : k + 1]
    kq = nbr.shape[-1]
    pj = torch.gather(points, 1, nbr.reshape(B, -1)[..., None].expand(-1, -1, 3)).view(B, N, kq, 3)
    nj = torch.gather(normals, 1, nbr.reshape(B, -1)[..., None].expand(-1, -1, 3)).view(B, N, kq, 3)
    ni = normals[:, :, None].expand_as(nj)
    dvec = (points[:, :, None] - pj) / dist[..., None].clamp_min(1e-6)
    convexity = ((ni - nj) * dvec).sum(-1)
    agree = (ni * nj).sum(-1)
    near = dist <= radius_m
    cut = near & (convexity < 0) & (agree < math.cos(math.radians(CONCAVE_DEG)))
    join = near & ~cut
    return nbr, join, cut


def slot_sharing_loss(
    masks: torch.Tensor, nbr: torch.Tensor, join: torch.Tensor, cut: torch.Tensor, eps: float = 1e-4
) -> torch.Tensor:
    """Class-balanced binary cross-entropy between the probability that two neighbouring points fall in the same
    object slot and the surface cue: joined pairs towards 1, cut pairs towards 0.

    masks (B, N, S + 2) the IC-SBP masks [m_0 background, m_1..m_S, m_K scope]. Given that a point is an object
    point, its slot distribution is q_k = m_k / (1 - m_0) (the background probability cancels, so the term does not
    move points into the background), and a pair shares a slot with P = sum_k q_ik q_jk over the object slots (a
    point left in the scope shares none). nbr/join/cut from surface_pairs. Each pair is weighted by both points'
    object probability (detached).
    """
    B, N, k = nbr.shape
    fg = (1.0 - masks[..., 0]).clamp_min(eps)
    q = masks[..., 1:-1] / fg[..., None]  # (B, N, S)
    S = q.shape[-1]
    qj = torch.gather(q, 1, nbr.reshape(B, -1)[..., None].expand(-1, -1, S)).view(B, N, k, S)
    p_same = (q[:, :, None] * qj).sum(-1).clamp(eps, 1.0 - eps)
    w_pt = fg.detach()
    w = w_pt[:, :, None] * torch.gather(w_pt, 1, nbr.reshape(B, -1)).view(B, N, k)
    jw, cw = w * join.float(), w * cut.float()
    l_join = -(torch.log(p_same) * jw).sum() / jw.sum().clamp_min(1.0)
    l_cut = -(torch.log1p(-p_same) * cw).sum() / cw.sum().clamp_min(1.0)
    return 0.5 * (l_join + l_cut)
