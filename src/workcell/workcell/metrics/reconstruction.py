"""Reconstruction distance from ground-truth surface points to the reconstruction (thesis Table 6.1).

The thesis calls its metric the "directed Hausdorff distance" (eq. 6.10) and writes it as a sum over
ground-truth points of the distance to the nearest reconstructed point; its reported values (about
0.0075 for a whole table-top scene) only make sense as the MEAN of that distance in metres. We report
that mean under a plain name (``gt_to_recon_mean_m``) and the true directed Hausdorff distance
(the max, what ``scipy.spatial.distance.directed_hausdorff`` computes) beside it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.spatial import cKDTree

from workcell.errors import InputError


@dataclass
class ReconstructionScores:
    """Distances in metres from each ground-truth point to its nearest reconstructed point."""

    gt_to_recon_mean_m: float  # the thesis's "DHD"
    gt_to_recon_max_m: float  # the directed Hausdorff distance proper
    gt_to_recon_median_m: float
    n_gt: int
    n_recon: int

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def _points(x: np.ndarray, what: str) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.ndim != 2 or a.shape[1] != 3:
        raise InputError(f"{what} points must be (N, 3), got shape {a.shape}")
    a = a[np.all(np.isfinite(a), axis=1)]
    return a


def gt_to_recon_distances(gt_points: np.ndarray, recon_points: np.ndarray) -> np.ndarray:
    """(N,) distance of every ground-truth point to the nearest reconstructed point."""
    g = _points(gt_points, "ground-truth")
    r = _points(recon_points, "reconstructed")
    if len(g) == 0:
        raise InputError("no ground-truth points")
    if len(r) == 0:
        return np.full(len(g), np.inf)
    d, _ = cKDTree(r).query(g, k=1)
    return d


def reconstruction_scores(gt_points: np.ndarray, recon_points: np.ndarray) -> ReconstructionScores:
    """Mean / max / median ground-truth-to-reconstruction distance (inf when nothing was reconstructed)."""
    d = gt_to_recon_distances(gt_points, recon_points)
    return ReconstructionScores(
        gt_to_recon_mean_m=float(d.mean()),
        gt_to_recon_max_m=float(d.max()),
        gt_to_recon_median_m=float(np.median(d)),
        n_gt=int(len(d)),
        n_recon=int(len(_points(recon_points, "reconstructed"))),
    )
