"""Actor and critic networks of the asymmetric tracker (paper: Temporal Conditioning with Future Motion Encoding).

The actor reads the deployable ``policy`` observation: the current and short-horizon targets go
straight into its MLP, the five long-horizon targets pass through a lightweight temporal
convolution first, and the 96-d proprioception joins them. The critic is an MLP on the
privileged ``critic`` observation. Both normalize their inputs with running statistics that
are saved with the model. Slices come from the environment's ``observation_structure``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
from torch import nn

TARGET_DIM = 98


@dataclass(frozen=True)
class ModelConfig:
    actor_hidden: tuple[int, ...] = (512, 256, 128)  # the field's PPO sizes (REFERENCES.md)
    critic_hidden: tuple[int, ...] = (512, 256, 128)
    encoder_channels: int = 64
    encoder_kernel: int = 3
    encoder_out: int = 128
    use_future_encoder: bool = True  # False: the w/o F.C. ablation drops the long horizon and its encoder
    init_std: float = 1.0
    obs_clip: float = 5.0

    def __post_init__(self) -> None:
        for name in ("init_std", "obs_clip"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")


# Floor of the normalizer's standard deviation. Inputs that never varied in training (48 of the
# shipped policy's 880) are divided by it on new motions: 1e-4 turned a 0.1 change into 1000 sigma,
# clipped to +-obs_clip, while 1e-2 keeps small changes small. Stored in the state dict as ``std_floor``.
STD_FLOOR = 1e-2
# What checkpoints without ``std_floor`` were trained with: sqrt(var + 1e-8).
LEGACY_STD_FLOOR = 1e-4


class RunningNorm(nn.Module):
    """Running mean and variance (parallel Welford update), clipped normalization; state in buffers.

    ``(x - mean) / sqrt(var + std_floor**2)``, clipped to +-``clip``; a constant input seen ``d`` away
    from its mean maps to ``d / std_floor``.
    """

    def __init__(self, size: int, clip: float = 5.0, std_floor: float = STD_FLOOR) -> None:
        super().__init__()
        if not std_floor > 0:
            raise ValueError(f"std_floor must be > 0, got {std_floor}")
        self.clip = clip
        self.register_buffer("mean", torch.zeros(size, dtype=torch.float64))
        self.register_buffer("var", torch.ones(size, dtype=torch.float64))
        self.register_buffer("count", torch.tensor(1e-8, dtype=torch.float64))
        self.register_buffer("std_floor", torch.tensor(std_floor, dtype=torch.float64))

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs) -> None:
        # A state dict from before the floor was stored: keep the floor it was trained with.
        state_dict.setdefault(prefix + "std_floor", torch.tensor(LEGACY_STD_FLOOR, dtype=torch.float64))
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        x = x.reshape(-1, x.shape[-1]).to(torch.float64)
        self.update_moments(x.mean(0), x.var(0, unbiased=False), x.shape[0])

    @torch.no_grad()
    def update_moments(self, batch_mean: torch.Tensor, batch_var: torch.Tensor, n: int) -> None:
        """Fold in a batch given by its mean, population variance and count (float64)."""
        batch_mean, batch_var = batch_mean.to(self.mean.device), batch_var.to(self.var.device)
        delta = batch_mean - self.mean
        total = self.count + n
        # In place: collectors and exported copies hold references to these buffers.
        self.var.copy_((self.var * self.count + batch_var * n + delta**2 * self.count * n / total) / total)
        self.mean.add_(delta * n / total)
        self.count.copy_(total)

    @torch.no_grad()
    def reweigh(self, samples: float) -> None:
        """Keep the moments but count them as at most ``samples`` samples (later updates weigh more)."""
        self.count.clamp_(max=samples)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        std = torch.sqrt(self.var + self.std_floor**2).to(x.dtype)
        return torch.clamp((x - self.mean.to(x.dtype)) / std, -self.clip, self.clip)


def mlp(sizes: list[int], activation=nn.ELU) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(activation())
    return nn.Sequential(*layers)


class TemporalConv(nn.Module):
    """A 1-D convolution over time with 'same' zero padding, computed as one matrix product.

    Equivalent to ``nn.Conv1d(in, out, kernel, padding=kernel // 2)`` on (B, T, C) inputs; for the
    five-frame sequences here, stacking the shifted frames and using a Linear layer is an order of
    magnitude faster on CPUs than the convolution kernels (measured on this project's 2-core CPU).
    """

    def __init__(self, in_channels: int, out_channels: int, kernel: int) -> None:
        super().__init__()
        if kernel % 2 != 1:
            raise ValueError(f"kernel must be odd for 'same' padding, got {kernel}")
        self.kernel = kernel
        self.linear = nn.Linear(kernel * in_channels, out_channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        frames = x.shape[1]
        pad = self.kernel // 2
        padded = nn.functional.pad(x, (0, 0, pad, pad))
        windows = torch.cat([padded[:, i:i + frames] for i in range(self.kernel)], dim=-1)
        return self.linear(windows)


class FutureMotionEncoder(nn.Module):
    """(B, K, 98) long-horizon targets -> (B, out): two temporal convolutions over the K future frames."""

    def __init__(self, num_frames: int, channels: int, kernel: int, out: int) -> None:
        super().__init__()
        self.conv1 = TemporalConv(TARGET_DIM, channels, kernel)
        self.conv2 = TemporalConv(channels, channels, kernel)
        self.head = nn.Linear(channels * num_frames, out)

    def forward(self, targets: torch.Tensor) -> torch.Tensor:
        features = nn.functional.elu(self.conv2(nn.functional.elu(self.conv1(targets))))
        return nn.functional.elu(self.head(features.flatten(1)))


@dataclass(frozen=True)
class ActorLayout:
    """Where the actor's input groups sit in the 880-d policy vector."""

    near: slice  # current + short-horizon targets
    long: slice
    proprio: slice
    dim: int
    long_frames: int = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "long_frames", (self.long.stop - self.long.start) // TARGET_DIM)

    @classmethod
    def from_structure(cls, policy: dict[str, slice]) -> ActorLayout:
        near = slice(policy["current_target"].start, policy["short_future_targets"].stop)
        proprio = slice(policy["motion_anchor_ori_b"].start, policy["prev_actions"].stop)
        return cls(near=near, long=policy["long_future_targets"], proprio=proprio, dim=proprio.stop)


class Actor(nn.Module):
    """Gaussian policy over the 29 joint offsets: (loc, scale) from the normalized policy observation."""

    def __init__(self, layout: ActorLayout, action_dim: int, config: ModelConfig) -> None:
        super().__init__()
        self.layout, self.config = layout, config
        self.norm = RunningNorm(layout.dim, config.obs_clip)
        near = layout.near.stop - layout.near.start
        proprio = layout.proprio.stop - layout.proprio.start
        width = near + proprio
        if config.use_future_encoder:
            self.encoder = FutureMotionEncoder(layout.long_frames, config.encoder_channels, config.encoder_kernel,
                                               config.encoder_out)
            width += config.encoder_out
        self.body = mlp([width, *config.actor_hidden, action_dim])
        self.log_std = nn.Parameter(torch.full((action_dim,), float(torch.log(torch.tensor(config.init_std)))))

    def features(self, policy_obs: torch.Tensor) -> torch.Tensor:
        x = self.norm(policy_obs)
        parts = [x[..., self.layout.near], x[..., self.layout.proprio]]
        if self.config.use_future_encoder:
            lead = x.shape[:-1]
            long = x[..., self.layout.long].reshape(-1, self.layout.long_frames, TARGET_DIM)
            parts.append(self.encoder(long).reshape(*lead, -1))
        return torch.cat(parts, dim=-1)

    def forward(self, policy_obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loc = self.body(self.features(policy_obs))
        return loc, self.log_std.exp().expand_as(loc)


class Critic(nn.Module):
    """State value from the normalized privileged observation."""

    def __init__(self, critic_dim: int, config: ModelConfig) -> None:
        super().__init__()
        self.norm = RunningNorm(critic_dim, config.obs_clip)
        self.body = mlp([critic_dim, *config.critic_hidden, 1])

    def forward(self, critic_obs: torch.Tensor) -> torch.Tensor:
        return self.body(self.norm(critic_obs))


class DeterministicActor(nn.Module):
    """The actor's mean action: what evaluation and the ONNX export run."""

    def __init__(self, actor: Actor) -> None:
        super().__init__()
        self.actor = actor

    def forward(self, policy_obs: torch.Tensor) -> torch.Tensor:
        return self.actor(policy_obs)[0]
