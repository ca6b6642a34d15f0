"""Network modules of DreamUp3D in plain PyTorch (no CUDA-only extensions).

- ``KPConv``: kernel-point convolution with linear correlation h = max(0, 1 - |y - x_k| / sigma)
  over kNN neighbourhoods (Thomas et al. 2019, rigid kernel);
- ``PointUNet``: KPConv U-Net with farthest-point strided levels and nearest-neighbour upsampling;
- ``icsbp``: instance-colouring stick-breaking process (eq. 5.1-5.3) in fp32;
- ``PointEncoder``: PointNet-style mask-weighted encoder of canonical points + masked features;
- ``TriplaneGRAF``: latent -> three feature planes -> MLP -> occupancy logit (+ colour);
- ``PlaneGRAF``: the background GRAF, constrained to the table plane.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn


def knn(query: torch.Tensor, support: torch.Tensor, k: int) -> torch.Tensor:
    """Indices (B, M, k) of the k nearest support points (B, N, 3) of each query (B, M, 3)."""
    d = torch.cdist(query.float(), support.float())  # (B, M, N)
    return d.topk(min(k, support.shape[1]), dim=-1, largest=False).indices


def gather(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """x (B, N, C), idx (B, M, k) -> (B, M, k, C)."""
    B, M, k = idx.shape
    flat = idx.reshape(B, M * k, 1).expand(-1, -1, x.shape[-1])
    return torch.gather(x, 1, flat).reshape(B, M, k, x.shape[-1])


@torch.no_grad()
def farthest_point_sample(pts: torch.Tensor, m: int, generator: torch.Generator | None = None) -> torch.Tensor:
    """(B, m) indices of farthest-point samples of (B, N, 3); the first point is random."""
    B, N, _ = pts.shape
    idx = torch.zeros(B, m, dtype=torch.long, device=pts.device)
    dist = torch.full((B, N), float("inf"), device=pts.device)
    cur = torch.randint(0, N, (B,), generator=generator, device=pts.device)
    ar = torch.arange(B, device=pts.device)
    p = pts.float()
    for i in range(m):
        idx[:, i] = cur
        d = ((p - p[ar, cur][:, None]) ** 2).sum(-1)
        dist = torch.minimum(dist, d)
        cur = dist.argmax(dim=1)
    return idx


def kernel_points(n: int, radius: float) -> torch.Tensor:
    """(n, 3): one point at the centre and n - 1 on a Fibonacci shell at 2/3 of the radius."""
    pts = [torch.zeros(3)]
    m = n - 1
    golden = math.pi * (3.0 - math.sqrt(5.0))
    for i in range(m):
        y = 1.0 - 2.0 * (i + 0.5) / m
        r = math.sqrt(max(0.0, 1.0 - y * y))
        th = golden * i
        pts.append(torch.tensor([math.cos(th) * r, y, math.sin(th) * r]) * (2.0 / 3.0) * radius)
    return torch.stack(pts)


class KPConv(nn.Module):
    """Rigid KPConv: out_i = sum_{j in N(i)} sum_k h(p_j - p_i, x_k) W_k f_j, then norm + LeakyReLU."""

    def __init__(self, c_in: int, c_out: int, radius: float, n_kernel: int = 15):
        super().__init__()
        self.register_buffer("kp", kernel_points(n_kernel, radius))  # (Kp, 3)
        self.sigma = radius / 2.0
        self.weight = nn.Parameter(torch.randn(n_kernel, c_in, c_out) * math.sqrt(2.0 / (n_kernel * c_in)))
        self.norm = nn.GroupNorm(min(8, c_out), c_out)

    def forward(self, q: torch.Tensor, s: torch.Tensor, f: torch.Tensor, nbr: torch.Tensor) -> torch.Tensor:
        """q (B, M, 3) query points, s (B, N, 3) support, f (B, N, C) features, nbr (B, M, k) -> (B, M, C_out)."""
        B, M, k = nbr.shape
        rel = gather(s, nbr) - q[:, :, None]  # (B, M, k, 3)
        d = torch.linalg.norm(rel[:, :, :, None, :] - self.kp, dim=-1)  # (B, M, k, Kp)
        h = torch.clamp(1.0 - d / self.sigma, min=0.0)
        fn = gather(f, nbr)  # (B, M, k, C)
        wf = torch.einsum("bmkp,bmkc->bmpc", h.to(fn.dtype), fn)  # (B, M, Kp, C)
        out = torch.einsum("bmpc,pcd->bmd", wf, self.weight.to(wf.dtype)) / k  # (B, M, C_out)
        out = self.norm(out.transpose(1, 2)).transpose(1, 2)
        return F.leaky_relu(out, 0.1)


def mlp(sizes: list[int], last_act: bool = False) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2 or last_act:
            layers.append(nn.LeakyReLU(0.1))
    return nn.Sequential(*layers)


class PointUNet(nn.Module):
    """KPConv U-Net on (xyz, rgb, height): levels N, N/s, N/s^2, ...; decoded back to N points."""

    def __init__(self, channels: tuple[int, ...], stride: int, k: int, n_kernel: int, radius: float, out_dim: int):
        super().__init__()
        self.stride, self.k = stride, k
        c_in = 3 + 1 + 1  # rgb, height above the table, constant
        self.enc0 = KPConv(c_in, channels[0], radius, n_kernel)
        self.enc0b = KPConv(channels[0], channels[0], radius, n_kernel)
        self.down = nn.ModuleList()
        self.enc = nn.ModuleList()
        for i in range(1, len(channels)):
            r = radius * 2**i
            self.down.append(KPConv(channels[i - 1], channels[i], r, n_kernel))  # strided conv
            self.enc.append(KPConv(channels[i], channels[i], r, n_kernel))
        self.up = nn.ModuleList()
        for i in range(len(channels) - 1, 0, -1):
            self.up.append(mlp([channels[i] + channels[i - 1], channels[i - 1]], last_act=True))
        self.out = nn.Linear(channels[0], out_dim)

    def forward(self, pts: torch.Tensor, rgb: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """pts (B, N, 3) table frame, rgb (B, N, 3) -> zeta (B, N, D)."""
        B, N, _ = pts.shape
        f = torch.cat([rgb, pts[..., 2:3] * 10.0, torch.ones_like(pts[..., :1])], -1)  # (B, N, 5)
        nbr = knn(pts, pts, self.k)
        f = self.enc0(pts, pts, f, nbr)
        f = self.enc0b(pts, pts, f, nbr)
        levels = [(pts, f)]
        cur_p = pts
        for down, enc in zip(self.down, self.enc):
            m = max(cur_p.shape[1] // self.stride, 4)
            sel = farthest_point_sample(cur_p, m, generator)  # (B, m)
            q = torch.gather(cur_p, 1, sel[..., None].expand(-1, -1, 3))  # (B, m, 3)
            f = down(q, cur_p, f, knn(q, cur_p, self.k))
            nbr_q = knn(q, q, self.k)
            f = enc(q, q, f, nbr_q)
            cur_p = q
            levels.append((q, f))
        for i, up in enumerate(self.up):  # decode: nearest-neighbour upsampling + skip
            p_fine, f_fine = levels[-2 - i]
            nn_idx = knn(p_fine, cur_p, 1)  # (B, M_fine, 1)
            f_up = gather(f, nn_idx)[:, :, 0]  # (B, M_fine, C)
            f = up(torch.cat([f_up, f_fine], -1))
            cur_p = p_fine
        return self.out(f)  # zeta: (B, N, D)


def icsbp(c: torch.Tensor, scope0: torch.Tensor, n_slots: int, log_sigma: torch.Tensor,
          generator: torch.Generator | None = None, eps: float = 1e-6, fixed_seeds: torch.Tensor | None = None
          ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Instance-colouring stick-breaking (fp32).

    c: (B, N, D) clustering embedding; scope0: (B, N) initial scope s_0 = p_obj.
    Returns masks (B, N, n_slots + 1) whose last channel is the redundant scope m_K,
    seeds (B, n_slots) point indices, active (B, n_slots) float (0 = idle slot).
    With the background mask m_0 = 1 - s_0 in front, masks sum to one.
    fixed_seeds: (B, F) point indices used as the seeds of the first F slots (-1 = sample), as ObPose reuses
    the seeds of the first frame of a video for the later frames (slot identity over time).
    """
    c = c.float()
    B, N, _ = c.shape
    s = scope0.float().clamp(eps, 1.0 - eps)  # (B, N)
    sigma = log_sigma.float().exp()
    ar = torch.arange(B, device=c.device)
    masks, seeds, active = [], [], []
    for k in range(n_slots):
        u = torch.rand(B, N, generator=generator, device=c.device)
        seed = torch.argmax(u * s.detach(), dim=1)  # (B,)
        draw = torch.rand(B, N, generator=generator, device=c.device) < s.detach()
        act = draw.any(dim=1).float()  # a Bernoulli(s) draw that selects no point = idle slot
        if fixed_seeds is not None and k < fixed_seeds.shape[1]:
            use = fixed_seeds[:, k] >= 0
            seed = torch.where(use, fixed_seeds[:, k].clamp_min(0), seed)
            act = torch.where(use, torch.ones_like(act), act)
        d2 = ((c - c[ar, seed][:, None]) ** 2).sum(-1)  # (B, N)
        alpha = torch.exp(-d2 / sigma).clamp(eps, 1.0 - eps)
        m = s * alpha * act[:, None]
        s = s * (1.0 - alpha) ** act[:, None]
        masks.append(m)
        seeds.append(seed)
        active.append(act)
    masks.append(s)  # the redundant scope
    return torch.stack(masks, -1), torch.stack(seeds, 1), torch.stack(active, 1)


