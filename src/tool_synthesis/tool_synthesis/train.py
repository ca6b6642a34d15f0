"""Train the tool-synthesis model in both setups of thesis 3.4.1.

    workcell train tool_synthesis --config cpu --data data/tools --out runs/tool_synthesis_cpu [--resume]

Stages, each ending after its steps or its time budget (``TrainConfig``):
1. ``recon``: the 3D reconstruction model (psi, psi') on the tool images alone (eq. 3.2);
2. ``driven``: from stage 1, the predictor (phi, sigma) trained jointly with the tool model (eq. 3.4:
   L_recon + L_task; the task gradient reaches psi): the *task-driven* model;
3. ``unaware``: from stage 1, the predictor on the frozen tool model: the *task-unaware* model;
4. ``driven_imagined``, 5. ``unaware_imagined``: each predictor goes on training, its tool model frozen,
   on the latents imagination reaches, labelled by the trial on their decoded meshes (``TrainConfig``).
   Activation maximisation leaves the encoder's latents; without these stages sigma is sure of latents
   whose meshes fail the trial.

Stages 2 and 3 keep the weights with the lowest validation task loss (thesis 3.4.1); stages 4 and 5
their last weights, which are the shipped predictors. ``OUT/last.pt``
holds everything needed to resume (written every ``ckpt_every_s`` and at each stage's end);
``OUT/model.pt`` holds both trained setups once stage 2 has ended (stage 3 adds its model), with
``OUT/config.json`` and ``OUT/train_log.jsonl`` (one line per logged step and per validation).
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from tool_synthesis.checkpoint import save_model
from tool_synthesis.config import ToolSynthConfig, apply_overrides, preset
from tool_synthesis.dataset import ToolsSplit, load_split
from tool_synthesis.feasibility import check
from tool_synthesis.geometry import Mesh
from tool_synthesis.imagine import imagine_latents
from tool_synthesis.model import ToolSynthesisModel, reconstruction_loss
from tool_synthesis.render import OrthoCamera, camera_matrices
from workcell.errors import CheckpointError, ConfigError, DatasetError

STAGES = ("recon", "driven", "unaware", "driven_imagined", "unaware_imagined")
IMAGINED = {"driven_imagined": "driven", "unaware_imagined": "unaware"}  # stage -> the model it goes on with


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", default="cpu", help="preset: cpu | gpu | test (default cpu)")
    p.add_argument("--data", type=Path, required=True, help="tools dataset directory (with train/ and val/)")
    p.add_argument("--out", type=Path, required=True, help="run directory (last.pt, model.pt, config.json, log)")
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: the preset's)")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="override a config field (JSON value), e.g. --set train.recon_budget_s=600",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")


# --- data -------------------------------------------------------------------------------------------
@dataclass
class Tensors:
    """A split as tensors: images stay uint8 until a batch is drawn."""

    task: torch.Tensor  # (N, 3, R, R) uint8
    rgb: torch.Tensor  # (N, 2, 3, r, r) uint8
    sil: torch.Tensor  # (N, 2, r, r) uint8
    axes: torch.Tensor  # (N, 2, 3, 3)
    centers: torch.Tensor  # (N, 2, 3)
    label: torch.Tensor  # (N,) long

    def __len__(self) -> int:
        return len(self.label)


def to_tensors(split: ToolsSplit) -> Tensors:
    a = split.arrays
    n = len(split)
    cams = [OrthoCamera.from_vector(v) for v in a["cameras"].reshape(-1, 6)]
    axes, centers = camera_matrices(cams)
    return Tensors(
        task=torch.from_numpy(a["task_image"]).permute(0, 3, 1, 2).contiguous(),
        rgb=torch.from_numpy(a["tool_rgb"]).permute(0, 1, 4, 2, 3).contiguous(),
        sil=torch.from_numpy(a["tool_sil"]),
        axes=axes.reshape(n, 2, 3, 3),
        centers=centers.reshape(n, 2, 3),
        label=torch.from_numpy(a["label"].astype(np.int64)),
    )


def tool_input(rgb: torch.Tensor, sil: torch.Tensor) -> torch.Tensor:
    """(B, 3, r, r) + (B, r, r) uint8 -> (B, 4, r, r) float in [0, 1]: psi's input."""
    return torch.cat([rgb.float(), sil[:, None].float()], 1) / 255.0


