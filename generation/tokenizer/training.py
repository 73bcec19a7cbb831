"""Train the VQ-VAE motion tokenizer on the synthetic dataset's training split, with exact resume.

    python -m generation.tokenizer train --dataset DIR --out-dir runs/tokenizer [--preset cpu] [--resume]

An *epoch* shows every training frame once on average: it is ``sum(T_i) // window`` random windows
of ``window`` frames, clips drawn in proportion to their length, batched with ``drop_last``. The
learning rate is AdamW's ``lr`` times ``lr_gamma`` per milestone epoch passed (a pure function of the
epoch, so a resume needs no scheduler state). The paper prints the milestones (150/250/350 of 1500
epochs) but not the factor; we use 0.5.

The run folder holds ``checkpoint.safetensors`` (model, optimizer, RNG, history; written atomically
at every ``checkpoint_every`` steps and at the end), ``history.json``, ``tensorboard/`` (every loss
term, perplexity, codebook usage, learning rate, held-out MPJPE) and ``tokenizer/`` (the
``save_pretrained`` folder of the last checkpoint). ``--resume`` continues bit for bit on the CPU:
the same batches, the same updates, the same curve.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from generation.smpl.motion import SMPLMotion
from generation.tokenizer.config import TokenizerConfig
from generation.tokenizer.features import VEL_XY, fit_normalizer, motion_to_features
from generation.tokenizer.losses import TERMS
from generation.tokenizer.model import MotionVQVAE
from generation.train_loop import run_steps
from generation.training_state import (
    StateError,
    load_module_state,
    load_optimizer_state,
    load_state,
    optimizer_state,
    save_state,
    saved_run_config,
)
from zerowbc_envs.utils.atomic import atomic_write_text

logger = logging.getLogger(__name__)

CHECKPOINT_NAME = "checkpoint.safetensors"
HISTORY_NAME = "history.json"
PRETRAINED_DIR = "tokenizer"
STATE_FORMAT = "zerowbc.tokenizer-train"
RUN_FILES = (CHECKPOINT_NAME, HISTORY_NAME, "tensorboard", PRETRAINED_DIR)


@dataclass(frozen=True)
class TokenizerTrainConfig:
    """Everything that decides a tokenizer run; stored in its checkpoint, checked where it is built."""

    model: str = "cpu"  # TokenizerConfig preset
    dataset: str = ""
    out_dir: str = "runs/tokenizer"
    epochs: int = 1500
    batch_size: int = 256
    window: int = 64  # frames per training window (a multiple of 4)
    lr: float = 2e-4
    lr_milestones: tuple[int, ...] = (150, 250, 350)
    lr_gamma: float = 0.5
    weight_decay: float = 0.0
    betas: tuple[float, float] = (0.9, 0.99)
    grad_clip: float = 1.0
    mixed_precision: str = "auto"  # "auto": FP16 autocast with a grad scaler on CUDA, FP32 on CPU; "fp32"
    device: str = "cpu"
    seed: int = 0
    torch_threads: int = 1  # CPU threads; tiny convolutions on shared cores run fastest on one
    checkpoint_every: int = 200  # steps
    eval_every: int = 1  # epochs between held-out MPJPE measurements
    eval_clips: int = 64  # held-out (test split) clips measured each time
    max_train_clips: int = 0  # 0: every training clip (a smaller number is for tests)

    def __post_init__(self) -> None:
        object.__setattr__(self, "lr_milestones", tuple(int(m) for m in self.lr_milestones))
        object.__setattr__(self, "betas", tuple(float(b) for b in self.betas))
        TokenizerConfig.preset(self.model)
        for name in ("epochs", "batch_size", "window", "checkpoint_every", "eval_every", "eval_clips"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"tokenizer training: {name} must be a positive integer, got {value!r}")
        if self.window % TokenizerConfig.preset(self.model).frames_per_token:
            raise ValueError(f"tokenizer training: window {self.window} must be a multiple of "
                             f"{TokenizerConfig.preset(self.model).frames_per_token}")
        if not 0.0 < self.lr < 1.0:
            raise ValueError(f"tokenizer training: lr must be in (0, 1), got {self.lr}")
        if not 0.0 < self.lr_gamma <= 1.0:
            raise ValueError(f"tokenizer training: lr_gamma must be in (0, 1], got {self.lr_gamma}")
        if list(self.lr_milestones) != sorted(set(self.lr_milestones)) or any(m < 1 for m in self.lr_milestones):
            raise ValueError(f"tokenizer training: lr_milestones must be increasing positive epochs, "
                             f"got {self.lr_milestones}")
        if not self.weight_decay >= 0.0 or not all(0.0 <= b < 1.0 for b in self.betas) or len(self.betas) != 2:
            raise ValueError("tokenizer training: weight_decay must be >= 0 and betas two numbers in [0, 1)")
        if not self.grad_clip > 0.0:
            raise ValueError(f"tokenizer training: grad_clip must be > 0, got {self.grad_clip}")
        if self.mixed_precision not in ("auto", "fp32"):
            raise ValueError(f"tokenizer training: mixed_precision must be 'auto' or 'fp32', got "
                             f"{self.mixed_precision!r}")
        if not 0 <= self.seed < 2**63:
            raise ValueError(f"tokenizer training: seed must be in 0..2^63-1, got {self.seed}")
        if not isinstance(self.torch_threads, int) or not 0 <= self.torch_threads <= 256:
            raise ValueError(f"tokenizer training: torch_threads must be in 0..256 (0: torch's default), "
                             f"got {self.torch_threads}")
        if not isinstance(self.max_train_clips, int) or self.max_train_clips < 0:
            raise ValueError(f"tokenizer training: max_train_clips must be >= 0, got {self.max_train_clips}")

    @classmethod
    def preset(cls, name: str, **overrides: Any) -> TokenizerTrainConfig:
        if name not in TRAIN_PRESETS:
            raise ValueError(f"unknown tokenizer training preset {name!r}; choose from {sorted(TRAIN_PRESETS)}")
        return dataclasses.replace(TRAIN_PRESETS[name], **overrides)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TokenizerTrainConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"tokenizer training config has unknown fields {unknown}")
        return cls(**data)

    def learning_rate(self, epoch: int) -> float:
        return self.lr * self.lr_gamma ** sum(epoch >= m for m in self.lr_milestones)

    def amp_enabled(self) -> bool:
        return self.mixed_precision == "auto" and torch.device(self.device).type == "cuda"


TRAIN_PRESETS: dict[str, TokenizerTrainConfig] = {
    # The paper's table: AdamW 2e-4 decayed at 150/250/350, batch 256, clip 1.0, FP16, 1500 epochs.
    "paper": TokenizerTrainConfig(model="paper", device="cuda", torch_threads=0),
    # The CPU budget this project's shipped tokenizer was trained with: same optimizer and loss, a smaller
    # batch (more updates per CPU hour), a higher lr (better after 2 epochs: checkpoints/tokenizer_cpu/README.md)
    # and a schedule compressed to what one core does in about 50 minutes.
    "cpu": TokenizerTrainConfig(model="cpu", epochs=25, batch_size=64, lr=5e-4, lr_milestones=(15, 20, 23),
                                checkpoint_every=100),
    "tiny": TokenizerTrainConfig(model="tiny", epochs=2, batch_size=8, window=16, lr_milestones=(1,),
                                 checkpoint_every=4, eval_clips=4),
}


@dataclass
class MotionWindows:
    """Training features of many clips in one (F, 69) array, and the windows an epoch draws from them."""

    features: np.ndarray  # (F, 69) float32, clips back to back
    starts: np.ndarray  # (N,) first frame of each clip in ``features``
    lengths: np.ndarray  # (N,)

    @classmethod
    def from_motions(cls, motions: list[SMPLMotion]) -> MotionWindows:
        feats = [motion_to_features(m) for m in motions]
        lengths = np.array([len(f) for f in feats], dtype=np.int64)
        starts = np.concatenate(([0], np.cumsum(lengths)[:-1])).astype(np.int64)
        return cls(np.concatenate(feats).astype(np.float32), starts, lengths)

    def windows_per_epoch(self, window: int) -> int:
        return max(1, int(self.lengths.sum()) // window)

    def epoch_windows(self, window: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """(clip index, offset) of every window of one epoch, in random order."""
        n = self.windows_per_epoch(window)
        clips = rng.choice(len(self.lengths), size=n, p=self.lengths / self.lengths.sum())
        room = np.maximum(self.lengths[clips] - window, 0)
        offsets = np.floor(rng.random(n) * (room + 1)).astype(np.int64)
        return clips, offsets

    def batch(self, clips: np.ndarray, offsets: np.ndarray, window: int) -> np.ndarray:
        """(B, window, 69); a clip shorter than the window holds its last pose, standing still, as ``encode`` does."""
        frame = offsets[:, None] + np.arange(window)[None]
        beyond = frame >= self.lengths[clips, None]
        index = np.minimum(frame, self.lengths[clips, None] - 1) + self.starts[clips, None]
        out = self.features[index]
        out[..., VEL_XY][beyond] = 0.0
        return out


def train_steps_per_epoch(data: MotionWindows, config: TokenizerTrainConfig) -> int:
    return max(1, data.windows_per_epoch(config.window) // config.batch_size)


@dataclass
class History:
    """Every step's loss terms and statistics, and the held-out metrics of every evaluation."""

    train: list[dict[str, float]] = field(default_factory=list)
    eval: list[dict[str, float]] = field(default_factory=list)


