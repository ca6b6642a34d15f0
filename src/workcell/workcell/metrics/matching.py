"""Object matching between two scenes of the same objects (thesis Table 6.2).

Each object of scene A is assigned one object of scene B by a one-to-one (Hungarian) assignment on
latent distances (cosine or L2), or by nearest neighbour without the one-to-one constraint.
Accuracy = fraction of scene-A objects assigned their true counterpart.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist

from workcell.errors import InputError

METRICS = ("cosine", "l2")


def latent_distances(a: np.ndarray, b: np.ndarray, metric: str = "cosine") -> np.ndarray:
    """(n_a, n_b) distances between latent vectors: 1 - cosine similarity, or Euclidean."""
    A, B = np.atleast_2d(np.asarray(a, float)), np.atleast_2d(np.asarray(b, float))
    if A.shape[1] != B.shape[1]:
        raise InputError(f"latent dimensions differ: {A.shape[1]} vs {B.shape[1]}")
    if metric == "cosine":
        An = A / np.maximum(np.linalg.norm(A, axis=1, keepdims=True), 1e-12)
        Bn = B / np.maximum(np.linalg.norm(B, axis=1, keepdims=True), 1e-12)
        return 1.0 - An @ Bn.T
    if metric == "l2":
        return cdist(A, B)
    raise InputError(f"unknown latent metric {metric!r}; use one of {METRICS}")


def match_objects(a: np.ndarray, b: np.ndarray, metric: str = "cosine", one_to_one: bool = True) -> np.ndarray:
    """For each row of a, the index into b it is matched to (-1 where none)."""
    D = latent_distances(a, b, metric)
    out = np.full(D.shape[0], -1, dtype=int)
    if D.size == 0:
        return out
    if one_to_one:
        rows, cols = linear_sum_assignment(D)
        out[rows] = cols
    else:
        out[:] = np.argmin(D, axis=1)
    return out


def matching_accuracy(assigned: np.ndarray, truth: np.ndarray) -> float:
    """Fraction of entries where the assigned index equals the true index (NaN for none)."""
    a, t = np.asarray(assigned), np.asarray(truth)
    if a.shape != t.shape:
        raise InputError(f"assignment {a.shape} and truth {t.shape} differ in shape")
    if a.size == 0:
        return float("nan")
    return float(np.mean(a == t))
