"""MotionGenerator: Qwen2.5-VL that answers an egocentric image and an instruction with motion tokens.

    gen = MotionGenerator.from_pretrained("runs/vlm/final")          # or a Qwen2.5-VL-3B folder + a VQ-VAE
    motion = gen.generate_motion(image, "walk to the sofa and sit")   # SMPLMotion, 30 fps, 4 frames a token
    codes = gen.generate_tokens(image, text, prefix_codes=codes[:8], horizon=4)   # the 4-token latency mode

It owns transformers' own ``Qwen2_5_VLForConditionalGeneration`` (``model.model.visual`` is the ViT
and its merger, ``model.model.language_model`` the decoder with its embeddings, ``model.lm_head`` the
head), the text tokenizer with the motion vocabulary, the image size settings and the VQ-VAE
(generation.tokenizer) that turns codes into SMPL motion. Fine-tuning follows the paper: the vision
part frozen, the language model, its embeddings and the head trained (:func:`freeze_vision`).

A folder is the Hugging Face model folder plus:

    tokenizer.json, tokenizer_config.json   the text tokenizer, motion tokens included
    preprocessor_config.json                the image processor (min/max pixels)
    motion_tokenizer/                       the MotionVQVAE (its own save_pretrained)
    generator.json                          {"format": "zerowbc-motion-generator", "version": 1, "settings": ...}

``from_pretrained`` also reads a plain Qwen2.5-VL folder (no generator.json, no motion tokens) given a
motion tokenizer: it adds the motion tokens (generation.vlm.vocab) and grows, never shrinks, the
embeddings. Same code path for the tiny CPU model and the 3B checkpoint.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from PIL import Image
from transformers import GenerationConfig, Qwen2_5_VLConfig, Qwen2_5_VLForConditionalGeneration
from transformers.utils import logging as hf_logging

from generation.pretrained_io import atomic_folder
from generation.tokenizer.model import MotionVQVAE
from generation.vlm.config import GeneratorArch, token_ids
from generation.vlm.inputs import (
    QWEN_MAX_PIXELS,
    QWEN_MIN_PIXELS,
    TINY_MAX_PIXELS,
    TINY_MIN_PIXELS,
    PromptBuilder,
    PromptSample,
    collate,
    image_processor,
)
from generation.vlm.modality import check_modality
from generation.vlm.motion_lm import MotionTokenLM
from generation.vlm.text_tokenizer import DEFAULT_SYSTEM_PROMPT, ENDOFTEXT, load_text_tokenizer
from generation.vlm.vocab import MotionVocab, VocabError, add_motion_tokens, resize_embeddings

FORMAT = "zerowbc-motion-generator"
VERSION = 1
SETTINGS_NAME = "generator.json"
MOTION_TOKENIZER_DIR = "motion_tokenizer"
PREPROCESSOR_NAME = "preprocessor_config.json"
MAX_JSON_BYTES = 1 << 20
ImageInput = Image.Image | np.ndarray | None


@dataclass(frozen=True)
class GeneratorSettings:
    """What the generator needs besides weights: the image size budget, the system prompt, the token cap."""

    max_pixels: int = TINY_MAX_PIXELS  # image pixels after resizing, at most (Qwen's default: 12,845,056)
    min_pixels: int = TINY_MIN_PIXELS
    system_prompt: str = DEFAULT_SYSTEM_PROMPT
    max_tokens: int = 150  # default cap on the codes of one answer: 20 s at 7.5 tokens/s
    modality: str = "image_text"  # the inputs it was trained on (generation.vlm.modality)

    def __post_init__(self) -> None:
        for name in ("max_pixels", "min_pixels", "max_tokens"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"GeneratorSettings.{name} must be a positive integer, got {value!r}")
        if self.min_pixels > self.max_pixels:
            raise ValueError("GeneratorSettings.min_pixels exceeds max_pixels")
        if not isinstance(self.system_prompt, str) or not self.system_prompt.strip():
            raise ValueError("GeneratorSettings.system_prompt must be a non-empty string")
        check_modality(self.modality)

    @classmethod
    def from_dict(cls, data: Any) -> GeneratorSettings:
        if not isinstance(data, dict):
            raise ValueError("generator settings must be a JSON object")
        unknown = sorted(set(data) - {f.name for f in dataclasses.fields(cls)})
        if unknown:
            raise ValueError(f"generator settings have unknown fields {unknown}")
        return cls(**data)


def freeze_vision(model: Qwen2_5_VLForConditionalGeneration) -> None:
    """The paper's fine-tuning split: ``model.model.visual`` (ViT + merger) frozen; the language model,
    its embeddings and ``lm_head`` trainable (the LM decoder is what learns the motion tokens)."""
    for p in model.model.visual.parameters():
        p.requires_grad_(False)
    for p in model.model.language_model.parameters():
        p.requires_grad_(True)
    for p in model.lm_head.parameters():
        p.requires_grad_(True)


def parameter_counts(model: Qwen2_5_VLForConditionalGeneration) -> dict[str, int]:
    """Parameter counts: ``vision``, ``language_model`` (with embeddings), ``lm_head`` (0 when tied to the
    embedding), ``trainable``, ``frozen``, ``total``; shared tensors counted once."""
    def unique(params) -> dict[int, torch.nn.Parameter]:
        return {id(p): p for p in params}

    language = unique(model.model.language_model.parameters())
    head = {k: p for k, p in unique(model.lm_head.parameters()).items() if k not in language}
    everything = unique(model.parameters())
    trainable = sum(p.numel() for p in everything.values() if p.requires_grad)
    total = sum(p.numel() for p in everything.values())
    return {"vision": sum(p.numel() for p in unique(model.model.visual.parameters()).values()),
            "language_model": sum(p.numel() for p in language.values()),
            "lm_head": sum(p.numel() for p in head.values()),
            "trainable": trainable, "frozen": total - trainable, "total": total}


class MotionGenerator(MotionTokenLM):
    """Qwen2.5-VL + motion vocabulary + VQ-VAE decoder. Build with :meth:`from_config` or :meth:`from_pretrained`."""

    def __init__(self, model: Qwen2_5_VLForConditionalGeneration, tokenizer, motion_tokenizer: MotionVQVAE,
                 settings: GeneratorSettings | None = None) -> None:
        self.model = model
        self.tokenizer = tokenizer
        self.motion_tokenizer = motion_tokenizer.eval()
        self.settings = settings or GeneratorSettings()
        self.vocab = MotionVocab.from_tokenizer(tokenizer, motion_tokenizer.config.codebook_size)
        rows = model.get_input_embeddings().weight.shape[0]
        if rows < len(tokenizer):
            raise ValueError(f"the model has {rows} embedding rows for {len(tokenizer)} tokenizer entries")
        _check_token_ids(model.config, tokenizer)
        vision = model.config.vision_config
        self.image_processor = image_processor(self.settings.max_pixels, self.settings.min_pixels,
                                               patch_size=vision.patch_size, merge_size=vision.spatial_merge_size,
                                               temporal_patch_size=vision.temporal_patch_size)
        self.prompts = PromptBuilder(tokenizer, self.vocab, self.image_processor, self.settings.system_prompt)
        pad = tokenizer.pad_token_id
        self.pad_id = int(pad if pad is not None else tokenizer.convert_tokens_to_ids(ENDOFTEXT))
        # A checkpoint's sampling defaults must not leak into decoding (see generation.vlm.decoding).
        model.generation_config = GenerationConfig(eos_token_id=self.vocab.end_id, pad_token_id=self.pad_id)

    # -- construction --------------------------------------------------------------------------
    @classmethod
    def from_config(cls, config: GeneratorArch | Qwen2_5_VLConfig, tokenizer, motion_tokenizer: MotionVQVAE,
                    settings: GeneratorSettings | None = None, dtype: torch.dtype | None = None,
                    vocab_rows: int | None = None) -> MotionGenerator:
        """A randomly initialised model of ``config`` (seed torch beforehand for a reproducible one).

        The tokenizer gets the motion tokens when it lacks them; ``vocab_rows`` may exceed its length.
        """
        add_motion_tokens(tokenizer, motion_tokenizer.config.codebook_size)
        if isinstance(config, GeneratorArch):
            config = config.hf_config(tokenizer, vocab_rows=vocab_rows)
        model = Qwen2_5_VLForConditionalGeneration._from_config(config, dtype=dtype or torch.get_default_dtype())
        return cls(model.eval(), tokenizer, motion_tokenizer, settings)

    @classmethod
    def from_pretrained(cls, directory: str | os.PathLike, motion_tokenizer: MotionVQVAE | str | os.PathLike |
                        None = None, settings: GeneratorSettings | None = None, dtype: torch.dtype | str = "auto",
                        device: str | torch.device = "cpu", seed: int = 0) -> MotionGenerator:
        """A saved generator, or a Qwen2.5-VL folder plus ``motion_tokenizer`` (a MotionVQVAE or its folder).

        ``settings`` overrides the folder's; a plain Qwen folder takes min/max pixels from its
        preprocessor_config.json. When the tokenizer lacks the motion tokens they are added and their
        embedding rows set to the mean of the old rows plus 1 % noise (``seed``; generation.vlm.vocab).
        """
        root = Path(directory)
        if not (root / "config.json").is_file():
            raise ValueError(f"{root}: no config.json; not a model folder")
        doc = read_settings(root)
        if motion_tokenizer is None:
            if not (root / MOTION_TOKENIZER_DIR).is_dir():
                raise ValueError(f"{root}: no {MOTION_TOKENIZER_DIR}/ folder; pass motion_tokenizer=")
            motion_tokenizer = root / MOTION_TOKENIZER_DIR
        if not isinstance(motion_tokenizer, MotionVQVAE):
            motion_tokenizer = MotionVQVAE.from_pretrained(str(motion_tokenizer), device=device)
        saved_k = read_codebook_size(root)
        if saved_k is not None and saved_k != motion_tokenizer.config.codebook_size:
            raise ValueError(f"{root}: the generator was trained on {saved_k} motion codes, the motion "
                             f"tokenizer has {motion_tokenizer.config.codebook_size}")
        if settings is None:
            settings = doc if doc is not None else _qwen_settings(root)
        tokenizer = load_text_tokenizer(root)
        with quiet_progress():
            model = Qwen2_5_VLForConditionalGeneration.from_pretrained(str(root), dtype=dtype, local_files_only=True)
        vocab, added = add_motion_tokens(tokenizer, motion_tokenizer.config.codebook_size)
        if added:
            if doc is not None:
                raise VocabError(f"{root}: a saved generator whose tokenizer lacks the motion tokens")
            resize_embeddings(model, len(tokenizer), init_rows=range(vocab.start_id, vocab.stop_id),
                              init_from=vocab.start_id, seed=seed)
        return cls(model.to(device).eval(), tokenizer, motion_tokenizer.to(device), settings)

    def save_pretrained(self, directory: str | os.PathLike) -> Path:
        """Write the folder described in the module docstring (atomically: a reader never sees half of it)."""
        return write_generator_folder(directory, self, FORMAT, extra=self.image_processor.save_pretrained)

    # -- training ------------------------------------------------------------------------------
    def freeze_vision(self) -> dict[str, int]:
        """Freeze the vision part, train the rest (:func:`freeze_vision`); the parameter counts after."""
        freeze_vision(self.model)
        return parameter_counts(self.model)

    def parameter_counts(self) -> dict[str, int]:
        return parameter_counts(self.model)

    def sample(self, instruction: str, image: ImageInput = None, codes: Sequence[int] | np.ndarray | None = None,
               prefix_codes: Sequence[int] | np.ndarray | None = None) -> PromptSample:
        """One tokenized sample (training with ``codes``, else a generation prompt)."""
        return self.prompts.sample(instruction, image, codes=codes, prefix_codes=prefix_codes)

    def sample_from_row(self, row: dict, instruction: str | None = None) -> PromptSample:
        """The training sample of a dataset row (generation.data.reader): its image (None for ``text_only``),
        its instruction (or ``instruction``, e.g. one of its paraphrases) and the VQ-VAE codes of its motion."""
        from generation.data.reader import row_motion

        codes = self.motion_tokenizer.encode(row_motion(row))
        return self.sample(instruction if instruction is not None else row["instruction"], row.get("image"),
                           codes=codes)

    def collate(self, samples: Sequence[PromptSample], padding_side: str = "right") -> dict[str, torch.Tensor]:
        """The padded batch on the model's device (see generation.vlm.inputs.collate)."""
        batch = collate(samples, self.pad_id, self.prompts.image_token_id, padding_side=padding_side)
        return {k: v.to(self.device) for k, v in batch.items()}

    def forward(self, batch: dict[str, torch.Tensor]):
        """The HF output (``loss`` when the batch has labels, ``logits`` (B, L, V))."""
        return self.model(**batch)

    def loss(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """Mean NLL of the labelled tokens (motion codes and ``<motion_end>``) of a training batch."""
        if "labels" not in batch:
            raise ValueError("loss needs a batch of training samples (with labels)")
        return self.model(**batch).loss


# -- folder helpers ----------------------------------------------------------------------------
def write_generator_folder(directory: str | os.PathLike, generator: MotionTokenLM, fmt: str,
                           extra: Callable[[str], Any] | None = None) -> Path:
    """Model, tokenizer, motion tokenizer and generator.json (format ``fmt``) written to ``directory``
    atomically (a reader never sees half of it); ``extra(folder)`` writes anything else (the image processor)."""
    with atomic_folder(directory) as tmp:
        with quiet_progress():
            generator.model.save_pretrained(str(tmp))
        generator.tokenizer.save_pretrained(str(tmp))
        if extra is not None:
            extra(str(tmp))
        generator.motion_tokenizer.save_pretrained(str(tmp / MOTION_TOKENIZER_DIR))
        doc = {"format": fmt, "version": VERSION, "settings": dataclasses.asdict(generator.settings),
               "codebook_size": generator.vocab.codebook_size, "motion_start_id": generator.vocab.start_id}
        (tmp / SETTINGS_NAME).write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n")
    return Path(directory)


@contextlib.contextmanager
def quiet_progress() -> Iterator[None]:
    # A progress bar per shard is noise in a trainer's log; restore the caller's setting after.
    was_on = hf_logging.is_progress_bar_enabled()
    hf_logging.disable_progress_bar()
    try:
        yield
    finally:
        if was_on:
            hf_logging.enable_progress_bar()


def _check_token_ids(config: Qwen2_5_VLConfig, tokenizer) -> None:
    ids = token_ids(tokenizer)
    for key in ("image_token_id", "video_token_id", "vision_start_token_id", "vision_end_token_id"):
        if getattr(config, key) != ids[key]:
            raise ValueError(f"model config {key} = {getattr(config, key)}, the tokenizer's is {ids[key]}")


def read_json_file(path: Path) -> Any:
    if path.stat().st_size > MAX_JSON_BYTES:
        raise ValueError(f"{path}: larger than {MAX_JSON_BYTES} bytes")
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: invalid JSON ({exc})") from None


def read_settings(root: Path, fmt: str = FORMAT) -> GeneratorSettings | None:
    path = root / SETTINGS_NAME
    if not path.is_file():
        return None
    doc = read_json_file(path)
    if not isinstance(doc, dict) or doc.get("format") != fmt:
        raise ValueError(f"{path}: not a {fmt} file")
    if doc.get("version") != VERSION:
        raise ValueError(f"{path}: unsupported version {doc.get('version')!r} (expected {VERSION})")
    try:
        return GeneratorSettings.from_dict(doc.get("settings"))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{path}: {exc}") from None


def read_codebook_size(root: Path) -> int | None:
    path = root / SETTINGS_NAME
    if not path.is_file():
        return None
    k = read_json_file(path).get("codebook_size")
    if not isinstance(k, int) or isinstance(k, bool) or k < 1:
        raise ValueError(f"{path}: codebook_size must be a positive integer, got {k!r}")
    return k


def _qwen_settings(root: Path) -> GeneratorSettings:
    """Settings of a plain Qwen folder: its preprocessor's pixel bounds, else Qwen's defaults."""
    low, high = QWEN_MIN_PIXELS, QWEN_MAX_PIXELS
    path = root / PREPROCESSOR_NAME
    if path.is_file():
        doc = read_json_file(path)
        if isinstance(doc, dict):
            size = doc.get("size") if isinstance(doc.get("size"), dict) else {}
            low = int(doc.get("min_pixels", size.get("shortest_edge", low)))
            high = int(doc.get("max_pixels", size.get("longest_edge", high)))
    return GeneratorSettings(max_pixels=high, min_pixels=low)
