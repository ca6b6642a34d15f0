"""The concave-crease cue of the IC-SBP affinity objective (dreamup3d_perception.boundary)."""

from __future__ import annotations

import numpy as np
import torch

from dreamup3d_perception.boundary import affinity_loss, surface_pairs


def _grid(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.stack(np.meshgrid(a, b, indexing="ij"), -1).reshape(-1, 2)


def _corner(concave: bool) -> tuple[torch.Tensor, torch.Tensor, np.ndarray]:
    """Two perpendicular faces meeting at x = 0.1: a horizontal face (z = 0.05, x < 0.1) and a vertical one (x = 0.1).
    Concave: the vertical face rises above the horizontal one (a box standing against a taller box), seen from -x.
    Convex: it falls below (a box's top edge), seen from +x. Returns points, camera and the face of each point."""
    s = np.arange(0.005, 0.1, 0.01)
    top = _grid(s, s - 0.05)
    h = np.column_stack([top[:, 0], top[:, 1], np.full(len(top), 0.05)])
    zs = (0.05 + s[:6]) if concave else (0.05 - s[:5])
    side = _grid(zs, s - 0.05)
    v = np.column_stack([np.full(len(side), 0.1), side[:, 1], side[:, 0]])
    pts = np.concatenate([h, v], 0).astype(np.float32)
    cam = np.array([-0.3, 0.0, 0.6] if concave else [0.5, 0.0, 0.6], np.float32)
    face = np.r_[np.zeros(len(h), int), np.ones(len(v), int)]
    return torch.as_tensor(pts[None]), torch.as_tensor(cam[None]), face


def test_pairs_across_a_concave_crease_are_cut_and_pairs_on_a_face_are_joined():
    pts, cam, face = _corner(concave=True)
    nbr, join, cut = surface_pairs(pts, cam)
    nbr, join, cut = nbr[0].numpy(), join[0].numpy(), cut[0].numpy()
    across = face[:, None] != face[nbr]
    # the normals of points next to the crease blend both faces, so only part of the pairs across it are cut,
    # but many times the share of pairs on one face
    assert cut[across].mean() > 0.2
    assert cut[~across].mean() < 0.02
    assert join[~across].mean() > 0.95


def test_a_convex_edge_is_not_cut():
    pts, cam, face = _corner(concave=False)
    nbr, join, cut = surface_pairs(pts, cam)
    across = face[:, None] != face[nbr[0].numpy()]
    assert across.any()
    assert cut[0].numpy()[across].mean() < 0.05
    assert join[0].numpy()[across].mean() > 0.5


def test_the_loss_prefers_an_embedding_that_is_apart_across_the_crease():
    pts, cam, face = _corner(concave=True)
    nbr, join, cut = surface_pairs(pts, cam)
    log_sigma = torch.tensor(np.log(0.12))
    weight = torch.ones(pts.shape[:2])
    one = torch.zeros(1, pts.shape[1], 2)
    two = torch.as_tensor(np.eye(2)[face][None], dtype=torch.float32)
    assert affinity_loss(two, log_sigma, nbr, join, cut, weight) < affinity_loss(one, log_sigma, nbr, join, cut, weight)
    c = torch.randn(1, pts.shape[1], 4, requires_grad=True)
    loss = affinity_loss(c, log_sigma, nbr, join, cut, weight)
    loss.backward()
    assert torch.isfinite(loss) and c.grad is not None and torch.isfinite(c.grad).all() and c.grad.abs().sum() > 0


def test_no_object_probability_gives_no_loss():
    pts, cam, _ = _corner(concave=True)
    nbr, join, cut = surface_pairs(pts, cam)
    c = torch.randn(1, pts.shape[1], 4)
    assert float(affinity_loss(c, torch.tensor(-2.0), nbr, join, cut, torch.zeros(pts.shape[:2]))) == 0.0
