"""Orthographic cameras, a differentiable soft silhouette rasteriser, and a z-buffered shaded renderer.

The soft rasteriser follows SoftRas (Liu et al. 2019, the thesis's [21]): each face contributes to each
pixel a probability ``D = sigmoid(delta * d^2 / sigma)``, where d is the pixel's distance to the face's
projected edges and delta = +1 inside the face, -1 outside; the silhouette is the probability that at
least one face covers the pixel, ``1 - prod_f (1 - D_f)``, computed as ``1 - exp(-sum_f softplus(x_f))``
(``-log(1 - sigmoid(x)) = softplus(x)``), which is exact and stable. Everything is in normalised image
coordinates: the image spans [-1, 1] in both axes, +v up, rows top to bottom.

The shaded renderer (no gradients) draws the training images: the nearest face per pixel (z-buffer),
Lambert shading of the face normal, the tool's colour and a darker grip band near the origin.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch


@dataclass(frozen=True)
class OrthoCamera:
    """An orthographic camera looking at ``center``.

    azimuth_deg: around z; 0 = behind the tool (on the -y side) looking along +y, + to the right.
    elevation_deg: above the table plane. scale: half the image extent (m).
    """

    azimuth_deg: float
    elevation_deg: float
    center: tuple[float, float, float] = (0.0, 0.55, 0.0)
    scale: float = 0.8

    def axes(self) -> np.ndarray:
        """(3, 3) rows: image right, image up, viewing direction (into the scene)."""
        a, e = np.deg2rad(self.azimuth_deg), np.deg2rad(self.elevation_deg)
        eye = np.array([-np.sin(a) * np.cos(e), -np.cos(a) * np.cos(e), np.sin(e)])  # centre -> camera
        forward = -eye
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        up = np.cross(right, forward)
        return np.stack([right, up, forward])

    def to_vector(self) -> np.ndarray:
        return np.array([self.azimuth_deg, self.elevation_deg, *self.center, self.scale], dtype=np.float64)

    @staticmethod
    def from_vector(v: np.ndarray) -> OrthoCamera:
        v = [float(x) for x in v]
        return OrthoCamera(v[0], v[1], (v[2], v[3], v[4]), v[5])


def camera_matrices(cams: list[OrthoCamera], dtype: torch.dtype = torch.float32) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, 3, 3) axes scaled by 1/scale (right, up rows in image units; forward in metres), (B, 3) centres."""
    axes = []
    for c in cams:
        m = c.axes().copy()
        m[:2] /= c.scale
        axes.append(m)
    centers = [np.asarray(c.center, dtype=np.float64) for c in cams]
    return torch.tensor(np.stack(axes), dtype=dtype), torch.tensor(np.stack(centers), dtype=dtype)


def project(vertices: torch.Tensor, axes: torch.Tensor, centers: torch.Tensor) -> torch.Tensor:
    """vertices (B, V, 3) -> (B, V, 3): image u, image v (in [-1, 1] inside the image), depth (m)."""
    return torch.einsum("bvk,bjk->bvj", vertices - centers[:, None, :], axes)


