"""A surface cue for the IC-SBP embedding: which neighbouring input points lie on one convex or smooth surface,
and which across a concave crease (where two touching objects meet).

Objects that touch on a table meet along a concave crease: a mug against a box, a banana in a bowl, a book on a
plate. A single object's surface is convex or smooth between close neighbours. This is the local-convexity
criterion of LCCP (Stein et al., CVPR 2014): for neighbours i, j with unit normals n_i, n_j (oriented towards the
camera) and d = (p_i - p_j) / |p_i - p_j|, the connection is concave when (n_i - n_j) . d < 0, and it is cut when
the normals also differ by more than ``CONCAVE_DEG``. No labels are read: the cue comes from the input points
alone, and the model's embedding is trained to agree with it (``LossConfig.w_boundary``) where its own objective
is indifferent (a slot that covers two touching objects explains both of them equally well; docs/dreamup3d.md).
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


def affinity_loss(
    c: torch.Tensor,
    log_sigma: torch.Tensor,
    nbr: torch.Tensor,
    join: torch.Tensor,
    cut: torch.Tensor,
    weight: torch.Tensor,
) -> torch.Tensor:
    """Class-balanced binary cross-entropy between the IC-SBP kernel affinity a_ij = exp(-|c_i - c_j|^2 / sigma)
    of neighbour pairs and the surface cue: joined pairs towards 1, cut pairs towards 0.

    c (B, N, D) the clustering embedding; nbr/join/cut from surface_pairs; weight (B, N) in [0, 1] (the points'
    object probability, detached) scales both ends of each pair.
    """
    B, N, k = nbr.shape
    cj = torch.gather(c, 1, nbr.reshape(B, -1)[..., None].expand(-1, -1, c.shape[-1])).view(B, N, k, -1)
    d2 = ((c[:, :, None] - cj) ** 2).sum(-1)
    sigma = log_sigma.float().exp()
    wj = torch.gather(weight, 1, nbr.reshape(B, -1)).view(B, N, k)
    w = weight[:, :, None] * wj
    pull = d2 / sigma  # -log a_ij
    push = -torch.log((-torch.expm1(-d2 / sigma)).clamp_min(1e-6))  # -log(1 - a_ij)
    jw, cw = w * join.float(), w * cut.float()
    l_join = (pull * jw).sum() / jw.sum().clamp_min(1.0)
    l_cut = (push * cw).sum() / cw.sum().clamp_min(1.0)
    return 0.5 * (l_join + l_cut)
