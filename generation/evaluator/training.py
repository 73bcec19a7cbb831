"""Train the motion-text evaluator contrastively on the dataset's training split, with exact resume.

    zerowbc evaluator train --dataset DIR --out-dir runs/evaluator [--epochs 40] [--resume]

Each step draws ``batch_size`` training motions and one random paraphrase of each, and minimises the
symmetric InfoNCE loss of their cosine similarities at temperature ``temperature`` (0.1). Samples
whose drawn texts are the same string are all positives of each other (several sequences share a
templated instruction), so the loss never pushes a motion away from its own words. The frozen
MiniLM embeddings of every paraphrase are computed once before training; the trained parts are the
motion encoder and the text projection. ``--texts placement`` trains on each paraphrase followed by
where the prop and the goal are (generation.data.reader.row_texts), so that the evaluator's R-precision
and MM-Dist can tell motions of one instruction in different room layouts apart.

Run folder: ``checkpoint.safetensors`` (model, optimizer, RNG, history), ``history.json``,
``tensorboard/`` and ``evaluator/`` (the ``save_pretrained`` folder of the last checkpoint).
"""

from __future__ import annotations

import dataclasses
import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from generation.evaluator.model import EvaluatorConfig, MotionTextEvaluator, motion_features
from generation.smpl.motion import SMPLMotion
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
PRETRAINED_DIR = "evaluator"
STATE_FORMAT = "zerowbc.evaluator-train"
RUN_FILES = (CHECKPOINT_NAME, HISTORY_NAME, "tensorboard", PRETRAINED_DIR)


@dataclass(frozen=True)
class EvaluatorTrainConfig:
    dataset: str = ""
    out_dir: str = "runs/evaluator"
    epochs: int = 40
    batch_size: int = 64
    lr: float = 1e-3
    weight_decay: float = 1e-4
    temperature: float = 0.1
    width: int = 128
    embed_dim: int = 512
    seed: int = 0
    torch_threads: int = 1
    checkpoint_every: int = 200
    eval_clips: int = 256  # held-out pairs scored (R@1-3) after each epoch
    texts: str = "instruction"  # or "placement": each paraphrase followed by where the prop and goal are

    def __post_init__(self) -> None:
        from generation.data.reader import TEXT_MODES

        if self.texts not in TEXT_MODES:
            raise ValueError(f"evaluator training: texts must be one of {list(TEXT_MODES)}, got {self.texts!r}")
        for name in ("epochs", "batch_size", "checkpoint_every", "eval_clips", "width", "embed_dim"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"evaluator training: {name} must be a positive integer, got {value!r}")
        if self.batch_size < 2:
            raise ValueError("evaluator training: batch_size must be at least 2 (contrastive pairs)")
        if not 0.0 < self.lr < 1.0 or not self.weight_decay >= 0.0:
            raise ValueError("evaluator training: lr must be in (0, 1) and weight_decay >= 0")
        if not 0.0 < self.temperature <= 10.0:
            raise ValueError(f"evaluator training: temperature must be in (0, 10], got {self.temperature}")
        if not 0 <= self.seed < 2**63 or not 0 <= self.torch_threads <= 256:
            raise ValueError("evaluator training: seed must be in 0..2^63-1 and torch_threads in 0..256")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def contrastive_loss(motion: torch.Tensor, text: torch.Tensor, same_text: torch.Tensor, temperature: float
                     ) -> torch.Tensor:
    """Symmetric multi-positive InfoNCE of unit embeddings (B, D); ``same_text`` (B, B) marks positives."""
    logits = motion @ text.T / temperature
    m2t = -(torch.logsumexp(logits.masked_fill(~same_text, -torch.inf), 1) - torch.logsumexp(logits, 1))
    t2m = -(torch.logsumexp(logits.T.masked_fill(~same_text.T, -torch.inf), 1) - torch.logsumexp(logits.T, 1))
    return 0.5 * (m2t.mean() + t2m.mean())


