"""Summarise a bag: topics, types, counts, duration, rates, and gaps (dropped messages).

A gap is an interval between consecutive messages of a topic longer than
``gap_factor`` (default 1.5) times the topic's median period; each gap of length g
suggests ``round(g / median) - 1`` missing messages. Times are the recorded (log) times.
Pure Python: no rclpy.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from workcell.bags.reader import BagReader

DEFAULT_GAP_FACTOR = 1.5


@dataclass
class TopicStats:
    """Statistics of one topic."""

    name: str
    type: str
    count: int
    first_ns: int = 0
    last_ns: int = 0
    frequency_hz: float = 0.0
    median_period_s: float = 0.0
    gaps: int = 0
    """Intervals longer than gap_factor x the median period."""
    max_gap_s: float = 0.0
    estimated_missing: int = 0
    """Sum over gaps of round(gap / median) - 1."""
    qos: str = ""
    bytes: int = 0


@dataclass
class BagStats:
    """Statistics of a bag."""

    path: str
    storage: str
    files: list[str]
    size_bytes: int
    message_count: int
    start_ns: int
    end_ns: int
    duration_s: float
    topics: list[TopicStats] = field(default_factory=list)
    gap_factor: float = DEFAULT_GAP_FACTOR

    def as_dict(self) -> dict:
        return asdict(self)


def _period_stats(times: np.ndarray, gap_factor: float) -> tuple[float, float, int, float, int]:
    """(frequency, median period, gaps, max gap, estimated missing) of sorted times (ns)."""
    if times.size < 2:
        return 0.0, 0.0, 0, 0.0, 0
    dt = np.diff(times).astype(np.float64) * 1e-9
    span = float(times[-1] - times[0]) * 1e-9
    freq = (times.size - 1) / span if span > 0 else 0.0
    med = float(np.median(dt))
    if med <= 0:
        return freq, med, 0, float(dt.max()), 0
    big = dt[dt > gap_factor * med]
    missing = int(np.sum(np.maximum(np.rint(big / med) - 1, 0))) if big.size else 0
    return freq, med, int(big.size), float(dt.max()), missing


def bag_stats(path: str | os.PathLike[str], gap_factor: float = DEFAULT_GAP_FACTOR, progress: bool = False) -> BagStats:
    """Read the whole bag (log times and sizes only are kept) and compute its statistics."""
    with BagReader(path) as bag:
        topics = bag.topics
        times: dict[str, list[int]] = {n: [] for n in topics}
        sizes: dict[str, int] = dict.fromkeys(topics, 0)
        iterator = bag.messages()
        if progress:
            from tqdm import tqdm

            iterator = tqdm(iterator, total=bag.message_count, unit="msg", desc="reading", leave=False, disable=None)
        for m in iterator:
            times[m.topic].append(m.log_time_ns)
            sizes[m.topic] += len(m.data)
        files = [str(f) for f in bag._files]  # noqa: SLF001
        storage = bag.metadata.get("storage_identifier", "mcap")
    out: list[TopicStats] = []
    for name in sorted(topics):
        t = np.sort(np.asarray(times[name], dtype=np.int64))
        freq, med, gaps, max_gap, missing = _period_stats(t, gap_factor)
        qos = topics[name].offered_qos_profiles
        qos_text = (
            ", ".join(sorted({f"{q['reliability']}/{q['durability']}/depth {q['depth']}" for q in qos})) if qos else ""
        )
        out.append(
            TopicStats(
                name=name,
                type=topics[name].type,
                count=int(t.size),
                first_ns=int(t[0]) if t.size else 0,
                last_ns=int(t[-1]) if t.size else 0,
                frequency_hz=freq,
                median_period_s=med,
                gaps=gaps,
                max_gap_s=max_gap,
                estimated_missing=missing,
                qos=qos_text,
                bytes=sizes[name],
            )
        )
    all_t = [s.first_ns for s in out if s.count] + [s.last_ns for s in out if s.count]
    start, end = (min(all_t), max(all_t)) if all_t else (0, 0)
    return BagStats(
        path=str(path),
        storage=storage,
        files=files,
        size_bytes=sum(Path(f).stat().st_size for f in files),
        message_count=sum(s.count for s in out),
        start_ns=start,
        end_ns=end,
        duration_s=(end - start) * 1e-9,
        topics=out,
        gap_factor=gap_factor,
    )


def format_stats(stats: BagStats) -> str:
    """Human-readable summary, one line per topic."""
    lines = [
        f"bag:       {stats.path}",
        f"storage:   {stats.storage} ({', '.join(Path(f).name for f in stats.files)}, {stats.size_bytes / 1e6:.1f} MB)",
        f"duration:  {stats.duration_s:.3f} s",
        f"start:     {stats.start_ns / 1e9:.6f}",
        f"end:       {stats.end_ns / 1e9:.6f}",
        f"messages:  {stats.message_count}",
        f"gaps:      intervals > {stats.gap_factor:g} x the median period",
        "",
    ]
    header = ("topic", "type", "count", "Hz", "median ms", "gaps", "max gap ms", "missing~", "qos")
    rows = [header]
    for t in stats.topics:
        rows.append(
            (
                t.name,
                t.type,
                str(t.count),
                f"{t.frequency_hz:.2f}",
                f"{t.median_period_s * 1e3:.1f}",
                str(t.gaps),
                f"{t.max_gap_s * 1e3:.1f}",
                str(t.estimated_missing),
                t.qos,
            )
        )
    widths = [max(len(r[i]) for r in rows) for i in range(len(header))]
    for r in rows:
        lines.append("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip())
    return "\n".join(lines)
