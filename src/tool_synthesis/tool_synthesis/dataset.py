"""The ``tools`` dataset: {task image, tool images and silhouettes from two views, feasibility label} (thesis 3.3, 3.6).

One instance per seed, written as ``DIR/<split>/tools_<seed>.npz`` with ``DIR/meta.json`` and a ``DONE``
marker per split (the format of ``workcell.datasets.format``). Splits draw from disjoint seed ranges
(train 0.., val 1,000,000.., test 2,000,000..). Train and val hold the scenario types A-D; test holds
A-E, E being the held-out type. Within a split, instance ``i`` has type ``types[i % n_types]`` and label
``(i // n_types) % 2``, so every type has as many feasible as infeasible instances. A test instance also
holds a toolkit of three tools of which exactly one passes the trial (the tool-selection experiment),
and its first unsuitable kit tool is the warm start of the imagination experiment.

Nothing here needs the simulator: the trial is the exact 2D sweep of ``feasibility``.
"""

from __future__ import annotations

import multiprocessing as mp
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from tool_synthesis.feasibility import TrialConfig, check
from tool_synthesis.geometry import HOOK, STICK, ToolParams, tool_mesh
from tool_synthesis.render import OrthoCamera, shaded_image
from tool_synthesis.scenarios import SCENARIOS, TRAIN_SCENARIOS, Task, ToolPrior, task_image
from workcell.datasets.format import (
    DONE_MARKER,
    FORMAT_VERSION,
    META_FILE,
    SEED_BASES,
    SEED_RANGE_SIZE,
    write_json_atomic,
    write_npz_atomic,
)
from workcell.errors import DatasetError

KIND = "tools"
PREFIX = "tools"
MAX_OBSTACLES = 4
KEYS: dict[str, str] = {
    "task_image": "(H, W, 3) uint8 top-down task image",
    "task": "(3 + 4 * 4,) float64 target x, y, obstacle count, obstacles x0, y0, x1, y1 (task frame, m)",
    "scenario": "() str scenario type A-E",
    "tool": "(9,) float64 ToolParams.to_vector of the instance's tool",
    "tool_rgb": "(2, H, W, 3) uint8 the tool from views i and j",
    "tool_sil": "(2, H, W) uint8 silhouettes, 0 / 255",
    "cameras": "(2, 6) float64 OrthoCamera.to_vector of views i and j",
    "label": "() int8 1 = the tool passes the trial on this task",
    "seed": "() int64",
    # test split only
    "kit_tools": "(3, 9) float64 toolkit, exactly one passes the trial (test split only)",
    "kit_rgb": "(3, H, W, 3) uint8 one view of each kit tool (test split only)",
    "kit_sil": "(3, H, W) uint8 (test split only)",
    "kit_cameras": "(3, 6) float64 (test split only)",
    "kit_suitable": "() int64 index of the kit tool that passes (test split only)",
}


@dataclass(frozen=True)
class ToolsDataConfig:
    """Generator options (recorded in meta.json; a dataset is resumed only with the same options).

    task_res / tool_res: square image sizes. azimuth_deg / elevation_deg: ranges of the random views
    (azimuth 0 = behind the grip). camera_center / camera_scale: what the orthographic views frame.
    proposal_fraction: share of candidate tools drawn from the scenario's proposal rather than the prior.
    max_attempts: candidate tools per task before a new task is drawn. mesh_segments: strip segments of
    the rendered meshes (the decoder's template has the same topology). margin_length / margin_width /
    margin_angle_deg: a tool is kept only if the trial gives the same outcome for the tool made this much
    longer and shorter (handle and hook), wider and narrower, its hook turned either way: no instance
    lies within about a task-image pixel (2.5 cm) of the decision boundary, where the label could not be
    seen in the images (0 = no margin).
    """

    task_res: int = 64
    tool_res: int = 64
    azimuth_deg: tuple[float, float] = (-45.0, 45.0)
    elevation_deg: tuple[float, float] = (30.0, 75.0)
    camera_center: tuple[float, float, float] = (0.0, 0.5, 0.0)
    camera_scale: float = 0.7
    proposal_fraction: float = 0.5
    max_attempts: int = 60
    mesh_segments: int = 16
    margin_length: float = 0.025
    margin_width: float = 0.02
    margin_angle_deg: float = 5.0
    prior: ToolPrior = field(default_factory=ToolPrior)
    trial: TrialConfig = field(default_factory=TrialConfig)


def split_scenarios(split: str) -> tuple[str, ...]:
    return tuple(SCENARIOS) if split == "test" else TRAIN_SCENARIOS


def random_camera(rng: np.random.Generator, cfg: ToolsDataConfig) -> OrthoCamera:
    return OrthoCamera(
        float(rng.uniform(*cfg.azimuth_deg)),
        float(rng.uniform(*cfg.elevation_deg)),
        cfg.camera_center,
        cfg.camera_scale,
    )


