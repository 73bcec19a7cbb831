"""The trainer's settings: :class:`TrainConfig` (PPO, run, curriculum and model choices, validated where
built), how a checkpoint's recorded settings are read back, and which of them a resume changed."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import torch

from agents.torchrl.models import ModelConfig
from zerowbc_envs.curriculum.progressive import MAX_RATING, MIN_RATING, ProgressiveConfig
from zerowbc_envs.curriculum.sampler import CurriculumConfig
from zerowbc_envs.tasks.tracking.config import (
    MAX_RESET_NOISE_SCALE,
    VARIANTS,
    TrackingEnvConfig,
    ablation,
)

# What a checkpoint saved before a field existed was trained with, where that differs from the field's
# default: rewards were not clipped before ``clip_negative_rewards`` (commit 89622ef) was added.
PRE_FIELD_VALUES: dict[str, object] = {"clip_negative_rewards": False}
_TRAINING_ENV = TrackingEnvConfig.for_training()


def check_levels(start_level: int | None, level_iterations: int) -> None:
    """The progressive-exposure settings a trainer's config takes (``start_level``, ``level_iterations``)."""
    if start_level is not None and (isinstance(start_level, bool) or not isinstance(start_level, int)
                                    or not MIN_RATING <= start_level <= MAX_RATING):
        raise ValueError(f"start_level must be a rating {MIN_RATING}-{MAX_RATING}, got {start_level!r}")
    if isinstance(level_iterations, bool) or not isinstance(level_iterations, int) or level_iterations < 0:
        raise ValueError(f"level_iterations must be a whole number >= 0, got {level_iterations!r}")


def curriculum_config(start_level: int | None, level_iterations: int, adaptive: bool = True) -> CurriculumConfig:
    """The curriculum a trainer feeds: progressive exposure from ``start_level``, the next level after
    ``level_iterations`` iterations (0: by the thresholds only), adaptive sampling unless ``adaptive`` is False."""
    progressive = ProgressiveConfig(start_level=start_level, max_iterations_per_level=level_iterations or None)
    return CurriculumConfig(progressive=progressive, **({} if adaptive else {"adaptive": None}))


def saved_setting(saved: dict, name: str):
    """Setting ``name`` of a checkpoint's recorded config, also for checkpoints older than the field."""
    if name in saved:
        return saved[name]
    return PRE_FIELD_VALUES.get(name, getattr(TrainConfig(), name))