def task_input(task: torch.Tensor) -> torch.Tensor:
    return task.float() / 255.0


@dataclass
class Batch:
    task: torch.Tensor
    tool: torch.Tensor
    axes: torch.Tensor  # (B, N, 3, 3) views compared, the other view first
    centers: torch.Tensor
    sil: torch.Tensor  # (B, N, r, r) in [0, 1]
    label: torch.Tensor
    view: torch.Tensor  # (B,) the input view


def make_batch(t: Tensors, idx: torch.Tensor, view: torch.Tensor, sil_views: int) -> Batch:
    other = 1 - view
    order = torch.stack([other, view], 1)[:, :sil_views]  # (B, N)
    ar = idx[:, None].expand_as(order)
    return Batch(
        task=task_input(t.task[idx]),
        tool=tool_input(t.rgb[idx, view], t.sil[idx, view]),
        axes=t.axes[ar, order],
        centers=t.centers[ar, order],
        sil=t.sil[ar, order].float() / 255.0,
        label=t.label[idx],
        view=view,
    )


# --- one training step per stage --------------------------------------------------------------------
def noisy(z: torch.Tensor, cfg: ToolSynthConfig) -> torch.Tensor:
    """z_T with the training noise (LossConfig.latent_noise)."""
    return z + cfg.loss.latent_noise * torch.randn_like(z) if cfg.loss.latent_noise > 0 else z


def recon_step(model: ToolSynthesisModel, b: Batch, cfg: ToolSynthConfig) -> tuple[torch.Tensor, dict]:
    z = noisy(model.encode_tool(b.tool), cfg)
    verts = model.decode(z)
    return reconstruction_loss(model, verts, b.axes, b.centers, b.sil, cfg.loss)


def driven_step(model: ToolSynthesisModel, b: Batch, cfg: ToolSynthConfig) -> tuple[torch.Tensor, dict]:
    z = noisy(model.encode_tool(b.tool), cfg)
    l_rec, info = reconstruction_loss(model, model.decode(z), b.axes, b.centers, b.sil, cfg.loss)
    l_task = F.cross_entropy(model.logits(model.encode_task(b.task), z), b.label)
    info["task"] = float(l_task.detach())
    return l_rec + cfg.loss.w_task * l_task, info


def unaware_step(model: ToolSynthesisModel, b: Batch, cfg: ToolSynthConfig) -> tuple[torch.Tensor, dict]:
    with torch.no_grad():
        z = noisy(model.encode_tool(b.tool), cfg)  # the frozen tool model (eval mode)
    l_task = F.cross_entropy(model.logits(model.encode_task(b.task), z), b.label)
    return l_task, {"task": float(l_task.detach())}


STEP = {"recon": recon_step, "driven": driven_step, "unaware": unaware_step}


