"""The evaluator's encoders: a motion encoder and a text projection into one 512-d unit-sphere space.

Motion features (per frame, from the neutral-skeleton SMPL forward kinematics in the sample's start
frame, so direction and distance to where the person goes are kept): the pelvis position (3), the
other 21 joints relative to the pelvis (63) and every joint's velocity (66, m/s): 132 channels,
normalised with training statistics stored in the model. The motion encoder is three stride-2
convolutions (kernel 4, to 3.75 steps per second) and two dilated ones (receptive field about 8 s),
then the mean and the max over the valid steps (masked, so padding never enters) projected to
512. A recurrent encoder as in Guo et al., and this one at width 256 and 4x down-sampling, both
cost about 2.3 s per batch of 64 on one CPU core here, too slow to train on this machine. The text side is the frozen MiniLM embedding (384)
through a two-layer MLP. Both outputs are L2-normalised: the contrastive loss compares cosines, and
the metrics' Euclidean distances are then chord distances on the same sphere.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from generation.evaluator.text_encoder import EMBED_DIM
from generation.smpl.motion import SMPLMotion, forward_kinematics

MOTION_DIM = 3 + 63 + 66
FORMAT = "zerowbc-motion-text-evaluator"
VERSION = 1
MAX_FRAMES = 900  # 30 s at 30 fps; longer motions are cut (the dataset's are at most 15 s)


@dataclass(frozen=True)
class EvaluatorConfig:
    width: int = 128
    embed_dim: int = 512
    fps: float = 30.0
    text_model: str = "all-MiniLM-L6-v2"
    text_fingerprint: str = ""  # sha256 of the text model's weights the evaluator was trained with
    texts: str = "instruction"  # the texts it was trained on and scores against (generation.data.reader.TEXT_MODES)

    def __post_init__(self) -> None:
        from generation.data.reader import TEXT_MODES

        if self.texts not in TEXT_MODES:
            raise ValueError(f"EvaluatorConfig.texts must be one of {list(TEXT_MODES)}, got {self.texts!r}")
        for name in ("width", "embed_dim"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or not 8 <= value <= 4096:
                raise ValueError(f"EvaluatorConfig.{name} must be an integer in 8..4096, got {value!r}")
        if not self.fps > 0:
            raise ValueError(f"EvaluatorConfig.fps must be > 0, got {self.fps}")


def motion_features(motion: SMPLMotion) -> np.ndarray:
    """(T, 132) float32 evaluator features of a motion (Z-up, start frame)."""
    positions = forward_kinematics(motion.to_z_up())[0][:MAX_FRAMES]  # (T, 22, 3)
    pelvis = positions[:, 0]
    relative = (positions[:, 1:] - pelvis[:, None]).reshape(len(positions), -1)
    if len(positions) > 1:
        velocity = np.gradient(positions, 1.0 / motion.fps, axis=0).reshape(len(positions), -1)
    else:
        velocity = np.zeros((len(positions), 66))
    return np.concatenate([pelvis, relative, velocity], axis=1).astype(np.float32)


class MotionEncoder(nn.Module):
    def __init__(self, config: EvaluatorConfig) -> None:
        super().__init__()
        w = config.width
        self.conv = nn.Sequential(nn.Conv1d(MOTION_DIM, w, 4, stride=2, padding=1), nn.LeakyReLU(0.2),
                                  nn.Conv1d(w, w, 4, stride=2, padding=1), nn.LeakyReLU(0.2),
                                  nn.Conv1d(w, w, 4, stride=2, padding=1), nn.LeakyReLU(0.2),
                                  nn.Conv1d(w, w, 3, padding=3, dilation=3), nn.LeakyReLU(0.2),
                                  nn.Conv1d(w, w, 3, padding=9, dilation=9), nn.LeakyReLU(0.2))
        self.out = nn.Linear(2 * w, config.embed_dim)

    def forward(self, x: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
        """x (B, T, 132) normalised, lengths (B,) valid frames -> (B, D) unit vectors."""
        h = self.conv(x.permute(0, 2, 1))  # (B, w, T/8)
        steps = torch.clamp(lengths // 8, min=1, max=h.shape[2]).to(h.device)
        valid = torch.arange(h.shape[2], device=h.device)[None, None, :] < steps[:, None, None]
        # Masked mean and max over time: the padding of shorter clips in a batch never enters.
        mean = (h * valid).sum(2) / steps[:, None]
        peak = h.masked_fill(~valid, -torch.inf).amax(2)
        return nn.functional.normalize(self.out(torch.cat([mean, peak], dim=-1)), dim=-1)


class TextProjection(nn.Module):
    def __init__(self, config: EvaluatorConfig) -> None:
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(EMBED_DIM, config.embed_dim), nn.LeakyReLU(0.2),
                                 nn.Linear(config.embed_dim, config.embed_dim))

    def forward(self, sentence: torch.Tensor) -> torch.Tensor:
        return nn.functional.normalize(self.mlp(sentence), dim=-1)


class MotionTextEvaluator(nn.Module):
    """Both encoders and the motion normaliser. ``embed_motions`` / ``embed_texts`` give (N, D) arrays."""

    def __init__(self, config: EvaluatorConfig) -> None:
        super().__init__()
        self.config = config
        self.motion = MotionEncoder(config)
        self.text = TextProjection(config)
        self.register_buffer("norm_mean", torch.zeros(MOTION_DIM))
        self.register_buffer("norm_std", torch.ones(MOTION_DIM))
        self._sentences = None

    def set_normalizer(self, features: list[np.ndarray]) -> None:
        stacked = np.concatenate(features).astype(np.float64)
        self.norm_mean.copy_(torch.as_tensor(stacked.mean(0), dtype=torch.float32))
        self.norm_std.copy_(torch.as_tensor(np.maximum(stacked.std(0), 1e-2), dtype=torch.float32))

    def batch(self, features: list[np.ndarray]) -> tuple[torch.Tensor, torch.Tensor]:
        """Pad (T_i, 132) feature arrays into a normalised (B, T_max, 132) tensor and their lengths."""
        lengths = torch.as_tensor([len(f) for f in features])
        t_max = int(lengths.max())
        t_max += (-t_max) % 8
        x = torch.zeros(len(features), t_max, MOTION_DIM)
        for i, f in enumerate(features):
            x[i, : len(f)] = torch.as_tensor(f)
        x = (x - self.norm_mean) / self.norm_std
        mask = torch.arange(t_max)[None, :, None] < lengths[:, None, None]
        return x * mask, lengths

    def sentence_encoder(self):
        from generation.evaluator.text_encoder import SentenceEncoder

        if self._sentences is None:
            self._sentences = SentenceEncoder()
            if self.config.text_fingerprint and self._sentences.fingerprint != self.config.text_fingerprint:
                raise ValueError(f"the installed {self.config.text_model} differs from the one this evaluator was "
                                 f"trained with (weights fingerprint); its scores would not be comparable")
        return self._sentences

    @torch.no_grad()
    def embed_motions(self, motions: list[SMPLMotion], batch_size: int = 64) -> np.ndarray:
        self.eval()
        for m in motions:
            if abs(m.fps - self.config.fps) > 1e-6:
                raise ValueError(f"{m.name or 'motion'}: fps {m.fps}, the evaluator expects {self.config.fps}")
        out = []
        for start in range(0, len(motions), batch_size):
            x, lengths = self.batch([motion_features(m) for m in motions[start:start + batch_size]])
            out.append(self.motion(x, lengths).numpy())
        return np.concatenate(out) if out else np.zeros((0, self.config.embed_dim), np.float32)

    @torch.no_grad()
    def embed_texts(self, texts: list[str]) -> np.ndarray:
        self.eval()
        sentences = torch.as_tensor(self.sentence_encoder().encode(texts))
        return self.text(sentences).numpy()

    # -- persistence (the Hugging Face layout, no pickle) ---------------------------------------
    def save_pretrained(self, directory: str | os.PathLike) -> Path:
        from generation.pretrained_io import write_folder

        doc = {"format": FORMAT, "version": VERSION, "config": asdict(self.config)}
        return write_folder(directory, doc, self.state_dict())

    @classmethod
    def from_pretrained(cls, directory: str | os.PathLike) -> MotionTextEvaluator:
        from generation.pretrained_io import read_folder

        def build(doc: dict) -> MotionTextEvaluator:
            if doc.get("format") != FORMAT or doc.get("version") != VERSION:
                raise ValueError(f"{directory}: not a {FORMAT} v{VERSION} folder")
            config = doc.get("config")
            if not isinstance(config, dict):
                raise ValueError(f"{directory}: config.json has no config object")
            try:
                return cls(EvaluatorConfig(**config))
            except TypeError as error:
                raise ValueError(f"{directory}: {error}") from None

        return read_folder(directory, build).eval()