class PointEncoder(nn.Module):
    """Mask-weighted PointNet: (canonical xyz, features, weight) -> Gaussian (mu, logvar) of size out."""

    def __init__(self, c_feat: int, hidden: int, out: int):
        super().__init__()
        self.point = mlp([3 + 3 + c_feat, hidden, hidden], last_act=True)
        self.head = mlp([2 * hidden, hidden, 2 * out])

    def forward(self, p: torch.Tensor, rgb: torch.Tensor, f: torch.Tensor, w: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """p (M, N, 3) canonical points, rgb (M, N, 3), f (M, N, C), w (M, N) weights -> mu, logvar (M, out)."""
        h = self.point(torch.cat([p, rgb, f], -1))  # (M, N, H)
        w = w[..., None].to(h.dtype)
        mean = (h * w).sum(1) / w.sum(1).clamp_min(1e-3)
        mx = (h * w).max(1).values  # max over mask-weighted point features
        mu, logvar = self.head(torch.cat([mean, mx], -1)).chunk(2, -1)
        return mu, logvar.clamp(-8.0, 4.0)


class TriplaneGRAF(nn.Module):
    """Latent (M, Z) -> tri-plane features; query (M, Q, 3) in [-1, 1]^3 -> logit (M, Q) [, rgb (M, Q, 3)]."""

    def __init__(self, z_dim: int, res: int, channels: int, hidden: int, color: bool):
        super().__init__()
        self.res, self.ch, self.color = res, channels, color
        self.to_planes = nn.Linear(z_dim, 3 * channels * res * res)
        self.dec = mlp([channels + 3 + z_dim, hidden, hidden, 1 + (3 if color else 0)])

    def forward(self, z: torch.Tensor, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        M, Q, _ = q.shape
        planes = self.to_planes(z).view(M * 3, self.ch, self.res, self.res)  # (3M, C, R, R)
        grids = torch.stack([q[..., [0, 1]], q[..., [0, 2]], q[..., [1, 2]]], 1)  # (M, 3, Q, 2)
        feat = F.grid_sample(planes, grids.reshape(M * 3, Q, 1, 2).to(planes.dtype), mode="bilinear",
                             padding_mode="border", align_corners=False)  # (3M, C, Q, 1)
        feat = feat.view(M, 3, self.ch, Q).sum(1).transpose(1, 2)  # (M, Q, C)
        out = self.dec(torch.cat([feat, q.to(feat.dtype), z[:, None].expand(-1, Q, -1).to(feat.dtype)], -1))
        logit = out[..., 0]
        # outside its cube the object does not exist
        outside = (q.abs() > 1.0).any(-1)
        logit = torch.where(outside, torch.full_like(logit, -10.0), logit)
        rgb = torch.sigmoid(out[..., 1:]) if self.color else None
        return logit, rgb


class PlaneGRAF(nn.Module):
    """Background GRAF constrained to the table plane: a slab of learned sharpness around height 0,
    coloured by a 2D feature plane over (x, y) decoded from z_bg."""

    def __init__(self, z_dim: int, res: int, channels: int, hidden: int, thickness: float, extent: float):
        super().__init__()
        self.res, self.ch, self.thickness, self.extent = res, channels, thickness, extent
        self.to_plane = nn.Linear(z_dim, channels * res * res)
        self.dec = mlp([channels + 2 + z_dim, hidden, 3])
        self.log_sharp = nn.Parameter(torch.tensor(math.log(4.0)))

    def forward(self, z: torch.Tensor, p: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """z (B, Z), p (B, Q, 3) table frame -> logit (B, Q), rgb (B, Q, 3)."""
        B, Q, _ = p.shape
        xy = (p[..., :2] / self.extent).clamp(-1.0, 1.0)
        plane = self.to_plane(z).view(B, self.ch, self.res, self.res)
        feat = F.grid_sample(plane, xy[:, :, None].to(plane.dtype), mode="bilinear", align_corners=False)
        feat = feat[..., 0].transpose(1, 2)  # (B, Q, C)
        rgb = torch.sigmoid(self.dec(torch.cat([feat, xy.to(feat.dtype), z[:, None].expand(-1, Q, -1).to(feat.dtype)], -1)))
        logit = self.log_sharp.exp() * (1.0 - p[..., 2].abs() / self.thickness)  # > 0 inside the slab
        return logit, rgb