class EvaluatorTrainer:
    def __init__(self, config: EvaluatorTrainConfig, train: list[SMPLMotion], heldout: list[SMPLMotion],
                 resume: bool = False, sentences=None) -> None:
        self.config = config
        self.out_dir = Path(config.out_dir)
        if config.torch_threads:
            torch.set_num_threads(config.torch_threads)
        if len(train) < config.batch_size:
            raise ValueError(f"evaluator training: {len(train)} training motions, fewer than a batch "
                             f"({config.batch_size})")
        from generation.evaluator.text_encoder import SentenceEncoder

        self.sentences = sentences or SentenceEncoder()
        torch.manual_seed(config.seed)
        self.rng = np.random.default_rng(config.seed)
        self.model = MotionTextEvaluator(EvaluatorConfig(width=config.width, embed_dim=config.embed_dim,
                                                         text_fingerprint=self.sentences.fingerprint,
                                                         texts=config.texts))
        self.model._sentences = self.sentences
        self.features = [motion_features(m) for m in train]
        self.model.set_normalizer(self.features)
        self.texts = [m.texts or [m.text] for m in train]
        self.sentence_table = self._embed_all(self.texts)
        self.heldout = heldout[: config.eval_clips]
        self.optimizer = torch.optim.AdamW(self.model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
        self.steps_per_epoch = len(train) // config.batch_size
        self.step = 0
        self.history: dict[str, list[dict[str, float]]] = {"train": [], "eval": []}
        self._writer = None
        if resume:
            self._load()

    def _embed_all(self, texts: list[list[str]]) -> dict[str, torch.Tensor]:
        unique = sorted({t for options in texts for t in options})
        return dict(zip(unique, torch.as_tensor(self.sentences.encode(unique)), strict=True))

    @property
    def total_steps(self) -> int:
        return self.config.epochs * self.steps_per_epoch

    def train(self, progress: bool = True, stop_after: int | None = None) -> dict[str, list[dict[str, float]]]:
        run_steps(self, self.config.checkpoint_every, desc="evaluator", progress=progress, stop_after=stop_after,
                  postfix=lambda r: {"loss": f"{r['loss']:.3f}"}, close=self._close_writer)
        return self.history

    def train_step(self) -> dict[str, float]:
        loss, accuracy = self._update()
        return {"loss": loss, "batch_top1": accuracy}

    def log(self, record: dict[str, float]) -> None:
        self._log("train", record)

    def after_step(self) -> None:
        if self.step % self.steps_per_epoch == 0 and self.heldout:
            self._log("eval", self.heldout_scores())

    def _close_writer(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def _update(self) -> tuple[float, float]:
        cfg = self.config
        pick = self.rng.choice(len(self.features), size=cfg.batch_size, replace=False)
        words = [self.texts[i][self.rng.integers(len(self.texts[i]))] for i in pick]
        x, lengths = self.model.batch([self.features[i] for i in pick])
        self.model.train()
        motion = self.model.motion(x, lengths)
        text = self.model.text(torch.stack([self.sentence_table[w] for w in words]))
        same = torch.as_tensor(np.array(words)[:, None] == np.array(words)[None, :])
        loss = contrastive_loss(motion, text, same, cfg.temperature)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.model.parameters(), 1.0)
        self.optimizer.step()
        with torch.no_grad():
            nearest = (motion @ text.T).argmax(1)
            accuracy = float(same[torch.arange(len(pick)), nearest].float().mean())
        return float(loss.detach()), accuracy

    def heldout_scores(self) -> dict[str, float]:
        """R@1-3 and MM-Dist of held-out motions against their first instruction, batches of 32."""
        from generation.evaluator.metrics import r_precision

        motion = self.model.embed_motions(self.heldout)
        text = self.model.embed_texts([m.text for m in self.heldout])
        if len(motion) < 32:
            return {}
        hits, mm = r_precision(text, motion)
        return {"r1": float(hits[0]), "r2": float(hits[1]), "r3": float(hits[2]), "mm_dist": mm}

    def _log(self, group: str, values: dict[str, float]) -> None:
        if not values:
            return
        self.history[group].append({"step": self.step, **values})
        if self._writer is None:
            from torch.utils.tensorboard import SummaryWriter

            self._writer = SummaryWriter(str(self.out_dir / "tensorboard"), purge_step=self.step)
        for name, value in values.items():
            self._writer.add_scalar(f"{group}/{name}", value, self.step)
        if group == "eval":
            logger.info("step %d: held-out R@1 %.3f R@3 %.3f MM-Dist %.3f", self.step, values["r1"], values["r3"],
                        values["mm_dist"])

    def save(self) -> Path:
        path = self.out_dir / CHECKPOINT_NAME
        optim_tensors, optim_meta = optimizer_state(self.optimizer)
        tensors = {f"model/{k}": v for k, v in self.model.state_dict().items()}
        tensors.update(optim_tensors)
        tensors["rng/torch"] = torch.get_rng_state()
        meta = {"config": self.config.to_dict(), "step": self.step, "optimizer": optim_meta,
                "rng_numpy": self.rng.bit_generator.state, "steps_per_epoch": self.steps_per_epoch,
                "history": self.history}
        save_state(path, STATE_FORMAT, tensors, meta)
        self.model.save_pretrained(self.out_dir / PRETRAINED_DIR)
        atomic_write_text(self.out_dir / HISTORY_NAME, json.dumps(self.history) + "\n")
        return path

    def _load(self) -> None:
        path = self.out_dir / CHECKPOINT_NAME
        tensors, meta = load_state(path, STATE_FORMAT)
        if meta.get("steps_per_epoch") != self.steps_per_epoch:
            raise StateError(f"{path}: the run had {meta.get('steps_per_epoch')} steps per epoch, this data gives "
                             f"{self.steps_per_epoch}; resume on the same dataset and batch size")
        if meta["config"].get("texts", "instruction") != self.config.texts:
            raise StateError(f"{path}: the run was trained on {meta['config'].get('texts', 'instruction')} texts, "
                             f"not {self.config.texts}; resume without --texts or start a new run")
        load_module_state(self.model, tensors, "model/", str(path))
        load_optimizer_state(self.optimizer, tensors, meta["optimizer"], str(path))
        torch.set_rng_state(tensors["rng/torch"])
        self.rng.bit_generator.state = meta["rng_numpy"]
        self.step = int(meta["step"])
        self.history = {"train": list(meta["history"]["train"]), "eval": list(meta["history"]["eval"])}


def saved_config(out_dir: str) -> EvaluatorTrainConfig:
    """The config stored in a run folder's checkpoint."""
    return saved_run_config(out_dir, CHECKPOINT_NAME, STATE_FORMAT, lambda config: EvaluatorTrainConfig(**config))
