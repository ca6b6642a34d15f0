"""Tool imagination (thesis eq. 3.5) and the random-walk baseline, batched over independent instances.

Activation maximisation: z_G = phi(I_G) and the warm start z_T = psi(I_T, I_S) of an unsuitable tool;
then z_T follows the gradient of L_task(sigma([z_G, z_T]), rho_s = 1) for at most ``max_steps`` steps or
until sigma reaches ``threshold``; the mesh psi'(z_T) is the imagined tool. Each instance of a batch has
its own z_T and stops on its own (the optimiser is elementwise, so a batch gives the same result as one
instance at a time).

z_T stays inside the cube [-1, 1]^D where psi's latents live (each step is clamped to it).

Random walk (the thesis's baseline): the same loop, but each step is a draw from an isotropic Gaussian
with mean 0 whose per-dimension spread is the size of the step the gradient method would take there
(|eta * gradient| for ``sgd``; Adam's step size for ``adam``), so both move at the same speed.

``Imaginer`` wraps one trained model for the command line and the node: an RGB task image in, a mesh,
the success estimate, the step count and the morph out. Bad input raises workcell.errors.InputError.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from tool_synthesis.config import ImagineConfig, ToolSynthConfig
from tool_synthesis.geometry import STICK, Mesh, ToolParams, tool_mesh
from tool_synthesis.model import ToolSynthesisModel
from tool_synthesis.render import OrthoCamera, shaded_image
from workcell.errors import InputError

# The default warm start: a short, thin stick seen from behind and above (unsuitable for nearly every task).
DEFAULT_START_TOOL = ToolParams(STICK, 0.3, 0.05, color=(0.55, 0.55, 0.6))
DEFAULT_START_VIEW = OrthoCamera(0.0, 55.0, (0.0, 0.5, 0.0), 0.7)


@dataclass
class Trajectory:
    """Result of a batched imagination: final z_T (B, D), steps taken (B,), final sigma (B,),
    and, when recorded, z_T after every step of instance 0 (S + 1, D) with its sigma (S + 1,)."""

    z: torch.Tensor
    steps: torch.Tensor
    success: torch.Tensor
    path: torch.Tensor | None = None
    path_success: torch.Tensor | None = None


def _step_sizes(g: torch.Tensor, state: dict, cfg: ImagineConfig, active: torch.Tensor) -> torch.Tensor:
    """The update the gradient method takes for gradient g (B, D); Adam's moments advance on active rows."""
    if cfg.optimizer == "sgd":
        return cfg.lr * g
    if cfg.optimizer != "adam":
        raise InputError(f"unknown imagination optimizer {cfg.optimizer!r} (sgd or adam)")
    b1, b2, eps = 0.9, 0.999, 1e-8
    a = active[:, None].to(g.dtype)
    state["t"] = state["t"] + active.to(g.dtype)
    state["m"] = a * (b1 * state["m"] + (1 - b1) * g) + (1 - a) * state["m"]
    state["v"] = a * (b2 * state["v"] + (1 - b2) * g * g) + (1 - a) * state["v"]
    t = state["t"].clamp_min(1)[:, None]
    m_hat = state["m"] / (1 - b1**t)
    v_hat = state["v"] / (1 - b2**t)
    return cfg.lr * m_hat / (v_hat.sqrt() + eps)


