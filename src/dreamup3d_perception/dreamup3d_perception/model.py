"""The DreamUp3D model (thesis ch. 6) with an ObPose mode (no shape completion, thesis ch. 5).

Forward pass for one batch of frames (all points in the table frame, metres):
  zeta = U-Net(points, rgb)                                  (B, N, D)
  zeta_seg -> clustering embedding c (position + gated colour embedding), zeta_feat (B, N, F)
  p_bg = softmax(rho(zeta))[..., 0]; IC-SBP on c with s_0 = 1 - p_bg -> m_0 = p_bg, m_1..m_S, m_K
  per slot: shape completion (eq. 6.1-6.3) -> minimum-volume box (R_k, T_k) -> z_k ~ q(z | P_can, zeta_feat * m_k)
  object-GRAF(z_k) and background-GRAF(z_bg) -> scene composition (eq. 6.4-6.5) -> losses (eq. 6.6-6.9 + sparsity + KL)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from scipy.spatial import cKDTree
from torch import nn

from dreamup3d_perception.boundary import slot_sharing_loss, surface_pairs
from dreamup3d_perception.config import DreamUp3DConfig
from dreamup3d_perception.nets import PlaneGRAF, PointEncoder, PointUNet, TriplaneGRAF, icsbp, mlp
from dreamup3d_perception.so3 import min_volume_box
from workcell.numerics import autocast

LOG_2PI = math.log(2.0 * math.pi)


@dataclass
class Views:
    """Depth observations used to find observed free space (training: all views; inference: the input view).

    depth: (B, V, h, w) metres (0 = no return); K: (B, V, 3, 3) for that resolution;
    T_cam_table: (B, V, 4, 4) table frame -> camera optical frame.
    """

    depth: torch.Tensor
    K: torch.Tensor
    T_cam_table: torch.Tensor


@dataclass
class Batch:
    """Model inputs (B frames). points/colors (B, N, 3); bg_points/bg_colors (B, Nb, 3).
    Training queries (optional at inference): surf/surf_rgb (B, Ns, 3) from all views, empty (B, Ne, 3),
    sparse (B, Np, 3); views for free-space tests; cam (B, 3) the input view's camera centre (the surface cue)."""

    points: torch.Tensor
    colors: torch.Tensor
    bg_points: torch.Tensor
    bg_colors: torch.Tensor
    views: Views
    surf: torch.Tensor | None = None
    surf_rgb: torch.Tensor | None = None
    empty: torch.Tensor | None = None
    sparse: torch.Tensor | None = None
    cam: torch.Tensor | None = None


@dataclass
class SlotPoses:
    """Per-slot poses from the box search (numpy). valid (B, S) bool; R (B, S, 3, 3); T, size (B, S, 3);
    seed_pos (B, S, 3); n_comp (B, S) completion voxels that joined the observed points."""

    valid: np.ndarray
    R: np.ndarray
    T: np.ndarray
    size: np.ndarray
    seed_pos: np.ndarray
    n_comp: np.ndarray


def free_space(pts: torch.Tensor, views: Views, margin: float = 0.01) -> torch.Tensor:
    """(B, P) True where a table-frame point (B, P, 3) lies in front of the observed depth in any view."""
    B, P, _ = pts.shape
    _, V, H, W = views.depth.shape
    R, t = views.T_cam_table[..., :3, :3], views.T_cam_table[..., :3, 3]  # (B, V, 3, 3), (B, V, 3)
    pc = torch.einsum("bvij,bpj->bvpi", R, pts.float()) + t[:, :, None]  # (B, V, P, 3)
    z = pc[..., 2]
    fx, fy = views.K[..., 0, 0, None], views.K[..., 1, 1, None]
    cx, cy = views.K[..., 0, 2, None], views.K[..., 1, 2, None]
    zs = z.clamp_min(1e-3)
    u = torch.round(fx * pc[..., 0] / zs + cx).long()
    v = torch.round(fy * pc[..., 1] / zs + cy).long()
    ok = (z > 0.05) & (u >= 0) & (u < W) & (v >= 0) & (v < H)
    flat = v.clamp(0, H - 1) * W + u.clamp(0, W - 1)  # (B, V, P)
    d = torch.gather(views.depth.reshape(B, V, H * W), 2, flat)
    free = ok & (d > 0) & (z < d - margin)
    return free.any(dim=1)


