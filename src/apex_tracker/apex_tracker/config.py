"""APEX configuration: one documented dataclass and the named presets (``cpu``, ``gpu``, ``test``).

Symbols follow thesis ch. 4: K-1 foreground components (P propagated slots + D = G*G discovery
cells), mask-logit bound ``c`` (eq. 4.7), sigma_fg / sigma_bg of the SGMM (eq. 4.1).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import Any

from workcell.errors import ConfigError

ABLATIONS = ("none", "image_stn", "no_entropy", "scalor_norm", "gaussian", "gaussian_scalor_norm")
READOUTS = ("masks", "posterior", "posterior_filter")


@dataclass(frozen=True)
class ApexConfig:
    """Every tunable of the APEX model and of its training run."""

    # --- input ---
    image_size: int = 64  # the model's square input resolution (data are resized to it); a power of two >= 32
    # --- feature extraction (DLA-style encoder over [x_t, x_t-1] + ConvLSTM) ---
    enc_channels: tuple[int, int, int] = (16, 32, 64)  # levels at H, H/2, H/4
    feat_channels: int = 32  # F: channels of the H/4 x W/4 feature map e_t
    # --- object slots ---
    grid: int = 4  # G: discovery cells per side (D = G*G)
    max_objects: int = 6  # P: propagated slots kept after filtering
    z_what_dim: int = 32
    z_bg_dim: int = 8
    rnn_hidden: int = 64
    feat_glimpse: int = 8  # side of the STN glimpse taken from e_t (or from x_t, image_stn ablation)
    obj_glimpse: int = 16  # side of the decoded object patch (rgb + mask logit)
    min_scale: float = 0.08  # box side as a fraction of the image side
    max_scale: float = 0.9
    max_shift: float = 0.25  # propagated box centre moves at most this (normalised [-1,1] units) per frame
    # --- generative model ---
    mask_c: float = 5.0  # c of eq. 4.7: mask logits in [-c, c]
    # initial bias of the decoder's mask output before c tanh(.) (eq. 4.7); negative: a newly present slot
    # starts with a faint mask (softplus(alpha) small) instead of taking ~60 % of every pixel in its box
    mask_bias_init: float = 0.0
    sigma_fg: float = 0.1
    sigma_bg: float = 0.04
    pres_prior_disc: float = 0.1  # Bernoulli prior of a discovered object's presence
    pres_prior_prop: float = 0.95  # Bernoulli prior that a present object stays present
    pres_threshold: float = 0.5  # object filtering: slots below this are dropped
    # inference only: which per-pixel weights the published labels are the argmax of. "masks": the SGMM mixing
    # weights m_k of eq. 4.11-4.12 (the thesis's segmentation masks). "posterior": the SGMM's posterior
    # responsibilities r_k = m_k N(x; mu_k, sigma_k) / sum_j m_j N(x; mu_j, sigma_j) given the frame, so a pixel that
    # a faint component paints well and the background does not goes to the component (computes the background and
    # the object colours at inference too; no frame-rate difference measured beyond the noise, docs/apex.md). "posterior_filter": the same labels, and the object filtering
    # (filter_min_mass, the carried slots) also counts a candidate's pixels by the posterior (r_k > 1/2) instead of
    # m_k > 1/2. Training is the same either way (docs/apex.md, session 8)
    readout: str = "masks"
    # inference only, with a posterior readout: the side of the square image the labels are read at (the input
    # frame area-resized to it; model.labels_at), so label borders follow the frame's edges at that resolution
    # instead of the model's pixel grid. 0 = at image_size (sessions 8-9). The pushing data is 128x128 (docs/apex.md,
    # session 10)
    readout_size: int = 0
    # with readout_size: at each pixel the label read at readout_size is chosen only among the labels that the
    # model-resolution readout gives within one model pixel (3x3) of it, so the sharper read moves label borders
    # but does not draw new regions (e.g. thin lines along sharp background edges, which the upsampled background
    # mean blurs). False: among all present components (session 10, docs/apex.md)
    readout_local: bool = False
    # with readout_size: the SGMM standard deviations (sigma_fg, sigma_bg, their ratio kept) are multiplied by this in
    # the readout at readout_size only, a temperature of the posterior: < 1 lets colour weigh more than the upsampled
    # mixing weights at label borders. Training and the model-resolution readout keep the thesis's values (session 11)
    readout_sigma_scale: float = 1.0
    # inference only, a post-process of the published labels (session 18; not in the thesis): two present
    # foreground segments that touch along at least merge_min_border pixel edges (4-neighbours, at the read
    # resolution) and whose mean colours in the frame (RGB in [0, 1], Euclidean) differ by at most merge_colour
    # are published as one segment under the older (smaller) track id; groups form by single linkage.
    # 0 = off (the thesis's labels: one segment per present component)
    merge_colour: float = 0.0
    merge_min_border: int = 4
    # with merge_colour: touching segments (merge_min_border) whose z_what posterior means point the same way
    # (cosine distance 1 - cos <= merge_what) are merged too, whatever their colours. 0 = off (session 18b)
    merge_what: float = 0.0
    # with merge_colour: a merged segment keeps the id it was published under in the previous frame (when one of its
    # members' track ids was published then; the oldest such), instead of always its oldest member's, so its id does
    # not change when an older track joins it. Needs the previous frame's labels (read_video_labels, the pipeline)
    merge_keep_id: bool = False
    # with merge_colour: the members of a merged segment keep the id it was published under after the track that
    # owned that id has left (session 20): each present track remembers the id it was last published under and its
    # group publishes that id (the oldest such) while the id's own track is not present; without it the group takes
    # a member's own id and the published id changes. Needs the previous frame's labels, as merge_keep_id
    merge_carry_id: bool = False
    # object filtering by mask mass (training and inference): a candidate counts as present (track id, carried
    # to the next frame) only if its mask m_k exceeds 1/2 (the majority of the mixture weight) in at least this
    # many pixels; the P carried slots are the present ones with the most such pixels. 0 = by presence alone,
    # the P most present carried (the first checkpoint)
    filter_min_mass: float = 0.0
    # side (cells) of the background's low-resolution modulation image; 0 = H/4 (the first checkpoint)
    bg_mod_size: int = 0
    # discovery dropout (training only, as SILOT, Crawford & Pineau 2020): on each frame after a clip's first,
    # with this probability per clip, discovery is switched off (q(z_pres) of every cell 0), so only the
    # propagated objects can explain the frame and propagation has to be learned. 0 = off (session 2-3)
    disc_dropout: float = 0.0
    # propagation warm-up (training only): q(z_pres) of a carried object is floored at
    # keep_floor * (1 - it / keep_floor_iters), so that early in training propagated objects stay present and
    # learn to follow their object instead of being switched off for a re-discovery. 0 = off (session 2-3)
    keep_floor: float = 0.0
    keep_floor_iters: int = 1000
    # residual propagation: a propagated object's z_what posterior mean is z_what_t-1 + delta and its box moves
    # by a delta, both from heads initialised to zero, so that an untrained propagation starts by repeating the
    # previous frame's object (the thesis's eq. 4.15 RNN posteriors, parameterised as residuals). False = the
    # shared what-head of discovery (session 2-3)
    prop_residual: bool = False
    # propagated presence by mask mass alone: a carried object stays present (q(z_pres) = 1) until the
    # object filtering drops it for explaining fewer than filter_min_mass pixels, instead of a learned
    # q(z_pres | ...) from the presence RNN (the thesis). False = learned (session 2-3)
    prop_keep_by_mass: bool = False
    inclusive_kl: bool = False  # True: KL(p || q) for z_what / z_where as the thesis (sec. 4.3.4); see docs/apex.md
    # --- ablations (thesis Table 4.3) ---
    ablation: str = "none"  # one of ABLATIONS
    # --- training ---
    seed: int = 0
    batch_size: int = 4
    seq_len: int = 8  # training sub-sequence length (frames)
    lr: float = 1e-4
    iterations: int = 20000
    tau_start: float = 1.0  # Gumbel-Softmax temperature, annealed linearly ...
    tau_end: float = 0.5  # ... to this over ``tau_anneal`` iterations
    tau_anneal: int = 5000
    kl_weight: float = 1.0
    entropy_weight: float = 1.0
    bf16: bool = True  # bf16 autocast for the convolutions (mask normalisation and likelihood stay fp32), where the device runs it natively (workcell.numerics)
    threads: int = 1
    val_every: int = 1000  # iterations between validations
    val_videos: int = 40
    ckpt_minutes: float = 5.0

    @property
    def num_cells(self) -> int:
        return self.grid * self.grid

    @property
    def feat_size(self) -> int:
        return self.image_size // 4

    @property
    def bg_mod(self) -> int:
        """Side of the background modulation image (bg_mod_size, or H/4 when 0)."""
        return self.bg_mod_size or self.feat_size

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
            raise ConfigError(f"readout {self.readout!r} needs the SGMM likelihood (not the gaussian ablations)")
        if self.readout_size and (self.readout_size < self.image_size or self.readout == "masks"):
            raise ConfigError(f"readout_size must be 0 or >= image_size ({self.image_size}) with a posterior readout, "
                              f"got {self.readout_size} with readout {self.readout!r}")
        if not self.readout_sigma_scale > 0:
            raise ConfigError(f"readout_sigma_scale must be > 0, got {self.readout_sigma_scale}")
        if self.merge_what and not self.merge_colour:
            raise ConfigError("merge_what needs merge_colour > 0 (it adds pairs to the colour merge)")
        if self.merge_colour < 0 or self.merge_min_border < 1 or not 0 <= self.merge_what <= 2:
            raise ConfigError(f"merge_colour must be >= 0, merge_min_border >= 1 and merge_what in [0, 2], got "
                              f"{self.merge_colour}, {self.merge_min_border}, {self.merge_what}")
        if not 0 < self.min_scale < self.max_scale <= 1.0:
            raise ConfigError("need 0 < min_scale < max_scale <= 1")
        if self.grid < 1 or self.max_objects < 1:
            raise ConfigError("grid and max_objects must be >= 1")
        if self.bg_mod_size and (self.bg_mod_size < 4 or self.bg_mod_size & (self.bg_mod_size - 1) or self.bg_mod_size > self.feat_size):
            raise ConfigError(f"bg_mod_size must be 0 or a power of two in [4, image_size/4], got {self.bg_mod_size}")
        if self.prop_keep_by_mass and self.filter_min_mass <= 0:
            raise ConfigError("prop_keep_by_mass needs filter_min_mass > 0 (otherwise nothing ever drops a carried object)")
        if not 0.0 <= self.keep_floor < 1.0 or self.keep_floor_iters < 1:
            raise ConfigError("keep_floor must be in [0, 1) and keep_floor_iters >= 1")
        if not 0.0 <= self.disc_dropout < 1.0:
            raise ConfigError("disc_dropout must be in [0, 1)")
        if self.filter_min_mass < 0:
            raise ConfigError("filter_min_mass must be >= 0")
        return self

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["enc_channels"] = list(self.enc_channels)
        return d

    @staticmethod
    def from_dict(d: dict[str, Any]) -> ApexConfig:
        known = {f.name for f in fields(ApexConfig)}
        unknown = set(d) - known
        if unknown:
            raise ConfigError(f"unknown APEX config keys: {sorted(unknown)}")
        d = dict(d)
        if "enc_channels" in d:
            d["enc_channels"] = tuple(d["enc_channels"])
        return ApexConfig(**d).validate()


PRESETS: dict[str, ApexConfig] = {
    # 64x64; measured on one shared CPU core with jemalloc: 5,000 iterations in 63 min (first checkpoint), 4,890 in
    # 60 min (session 3, shipped). Session 3 (docs/apex.md, "Session 3 experiments"): boxes at most half the image
    # side, faint initial masks, object filtering by mask mass, a sparser discovery prior
    "cpu": ApexConfig(
        lr=4e-4,
        seq_len=5,
        iterations=5000,
        tau_anneal=2000,
        val_every=250,
        val_videos=20,
        max_scale=0.5,
        mask_bias_init=-0.5,
        filter_min_mass=4.0,
        pres_prior_disc=0.01,
    ),
    # the thesis's setting at 128x128 (batch 4, 4e4 iterations, lr 1e-4, full 20-frame sequences);
    # defined but never trained here (no accelerator was lent to this work)
    "gpu": ApexConfig(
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
    # shrunk for the unit tests: trains a few steps in seconds
    "test": ApexConfig(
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