class SuccessGradient:
    """sigma([z_G, z_T]) and the gradient of L_task (rho_s = 1) with respect to z_T, written out by hand.

    The classifier is Linear-ELU-Linear-ELU-Linear; its forward and backward pass for a fixed task are
    about fifteen tensor operations, several times faster than autograd for the small tensors of one
    imagination step. ``check_against_autograd`` in the tests compares the two.
    """

    def __init__(self, model: ToolSynthesisModel, z_task: torch.Tensor) -> None:
        lin = [m for m in model.sigma.net if isinstance(m, torch.nn.Linear)]
        if len(lin) != 3 or not all(
            isinstance(m, torch.nn.ELU) for m in model.sigma.net if not isinstance(m, torch.nn.Linear)
        ):
            raise TypeError("SuccessGradient expects sigma = Linear-ELU-Linear-ELU-Linear")
        dg = z_task.shape[1]
        w1 = lin[0].weight.detach()
        self.w1z = w1[:, dg:]  # (H1, Dt)
        self.c1 = z_task.detach() @ w1[:, :dg].T + lin[0].bias.detach()  # (B, H1): the task's part, fixed
        self.w2, self.b2 = lin[1].weight.detach(), lin[1].bias.detach()
        self.w3, self.b3 = lin[2].weight.detach(), lin[2].bias.detach()

    def __call__(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(success (B,), dL/dz (B, Dt)) with L = -log sigma."""
        h1 = self.c1 + z @ self.w1z.T
        a1 = torch.nn.functional.elu(h1)
        h2 = a1 @ self.w2.T + self.b2
        a2 = torch.nn.functional.elu(h2)
        p = torch.softmax(a2 @ self.w3.T + self.b3, -1)  # (B, 2)
        g_o = p.clone()
        g_o[:, 1] -= 1.0  # d(-log p1)/d logits
        g_h2 = (g_o @ self.w3) * torch.where(h2 > 0, 1.0, a2 + 1.0)  # ELU' = 1, or exp(h) = elu(h) + 1
        g_h1 = (g_h2 @ self.w2) * torch.where(h1 > 0, 1.0, a1 + 1.0)
        return p[:, 1], g_h1 @ self.w1z


@torch.no_grad()
def imagine_latents(
    model: ToolSynthesisModel,
    z_task: torch.Tensor,
    z_tool: torch.Tensor,
    cfg: ImagineConfig,
    random_walk: bool = False,
    generator: torch.Generator | None = None,
    record: bool = False,
) -> Trajectory:
    """Move z_tool (B, D) towards sigma = 1 for the tasks z_task (B, Dg). See the module docstring."""
    z = z_tool.detach().clone()
    b = z.shape[0]
    grad_of = SuccessGradient(model, z_task)
    steps = torch.zeros(b, dtype=torch.long)
    state = {"t": torch.zeros(b), "m": torch.zeros_like(z), "v": torch.zeros_like(z)}
    path, path_s = ([z[0].clone()], []) if record else (None, None)
    for _ in range(cfg.max_steps + 1):
        success, g = grad_of(z)
        if record:
            path_s.append(success[0].clone())
        active = (success < cfg.threshold) & (steps < cfg.max_steps)
        if not active.any():
            break
        delta = _step_sizes(g, state, cfg, active)
        if random_walk:
            delta = torch.randn(z.shape, generator=generator) * delta.abs()
        z = torch.where(active[:, None], (z - delta).clamp(-1.0, 1.0), z)  # the latent cube of psi
        steps += active.long()
        if record:
            path.append(z[0].clone())
    out = Trajectory(z=z, steps=steps, success=success)
    if record:
        out.path, out.path_success = torch.stack(path), torch.stack(path_s)
    return out


# --- one task from outside ---------------------------------------------------------------------------
def check_task_image(image: np.ndarray, res: int) -> np.ndarray:
    """An RGB task image as the model needs it, or InputError saying what is wrong with it."""
    a = np.asarray(image)
    if a.ndim != 3 or a.shape[2] != 3:
        raise InputError(f"task image must be an RGB image (H, W, 3), got shape {a.shape}")
    if a.dtype != np.uint8:
        raise InputError(f"task image must be 8-bit (uint8), got {a.dtype}")
    if a.shape[:2] != (res, res):
        raise InputError(
            f"task image must be {res}x{res} (the model's task_res; the image shows the 1.6 m square in front "
            f"of the boundary at 2.5 cm per pixel), got {a.shape[1]}x{a.shape[0]}"
        )
    return a


def check_tool_views(rgb: np.ndarray, sil: np.ndarray, res: int) -> tuple[np.ndarray, np.ndarray]:
    """A start tool's RGB image (res, res, 3) uint8 and silhouette (res, res) uint8, or InputError."""
    rgb, sil = np.asarray(rgb), np.asarray(sil)
    if rgb.shape != (res, res, 3) or rgb.dtype != np.uint8:
        raise InputError(f"start tool image must be {res}x{res} rgb8, got shape {rgb.shape} {rgb.dtype}")
    if sil.shape != (res, res) or sil.dtype != np.uint8:
        raise InputError(f"start tool silhouette must be {res}x{res} mono8, got shape {sil.shape} {sil.dtype}")
    if not (sil > 127).any():
        raise InputError("start tool silhouette is empty")
    return rgb, sil


@dataclass
class Imagination:
    """One imagined tool: the decoded mesh, sigma at the end, steps taken, and the morph (meshes along the way)."""

    mesh: Mesh
    success_estimate: float
    steps: int
    morph: list[Mesh] = field(default_factory=list)
    morph_success: list[float] = field(default_factory=list)
    morph_steps: list[int] = field(default_factory=list)


class Imaginer:
    """Imagination with one trained setup (default: the task-driven model of the shipped checkpoint)."""

    def __init__(self, cfg: ToolSynthConfig, model: ToolSynthesisModel, imagine: ImagineConfig | None = None) -> None:
        self.cfg = cfg
        self.model = model.eval()
        self.imagine_cfg = imagine or cfg.imagine
        self._default_start = None

    @classmethod
    def from_checkpoint(cls, path=None, setup: str = "task_driven", imagine: ImagineConfig | None = None) -> Imaginer:  # noqa: ANN001
        from tool_synthesis.checkpoint import load_model
        from workcell.errors import CheckpointError

        cfg, models = load_model(path)
        if setup not in models:
            raise CheckpointError(f"the checkpoint has no {setup!r} model (it has {', '.join(models)})")
        return cls(cfg, models[setup], imagine)

    def default_start(self) -> tuple[np.ndarray, np.ndarray]:
        if self._default_start is None:
            m = tool_mesh(DEFAULT_START_TOOL, self.cfg.model.mesh_segments)
            self._default_start = shaded_image(
                m.vertices, m.faces, DEFAULT_START_VIEW, self.cfg.model.tool_res, DEFAULT_START_TOOL.color
            )
        return self._default_start

    @torch.no_grad()
    def encode(self, task_image: np.ndarray, start: tuple[np.ndarray, np.ndarray] | None = None):  # noqa: ANN201
        """(z_G, z_T of the start tool), each (1, D)."""
        res = self.cfg.model
        img = check_task_image(task_image, res.task_res)
        rgb, sil = check_tool_views(*(start if start is not None else self.default_start()), res.tool_res)
        img, rgb, sil = (np.array(a, copy=True) for a in (img, rgb, sil))  # decoded images may be read-only
        zg = self.model.encode_task(torch.from_numpy(img).permute(2, 0, 1)[None].float() / 255.0)
        tool = torch.cat([torch.from_numpy(rgb).permute(2, 0, 1).float(), torch.from_numpy(sil)[None].float()], 0)
        zt = self.model.encode_tool(tool[None] / 255.0)
        return zg, zt

    def mesh_of(self, z: torch.Tensor) -> Mesh:
        with torch.no_grad():
            v = self.model.decode(z.reshape(1, -1))[0].double().numpy()
        return Mesh(v, self.model.faces.numpy().copy())

    def imagine(self, task_image: np.ndarray, start: tuple[np.ndarray, np.ndarray] | None = None) -> Imagination:
        """Imagine a tool for one task image (RGB, task_res x task_res, uint8)."""
        zg, zt = self.encode(task_image, start)
        traj = imagine_latents(self.model, zg, zt, self.imagine_cfg, record=True)
        n = len(traj.path)
        picks = sorted(set(np.linspace(0, n - 1, max(2, self.imagine_cfg.morph_frames)).round().astype(int).tolist()))
        return Imagination(
            mesh=self.mesh_of(traj.z[0]),
            success_estimate=float(traj.success[0]),
            steps=int(traj.steps[0]),
            morph=[self.mesh_of(traj.path[i]) for i in picks],
            morph_success=[float(traj.path_success[i]) for i in picks],
            morph_steps=picks,
        )
