"""The thesis's published numbers, copied from its result tables, to print beside ours.

Source: the thesis "Object-centric generative models for robot perception" (ch. 4 APEX,
ch. 5 ObPose, ch. 6 DreamUp3D); each table names its number in the thesis. Values are
(mean, std) where the thesis gives a standard deviation, else (value, None). These are the
thesis's own measurements on its own data (P2D, YCB scenes, real-world scenes); ours come from
our simulated datasets, so rows are comparable in kind, not identical in data.
"""

from __future__ import annotations

from dataclasses import dataclass

Value = tuple[float, float | None]


@dataclass(frozen=True)
class ThesisTable:
    """One table of the thesis: columns (metric keys in our metrics.json) and rows of values."""

    number: str
    title: str
    data: str  # what the thesis measured on
    columns: dict[str, str]  # our metric key -> the thesis's column header
    rows: dict[str, dict[str, Value]]
    note: str = ""


TABLE_4_1 = ThesisTable(
    "4.1",
    "Segmentation on P2D (mean +- std over 4 seeds)",
    "Panda Pushing Dataset test split, 128x128 videos",
    {"ari_fg": "ARI-FG", "msc_fg": "MSC-FG", "ari": "ARI", "msc": "MSC"},
    {
        "OP3": {"ari_fg": (0.30, 0.03), "msc_fg": (0.30, 0.01), "ari": (0.15, 0.05), "msc": (0.39, 0.03)},
        "SCALOR": {"ari_fg": (0.31, 0.03), "msc_fg": (0.37, 0.01), "ari": (0.43, 0.04), "msc": (0.52, 0.01)},
        "G-SWM": {"ari_fg": (0.38, 0.17), "msc_fg": (0.42, 0.05), "ari": (0.33, 0.13), "msc": (0.55, 0.04)},
        "SPACE": {"ari_fg": (0.33, 0.17), "msc_fg": (0.49, 0.12), "ari": (0.72, 0.21), "msc": (0.62, 0.09)},
        "SLOT-ATT.": {"ari_fg": (0.77, 0.24), "msc_fg": (0.46, 0.16), "ari": (0.25, 0.22), "msc": (0.50, 0.14)},
        "APEX": {"ari_fg": (0.89, 0.02), "msc_fg": (0.73, 0.01), "ari": (0.93, 0.00), "msc": (0.80, 0.01)},
    },
    "G-SWM with one failed seed excluded.",
)

TABLE_4_2 = ThesisTable(
    "4.2",
    "Tracking on P2D (mean +- std over 4 seeds)",
    "Panda Pushing Dataset test split",
    {
        "mota": "MOTA",
        "motp": "MOTP",
        "matches": "Match",
        "id_switches": "ID S.",
        "false_positives": "FPs",
        "misses": "Miss",
        "mostly_detected": "MD",
        "mostly_tracked": "MT",
    },
    {
        "OP3": {
            "mota": (-48.6, 17.0),
            "motp": (66.6, 0.9),
            "matches": (25.7, 4.4),
            "id_switches": (0.3, 0.1),
            "false_positives": (74.4, 13.4),
            "misses": (73.9, 4.5),
            "mostly_detected": (15.2, 4.7),
            "mostly_tracked": (15.6, 4.8),
        },
        "SCALOR": {
            "mota": (-125.6, 6.3),
            "motp": (73.5, 0.5),
            "matches": (31.6, 1.1),
            "id_switches": (2.6, 0.0),
            "false_positives": (157.2, 6.5),
            "misses": (65.8, 1.1),
            "mostly_detected": (19.0, 1.7),
            "mostly_tracked": (22.3, 2.3),
        },
        "G-SWM": {
            "mota": (-41.8, 2.0),
            "motp": (73.1, 0.5),
            "matches": (36.7, 4.0),
            "id_switches": (2.0, 1.0),
            "false_positives": (78.4, 2.5),
            "misses": (61.3, 3.5),
            "mostly_detected": (25.3, 4.6),
            "mostly_tracked": (28.6, 3.2),
        },
        "APEX": {
            "mota": (50.5, 4.0),
            "motp": (83.2, 0.6),
            "matches": (79.7, 0.5),
            "id_switches": (0.2, 0.1),
            "false_positives": (29.2, 3.8),
            "misses": (20.0, 0.5),
            "mostly_detected": (70.8, 1.0),
            "mostly_tracked": (71.2, 0.7),
        },
    },
    "Match / ID S. / FPs / Miss in % of ground-truth object occurrences; MD / MT in % of objects.",
)

TABLE_4_4 = ThesisTable(
    "4.4",
    "Rearrangement: final distance of each object to its goal, metres (mean +- std)",
    "simulated rearrangement tasks, 150 scenarios each, 1 m penalty for an object off the table",
    {"two": "Two objects", "three": "Three objects", "four": "Four objects"},
    {
        "SPACE": {"two": (0.07, 0.16), "three": (0.23, 0.25), "four": (0.23, 0.20)},
        "SCALOR": {"two": (0.22, 0.17), "three": (0.15, 0.17), "four": (0.18, 0.21)},
        "G-SWM": {"two": (0.02, 0.09), "three": (0.04, 0.12), "four": (0.25, 0.21)},
        "APEX": {"two": (0.04, 0.10), "three": (0.06, 0.13), "four": (0.09, 0.18)},
    },
)

