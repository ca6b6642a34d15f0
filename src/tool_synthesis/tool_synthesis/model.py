"""The networks of thesis Fig. 3.2 and the losses of eq. 3.2-3.4.

- phi (``TaskEncoder``): task image I_G -> z_G, convolutional blocks (stride 1 then stride 2, ELU) and one
  convolution over the remaining map;
- psi (``ToolEncoder``): tool image I_T and silhouette I_S of one view -> z_T;
- psi' (``MeshDecoder``): z_T -> the template strip's vertices moved by predicted displacements (the
  topology is the template's, so every decoded mesh is closed);
- sigma (``Classifier``): the three-layer MLP on h_cat = [z_G, z_T] -> logits of failure / success.

The soft silhouette of the decoded mesh in a view (``render.soft_silhouette``) is compared with the
true one by the negative IoU (SoftRas's silhouette loss).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from tool_synthesis.config import LossConfig, ModelConfig
from tool_synthesis.geometry import template_mesh
from tool_synthesis.render import project, soft_silhouette


class TaskEncoder(nn.Module):
    """phi: (B, 3, R, R) in [0, 1] -> z_G (B, z_task)."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        k, pad = cfg.task_kernel, cfg.task_kernel // 2
        layers: list[nn.Module] = []
        c_in, size = 3, cfg.task_res
        for c in cfg.task_channels:
            layers += [nn.Conv2d(c_in, c, k, 1, pad), nn.ELU(), nn.Conv2d(c, c, k, 2, pad), nn.ELU()]
            c_in, size = c, (size + 1) // 2
        layers += [nn.Conv2d(c_in, cfg.z_task, size, 1, 0), nn.Flatten()]
        self.net = nn.Sequential(*layers)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.net(image)


class ToolEncoder(nn.Module):
    """psi: (B, 4, R, R) RGB + silhouette in [0, 1] -> z_T (B, z_tool) in the cube [-1, 1]^z_tool (tanh).

    A bounded latent space: imagination stays inside the same cube (imagine.py clamps to it), and
    training adds noise to z_T (LossConfig.latent_noise), so the decoder and the predictor are trained on
    a neighbourhood of every tool's latent rather than on isolated points.
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        c_in, size = 4, cfg.tool_res
        for i, c in enumerate(cfg.tool_channels):
            k = 5 if i == 0 else 3  # a wide first kernel, then 3 x 3 (a third of the cost of 5 x 5)
            layers += [nn.Conv2d(c_in, c, k, 2, k // 2), nn.BatchNorm2d(c), nn.ELU()]
            c_in, size = c, (size + 1) // 2
        layers += [
            nn.Flatten(),
            nn.Linear(c_in * size * size, cfg.tool_hidden),
            nn.ELU(),
            nn.Linear(cfg.tool_hidden, cfg.z_tool),
        ]
        self.net = nn.Sequential(*layers)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.net(image))


def uniform_laplacian(n_vertices: int, faces: np.ndarray) -> torch.Tensor:
    """(V, V) dense I - D^-1 A of the mesh graph."""
    adj = np.zeros((n_vertices, n_vertices), dtype=np.float32)
    for a, b in ((0, 1), (1, 2), (2, 0)):
        adj[faces[:, a], faces[:, b]] = 1
        adj[faces[:, b], faces[:, a]] = 1
    lap = np.eye(n_vertices, dtype=np.float32) - adj / adj.sum(1, keepdims=True)
    return torch.from_numpy(lap)


class MeshDecoder(nn.Module):
    """psi': z_T (B, z_tool) -> vertices (B, V, 3): the template strip deformed.

    The template is a straight stick of S = n_seg + 1 stations (four vertices each). The network moves
    every station's centre (dx, dy, dz from the template's) and scales its cross-section (half width and
    half thickness, by exp of a predicted log factor); each station's cross-section stays square to the
    centreline (its left normal is that of the centreline's tangent there, by central differences in the
    table plane). So every decoded mesh is a strip of the template's topology: closed, with rectangular
    cross-sections, and it cannot crumple the way free vertex offsets can. The output layer starts at
    zero: an untrained decoder gives the template.
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        tmpl = template_mesh(cfg.mesh_segments, cfg.template_length, cfg.template_width, cfg.thickness)
        self.n_stations = cfg.mesh_segments + 1
        self.register_buffer("template", torch.tensor(tmpl.vertices, dtype=torch.float32))
        self.register_buffer("faces", torch.tensor(tmpl.faces, dtype=torch.long))
        self.register_buffer("laplacian", uniform_laplacian(len(tmpl.vertices), tmpl.faces))
        stations = self.template.view(self.n_stations, 4, 3).mean(1)  # (S, 3) centres
        self.register_buffer("stations", stations)
        self.half_width = cfg.template_width / 2
        self.half_thickness = cfg.thickness / 2
        h1, h2 = cfg.decoder_hidden
        self.net = nn.Sequential(nn.Linear(cfg.z_tool, h1), nn.ELU(), nn.Linear(h1, h2), nn.ELU())
        self.out = nn.Linear(h2, 5 * self.n_stations)
        nn.init.zeros_(self.out.weight)  # start at the template
        nn.init.zeros_(self.out.bias)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        b = z.shape[0]
        out = self.out(self.net(z)).view(b, self.n_stations, 5)
        centre = self.stations[None] + out[..., :3]  # (B, S, 3)
        hw = self.half_width * torch.exp(out[..., 3:4].clamp(-4, 3))  # (B, S, 1)
        ht = self.half_thickness * torch.exp(out[..., 4:5].clamp(-4, 3))
        xy = centre[..., :2]
        ahead = torch.cat([xy[:, 1:], 2 * xy[:, -1:] - xy[:, -2:-1]], 1)
        behind = torch.cat([2 * xy[:, :1] - xy[:, 1:2], xy[:, :-1]], 1)
        tangent = ahead - behind  # (B, S, 2) central differences (one-sided at the ends)
        tangent = tangent / tangent.norm(dim=-1, keepdim=True).clamp_min(1e-6)
        left = torch.stack([-tangent[..., 1], tangent[..., 0], torch.zeros_like(tangent[..., 0])], -1)  # (B, S, 3)
        up = torch.zeros_like(left)
        up[..., 2] = 1.0
        verts = torch.stack(
            [
                centre + hw * left + ht * up,
                centre - hw * left + ht * up,
                centre - hw * left - ht * up,
                centre + hw * left - ht * up,
            ],
            2,
        )  # (B, S, 4, 3): left-top, right-top, right-bottom, left-bottom
        return verts.reshape(b, 4 * self.n_stations, 3)