def label_of(tool: ToolParams, task: Task, cfg: ToolsDataConfig) -> bool:
    """The trial on the tool's mesh (a coarse strip: the footprint is the same as the rendered mesh's)."""
    return check(tool_mesh(tool, 2 if tool.kind == HOOK else 1), task, cfg.trial).success


def draw_tool(task: Task, rng: np.random.Generator, cfg: ToolsDataConfig, feasible: bool) -> ToolParams | None:
    """A tool with the wanted trial outcome on ``task`` (None after max_attempts candidates)."""
    sc = SCENARIOS[task.scenario]
    for _ in range(cfg.max_attempts):
        if rng.random() < cfg.proposal_fraction:
            tool = sc.propose(task, rng, cfg.prior)
        else:
            tool = cfg.prior.sample(rng)
        if label_of(tool, task, cfg) == feasible and clear_of_boundary(tool, task, cfg, feasible):
            return tool
    return None


def clear_of_boundary(tool: ToolParams, task: Task, cfg: ToolsDataConfig, feasible: bool) -> bool:
    """Whether the trial gives ``feasible`` for every perturbation of the tool by the margins."""
    ml, mw, ma = cfg.margin_length, cfg.margin_width, cfg.margin_angle_deg
    changes = [{"length": tool.length + d} for d in (-ml, ml) if ml > 0]
    changes += [{"width": tool.width + d} for d in (-mw, mw) if mw > 0 and tool.width + d > 0]
    if tool.kind == HOOK:
        changes += [{"hook_length": tool.hook_length + d} for d in (-ml, ml) if ml > 0 and tool.hook_length + d > 0]
        sign = 1.0 if tool.hook_angle_deg >= 0 else -1.0
        changes += [{"hook_angle_deg": sign * (abs(tool.hook_angle_deg) + d)} for d in (-ma, ma) if ma > 0]
    return all(label_of(replace(tool, **c), task, cfg) == feasible for c in changes)


def render_views(tool: ToolParams, cams: list[OrthoCamera], cfg: ToolsDataConfig) -> tuple[np.ndarray, np.ndarray]:
    mesh = tool_mesh(tool, cfg.mesh_segments)
    shots = [shaded_image(mesh.vertices, mesh.faces, c, cfg.tool_res, tool.color) for c in cams]
    return np.stack([s[0] for s in shots]), np.stack([s[1] for s in shots])


