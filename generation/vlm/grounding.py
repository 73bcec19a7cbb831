"""Stage 0: grounding pretraining for a vision tower that has none (the tiny CPU model's).

    zerowbc vlm ground --dataset DIR --out-dir runs/vlm_ground         # then stage 1 with --model runs/vlm_ground/final

Qwen2.5-VL-3B's vision tower arrives pretrained: it can point at and box objects, and the paper
freezes it. The tiny model's tower is random, and a random tower's merged tokens do not say where an
object is: a ridge probe from them to the target's start-frame position missed by 0.96 m on the
interaction test split, worse than always answering the mean position (0.89 m). Freezing that
tower, as the paper's recipe says, leaves the language model nothing to read the scene from.

This stage gives the tiny tower what pretraining gives the 3B's, from the dataset's own training
images (no test image is used). Each row's scene is re-rendered with segmentation from its stored
layout and camera, and for every merged image token (what the language model receives) the tower
learns two things: the share of the token's pixels covered by each prop kind (:data:`PROP_KINDS`),
and the start-frame (x, y) of the props it shows. A linear head per token reads both and is thrown
away after; the tower and merger are what ``final/`` keeps. Stages 1 and 2 then freeze them, as the
paper does. Only the vision tower, its merger and the head train here; the language model stays as built.

Width: the first tries, on the 1,600 interaction images, gave a held-out target position error of
0.97 m after 15 epochs for the tower at width 32 (lr 2e-3; no better than the mean answer) and
0.69 m after 30 epochs at width 64 (lr 3e-3), so the tiny preset's tower is 64 wide.

Held-out measure (test split, every epoch): for the instruction's target kind, the token the head
rates most covered, whether that token shows the target (``detect_hit``) and how far the position
it reads is from the target (``target_error_m``).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from generation.train_loop import run_steps
from generation.training_state import (
    StateError,
    load_optimizer_state,
    load_state,
    optimizer_state,
    save_state,
    saved_run_config,
)
from generation.vlm.model import MotionGenerator
from zerowbc_envs.utils.atomic import atomic_write_text

logger = logging.getLogger(__name__)

CHECKPOINT_NAME = "checkpoint.safetensors"
HISTORY_NAME = "history.json"
INITIAL_DIR = "initial"
FINAL_DIR = "final"
STATE_FORMAT = "zerowbc.vlm-ground"
RUN_FILES = (CHECKPOINT_NAME, HISTORY_NAME, "tensorboard", INITIAL_DIR, FINAL_DIR)
# Prop kinds a token may show; a task's goal marker (a floor disc) is its own kind.
PROP_KINDS = ("ball", "box", "chair", "obstacle", "sofa", "marker")
GROUND_SOURCES = ("ego_interaction", "ego_general")  # the sources with images


@dataclass(frozen=True)
class GroundingConfig:
    """Everything that decides a grounding run; stored in its checkpoint, checked where it is built."""

    dataset: str = ""
    out_dir: str = "runs/vlm_ground"
    motion_tokenizer: str = "checkpoints/tokenizer_cpu"  # the VQ-VAE the tiny model is built around
    text_vocab_size: int = 1024
    sources: tuple[str, ...] = GROUND_SOURCES
    epochs: int = 30
    batch_size: int = 32
    lr: float = 3e-3
    weight_decay: float = 0.01
    warmup_steps: int = 50
    coverage_weight: float = 10.0  # the coverage shares are small numbers; this balances them with the positions
    position_weight: float = 1.0
    seed: int = 0
    torch_threads: int = 1
    checkpoint_every: int = 200
    eval_samples: int = 400  # test-split rows measured every epoch (0: none)
    max_train_samples: int = 0  # 0: every training row with an image (a smaller number is for tests)

    def __post_init__(self) -> None:
        from generation.data.reader import SOURCES

        object.__setattr__(self, "sources", tuple(self.sources))
        if not self.sources or set(self.sources) - set(GROUND_SOURCES) or len(set(self.sources)) != len(self.sources):
            raise ValueError(f"grounding: sources must be distinct names from {list(GROUND_SOURCES)} (those with "
                             f"images; {sorted(set(SOURCES) - set(GROUND_SOURCES))} have none), got {list(self.sources)}")
        for name, low in (("text_vocab_size", 257), ("epochs", 1), ("batch_size", 1), ("warmup_steps", 0),
                          ("seed", 0), ("torch_threads", 0), ("checkpoint_every", 1), ("eval_samples", 0),
                          ("max_train_samples", 0)):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise ValueError(f"grounding: {name} must be an integer >= {low}, got {value!r}")
        if not 0.0 < self.lr < 1.0:
            raise ValueError(f"grounding: lr must be in (0, 1), got {self.lr}")
        for name in ("weight_decay", "coverage_weight", "position_weight"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"grounding: {name} must be a finite number >= 0, got {value!r}")
        if not self.motion_tokenizer:
            raise ValueError("grounding: motion_tokenizer must name a VQ-VAE folder")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> GroundingConfig:
        unknown = sorted(set(data) - {f.name for f in dataclasses.fields(cls)})
        if unknown:
            raise ValueError(f"grounding config has unknown fields {unknown}")
        return cls(**{**data, "sources": tuple(data.get("sources", GROUND_SOURCES))})

    def learning_rate(self, step: int, total_steps: int) -> float:
        """Linear warmup, then cosine decay to 0 at the last step."""
        if step < self.warmup_steps:
            return self.lr * (step + 1) / self.warmup_steps
        progress = (step - self.warmup_steps) / max(1, total_steps - self.warmup_steps)
        return self.lr * 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))


# ---------------------------------------------------------------------------- labels
def token_labels(segmentation: np.ndarray, kinds: list[str], positions: np.ndarray,
                 tokens: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Per merged token of a ``tokens`` = (rows, cols) grid: coverage (T, K) and prop position (T, 2).

    ``segmentation`` (H, W) holds prop indices (-1: room), ``kinds[i]`` is prop i's entry of
    :data:`PROP_KINDS` and ``positions[i]`` its start-frame (x, y). A token's coverage of kind k is the
    share of its pixels showing a prop of that kind; its position is the coverage-weighted mean of
    the positions of the props it shows (0 where it shows none). H and W must divide by the grid.
    """
    rows, cols = tokens
    height, width = segmentation.shape
    if height % rows or width % cols:
        raise ValueError(f"a {height}x{width} segmentation does not split into {rows}x{cols} tokens")
    coverage = np.zeros((rows, cols, len(PROP_KINDS)), np.float32)
    weighted = np.zeros((rows, cols, 2), np.float32)
    for index, (kind, xy) in enumerate(zip(kinds, positions)):
        share = (segmentation == index).reshape(rows, height // rows, cols, width // cols).mean(axis=(1, 3))
        coverage[..., PROP_KINDS.index(kind)] += share
        weighted += share[..., None] * np.asarray(xy, np.float32)
    total = coverage.sum(-1, keepdims=True)
    position = np.where(total > 0, weighted / np.maximum(total, 1e-9), 0.0).astype(np.float32)
    return coverage.reshape(-1, len(PROP_KINDS)), position.reshape(-1, 2)


@dataclass
class GroundingRows:
    """Images (processed once) and their per-token labels; ``target`` (N, 3) = (kind index or -1, x, y)."""

    pixel_values: list[torch.Tensor]
    grids: list[torch.Tensor]
    coverage: torch.Tensor  # (N, T, K)
    position: torch.Tensor  # (N, T, 2)
    target: np.ndarray

    def __len__(self) -> int:
        return len(self.pixel_values)

    def batch(self, index) -> tuple[torch.Tensor, torch.Tensor]:
        index = [int(i) for i in index]
        return torch.cat([self.pixel_values[i] for i in index]), torch.cat([self.grids[i] for i in index])


def read_grounding_rows(dataset: str, split: str, sources: tuple[str, ...], generator: MotionGenerator,
                        limit: int = 0) -> GroundingRows:
    """The split's image rows with labels from segmentation re-rendered from each row's scene."""
    from generation.data.camera import ChestCamera
    from generation.data.reader import read_split
    from generation.data.render import EgoRenderer
    from generation.data.scene import Pose2D
    from generation.data.scene_props import place, staged_from_dict
    from generation.vlm.inputs import encode_image

    table = read_split(dataset, split, columns=["image", "scene"], sources=sources)
    if limit:
        table = table.select(range(min(limit, len(table))))
    vision = generator.model.config.vision_config
    merge, patch = vision.spatial_merge_size, vision.patch_size
    pixel_values, grids, coverage, position, targets = [], [], [], [], []
    renderers: dict[tuple[int, int], EgoRenderer] = {}
    try:
        for row in table:
            pixels, grid = encode_image(generator.image_processor, row["image"])
            _, grid_h, grid_w = (int(v) for v in grid[0])
            # Segmentation at the size the tower sees (the processor's resize), so tokens cover whole pixels.
            size = (grid_h * patch, grid_w * patch)
            if size not in renderers:
                renderers[size] = EgoRenderer(size)
            renderer = renderers[size]
            scene = json.loads(row["scene"])
            staged = staged_from_dict(scene)
            origin = Pose2D(**scene["world_from_start"])
            view = renderer.render_camera(place(staged, origin).spec, ChestCamera(**scene["camera"]), origin.x,
                                          origin.y, origin.yaw, segmentation=True)
            kinds = ["marker" if role == "marker" else prop.kind for prop, role in zip(staged.spec.props, staged.roles)]
            xy = np.array([[p.x, p.y] for p in staged.spec.props], np.float32).reshape(-1, 2)
            cov, pos = token_labels(view.segmentation, kinds, xy, (grid_h // merge, grid_w // merge))
            target = staged.index("target")
            targets.append((PROP_KINDS.index(kinds[target]), *xy[target]) if target is not None else (-1, 0.0, 0.0))
            pixel_values.append(pixels)
            grids.append(grid)
            coverage.append(torch.from_numpy(cov))
            position.append(torch.from_numpy(pos))
    finally:
        for renderer in renderers.values():
            renderer.close()
    if not pixel_values:
        raise ValueError(f"grounding: the {split} split has no rows of {list(sources)}")
    if len({tuple(c.shape) for c in coverage}) != 1:
        raise ValueError("grounding: the images differ in size; the dataset's images must share one size")
    return GroundingRows(pixel_values, grids, torch.stack(coverage), torch.stack(position),
                         np.array(targets, np.float64))


# ---------------------------------------------------------------------------- model and loss
class GroundingHead(nn.Module):
    """Per merged image token: coverage logits (K) and the position (x, y) of what it shows."""

    def __init__(self, hidden_size: int) -> None:
        super().__init__()
        self.linear = nn.Linear(hidden_size, len(PROP_KINDS) + 2)

    def forward(self, tokens: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.linear(tokens)
        return out[..., :len(PROP_KINDS)], out[..., len(PROP_KINDS):]


def image_tokens(generator: MotionGenerator, pixel_values: torch.Tensor, grids: torch.Tensor) -> torch.Tensor:
    """(B, T, hidden): the merger's output per image, what the language model gets in place of the image pads."""
    out = generator.model.model.get_image_features(pixel_values, grids).pooler_output
    return torch.stack(list(out))


def grounding_loss(logits: torch.Tensor, position: torch.Tensor, coverage_target: torch.Tensor,
                   position_target: torch.Tensor, coverage_weight: float, position_weight: float) -> dict:
    """Coverage: BCE against the shares; position: smooth L1 (m) on the tokens that show a prop, weighted by how much."""
    coverage = nn.functional.binary_cross_entropy_with_logits(logits, coverage_target)
    weight = coverage_target.sum(-1).clamp(max=1.0)
    per_token = nn.functional.smooth_l1_loss(position, position_target, reduction="none").sum(-1)
    where = (per_token * weight).sum() / weight.sum().clamp(min=1e-6)
    total = coverage_weight * coverage + position_weight * where
    return {"total": total, "coverage": coverage, "position": where}


def grounding_metrics(coverage_logits: torch.Tensor, position: torch.Tensor, rows: GroundingRows) -> dict:
    """Over rows with a target: the token rated most covered by the target's kind, whether it shows the
    target kind (``detect_hit``) and the distance from the position it reads to the target (m)."""
    scores, pos = coverage_logits.detach().numpy(), position.detach().numpy()
    hits, errors = [], []
    for n, (kind, x, y) in enumerate(rows.target):
        if kind < 0:
            continue
        token = int(scores[n, :, int(kind)].argmax())
        hits.append(float(rows.coverage[n, token, int(kind)] > 0))
        errors.append(float(np.hypot(pos[n, token, 0] - x, pos[n, token, 1] - y)))
    if not errors:
        return {}
    return {"detect_hit": float(np.mean(hits)), "target_error_m": float(np.mean(errors)),
            "target_error_median_m": float(np.median(errors)), "targets": len(errors)}


# ---------------------------------------------------------------------------- the trainer
@dataclass
class History:
    train: list[dict[str, float]] = field(default_factory=list)
    eval: list[dict[str, float]] = field(default_factory=list)


class GroundingTrainer:
    """Owns the tiny generator, the head, the optimizer and the labelled rows of a grounding run."""

    def __init__(self, config: GroundingConfig, resume: bool = False) -> None:
        from generation.vlm.training import build_tiny_generator, frozen_fingerprint

        self.config = config
        self.out_dir = Path(config.out_dir)
        if config.torch_threads:
            torch.set_num_threads(config.torch_threads)
        meta = tensors = None
        if resume:
            tensors, meta = load_state(self.out_dir / CHECKPOINT_NAME, STATE_FORMAT)
        else:
            torch.manual_seed(config.seed)
            build_tiny_generator(config.dataset, config.motion_tokenizer, config.text_vocab_size).save_pretrained(
                self.out_dir / INITIAL_DIR)
        if not (self.out_dir / INITIAL_DIR / "config.json").is_file():
            raise StateError(f"{self.out_dir}: the run's {INITIAL_DIR}/ model folder is missing")
        self.generator = MotionGenerator.from_pretrained(self.out_dir / INITIAL_DIR, dtype=torch.float32)
        model = self.generator.model
        for p in model.parameters():
            p.requires_grad_(False)
        for p in model.model.visual.parameters():
            p.requires_grad_(True)
        torch.manual_seed(config.seed + 1)
        self.head = GroundingHead(model.config.text_config.hidden_size)
        self.parameters = {f"visual/{n}": p for n, p in model.model.visual.named_parameters()}
        self.parameters.update({f"head/{n}": p for n, p in self.head.named_parameters()})
        self.fingerprint = frozen_fingerprint(self.generator)
        started = time.perf_counter()
        self.rows = read_grounding_rows(config.dataset, "train", config.sources, self.generator,
                                        config.max_train_samples)
        self.eval_rows = (read_grounding_rows(config.dataset, "test", config.sources, self.generator,
                                              config.eval_samples) if config.eval_samples else None)
        logger.info("grounding labels of %d training and %d test images rendered in %.0f s", len(self.rows),
                    len(self.eval_rows or ()), time.perf_counter() - started)
        if len(self.rows) < config.batch_size:
            raise ValueError(f"grounding: {len(self.rows)} training images, fewer than one batch of {config.batch_size}")
        self.steps_per_epoch = len(self.rows) // config.batch_size
        decay = [p for p in self.parameters.values() if p.ndim >= 2]
        no_decay = [p for p in self.parameters.values() if p.ndim < 2]
        self.optimizer = torch.optim.AdamW([{"params": decay, "weight_decay": config.weight_decay},
                                            {"params": no_decay, "weight_decay": 0.0}], lr=config.lr)
        self.step = 0
        self.history = History()
        self._writer = None
        if meta is not None:
            self._load(tensors, meta)

    @property
    def total_steps(self) -> int:
        return self.config.epochs * self.steps_per_epoch

    def train(self, progress: bool = True, stop_after: int | None = None) -> History:
        run_steps(self, self.config.checkpoint_every, desc="vlm ground", progress=progress, stop_after=stop_after,
                  close=self._close_writer, postfix=lambda r: {"loss": f"{r['loss']:.3f}"})
        return self.history

    def step_rows(self, step: int) -> np.ndarray:
        """Row indices of update ``step``: a permutation per epoch, a pure function of seed and epoch."""
        epoch, within = divmod(step, self.steps_per_epoch)
        order = np.random.default_rng([self.config.seed, epoch]).permutation(len(self.rows))
        return order[within * self.config.batch_size:(within + 1) * self.config.batch_size]

    def train_step(self) -> dict[str, float]:
        cfg = self.config
        started = time.perf_counter()
        lr = cfg.learning_rate(self.step, self.total_steps)
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        pick = self.step_rows(self.step)
        self.generator.model.train()
        logits, position = self.head(image_tokens(self.generator, *self.rows.batch(pick)))
        terms = grounding_loss(logits, position, self.rows.coverage[pick], self.rows.position[pick],
                               cfg.coverage_weight, cfg.position_weight)
        self.optimizer.zero_grad(set_to_none=True)
        terms["total"].backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(list(self.parameters.values()), 1.0)
        self.optimizer.step()
        return {"loss": float(terms["total"].detach()), "coverage": float(terms["coverage"].detach()),
                "position": float(terms["position"].detach()), "lr": lr, "grad_norm": float(grad_norm),
                "seconds": time.perf_counter() - started}

    @torch.no_grad()
    def evaluate(self, rows: GroundingRows, batch: int = 64) -> dict[str, float]:
        was_training = self.generator.model.training
        self.generator.model.eval()
        outs = [self.head(image_tokens(self.generator, *rows.batch(range(i, min(i + batch, len(rows))))))
                for i in range(0, len(rows), batch)]
        self.generator.model.train(was_training)
        return grounding_metrics(torch.cat([o[0] for o in outs]), torch.cat([o[1] for o in outs]), rows)

    def after_step(self) -> None:
        if self.eval_rows is not None and self.step % self.steps_per_epoch == 0:
            metrics = self.evaluate(self.eval_rows)
            self.history.eval.append({"step": self.step, "epoch": self.step / self.steps_per_epoch, **metrics})
            writer = self._tensorboard()
            for name, value in metrics.items():
                writer.add_scalar(f"heldout/{name}", value, self.step)
            logger.info("epoch %d: held-out target found in %.0f %% of images, position error %.2f m",
                        self.step // self.steps_per_epoch, 100 * metrics.get("detect_hit", float("nan")),
                        metrics.get("target_error_m", float("nan")))

    def finish(self) -> None:
        self.generator.model.eval()
        self.generator.save_pretrained(self.out_dir / FINAL_DIR)

    # -- logging and checkpoints ---------------------------------------------------------------
    def _tensorboard(self):
        if self._writer is None:
            from torch.utils.tensorboard import SummaryWriter

            self._writer = SummaryWriter(str(self.out_dir / "tensorboard"), purge_step=self.step)
        return self._writer

    def _close_writer(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def log(self, record: dict[str, float]) -> None:
        self.history.train.append({"step": self.step, "epoch": self.step / self.steps_per_epoch, **record})
        writer = self._tensorboard()
        for name, value in record.items():
            writer.add_scalar(f"{'loss' if name in ('loss', 'coverage', 'position') else 'train'}/{name}", value,
                              self.step)

    def save(self) -> Path:
        path = self.out_dir / CHECKPOINT_NAME
        optim_tensors, optim_meta = optimizer_state(self.optimizer)
        tensors = {f"param/{n}": p for n, p in self.parameters.items()}
        tensors.update(optim_tensors)
        tensors["rng/torch"] = torch.get_rng_state()
        meta = {"config": self.config.to_dict(), "step": self.step, "optimizer": optim_meta,
                "start_fingerprint": self.fingerprint, "rows": len(self.rows),
                "steps_per_epoch": self.steps_per_epoch, "history": dataclasses.asdict(self.history)}
        save_state(path, STATE_FORMAT, tensors, meta)
        atomic_write_text(self.out_dir / HISTORY_NAME, json.dumps(dataclasses.asdict(self.history)) + "\n")
        return path

    def _load(self, tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> None:
        where = str(self.out_dir / CHECKPOINT_NAME)
        if meta.get("start_fingerprint") != self.fingerprint:
            raise StateError(f"{where}: the run's {INITIAL_DIR}/ folder changed since the run began")
        if meta.get("rows") != len(self.rows) or meta.get("steps_per_epoch") != self.steps_per_epoch:
            raise StateError(f"{where}: the run had {meta.get('rows')} images and {meta.get('steps_per_epoch')} "
                             f"steps per epoch, this data gives {len(self.rows)} and {self.steps_per_epoch}")
        found = {k[len("param/"):]: v for k, v in tensors.items() if k.startswith("param/")}
        if set(found) != set(self.parameters):
            raise StateError(f"{where}: the checkpoint's parameters do not match the model")
        with torch.no_grad():
            for name, param in self.parameters.items():
                if found[name].shape != param.shape:
                    raise StateError(f"{where}: {name} is {tuple(found[name].shape)}, the model has "
                                     f"{tuple(param.shape)}")
                param.copy_(found[name])
        load_optimizer_state(self.optimizer, tensors, meta["optimizer"], where)
        torch.set_rng_state(tensors["rng/torch"])
        self.step = int(meta["step"])
        history = meta.get("history", {})
        self.history = History(train=list(history.get("train", [])), eval=list(history.get("eval", [])))


def saved_config(out_dir: str | os.PathLike) -> GroundingConfig:
    """The config stored in a grounding run folder's checkpoint."""
    return saved_run_config(out_dir, CHECKPOINT_NAME, STATE_FORMAT, GroundingConfig.from_dict)