def with_footprint(pts: np.ndarray) -> np.ndarray:
    """(P, 3) table-frame points plus the projection onto the table plane (z = 0) of those above it."""
    foot = pts[pts[:, 2] > 0.0].copy()
    foot[:, 2] = 0.0
    return np.concatenate([pts, foot], 0)


def bernoulli_kl(p: torch.Tensor, q: torch.Tensor, eps: float = 1e-4) -> torch.Tensor:
    """KL(Ber(p) || Ber(q)) elementwise."""
    p, q = p.clamp(eps, 1 - eps), q.clamp(eps, 1 - eps)
    return p * (p.log() - q.log()) + (1 - p) * ((1 - p).log() - (1 - q).log())


def occupancy(logit: torch.Tensor) -> torch.Tensor:
    """Eq. 6.3: phi = tanh(softplus(sigma))."""
    return torch.tanh(F.softplus(logit))


class DreamUp3D(nn.Module):
    def __init__(self, cfg: DreamUp3DConfig):
        super().__init__()
        self.cfg = cfg
        bb, sg, ob = cfg.backbone, cfg.segmentation, cfg.object
        self.backbone = PointUNet(bb.channels, bb.stride, bb.n_neighbors, bb.n_kernel_points, bb.radius_m, bb.out_dim)
        D = bb.out_dim
        self.seg_head = mlp([D, D, 3 + sg.embed_dim])  # zeta^seg: position offset (3) + colour embedding
        self.bg_head = mlp([D, D // 2, 2])  # rho: 2-way softmax background / object (eq. 5.3)
        self.feat_head = mlp([D, D, ob.feat_dim])  # zeta^feat
        with torch.no_grad():  # the input points are already above the table: start with p_bg ~ 0.05
            self.bg_head[-1].bias.copy_(torch.tensor([-1.5, 1.5]))
        # semi-convolution gates: the position offset starts at 0, the colour embedding small
        self.gate_offset = nn.Parameter(torch.zeros(1))
        self.gate_color = nn.Parameter(
            torch.full((1,), float(sg.color_gate_init))
        )  # not 0: d(alpha)/d(gate) vanishes at 0
        # the input colour itself in the embedding (clutter presets): touching objects of different colours
        # are apart from the first step, before the learned embedding separates them
        self.gate_rgb = nn.Parameter(torch.full((1,), float(sg.rgb_gate_init))) if sg.rgb_gate_init > 0 else None
        n = sg.n_slots
        self.log_sigma = nn.Parameter(torch.tensor(math.log(1.0 / (n * math.log(2.0)))))
        if sg.kernel_sigma > 0:  # a fixed kernel: the parameter stays in the state dict, unused and untrained
            self.log_sigma.requires_grad_(False)
        self.shape_enc = PointEncoder(ob.feat_dim, ob.enc_hidden, ob.e_dim)
        self.shape_graf = TriplaneGRAF(ob.e_dim, ob.plane_res, ob.plane_channels, ob.dec_hidden, color=False)
        self.obj_enc = PointEncoder(ob.feat_dim, ob.enc_hidden, ob.z_dim)
        self.obj_graf = TriplaneGRAF(ob.z_dim, ob.plane_res, ob.plane_channels, ob.dec_hidden, color=True)
        self.bg_enc = PointEncoder(0, ob.enc_hidden // 2, ob.z_bg_dim)
        extent = max(abs(v) for v in cfg.preprocess.workspace_max[:2] + cfg.preprocess.workspace_min[:2])
        self.extent = float(extent)
        self.bg_graf = PlaneGRAF(
            ob.z_bg_dim, ob.bg_plane_res or ob.plane_res, ob.plane_channels, ob.dec_hidden, ob.bg_thickness_m, extent
        )
        self.register_buffer("voxel_grid", self.make_grid(ob.voxels))  # (S^3, 3) training voxels in [-1, 1]
        self._infer_grid = self.make_grid(
            ob.voxels_infer
        )  # (voxels_infer^3, 3) at inference (finer after train.voxel_jitter)

    @staticmethod
    def make_grid(S: int) -> torch.Tensor:
        """(S^3, 3) voxel centres of the cube [-1, 1]^3."""
        g = (torch.arange(S, dtype=torch.float32) + 0.5) / S * 2.0 - 1.0
        return torch.stack(torch.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)

    def grid(self) -> torch.Tensor:
        return self.voxel_grid if self.training else self._infer_grid

    # ------------------------------------------------------------------ pieces
    def _autocast(self):  # noqa: ANN202
        return autocast(self.training and self.cfg.train.bf16, "cpu")

    def kernel_log_sigma(self) -> torch.Tensor:
        """log sigma of the IC-SBP kernel: the learned parameter, or the preset's fixed ``kernel_sigma``."""
        ks = self.cfg.segmentation.kernel_sigma
        return self.log_sigma if ks <= 0 else torch.tensor(math.log(ks))

    def embed(
        self, batch: Batch, generator: torch.Generator | None = None, fixed_seeds: torch.Tensor | None = None
    ) -> dict[str, torch.Tensor]:
        """Backbone + heads + IC-SBP. Returns masks (B, N, S + 2) = [m_0, m_1..m_S, m_K], seeds, active, feat."""
        sg = self.cfg.segmentation
        pts = batch.points
        with self._autocast():
            zeta = self.backbone(pts, batch.colors, generator)  # (B, N, D)
            seg = self.seg_head(zeta).float()
            bg_logits = self.bg_head(zeta).float()
            feat = self.feat_head(zeta).float()
        offset = 0.15 * torch.tanh(seg[..., :3])
        parts = [(pts + self.gate_offset * offset) / sg.position_scale_m, self.gate_color * seg[..., 3:]]
        if self.gate_rgb is not None:
            parts.append(self.gate_rgb * batch.colors)
        c = torch.cat(parts, -1)
        p_bg = torch.softmax(bg_logits, -1)[..., 0]  # (B, N)
        m, seeds, active = icsbp(
            c, 1.0 - p_bg, sg.n_slots, self.kernel_log_sigma(), generator, sg.scope_eps, fixed_seeds
        )
        masks = torch.cat([p_bg[..., None], m], -1)  # (B, N, S + 2)
        return {"masks": masks, "seeds": seeds, "active": active, "feat": feat, "c": c}

    def slot_members(self, masks: torch.Tensor, active: torch.Tensor) -> torch.Tensor:
        """(B, S, N) bool: argmax membership of each object slot (idle slots have none)."""
        S = self.cfg.segmentation.n_slots
        lab = masks.argmax(-1)  # (B, N) in 0..S+1
        mem = lab[:, None, :] == torch.arange(1, S + 1, device=lab.device)[None, :, None]
        return mem & (active[..., None] > 0)

    def _canon(self, pts: torch.Tensor, T: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
        """Eq. 6.1: (2 / b) R^-1 (p - T). pts (B, Q, 3), T (B, S, 3), R (B, S, 3, 3) -> (B, S, Q, 3)."""
        b = self.cfg.object.box_size_m
        return torch.einsum("bsji,bsqj->bsqi", R, pts[:, None] - T[:, :, None]) * (2.0 / b)

    def encode(
        self, enc: PointEncoder, p_can: torch.Tensor, batch: Batch, feat: torch.Tensor, w: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """p_can (B, S, N, 3), w (B, S, N) -> mu, logvar (B, S, Z); features masked by no_grad(m_k)."""
        B, S, N, _ = p_can.shape
        f = feat[:, None] * w[..., None]  # zeta^feat * m_k: (B, S, N, F)
        rgb = batch.colors[:, None].expand(-1, S, -1, -1)
        with self._autocast():
            mu, lv = enc(
                p_can.reshape(B * S, N, 3), rgb.reshape(B * S, N, 3), f.reshape(B * S, N, -1), w.reshape(B * S, N)
            )
        return mu.float().view(B, S, -1), lv.float().view(B, S, -1)

    def graf(self, net: TriplaneGRAF, z: torch.Tensor, q_can: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """z (B, S, Z), q_can (B, S, Q, 3) -> logits (B, S, Q), rgb (B, S, Q, 3) or None."""
        B, S, Q, _ = q_can.shape
        with self._autocast():
            logit, rgb = net(z.reshape(B * S, -1), q_can.reshape(B * S, Q, 3))
        logit = logit.float().view(B, S, Q)
        return logit, (rgb.float().view(B, S, Q, 3) if rgb is not None else None)

    @torch.no_grad()
    def fit_poses(
        self,
        batch: Batch,
        members: torch.Tensor,
        seeds: torch.Tensor,
        shape_logits: torch.Tensor | None,
        level: int,
        refine: int,
        drop_observed: float = 0.0,
        rng: np.random.Generator | None = None,
        reference: np.ndarray | None = None,
        extra_completions: list[tuple[torch.Tensor, torch.Tensor]] | None = None,
        grid: torch.Tensor | None = None,
    ) -> SlotPoses:
        """Minimum-volume boxes of the observed (and completion) points of every slot.

        extra_completions: further (shape logits (B, S, V), seeds (B, S)) whose voxel grids are
        centred on other member points; their occupied voxels join the cloud (a denser completion
        than one S^3 grid, see ObjectConfig.completion_seeds). grid: the (V, 3) canonical voxel
        centres the shape logits were decoded at (default self.grid()).
        """
        ob, sg = self.cfg.object, self.cfg.segmentation
        rng = rng if rng is not None else np.random.default_rng(0)
        B, S, N = members.shape
        pts = batch.points.detach().cpu().numpy()
        mem = members.cpu().numpy()
        seed_pos = torch.gather(batch.points, 1, seeds[..., None].expand(-1, -1, 3)).cpu().numpy()  # (B, S, 3)
        valid = mem.sum(-1) >= sg.min_points
        R = np.tile(np.eye(3), (B, S, 1, 1))
        T = seed_pos.copy()
        size = np.zeros((B, S, 3))
        n_comp = np.zeros((B, S), dtype=np.int64)
        comp_ok = None
        if shape_logits is not None:
            half = ob.box_size_m / 2.0
            grid = (self.grid() if grid is None else grid).cpu().numpy()[None, None] * half
            vox_l, ok_l = [], []
            for logits_j, seeds_j in [(shape_logits, seeds)] + list(extra_completions or []):
                sp = torch.gather(batch.points, 1, seeds_j[..., None].expand(-1, -1, 3)).cpu().numpy()
                vox_j = sp[:, :, None] + grid  # (B, S, V, 3)
                occ = occupancy(logits_j).cpu().numpy() > ob.occupancy_threshold
                above = vox_j[..., 2] > 0.005
                free = free_space(
                    torch.as_tensor(vox_j.reshape(B, -1, 3), dtype=torch.float32), self._first_view(batch.views)
                )
                free = free.cpu().numpy().reshape(B, S, -1)
                vox_l.append(vox_j)
                ok_l.append(occ & above & ~free)
            vox, comp_ok = np.concatenate(vox_l, 2), np.concatenate(ok_l, 2)
        for b in range(B):
            for s in range(S):
                if not valid[b, s]:
                    continue
                obs = pts[b][mem[b, s]]
                if drop_observed > 0 and comp_ok is not None and comp_ok[b, s].any():
                    keep = rng.random(len(obs)) >= drop_observed
                    obs = obs[keep] if keep.sum() >= 3 else obs
                cloud = obs
                if comp_ok is not None:
                    comp = vox[b, s][comp_ok[b, s]]
                    if len(comp) and ob.completion_max_dist_m > 0:  # completion grows the observed part, no islands
                        dist, _ = cKDTree(obs).query(comp, k=1, distance_upper_bound=ob.completion_max_dist_m)
                        comp = comp[np.isfinite(dist)]
                    n_comp[b, s] = len(comp)
                    cloud = np.concatenate([obs, comp], 0) if len(comp) else obs
                on_table = ob.box_on_table and (
                    ob.box_on_table_max_gap_m <= 0 or float(obs[:, 2].min()) <= ob.box_on_table_max_gap_m
                )
                if on_table:  # objects rest on the table: their footprint reaches the plane (z = 0)
                    cloud = with_footprint(cloud)
                ref = None if reference is None else reference[b, s]
                if ob.box_rotation_from == "observed" and cloud is not obs:
                    # the completion voxels lie on a lattice aligned with the table axes, which pulls the
                    # minimum-volume rotation towards those axes: the rotation comes from the observed
                    # points (with their footprint), the extents from every point in that frame
                    base = with_footprint(obs) if on_table else obs
                    rot = min_volume_box(
                        base, level=level, beta=ob.box_beta, reference=ref, refine_steps=refine, rng=rng
                    ).R
                    q = cloud @ rot
                    lo, hi = q.min(axis=0), q.max(axis=0)
                    R[b, s], T[b, s], size[b, s] = rot, rot @ ((lo + hi) / 2.0), hi - lo
                else:
                    fit = min_volume_box(
                        cloud, level=level, beta=ob.box_beta, reference=ref, refine_steps=refine, rng=rng
                    )
                    R[b, s], T[b, s], size[b, s] = fit.R, fit.center, fit.size
        return SlotPoses(valid=valid, R=R, T=T, size=size, seed_pos=seed_pos, n_comp=n_comp)

    @staticmethod
    def alternative_seeds(batch: Batch, members: torch.Tensor, seeds: torch.Tensor, n: int) -> list[torch.Tensor]:
        """n further seeds (B, S) per slot, each a member point of the slot: first the member nearest
        the slot's centroid, then the members farthest from the seeds so far (farthest-point order);
        deterministic. Slots without members keep their seed. Each seed centres another voxel
        grid, so the union of their occupied voxels samples the completed shape more finely (the
        way to do so for a shape-GRAF trained at its voxel centres only; with train.voxel_jitter a
        finer voxels_infer grid does it too)."""
        pts = batch.points  # (B, N, 3)
        chosen = [torch.gather(pts, 1, seeds[..., None].expand(-1, -1, 3))]  # (B, S, 3)
        m = members.float()
        centroid = torch.einsum("bsn,bnc->bsc", m, pts) / m.sum(-1, keepdim=True).clamp(min=1.0)
        dc = torch.linalg.norm(pts[:, None] - centroid[:, :, None], dim=-1)
        dc = torch.where(members, dc, torch.full_like(dc, float("inf")))
        alt0 = torch.where(members.any(-1), dc.argmin(-1), seeds)
        out = [alt0]
        chosen.append(torch.gather(pts, 1, alt0[..., None].expand(-1, -1, 3)))
        for _ in range(n - 1):
            d = torch.stack([torch.linalg.norm(pts[:, None] - c[:, :, None], dim=-1) for c in chosen], 0).amin(
                0
            )  # (B, S, N)
            d = torch.where(members, d, torch.full_like(d, -1.0))
            alt = torch.where(members.any(-1), d.argmax(-1), seeds)
            out.append(alt)
            chosen.append(torch.gather(pts, 1, alt[..., None].expand(-1, -1, 3)))
        return out

    @staticmethod
    def _first_view(views: Views) -> Views:
        return Views(views.depth[:, :1], views.K[:, :1], views.T_cam_table[:, :1])

    def shape_completion(
        self, batch: Batch, feat: torch.Tensor, w: torch.Tensor, seeds: torch.Tensor, grid: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """e_k from the seed-centred canonical points (R = I) and the shape-GRAF logits at the voxels
        grid (V, 3) in [-1, 1]^3 (default self.grid(): the S^3 centres)."""
        B, S, N = w.shape
        seed_pos = torch.gather(batch.points, 1, seeds[..., None].expand(-1, -1, 3))  # T_k = seed: (B, S, 3)
        eye = torch.eye(3, device=w.device).expand(B, S, 3, 3)
        p0 = self._canon(batch.points, seed_pos, eye)  # (B, S, N, 3)
        e_mu, _ = self.encode(self.shape_enc, p0, batch, feat, w)
        vox = (self.grid() if grid is None else grid)[None, None].expand(
            B, S, -1, -1
        )  # canonical voxel centres (B, S, V, 3)
        logits, _ = self.graf(self.shape_graf, e_mu, vox)
        return logits, seed_pos

    # ------------------------------------------------------------------ training
    def forward(self, batch: Batch, generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        """Training losses for one batch (needs the query points)."""
        cfg, lc, ob = self.cfg, self.cfg.loss, self.cfg.object
        emb = self.embed(batch, generator)
        masks, seeds, active, feat = emb["masks"], emb["seeds"], emb["active"], emb["feat"]
        B, N, _ = masks.shape
        S = cfg.segmentation.n_slots
        w = masks[..., 1 : S + 1].detach().permute(0, 2, 1)  # no_grad(m_k): (B, S, N)
        members = self.slot_members(masks.detach(), active)
        grid = self.voxel_grid  # (V, 3) the S^3 voxel centres ...
        if (
            cfg.train.voxel_jitter
        ):  # ... or one uniform point in each voxel, so the shape-GRAF learns between the centres
            grid = grid + (torch.rand(grid.shape, generator=generator) - 0.5) * (2.0 / ob.voxels)
        shape_logits, seed_pos = self.shape_completion(batch, feat, w, seeds, grid)  # (B, S, V)
        poses = self.fit_poses(
            batch, members, seeds, shape_logits if ob.shape_completion else None, ob.so3_level_train, 0, grid=grid
        )
        R = torch.as_tensor(poses.R, dtype=torch.float32)
        T = torch.as_tensor(poses.T, dtype=torch.float32)
        valid = torch.as_tensor(poses.valid)
        # object latents z_k (reparameterised)
        p1 = self._canon(batch.points, T, R)
        z_mu, z_lv = self.encode(self.obj_enc, p1, batch, feat, w)
        z = z_mu + torch.randn(z_mu.shape, generator=generator) * (0.5 * z_lv).exp()
        bg_mu, bg_lv = self.bg_enc(
            batch.bg_points / self.extent,
            batch.bg_colors,
            batch.bg_points[..., :0],
            torch.ones_like(batch.bg_points[..., 0]),
        )
        z_bg = bg_mu + torch.randn(bg_mu.shape, generator=generator) * (0.5 * bg_lv).exp()

        # queries: input points (for L_att) + multi-view surface points (L_obs)
        q = torch.cat([batch.points, batch.surf], 1)  # (B, Q, 3)
        x = torch.cat([batch.colors, batch.surf_rgb], 1)
        obj_logit, obj_rgb = self.graf(self.obj_graf, z, self._canon(q, T, R))  # (B, S, Q), (B, S, Q, 3)
        obj_logit = torch.where(valid[..., None], obj_logit, torch.full_like(obj_logit, -10.0))
        bg_logit, bg_rgb = self.bg_graf(z_bg, q)  # (B, Q), (B, Q, 3)
        logits = torch.cat([bg_logit[:, None], obj_logit], 1)  # (B, S + 1, Q): k = 0 is the background
        rgbs = torch.cat([bg_rgb[:, None], obj_rgb], 1)  # (B, S + 1, Q, 3)
        phi_scene = torch.tanh(F.softplus(logits).sum(1))  # eq. 6.4: (B, Q)
        log_w = torch.log_softmax(logits, 1)  # log softmax_K(sigma_k)
        hat_phi = phi_scene[:, None] * log_w.exp()  # eq. 6.5 weights: (B, S + 1, Q)

        # eq. 6.6: -log(phi_scene * (sum_k N(x | c_k) hat_phi_k)^eta), eta ~ Ber(phi_scene)
        sd = lc.sigma_std
        log_n = (-0.5 * ((x[:, None] - rgbs) / sd) ** 2 - math.log(sd) - 0.5 * LOG_2PI).sum(-1)  # (B, S + 1, Q)
        log_phi = torch.log(phi_scene.clamp_min(1e-5))
        log_mix = log_phi + torch.logsumexp(log_w + log_n, 1)
        eta = torch.bernoulli(phi_scene.detach(), generator=generator)
        l_obs = -(log_phi + eta * log_mix)[:, N:].mean()

        # eq. 6.9 on the input points
        m_in = masks  # (B, N, S + 2)
        hp = hat_phi[:, :, :N].permute(0, 2, 1)  # (B, N, S + 1)
        l_att = ((m_in[..., : S + 1] - hp) ** 2).sum(-1).mean() + (
            (m_in[..., S + 1] - (1 - phi_scene[:, :N])) ** 2
        ).mean()
        l_scope = m_in[..., S + 1].mean()

        # eq. 6.7: background at empty ray points; objects at their free voxels
        bg_empty, _ = self.bg_graf(z_bg, batch.empty)
        l_empty_bg = occupancy(bg_empty).mean() / lc.rho_empty
        half = ob.box_size_m / 2.0
        vox_world = seed_pos.detach()[:, :, None] + grid[None, None] * half  # (B, S, V, 3)
        Vn = vox_world.shape[2]
        free = free_space(vox_world.reshape(B, S * Vn, 3), batch.views).view(B, S, Vn)
        vox_obj_logit, _ = self.graf(
            self.obj_graf, z, torch.einsum("bsji,bsvj->bsvi", R, vox_world - T[:, :, None]) * (2.0 / ob.box_size_m)
        )
        phi_vox = occupancy(vox_obj_logit)  # (B, S, V)
        fw = (free & valid[..., None]).float()
        l_empty_obj = -(torch.log((1 - phi_vox).clamp_min(1e-4)) * fw).sum() / fw.sum().clamp_min(1.0)
        l_empty = l_empty_bg + l_empty_obj

        # eq. 6.8: distil the object-GRAF occupancy into the shape-GRAF at the shape voxels
        vw = valid[..., None].float().expand_as(phi_vox)
        l_shape = (bernoulli_kl(phi_vox.detach(), occupancy(shape_logits)) * vw).sum() / vw.sum().clamp_min(1.0)

        # sparsity (Cauchy) at random workspace points, and KL of the latents
        sp_logit_bg, _ = self.bg_graf(z_bg, batch.sparse)
        sp_obj, _ = self.graf(self.obj_graf, z, self._canon(batch.sparse, T, R))
        sp_obj = torch.where(valid[..., None], sp_obj, torch.full_like(sp_obj, -10.0))
        sp_phi = torch.tanh(F.softplus(torch.cat([sp_logit_bg[:, None], sp_obj], 1)).sum(1))
        l_sparsity = torch.log1p(2.0 * sp_phi**2).mean()
        kl = 0.5 * (z_mu**2 + z_lv.exp() - 1 - z_lv).sum(-1)  # (B, S)
        l_kl = (kl * valid.float()).sum() / valid.float().sum().clamp_min(1.0)
        l_kl = l_kl + 0.5 * (bg_mu**2 + bg_lv.exp() - 1 - bg_lv).sum(-1).mean()

        # neighbouring points share a slot where the surface cue joins them, not across a concave crease
        l_boundary = torch.zeros(())
        if lc.w_boundary > 0:
            if batch.cam is None:
                raise ValueError("loss.w_boundary > 0 needs the input view's camera centre (Batch.cam)")
            nbr, join, cut = surface_pairs(batch.points, batch.cam)
            l_boundary = slot_sharing_loss(masks, nbr, join, cut)

        loss = (
            lc.w_obs * l_obs
            + lc.w_empty * l_empty
            + lc.w_shape * l_shape
            + lc.w_att * l_att
            + lc.w_sparsity * l_sparsity
            + lc.w_kl * l_kl
            + lc.w_scope * l_scope
            + lc.w_boundary * l_boundary
        )
        return {
            "loss": loss,
            "obs": l_obs.detach(),
            "empty": l_empty.detach(),
            "shape": l_shape.detach(),
            "att": l_att.detach(),
            "sparsity": l_sparsity.detach(),
            "kl": l_kl.detach(),
            "scope": l_scope.detach(),
            "boundary": l_boundary.detach(),
            "n_valid": valid.float().sum(1).mean(),
            "sigma": self.kernel_log_sigma().detach().exp(),
        }

    # ------------------------------------------------------------------ inference
    @torch.no_grad()
    def infer(
        self,
        batch: Batch,
        generator: torch.Generator | None = None,
        reference: np.ndarray | None = None,
        fixed_seeds: torch.Tensor | None = None,
    ) -> dict[str, object]:
        """Segment, pose and encode. Returns numpy: labels (B, N) in 0..S (0 = background / unexplained),
        poses (SlotPoses), z (B, S, Z) means, masks (B, N, S + 2)."""
        ob = self.cfg.object
        emb = self.embed(batch, generator, fixed_seeds)
        masks, seeds, active, feat = emb["masks"], emb["seeds"], emb["active"], emb["feat"]
        S = self.cfg.segmentation.n_slots
        w = masks[..., 1 : S + 1].permute(0, 2, 1)
        members = self.slot_members(masks, active)
        shape_logits = None
        extra = []
        if ob.shape_completion:
            shape_logits, _ = self.shape_completion(batch, feat, w, seeds)
            if ob.completion_seeds > 1:
                extra = [
                    (self.shape_completion(batch, feat, w, alt)[0], alt)
                    for alt in self.alternative_seeds(batch, members, seeds, ob.completion_seeds - 1)
                ]
        poses = self.fit_poses(
            batch,
            members,
            seeds,
            shape_logits,
            ob.so3_level_infer,
            ob.box_refine_steps,
            drop_observed=ob.drop_observed,
            reference=reference,
            extra_completions=extra,
        )
        R = torch.as_tensor(poses.R, dtype=torch.float32)
        T = torch.as_tensor(poses.T, dtype=torch.float32)
        z_mu, _ = self.encode(self.obj_enc, self._canon(batch.points, T, R), batch, feat, w)
        raw = masks.argmax(-1)  # (B, N): 0 background, 1..S slots, S + 1 redundant scope
        valid = torch.as_tensor(poses.valid)
        ok = torch.gather(torch.cat([torch.zeros_like(valid[:, :1]), valid, torch.zeros_like(valid[:, :1])], 1), 1, raw)
        lab = torch.where(ok, raw, torch.zeros_like(raw))
        bg_mu, _ = self.bg_enc(
            batch.bg_points / self.extent,
            batch.bg_colors,
            batch.bg_points[..., :0],
            torch.ones_like(batch.bg_points[..., 0]),
        )
        return {
            "labels": lab.numpy(),
            "raw_labels": raw.numpy(),
            "poses": poses,
            "seeds": seeds.numpy(),
            "z": z_mu.numpy(),
            "masks": masks.numpy(),
            "z_bg": bg_mu,
            "z_t": z_mu,
            "R_t": R,
            "T_t": T,
        }

    @torch.no_grad()
    def query_scene(
        self,
        z: torch.Tensor,
        R: torch.Tensor,
        T: torch.Tensor,
        valid: torch.Tensor,
        z_bg: torch.Tensor,
        q: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Composed scene at table-frame queries q (B, Q, 3): phi_scene (B, Q), rgb (B, Q, 3), per-component logits."""
        obj_logit, obj_rgb = self.graf(self.obj_graf, z, self._canon(q, T, R))
        obj_logit = torch.where(valid[..., None], obj_logit, torch.full_like(obj_logit, -10.0))
        bg_logit, bg_rgb = self.bg_graf(z_bg, q)
        logits = torch.cat([bg_logit[:, None], obj_logit], 1)
        rgbs = torch.cat([bg_rgb[:, None], obj_rgb], 1)
        phi = torch.tanh(F.softplus(logits).sum(1))
        wts = torch.softmax(logits, 1)
        rgb = (wts[..., None] * rgbs).sum(1)
        return phi, rgb, logits