def pixel_grid(res: int, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """(res * res, 2) pixel centres (u, v), row-major from the top-left pixel."""
    c = (torch.arange(res, dtype=dtype) * 2 + 1) / res - 1
    v, u = torch.meshgrid(-c, c, indexing="ij")
    return torch.stack([u.reshape(-1), v.reshape(-1)], dim=-1)


def soft_silhouette(verts2d: torch.Tensor, faces: torch.Tensor, res: int, sigma: float = 1e-4) -> torch.Tensor:
    """Differentiable silhouette (B, res, res) in [0, 1] of the triangles ``verts2d[:, faces]``.

    verts2d: (B, V, 2) image coordinates; faces: (F, 3) long. sigma: sharpness in squared image units
    (SoftRas's 1e-4 blurs about a third of a pixel at 64 x 64).

    Each face is evaluated only on the pixels of a square window around its bounding box, widened by
    the distance beyond which its term is below 1.3e-4 (softplus(-9) per face), so the result is the
    dense sum over all pixels (``soft_silhouette_dense``) up to such terms, at a fraction of the cost:
    tools are thin, and their faces cover a few pixels each.
    """
    b, f = verts2d.shape[0], faces.shape[0]
    tri = verts2d[:, faces]  # (B, F, 3, 2)
    with torch.no_grad():
        col = (tri[..., 0] + 1) * (res / 2) - 0.5  # pixel coordinates of the corners
        row = (1 - tri[..., 1]) * (res / 2) - 0.5
        margin = int(np.ceil(np.sqrt(WINDOW_CUTOFF * sigma) * res / 2))
        c0 = torch.floor(col.min(-1).values).long() - margin  # (B, F)
        r0 = torch.floor(row.min(-1).values).long() - margin
        extent = torch.maximum(col.max(-1).values - col.min(-1).values, row.max(-1).values - row.min(-1).values)
        w = int(min(res + 2 * margin, int(np.ceil(float(extent.max()))) + 2 * margin + 2))
        offs = torch.arange(w, device=verts2d.device)
        cols = (c0[..., None, None] + offs[None, None, None, :]).expand(b, f, w, w).reshape(b, f, w * w)
        rows = (r0[..., None, None] + offs[None, None, :, None]).expand(b, f, w, w).reshape(b, f, w * w)
        valid = (cols >= 0) & (cols < res) & (rows >= 0) & (rows < res)
        px = (2 * cols + 1).to(verts2d.dtype) / res - 1  # (B, F, W*W) pixel centres
        py = 1 - (2 * rows + 1).to(verts2d.dtype) / res
        flat = (torch.arange(b, device=verts2d.device)[:, None, None] * res * res + rows * res + cols)[valid]
    x = _signed_scaled_d2(tri, px, py, sigma)  # (B, F, W*W)
    vals = torch.nn.functional.softplus(x)[valid]
    acc = verts2d.new_zeros(b * res * res).index_add(0, flat, vals)
    return (1.0 - torch.exp(-acc)).reshape(b, res, res)


WINDOW_CUTOFF = 9.0  # d^2 / sigma beyond which a face's term (softplus(-9) = 1.2e-4) is left out


def soft_silhouette_dense(verts2d: torch.Tensor, faces: torch.Tensor, res: int, sigma: float = 1e-4) -> torch.Tensor:
    """The same silhouette summed over every pixel for every face (the reference; slow)."""
    b, f = verts2d.shape[0], faces.shape[0]
    tri = verts2d[:, faces]
    pix = pixel_grid(res, verts2d.dtype).to(verts2d.device)
    px = pix[:, 0].expand(b, f, -1)
    py = pix[:, 1].expand(b, f, -1)
    acc = torch.nn.functional.softplus(_signed_scaled_d2(tri, px, py, sigma)).sum(1)
    return (1.0 - torch.exp(-acc)).reshape(b, res, res)


def _signed_scaled_d2(tri: torch.Tensor, px: torch.Tensor, py: torch.Tensor, sigma: float) -> torch.Tensor:
    """delta * d^2 / sigma for faces tri (B, F, 3, 2) at per-face pixels px, py (B, F, P): (B, F, P).

    d is the distance to the nearest edge; delta is +1 inside the face (all edge cross products of one
    sign, whichever the face's winding), -1 outside. Written per component: no (..., 2) intermediates.
    """
    d2_min = None
    pos = neg = None
    for k in range(3):
        ax, ay = tri[:, :, k, 0, None], tri[:, :, k, 1, None]  # (B, F, 1)
        ex = tri[:, :, (k + 1) % 3, 0, None] - ax
        ey = tri[:, :, (k + 1) % 3, 1, None] - ay
        inv = 1.0 / (ex * ex + ey * ey).clamp_min(1e-12)
        wx, wy = px - ax, py - ay
        t = ((wx * ex + wy * ey) * inv).clamp(0.0, 1.0)
        dx, dy = wx - t * ex, wy - t * ey
        d2 = dx * dx + dy * dy
        d2_min = d2 if d2_min is None else torch.minimum(d2_min, d2)
        cross = ex * wy - ey * wx
        pos = (cross > 0) if pos is None else pos & (cross > 0)
        neg = (cross < 0) if neg is None else neg & (cross < 0)
    return torch.where(pos | neg, d2_min, -d2_min) / sigma


@torch.no_grad()
def shaded_image(
    vertices: np.ndarray,
    faces: np.ndarray,
    cam: OrthoCamera,
    res: int,
    color: tuple[float, float, float],
    grip_length: float = 0.12,
    light: tuple[float, float, float] = (0.3, -0.5, 0.8),
    background: float = 1.0,
    supersample: int = 2,
) -> tuple[np.ndarray, np.ndarray]:
    """(rgb (res, res, 3) uint8, silhouette (res, res) uint8 0/255) of a mesh seen by ``cam``.

    The grip band (tool-frame y < grip_length) is drawn at half brightness, so the held end is visible.
    Rendered at ``supersample`` x the resolution and averaged (anti-aliased edges). Each face is
    rasterised in a window around its bounding box; a z-buffer keeps the nearest face per pixel.
    """
    r = res * supersample
    v = torch.tensor(vertices, dtype=torch.float64)
    f = torch.tensor(faces, dtype=torch.long)
    axes, centers = camera_matrices([cam], torch.float64)
    p = project(v[None], axes, centers)[0]  # (V, 3)
    tri = p[f]  # (F, 3, 3)
    n_f = tri.shape[0]
    col = (tri[..., 0] + 1) * (r / 2) - 0.5
    row = (1 - tri[..., 1]) * (r / 2) - 0.5
    c0 = torch.floor(col.min(-1).values).long()
    r0 = torch.floor(row.min(-1).values).long()
    ext = torch.maximum(col.max(-1).values - col.min(-1).values, row.max(-1).values - row.min(-1).values)
    w = int(min(r, float(ext.max()) + 3))
    offs = torch.arange(w)
    cols = (c0[:, None, None] + offs[None, None, :]).expand(n_f, w, w).reshape(n_f, -1)
    rows = (r0[:, None, None] + offs[None, :, None]).expand(n_f, w, w).reshape(n_f, -1)
    px = (2 * cols + 1).double() / r - 1
    py = 1 - (2 * rows + 1).double() / r
    a, b, c = tri[:, 0, :2], tri[:, 1, :2], tri[:, 2, :2]
    den = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])  # (F,)
    ok = den.abs() > 1e-12
    den = torch.where(ok, den, torch.ones_like(den))[:, None]
    w1 = ((px - a[:, 0:1]) * (c[:, 1:2] - a[:, 1:2]) - (py - a[:, 1:2]) * (c[:, 0:1] - a[:, 0:1])) / den
    w2 = ((b[:, 0:1] - a[:, 0:1]) * (py - a[:, 1:2]) - (b[:, 1:2] - a[:, 1:2]) * (px - a[:, 0:1])) / den
    w0 = 1 - w1 - w2
    inside = (w0 >= 0) & (w1 >= 0) & (w2 >= 0) & ok[:, None]
    inside &= (cols >= 0) & (cols < r) & (rows >= 0) & (rows < r)
    depth = w0 * tri[:, 0, 2:3] + w1 * tri[:, 1, 2:3] + w2 * tri[:, 2, 2:3]  # (F, W*W)
    flat = rows * r + cols
    fi, k = torch.nonzero(inside, as_tuple=True)
    pix_idx, d = flat[fi, k], depth[fi, k]
    zbuf = torch.full((r * r,), float("inf"), dtype=torch.float64).scatter_reduce(0, pix_idx, d, "amin")
    front = d <= zbuf[pix_idx]
    # Lambert shading of the face normal (tool frame) plus ambient; the grip band at half brightness
    tv = v[f]
    n = torch.linalg.cross(tv[:, 1] - tv[:, 0], tv[:, 2] - tv[:, 0])
    n = n / n.norm(dim=1, keepdim=True).clamp_min(1e-12)
    lvec = torch.tensor(light, dtype=torch.float64)
    shade = 0.35 + 0.65 * (n @ (lvec / lvec.norm())).abs()  # (F,)
    y_hit = w0[fi, k] * tv[fi, 0, 1] + w1[fi, k] * tv[fi, 1, 1] + w2[fi, k] * tv[fi, 2, 1]
    value = shade[fi] * torch.where(y_hit < grip_length, 0.5, 1.0)
    img = torch.full((r * r,), -1.0, dtype=torch.float64)
    img[pix_idx[front]] = value[front]
    hit = img >= 0
    colr = torch.tensor(color, dtype=torch.float64)
    rgb = torch.where(hit[:, None], img[:, None] * colr[None], torch.full((r * r, 3), background, dtype=torch.float64))
    rgb = rgb.reshape(res, supersample, res, supersample, 3).mean((1, 3))
    sil = hit.double().reshape(res, supersample, res, supersample).mean((1, 3))
    return (rgb.clamp(0, 1) * 255).round().byte().numpy(), ((sil >= 0.5).byte() * 255).numpy()
