"""Fine-tune the motion generator on the dataset's training split, in the paper's two stages, with exact resume.

    python -m generation.vlm train --dataset DIR --preset stage1 --motion-tokenizer checkpoints/tokenizer_cpu
    python -m generation.vlm train --dataset DIR --preset stage2            # starts from runs/vlm_stage1/final

Stage 1 (the paper's Nymeria + HumanML3D) trains on ``ego_general`` + ``text_only`` rows, stage 2 (its
self-collected data) on ``ego_interaction``. ``model="tiny"`` builds the CPU model, its BPE trained on
every training instruction and paraphrase; ``model="tiny-gpt"`` builds the text-only MotionGPT-style
baseline of the same size and tokens (generation.vlm.text_gpt; modality "text"); any other value is a
folder for generation.vlm.loading.load_generator (stage 1's ``final/``, or a plain Qwen2.5-VL folder
plus ``motion_tokenizer``). ``modality`` ("image_text", "text", "image") is what every sample shows the
model (generation.vlm.modality: the paper's modality ablation trains a model per input); it is
recorded in the trained folder's settings.

Data: the split stays an in-memory ``datasets.Dataset``; every motion is encoded to VQ-VAE codes once at
start (kept per row id); images are decoded and processed, prompts tokenized, per batch inside the step.
An epoch is a permutation of the rows (a pure function of seed and epoch) cut into updates of
``batch_size * grad_accumulation`` samples, the remainder dropped; each sample of an update draws one
paraphrase of its instruction (a pure function of seed and step). An update's loss is the NLL over all
labelled tokens of its micro-batches, as one large batch would give.

Learning rate: linear warmup over ``warmup_steps`` updates, then cosine decay to 0 at the last update
(or constant), a pure function of the step. AdamW over the trainable parameters only (no decay on norms
and biases), gradients clipped at ``grad_clip``, FP32 weights (BF16 autocast on CUDA). ``train_mode``
"decoder" is the paper's (vision frozen; LM, embeddings, head trained); "lora" trains peft adapters on
the LM's projections plus the embeddings and head (the motion tokens' rows are new).

Run folder: ``checkpoint.safetensors`` holds only what training changes (trainable parameters, AdamW's
moments, torch RNG, step, history) and names the folder the run started from (``initial/`` for tiny,
written at start) with a fingerprint of its frozen part; resume rebuilds the model from that folder and
loads the trainable state over it. Also ``history.json``, ``tensorboard/`` and, at the end, ``final/``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import importlib.util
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

from generation.train_loop import run_steps
from generation.training_state import (
    StateError,
    load_optimizer_state,
    load_state,
    optimizer_state,
    save_state,
    saved_run_config,
)
from generation.vlm.endpoint import endpoint_loss
from generation.vlm.loading import load_generator
from generation.vlm.modality import MODALITIES, ablate
from generation.vlm.model import MotionGenerator
from generation.vlm.motion_lm import MotionTokenLM
from generation.vlm.text_gpt import TextMotionGPT
from zerowbc_envs.utils.atomic import atomic_write_text

logger = logging.getLogger(__name__)

CHECKPOINT_NAME = "checkpoint.safetensors"
HISTORY_NAME = "history.json"
INITIAL_DIR = "initial"  # the freshly built tiny model a run starts from (its frozen weights live here)
FINAL_DIR = "final"
STATE_FORMAT = "zerowbc.vlm-train"
TARGET_HEAD = "target_head"  # the auxiliary head's parameter prefix in the checkpoint (target_weight > 0)
RUN_FILES = (CHECKPOINT_NAME, HISTORY_NAME, "tensorboard", INITIAL_DIR, FINAL_DIR)
STAGES = ("stage1", "stage2")
STAGE_SOURCES = {"stage1": ("ego_general", "text_only"), "stage2": ("ego_interaction",)}
ROW_COLUMNS = ["id", "source", "instruction", "paraphrases", "image", "pose", "trans", "fps", "scene"]
LORA_TARGETS = ("q_proj", "k_proj", "v_proj", "o_proj", "gate_proj", "up_proj", "down_proj")


NEW_MODELS = ("tiny", "tiny-gpt")  # built fresh by the run (written to initial/), not read from a folder
_CHOICES = {"stage": STAGES, "modality": MODALITIES, "schedule": ("cosine", "constant"), "precision": ("auto", "fp32"),
            "train_mode": ("decoder", "lora")}
_MIN_INT = {"epochs": 1, "batch_size": 1, "grad_accumulation": 1, "checkpoint_every": 1, "lora_rank": 1,
            "lora_alpha": 1, "text_vocab_size": 257, "warmup_steps": 0, "max_train_samples": 0, "seed": 0,
            "torch_threads": 0}


@dataclass(frozen=True)
class VLMTrainConfig:
    """Everything that decides a generator run; stored in its checkpoint, checked where it is built."""

    dataset: str = ""
    out_dir: str = "runs/vlm_stage1"
    stage: str = "stage1"
    sources: tuple[str, ...] = ()  # () -> the stage's (STAGE_SOURCES)
    model: str = "tiny"  # "tiny" (a new CPU model), "tiny-gpt" (the text-only baseline) or a model folder
    modality: str = "image_text"  # what each sample shows the model: "image_text", "text" or "image"
    motion_tokenizer: str = ""  # VQ-VAE folder; "" -> the model folder's motion_tokenizer/
    text_vocab_size: int = 1024  # BPE size of the tiny model's text tokenizer
    epochs: int = 20
    batch_size: int = 8  # samples per micro-batch
    grad_accumulation: int = 1  # micro-batches per optimizer step
    lr: float = 1e-3
    weight_decay: float = 0.01
    betas: tuple[float, float] = (0.9, 0.999)
    warmup_steps: int = 100
    schedule: str = "cosine"  # after warmup: "cosine" (to 0 at the last step) or "constant"
    grad_clip: float = 1.0
    precision: str = "auto"  # "auto": BF16 autocast on CUDA when supported, FP32 on CPU; "fp32"
    train_mode: str = "decoder"  # "decoder" (the paper's: vision frozen) or "lora" (needs peft)
    lora_rank: int = 16
    lora_alpha: int = 32
    gradient_checkpointing: bool = False  # recompute LM activations in backward (the 3B on one GPU)
    paraphrases: bool = True  # each step draws a random paraphrase of every sample's instruction
    device: str = "cpu"
    seed: int = 0
    torch_threads: int = 1  # CPU threads (0: torch's default)
    checkpoint_every: int = 500  # optimizer steps
    max_train_samples: int = 0  # 0: every row of the stage's sources (a smaller number is for tests)
    # Beyond the paper: weight of an auxiliary loss, the squared error (m^2) of a linear head that reads the
    # task's target (start frame) from the LM's last hidden state at <motion_start>. 0: the paper's loss only.
    target_weight: float = 0.0
    # Beyond the paper: weight of the end-point loss (generation.vlm.endpoint), the squared error (m^2) of where
    # the teacher-forced predicted codes end the pelvis, decoded by the frozen VQ-VAE. 0: off.
    endpoint_weight: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "betas", tuple(float(b) for b in self.betas))
        for name, allowed in _CHOICES.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"vlm training: {name} must be one of {list(allowed)}, got {getattr(self, name)!r}")
        from generation.data.reader import SOURCES

        sources = tuple(self.sources) or STAGE_SOURCES[self.stage]
        if set(sources) - set(SOURCES) or len(set(sources)) != len(sources):
            raise ValueError(f"vlm training: sources must be distinct names from {list(SOURCES)}, got {list(sources)}")
        object.__setattr__(self, "sources", sources)
        if not isinstance(self.model, str) or not self.model.strip():
            raise ValueError("vlm training: model must be 'tiny' or a model folder")
        if self.stage == "stage2" and self.model in NEW_MODELS:
            raise ValueError("vlm training: stage 2 fine-tunes stage 1's model; pass model=<stage 1 run>/final")
        if self.model == "tiny-gpt" and (self.modality != "text" or self.train_mode != "decoder"):
            raise ValueError("vlm training: the text-only baseline (tiny-gpt) trains with modality 'text' and "
                             "train_mode 'decoder'")
        for name, low in _MIN_INT.items():
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise ValueError(f"vlm training: {name} must be an integer >= {low}, got {value!r}")
        if not 0.0 < self.lr < 1.0:
            raise ValueError(f"vlm training: lr must be in (0, 1), got {self.lr}")
        if not self.weight_decay >= 0.0 or len(self.betas) != 2 or not all(0.0 <= b < 1.0 for b in self.betas):
            raise ValueError("vlm training: weight_decay must be >= 0 and betas two numbers in [0, 1)")
        if not self.grad_clip > 0.0:
            raise ValueError(f"vlm training: grad_clip must be > 0, got {self.grad_clip}")
        for name in ("target_weight", "endpoint_weight"):
            weight = getattr(self, name)
            if not (isinstance(weight, (int, float)) and not isinstance(weight, bool) and 0.0 <= weight <= 100.0):
                raise ValueError(f"vlm training: {name} must be in [0, 100], got {weight!r}")
        if self.train_mode == "lora" and importlib.util.find_spec("peft") is None:
            raise ValueError("vlm training: train_mode 'lora' needs the peft package (pip install peft)")
        if not 0 <= self.seed < 2**63 or not 0 <= self.torch_threads <= 256:
            raise ValueError("vlm training: seed must be in 0..2^63-1 and torch_threads in 0..256 (0: torch's default)")

    @classmethod
    def preset(cls, name: str, **overrides: Any) -> VLMTrainConfig:
        if name not in TRAIN_PRESETS:
            raise ValueError(f"unknown vlm training preset {name!r}; choose from {sorted(TRAIN_PRESETS)}")
        base = TRAIN_PRESETS[name]
        if "stage" in overrides and "sources" not in overrides:
            overrides["sources"] = ()  # a new stage brings its own sources
        return dataclasses.replace(base, **overrides)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> VLMTrainConfig:
        unknown = sorted(set(data) - {f.name for f in dataclasses.fields(cls)})
        if unknown:
            raise ValueError(f"vlm training config has unknown fields {unknown}")
        return cls(**{**data, "sources": tuple(data.get("sources", ()))})

    @property
    def samples_per_step(self) -> int:
        return self.batch_size * self.grad_accumulation

    def learning_rate(self, step: int, total_steps: int) -> float:
        """The lr of update ``step`` (0-based) of ``total_steps``: linear warmup, then cosine or constant."""
        if step < self.warmup_steps:
            return self.lr * (step + 1) / self.warmup_steps
        if self.schedule == "constant":
            return self.lr
        progress = (step - self.warmup_steps) / max(1, total_steps - self.warmup_steps)
        return self.lr * 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))

    def autocast_dtype(self, device: torch.device) -> torch.dtype | None:
        if self.precision == "auto" and device.type == "cuda" and torch.cuda.is_bf16_supported():
            return torch.bfloat16
        return None


TRAIN_PRESETS: dict[str, VLMTrainConfig] = {
    # The CPU pipeline: the tiny model on the shipped 2048-code tokenizer, then stage 2 from its final folder.
    "stage1": VLMTrainConfig(motion_tokenizer="checkpoints/tokenizer_cpu"),
    "stage2": VLMTrainConfig(stage="stage2", model="runs/vlm_stage1/final", out_dir="runs/vlm_stage2",
                             epochs=30, lr=3e-4, warmup_steps=20, checkpoint_every=200),
    # The paper's model on one GPU: Qwen2.5-VL-3B (a local folder), fine-tuning learning rates.
    "qwen-stage1": VLMTrainConfig(model="checkpoints/Qwen2.5-VL-3B-Instruct", motion_tokenizer="checkpoints/"
                                  "tokenizer_cpu", out_dir="runs/vlm_qwen_stage1", epochs=3, batch_size=4,
                                  grad_accumulation=8, lr=2e-5, weight_decay=0.0, warmup_steps=30,
                                  gradient_checkpointing=True, device="cuda", torch_threads=0, checkpoint_every=200),
    "qwen-stage2": VLMTrainConfig(stage="stage2", model="runs/vlm_qwen_stage1/final", out_dir="runs/vlm_qwen_stage2",
                                  epochs=5, batch_size=4, grad_accumulation=8, lr=1e-5, weight_decay=0.0,
                                  warmup_steps=10, gradient_checkpointing=True, device="cuda", torch_threads=0,
                                  checkpoint_every=50),
    "tiny-test": VLMTrainConfig(epochs=2, batch_size=2, grad_accumulation=2, lr=3e-3, warmup_steps=2,
                                text_vocab_size=300, checkpoint_every=1000, max_train_samples=8),
}


@dataclass
class TrainRows:
    """The training rows of a run: the in-memory table (images decoded on access), texts and cached codes."""

    table: Any  # datasets.Dataset with id and image
    ids: list[str]
    texts: list[list[str]]  # per row: its instruction, then its other paraphrases (distinct)
    codes: dict[str, np.ndarray]  # row id -> VQ-VAE codes (N,) int64
    targets: np.ndarray  # (N, 2) each row's target in its start frame (generation.data.reader.row_target); NaN: none

    def __len__(self) -> int:
        return len(self.ids)


def read_rows(config: VLMTrainConfig, motion_tokenizer) -> TrainRows:
    """The stage's training rows; every motion encoded once here (the codes stay in memory)."""
    from generation.data.reader import read_split, row_motion, row_target

    table = read_split(config.dataset, "train", columns=ROW_COLUMNS, sources=config.sources)
    if config.max_train_samples:
        table = table.select(range(min(len(table), config.max_train_samples)))
    motions = table.select_columns(["id", "instruction", "paraphrases", "pose", "trans", "fps", "scene"]).with_format(
        "numpy", columns=["pose", "trans", "fps"], output_all_columns=True)
    ids, texts, codes, targets = [], [], {}, []
    for row in motions:
        rid = str(row["id"])
        if rid in codes:
            raise ValueError(f"{config.dataset}: row id {rid!r} appears twice in the train split")
        ids.append(rid)
        texts.append(list(dict.fromkeys([str(row["instruction"]), *(str(t) for t in row["paraphrases"])])))
        codes[rid] = np.asarray(motion_tokenizer.encode(row_motion(row)), np.int64)
        target = row_target(row)
        targets.append(np.full(2, np.nan) if target is None else target)
    # The motion columns have been encoded; only the images are read again, per batch.
    return TrainRows(table.select_columns(["id", "image"]), ids, texts, codes,
                     np.asarray(targets, np.float64).reshape(-1, 2))