def imagined_pool(
    model: ToolSynthesisModel, t: Tensors, tasks: list, cfg: ToolSynthConfig, gen: torch.Generator
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Training-task indices (P,), latents (P, D) and trial labels (P,) of imagined and random tools.

    ``pool_size`` tasks are imagined from the tool of another training instance for a step count drawn
    from [pool_steps_min, pool_steps_max]; ``pool_random`` tasks get a latent drawn from the cube. Every
    latent is decoded and its mesh judged by the trial on its task."""
    tc = cfg.train
    n_im, n = tc.pool_size, tc.pool_size + tc.pool_random
    idx = torch.randint(0, len(t), (n,), generator=gen)
    start = torch.randint(0, len(t), (n_im,), generator=gen)
    view = torch.randint(0, 2, (n_im,), generator=gen)
    steps = int(torch.randint(tc.pool_steps_min, tc.pool_steps_max + 1, (1,), generator=gen))
    was = model.training
    model.eval()
    with torch.no_grad():
        zg = model.encode_task(task_input(t.task[idx[:n_im]]))
        z0 = model.encode_tool(tool_input(t.rgb[start, view], t.sil[start, view]))
    icfg = dataclasses.replace(cfg.imagine, max_steps=steps)
    z_im = imagine_latents(model, zg, z0, icfg).z
    z = torch.cat([z_im, torch.rand(tc.pool_random, z_im.shape[1], generator=gen) * 2 - 1])
    with torch.no_grad():
        verts = model.decode(z).double().numpy()
    model.train(was)
    faces = model.faces.numpy()
    label = torch.tensor([int(check(Mesh(verts[j], faces), tasks[int(i)]).success) for j, i in enumerate(idx)])
    return idx, z.detach(), label


def trainable(model: ToolSynthesisModel, stage: str) -> list[torch.nn.Parameter]:
    if stage == "recon":
        return list(model.psi.parameters()) + list(model.decoder.parameters())
    if stage == "driven":
        return list(model.parameters())
    return list(model.phi.parameters()) + list(model.sigma.parameters())


@torch.no_grad()
def validate(model: ToolSynthesisModel, t: Tensors, cfg: ToolSynthConfig, with_task: bool) -> dict[str, float]:
    """Mean task loss, accuracy and silhouette loss over the validation instances (input view 0)."""
    was = model.training
    model.eval()
    losses, correct, sils, n = 0.0, 0, 0.0, len(t)
    for start in range(0, n, 64):
        idx = torch.arange(start, min(n, start + 64))
        b = make_batch(t, idx, torch.zeros_like(idx), 1)
        z = model.encode_tool(b.tool)
        _, info = reconstruction_loss(model, model.decode(z), b.axes, b.centers, b.sil, cfg.loss)
        sils += info["sil"] * len(idx)
        if with_task:
            logits = model.logits(model.encode_task(b.task), z)
            losses += float(F.cross_entropy(logits, b.label, reduction="sum"))
            correct += int((logits.argmax(1) == b.label).sum())
    model.train(was)
    out = {"val_sil": sils / n}
    if with_task:
        out.update(val_task=losses / n, val_acc=correct / n)
    return out


# --- driver -----------------------------------------------------------------------------------------
class Trainer:
    """Runs the stages, checkpoints, resumes."""

    def __init__(self, cfg: ToolSynthConfig, data: Path, out: Path, quiet: bool = False) -> None:
        self.cfg, self.out, self.quiet = cfg, Path(out), quiet
        tr = load_split(data, "train", cfg.train.train_instances or None)
        va = load_split(data, "val", cfg.train.val_instances)
        for name, s in (("train", tr), ("val", va)):
            res = s.arrays["task_image"].shape[1], s.arrays["tool_rgb"].shape[2]
            if res != (cfg.model.task_res, cfg.model.tool_res):
                raise DatasetError(
                    f"{data}/{name}: images are {res}, the preset wants "
                    f"{(cfg.model.task_res, cfg.model.tool_res)} (task, tool)"
                )
        self.train_t, self.val_t = to_tensors(tr), to_tensors(va)
        self.train_tasks = tr.tasks()
        self.pool: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None
        torch.manual_seed(cfg.train.seed)
        self.rng = torch.Generator().manual_seed(cfg.train.seed)
        self.models: dict[str, ToolSynthesisModel] = {"recon": ToolSynthesisModel(cfg.model)}
        self.state = {"stage": "recon", "step": 0, "elapsed": {s: 0.0 for s in STAGES}, "best": {}, "done": []}
        self.best_states: dict[str, dict] = {}
        self.opt: torch.optim.Optimizer | None = None

    # -- checkpoints --
    def _save_last(self) -> None:
        self.out.mkdir(parents=True, exist_ok=True)
        blob = {
            "config": self.cfg.to_dict(),
            "state": self.state,
            "models": {k: m.state_dict() for k, m in self.models.items()},
            "best_states": self.best_states,
            "opt": self.opt.state_dict() if self.opt is not None else None,
            "rng": self.rng.get_state(),
            "torch_rng": torch.get_rng_state(),
        }
        tmp = self.out / "last.pt.tmp"
        torch.save(blob, tmp)
        tmp.replace(self.out / "last.pt")

    def resume(self) -> None:
        path = self.out / "last.pt"
        if not path.exists():
            raise CheckpointError(f"--resume: {path} does not exist")
        blob = torch.load(path, map_location="cpu", weights_only=True)
        if blob["config"] != self.cfg.to_dict():
            raise CheckpointError(f"{path} was trained with another config; resume with the same --config/--set")
        self.state = blob["state"]
        self.best_states = blob["best_states"]
        self.models = {}
        for k, sd in blob["models"].items():
            self.models[k] = ToolSynthesisModel(self.cfg.model)
            self.models[k].load_state_dict(sd)
        if self.state["stage"] is None:
            return
        self._begin_stage(self.state["stage"], fresh=self.state["stage"] not in self.models)
        if blob["opt"] is not None and self.opt is not None:
            self.opt.load_state_dict(blob["opt"])
        self.rng.set_state(blob["rng"])
        torch.set_rng_state(blob["torch_rng"])

    def _write_model(self) -> None:
        setups = {}
        for name, key in (("task_driven", "driven"), ("task_unaware", "unaware")):
            for k in (f"{key}_imagined", key):
                if k in self.state["done"]:
                    setups[name] = self.best_states[k]
                    break
        if setups:
            save_model(self.out / "model.pt", self.cfg, setups, {"train": self.state})
            (self.out / "config.json").write_text(json.dumps(self.cfg.to_dict(), indent=2) + "\n")

    def _log(self, row: dict) -> None:
        self.out.mkdir(parents=True, exist_ok=True)
        with open(self.out / "train_log.jsonl", "a") as f:
            f.write(json.dumps(row) + "\n")

    # -- stages --
    def _begin_stage(self, stage: str, fresh: bool) -> None:
        if fresh and stage in ("driven", "unaware"):
            self.models[stage] = copy.deepcopy(self.models["recon"])
        if fresh and stage in IMAGINED:  # the predictor the stage goes on with: its stage's shipped weights
            self.models[stage] = copy.deepcopy(self.models[IMAGINED[stage]])
            self.models[stage].load_state_dict(self.best_states[IMAGINED[stage]])
        self.pool = None
        model = self.models[stage]
        model.train()
        if stage == "unaware" or stage in IMAGINED:
            model.psi.eval()
            model.decoder.eval()
            for p in list(model.psi.parameters()) + list(model.decoder.parameters()):
                p.requires_grad_(False)
        self.opt = torch.optim.Adam(trainable(model, stage), lr=self.cfg.train.lr)

    def _limits(self, stage: str) -> tuple[int, float]:
        t = self.cfg.train
        return {
            "recon": (t.recon_steps, t.recon_budget_s),
            "driven": (t.driven_steps, t.driven_budget_s),
            "unaware": (t.unaware_steps, t.unaware_budget_s),
            "driven_imagined": (t.imagined_steps, t.imagined_budget_s),
            "unaware_imagined": (t.imagined_steps, t.imagined_budget_s),
        }[stage]

    def run(self) -> None:
        if self.opt is None and self.state["stage"] is not None:
            self._begin_stage(self.state["stage"], fresh=True)
        while self.state["stage"] is not None:
            self._run_stage(self.state["stage"])
            self.state["done"].append(self.state["stage"])
            i = STAGES.index(self.state["stage"])
            nxt = STAGES[i + 1] if i + 1 < len(STAGES) else None
            self._write_model()
            self.state["stage"], self.state["step"] = nxt, 0
            if nxt is not None:
                self._begin_stage(nxt, fresh=True)
            self._save_last()

    def _run_stage(self, stage: str) -> None:
        cfg = self.cfg
        model = self.models[stage]
        steps, budget = self._limits(stage)
        step_fn = STEP.get(stage)
        n = len(self.train_t)
        last_ckpt = time.monotonic()
        bar = tqdm(total=steps, initial=self.state["step"], desc=stage, disable=self.quiet)
        t_stage = time.monotonic() - self.state["elapsed"][stage]
        while self.state["step"] < steps and self.state["elapsed"][stage] < budget:
            idx = torch.randint(0, n, (cfg.train.batch_size,), generator=self.rng)
            view = torch.randint(0, 2, (cfg.train.batch_size,), generator=self.rng)
            b = make_batch(self.train_t, idx, view, cfg.loss.sil_views)
            if stage in IMAGINED:
                loss, info = self._imagined_step(model, b)
            else:
                loss, info = step_fn(model, b, cfg)
            self.opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(trainable(model, stage), cfg.train.grad_clip)
            self.opt.step()
            self.state["step"] += 1
            self.state["elapsed"][stage] = time.monotonic() - t_stage
            bar.update(1)
            step = self.state["step"]
            if step % 50 == 0:
                self._log(
                    {
                        "stage": stage,
                        "step": step,
                        "t": round(self.state["elapsed"][stage], 1),
                        "loss": float(loss.detach()),
                        **info,
                    }
                )
                bar.set_postfix({k: f"{v:.3f}" for k, v in info.items()})
            if step % cfg.train.val_every == 0 or step >= steps or self.state["elapsed"][stage] >= budget:
                self._validate(stage, model, step)
            if time.monotonic() - last_ckpt > cfg.train.ckpt_every_s:
                self._save_last()
                last_ckpt = time.monotonic()
        bar.close()
        if stage not in self.best_states:  # no validation ran (zero steps)
            self.best_states[stage] = copy.deepcopy(model.state_dict())

    def _imagined_step(self, model: ToolSynthesisModel, b: Batch) -> tuple[torch.Tensor, dict]:
        """The task loss on the dataset's tools plus w_imagined times the loss on the imagined pool."""
        tc = self.cfg.train
        if self.pool is None or self.state["step"] % tc.pool_every == 0:
            fresh = imagined_pool(model, self.train_t, self.train_tasks, self.cfg, self.rng)
            self.pool = (  # the newest pool_max latents
                fresh
                if self.pool is None
                else tuple(torch.cat([o, w])[-tc.pool_max :] for o, w in zip(self.pool, fresh))
            )  # type: ignore[assignment]
            model.psi.eval()  # imagined_pool() restored train mode: the tool model stays frozen
            model.decoder.eval()
            self._log(
                {
                    "stage": self.state["stage"],
                    "step": self.state["step"],
                    "pool": len(self.pool[2]),
                    "pool_pass": float(self.pool[2].float().mean()),
                    "new_pass": float(fresh[2].float().mean()),
                }
            )
        l_task, info = unaware_step(model, b, self.cfg)
        idx_all, z_all, label_all = self.pool
        pick = torch.randint(0, len(label_all), (tc.batch_size,), generator=self.rng)
        zg = model.encode_task(task_input(self.train_t.task[idx_all[pick]]))
        l_im = F.cross_entropy(model.logits(zg, z_all[pick]), label_all[pick])
        info["imagined"] = float(l_im.detach())
        return l_task + tc.w_imagined * l_im, info

    def _validate(self, stage: str, model: ToolSynthesisModel, step: int) -> None:
        v = validate(model, self.val_t, self.cfg, with_task=stage != "recon")
        if stage == "unaware" or stage in IMAGINED:  # validate() restored train mode: the tool model stays frozen
            model.psi.eval()
            model.decoder.eval()
        key = "val_task" if stage != "recon" else "val_sil"
        self._log({"stage": stage, "step": step, "t": round(self.state["elapsed"][stage], 1), **v})
        best = self.state["best"].get(stage)
        if best is None or v[key] < best[key]:
            self.state["best"][stage] = {"step": step, **v}
            self.best_states[stage] = copy.deepcopy(model.state_dict())
        if stage == "recon" or stage in IMAGINED:  # these stages ship their latest weights
            self.best_states[stage] = copy.deepcopy(model.state_dict())


def train(cfg: ToolSynthConfig, data: Path, out: Path, resume: bool = False, quiet: bool = False) -> Path:
    """Run (or resume) all stages; returns OUT/model.pt."""
    torch.set_num_threads(cfg.train.threads)
    t = Trainer(cfg, data, out, quiet)
    if resume:
        t.resume()
    elif (Path(out) / "last.pt").exists():
        raise CheckpointError(f"{out}/last.pt exists: pass --resume to continue, or use another --out")
    else:
        (Path(out) / "train_log.jsonl").unlink(missing_ok=True)
    t.run()
    return Path(out) / "model.pt"


def _parse_set(items: list[str]) -> dict:
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise ConfigError(f"--set expects SECTION.KEY=VALUE, got {item!r}")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


def run(args: argparse.Namespace) -> int:
    cfg = apply_overrides(preset(args.config), _parse_set(args.set))
    if args.threads is not None:
        cfg = apply_overrides(cfg, {"train.threads": args.threads})
    path = train(cfg, args.data, args.out, resume=args.resume, quiet=args.quiet)
    print(f"{path}: task-driven and task-unaware models ({cfg.preset} preset)")
    return 0
