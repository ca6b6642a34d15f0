"""Matching current objects to goal objects by latent similarity (Hungarian assignment).

The cost of a pair is the latent distance (1 - cosine similarity by default, or L2 as the
thesis's APEX matcher on z_what). `scipy.optimize.linear_sum_assignment` finds the one-to-one
assignment of least total cost; pairs whose cost exceeds `MatchConfig.max_cost` are rejected
(the object matches nothing: a distractor, a missed or spurious detection). A match is flagged
ambiguous when a rival candidate (another goal for the same current object, or another current
object for the same goal) is within `ambiguity_margin` of its cost.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import linear_sum_assignment

from rearrange_planner.config import MatchConfig
from rearrange_planner.records import Match, MatchResult, SceneObject
from workcell.errors import InputError


def latent_distances(A: np.ndarray, B: np.ndarray, metric: str = "cosine") -> np.ndarray:
    """(n_a, n_b) latent distances: 1 - cosine similarity, or Euclidean.

    The same definition as workcell.metrics.matching.latent_distances (which scores matching
    offline); repeated here in four lines because importing workcell.metrics pulls in
    scikit-learn and pandas, seconds of start-up the node should not pay.
    """
    if metric == "cosine":
        An = A / np.maximum(np.linalg.norm(A, axis=1, keepdims=True), 1e-12)
        Bn = B / np.maximum(np.linalg.norm(B, axis=1, keepdims=True), 1e-12)
        return 1.0 - An @ Bn.T
    return np.linalg.norm(A[:, None, :] - B[None, :, :], axis=2)


def cost_matrix(current: list[SceneObject], goal: list[SceneObject], metric: str = "cosine") -> np.ndarray:
    """(n_current, n_goal) latent distances."""
    if not current or not goal:
        return np.zeros((len(current), len(goal)))
    A = np.stack([np.asarray(o.latent, float) for o in current])
    B = np.stack([np.asarray(o.latent, float) for o in goal])
    if A.shape[1] != B.shape[1]:
        raise InputError(f"current latents have {A.shape[1]} dims but goal latents {B.shape[1]}: "
                         "the goal was parsed by another perception model")
    return latent_distances(A, B, metric)


def assign(cost: np.ndarray, config: MatchConfig) -> MatchResult:
    """Hungarian assignment on a cost matrix, with rejection threshold and ambiguity flags."""
    n_cur, n_goal = cost.shape
    matches: list[Match] = []
    rejected: list[Match] = []
    if cost.size:
        rows, cols = linear_sum_assignment(cost)
        for r, c in zip(rows.tolist(), cols.tolist()):
            c_rc = float(cost[r, c])
            rivals = np.concatenate([np.delete(cost[r, :], c), np.delete(cost[:, c], r)])
            margin = float(rivals.min() - c_rc) if rivals.size else math.inf
            m = Match(current=r, goal=c, cost=c_rc, ambiguous=margin < config.ambiguity_margin, margin=margin)
            (matches if c_rc <= config.max_cost else rejected).append(m)
    used_cur = {m.current for m in matches}
    used_goal = {m.goal for m in matches}
    return MatchResult(
        matches=sorted(matches, key=lambda m: m.goal),
        unmatched_current=[i for i in range(n_cur) if i not in used_cur],
        unmatched_goal=[j for j in range(n_goal) if j not in used_goal],
        rejected=rejected,
        cost=cost,
    )


def match_objects(current: list[SceneObject], goal: list[SceneObject], config: MatchConfig) -> MatchResult:
    """Match the objects of the current scene to the goal's by latent similarity."""
    return assign(cost_matrix(current, goal, config.metric), config)
