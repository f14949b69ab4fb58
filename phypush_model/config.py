"""Configuration dataclasses for the PhyPush estimator, its losses and its training recipes.

Every object here is a frozen dataclass that round-trips through JSON (``to_dict`` /
``from_dict``), so a checkpoint or a run folder always carries the configuration that made it.

Two training recipes exist:

- ``paper``: the published schedule. AdamW (weight decay 1e-3), OneCycle with peak LR 3e-4
  (10 % warm-up, cosine), batch 64, dropout 0.1, 1000 epochs, gradient-norm clip 1.0, seed 42,
  joint terms annealed from epoch 300 over 600 epochs. About 9 h on two CPU cores.
- ``fast``: the same model, losses and optimiser on a CPU budget of about 30 min on two cores
  for ~11 k training windows: 80 epochs with the annealing start/ramp scaled to them (24 / 48),
  batch 256 with the peak LR scaled by sqrt(256 / 64) (6e-4), training-time dropout off (on
  these CPUs drawing the dropout masks cost more than half of every step; the model and its
  inference are unchanged), the last partial batch dropped, validation every 2 epochs.
  ``torch.compile`` stays off: measured on these CPUs it made the step slower, not faster
  (benchmarks/model.py --compile); ``compile=True`` turns it on where it helps.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Literal

LossName = Literal["data", "force", "force_joint", "force_acc"]
LOSS_NAMES: tuple[str, ...] = ("data", "force", "force_joint", "force_acc")
Targets = Literal["both", "mass", "mu"]
RecipeName = Literal["paper", "fast"]
RECIPE_NAMES: tuple[str, ...] = ("paper", "fast")
# Architectures a run can train (``phypush-model train --model NAME``). Runs written before the
# name existed hold none and load as the paper's Transformer.
ARCHITECTURES: tuple[str, ...] = ("transformer", "physics")
DEFAULT_ARCHITECTURE = "transformer"
PHYSICS_FEATURES: tuple[str, ...] = ("deficit", "lag", "log_stats", "analytic")
PhysicsOutput = Literal["physical", "log", "bounded"]

# The published evaluation and Table I normalise every domain by the same global label ranges.
MASS_RANGE_KG = 2.8  # 3.0 - 0.2
MU_RANGE = 0.55  # 0.7 - 0.15
GRAVITY_MPS2 = 9.81


def _from_dict(cls: type, data: dict[str, Any]):
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise KeyError(f"{cls.__name__}: unknown fields {sorted(unknown)}")
    kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
    return cls(**kwargs)


@dataclass(frozen=True)
class ModelConfig:
    """Architecture of the dual-stream Transformer estimator (about 200 k parameters)."""

    window_len: int = 60  # samples at 100 Hz
    d_model: int = 64
    n_heads: int = 4
    n_layers: int = 4
    d_ff: int = 128
    dropout: float = 0.1
    stream_hidden: int = 64  # per-step MLP of each stream
    head_hidden: int = 128  # Linear -> GELU -> Linear head of each property
    pool_sharpness: float = 5.0  # s_p, multiplies the learned pooling query
    mass_scale_kg: float = 2.0  # mass = mass_scale_kg * Softplus(.)
    targets: Targets = "both"  # "mass" / "mu": single-property ablation models

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ModelConfig:
        return _from_dict(cls, data)

    @property
    def predicts_mass(self) -> bool:
        return self.targets in ("both", "mass")

    @property
    def predicts_mu(self) -> bool:
        return self.targets in ("both", "mu")


@dataclass(frozen=True)
class PhysicsConfig:
    """Architecture of the physics-feature estimator (``--model physics``, phypush_model/physics.py).

    Input: the 60-sample EE velocity window and the commanded speed (constant for PhyPush pushes;
    the robot knows it). Features (``features``, any subset of ``PHYSICS_FEATURES``):
    ``deficit`` v_ref - v per sample, ``lag`` the position lag integral of it, ``log_stats`` logs of
    dip and lag summaries (their differences are the log-ratios), ``analytic`` the analytic
    controller model's (m, mu m g). Outputs (``output``): ``bounded`` (the default) = m and logit(mu)
    from linear heads, mu through a sigmoid as the Transformer does, so mu stays in (0, 1) however far
    out the window lies; ``physical`` = effective mass and friction force F = mu m g from linear heads,
    mu = F / (max(m, mass_floor_kg) g), which blows up where m is read low and F high (μ D_OOD .69
    against .21 on the noise-free full-size data); ``log`` = log m and log mu from unbounded linear
    heads. ``members`` heads are fitted on resamples chosen by ``member_design`` (their spread is the
    epistemic part of the interval width); ``hidden`` > 0 adds a trained residual MLP per member.
    """

    window_len: int = 60
    pre_contact: int = 3  # window samples before the contact sample T_min
    commanded_speed_mps: float = 0.08  # the push command (facts: 0.08 m/s along +Y)
    features: tuple[str, ...] = ("deficit", "lag", "log_stats")
    output: PhysicsOutput = "bounded"
    members: int = 5
    member_design: Literal["range", "bootstrap"] = "range"  # see phypush_model/physics.py
    range_cut: float = 0.25  # "range" members leave out this top or bottom share of m or of mu
    hidden: int = 32  # width of each member's residual MLP; 0 = closed-form linear heads only
    ridge: float = 1e-3  # L2 penalty of the linear heads on standardised features (x n)
    mass_floor_kg: float = 0.3  # mu = F / (max(m, floor) g): light objects barely move the trace
    targets: Targets = "both"

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PhysicsConfig:
        return _from_dict(cls, data)

    @property
    def predicts_mass(self) -> bool:
        return True

    @property
    def predicts_mu(self) -> bool:
        return True


def model_config_class(architecture: str) -> type:
    """The config dataclass of an architecture name (KeyError when unknown)."""
    try:
        return {"transformer": ModelConfig, "physics": PhysicsConfig}[architecture]
    except KeyError:
        raise KeyError(f"unknown model {architecture!r}; choose one of {', '.join(ARCHITECTURES)}") from None


@dataclass(frozen=True)
class LossConfig:
    """Loss constants (those of the published code; the paper states only the lambdas).

    ``friction_force="recorded"`` uses the simulator's measured tangential table force.
    ``"from_label"`` reproduces the published code, which synthesised the observed friction
    force as mu_true * |F_norm| (a label-weighted supervised term in disguise).
    ``fric_mask_signal="ee"`` gates the Coulomb frames on |v_ee| like the published code;
    ``"object"`` uses the object velocity as the paper's text says.
    """

    name: LossName = "force"
    data_scale: float = 10.0  # L_data = 10 * mean((log1p(yhat) - log1p(y))^2)
    force_scale: float = 10.0  # L_force = 10 * (lambda_m L_net + lambda_mu L_fric)
    lambda_m: float = 7.5
    lambda_mu: float = 1.0
    lambda_joint: float = 5.0  # weight of gamma(E) * L_fric,joint
    lambda_acc: float = 5.0  # weight of gamma(E) * L_acc
    net_mask_mps2: float = 0.3  # M_net: |a_obj| > 0.3 m/s^2 (transient half)
    fric_mask_mps: float = 0.01  # M_fric: |v| > 0.01 m/s (steady half)
    fric_mask_signal: Literal["ee", "object"] = "ee"
    friction_force: Literal["recorded", "from_label"] = "recorded"
    anneal_start_frac: float = 0.3  # 300 of 1000 epochs
    anneal_ramp_frac: float = 0.6  # 600 of 1000 epochs
    gravity_mps2: float = GRAVITY_MPS2

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LossConfig:
        return _from_dict(cls, data)

    def anneal_epochs(self, total_epochs: int) -> tuple[int, int]:
        """(start, ramp) in epochs, scaled to the schedule: (300, 600) for 1000 epochs."""
        start = int(round(self.anneal_start_frac * total_epochs))
        ramp = max(1, int(round(self.anneal_ramp_frac * total_epochs)))
        return start, ramp


@dataclass(frozen=True)
class TrainConfig:
    """Optimiser, schedule and bookkeeping."""

    recipe: RecipeName = "paper"
    epochs: int = 1000
    batch_size: int = 64
    peak_lr: float = 3e-4
    weight_decay: float = 1e-3
    pct_start: float = 0.1
    grad_clip_norm: float = 1.0
    seed: int = 42
    drop_last: bool = False
    dropout: float | None = None  # training-time dropout override; None keeps the model's (0.1)
    compile: bool = False  # torch.compile the training step's model
    eval_every: int = 1  # epochs between validation passes (the last epoch always validates)
    checkpoint_every: int = 1  # epochs between resumable checkpoints
    device: str = "auto"  # "auto": CUDA when available, else CPU
    num_threads: int = 0  # 0: leave torch's default (all cores)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        return _from_dict(cls, data)


def recipe(name: str, *, epochs: int | None = None, batch_size: int | None = None,
           seed: int | None = None) -> TrainConfig:
    """The named recipe, with optional overrides.

    Overriding ``batch_size`` rescales the peak LR by sqrt(batch / recipe batch), so a smaller
    or larger batch keeps roughly the same update noise.
    """
    if name == "paper":
        base = TrainConfig(recipe="paper")
    elif name == "fast":
        base = TrainConfig(recipe="fast", epochs=80, batch_size=256, peak_lr=3e-4 * math.sqrt(256 / 64),
                           dropout=0.0, drop_last=True, eval_every=2)
    else:
        raise KeyError(f"unknown recipe {name!r}; choose one of {', '.join(RECIPE_NAMES)}")
    for what, value in (("epochs", epochs), ("batch size", batch_size)):
        if value is not None and int(value) < 1:
            raise KeyError(f"{what} must be 1 or more, got {value}")
    changes: dict[str, Any] = {}
    if epochs is not None:
        changes["epochs"] = int(epochs)
    if batch_size is not None and batch_size != base.batch_size:
        changes["batch_size"] = int(batch_size)
        changes["peak_lr"] = base.peak_lr * math.sqrt(batch_size / base.batch_size)
    if seed is not None:
        changes["seed"] = int(seed)
    return dataclasses.replace(base, **changes)


@dataclass(frozen=True)
class RunConfig:
    """Everything a run folder's config.json holds (``architecture`` names the model's class)."""

    model: ModelConfig | PhysicsConfig = field(default_factory=ModelConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    dataset: dict[str, Any] = field(default_factory=dict)  # path and identity of the data
    architecture: str = DEFAULT_ARCHITECTURE

    def to_dict(self) -> dict[str, Any]:
        return {"architecture": self.architecture, "model": self.model.to_dict(), "loss": self.loss.to_dict(),
                "train": self.train.to_dict(), "dataset": dict(self.dataset)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RunConfig:
        architecture = data.get("architecture", DEFAULT_ARCHITECTURE)  # older runs: the Transformer
        return cls(model=model_config_class(architecture).from_dict(data["model"]),
                   loss=LossConfig.from_dict(data["loss"]),
                   train=TrainConfig.from_dict(data["train"]),
                   dataset=dict(data.get("dataset", {})), architecture=architecture)
