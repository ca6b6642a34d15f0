"""Simulated datasets: the on-disk format and torch-free loaders (no simulator needed to read them).

Generation (``workcell dataset generate``) lives with the simulator, in ``sim_bridge.datasets``.

    from workcell.datasets import load_split, frame_from_sample, objects_from_sample
    ds = load_split("data/tabletop", "test")

The on-disk format is in workcell.datasets.format and docs/datasets.md.
"""

from workcell.datasets.format import DONE_MARKER, FORMAT_VERSION, KEYS, SEED_BASES, SPLITS, read_meta, seed_range
from workcell.datasets.loader import (
    DatasetSplit,
    frame_from_sample,
    iter_split,
    load_split,
    objects_from_sample,
    pair_side,
    read_sample,
)

__all__ = [
    "DONE_MARKER",
    "FORMAT_VERSION",
    "KEYS",
    "SEED_BASES",
    "SPLITS",
    "read_meta",
    "seed_range",
    "DatasetSplit",
    "frame_from_sample",
    "iter_split",
    "load_split",
    "objects_from_sample",
    "pair_side",
    "read_sample",
]
