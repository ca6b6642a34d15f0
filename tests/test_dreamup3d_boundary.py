"""The concave-crease cue of the IC-SBP affinity objective (dreamup3d_perception.boundary)."""

from __future__ import annotations

import numpy as np
import torch

from dreamup3d_perception.boundary import slot_sharing_loss, surface_pairs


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


def _masks(slot_of_point: np.ndarray, n_slots: int, p_bg: float = 0.1) -> torch.Tensor:
    """(1, N, S + 2) IC-SBP masks: background p_bg, the rest on one slot per point (nearly: 1 % on the others)."""
    N = len(slot_of_point)
    q = np.full((N, n_slots), 0.01 / (n_slots - 1))
    q[np.arange(N), slot_of_point] = 0.99
    m = np.concatenate([np.full((N, 1), p_bg), (1 - p_bg) * q, np.zeros((N, 1))], 1)
    return torch.as_tensor(m[None], dtype=torch.float32)


def test_the_loss_prefers_slots_that_part_at_the_crease_over_one_slot_for_both_faces():
    pts, cam, face = _corner(concave=True)
    nbr, join, cut = surface_pairs(pts, cam)
    apart = slot_sharing_loss(_masks(face, 4), nbr, join, cut)
    together = slot_sharing_loss(_masks(np.zeros_like(face), 4), nbr, join, cut)
    shattered = slot_sharing_loss(_masks(np.arange(len(face)) % 4, 4), nbr, join, cut)
    assert apart < together and apart < shattered
    logits = torch.randn(1, pts.shape[1], 6, requires_grad=True)
    loss = slot_sharing_loss(torch.softmax(logits, -1), nbr, join, cut)
    loss.backward()
    assert torch.isfinite(loss) and logits.grad is not None and torch.isfinite(logits.grad).all()
    assert logits.grad.abs().sum() > 0


def test_the_loss_does_not_reward_the_background_or_the_scope():
    pts, cam, face = _corner(concave=True)
    nbr, join, cut = surface_pairs(pts, cam)
    m = _masks(face, 4)
    # the background probability cancels: the same slot split at any background level scores the same
    for p_bg in (0.05, 0.5):
        assert torch.isclose(slot_sharing_loss(_masks(face, 4, p_bg), nbr, join, cut),
                             slot_sharing_loss(m, nbr, join, cut), rtol=1e-4)
    # every object point left in the redundant scope shares no slot: the worst for the joined pairs
    scope = torch.zeros_like(m)
    scope[..., 0], scope[..., -1] = 0.1, 0.9
    assert slot_sharing_loss(scope, nbr, join, cut) > slot_sharing_loss(m, nbr, join, cut)
