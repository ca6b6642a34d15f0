"""The APEX perception pipeline: RGBDFrame in, SceneEstimate out, recurrent state kept between calls.

``make_apex(checkpoint=..., **options)`` is registered as pipeline "apex" in workcell.pipelines; ``options`` are
the inference fields of the checkpoint's config (apex_tracker.config.INFERENCE_FIELDS), applied on top of it.
The colour image is resized to the model's resolution (area averaging), APEX runs one recurrent step, and the
argmax instance mask (at the model's resolution, or at ``readout_size`` when the config sets it; apex_tracker.readout)
is resized back (nearest) to the input size. Labels in the mask are track ids (stable over time, until
``reset()``); the robot arm, when APEX segments it, appears as one or more tracks like any object (APEX does not
know which component is the arm). With ``merge_colour`` set (the shipped model sets it), touching segments of one
colour are published as one, under the id the group had in the previous frame (``merge_keep_id``) or else the
older track id, and that detection's box covers the merged pixels; with ``merge_carry_id`` a group keeps
publishing its id after the track that owned it has left (the detection's latent is then its representative
track's z_what). The model alone, as the thesis reads it: ``readout="masks", readout_size=0, merge_colour=0``.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as Fn

from apex_tracker.checkpoint import load_model
from apex_tracker.config import INFERENCE_FIELDS, with_options
from apex_tracker.ids import component_values
from apex_tracker.model import Apex, ApexState, box_to_pixels
from apex_tracker.readout import read_labels_published
from workcell.errors import ConfigError, InputError
from workcell.numerics import autocast
from workcell.paths import REPO_ROOT, package_share  # noqa: F401 - REPO_ROOT re-exported for apex_tracker.bench
from workcell.records import ObjectEstimate, RGBDFrame, SceneEstimate


def default_checkpoint() -> Path:
    """The shipped model: share/apex_tracker/models/apex_cpu/model.pt, found through the ament index."""
    return package_share("apex_tracker") / "models" / "apex_cpu" / "model.pt"


def __getattr__(name: str) -> Path:
    if name == "DEFAULT_CHECKPOINT":  # looked up when first used, not at import
        return default_checkpoint()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


MAX_LABEL = 65534  # uint16 labels; 65535 means "unlabeled" in vision_msgs


class ApexPipeline:
    """Stateful APEX inference. ``process`` is not thread-safe: one caller at a time."""

    name = "apex"

    def __init__(self, model: Apex, threads: int | None = None) -> None:
        self.model = model.eval()
        self.cfg = model.cfg
        if threads is not None:
            torch.set_num_threads(threads)
        self.state: ApexState | None = None
        # the previous frame's {track id: published id} (merge_keep_id, merge_carry_id)
        self.published: list[dict[int, int]] | None = None
        self.frames_since_reset = 0

    def configure(self, **options: object) -> None:
        """Apply inference options (apex_tracker.config.INFERENCE_FIELDS, e.g. ``merge_colour=0``) on top of the
        model's config; ConfigError for any other key or a bad value, and nothing changes then. A new
        ``max_objects`` resizes the recurrent state, so the tracks restart."""
        cfg = with_options(self.cfg, options)
        restart = cfg.max_objects != self.cfg.max_objects
        self.model.cfg = self.cfg = cfg
        if restart:
            self.reset()

    def reset(self) -> None:
        """Forget all tracks and the recurrent state (a new scene starts)."""
        self.state = None
        self.published = None
        self.frames_since_reset = 0

    def _to_tensor(self, rgb: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """(H, W, 3) uint8 -> (the model's input (1, 3, S, S), the frame at its own size (1, 3, H, W)), in [0, 1]."""
        if not isinstance(rgb, np.ndarray) or rgb.ndim != 3 or rgb.shape[2] != 3:
            raise InputError(f"APEX needs an (H, W, 3) colour image, got {getattr(rgb, 'shape', type(rgb))}")
        if rgb.dtype != np.uint8:
            raise InputError(f"APEX needs a uint8 colour image, got {rgb.dtype}")
        if min(rgb.shape[:2]) < 8:
            raise InputError(f"colour image {rgb.shape[1]}x{rgb.shape[0]} is too small")
        full = torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1)[None].float() / 255.0
        S = self.cfg.image_size
        x = Fn.interpolate(full, size=(S, S), mode="area") if full.shape[-2:] != (S, S) else full
        return x, full

    @torch.no_grad()
    def process(self, frame: RGBDFrame) -> SceneEstimate:
        t0 = time.perf_counter()
        H, W = frame.rgb.shape[:2] if isinstance(frame.rgb, np.ndarray) and frame.rgb.ndim == 3 else (0, 0)
        x, full = self._to_tensor(frame.rgb)
        if self.state is None:
            self.state = self.model.init_state(1)
        t1 = time.perf_counter()
        with autocast(self.cfg.bf16, "cpu"):
            out, self.state = self.model.step(x, self.state, sample=False, need_loss=False)
        t2 = time.perf_counter()
        # (1, S, S) each, S the model's size or readout_size
        comp, track, self.published = read_labels_published(out, self.cfg, full, self.published)
        lab = track[0].numpy()
        label_of = component_values(comp[0], track[0], out.ids.shape[1] + 1).numpy()  # component -> its published id
        S = lab.shape[0]
        ys = (np.arange(H) * S // H).astype(int)
        xs = (np.arange(W) * S // W).astype(int)
        mask = np.minimum(lab[ys][:, xs], MAX_LABEL).astype(np.uint16)  # (H, W)
        ids = out.ids[0].numpy()
        boxes = box_to_pixels(out.box[0].float(), W, H).numpy()  # (K1, 4)
        z_what = out.z_what[0].float().numpy()
        prob = out.pres_prob[0].float().numpy()
        present_labels = set(np.unique(mask).tolist()) - {0}
        objects = []
        for k in np.argsort(ids):
            tid = int(label_of[k + 1])  # the track's own id, or the id its merged group carries (merge_carry_id)
            if ids[k] <= 0 or tid <= 0 or min(tid, MAX_LABEL) not in present_labels:
                continue
            if self.cfg.merge_colour > 0:  # a merged segment (ids.merge_segments): its box covers its pixels too
                boxes[k] = _cover(boxes[k], mask == min(tid, MAX_LABEL))
            objects.append(
                ObjectEstimate(
                    id=str(tid),
                    mask_id=min(tid, MAX_LABEL),
                    score=float(prob[k]),
                    latent=z_what[k].astype(np.float32).copy(),
                    bbox2d=tuple(float(v) for v in boxes[k]),
                )
            )
        self.frames_since_reset += 1
        t3 = time.perf_counter()
        return SceneEstimate(
            stamp_ns=int(frame.stamp_ns),
            instance_mask=mask,
            objects=objects,
            timings={"preprocess": t1 - t0, "model": t2 - t1, "postprocess": t3 - t2, "total": t3 - t0},
        )


def _cover(box: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """The smallest (cx, cy, w, h) pixel box holding ``box`` and the pixels of ``seg`` (H, W) bool."""
    ys, xs = np.nonzero(seg)
    x0, y0 = min(box[0] - box[2] / 2, xs.min()), min(box[1] - box[3] / 2, ys.min())
    x1, y1 = max(box[0] + box[2] / 2, xs.max() + 1), max(box[1] + box[3] / 2, ys.max() + 1)
    return np.array([(x0 + x1) / 2, (y0 + y1) / 2, x1 - x0, y1 - y0], dtype=box.dtype)


OPTIONS = ("checkpoint", "threads", *INFERENCE_FIELDS)  # what make_apex takes


def make_apex(checkpoint: str | Path | None = None, threads: int | None = None, **options: object) -> ApexPipeline:
    """The registered factory: load ``checkpoint`` (default: the shipped models/apex_cpu/model.pt) and apply the
    inference ``options`` (INFERENCE_FIELDS, e.g. ``readout="masks"``, ``merge_colour=0``) on top of its config.
    Any other option is refused (ConfigError naming the valid ones)."""
    unknown = sorted(set(options) - set(INFERENCE_FIELDS))
    if unknown:
        raise ConfigError(f"unknown apex option{'s' if len(unknown) > 1 else ''} {', '.join(map(repr, unknown))}; "
                          f"valid: {', '.join(OPTIONS)}")
    pipeline = ApexPipeline(load_model(checkpoint or default_checkpoint()), threads=threads)
    pipeline.configure(**options)
    return pipeline
