"""Paths as result files write them: relative to the repository checkout, so that no machine's prefix lands in a
committed benchmark or evaluation file."""

from __future__ import annotations

from pathlib import Path

# the checkout (src/workcell/workcell/paths.py -> four levels up); only meaningful for an editable install
REPO_ROOT = Path(__file__).resolve().parents[3]


def repo_relative(path: str | Path) -> str:
    """``path`` relative to the repository when inside it, else unchanged."""
    p = Path(path).resolve()
    return str(p.relative_to(REPO_ROOT)) if p.is_relative_to(REPO_ROOT) else str(path)
