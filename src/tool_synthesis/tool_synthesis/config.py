"""Configuration of the tool-synthesis model, its training and its imagination; the named presets in one dict.

- ``cpu``: what ships (models/tool_synthesis_cpu/config.json): a network sized to train both setups of
  thesis 3.4.1 within an hour on one CPU thread;
- ``gpu``: the thesis's sizes (z_G 256 + z_T 512 = the classifier's 768 inputs, hidden 1024 and 512;
  task encoder of five two-convolution blocks with 5 x 5 kernels, 16-32-64-64-128 channels; batch 16,
  Adam 1e-4; 10,000 reconstruction + 5,000 predictor steps), at 128 x 128 task images;
- ``test``: a shrunk network for the unit tests (a second per step on CPU).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

from workcell.errors import CheckpointError, ConfigError


@dataclass
class ModelConfig:
    """Networks of Fig. 3.2.

    task_res / tool_res: input image sizes (the dataset's). z_task / z_tool: dims of z_G and z_T.
    task_channels: output channels of the task encoder phi's blocks (each: conv stride 1 + conv
    stride 2, ELU), then one convolution over the remaining map to z_G. task_kernel: their kernel size.
    tool_channels: the tool encoder psi's stride-2 convolutions (input: RGB + silhouette), then
    tool_hidden fully connected units to z_T. decoder_hidden: psi''s two hidden layers (z_T -> vertex
    displacements of the template). classifier_hidden: sigma's two hidden layers (three layers in all).
    mesh_segments: the template's strip segments (topology of geometry.strip_faces).
    template_length / template_width: the template stick (m); thickness is the tools' fixed 0.05 m.
    """

    task_res: int = 64
    tool_res: int = 64
    z_task: int = 64
    z_tool: int = 64
    task_channels: tuple[int, ...] = (8, 16, 32, 64)
    task_kernel: int = 3
    tool_channels: tuple[int, ...] = (16, 32, 64, 128)
    tool_hidden: int = 256
    decoder_hidden: tuple[int, int] = (256, 512)
    classifier_hidden: tuple[int, int] = (256, 128)
    mesh_segments: int = 16
    template_length: float = 0.6
    template_width: float = 0.1
    thickness: float = 0.05


@dataclass
class LossConfig:
    """Eq. 3.2-3.4: L = L_s + mu * L_g + w_task * L_task.

    sil_sigma: the soft rasteriser's sharpness (SoftRas: 1e-4). sil_views: silhouettes compared per
    sample: 2 = the input view i and the other view j (as SoftRas trains), 1 = view j only.
    mu_laplacian: weight of the geometry regulariser L_g, the squared uniform Laplacian of the vertex
    displacements from the template (summed over vertices): neighbouring vertices move alike.
    w_task: weight of the predictor's cross-entropy. latent_noise: standard deviation of the Gaussian
    noise added to z_T (in [-1, 1]) before the decoder and the predictor in training.
    """

    sil_sigma: float = 1e-4
    sil_views: int = 1
    mu_laplacian: float = 0.5
    w_task: float = 1.0
    latent_noise: float = 0.1


@dataclass
class TrainConfig:
    """Schedule of thesis 3.4.1 on one machine.

    Stage ``recon``: the 3D reconstruction model (psi, psi') alone. Then, from its weights, stage
    ``driven``: the predictor (phi, sigma) trained jointly with the tool model (L_recon + L_task, the
    task gradient reaching psi), and stage ``unaware``: the predictor on the frozen tool model. Each stage
    ends after its steps or its time budget, whichever comes first; the checkpoint of each predictor is
    the one with the lowest validation task loss (evaluated every val_every steps on val_instances).

    Stages ``driven_imagined`` and ``unaware_imagined`` then go on training each predictor (phi, sigma;
    the tool model frozen) on the latents imagination reaches: every ``pool_every`` steps, ``pool_size``
    training tasks are imagined from other training tools for a number of steps drawn from
    [``pool_steps_min``, ``pool_steps_max``], ``pool_random`` latents are drawn from the latent cube, and
    each is labelled by the trial on its decoded mesh. Each step adds ``w_imagined`` times the cross
    entropy on a batch of that pool to the task loss on the dataset's tools. They end after
    ``imagined_steps`` or ``imagined_budget_s``; their last weights are the shipped predictors.
    """

    batch_size: int = 16
    lr: float = 5e-4
    recon_steps: int = 10000
    driven_steps: int = 5000
    unaware_steps: int = 5000
    recon_budget_s: float = 1200.0
    driven_budget_s: float = 1620.0
    unaware_budget_s: float = 480.0
    val_every: int = 500
    val_instances: int = 400
    ckpt_every_s: float = 120.0
    grad_clip: float = 5.0
    threads: int = 1
    seed: int = 0
    train_instances: int = 10000  # the first N training instances (0 = all)
    imagined_steps: int = 2000
    imagined_budget_s: float = 480.0
    w_imagined: float = 1.0
    pool_every: int = 100
    pool_size: int = 128
    pool_random: int = 64
    pool_steps_min: int = 50
    pool_steps_max: int = 1500
    pool_max: int = 4096


@dataclass
class ImagineConfig:
    """Activation maximisation (eq. 3.5) and the random-walk baseline.

    lr: eta (thesis 0.01). max_steps: S (thesis 10,000). threshold: gamma (thesis 0.997).
    optimizer: ``sgd`` (z_T += eta * gradient, eq. 3.5) or ``adam`` (the same gradient, Adam's steps).
    morph_frames: meshes kept along the way for the morph strip and the markers.
    """

    lr: float = 0.01
    max_steps: int = 10000
    threshold: float = 0.997
    optimizer: str = "adam"
    morph_frames: int = 8


@dataclass
class ToolSynthConfig:
    """Everything that defines one model (saved in checkpoints and checked on load)."""

    preset: str = "cpu"
    model: ModelConfig = field(default_factory=ModelConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    imagine: ImagineConfig = field(default_factory=ImagineConfig)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict[str, Any]) -> ToolSynthConfig:
        classes = {"model": ModelConfig, "loss": LossConfig, "train": TrainConfig, "imagine": ImagineConfig}
        try:
            parts = {}
            for name, cls in classes.items():
                sub = dict(d.get(name, {}))
                for k, v in list(sub.items()):
                    if isinstance(v, list):
                        sub[k] = tuple(v)
                parts[name] = cls(**sub)
            return ToolSynthConfig(preset=str(d.get("preset", "custom")), **parts)
        except (TypeError, KeyError) as exc:
            raise CheckpointError(f"checkpoint config is not a tool-synthesis config: {exc}") from exc


def _cpu() -> ToolSynthConfig:
    return ToolSynthConfig(preset="cpu")


def _gpu() -> ToolSynthConfig:
    return ToolSynthConfig(
        preset="gpu",
        model=ModelConfig(
            task_res=128,
            z_task=256,
            z_tool=512,
            task_channels=(16, 32, 64, 64, 128),
            task_kernel=5,
            tool_channels=(64, 128, 256, 256),
            tool_hidden=1024,
            decoder_hidden=(1024, 2048),
            classifier_hidden=(1024, 512),
        ),
        train=TrainConfig(
            batch_size=16,
            lr=1e-4,
            recon_steps=10000,
            driven_steps=5000,
            unaware_steps=5000,
            recon_budget_s=1e9,
            driven_budget_s=1e9,
            unaware_budget_s=1e9,
            imagined_steps=5000,
            imagined_budget_s=1e9,
            pool_size=512,
            pool_random=256,
            threads=8,
            val_instances=2000,
            train_instances=0,
        ),
    )


def _test() -> ToolSynthConfig:
    return ToolSynthConfig(
        preset="test",
        model=ModelConfig(
            task_res=32,
            tool_res=32,
            z_task=8,
            z_tool=8,
            task_channels=(8, 8),
            tool_channels=(8, 8),
            tool_hidden=32,
            decoder_hidden=(32, 32),
            classifier_hidden=(32, 16),
            mesh_segments=4,
        ),
        train=TrainConfig(
            batch_size=8,
            lr=3e-3,
            recon_steps=30,
            driven_steps=20,
            unaware_steps=20,
            imagined_steps=12,
            pool_every=5,
            pool_size=8,
            pool_random=4,
            pool_steps_min=5,
            pool_steps_max=20,
            val_every=10,
            val_instances=16,
            ckpt_every_s=1e9,
        ),
        imagine=ImagineConfig(max_steps=200, morph_frames=4),
    )


PRESETS = {"cpu": _cpu, "gpu": _gpu, "test": _test}


def preset(name: str) -> ToolSynthConfig:
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; known: {', '.join(PRESETS)}")
    return PRESETS[name]()


def apply_overrides(cfg: ToolSynthConfig, overrides: dict[str, Any]) -> ToolSynthConfig:
    """``{"train.lr": 1e-3, ...}`` applied to a copy of cfg (unknown keys refused)."""
    d = cfg.to_dict()
    for key, value in overrides.items():
        section, _, name = key.partition(".")
        if section not in d or not isinstance(d[section], dict) or name not in d[section]:
            raise ConfigError(f"unknown config field {key!r}")
        d[section][name] = value
    return ToolSynthConfig.from_dict(d)


__all__ = [
    "ImagineConfig",
    "LossConfig",
    "ModelConfig",
    "PRESETS",
    "ToolSynthConfig",
    "TrainConfig",
    "apply_overrides",
    "preset",
]