def make_instance(seed: int, index: int, split: str, cfg: ToolsDataConfig) -> dict[str, np.ndarray]:
    """The arrays of one instance (keys in KEYS); a pure function of (seed, index, split, cfg)."""
    rng = np.random.default_rng([seed, 29])
    types = split_scenarios(split)
    name = types[index % len(types)]
    feasible = (index // len(types)) % 2 == 1
    for _ in range(100):
        task = SCENARIOS[name].sample(rng)
        tool = draw_tool(task, rng, cfg, feasible)
        if tool is None:
            continue
        kit = None
        if split == "test":
            kit = [draw_tool(task, rng, cfg, True)] + [draw_tool(task, rng, cfg, False) for _ in range(2)]
            if any(k is None for k in kit):
                continue
        break
    else:
        raise DatasetError(f"seed {seed}: no {'feasible' if feasible else 'infeasible'} tool for type {name}")
    cams = [random_camera(rng, cfg) for _ in range(2)]
    rgb, sil = render_views(tool, cams, cfg)
    out = {
        "task_image": task_image(task, cfg.task_res),
        "task": task.to_vector(MAX_OBSTACLES),
        "scenario": np.array(name),
        "tool": tool.to_vector(),
        "tool_rgb": rgb,
        "tool_sil": sil,
        "cameras": np.stack([c.to_vector() for c in cams]),
        "label": np.int8(feasible),
        "seed": np.int64(seed),
    }
    if kit is not None:
        order = rng.permutation(3)  # the suitable tool's place in the kit is random
        kit = [kit[i] for i in order]
        kit_cams = [random_camera(rng, cfg) for _ in range(3)]
        views = [render_views(k, [c], cfg) for k, c in zip(kit, kit_cams)]
        out.update(
            kit_tools=np.stack([k.to_vector() for k in kit]),
            kit_rgb=np.stack([v[0][0] for v in views]),
            kit_sil=np.stack([v[1][0] for v in views]),
            kit_cameras=np.stack([c.to_vector() for c in kit_cams]),
            kit_suitable=np.int64(int(np.argmin(order))),
        )
    return out


def instance_path(root: Path, split: str, seed: int) -> Path:
    return Path(root) / split / f"{PREFIX}_{seed:07d}.npz"


def _one_thread() -> None:
    import torch

    torch.set_num_threads(1)  # the renderer's tensors are small: threads only add overhead


def _work(job: tuple[int, int, str, str, ToolsDataConfig]) -> float:
    seed, index, split, path, cfg = job
    t0 = time.perf_counter()
    write_npz_atomic(Path(path), make_instance(seed, index, split, cfg))
    return time.perf_counter() - t0


def _config_dict(cfg: ToolsDataConfig) -> dict:
    import json

    return json.loads(json.dumps(asdict(cfg)))


def generate_split(
    out: Path,
    split: str,
    n: int,
    seed_offset: int = 0,
    workers: int = 1,
    cfg: ToolsDataConfig | None = None,
    progress: bool = True,
) -> dict:
    """Generate (or complete) one split; resumable (files on disk are kept). Returns its meta.json entry."""
    import json

    from tqdm import tqdm

    cfg = cfg or ToolsDataConfig()
    if split not in ("train", "val", "test"):
        raise DatasetError(f"split must be train, val or test, got {split!r}")
    if n < 1 or workers < 1:
        raise DatasetError("--scenes and --workers must be at least 1")
    if seed_offset < 0 or seed_offset + n > SEED_RANGE_SIZE:
        raise DatasetError(f"seeds {seed_offset}..{seed_offset + n} leave the split's range")
    root = Path(out)
    meta_path = root / META_FILE
    generator = _config_dict(cfg)
    if meta_path.exists():
        meta = json.loads(meta_path.read_text())
        if meta.get("kind") != KIND or meta.get("generator") != generator:
            raise DatasetError(f"{root} holds a dataset of another kind or generator config; use another --out")
    else:
        meta = {
            "kind": KIND,
            "format_version": FORMAT_VERSION,
            "generator": generator,
            "seed_ranges": {k: [v, v + SEED_RANGE_SIZE] for k, v in SEED_BASES.items()},
            "keys": KEYS,
            "splits": {},
        }
        root.mkdir(parents=True, exist_ok=True)
        write_json_atomic(meta_path, meta)
    base = SEED_BASES[split] + seed_offset
    jobs = []
    paths = []
    for i in range(n):
        seed = base + i
        path = instance_path(root, split, seed)
        paths.append(path)
        if not path.exists():
            # the index inside the split (not the seed offset) sets the type and label, so any --seed
            # offset still gives balanced types and labels
            jobs.append((seed, i, split, str(path), cfg))
    (root / split).mkdir(parents=True, exist_ok=True)
    (root / split / DONE_MARKER).unlink(missing_ok=True)
    t0 = time.perf_counter()
    bar = tqdm(total=n, initial=n - len(jobs), desc=f"{KIND}/{split}", unit="inst", disable=not progress)
    try:
        if workers == 1 or len(jobs) <= 1:
            _one_thread()
            for job in jobs:
                _work(job)
                bar.update(1)
        else:
            with mp.get_context("spawn").Pool(workers, initializer=_one_thread) as pool:
                for _ in pool.imap_unordered(_work, jobs, chunksize=8):
                    bar.update(1)
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    meta = json.loads(meta_path.read_text())
    entry = meta["splits"].get(split, {"runs": []})
    complete = all(p.exists() for p in paths)
    entry.update(first_seed=base, count=n, complete=complete, scenarios=list(split_scenarios(split)))
    if jobs:
        entry["runs"].append({"generated": len(jobs), "wall_s": round(wall, 2), "workers": workers})
    meta["splits"][split] = entry
    write_json_atomic(meta_path, meta)
    if complete:
        (root / split / DONE_MARKER).write_text(f"{n} files, seeds {base}..{base + n - 1}\n")
    return entry


@dataclass
class ToolsSplit:
    """A whole split in memory (arrays stacked over instances; kit_* only for the test split)."""

    arrays: dict[str, np.ndarray]

    def __len__(self) -> int:
        return len(self.arrays["label"])

    def tasks(self) -> list[Task]:
        return [Task.from_vector(str(s), v) for s, v in zip(self.arrays["scenario"], self.arrays["task"])]


def load_split(root: Path, split: str, limit: int | None = None) -> ToolsSplit:
    """Read every instance of a split (sorted by seed); ``limit`` keeps the first ones."""
    d = Path(root) / split
    files = sorted(d.glob(f"{PREFIX}_*.npz"))
    if not files:
        raise DatasetError(f"{d} holds no {KIND} instances (generate them with `workcell dataset generate tools`)")
    if limit is not None:
        files = files[:limit]
    rows: dict[str, list[np.ndarray]] = {}
    for f in files:
        try:
            with np.load(f) as z:
                for k in z.files:
                    rows.setdefault(k, []).append(z[k])
        except (OSError, ValueError) as exc:
            raise DatasetError(f"{f} is unreadable: {exc}") from exc
    lengths = {k: len(v) for k, v in rows.items()}
    if len(set(lengths.values())) != 1:
        raise DatasetError(f"{d}: instances differ in their keys ({lengths})")
    return ToolsSplit({k: np.stack(v) for k, v in rows.items()})


__all__ = [
    "KEYS",
    "KIND",
    "STICK",
    "HOOK",
    "ToolsDataConfig",
    "ToolsSplit",
    "generate_split",
    "load_split",
    "make_instance",
]
