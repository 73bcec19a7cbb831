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
# How the actor reads the long-horizon targets: through the future-motion encoder (the paper's), or
# flat into its MLP (a plain MLP actor, the network rsl_rl and SB3 train: the benchmarks' same-work row
# and the encoder's own ablation).
LONG_HORIZON_INPUTS = ("encoder", "flat")


@dataclass(frozen=True)
class ModelConfig:
    actor_hidden: tuple[int, ...] = (512, 256, 128)  # the field's PPO sizes (REFERENCES.md)
    critic_hidden: tuple[int, ...] = (512, 256, 128)
    encoder_channels: int = 64
    encoder_kernel: int = 3
    encoder_out: int = 128
    use_future_encoder: bool = True  # False: the w/o F.C. ablation drops the long horizon and its encoder
    long_horizon: str = "encoder"  # one of LONG_HORIZON_INPUTS; ignored without the long horizon
    init_std: float = 1.0
    obs_clip: float = 5.0

    def __post_init__(self) -> None:
        if self.long_horizon not in LONG_HORIZON_INPUTS:
            raise ValueError(f"long_horizon must be one of {', '.join(LONG_HORIZON_INPUTS)}, got {self.long_horizon!r}")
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


def row_moments(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, int]:
    """Mean, population variance (float64, two passes) and count of the rows of ``x`` (..., D).

    Column-wise ``torch.var`` strides across rows: 8 ms for 1536 x 1149 on this project's CPU,
    against 3 ms for the mean and the mean of squared deviations.
    """
    x = x.reshape(-1, x.shape[-1]).to(torch.float64)
    mean = x.mean(0)
    return mean, (x - mean).square_().mean(0), x.shape[0]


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
        self.update_moments(*row_moments(x))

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
            # In place: a linear layer's backward does not read its output, so no copy is kept.
            layers.append(activation(inplace=True))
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
        long = policy["long_future_targets"]
        if not (near.start == 0 and near.stop == long.start and long.stop == proprio.start):
            raise ValueError("the policy observation must be near targets, long targets, proprioception, in order")
        return cls(near=near, long=long, proprio=proprio, dim=proprio.stop)


class Actor(nn.Module):
    """Gaussian policy over the 29 joint offsets: (loc, scale) from the normalized policy observation."""

    def __init__(self, layout: ActorLayout, action_dim: int, config: ModelConfig) -> None:
        super().__init__()
        self.layout, self.config = layout, config
        self.norm = RunningNorm(layout.dim, config.obs_clip)
        near = layout.near.stop - layout.near.start
        proprio = layout.proprio.stop - layout.proprio.start
        width = near + proprio
        self.flat = config.use_future_encoder and config.long_horizon == "flat"
        if self.flat:
            width = layout.dim  # near, long and proprio are the whole vector, in that order
        elif config.use_future_encoder:
            self.encoder = FutureMotionEncoder(layout.long_frames, config.encoder_channels, config.encoder_kernel,
                                               config.encoder_out)
            width += config.encoder_out
        self.body = mlp([width, *config.actor_hidden, action_dim])
        self.log_std = nn.Parameter(torch.full((action_dim,), float(torch.log(torch.tensor(config.init_std)))))

    def forward(self, policy_obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.from_normalized(self.norm(policy_obs))

    def from_normalized(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(loc, scale) from the normalized policy observation."""
        if self.flat:
            loc = self.body(x)
        elif not self.config.use_future_encoder:
            loc = self.body(torch.cat([x[..., self.layout.near], x[..., self.layout.proprio]], dim=-1))
        else:
            # The first layer as two products over its weight's column blocks: the observation needs no
            # gradient, so backward forms the input gradient for the encoder's 128 columns alone, not
            # for all 518 (three quarters of that GEMM saved).
            direct = torch.cat([x[..., self.layout.near], x[..., self.layout.proprio]], dim=-1)
            long = x[..., self.layout.long].reshape(-1, self.layout.long_frames, TARGET_DIM)
            encoded = self.encoder(long).reshape(*x.shape[:-1], -1)
            first, width = self.body[0], direct.shape[-1]
            hidden = (nn.functional.linear(direct, first.weight[:, :width], first.bias)
                      + nn.functional.linear(encoded, first.weight[:, width:]))
            loc = self.body[1:](hidden)
        return loc, self.log_std.exp().expand_as(loc)


class Critic(nn.Module):
    """State value from the normalized privileged observation."""

    def __init__(self, critic_dim: int, config: ModelConfig) -> None:
        super().__init__()
        self.norm = RunningNorm(critic_dim, config.obs_clip)
        self.body = mlp([critic_dim, *config.critic_hidden, 1])

    def forward(self, critic_obs: torch.Tensor) -> torch.Tensor:
        return self.from_normalized(self.norm(critic_obs))

    def from_normalized(self, x: torch.Tensor) -> torch.Tensor:
        return self.body(x)


class PreNormalized(nn.Module):
    """An actor or critic on inputs that its own normalizer has already mapped.

    The PPO update normalizes its batch once, not once per epoch: the statistics change only
    after the update. ``net`` is the one child, so the parameters come in ``net``'s order.
    """

    def __init__(self, net: Actor | Critic) -> None:
        super().__init__()
        self.net = net

    def forward(self, x: torch.Tensor):
        return self.net.from_normalized(x)


class DeterministicActor(nn.Module):
    """The actor's mean action: what evaluation and the ONNX export run."""

    def __init__(self, actor: Actor) -> None:
        super().__init__()
        self.actor = actor

    def forward(self, policy_obs: torch.Tensor) -> torch.Tensor:
        return self.actor(policy_obs)[0]
