"""TokenizerConfig: the VQ-VAE motion tokenizer's architecture, quantizer and loss weights.

Presets (``TokenizerConfig.preset(name)``):

- ``paper``: the paper's configuration table (2 down-sampling stages of stride 2, latent dim 512,
  codebook 2048, width 512, 3 residual blocks, ReLU), about 19 M parameters.
- ``cpu``: the same structure and codebook size (so token ids mean the same vocabulary,
  ``<motion_token_0>``...``<motion_token_2047>``) with width = latent dim = 128, about 1.2 M
  parameters: trains on a few CPU cores in hours instead of days. The width is the only change.
- ``tiny``: width 32, latent 16, codebook 64, 2 residual blocks: for tests only.

Variants are made with ``dataclasses.replace``; every field is checked in ``__post_init__``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

FEATURE_DIM = 69  # SMPL pose 66 (axis-angle, root orientation first) + root translation 3


@dataclass(frozen=True)
class LossWeights:
    """The paper's loss weights: L = r*L1(m) + c*commit + v*L1(dm) + rr*L1(root rot) + p*L1(trans)."""

    recon: float = 1.0  # lambda_r
    commit: float = 0.02  # lambda_c
    vel: float = 0.10  # lambda_v
    root_rot: float = 0.5  # lambda_rr
    root_pos: float = 0.8  # lambda_p

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, (int, float)) or isinstance(value, bool) or not value >= 0:
                raise ValueError(f"LossWeights.{f.name} must be a non-negative number, got {value!r}")


@dataclass(frozen=True)
class TokenizerConfig:
    """Architecture (T2M-GPT-style 1-D conv VQ-VAE), quantizer and loss of the motion tokenizer."""

    feature_dim: int = FEATURE_DIM  # per-frame motion features in and out
    width: int = 512  # C: channels of the conv trunk
    code_dim: int = 512  # D: latent / codebook vector size
    codebook_size: int = 2048  # K
    down: int = 2  # temporal down-sampling stages; frames per token = stride ** down
    stride: int = 2
    depth: int = 3  # dilated residual blocks per stage
    dilation_growth: int = 3  # dilations growth**(depth-1) ... 1 (9, 3, 1 for depth 3)
    activation: str = "relu"
    ema_decay: float = 0.99
    reset_threshold: float = 1.0  # codes whose EMA usage (assignments per batch) falls below are re-drawn
    dead_after_steps: int = 0  # > 0: re-draw codes unused for this many steps instead (quantizer.py)
    std_floor: float = 1e-2  # normalizer std floor, in feature units (rad, m)
    fps: float = 30.0  # the frame rate the tokenizer expects; encode() refuses others
    loss: LossWeights = field(default_factory=LossWeights)

    def __post_init__(self) -> None:
        if isinstance(self.loss, dict):  # from JSON
            object.__setattr__(self, "loss", LossWeights(**self.loss))
        for name in ("feature_dim", "width", "code_dim", "codebook_size", "stride", "depth", "dilation_growth"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"TokenizerConfig.{name} must be a positive integer, got {value!r}")
        if not isinstance(self.down, int) or isinstance(self.down, bool) or self.down < 0:
            raise ValueError(f"TokenizerConfig.down must be a non-negative integer, got {self.down!r}")
        if self.stride != 2:
            raise ValueError(f"TokenizerConfig.stride must be 2 (kernel-4 strided convs), got {self.stride}")
        if self.activation != "relu":
            raise ValueError(f"TokenizerConfig.activation must be 'relu', got {self.activation!r}")
        if not 0.0 < self.ema_decay < 1.0:
            raise ValueError(f"TokenizerConfig.ema_decay must be in (0, 1), got {self.ema_decay}")
        if not isinstance(self.dead_after_steps, int) or isinstance(self.dead_after_steps, bool) \
                or self.dead_after_steps < 0:
            raise ValueError(f"TokenizerConfig.dead_after_steps must be an integer >= 0, got {self.dead_after_steps!r}")
        if not self.reset_threshold >= 0.0:
            raise ValueError(f"TokenizerConfig.reset_threshold must be >= 0, got {self.reset_threshold}")
        if not self.std_floor > 0.0:
            raise ValueError(f"TokenizerConfig.std_floor must be > 0, got {self.std_floor}")
        if not self.fps > 0.0:
            raise ValueError(f"TokenizerConfig.fps must be > 0, got {self.fps}")
        if not isinstance(self.loss, LossWeights):
            raise ValueError(f"TokenizerConfig.loss must be LossWeights, got {type(self.loss).__name__}")

    @property
    def frames_per_token(self) -> int:
        return self.stride**self.down

    @classmethod
    def preset(cls, name: str) -> TokenizerConfig:
        if name not in PRESETS:
            raise ValueError(f"unknown tokenizer preset {name!r}; choose from {sorted(PRESETS)}")
        return PRESETS[name]

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Any) -> TokenizerConfig:
        """The config from ``to_dict``'s output; unknown or ill-typed fields give a ValueError."""
        if not isinstance(data, dict):
            raise ValueError(f"tokenizer config must be a JSON object, got {type(data).__name__}")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"tokenizer config has unknown fields {unknown}")
        loss = data.get("loss", {})
        if not isinstance(loss, dict):
            raise ValueError("tokenizer config field 'loss' must be an object")
        try:
            return cls(**{**data, "loss": LossWeights(**loss)})
        except TypeError as exc:
            raise ValueError(f"tokenizer config: {exc}") from None


PRESETS: dict[str, TokenizerConfig] = {
    "paper": TokenizerConfig(),
    "cpu": TokenizerConfig(width=128, code_dim=128, dead_after_steps=20),
    "tiny": TokenizerConfig(width=32, code_dim=16, codebook_size=64, depth=2),
}
