"""MotionVQVAE: the T2M-GPT-style 1-D convolutional VQ-VAE that turns motions into token ids.

Encoder: conv(69 -> C, k3), ReLU, then ``down`` stages of [strided conv (k4, s2, p1), ResNet1D],
then conv(C -> D, k3). Decoder mirrors it: conv(D -> C, k3), ReLU, ``down`` stages of
[ResNet1D, nearest upsampling x2, conv(k3)], conv(k3), ReLU, conv(C -> 69, k3). A ResNet1D is
``depth`` residual blocks x + conv1(ReLU(conv3_dil(ReLU(x)))) with dilations growth**(depth-1) ... 1.

Frames per token = 2**down (4 with the presets). ``encode`` pads a clip whose length is not a
multiple of that by repeating its last frame; ``decode`` returns 4 * len(ids) frames and the
caller trims to the original length when it knows it (``encode_with_length`` / ``round_trip``).
The normalizer's mean and std are buffers, so they travel with the weights.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import torch
from torch import nn

from generation.smpl.motion import SMPLMotion
from generation.tokenizer.config import TokenizerConfig
from generation.tokenizer.features import Normalizer, features_to_motion, motion_to_features
from generation.tokenizer.losses import vq_loss
from generation.tokenizer.quantizer import EMAQuantizer


class ResBlock1D(nn.Module):
    def __init__(self, width: int, dilation: int) -> None:
        super().__init__()
        self.conv_dilated = nn.Conv1d(width, width, 3, padding=dilation, dilation=dilation)
        self.conv_out = nn.Conv1d(width, width, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.conv_out(torch.relu(self.conv_dilated(torch.relu(x))))


def resnet1d(width: int, depth: int, growth: int) -> nn.Sequential:
    # Largest dilation first, so the receptive field is built before the fine detail.
    return nn.Sequential(*[ResBlock1D(width, growth**i) for i in reversed(range(depth))])


def build_encoder(cfg: TokenizerConfig) -> nn.Sequential:
    layers: list[nn.Module] = [nn.Conv1d(cfg.feature_dim, cfg.width, 3, padding=1), nn.ReLU()]
    for _ in range(cfg.down):
        layers += [
            nn.Conv1d(cfg.width, cfg.width, 4, stride=2, padding=1),
            resnet1d(cfg.width, cfg.depth, cfg.dilation_growth),
        ]
    layers.append(nn.Conv1d(cfg.width, cfg.code_dim, 3, padding=1))
    return nn.Sequential(*layers)


def build_decoder(cfg: TokenizerConfig) -> nn.Sequential:
    layers: list[nn.Module] = [nn.Conv1d(cfg.code_dim, cfg.width, 3, padding=1), nn.ReLU()]
    for _ in range(cfg.down):
        layers += [
            resnet1d(cfg.width, cfg.depth, cfg.dilation_growth),
            nn.Upsample(scale_factor=2, mode="nearest"),
            nn.Conv1d(cfg.width, cfg.width, 3, padding=1),
        ]
    layers += [
        nn.Conv1d(cfg.width, cfg.width, 3, padding=1),
        nn.ReLU(),
        nn.Conv1d(cfg.width, cfg.feature_dim, 3, padding=1),
    ]
    return nn.Sequential(*layers)


class MotionVQVAE(nn.Module):
    """VQ-VAE motion tokenizer. Tensor methods take (B, T, 69) features with T a multiple of 4."""

    def __init__(self, config: TokenizerConfig, normalizer: Normalizer | None = None) -> None:
        super().__init__()
        self.config = config
        self.encoder = build_encoder(config)
        self.decoder = build_decoder(config)
        self.quantizer = EMAQuantizer(config.codebook_size, config.code_dim, config.ema_decay, config.reset_threshold,
                                      config.dead_after_steps)
        self.register_buffer("norm_mean", torch.zeros(config.feature_dim))
        self.register_buffer("norm_std", torch.ones(config.feature_dim))
        if normalizer is not None:
            self.set_normalizer(normalizer)

    # -- normalization -------------------------------------------------------------------------
    def set_normalizer(self, normalizer: Normalizer) -> None:
        mean = torch.as_tensor(np.asarray(normalizer.mean, np.float32)).reshape(-1)
        std = torch.as_tensor(np.asarray(normalizer.std, np.float32)).reshape(-1)
        if mean.shape != self.norm_mean.shape or std.shape != self.norm_std.shape or not bool((std > 0).all()):
            raise ValueError(f"normalizer needs mean and positive std of shape ({self.config.feature_dim},)")
        self.norm_mean.copy_(mean)
        self.norm_std.copy_(std)

    @property
    def normalizer(self) -> Normalizer:
        return Normalizer(self.norm_mean.cpu().numpy().copy(), self.norm_std.cpu().numpy().copy())

    def normalize(self, features: torch.Tensor) -> torch.Tensor:
        return (features - self.norm_mean) / self.norm_std

    def denormalize(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.norm_std + self.norm_mean

    # -- training ------------------------------------------------------------------------------
    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """Normalized features x (B, T, 69) -> ``recon`` (B, T, 69), ``z_e``/``z_q`` (B, D, T/4), ``ids`` (B, T/4)."""
        self._check_length(x.shape[1])
        z_e = self.encoder(x.permute(0, 2, 1))
        q = self.quantizer(z_e)
        recon = self.decoder(q["z_st"]).permute(0, 2, 1)
        return {"recon": recon, "z_e": z_e, "z_q": q["z_q"], "ids": q["ids"], "perplexity": q["perplexity"],
                "resets": q["resets"]}

    def compute_loss(self, x: torch.Tensor) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
        """Loss terms (with ``total``) and the forward outputs for normalized features x (B, T, 69)."""
        out = self(x)
        return vq_loss(x, out["recon"], out["z_e"], out["z_q"], self.config.loss), out

    # -- tokens --------------------------------------------------------------------------------
    @torch.no_grad()
    def encode_tensor(self, features: torch.Tensor) -> torch.Tensor:
        """Raw (unnormalized) features (B, T, 69), T a multiple of 4 -> ids (B, T/4) int64.

        Uses eval-mode semantics for the quantizer: the codebook is never touched here.
        """
        self._check_length(features.shape[1])
        z_e = self.encoder(self.normalize(features).permute(0, 2, 1))
        b, d, n = z_e.shape
        return self.quantizer.nearest(z_e.permute(0, 2, 1).reshape(-1, d).float()).view(b, n)

    @torch.no_grad()
    def decode_tensor(self, ids: torch.Tensor) -> torch.Tensor:
        """Ids (B, N) -> raw features (B, 4N, 69)."""
        if ids.dtype in (torch.float16, torch.float32, torch.float64, torch.bfloat16):
            raise ValueError("token ids must be integers")
        if ids.numel() and (int(ids.min()) < 0 or int(ids.max()) >= self.config.codebook_size):
            raise ValueError(f"token ids must lie in [0, {self.config.codebook_size})")
        return self.denormalize(self.decoder(self.quantizer.lookup(ids.long())).permute(0, 2, 1))

    def encode_with_length(self, motion: SMPLMotion) -> tuple[np.ndarray, int]:
        """Token ids (ceil(T/4),) int64 of ``motion`` and its original frame count T."""
        if abs(motion.fps - self.config.fps) > 1e-6:
            raise ValueError(
                f"{motion.name or 'motion'}: fps {motion.fps}, the tokenizer expects {self.config.fps} (resample first)"
            )
        if motion.up_axis != "z":
            motion = motion.to_z_up()
        t = motion.num_frames
        if t == 0:
            raise ValueError("cannot encode an empty motion")
        step = self.config.frames_per_token
        padded = math.ceil(t / step) * step
        # Edge padding of the motion (a held last pose, standing still): no motion the decoder must invent.
        held = dataclasses.replace(motion, pose=np.pad(motion.pose, ((0, padded - t), (0, 0)), mode="edge"),
                                   trans=np.pad(motion.trans, ((0, padded - t), (0, 0)), mode="edge"))
        x = torch.as_tensor(motion_to_features(held), device=self.norm_mean.device)[None]
        return self.encode_tensor(x)[0].cpu().numpy(), t

    def encode(self, motion: SMPLMotion) -> np.ndarray:
        """Token ids (ceil(T/4),) int64 in [0, K)."""
        return self.encode_with_length(motion)[0]

    def decode(self, ids: np.ndarray, fps: float = 30.0, start_xy: np.ndarray | None = None,
               num_frames: int | None = None) -> SMPLMotion:
        """The SMPLMotion (Z-up) of 4 * len(ids) frames (or the first ``num_frames``).

        Its horizontal path starts at ``start_xy`` (frame 0's trans x, y); by default the pelvis starts at
        the origin, the dataset's start-frame convention.
        """
        ids_t = torch.as_tensor(np.asarray(ids), device=self.norm_mean.device).reshape(1, -1)
        features = self.decode_tensor(ids_t)[0].cpu().numpy()
        if num_frames is not None:
            features = features[:num_frames]
        return features_to_motion(features, fps=fps, start_xy=start_xy)

    def round_trip(self, motion: SMPLMotion) -> SMPLMotion:
        """Encode and decode ``motion`` from its own start position, trimmed to its length."""
        motion = motion.to_z_up()
        ids, t = self.encode_with_length(motion)
        out = self.decode(ids, fps=motion.fps, start_xy=motion.trans[0, :2], num_frames=t)
        out.name = motion.name
        return out

    # -- persistence ---------------------------------------------------------------------------
    def save_pretrained(self, directory: str) -> None:
        from generation.tokenizer.pretrained import save_pretrained

        save_pretrained(self, directory)

    @classmethod
    def from_pretrained(cls, directory: str, device: str | torch.device = "cpu") -> MotionVQVAE:
        from generation.tokenizer.pretrained import load_pretrained

        return load_pretrained(directory, device=device)

    def _check_length(self, t: int) -> None:
        if t == 0 or t % self.config.frames_per_token:
            raise ValueError(f"clip length {t} must be a positive multiple of {self.config.frames_per_token}")
