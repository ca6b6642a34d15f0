"""APEX configuration: one documented dataclass, its defaults the shipped model, and the named presets
(``cpu`` = the defaults, what ships; ``gpu``, ``test`` derived from it).

Symbols follow thesis ch. 4: K-1 foreground components (P propagated slots + D = G*G discovery
cells), mask-logit bound ``c`` (eq. 4.7), sigma_fg / sigma_bg of the SGMM (eq. 4.1).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import Any

from workcell.errors import ConfigError

ABLATIONS = ("none", "image_stn", "no_entropy", "scalor_norm", "gaussian", "gaussian_scalor_norm")
READOUTS = ("masks", "posterior")


@dataclass(frozen=True)
class ApexConfig:
    """Every tunable of APEX, in three parts: the network (fixed by the weights), the object filtering and the
    label readout (INFERENCE_FIELDS: they shape no tensor and may change at inference), and the training run.
    The defaults are the shipped model (models/apex_cpu/config.json, the ``cpu`` preset)."""

    # ===== the network =====================================================================================
    # --- input ---
    image_size: int = 64  # the model's square input resolution (data are resized to it); a power of two >= 32
    # --- feature extraction (DLA-style encoder over [x_t, x_t-1] + ConvLSTM) ---
    enc_channels: tuple[int, int, int] = (16, 32, 64)  # levels at H, H/2, H/4
    feat_channels: int = 32  # F: channels of the H/4 x W/4 feature map e_t
    # --- object slots ---
    grid: int = 4  # G: discovery cells per side (D = G*G)
    z_what_dim: int = 32
    z_bg_dim: int = 8
    rnn_hidden: int = 64
    feat_glimpse: int = 8  # side of the STN glimpse taken from e_t (or from x_t, image_stn ablation)
    obj_glimpse: int = 16  # side of the decoded object patch (rgb + mask logit)
    min_scale: float = 0.08  # box side as a fraction of the image side
    # largest box side (fraction of the image side); the thesis's 0.9 lets one box take several objects and the arm
    max_scale: float = 0.3
    max_shift: float = 0.25  # propagated box centre moves at most this (normalised [-1,1] units) per frame
    # --- generative model ---
    mask_c: float = 5.0  # c of eq. 4.7: mask logits in [-c, c]
    # initial bias of the decoder's mask output before c tanh(.) (eq. 4.7); negative: a newly present slot
    # starts with a faint mask (softplus(alpha) small) instead of taking ~60 % of every pixel in its box. 0 = the thesis
    mask_bias_init: float = -0.5
    sigma_fg: float = 0.1
    sigma_bg: float = 0.04
    pres_prior_disc: float = 0.01  # Bernoulli prior of a discovered object's presence (the thesis: 0.1)
    pres_prior_prop: float = 0.95  # Bernoulli prior that a present object stays present
    # residual propagation: a propagated object's z_what posterior mean is z_what_t-1 + delta and its box moves
    # by a delta, both from heads initialised to zero, so that an untrained propagation starts by repeating the
    # previous frame's object (the thesis's eq. 4.15 RNN posteriors, parameterised as residuals). False = the
    # shared what-head of discovery (the thesis)
    prop_residual: bool = True
    # propagated presence by mask mass alone: a carried object stays present (q(z_pres) = 1) until the
    # object filtering drops it for explaining fewer than filter_min_mass pixels, instead of a learned
    # q(z_pres | ...) from the presence RNN. False = learned (the thesis)
    prop_keep_by_mass: bool = True
    inclusive_kl: bool = True  # True: KL(p || q) for z_what / z_where as the thesis (sec. 4.3.4); see docs/apex.md
    ablation: str = "none"  # one of ABLATIONS (thesis Table 4.3)

    # ===== object filtering (training and inference; may change at inference) ==============================
    max_objects: int = 8  # P: propagated slots kept after filtering (sizes the recurrent state only, no weight)
    pres_threshold: float = 0.7  # a candidate is present when q(z_pres) exceeds this (the thesis: 0.5)
    # object filtering by mask mass: a candidate counts as present (track id, carried to the next frame) only if
    # its mask m_k exceeds 1/2 (the majority of the mixture weight) in at least this many pixels; the P carried
    # slots are the present ones with the most such pixels. 0 = by presence alone, the P most present carried
    filter_min_mass: float = 4.0

    # ===== label readout (inference only) ===================================================================
    # which per-pixel weights the published labels are the argmax of. "masks": the SGMM mixing weights m_k of
    # eq. 4.11-4.12 (the thesis's segmentation masks). "posterior": the SGMM's posterior responsibilities
    # r_k = m_k N(x; mu_k, sigma_k) / sum_j m_j N(x; mu_j, sigma_j) given the frame, so a pixel that a faint
    # component paints well and the background does not goes to the component (computes the background and the
    # object colours at inference too). Training is the same either way
    readout: str = "posterior"
    # with a posterior readout: the side of the square image the labels are read at (the input frame area-resized
    # to it; readout.labels_at), so label borders follow the frame's edges at that resolution instead of the
    # model's pixel grid. 0 = at image_size. The pushing data is 128x128
    readout_size: int = 128
    # with readout_size: at each pixel the label read at readout_size is chosen only among the labels that the
    # model-resolution readout gives within one model pixel (3x3) of it, so the sharper read moves label borders
    # but does not draw new regions (e.g. thin lines along sharp background edges, which the upsampled background
    # mean blurs). False: among all present components
    readout_local: bool = True
    # a post-process of the published labels (not in the thesis; apex_tracker.ids): two present foreground
    # segments that touch along at least merge_min_border pixel edges (4-neighbours, at the read resolution) and
    # whose mean colours in the frame (RGB in [0, 1], Euclidean) differ by at most merge_colour are published as
    # one segment under the older (smaller) track id; groups form by single linkage. 0 = off (the thesis's labels:
    # one segment per present component)
    merge_colour: float = 0.2
    merge_min_border: int = 4
    # with merge_colour: a merged segment keeps the id it was published under in the previous frame (when one of its
    # members' track ids was published then; the oldest such), instead of always its oldest member's, so its id does
    # not change when an older track joins it. Needs the previous frame's labels (read_video_labels, the pipeline)
    merge_keep_id: bool = True
    # with merge_colour: the members of a merged segment keep the id it was published under after the track that
    # owned that id has left: each present track remembers the id it was last published under and its group
    # publishes that id (the oldest such) while the id's own track is not present; without it the group takes a
    # member's own id and the published id changes. Needs the previous frame's labels, as merge_keep_id
    merge_carry_id: bool = True

    # ===== training =========================================================================================
    seed: int = 0
    batch_size: int = 4
    seq_len: int = 5  # training sub-sequence length (frames)
    lr: float = 4e-4
    iterations: int = 5000
    tau_start: float = 1.0  # Gumbel-Softmax temperature, annealed linearly ...
    tau_end: float = 0.5  # ... to this over ``tau_anneal`` iterations
    tau_anneal: int = 2000
    kl_weight: float = 1.0
    entropy_weight: float = 1.0
    # bf16 autocast for the convolutions (mask normalisation and likelihood stay fp32), in training and at
    # inference, where the device runs it natively (workcell.numerics)
    bf16: bool = True
    threads: int = 1
    val_every: int = 250  # iterations between validations
    val_videos: int = 20
    ckpt_minutes: float = 5.0

    @property
    def num_cells(self) -> int:
        return self.grid * self.grid

    @property
    def feat_size(self) -> int:
        return self.image_size // 4

    @property
    def image_stn(self) -> bool:
        return self.ablation == "image_stn"

    @property
    def use_entropy(self) -> bool:
        return self.ablation != "no_entropy"

    @property
    def scalor_norm(self) -> bool:
        return self.ablation in ("scalor_norm", "gaussian_scalor_norm")

    @property
    def gaussian_likelihood(self) -> bool:
        return self.ablation in ("gaussian", "gaussian_scalor_norm")

    def validate(self) -> ApexConfig:
        # the background encoder halves H down to 4x4 and its decoder doubles 4x4 up to H/4 (model.BackgroundVAE)
        if self.image_size < 32 or self.image_size & (self.image_size - 1):
            raise ConfigError(f"image_size must be a power of two >= 32, got {self.image_size}")
        if self.ablation not in ABLATIONS:
            raise ConfigError(f"unknown ablation {self.ablation!r}; known: {', '.join(ABLATIONS)}")
        if self.readout not in READOUTS:
            raise ConfigError(f"unknown readout {self.readout!r}; known: {', '.join(READOUTS)}")
        if self.readout != "masks" and self.gaussian_likelihood:
            raise ConfigError(f"readout {self.readout!r} needs the SGMM likelihood, not the {self.ablation} ablation "
                              "(read it with readout='masks', readout_size=0)")
        if self.readout_size and (self.readout_size < self.image_size or self.readout == "masks"):
            raise ConfigError(f"readout_size must be 0 or >= image_size ({self.image_size}) with a posterior readout, "
                              f"got {self.readout_size} with readout {self.readout!r}")
        if self.merge_colour < 0 or self.merge_min_border < 1:
            raise ConfigError(f"merge_colour must be >= 0 and merge_min_border >= 1, got "
                              f"{self.merge_colour}, {self.merge_min_border}")
        if not 0 < self.min_scale < self.max_scale <= 1.0:
            raise ConfigError("need 0 < min_scale < max_scale <= 1")
        if self.grid < 1 or self.max_objects < 1:
            raise ConfigError("grid and max_objects must be >= 1")
        if self.prop_keep_by_mass and self.filter_min_mass <= 0:
            raise ConfigError("prop_keep_by_mass needs filter_min_mass > 0 (otherwise nothing ever drops a carried object)")
        if self.filter_min_mass < 0:
            raise ConfigError("filter_min_mass must be >= 0")
        return self

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["enc_channels"] = list(self.enc_channels)
        return d

    @staticmethod
    def from_dict(d: dict[str, Any]) -> ApexConfig:
        """A stored config (a checkpoint's, config.json) -> ApexConfig. A field it lacks takes the value in
        ABSENT (the switch off, as the code that wrote it behaved), not the code's default; a field this code
        does not have is accepted at its value in DROPPED (it changes nothing) and refused at any other."""
        known = {f.name for f in fields(ApexConfig)}
        d = dict(d)
        for k in sorted(set(d) & set(DROPPED)):
            v, off = d.pop(k), DROPPED[k]
            if off is not None and v not in off and not (k == "bg_mod_size" and v == int(d.get("image_size", 64)) // 4):
                raise ConfigError(f"stored config sets {k}={v!r}, an option this version does not have "
                                  f"(only {' or '.join(map(repr, off))} loads)")
        unknown = set(d) - known
        if unknown:
            raise ConfigError(f"unknown APEX config keys: {sorted(unknown)}")
        d = {**{k: v for k, v in ABSENT.items() if k not in d}, **d}
        if "enc_channels" in d:
            d["enc_channels"] = tuple(d["enc_channels"])
        return ApexConfig(**d).validate()


# fields that shape no tensor and may change at inference: the object filtering (thesis sec. 4.3.3) and the label
# readout; max_objects (P, the carried slots) sizes only the recurrent state (ApexState), no weight
INFERENCE_FIELDS = ("pres_threshold", "filter_min_mass", "readout", "readout_size", "readout_local", "max_objects",
                    "merge_colour", "merge_min_border", "merge_keep_id", "merge_carry_id")

# the inference options that read the model alone, as the thesis does: the argmax of the mixing weights m_k at the
# model's resolution, one segment per present component (no merges)
MODEL_ALONE: dict[str, Any] = {"readout": "masks", "readout_size": 0, "readout_local": False, "merge_colour": 0.0,
                               "merge_keep_id": False, "merge_carry_id": False}

# the value of a field that a stored config lacks (``from_dict``): the behaviour of the code that wrote it, where
# the field's default is not the switch off
ABSENT: dict[str, Any] = {
    "max_objects": 6, "max_scale": 0.9, "mask_bias_init": 0.0, "pres_prior_disc": 0.1, "pres_threshold": 0.5,
    "readout": "masks", "readout_size": 0, "readout_local": False, "merge_colour": 0.0, "merge_keep_id": False,
    "merge_carry_id": False, "filter_min_mass": 0.0, "prop_residual": False, "prop_keep_by_mass": False,
    "inclusive_kl": False, "seq_len": 8, "lr": 1e-4, "iterations": 20000, "tau_anneal": 5000, "val_every": 1000,
    "val_videos": 40,
}

# fields of older stored configs that this code does not have, with the values that mean "off" (they load; None:
# any value, keep_floor_iters only counts with a keep_floor); bg_mod_size also loads at image_size / 4, its "0"
DROPPED: dict[str, tuple[Any, ...] | None] = {
    "merge_what": (0.0,), "readout_sigma_scale": (1.0,), "disc_dropout": (0.0,), "keep_floor": (0.0,),
    "keep_floor_iters": None, "bg_mod_size": (0,),
}


def coerce_option(key: str, value: Any) -> Any:
    """An inference option's value, from JSON or from ``KEY=VALUE`` text, as the field's type: a bool from
    true/false/1/0, an int from an integral number, a float from any number; ConfigError otherwise."""
    if key not in INFERENCE_FIELDS:
        raise ConfigError(f"unknown APEX inference option {key!r}; valid: {', '.join(INFERENCE_FIELDS)}")
    kind = type(getattr(ApexConfig(), key))
    if kind is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected text, got {value!r}")
        return value
    if isinstance(value, str):
        text = value.strip().lower()
        if kind is bool:
            if text not in ("true", "false", "1", "0"):
                raise ConfigError(f"{key}: {value!r} is not true or false")
            return text in ("true", "1")
        try:
            value = float(text)
        except ValueError as exc:
            raise ConfigError(f"{key}: {value!r} is not a number") from exc
    if kind is bool:
        if isinstance(value, bool) or value in (0, 1):
            return bool(value)
        raise ConfigError(f"{key}: {value!r} is not true or false")
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{key}: {value!r} is not a number")
    if kind is int:
        if float(value) != int(value):
            raise ConfigError(f"{key}: {value!r} is not a whole number")
        return int(value)
    return float(value)


def with_options(cfg: ApexConfig, options: dict[str, Any]) -> ApexConfig:
    """``cfg`` with some INFERENCE_FIELDS replaced (values coerced by ``coerce_option``), validated."""
    new = {k: coerce_option(k, v) for k, v in options.items()}
    return replace(cfg, **new).validate() if new else cfg


CPU = ApexConfig()

PRESETS: dict[str, ApexConfig] = {
    # what ships (models/apex_cpu): 64x64 on one CPU core (README, docs/apex.md and scripts/reproduce_models.sh
    # give its two training stages)
    "cpu": CPU,
    # the thesis's network size and schedule at 128x128 (batch 4, 4e4 iterations, lr 1e-4, full 20-frame
    # sequences), the shipped model otherwise; for an accelerator
    "gpu": replace(
        CPU,
        image_size=128,
        enc_channels=(32, 64, 128),
        feat_channels=64,
        grid=8,
        max_objects=10,
        z_what_dim=64,
        z_bg_dim=10,
        rnn_hidden=128,
        obj_glimpse=32,
        seq_len=20,
        iterations=40000,
        lr=1e-4,
        bf16=False,
        threads=8,
        tau_anneal=10000,
        val_every=2000,
        val_videos=200,
        ckpt_minutes=15.0,
    ),
    # the shipped model shrunk for the unit tests: trains a few steps in seconds
    "test": replace(
        CPU,
        image_size=32,
        enc_channels=(8, 16, 16),
        feat_channels=16,
        grid=2,
        max_objects=3,
        z_what_dim=8,
        z_bg_dim=4,
        rnn_hidden=16,
        feat_glimpse=4,
        obj_glimpse=8,
        readout_size=64,
        batch_size=2,
        seq_len=3,
        lr=3e-3,
        iterations=30,
        tau_anneal=10,
        val_every=15,
        val_videos=2,
        bf16=False,
    ),
}


def get_preset(name: str, **overrides: Any) -> ApexConfig:
    """A named preset, optionally with some fields replaced."""
    if name not in PRESETS:
        raise ConfigError(f"unknown APEX preset {name!r}; known: {', '.join(PRESETS)}")
    return replace(PRESETS[name], **overrides).validate()