class Classifier(nn.Module):
    """sigma: h_cat (B, z_task + z_tool) -> (B, 2) logits (failure, success)."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        h1, h2 = cfg.classifier_hidden
        self.net = nn.Sequential(
            nn.Linear(cfg.z_task + cfg.z_tool, h1), nn.ELU(), nn.Linear(h1, h2), nn.ELU(), nn.Linear(h2, 2)
        )

    def forward(self, h_cat: torch.Tensor) -> torch.Tensor:
        return self.net(h_cat)


class ToolSynthesisModel(nn.Module):
    """phi, psi, psi' and sigma of one trained setup (task-driven or task-unaware)."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.phi = TaskEncoder(cfg)
        self.psi = ToolEncoder(cfg)
        self.decoder = MeshDecoder(cfg)
        self.sigma = Classifier(cfg)

    @property
    def faces(self) -> torch.Tensor:
        return self.decoder.faces

    def encode_task(self, task_image: torch.Tensor) -> torch.Tensor:
        return self.phi(task_image)

    def encode_tool(self, rgb_sil: torch.Tensor) -> torch.Tensor:
        return self.psi(rgb_sil)

    def decode(self, z_tool: torch.Tensor) -> torch.Tensor:
        return self.decoder(z_tool)

    def logits(self, z_task: torch.Tensor, z_tool: torch.Tensor) -> torch.Tensor:
        return self.sigma(torch.cat([z_task, z_tool], dim=-1))

    def success(self, z_task: torch.Tensor, z_tool: torch.Tensor) -> torch.Tensor:
        """sigma(h_cat): the predicted probability that the tool solves the task, (B,)."""
        return torch.softmax(self.logits(z_task, z_tool), dim=-1)[:, 1]


# --- losses -------------------------------------------------------------------------------------
def silhouette_iou_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """1 - soft IoU per sample, averaged: pred, target (B, H, W) in [0, 1]."""
    inter = (pred * target).flatten(1).sum(1)
    union = (pred + target - pred * target).flatten(1).sum(1).clamp_min(1e-6)
    return (1.0 - inter / union).mean()


def laplacian_loss(vertices: torch.Tensor, decoder: MeshDecoder) -> torch.Tensor:
    """Squared uniform Laplacian of the displacement from the template, summed over vertices, averaged."""
    lap = torch.einsum("uv,bvk->buk", decoder.laplacian, vertices - decoder.template[None])
    return (lap * lap).sum((1, 2)).mean()


def reconstruction_loss(
    model: ToolSynthesisModel,
    vertices: torch.Tensor,
    axes: torch.Tensor,
    centers: torch.Tensor,
    silhouettes: torch.Tensor,
    cfg: LossConfig,
) -> tuple[torch.Tensor, dict[str, float]]:
    """Eq. 3.2: L_s + mu L_g. vertices (B, V, 3); axes (B, N, 3, 3), centers (B, N, 3), silhouettes
    (B, N, R, R) of the N views compared (the first is the other view j)."""
    b, n = silhouettes.shape[:2]
    res = silhouettes.shape[-1]
    v = vertices[:, None].expand(b, n, *vertices.shape[1:]).reshape(b * n, *vertices.shape[1:])
    p = project(v, axes.reshape(b * n, 3, 3), centers.reshape(b * n, 3))[..., :2]
    pred = soft_silhouette(p, model.faces, res, cfg.sil_sigma)
    l_s = silhouette_iou_loss(pred, silhouettes.reshape(b * n, res, res))
    l_g = laplacian_loss(vertices, model.decoder)
    return l_s + cfg.mu_laplacian * l_g, {"sil": float(l_s.detach()), "lap": float(l_g.detach())}
