"""The APEX model (thesis ch. 4): propagation + discovery of objects over a feature map, an SGMM likelihood.

Notation (thesis symbols): B batch, T frames, H = W = image side, h = w = H/4 (feature map),
F feature channels, P propagated slots, D = G*G discovery cells, K1 = P + D foreground
candidates per frame (the thesis's K-1), g object patch side, c the mask-logit bound.

A box is (cx, cy, sx, sy): centre in normalised image coordinates [-1, 1] and side lengths as a
fraction of the image side (so the half-extent in normalised units is sx).

The label readout (FrameOutput -> label image) is apex_tracker.readout, the published ids apex_tracker.ids.
No rclpy here: the node and the pipeline call this core.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as Fn
from torch import Tensor, nn

from apex_tracker.config import ApexConfig
from workcell.numerics import autocast

EPS = 1e-6


# ----------------------------------------------------------------------------------------------
# spatial transformer helpers
# ----------------------------------------------------------------------------------------------
def crop(src: Tensor, box: Tensor, size: int) -> Tensor:
    """STN glimpse: src (N, C, Hs, Ws), box (N, 4) -> (N, C, size, size)."""
    n = box.shape[0]
    theta = box.new_zeros(n, 2, 3)
    theta[:, 0, 0] = box[:, 2]
    theta[:, 0, 2] = box[:, 0]
    theta[:, 1, 1] = box[:, 3]
    theta[:, 1, 2] = box[:, 1]
    grid = Fn.affine_grid(theta, [n, src.shape[1], size, size], align_corners=False)
    return Fn.grid_sample(src, grid, mode="bilinear", padding_mode="zeros", align_corners=False)


def place(patch: Tensor, box: Tensor, out_size: int) -> Tensor:
    """Inverse STN: write patch (N, C, g, g) into an (N, C, out, out) canvas at box (N, 4), zeros outside."""
    n = box.shape[0]
    sx = box[:, 2].clamp_min(EPS)
    sy = box[:, 3].clamp_min(EPS)
    theta = box.new_zeros(n, 2, 3)
    theta[:, 0, 0] = 1.0 / sx
    theta[:, 0, 2] = -box[:, 0] / sx
    theta[:, 1, 1] = 1.0 / sy
    theta[:, 1, 2] = -box[:, 1] / sy
    grid = Fn.affine_grid(theta, [n, patch.shape[1], out_size, out_size], align_corners=False)
    return Fn.grid_sample(patch, grid, mode="bilinear", padding_mode="zeros", align_corners=False)


def box_to_pixels(box: Tensor, width: int, height: int) -> Tensor:
    """(..., 4) normalised boxes -> (..., 4) pixel (cx, cy, w, h)."""
    cx = (box[..., 0] + 1.0) * 0.5 * width
    cy = (box[..., 1] + 1.0) * 0.5 * height
    return torch.stack([cx, cy, box[..., 2] * width, box[..., 3] * height], dim=-1)


# ----------------------------------------------------------------------------------------------
# distributions
# ----------------------------------------------------------------------------------------------
def gaussian_kl(mu_q: Tensor, std_q: Tensor, mu_p: Tensor, std_p: Tensor, inclusive: bool) -> Tensor:
    """KL(q || p) (exclusive) or KL(p || q) (inclusive, thesis sec. 4.3.4), summed over the last dim."""
    if inclusive:
        mu_q, std_q, mu_p, std_p = mu_p, std_p, mu_q, std_q
    var_q, var_p = std_q.pow(2), std_p.pow(2)
    kl = torch.log(std_p / std_q) + (var_q + (mu_q - mu_p).pow(2)) / (2.0 * var_p) - 0.5
    return kl.sum(-1)


def bernoulli_kl(q: Tensor, p: Tensor | float) -> Tensor:
    """KL(Bern(q) || Bern(p)) elementwise."""
    q = q.clamp(EPS, 1 - EPS)
    p = torch.as_tensor(p, dtype=q.dtype, device=q.device).clamp(EPS, 1 - EPS)
    return q * (torch.log(q) - torch.log(p)) + (1 - q) * (torch.log(1 - q) - torch.log(1 - p))


def relaxed_bernoulli(q: Tensor, tau: float) -> Tensor:
    """Gumbel-Softmax (binary Concrete) sample with probability q and temperature tau."""
    q = q.clamp(EPS, 1 - EPS)
    u = torch.rand_like(q).clamp(EPS, 1 - EPS)
    logits = torch.log(q) - torch.log(1 - q) + torch.log(u) - torch.log(1 - u)
    return torch.sigmoid(logits / tau)


def context_term(scope: Tensor, softplus_img: Tensor) -> Tensor:
    """Eq. 4.18: the fraction of each proposed mask not yet explained by propagated objects.
    scope (B, H, W) = 1 - m_prop; softplus_img (B, D, H, W) = STN(softplus(alpha_k)) -> (B, D) in [0, 1]."""
    occ = torch.tanh(softplus_img.float())
    return (scope[:, None] * occ).flatten(2).sum(-1) / occ.flatten(2).sum(-1).clamp_min(EPS)


def split_gaussian(params: Tensor) -> tuple[Tensor, Tensor]:
    """(..., 2D) raw -> mean (..., D), std (..., D) > 0."""
    mu, raw = params.float().chunk(2, dim=-1)
    return mu, Fn.softplus(raw) + 1e-4


# ----------------------------------------------------------------------------------------------
# networks
# ----------------------------------------------------------------------------------------------
def conv(cin: int, cout: int, stride: int = 1, k: int = 3) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, k, stride, k // 2), nn.GroupNorm(min(8, cout // 4) or 1, cout), nn.CELU())


class ConvLSTMCell(nn.Module):
    """Convolutional LSTM (Shi et al. 2015): gates from a 3x3 conv over [input, hidden]."""

    def __init__(self, cin: int, hidden: int) -> None:
        super().__init__()
        self.hidden = hidden
        self.gates = nn.Conv2d(cin + hidden, 4 * hidden, 3, 1, 1)

    def forward(self, x: Tensor, state: tuple[Tensor, Tensor]) -> tuple[Tensor, Tensor]:
        h, c = state
        i, f, o, g = self.gates(torch.cat([x, h], 1)).float().chunk(4, 1)
        c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
        h = torch.sigmoid(o) * torch.tanh(c)
        return h, c


class DLAEncoder(nn.Module):
    """A small deep-layer-aggregation encoder over the stacked frames [x_t, x_t-1] + a ConvLSTM.

    Levels at H, H/2, H/4 and H/8 are aggregated at H/4 (pooled down / upsampled), as DLA's
    iterative aggregation does, then a ConvLSTM carries spatio-temporal state.
    in: x (B, 6, H, W) -> e_t (B, F, H/4, W/4)
    """

    def __init__(self, cfg: ApexConfig) -> None:
        super().__init__()
        c0, c1, c2 = cfg.enc_channels
        self.l0 = nn.Sequential(conv(6, c0), conv(c0, c0))
        self.l1 = nn.Sequential(conv(c0, c1, 2), conv(c1, c1))
        self.l2 = nn.Sequential(conv(c1, c2, 2), conv(c2, c2))
        self.l3 = nn.Sequential(conv(c2, c2, 2), conv(c2, c2))
        self.agg = nn.Sequential(conv(c0 + c1 + c2 + c2, c2, 1, 1), conv(c2, c2))
        self.lstm = ConvLSTMCell(c2, cfg.feat_channels)

    def forward(self, x: Tensor, state: tuple[Tensor, Tensor]) -> tuple[Tensor, tuple[Tensor, Tensor]]:
        y0 = self.l0(x)  # (B, c0, H, W)
        y1 = self.l1(y0)  # (B, c1, H/2, W/2)
        y2 = self.l2(y1)  # (B, c2, H/4, W/4)
        y3 = self.l3(y2)  # (B, c2, H/8, W/8)
        a = torch.cat(
            [Fn.avg_pool2d(y0, 4), Fn.avg_pool2d(y1, 2), y2, Fn.interpolate(y3, scale_factor=2.0, mode="nearest")], 1
        )
        a = self.agg(a)  # (B, c2, H/4, W/4)
        h, c = self.lstm(a, state)
        return h, (h, c)


class GlimpseEncoder(nn.Module):
    """Glimpse (N, C, g, g) -> feature vector (N, out). ``extra_down`` for image-space glimpses (2g)."""

    def __init__(self, cin: int, out: int, g: int, extra_down: bool = False) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        if extra_down:
            layers.append(conv(cin, 32, 2))
            cin = 32
        layers += [conv(cin, 64, 2), conv(64, 64, 2)]
        self.net = nn.Sequential(*layers)
        self.fc = nn.Linear(64 * (g // (8 if extra_down else 4)) ** 2, out)

    def forward(self, x: Tensor) -> Tensor:
        return Fn.celu(self.fc(self.net(x).flatten(1)))


class PatchDecoder(nn.Module):
    """z_what (N, Dw) -> rgb (N, 3, g, g) in [0, 1] and mask logits alpha (N, 1, g, g) = c tanh(CNN) (eq. 4.7)."""

    def __init__(self, cfg: ApexConfig) -> None:
        super().__init__()
        self.g0 = cfg.obj_glimpse // 4
        self.c = cfg.mask_c
        self.fc = nn.Linear(cfg.z_what_dim, 64 * self.g0 * self.g0)
        self.net = nn.Sequential(
            nn.CELU(),
            nn.Upsample(scale_factor=2.0),
            conv(64, 32),
            nn.Upsample(scale_factor=2.0),
            conv(32, 16),
            nn.Conv2d(16, 4, 3, 1, 1),
        )
        if cfg.mask_bias_init:
            with torch.no_grad():
                self.net[-1].bias[3].fill_(cfg.mask_bias_init)

    def forward(self, z: Tensor) -> tuple[Tensor, Tensor]:
        y = self.net(self.fc(z).view(-1, 64, self.g0, self.g0)).float()
        return torch.sigmoid(y[:, :3]), self.c * torch.tanh(y[:, 3:])


class BackgroundVAE(nn.Module):
    """q(z_bg | x_t, m_bg) from a CNN over [x_t, m_bg]; decoder z_bg -> mu_bg (B, 3, H, W).

    The decoder is a full-resolution learned bias image (logits, the static scene seen by the fixed
    camera; ``init_static`` sets it from the per-pixel median of training frames, no labels) plus a
    low-resolution (H/4) modulation decoded from z_bg and upsampled bilinearly. The low resolution keeps
    the background from drawing small or moving things (objects, the arm), which the SGMM with the
    sharper sigma_bg then leaves to the foreground components (the thesis's argument in sec. 4.4.1)."""

    def __init__(self, cfg: ApexConfig) -> None:
        super().__init__()
        S = cfg.image_size
        n_down = int(math.log2(S // 4))
        enc: list[nn.Module] = [conv(4, 16, 2)]
        enc += [conv(16 if i == 0 else 32, 32, 2) for i in range(n_down - 1)]
        self.enc = nn.Sequential(*enc)
        self.enc_fc = nn.Linear(32 * 16, 2 * cfg.z_bg_dim)
        self.dec_fc = nn.Linear(cfg.z_bg_dim, 32 * 16)
        n_up = int(math.log2(cfg.feat_size // 4))  # 4x4 -> H/4 x W/4
        dec: list[nn.Module] = []
        for _ in range(n_up):
            dec += [nn.Upsample(scale_factor=2.0), conv(32, 32)]
        dec.append(nn.Conv2d(32, 3, 3, 1, 1))
        self.dec = nn.Sequential(*dec)
        self.static = nn.Parameter(torch.zeros(1, 3, S, S))  # logits of the static background
        self.size = S

    def encode(self, x: Tensor, m_bg: Tensor) -> tuple[Tensor, Tensor]:
        return split_gaussian(self.enc_fc(self.enc(torch.cat([x, m_bg], 1)).flatten(1)))

    def decode(self, z: Tensor) -> Tensor:
        low = self.dec(self.dec_fc(z).view(-1, 32, 4, 4)).float()  # (B, 3, H/4, W/4)
        mod = Fn.interpolate(low, size=(self.size, self.size), mode="bilinear", align_corners=False)
        return torch.sigmoid(self.static + mod)

    @torch.no_grad()
    def init_static(self, frames: Tensor) -> None:
        """frames (N, 3, H, W) in [0, 1]: set the static logits to their per-pixel median."""
        med = frames.float().median(dim=0).values.clamp(0.02, 0.98)
        self.static.copy_(torch.logit(med)[None])


# ----------------------------------------------------------------------------------------------
# state and outputs
# ----------------------------------------------------------------------------------------------
@dataclass
class ApexState:
    """Recurrent state between frames (P propagated slots per batch element)."""

    lstm: tuple[Tensor, Tensor]  # 2 x (B, F, h, w)
    prev_x: Tensor  # (B, 3, H, W) previous frame
    box: Tensor  # (B, P, 4)
    z_what: Tensor  # (B, P, Dw)
    pres: Tensor  # (B, P) presence sample carried to the next frame (0 = free slot)
    h_where: Tensor  # (B, P, R)
    h_what: Tensor  # (B, P, R)
    h_pres: Tensor  # (B, P, R)
    ids: Tensor  # (B, P) long track ids, -1 = none
    next_id: Tensor  # (B,) long
    first: bool = True

    def detach(self) -> ApexState:
        d = {k: (v.detach() if isinstance(v, Tensor) else v) for k, v in self.__dict__.items() if k != "lstm"}
        return ApexState(lstm=(self.lstm[0].detach(), self.lstm[1].detach()), **d)


@dataclass
class FrameOutput:
    """What one step returns. Component 0 of ``masks`` is the background."""

    masks: Tensor  # (B, 1+K1, H, W) SGMM mixing weights m_bg, m_1..m_K1
    recon: Tensor  # (B, 3, H, W) mask-weighted mean image
    pres_prob: Tensor  # (B, K1) q(z_pres)
    pres: Tensor  # (B, K1) presence used for the masks (relaxed sample in training, hard at eval)
    box: Tensor  # (B, K1, 4)
    z_what: Tensor  # (B, K1, Dw)
    ids: Tensor  # (B, K1) track ids (-1 for candidates that are not present)
    loglik: Tensor  # (B,) log p(x_t | z_t) summed over pixels
    kl: Tensor  # (B,) KL terms of this frame
    entropy: Tensor  # (B,) eq. 4.21 for this frame
    # (B, 1+K1, H, W) SGMM posterior responsibilities r_k = m_k N(x; mu_k, sigma_k) / sum_j m_j N(x; mu_j, sigma_j),
    # computed at inference when ``cfg.readout`` is "posterior" (then the labels are their argmax), else None
    resp: Tensor | None = None
    # (B, 1+K1, 3, H, W) the components' colour means mu_k (background first), kept at inference with a posterior
    # readout so that the labels can be read at a higher resolution (``labels_at``), else None
    means: Tensor | None = None

    def to(self, device: torch.device | str) -> FrameOutput:
        """The same frame with every tensor on ``device`` (figures and numpy read CPU tensors)."""
        return FrameOutput(**{k: (v.to(device) if isinstance(v, Tensor) else v) for k, v in self.__dict__.items()})


def model_device(model: nn.Module) -> torch.device:
    """The device of a model's parameters (CPU for the shipped checkpoints; an accelerator while training there)."""
    return next(model.parameters()).device


# ----------------------------------------------------------------------------------------------
# the model
# ----------------------------------------------------------------------------------------------
class Apex(nn.Module):
    """APEX: feature-map encoder, propagation, discovery, mask normalisation (eq. 4.7-4.12), SGMM."""

    def __init__(self, cfg: ApexConfig) -> None:
        super().__init__()
        self.cfg = cfg.validate()
        F, R, Dw = cfg.feat_channels, cfg.rnn_hidden, cfg.z_what_dim
        self.encoder = DLAEncoder(cfg)
        if cfg.image_stn:
            self.glimpse_enc = GlimpseEncoder(3, R, cfg.feat_glimpse * 2, extra_down=True)
            self.prop_enc = GlimpseEncoder(3, R, cfg.feat_glimpse * 2, extra_down=True)
        else:
            self.glimpse_enc = GlimpseEncoder(F, R, cfg.feat_glimpse)
            self.prop_enc = GlimpseEncoder(F, R, cfg.feat_glimpse)
        # propagation RNNs (eq. 4.15)
        self.rnn_where = nn.GRUCell(R + Dw + 4, R)
        self.where_head = nn.Linear(R, 8)
        self.rnn_what = nn.GRUCell(R + Dw, R)
        self.what_head = nn.Linear(R, 2 * Dw)
        self.rnn_pres = nn.GRUCell(R + Dw + 1, R)
        self.pres_head = nn.Linear(R, 1)
        if cfg.prop_residual:  # residual heads: zero at the start (no move, same z_what), small std
            self.prop_where_head = nn.Linear(R, 8)
            self.prop_what_head = nn.Linear(R, 2 * Dw)
            # and a residual prior p(z_t | z_t-1) = N(z_t-1 + delta, std): at the start it equals the posterior, so
            # that carrying an object costs no KL (a randomly initialised conditional prior makes every present
            # propagated object dearer than a re-discovery)
            self.prior_prop_res = nn.Sequential(nn.Linear(Dw + 4, R), nn.CELU(), nn.Linear(R, 2 * (4 + Dw)))
            for head, n in ((self.prop_where_head, 4), (self.prop_what_head, Dw), (self.prior_prop_res[2], 4 + Dw)):
                nn.init.zeros_(head.weight)
                nn.init.zeros_(head.bias)
                with torch.no_grad():
                    head.bias[n:].fill_(-2.0)  # softplus(-2) = 0.13
        # learned conditional priors p(z_t | z_<t) of propagated objects (eq. 4.5)
        self.prior_prop = nn.Sequential(nn.Linear(Dw + 4, R), nn.CELU(), nn.Linear(R, 2 * (Dw + 4)))
        # discovery (eq. 4.16-4.18)
        self.disc_where = nn.Conv2d(F, 8, 1)
        with torch.no_grad():  # start discovery boxes at about a quarter of the image side (objects are small)
            self.disc_where.bias[2:4].fill_(-1.5)
        self.disc_proposal = nn.Sequential(nn.Linear(F + Dw + 4, R), nn.CELU(), nn.Linear(R, 1))
        # learned unconditional priors of discovered objects and the background
        self.prior_disc = nn.Parameter(torch.zeros(2 * (Dw + 4)))
        self.prior_bg = nn.Parameter(torch.zeros(2 * cfg.z_bg_dim))
        self.decoder = PatchDecoder(cfg)
        self.background = BackgroundVAE(cfg)
        G = cfg.grid
        centres = (torch.arange(G, dtype=torch.float32) + 0.5) / G * 2 - 1
        cy, cx = torch.meshgrid(centres, centres, indexing="ij")
        self.register_buffer("cell_centres", torch.stack([cx.flatten(), cy.flatten()], -1), persistent=False)

    # ------------------------------------------------------------------------------------------
    def init_state(self, batch: int, device: torch.device | str = "cpu") -> ApexState:
        cfg = self.cfg
        P, R, hw = cfg.max_objects, cfg.rnn_hidden, cfg.feat_size
        z = torch.zeros
        box = z(batch, P, 4, device=device)
        box[..., 2:] = 0.25
        return ApexState(
            lstm=(z(batch, cfg.feat_channels, hw, hw, device=device), z(batch, cfg.feat_channels, hw, hw, device=device)),
            prev_x=z(batch, 3, cfg.image_size, cfg.image_size, device=device),
            box=box,
            z_what=z(batch, P, cfg.z_what_dim, device=device),
            pres=z(batch, P, device=device),
            h_where=z(batch, P, R, device=device),
            h_what=z(batch, P, R, device=device),
            h_pres=z(batch, P, R, device=device),
            ids=torch.full((batch, P), -1, dtype=torch.long, device=device),
            next_id=torch.ones(batch, dtype=torch.long, device=device),
        )

    def _patch_channels(self, rgb: Tensor, alpha: Tensor, with_rgb: bool) -> Tensor:
        """(N, 2 or 5, g, g): [alpha + c, softplus(alpha)] (+ rgb), to be placed with zero padding."""
        ch = [alpha + self.cfg.mask_c, Fn.softplus(alpha)]
        return torch.cat(ch + [rgb] if with_rgb else ch, 1)

    def _scale(self, raw: Tensor) -> Tensor:
        cfg = self.cfg
        return cfg.min_scale + (cfg.max_scale - cfg.min_scale) * torch.sigmoid(raw)

    def _glimpse(self, e: Tensor, x: Tensor, box: Tensor, enc: GlimpseEncoder) -> Tensor:
        """Encode the STN glimpse of every box. e (B, F, h, w), x (B, 3, H, W), box (B, N, 4) -> (B, N, R)."""
        B, N = box.shape[:2]
        src = x if self.cfg.image_stn else e
        size = self.cfg.feat_glimpse * (2 if self.cfg.image_stn else 1)
        src = src.unsqueeze(1).expand(B, N, *src.shape[1:]).reshape(B * N, *src.shape[1:])
        g = crop(src.float(), box.reshape(B * N, 4).float(), size)  # (B*N, C, size, size)
        return enc(g).view(B, N, -1)

    # ------------------------------------------------------------------------------------------
    def step(
        self, x: Tensor, state: ApexState, tau: float = 0.5, sample: bool = True, need_loss: bool = True
    ) -> tuple[FrameOutput, ApexState]:
        """One frame. x (B, 3, H, W) in [0, 1]. ``sample``: relaxed Bernoulli / reparameterised draws
        (training); otherwise posterior means and hard presence (inference). ``need_loss=False`` skips
        the background VAE, the likelihood and the KL terms (masks, boxes and tracks only; recon = 0)."""
        cfg = self.cfg
        B, _, H, W = x.shape
        P, D, Dw, R, c = cfg.max_objects, cfg.num_cells, cfg.z_what_dim, cfg.rnn_hidden, cfg.mask_c
        prev_x = x if state.first else state.prev_x

        # --- feature extraction --------------------------------------------------------------
        e, lstm = self.encoder(torch.cat([x, prev_x], 1), state.lstm)  # e: (B, F, h, w)

        def draw(mu: Tensor, std: Tensor) -> Tensor:
            return mu + std * torch.randn_like(std) if sample else mu

        # --- propagation (eq. 4.15) ----------------------------------------------------------
        box_prev = state.box  # (B, P, 4)
        side = box_prev[..., 2:].max(-1, keepdim=True).values
        box_sq = torch.cat([box_prev[..., :2], side, side], -1)
        c_p = self._glimpse(e, x, box_sq, self.prop_enc).reshape(B * P, R)  # (B*P, R)
        zw_prev = state.z_what.reshape(B * P, Dw)
        h_where = self.rnn_where(torch.cat([c_p, zw_prev, box_prev.reshape(B * P, 4)], -1).float(), state.h_where.reshape(B * P, R))
        where_head = self.prop_where_head if cfg.prop_residual else self.where_head
        where_mu, where_std = split_gaussian(where_head(h_where))  # (B*P, 4)
        z_where_p = draw(where_mu, where_std)
        bp = box_prev.reshape(B * P, 4)
        centre = (bp[:, :2] + cfg.max_shift * torch.tanh(z_where_p[:, :2])).clamp(-1.0, 1.0)
        size_ = (bp[:, 2:] * torch.exp(0.3 * torch.tanh(z_where_p[:, 2:]))).clamp(cfg.min_scale, cfg.max_scale)
        box_p = torch.cat([centre, size_], -1).view(B, P, 4)
        g_p = self._glimpse(e, x, box_p, self.glimpse_enc).reshape(B * P, R)
        h_what = self.rnn_what(torch.cat([g_p, zw_prev], -1).float(), state.h_what.reshape(B * P, R))
        if cfg.prop_residual:
            what_mu, what_std = split_gaussian(self.prop_what_head(h_what))
            what_mu = zw_prev + what_mu
        else:
            what_mu, what_std = split_gaussian(self.what_head(h_what))
        z_what_p = draw(what_mu, what_std)  # (B*P, Dw)
        h_pres = self.rnn_pres(
            torch.cat([c_p, z_what_p, state.pres.reshape(B * P, 1)], -1).float(), state.h_pres.reshape(B * P, R)
        )
        pres_prev = state.pres.reshape(B * P)
        q_keep = torch.sigmoid(self.pres_head(h_pres).float().squeeze(-1))
        if cfg.prop_keep_by_mass:  # presence of a carried object: kept; the mask-mass filter drops it
            q_keep = torch.ones_like(q_keep)
        q_p = q_keep * pres_prev  # an object that was absent cannot come back through propagation

        # learned prior p(z_where_t, z_what_t | z_t-1) of propagated objects
        if cfg.prop_residual:  # residual prior: where delta around 0, what around z_what_t-1
            pr_mu, pr_std = split_gaussian(self.prior_prop_res(torch.cat([zw_prev, bp], -1)))
            pr_mu = pr_mu + torch.cat([torch.zeros_like(bp), zw_prev], -1)
        else:
            pr_mu, pr_std = split_gaussian(self.prior_prop(torch.cat([zw_prev, bp], -1)))
        kl_prop_cont = gaussian_kl(
            torch.cat([where_mu, what_mu], -1), torch.cat([where_std, what_std], -1), pr_mu, pr_std, cfg.inclusive_kl
        )  # (B*P,)

        # --- decode propagated objects; scope for discovery -----------------------------------
        rgb_p, alpha_p = self.decoder(z_what_p)  # (B*P, 3, g, g), (B*P, 1, g, g)
        # placed channels: alpha + c (zero outside => alpha = -c outside), softplus(alpha) (zero outside),
        # and rgb (only when the likelihood or the posterior readout needs it)
        posterior = cfg.readout != "masks"
        with_rgb = need_loss or posterior  # the posterior readout needs the object colours
        nc = 5 if with_rgb else 2
        canv_p = place(self._patch_channels(rgb_p, alpha_p, with_rgb), box_p.reshape(B * P, 4), H)
        canv_p = canv_p.view(B, P, nc, H, W)
        if sample:
            z_pres_p = relaxed_bernoulli(q_p, tau)
        else:
            z_pres_p = (q_p > cfg.pres_threshold).float()
        z_pres_p = z_pres_p.view(B, P)
        m_prop = torch.tanh((canv_p[:, :, 1] * z_pres_p[..., None, None]).sum(1))  # (B, H, W) eq. 4.8, propagated only
        scope = 1.0 - m_prop  # s_t

        # --- discovery (eq. 4.16-4.18) -------------------------------------------------------
        cells = Fn.adaptive_avg_pool2d(e, cfg.grid)  # (B, F, G, G)
        dw_mu, dw_std = split_gaussian(self.disc_where(cells).flatten(2).transpose(1, 2))  # (B, D, 4)
        z_where_d = draw(dw_mu, dw_std)
        cell_side = 2.0 / cfg.grid
        centre_d = self.cell_centres[None] + cell_side * torch.tanh(z_where_d[..., :2])
        box_d = torch.cat([centre_d, self._scale(z_where_d[..., 2:])], -1)  # (B, D, 4)
        g_d = self._glimpse(e, x, box_d, self.glimpse_enc).reshape(B * D, R)
        h_what_d = self.rnn_what(torch.cat([g_d, g_d.new_zeros(B * D, Dw)], -1).float())
        dwhat_mu, dwhat_std = split_gaussian(self.what_head(h_what_d))
        z_what_d = draw(dwhat_mu, dwhat_std)  # (B*D, Dw)
        rgb_d, alpha_d = self.decoder(z_what_d)
        canv_d = place(self._patch_channels(rgb_d, alpha_d, with_rgb), box_d.reshape(B * D, 4), H)
        canv_d = canv_d.view(B, D, nc, H, W)
        p_context = context_term(scope, canv_d[:, :, 1])  # eq. 4.18, (B, D)
        cd = cells.flatten(2).transpose(1, 2)  # (B, D, F)
        p_proposal = torch.sigmoid(
            self.disc_proposal(torch.cat([cd, z_what_d.view(B, D, Dw), z_where_d], -1)).float().squeeze(-1)
        )
        q_d = p_proposal * p_context  # eq. 4.17, (B, D)
        z_pres_d = relaxed_bernoulli(q_d, tau) if sample else (q_d > cfg.pres_threshold).float()
        dp_mu, dp_std = split_gaussian(self.prior_disc.expand(B * D, -1))
        kl_disc_cont = gaussian_kl(
            torch.cat([dw_mu.reshape(B * D, 4), dwhat_mu], -1),
            torch.cat([dw_std.reshape(B * D, 4), dwhat_std], -1),
            dp_mu,
            dp_std,
            cfg.inclusive_kl,
        )

        # --- all foreground candidates ----------------------------------------------------------
        canv = torch.cat([canv_p, canv_d], 1)  # (B, K1, nc, H, W)
        z_pres = torch.cat([z_pres_p, z_pres_d], 1)  # (B, K1)
        masks_fg, m_fg = self.normalise(canv[:, :, 0] - c, canv[:, :, 1], z_pres)  # (B, K1, H, W), (B, H, W)
        m_bg = (1.0 - masks_fg.sum(1)).clamp_min(0.0) if cfg.scalor_norm else 1.0 - m_fg  # eq. 4.12

        if not need_loss:
            zero = x.new_zeros(B)
            masks = torch.cat([m_bg[:, None], masks_fg], 1)
            resp = means = None
            if posterior:
                mu_bg = self.background.decode(self.background.encode(x, m_bg[:, None])[0])
                means = torch.cat([mu_bg[:, None], canv[:, :, 2:5]], 1)
                resp = _responsibilities(self._joint_loglik(x, masks, means), z_pres)
            loglik = zero
            recon = torch.zeros_like(x)
            kl = entropy = zero
        else:
            means = None
            masks, recon, loglik, kl, entropy, resp = self._loss_terms(
                x, m_bg, masks_fg, m_fg, canv, z_pres_p, z_pres_d, q_keep, q_d, pres_prev, kl_prop_cont, kl_disc_cont
            )
        owned = (masks_fg.detach() > 0.5).float().sum((2, 3))  # (B, K1) pixels where m_k holds the majority
        out_state_and_output = self._next_state(
            x, state, lstm, q_p, q_d, box_p, box_d, z_what_p, z_what_d, z_pres, h_where, h_what, h_pres, h_what_d, owned
        )
        new_state, ids_all, q_all, box_all, zwhat_all = out_state_and_output
        out = FrameOutput(
            masks=masks,
            recon=recon,
            pres_prob=q_all,
            pres=z_pres,
            box=box_all,
            z_what=zwhat_all,
            ids=ids_all,
            loglik=loglik,
            kl=kl,
            entropy=entropy,
            resp=resp,
            means=means,
        )
        return out, new_state

    def _loss_terms(
        self, x, m_bg, masks_fg, m_fg, canv, z_pres_p, z_pres_d, q_keep, q_d, pres_prev, kl_prop_cont, kl_disc_cont
    ):  # noqa: ANN001, ANN202
        """Background VAE, SGMM log-likelihood (eq. 4.1), KL (eq. 4.20) and mask entropy (eq. 4.21)."""
        cfg = self.cfg
        B = x.shape[0]
        P, D = cfg.max_objects, cfg.num_cells
        mu_fg = canv[:, :, 2:5]  # (B, K1, 3, H, W)
        # --- background -------------------------------------------------------------------------
        bg_mu_q, bg_std_q = self.background.encode(x, m_bg[:, None])
        z_bg = bg_mu_q + bg_std_q * torch.randn_like(bg_std_q) if self.training else bg_mu_q
        mu_bg = self.background.decode(z_bg)  # (B, 3, H, W)
        pb_mu, pb_std = split_gaussian(self.prior_bg.expand(B, -1))
        kl_bg = gaussian_kl(bg_mu_q, bg_std_q, pb_mu, pb_std, cfg.inclusive_kl)

        # --- likelihood (eq. 4.1) -----------------------------------------------------------------
        masks = torch.cat([m_bg[:, None], masks_fg], 1)  # (B, 1+K1, H, W)
        means = torch.cat([mu_bg[:, None], mu_fg], 1)  # (B, 1+K1, 3, H, W)
        recon = (masks[:, :, None] * means).sum(1)
        resp = None
        if cfg.gaussian_likelihood:
            loglik = _log_normal(x, recon, cfg.sigma_fg).sum((1, 2, 3))
        else:
            joint = self._joint_loglik(x, masks, means)
            lse = torch.logsumexp(joint, dim=1)  # (B, H, W)
            loglik = lse.sum((1, 2))
            if cfg.readout != "masks" and not self.training:
                resp = _responsibilities(joint.detach(), torch.cat([z_pres_p, z_pres_d], 1).detach())

        # --- KL (eq. 4.20): continuous latents weighted by presence (eq. 4.5-4.6) ------------------
        kl_pres_p = bernoulli_kl(q_keep, cfg.pres_prior_prop) * pres_prev  # absent slots carry no KL
        kl_pres_d = bernoulli_kl(q_d, cfg.pres_prior_disc)
        kl = (
            (kl_prop_cont * z_pres_p.reshape(-1) + kl_pres_p).view(B, P).sum(1)
            + (kl_disc_cont * z_pres_d.reshape(-1)).view(B, D).sum(1)
            + kl_pres_d.sum(1)
            + kl_bg
        )
        # --- mask entropy loss (eq. 4.21) --------------------------------------------------------
        mk = masks_fg.clamp_min(1e-10)
        entropy = -(m_fg[:, None] * mk * torch.log(mk)).sum((1, 2, 3))
        return masks, recon, loglik, kl, entropy, resp

    def _joint_loglik(self, x: Tensor, masks: Tensor, means: Tensor) -> Tensor:
        """SGMM terms log m_k + log N(x; mu_k, sigma_k) (eq. 4.1; sigma_bg for component 0, sigma_fg for the rest).
        x (B, 3, H, W), masks (B, 1+K1, H, W), means (B, 1+K1, 3, H, W) -> (B, 1+K1, H, W), fp32."""
        return sgmm_joint(x, masks, means, self.cfg)

    def _next_state(
        self, x, state, lstm, q_p, q_d, box_p, box_d, z_what_p, z_what_d, z_pres, h_where, h_what, h_pres, h_what_d, owned
    ):  # noqa: ANN001, ANN202
        """Track ids of present candidates, object filtering and the P slots kept.

        Filtering (thesis sec. 4.3.3): a candidate is present when q(z_pres) > pres_threshold; with
        ``filter_min_mass`` > 0 also only if it holds the majority of the mixture weight (m_k > 1/2) in at least
        ``filter_min_mass`` pixels (``owned``, B x K1): a present slot with an empty mask explains nothing and is
        dropped, in training and at inference. The P kept slots are then the present ones owning the most
        pixels, so an empty propagated slot gives its place to a discovery that explains pixels.
        ``filter_min_mass`` = 0: presence alone, the P most present kept (the thesis).
        """
        cfg = self.cfg
        B = x.shape[0]
        P, D, Dw, R = cfg.max_objects, cfg.num_cells, cfg.z_what_dim, cfg.rnn_hidden
        # --- object filtering + next state ----------------------------------------------------------
        q_all = torch.cat([q_p.view(B, P), q_d], 1).detach()  # (B, K1)
        box_all = torch.cat([box_p, box_d], 1)
        zwhat_all = torch.cat([z_what_p.view(B, P, Dw), z_what_d.view(B, D, Dw)], 1)
        present = q_all > cfg.pres_threshold
        if cfg.filter_min_mass > 0:
            present = present & (owned >= cfg.filter_min_mass)
        ids_all = torch.cat([state.ids, torch.full((B, D), -1, dtype=torch.long, device=x.device)], 1)
        new = present.clone()
        new[:, :P] = False
        new_rank = new.long().cumsum(1) - 1
        ids_all = torch.where(new, state.next_id[:, None] + new_rank, ids_all)
        ids_all = torch.where(present, ids_all, torch.full_like(ids_all, -1))
        next_id = state.next_id + new.long().sum(1)
        if cfg.filter_min_mass > 0:  # present slots first, by mask mass; the rest (carried as free) by presence
            rank = torch.where(present, 2.0 + owned, q_all)
        else:
            rank = q_all
        keep = torch.topk(rank, P, dim=1).indices  # (B, P)

        def take(t: Tensor) -> Tensor:
            idx = keep.view(B, P, *([1] * (t.dim() - 2))).expand(B, P, *t.shape[2:])
            return torch.gather(t, 1, idx)

        zero_h = h_what.new_zeros(B, D, R)
        # filtered: below-threshold slots become free; the carried presence is a straight-through hard
        # sample so that a present object does not fade by the product of relaxed samples over frames
        zp = take(z_pres)
        kept_pres = ((zp > 0.5).float() + zp - zp.detach()) * take(present.float())
        new_state = ApexState(
            lstm=lstm,
            prev_x=x,
            box=take(box_all),
            z_what=take(zwhat_all),
            pres=kept_pres,
            h_where=take(torch.cat([h_where.view(B, P, R), zero_h], 1)),
            h_what=take(torch.cat([h_what.view(B, P, R), h_what_d.view(B, D, R)], 1)),
            h_pres=take(torch.cat([h_pres.view(B, P, R), zero_h], 1)),
            ids=torch.where(take(present), take(ids_all), torch.full((B, P), -1, dtype=torch.long, device=x.device)),
            next_id=next_id,
            first=False,
        )
        return new_state, ids_all, q_all, box_all, zwhat_all

    # ------------------------------------------------------------------------------------------
    def normalise(self, alpha_img: Tensor, softplus_img: Tensor, z_pres: Tensor) -> tuple[Tensor, Tensor]:
        """Mask normalisation. alpha_img: STN(alpha_k) (B, K1, H, W), -c outside the box;
        softplus_img: STN(softplus(alpha_k)) (B, K1, H, W), 0 outside; z_pres (B, K1).
        Returns the object masks m_1..m_K1 (B, K1, H, W) and the foreground mask m_fg (B, H, W).

        APEX (eq. 4.8-4.11): m_fg = tanh(sum_k STN(softplus(alpha_k) z_pres_k)),
        alpha_hat_k = STN(alpha_k) + 2c z_pres_k, m_k = softmax_k(alpha_hat) * m_fg.
        SCALOR-style (Table 4.3 ablation): a_k = STN(sigmoid(alpha_k)) z_pres_k, m_k = a_k^2 / sum_k a_k.
        Computed in fp32.
        """
        alpha_img, softplus_img, z_pres = alpha_img.float(), softplus_img.float(), z_pres.float()
        zp = z_pres[..., None, None]
        if self.cfg.scalor_norm:
            a = torch.sigmoid(alpha_img) * zp * (softplus_img > 0).float()
            m = a.pow(2) / a.sum(1, keepdim=True).clamp_min(EPS)
            return m, m.sum(1)
        m_fg = torch.tanh((softplus_img * zp).sum(1))  # eq. 4.8
        alpha_hat = alpha_img + 2.0 * self.cfg.mask_c * zp  # eq. 4.9
        m_hat = torch.softmax(alpha_hat, dim=1)  # eq. 4.10
        return m_hat * m_fg[:, None], m_fg  # eq. 4.11

    # ------------------------------------------------------------------------------------------
    def forward(self, video: Tensor, tau: float = 0.5) -> dict[str, Tensor]:
        """Training pass over a clip. video (B, T, 3, H, W) in [0, 1].
        Returns the loss (negative ELBO + entropy loss, per frame and pixel) and its terms (means over batch)."""
        cfg = self.cfg
        B, T = video.shape[:2]
        state = self.init_state(B, video.device)
        loglik = kl = ent = video.new_zeros(B)
        n_present = video.new_zeros(())
        for t in range(T):
            with autocast(cfg.bf16, video.device.type):
                out, state = self.step(video[:, t], state, tau=tau, sample=True)
            loglik = loglik + out.loglik
            kl = kl + out.kl
            ent = ent + out.entropy
            n_present = n_present + (out.pres_prob > cfg.pres_threshold).float().sum(1).mean()
        norm = T * cfg.image_size * cfg.image_size
        ent_w = cfg.entropy_weight if cfg.use_entropy else 0.0
        loss = (-(loglik - cfg.kl_weight * kl) + ent_w * ent).mean() / norm
        return {
            "loss": loss,
            "loglik": loglik.mean() / norm,
            "kl": kl.mean() / norm,
            "entropy": ent.mean() / norm,
            "objects": n_present / T,
        }

    @torch.no_grad()
    def infer(self, video: Tensor, need_loss: bool = False) -> list[FrameOutput]:
        """Inference over a clip (B, T, 3, H, W) with posterior means and hard presence."""
        state = self.init_state(video.shape[0], video.device)
        outs = []
        for t in range(video.shape[1]):
            with autocast(self.cfg.bf16, video.device.type):
                out, state = self.step(video[:, t], state, sample=False, need_loss=need_loss)
            outs.append(out)
        return outs


def _log_normal(x: Tensor, mu: Tensor, sigma: float | Tensor) -> Tensor:
    sigma_t = torch.as_tensor(sigma, dtype=torch.float32, device=x.device)
    return -0.5 * ((x - mu) / sigma_t).pow(2) - torch.log(sigma_t) - 0.5 * math.log(2 * math.pi)


def sgmm_joint(x: Tensor, masks: Tensor, means: Tensor, cfg: ApexConfig) -> Tensor:
    """SGMM terms log m_k + log N(x; mu_k, sigma_k), sigma_bg for component 0 and sigma_fg for the rest:
    x (B, 3, H, W), masks (B, 1+K1, H, W), means (B, 1+K1, 3, H, W) -> (B, 1+K1, H, W), fp32."""
    sig = torch.full((masks.shape[1],), cfg.sigma_fg, device=x.device)
    sig[0] = cfg.sigma_bg
    comp = _log_normal(x[:, None].float(), means.float(), sig[None, :, None, None, None]).sum(2)
    return torch.log(masks.float().clamp_min(1e-10)) + comp


def _responsibilities(joint: Tensor, z_pres: Tensor) -> Tensor:
    """SGMM posterior over the background and the present candidates (z_pres > 0.5; an absent one's tiny
    mixing weight gets no share): joint (B, 1+K1, H, W) log m_k N(x; mu_k, sigma_k), z_pres (B, K1) -> (B, 1+K1, H, W)."""
    keep = torch.cat([torch.ones_like(z_pres[:, :1]), (z_pres > 0.5).to(z_pres.dtype)], 1) > 0.5  # (B, 1+K1)
    return torch.softmax(joint.masked_fill(~keep[..., None, None], float("-inf")), dim=1)