TABLE_5_2 = ThesisTable(
    "5.2",
    "Segmentation on the YCB static dataset (mean +- std over 3 seeds)",
    "YCB static scenes (ObPose), 128x128 RGB-D",
    {"bg_iou": "mIoU-BG", "ari_fg": "ARI-FG", "msc_fg": "MSC-FG"},
    {
        "IC-SBP": {"bg_iou": (0.97, 0.03), "ari_fg": (0.83, 0.09), "msc_fg": (0.80, 0.15)},
        "ObPose loc. only": {"bg_iou": (0.99, 0.00), "ari_fg": (0.89, 0.01), "msc_fg": (0.87, 0.03)},
        "ObPose loc. & rot.": {"bg_iou": (0.98, 0.00), "ari_fg": (0.88, 0.01), "msc_fg": (0.84, 0.03)},
    },
)

TABLE_6_1 = ThesisTable(
    "6.1",
    "3D reconstruction: distance from ground-truth points to the reconstruction (the thesis's DHD), metres",
    "12 real table-top test scenes; DreamUp3D from one view",
    {"gt_to_recon_mean_m": "DHD", "time_s": "Test time (s)"},
    {
        "DreamUp3D": {"gt_to_recon_mean_m": (0.0075, 0.0010), "time_s": (0.24, 0.01)},
        "DreamUp3D (FG only)": {"gt_to_recon_mean_m": (0.0081, 0.0023), "time_s": (0.23, 0.01)},
        "ObSuRF": {"gt_to_recon_mean_m": (0.0130, 0.0060), "time_s": (0.01, 0.01)},
        "NeRF, 8 views, 5000 steps": {"gt_to_recon_mean_m": (0.0351, 0.0086), "time_s": (127.41, 1.11)},
        "NeRF, 16 views, 5000 steps": {"gt_to_recon_mean_m": (0.0384, 0.0077), "time_s": (129.12, 1.31)},
        "NeRF, 32 views, 5000 steps": {"gt_to_recon_mean_m": (0.0423, 0.0057), "time_s": (128.02, 1.34)},
        "NeRF, 32 views, 10000 steps": {"gt_to_recon_mean_m": (0.0463, 0.0079), "time_s": (245.73, 2.11)},
        "NeRF, 32 views, 15000 steps": {"gt_to_recon_mean_m": (0.0501, 0.0109), "time_s": (364.83, 1.33)},
    },
    "Our figure is the mean distance over the objects' ground-truth surface points (FG only).",
)

TABLE_6_2 = ThesisTable(
    "6.2",
    "Object matching accuracy [%]",
    "20 real table-top scenes with 2-4 YCB objects",
    {"accuracy_pct": "Accuracy [%]"},
    {
        "DreamUp3D (cosine distance)": {"accuracy_pct": (57.6, None)},
        "DreamUp3D (L2-distance)": {"accuracy_pct": (55.9, None)},
        "CLIPSEMFEAT-N": {"accuracy_pct": (27.1, None)},
    },
)

TABLE_6_3 = ThesisTable(
    "6.3",
    "Pose estimation: fraction of objects whose box IoU reaches each threshold",
    "real table-top scenes",
    {"acc@0.3": "mIoU (0.3)", "acc@0.5": "mIoU (0.5)", "acc@0.7": "mIoU (0.7)"},
    {
        "DreamUp3D (SC only)": {"acc@0.3": (0.97, None), "acc@0.5": (0.75, None), "acc@0.7": (0.15, None)},
        "DreamUp3D (SC + 10% obs. pclds)": {"acc@0.3": (0.95, None), "acc@0.5": (0.75, None), "acc@0.7": (0.17, None)},
        "DreamUp3D (SC + 30% obs. pclds)": {"acc@0.3": (0.90, None), "acc@0.5": (0.69, None), "acc@0.7": (0.17, None)},
        "DreamUp3D (SC + 50% obs. pclds)": {"acc@0.3": (0.92, None), "acc@0.5": (0.68, None), "acc@0.7": (0.14, None)},
        "DreamUp3D (SC + 70% obs. pclds)": {"acc@0.3": (0.88, None), "acc@0.5": (0.68, None), "acc@0.7": (0.08, None)},
        "ObPose (obs. pclds only)": {"acc@0.3": (0.90, None), "acc@0.5": (0.61, None), "acc@0.7": (0.03, None)},
    },
)

TABLES: dict[str, ThesisTable] = {
    t.number: t for t in (TABLE_4_1, TABLE_4_2, TABLE_4_4, TABLE_5_2, TABLE_6_1, TABLE_6_2, TABLE_6_3)
}


def fmt(v: Value | None, digits: int = 2) -> str:
    if v is None:
        return "-"
    m, s = v
    return f"{m:.{digits}f}" if s is None else f"{m:.{digits}f} +- {s:.{digits}f}"


def markdown(table: ThesisTable, ours: dict[str, dict[str, Value]], digits: int = 2) -> str:
    """The thesis table with our rows appended (marked 'ours'), as a Markdown table."""
    cols = list(table.columns)
    lines = [
        f"**Thesis Table {table.number}**: {table.title}. Thesis data: {table.data}.",
        "",
        "| model | " + " | ".join(table.columns[c] for c in cols) + " |",
        "|---|" + "---|" * len(cols),
    ]
    for name, row in table.rows.items():
        lines.append(f"| {name} (thesis) | " + " | ".join(fmt(row.get(c), digits) for c in cols) + " |")
    for name, row in ours.items():
        lines.append(f"| **{name} (ours)** | " + " | ".join(fmt(row.get(c), digits) for c in cols) + " |")
    if table.note:
        lines += ["", table.note]
    return "\n".join(lines)