def tiny_text_corpus(dataset: str) -> list[str]:
    """Every instruction and paraphrase of the train split (all sources): the tiny model's BPE corpus."""
    from generation.data.reader import read_split

    table = read_split(dataset, "train", columns=["instruction", "paraphrases"])
    return [*table["instruction"], *(t for row in table["paraphrases"] for t in row)]


def build_tiny_generator(dataset: str, motion_tokenizer: str, text_vocab_size: int,
                         kind: str = "tiny") -> MotionTokenLM:
    """A new tiny generator (random weights: seed torch first) around the VQ-VAE folder ``motion_tokenizer``,
    its BPE trained on the dataset's training instructions (:func:`tiny_text_corpus`): the Qwen2.5-VL
    (``kind="tiny"``) or the text-only GPT-2 baseline of the same width and depth (``"tiny-gpt"``)."""
    from generation.tokenizer.model import MotionVQVAE
    from generation.vlm.config import GeneratorArch
    from generation.vlm.text_tokenizer import train_text_tokenizer

    vqvae = MotionVQVAE.from_pretrained(motion_tokenizer)
    text = train_text_tokenizer(tiny_text_corpus(dataset), text_vocab_size, vqvae.config.codebook_size)
    if kind == "tiny-gpt":
        return TextMotionGPT.from_config(text, vqvae, dtype=torch.float32)
    return MotionGenerator.from_config(GeneratorArch.preset("tiny"), text, vqvae, dtype=torch.float32)


