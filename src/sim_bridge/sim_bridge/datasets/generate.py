"""Generation driver: seeds -> worker processes (each owns one Workcell) -> atomic .npz files.

Resumable: files already on disk are skipped, each file is written atomically, and ``meta.json``
records for every split how many scenes were generated in which time with how many workers (the
figures ``workcell bench dataset`` reports). A split gets its ``DONE`` marker when all its files exist.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import platform
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from sim_bridge.datasets.kinds import KINDS, kind_config
from workcell.datasets.format import (
    DONE_MARKER,
    FORMAT_VERSION,
    META_FILE,
    SEED_BASES,
    SEED_RANGE_SIZE,
    read_meta,
    scene_path,
    write_json_atomic,
    write_npz_atomic,
)
from workcell.errors import DatasetError


@dataclass
class GenerateRequest:
    """One generation job.

    kind: a name of sim_bridge.datasets.kinds.KINDS.
    out: dataset directory. split: train | val | test (seed ranges in format.SEED_BASES).
    n_scenes: scenes (videos) in this split. seed_offset: first seed = split base + offset.
    workers: processes, each with its own Workcell. heldout: use the sim's held-out objects and
    the held-out seed range (the split is then named by ``split``, normally ``test``).
    overrides: generator config fields to change (e.g. resolution).
    """

    kind: str
    out: Path
    split: str
    n_scenes: int
    seed_offset: int = 0
    workers: int = 2
    heldout: bool = False
    overrides: dict[str, Any] | None = None
    progress: bool = True


RECYCLE_TASKS = 40  # chunks of 4 scenes a worker process does before it is replaced

# --- worker side -----------------------------------------------------------------------------
_STATE: dict[str, Any] = {}


def _init_worker(kind: str, cfg: Any) -> None:
    from sim_bridge.core import SimConfig

    wc = KINDS[kind].new_workcell(SimConfig(seed=0, **KINDS[kind].sim_options(cfg)))
    wc.__enter__()
    _STATE.update(kind=kind, cfg=cfg, wc=wc)


def _close_worker() -> None:
    wc = _STATE.pop("wc", None)
    if wc is not None:
        wc.__exit__(None, None, None)


def _work(job: tuple[int, str, str]) -> tuple[int, float, int, float]:
    """(seed, wall seconds, bytes, CPU seconds of this process incl. its render threads)."""
    seed, path, object_set = job
    t0, c0 = time.perf_counter(), time.process_time()
    arrays = KINDS[_STATE["kind"]].make(_STATE["wc"], seed, _STATE["cfg"], object_set)
    size = write_npz_atomic(Path(path), arrays)
    return seed, time.perf_counter() - t0, size, time.process_time() - c0


# --- driver ----------------------------------------------------------------------------------
def _code_version() -> dict[str, Any]:
    """Git commit of the checkout and whether the simulator's sources differ from it (provenance; empty
    when the simulator is not run from a git checkout, e.g. installed with colcon)."""
    import subprocess

    sim = Path(__file__).resolve().parents[1]  # the sim_bridge Python package
    try:
        head = subprocess.run(["git", "-C", str(sim), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10)
        if head.returncode != 0:
            return {}
        dirty = subprocess.run(
            ["git", "-C", str(sim), "status", "--porcelain", "--", "."],
            capture_output=True,
            text=True,
            timeout=10,
        )
        return {"git_head": head.stdout.strip(), "sim_sources_modified": bool(dirty.stdout.strip())}
    except (OSError, subprocess.SubprocessError):
        return {}


def _meta_for(req: GenerateRequest, cfg: Any) -> dict[str, Any]:
    spec = KINDS[req.kind]
    object_set = "heldout" if req.heldout else "train"
    return {
        "kind": req.kind,
        "format_version": FORMAT_VERSION,
        "object_set": object_set,
        "generator": asdict(cfg),
        "catalogue": spec.catalogue(object_set),
        "seed_ranges": {k: [v, v + SEED_RANGE_SIZE] for k, v in SEED_BASES.items()},
        "splits": {},
        "code": _code_version(),
    }


def generate(req: GenerateRequest) -> dict[str, Any]:
    """Generate (or complete) one split; returns the split's entry of meta.json."""
    if req.kind not in KINDS:
        raise DatasetError(f"unknown dataset kind {req.kind!r}; known: {', '.join(sorted(KINDS))}")
    if req.split not in ("train", "val", "test"):
        raise DatasetError(f"split must be train, val or test, got {req.split!r}")
    if req.n_scenes < 1 or req.workers < 1:
        raise DatasetError("--scenes and --workers must be at least 1")
    if req.heldout and req.split != "test":
        raise DatasetError("held-out datasets have only a test split")
    cfg = kind_config(req.kind, req.overrides or {})
    base = SEED_BASES["heldout" if req.heldout else req.split]
    if req.seed_offset < 0 or req.seed_offset + req.n_scenes > SEED_RANGE_SIZE:
        raise DatasetError(f"seeds {req.seed_offset}..{req.seed_offset + req.n_scenes} leave the split's range")
    root = Path(req.out)
    fresh = _meta_for(req, cfg)
    if (root / META_FILE).exists():
        meta = read_meta(root)
        fresh_json = json.loads(json.dumps(fresh, default=str))
        for key in ("kind", "object_set", "generator"):
            if meta.get(key) != fresh_json[key]:
                raise DatasetError(
                    f"{root} holds a dataset with another {key} ({meta.get(key)!r} != {fresh[key]!r}); "
                    "use another --out"
                )
    else:
        meta = fresh
        root.mkdir(parents=True, exist_ok=True)
        write_json_atomic(root / META_FILE, meta)

    seeds = [base + req.seed_offset + i for i in range(req.n_scenes)]
    paths = {s: scene_path(root, req.split, req.kind, s) for s in seeds}
    todo = [s for s in seeds if not paths[s].exists()]
    (root / req.split).mkdir(parents=True, exist_ok=True)
    (root / req.split / DONE_MARKER).unlink(missing_ok=True)
    object_set = meta["object_set"]
    jobs = [(s, str(paths[s]), object_set) for s in todo]
    t0 = time.perf_counter()
    per_item: list[float] = []
    total_bytes = 0
    cpu_s = 0.0
    bar = tqdm(
        total=len(seeds),
        initial=len(seeds) - len(todo),
        desc=f"{req.kind}/{req.split}",
        unit="scene",
        disable=not req.progress,
    )
    try:
        if req.workers == 1 or len(jobs) <= 1:
            if jobs:
                _init_worker(req.kind, cfg)
            try:
                for job in jobs:
                    _, dt, size, cpu = _work(job)
                    per_item.append(dt)
                    cpu_s += cpu
                    total_bytes += size
                    bar.update(1)
            finally:
                _close_worker()
        else:
            ctx = mp.get_context("spawn")
            # workers are replaced every RECYCLE_TASKS chunks: the simulator's memory grows by a few MB
            # per reset (renderer textures), and a fresh process gives it back
            with ctx.Pool(
                req.workers, initializer=_init_worker, initargs=(req.kind, cfg), maxtasksperchild=RECYCLE_TASKS
            ) as pool:
                for _, dt, size, cpu in pool.imap_unordered(_work, jobs, chunksize=4):
                    per_item.append(dt)
                    cpu_s += cpu
                    total_bytes += size
                    bar.update(1)
    finally:
        bar.close()
    wall = time.perf_counter() - t0

    meta = read_meta(root)
    entry = meta["splits"].get(req.split, {"runs": []})
    complete = all(p.exists() for p in paths.values())
    entry.update(
        first_seed=seeds[0],
        count=len(seeds),
        complete=complete,
        bytes=sum(p.stat().st_size for p in paths.values() if p.exists()),
    )
    if jobs:
        entry["runs"].append(
            {
                "generated": len(jobs),
                "skipped": len(seeds) - len(jobs),
                "wall_s": round(wall, 2),
                "workers": req.workers,
                "mean_item_s": round(sum(per_item) / len(per_item), 4),
                "cpu_s": round(cpu_s, 2),
                "load_avg_end": [round(x, 2) for x in os.getloadavg()],
                "bytes": total_bytes,
                "host": platform.node(),
                "cpus": os.cpu_count(),
                "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            }
        )
    meta["splits"][req.split] = entry
    write_json_atomic(root / META_FILE, meta)
    if complete:
        (root / req.split / DONE_MARKER).write_text(f"{len(seeds)} files, seeds {seeds[0]}..{seeds[-1]}\n")
    return entry