class TokenizerTrainer:
    """Owns the model, optimizer, data and RNG of a run; ``train()`` runs until ``config.epochs``."""

    def __init__(self, config: TokenizerTrainConfig, train_motions: list[SMPLMotion],
                 eval_motions: list[SMPLMotion], resume: bool = False) -> None:
        self.config = config
        self.out_dir = Path(config.out_dir)
        if config.torch_threads:
            torch.set_num_threads(config.torch_threads)
        self.device = torch.device(config.device)
        if self.device.type == "cuda" and not torch.cuda.is_available():
            raise ValueError("tokenizer training: device 'cuda' asked for, but torch sees no GPU")
        if config.max_train_clips:
            train_motions = train_motions[: config.max_train_clips]
        if not train_motions:
            raise ValueError("tokenizer training: no training motions")
        self.data = MotionWindows.from_motions(train_motions)
        self.eval_motions = eval_motions[: config.eval_clips]
        self.steps_per_epoch = train_steps_per_epoch(self.data, config)
        torch.manual_seed(config.seed)
        self.rng = np.random.default_rng(config.seed)
        self.model = MotionVQVAE(TokenizerConfig.preset(config.model), fit_normalizer(train_motions,
                                 TokenizerConfig.preset(config.model).std_floor)).to(self.device)
        self.optimizer = torch.optim.AdamW(self.model.parameters(), lr=config.lr, betas=config.betas,
                                           weight_decay=config.weight_decay)
        self.scaler = torch.amp.GradScaler("cuda", enabled=config.amp_enabled())
        self.step = 0
        self.history = History()
        self._epoch_plan: tuple[np.ndarray, np.ndarray] | None = None
        self._writer = None
        if resume:
            self._load()

    # -- the loop ------------------------------------------------------------------------------
    @property
    def total_steps(self) -> int:
        return self.config.epochs * self.steps_per_epoch

    def train(self, progress: bool = True, stop_after: int | None = None) -> History:
        """Train to ``config.epochs``, or until step ``stop_after`` (then checkpoint, as a time budget would)."""
        run_steps(self, self.config.checkpoint_every, desc="tokenizer", progress=progress, stop_after=stop_after,
                  postfix=lambda r: {"loss": f"{r['total']:.3f}", "ppl": f"{r['perplexity']:.0f}"},
                  close=self._close_writer)
        return self.history

    def after_step(self) -> None:
        if self.step % self.steps_per_epoch == 0 and (self.step // self.steps_per_epoch) % self.config.eval_every == 0:
            self._log_eval()

    def train_step(self) -> dict[str, float]:
        cfg = self.config
        epoch, within = divmod(self.step, self.steps_per_epoch)
        if within == 0 or self._epoch_plan is None:
            # The plan is a function of the RNG state at the epoch's start, which the checkpoint keeps.
            self._epoch_start_rng = self.rng.bit_generator.state
            self._epoch_plan = self.data.epoch_windows(cfg.window, self.rng)
        clips, offsets = self._epoch_plan
        pick = slice(within * cfg.batch_size, (within + 1) * cfg.batch_size)
        x = torch.as_tensor(self.data.batch(clips[pick], offsets[pick], cfg.window), device=self.device)
        for group in self.optimizer.param_groups:
            group["lr"] = cfg.learning_rate(epoch)
        self.model.train()
        with torch.autocast(device_type=self.device.type, dtype=torch.float16, enabled=cfg.amp_enabled()):
            terms, out = self.model.compute_loss(self.model.normalize(x))
        self.optimizer.zero_grad(set_to_none=True)
        self.scaler.scale(terms["total"]).backward()
        self.scaler.unscale_(self.optimizer)
        grad_norm = torch.nn.utils.clip_grad_norm_(self.model.parameters(), cfg.grad_clip)
        self.scaler.step(self.optimizer)
        self.scaler.update()
        result = {name: float(terms[name].detach()) for name in (*TERMS, "total")}
        result.update(perplexity=float(out["perplexity"]), grad_norm=float(grad_norm),
                      lr=cfg.learning_rate(epoch), codes_reset=int(out["resets"]))
        return result

    # -- logging -------------------------------------------------------------------------------
    def _close_writer(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def _tensorboard(self):
        if self._writer is None:
            from torch.utils.tensorboard import SummaryWriter

            self._writer = SummaryWriter(str(self.out_dir / "tensorboard"), purge_step=self.step + 1)
        return self._writer

    def log(self, terms: dict[str, float]) -> None:
        self.history.train.append({"step": self.step, "epoch": self.step / self.steps_per_epoch, **terms})
        writer = self._tensorboard()
        for name, value in terms.items():
            group = "loss" if name in (*TERMS, "total") else "train"
            writer.add_scalar(f"{group}/{name}", value, self.step)

    def _log_eval(self) -> None:
        if not self.eval_motions:
            return
        from generation.tokenizer.metrics import reconstruction_metrics

        metrics = reconstruction_metrics(self.model, self.eval_motions)
        self.history.eval.append({"step": self.step, "epoch": self.step / self.steps_per_epoch, **metrics})
        writer = self._tensorboard()
        for name, value in metrics.items():
            writer.add_scalar(f"heldout/{name}", value, self.step)
        logger.info("step %d (epoch %.1f): held-out MPJPE %.1f mm, codes used %.0f%%", self.step,
                    self.step / self.steps_per_epoch, metrics["mpjpe_mm"], 100 * metrics["code_share"])

    # -- checkpoints ---------------------------------------------------------------------------
    def save(self) -> Path:
        path = self.out_dir / CHECKPOINT_NAME
        optim_tensors, optim_meta = optimizer_state(self.optimizer)
        tensors = {f"model/{k}": v for k, v in self.model.state_dict().items()}
        tensors.update(optim_tensors)
        tensors["rng/torch"] = torch.get_rng_state()
        epoch_start = getattr(self, "_epoch_start_rng", self.rng.bit_generator.state)
        meta = {"config": self.config.to_dict(), "step": self.step, "optimizer": optim_meta,
                "scaler": self.scaler.state_dict(), "rng_numpy": self.rng.bit_generator.state,
                "rng_numpy_epoch_start": epoch_start, "steps_per_epoch": self.steps_per_epoch,
                "history": dataclasses.asdict(self.history)}
        save_state(path, STATE_FORMAT, tensors, meta)
        # The pretrained folder and the history follow the checkpoint, so both always match a checkpoint.
        self.model.save_pretrained(str(self.out_dir / PRETRAINED_DIR))
        atomic_write_text(self.out_dir / HISTORY_NAME, json.dumps(dataclasses.asdict(self.history)) + "\n")
        return path

    def _load(self) -> None:
        path = self.out_dir / CHECKPOINT_NAME
        tensors, meta = load_state(path, STATE_FORMAT)
        if meta.get("steps_per_epoch") != self.steps_per_epoch:
            raise StateError(f"{path}: the run had {meta.get('steps_per_epoch')} steps per epoch, this data gives "
                             f"{self.steps_per_epoch}; resume on the same dataset and batch size")
        load_module_state(self.model, tensors, "model/", str(path))
        load_optimizer_state(self.optimizer, tensors, meta["optimizer"], str(path))
        self.scaler.load_state_dict(meta["scaler"])
        torch.set_rng_state(tensors["rng/torch"])
        self.step = int(meta["step"])
        history = meta.get("history", {})
        self.history = History(train=list(history.get("train", [])), eval=list(history.get("eval", [])))
        if self.step % self.steps_per_epoch:
            # Mid-epoch: redraw this epoch's plan from the RNG state it started with.
            self.rng.bit_generator.state = meta["rng_numpy_epoch_start"]
            self._epoch_start_rng = self.rng.bit_generator.state
            self._epoch_plan = self.data.epoch_windows(self.config.window, self.rng)
        self.rng.bit_generator.state = meta["rng_numpy"]


def saved_config(out_dir: str | os.PathLike) -> TokenizerTrainConfig:
    """The config stored in a run folder's checkpoint."""
    return saved_run_config(out_dir, CHECKPOINT_NAME, STATE_FORMAT, TokenizerTrainConfig.from_dict)