def frozen_fingerprint(generator: MotionGenerator) -> str:
    """SHA-256 of what a resume takes from the starting folder: frozen tensors, VQ-VAE, tokenizer size."""
    digest = hashlib.sha256()
    named = [(f"model/{n}", t) for n, t in generator.model.named_parameters() if not t.requires_grad]
    named += [(f"vqvae/{n}", t) for n, t in generator.motion_tokenizer.state_dict().items()]
    for name, tensor in named:
        digest.update(name.encode())
        digest.update(tensor.detach().float().cpu().contiguous().numpy().tobytes())
    digest.update(str(len(generator.tokenizer)).encode())
    return digest.hexdigest()


@dataclass
class History:
    """One entry per optimizer step: loss, lr, gradient norm, tokens and throughput."""

    train: list[dict[str, float]] = field(default_factory=list)


class VLMTrainer:
    """Owns the generator, optimizer and data of a run; ``train()`` runs until ``config.epochs``."""

    def __init__(self, config: VLMTrainConfig, resume: bool = False) -> None:
        self.config = config
        self.out_dir = Path(config.out_dir)
        if config.torch_threads:
            torch.set_num_threads(config.torch_threads)
        self.device = torch.device(config.device)
        if self.device.type == "cuda" and not torch.cuda.is_available():
            raise ValueError("vlm training: device 'cuda' asked for, but torch sees no GPU")
        meta = tensors = None
        if resume:
            tensors, meta = load_state(self.out_dir / CHECKPOINT_NAME, STATE_FORMAT)
            self.start_folder = self.out_dir.resolve() / str(meta.get("start_folder", ""))  # "/" keeps an absolute one
        else:
            torch.manual_seed(config.seed)
            self.start_folder = self._prepare_start()
        self.generator = self._load_generator()
        self.parameters = {n: p for n, p in self.generator.model.named_parameters() if p.requires_grad}
        self.fingerprint = frozen_fingerprint(self.generator)
        self.target_head = None
        if config.target_weight > 0:  # trained and checkpointed with the LM, left out of final/
            width = self.generator.model.get_input_embeddings().embedding_dim
            self.target_head = torch.nn.Linear(width, 2).to(self.device)
            self.parameters.update({f"{TARGET_HEAD}.{n}": p for n, p in self.target_head.named_parameters()})
        self.rows = read_rows(config, self.generator.motion_tokenizer)
        if len(self.rows) < config.samples_per_step:
            raise ValueError(f"vlm training: {len(self.rows)} training rows of {list(config.sources)}, fewer than "
                             f"one optimizer step ({config.batch_size} x {config.grad_accumulation})")
        self.steps_per_epoch = len(self.rows) // config.samples_per_step
        decay = [p for p in self.parameters.values() if p.ndim >= 2]
        no_decay = [p for p in self.parameters.values() if p.ndim < 2]  # norms and biases
        self.optimizer = torch.optim.AdamW([{"params": decay, "weight_decay": config.weight_decay},
                                            {"params": no_decay, "weight_decay": 0.0}], lr=config.lr,
                                           betas=config.betas)
        self.step = 0
        self.history = History()
        self._writer = None
        if meta is not None:
            self._load(tensors, meta)

    # -- the model -----------------------------------------------------------------------------
    def _prepare_start(self) -> Path:
        """The folder the run starts from: ``model`` itself, or (tiny, tiny-gpt) a new model in ``initial/``."""
        cfg = self.config
        if cfg.model not in NEW_MODELS:
            if not (Path(cfg.model) / "config.json").is_file():
                raise ValueError(f"vlm training: {cfg.model} is not a model folder (no config.json)")
            return Path(cfg.model).resolve()
        if not cfg.motion_tokenizer:
            raise ValueError(f"vlm training: model {cfg.model!r} needs motion_tokenizer (a VQ-VAE folder)")
        generator = build_tiny_generator(cfg.dataset, cfg.motion_tokenizer, cfg.text_vocab_size, kind=cfg.model)
        return generator.save_pretrained(self.out_dir / INITIAL_DIR).resolve()

    def _load_generator(self) -> MotionTokenLM:
        cfg = self.config
        if not (self.start_folder / "config.json").is_file():
            raise StateError(f"the run starts from {self.start_folder}, which is no longer a model folder")
        # A tiny run's initial/ folder holds its own VQ-VAE; a Qwen folder needs the configured one.
        vqvae = None if cfg.model in NEW_MODELS or not cfg.motion_tokenizer else cfg.motion_tokenizer
        # FP32 master weights whatever the folder holds; autocast gives BF16 compute on a GPU.
        generator = load_generator(self.start_folder, motion_tokenizer=vqvae, dtype=torch.float32,
                                   device=self.device, seed=cfg.seed)
        started = generator.settings.modality
        if started != "image_text" and started != cfg.modality:
            raise ValueError(f"vlm training: {self.start_folder} was trained on modality {started!r}; continue it "
                             f"with modality {started!r}")
        if isinstance(generator, TextMotionGPT) and (cfg.modality != "text" or cfg.train_mode != "decoder"):
            raise ValueError(f"vlm training: {self.start_folder} is the text-only baseline; train it with "
                             f"modality 'text' and train_mode 'decoder'")
        generator.settings = dataclasses.replace(generator.settings, modality=cfg.modality)
        generator.freeze_vision()
        generator.motion_tokenizer.requires_grad_(False)  # never trained here; the end-point loss reads through it
        if cfg.train_mode == "lora":
            generator.model = _with_lora(generator.model, cfg)
        if cfg.gradient_checkpointing:
            generator.model.gradient_checkpointing_enable(gradient_checkpointing_kwargs={"use_reentrant": False})
        return generator

    # -- the loop ------------------------------------------------------------------------------
    @property
    def total_steps(self) -> int:
        return self.config.epochs * self.steps_per_epoch

    def train(self, progress: bool = True, stop_after: int | None = None) -> History:
        """Train to ``config.epochs`` (then write ``final/``), or until step ``stop_after`` (then checkpoint)."""
        run_steps(self, self.config.checkpoint_every, desc=f"vlm {self.config.stage}", progress=progress,
                  stop_after=stop_after, close=self._close_writer,
                  postfix=lambda r: {"loss": f"{r['loss']:.3f}", "tok_s": f"{r['tokens_per_s']:.0f}"})
        return self.history

    def finish(self) -> None:
        self.save_final()

    def _close_writer(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def step_rows(self, step: int) -> tuple[np.ndarray, list[str]]:
        """Row indices (batch_size * grad_accumulation,) of update ``step`` and the instruction of each."""
        cfg = self.config
        epoch, within = divmod(step, self.steps_per_epoch)
        order = np.random.default_rng([cfg.seed, epoch]).permutation(len(self.rows))
        pick = order[within * cfg.samples_per_step:(within + 1) * cfg.samples_per_step]
        rng = np.random.default_rng([cfg.seed, epoch, within, 1])
        texts = [self.rows.texts[i][rng.integers(len(self.rows.texts[i]))] if cfg.paraphrases
                 else self.rows.texts[i][0] for i in pick]
        return pick, texts

    def _micro_batches(self, pick: np.ndarray, texts: list[str]) -> list[dict[str, torch.Tensor]]:
        """The step's inputs, built now: images decoded and resized, prompts tokenized, codes from the cache;
        with the auxiliary loss, each micro-batch's rows' targets under ``TARGET_HEAD``."""
        # A text-only run never shows an image: do not decode them.
        images = [None] * len(pick) if self.config.modality == "text" else \
            self.rows.table[[int(i) for i in pick]]["image"]
        samples = []
        for i, text, image in zip(pick, texts, images):
            seen_image, seen_text = ablate(image, text, self.config.modality)
            samples.append(self.generator.sample(seen_text, seen_image, codes=self.rows.codes[self.rows.ids[i]]))
        size = self.config.batch_size
        batches = [self.generator.collate(samples[k:k + size]) for k in range(0, len(samples), size)]
        if self.target_head is not None:
            for k, batch in zip(range(0, len(samples), size), batches):
                batch[TARGET_HEAD] = torch.as_tensor(self.rows.targets[pick[k:k + size]], dtype=torch.float32,
                                                     device=self.device)
        return batches

    def _target_loss(self, batch: dict[str, torch.Tensor], target: torch.Tensor, output) -> torch.Tensor:
        """Mean squared error (m^2) of the head's target from the last hidden state at <motion_start>."""
        rows = torch.arange(len(target), device=target.device)
        at = (batch["input_ids"] == self.generator.vocab.start_id).int().argmax(1)  # right-padded: the first one
        predicted = self.target_head(output.hidden_states[-1][rows, at].float())
        valid = torch.isfinite(target).all(1)
        if not bool(valid.any()):
            return predicted.sum() * 0.0
        return ((predicted[valid] - target[valid]) ** 2).sum(1).mean()

    def train_step(self) -> dict[str, float]:
        cfg = self.config
        started = time.perf_counter()
        lr = cfg.learning_rate(self.step, self.total_steps)
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        batches = self._micro_batches(*self.step_rows(self.step))
        # Each micro-batch's mean NLL weighted by its share of the step's labelled tokens: the mean over all.
        counts = [int((b["labels"][:, 1:] != -100).sum()) for b in batches]
        total = sum(counts)
        model = self.generator.model
        model.train()
        amp = cfg.autocast_dtype(self.device)
        self.optimizer.zero_grad(set_to_none=True)
        loss_sum = target_sum = endpoint_sum = 0.0
        for batch, count in zip(batches, counts):
            target = batch.pop(TARGET_HEAD, None)
            with torch.autocast(self.device.type, dtype=amp) if amp else contextlib.nullcontext():
                output = model(**batch, use_cache=False, output_hidden_states=target is not None)
                loss = output.loss
                objective = loss
                if target is not None:
                    target_loss = self._target_loss(batch, target, output)
                    objective = objective + cfg.target_weight * target_loss
                    target_sum += float(target_loss.detach()) * count
                if cfg.endpoint_weight > 0:
                    end_loss = endpoint_loss(output.logits, batch["labels"], self.generator.vocab,
                                             self.generator.motion_tokenizer)
                    objective = objective + cfg.endpoint_weight * end_loss
                    endpoint_sum += float(end_loss.detach()) * count
            (objective * (count / total)).backward()
            loss_sum += float(loss.detach()) * count
        grad_norm = torch.nn.utils.clip_grad_norm_(list(self.parameters.values()), cfg.grad_clip)
        self.optimizer.step()
        tokens = sum(int(b["attention_mask"].sum()) for b in batches)
        seconds = time.perf_counter() - started
        record = {"loss": loss_sum / total, "lr": lr, "grad_norm": float(grad_norm), "tokens": tokens,
                  "label_tokens": total, "tokens_per_s": tokens / max(seconds, 1e-9), "seconds": seconds}
        if self.target_head is not None:
            record["target_loss"] = target_sum / total
        if cfg.endpoint_weight > 0:
            record["endpoint_loss"] = endpoint_sum / total
        return record

    # -- logging -------------------------------------------------------------------------------
    def log(self, record: dict[str, float]) -> None:
        self.history.train.append({"step": self.step, "epoch": self.step / self.steps_per_epoch, **record})
        if self._writer is None:
            from torch.utils.tensorboard import SummaryWriter

            self._writer = SummaryWriter(str(self.out_dir / "tensorboard"), purge_step=self.step)
        self._writer.add_scalar("loss/train", record["loss"], self.step)
        for name in ("lr", "grad_norm", "tokens_per_s", "target_loss", "endpoint_loss"):
            if name in record:
                self._writer.add_scalar(f"train/{name}", record[name], self.step)

    # -- checkpoints ---------------------------------------------------------------------------
    def save(self) -> Path:
        """Write the checkpoint (trainable state, optimizer, RNG, step, history) and history.json, atomically."""
        path = self.out_dir / CHECKPOINT_NAME
        optim_tensors, optim_meta = optimizer_state(self.optimizer)
        tensors = {f"model/{n}": p for n, p in self.parameters.items()}
        tensors.update(optim_tensors)
        tensors["rng/torch"] = torch.get_rng_state()
        if self.device.type == "cuda":
            tensors["rng/cuda"] = torch.cuda.get_rng_state(self.device)
        meta = {"config": self.config.to_dict(), "step": self.step, "optimizer": optim_meta,
                "start_folder": self._start_name(), "start_fingerprint": self.fingerprint,
                "rows": len(self.rows), "steps_per_epoch": self.steps_per_epoch,
                "history": dataclasses.asdict(self.history)}
        save_state(path, STATE_FORMAT, tensors, meta)
        atomic_write_text(self.out_dir / HISTORY_NAME, json.dumps(dataclasses.asdict(self.history)) + "\n")
        return path

    def _start_name(self) -> str:
        # A tiny run's own initial/ is named relative to the run, so the run folder can move.
        own = self.out_dir.resolve() / INITIAL_DIR
        return INITIAL_DIR if self.start_folder == own else str(self.start_folder)

    def save_final(self) -> Path:
        """The trained generator as a save_pretrained folder, ``<out_dir>/final`` (LoRA merged into the LM)."""
        generator = self.generator
        if self.config.train_mode == "lora":
            generator = MotionGenerator(generator.model.merge_and_unload(), generator.tokenizer,
                                        generator.motion_tokenizer, generator.settings)
        was_training = generator.model.training
        generator.model.eval()
        path = generator.save_pretrained(self.out_dir / FINAL_DIR)
        generator.model.train(was_training)
        return path

    def _load(self, tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> None:
        where = str(self.out_dir / CHECKPOINT_NAME)
        if meta.get("start_fingerprint") != self.fingerprint:
            raise StateError(f"{where}: the starting folder {self.start_folder} changed since the run began "
                             f"(its frozen weights, VQ-VAE or tokenizer differ)")
        if meta.get("rows") != len(self.rows) or meta.get("steps_per_epoch") != self.steps_per_epoch:
            raise StateError(f"{where}: the run had {meta.get('rows')} rows and {meta.get('steps_per_epoch')} steps "
                             f"per epoch, this data gives {len(self.rows)} and {self.steps_per_epoch}; resume on "
                             f"the same dataset, sources and batch size")
        found = {k[len("model/"):]: v for k, v in tensors.items() if k.startswith("model/")}
        if set(found) != set(self.parameters):
            missing, extra = sorted(set(self.parameters) - set(found)), sorted(set(found) - set(self.parameters))
            raise StateError(f"{where}: the checkpoint's trainable parameters do not match the model "
                             f"(missing {missing[:3]}, unexpected {extra[:3]})")
        with torch.no_grad():
            for name, param in self.parameters.items():
                if found[name].shape != param.shape or found[name].dtype != param.dtype:
                    raise StateError(f"{where}: {name} is {tuple(found[name].shape)} {found[name].dtype}, the "
                                     f"model has {tuple(param.shape)} {param.dtype}")
                param.copy_(found[name])
        load_optimizer_state(self.optimizer, tensors, meta["optimizer"], where)
        torch.set_rng_state(tensors["rng/torch"])
        if self.device.type == "cuda" and "rng/cuda" in tensors:
            torch.cuda.set_rng_state(tensors["rng/cuda"], self.device)
        self.step = int(meta["step"])
        self.history = History(train=list(meta.get("history", {}).get("train", [])))


def _with_lora(model, config: VLMTrainConfig):
    """peft LoRA adapters on the LM's attention and MLP projections; embeddings and head stay trainable."""
    from peft import LoraConfig, get_peft_model

    # Only the language model's projections: the vision tower has modules of the same names.
    targets = rf"model\.language_model\.layers\.\d+\.(self_attn|mlp)\.({'|'.join(LORA_TARGETS)})"
    lora = LoraConfig(r=config.lora_rank, lora_alpha=config.lora_alpha, lora_dropout=0.0, target_modules=targets)
    wrapped = get_peft_model(model, lora)
    for module in (wrapped.get_input_embeddings(), wrapped.get_output_embeddings()):
        for p in module.parameters():
            p.requires_grad_(True)  # the motion tokens' rows are new: they must learn
    return wrapped


def saved_config(out_dir: str | os.PathLike) -> VLMTrainConfig:
    """The config stored in a run folder's checkpoint."""
    return saved_run_config(out_dir, CHECKPOINT_NAME, STATE_FORMAT, VLMTrainConfig.from_dict)