@dataclass(frozen=True)
class TrainConfig:
    """PPO and run settings (defaults: the field's G1 tracking values, REFERENCES.md)."""

    variant: str = "ours"  # ours | wo_curr | wo_as | wo_fc | wo_interact | general
    motions: str = "builtin"  # "builtin", a motion file or a folder
    strict_motions: bool = False  # an unreadable file of the motion folder is an error (else listed, left out)
    num_envs: int = 64
    steps_per_env: int = 24  # rollout length per iteration
    iterations: int = 1000
    epochs: int = 5
    minibatches: int = 4
    learning_rate: float = 1e-3
    kl_target: float = 0.01  # KL-adaptive learning rate (x1.5 / 1.5 outside [target/2, 2 target])
    # When the rate adapts: "minibatch" (rsl_rl's rule, after every minibatch on its KL against the
    # behaviour policy) or "update" (once per iteration, on the mean KL of its minibatches). With Adam the
    # KL grows with every step of an update (each parameter moves about lr per step), so the late
    # minibatches of the "minibatch" rule can hold the rate at its floor (issue 17's runs).
    kl_adapt: str = "minibatch"
    lr_bounds: tuple[float, float] = (1e-5, 1e-2)
    gamma: float = 0.99
    lam: float = 0.95
    clip: float = 0.2
    entropy: float = 0.005
    value_coef: float = 1.0
    max_grad_norm: float = 1.0
    # The env's training preset (TrackingEnvConfig.for_training) is the one place these defaults are set;
    # the fields record a run's choice. Only-positive step rewards are legged_gym's remedy for learning to
    # fall early; the paper does not clip. Runs saved before the field existed trained without it.
    clip_negative_rewards: bool = _TRAINING_ENV.rewards.clip_negative
    domain_randomization: bool = _TRAINING_ENV.domain_randomization.enabled
    observation_noise: bool = _TRAINING_ENV.observation_noise.enabled
    reset_noise_scale: float = 1.0  # multiplies the reference-state-initialization noise (ResetNoiseConfig)
    # Progressive exposure (ProgressiveConfig): the rating to start at, every lower one unlocked too (None: the
    # lowest present), and the iterations after which the next level unlocks whatever the metrics (0: by the
    # MPJPE/MPJAE thresholds only). The paper's schedule at 2,000 iterations keeps a CPU-budget run of a few
    # thousand iterations on the standing levels; a warm-started tracker that already holds them starts higher.
    start_level: int | None = None
    level_iterations: int = ProgressiveConfig().max_iterations_per_level
    checkpoint_every: int = 25
    # Warm start: a new run (iteration 0, fresh curriculum) from another run's checkpoint, e.g. on a
    # larger motion set. Its normalizers keep their moments but weigh as this many samples, so that
    # they follow the new motions instead of the millions of samples of the old ones.
    init_from: str | None = None
    init_norm_samples: float = 100_000.0
    out_dir: str = "runs/tracker"
    seed: int = 0
    torch_threads: int | None = None
    # torch's threads while collecting: the policy's batch of num_envs rows is small, and OpenMP workers
    # spinning after each parallel region took cores from the physics threads (TorchRL's reset merge
    # took 0.45 ms per call instead of 0.04). The update keeps torch_threads. None: the update's count
    # (a CPU policy over thousands of envs on many cores needs them; on a GPU the policy runs there).
    collection_threads: int | None = 1
    # Where the networks, the rollout batch and the update live. With physics "mujoco" the physics stays on the
    # CPU (one thread per core), so a GPU machine trains with its cores stepping and its GPU learning.
    device: str = "cpu"
    # The physics: "mujoco" (C MuJoCo on the host's cores) or "warp" (MuJoCo Warp worlds on ``device``; the env
    # steps there, observations and rewards stay tensors on it: zerowbc_envs.tasks.tracking.device_step).
    physics: str = "mujoco"
    # Data-parallel under torchrun (agents.torchrl.distributed): num_envs is per rank, so an iteration
    # collects world size x num_envs x steps_per_env steps; rank 0 checkpoints and logs.
    distributed: bool = False
    tensorboard: bool = True
    model: ModelConfig = field(default_factory=ModelConfig)

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}, got {self.variant!r}")
        for name in ("num_envs", "steps_per_env", "iterations", "epochs", "minibatches", "checkpoint_every"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a whole number >= 1, got {value!r}")
        if self.torch_threads is not None and self.torch_threads < 1:
            raise ValueError(f"torch_threads must be >= 1, got {self.torch_threads}")
        if self.collection_threads is not None and (isinstance(self.collection_threads, bool)
                                                    or not isinstance(self.collection_threads, int)
                                                    or self.collection_threads < 1):
            raise ValueError(f"collection_threads must be a whole number >= 1, got {self.collection_threads!r}")
        try:
            kind = torch.device(self.device).type
        except (RuntimeError, TypeError):
            kind = None
        if kind not in ("cpu", "cuda"):
            raise ValueError(f"device must be 'cpu', 'cuda' or 'cuda:N', got {self.device!r}")
        finite = {k: getattr(self, k) for k in ("learning_rate", "kl_target", "gamma", "lam", "clip", "entropy",
                                                "value_coef", "max_grad_norm", "reset_noise_scale",
                                                "init_norm_samples")}
        bad = [k for k, v in finite.items() if not math.isfinite(v)]
        if bad:
            raise ValueError(f"{bad[0]} must be a finite number, got {finite[bad[0]]}")
        for name in ("learning_rate", "kl_target", "clip", "max_grad_norm", "init_norm_samples"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("entropy", "value_coef"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not (0 < self.gamma <= 1 and 0 <= self.lam <= 1):
            raise ValueError(f"gamma must be in (0, 1] and lam in [0, 1], got {self.gamma}, {self.lam}")
        check_levels(self.start_level, self.level_iterations)
        if not 0 <= self.reset_noise_scale <= MAX_RESET_NOISE_SCALE:
            raise ValueError(f"reset_noise_scale must be in [0, {MAX_RESET_NOISE_SCALE}], got {self.reset_noise_scale}")
        low, high = self.lr_bounds
        if not (math.isfinite(low) and math.isfinite(high) and 0 < low <= high):
            raise ValueError(f"lr_bounds must be LOW HIGH with 0 < LOW <= HIGH, got {low} {high}")
        if not low <= self.learning_rate <= high:
            raise ValueError(f"learning_rate {self.learning_rate} lies outside lr_bounds {self.lr_bounds}")
        if self.physics not in ("mujoco", "warp"):
            raise ValueError(f"physics must be 'mujoco' or 'warp', got {self.physics!r}")
        if self.kl_adapt not in ("minibatch", "update"):
            raise ValueError(f"kl_adapt must be 'minibatch' or 'update', got {self.kl_adapt!r}")
        if (self.num_envs * self.steps_per_env) % self.minibatches:
            raise ValueError("num_envs * steps_per_env must be divisible by minibatches")

    @classmethod
    def from_saved(cls, saved: dict) -> TrainConfig:
        """The config a checkpoint recorded (``dataclasses.asdict`` form); fields newer than the
        checkpoint take the value runs had before the field existed (:data:`PRE_FIELD_VALUES`) or
        their defaults, fields this version no longer has are dropped."""
        names = {f.name for f in dataclasses.fields(cls)}
        values = {k: tuple(v) if isinstance(v, list) else v for k, v in {**PRE_FIELD_VALUES, **saved}.items()
                  if k in names}
        if isinstance(values.get("model"), dict):
            model_names = {f.name for f in dataclasses.fields(ModelConfig)}
            values["model"] = ModelConfig(**{k: tuple(v) if isinstance(v, list) else v
                                             for k, v in values["model"].items() if k in model_names})
        return cls(**values)

    def env_config(self) -> TrackingEnvConfig:
        """``TrackingEnvConfig.for_training()`` with this run's choices, then the variant's changes."""
        base = TrackingEnvConfig.for_training(
            motions=self.motions, strict_motions=self.strict_motions,
            domain_randomization=dataclasses.replace(_TRAINING_ENV.domain_randomization,
                                                     enabled=self.domain_randomization),
            observation_noise=dataclasses.replace(_TRAINING_ENV.observation_noise, enabled=self.observation_noise),
            reset_noise=dataclasses.replace(_TRAINING_ENV.reset_noise, scale=self.reset_noise_scale),
            rewards=dataclasses.replace(_TRAINING_ENV.rewards, clip_negative=self.clip_negative_rewards),
        )
        return ablation(self.variant, base)

    def model_config(self) -> ModelConfig:
        if self.variant == "wo_fc":
            return dataclasses.replace(self.model, use_future_encoder=False)
        return self.model


# Settings of one sitting that do not change what is trained; a resume may change them silently.
SITTING_FIELDS = ("iterations", "out_dir", "checkpoint_every", "torch_threads", "collection_threads", "device",
                  "tensorboard", "init_from", "init_norm_samples")


def config_changes(saved: dict, config: TrainConfig) -> dict[str, list]:
    """Training settings that a resumed run changes: ``{field: [saved, new]}``."""
    # Fields newer than the checkpoint had their defaults, or what runs did before the field existed.
    defaults = {**dataclasses.asdict(TrainConfig()), **PRE_FIELD_VALUES}
    new = dataclasses.asdict(config)
    return {k: [saved.get(k, defaults[k]), v] for k, v in new.items()
            if k not in SITTING_FIELDS and saved.get(k, defaults[k]) != v}
