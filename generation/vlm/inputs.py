"""Model inputs as Qwen2.5-VL expects them, built without ``Qwen2_5_VLProcessor`` (it needs torchvision).

    builder = PromptBuilder(tokenizer, vocab, image_processor(max_pixels=112 * 112))
    sample = builder.sample(instruction, image, codes)         # training: ids, labels, image patches
    prompt = builder.sample(instruction, image)                 # generation: the prompt only
    batch = collate([sample, ...], pad_id=tokenizer.pad_token_id)

The chat is Qwen's template, rendered here as text:

    <|im_start|>system\\n{system}<|im_end|>\\n
    <|im_start|>user\\n<|vision_start|><|image_pad|> x n<|vision_end|>{instruction}<|im_end|>\\n
    <|im_start|>assistant\\n<motion_start><motion_token_a>...<motion_token_z><motion_end>

with ``n = prod(image_grid_thw) / merge_size**2`` (one pad per merged 2x2 patch); a sample without an
image (source ``text_only``) has no vision block. ``<motion_start>`` belongs to the prompt: the
generator forces it, so the model is never trained to predict it. Labels are -100 everywhere except
the motion codes and ``<motion_end>`` (the loss is the paper's NLL of z_1..z_T plus the stop).
The sequence ends at ``<motion_end>`` (no ``<|im_end|>``): decoding stops there.

Images go through ``Qwen2VLImageProcessorPil`` (the PIL backend of ``Qwen2VLImageProcessor``) on every
machine, so training and serving resize identically whether torchvision is installed or not.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from PIL import Image
from transformers import Qwen2VLImageProcessorPil

from generation.vlm.text_tokenizer import (
    DEFAULT_SYSTEM_PROMPT,
    IM_END,
    IM_START,
    IMAGE_PAD,
    VIDEO_PAD,
    VISION_END,
    VISION_START,
    chat_token_ids,
)
from generation.vlm.vocab import MOTION_START, MotionVocab

IGNORE_INDEX = -100  # the label that the HF causal-LM loss skips
TINY_MAX_PIXELS = 112 * 112  # 240x320 -> 84x112 px -> 6x8 patches -> 12 image tokens
TINY_MIN_PIXELS = 28 * 28  # one merged token
QWEN_MAX_PIXELS = 12_845_056  # Qwen2.5-VL's preprocessor_config.json
QWEN_MIN_PIXELS = 3_136
MAX_INSTRUCTION_CHARS = 4_000  # a prompt is a sentence or two; anything far longer is a caller's bug


def image_processor(max_pixels: int = TINY_MAX_PIXELS, min_pixels: int = TINY_MIN_PIXELS,
                    patch_size: int = 14, merge_size: int = 2, temporal_patch_size: int = 2
                    ) -> Qwen2VLImageProcessorPil:
    """The Qwen2-VL image processor with an image-size budget (pixels after resizing, in [min, max])."""
    if not 0 < min_pixels <= max_pixels:
        raise ValueError(f"need 0 < min_pixels <= max_pixels, got {min_pixels}, {max_pixels}")
    factor = patch_size * merge_size
    if max_pixels < factor * factor:
        raise ValueError(f"max_pixels {max_pixels} is below one merged patch ({factor}x{factor})")
    return Qwen2VLImageProcessorPil(max_pixels=max_pixels, min_pixels=min_pixels, patch_size=patch_size,
                                    merge_size=merge_size, temporal_patch_size=temporal_patch_size)


def encode_image(processor: Qwen2VLImageProcessorPil, image: Image.Image | np.ndarray
                 ) -> tuple[torch.Tensor, torch.Tensor]:
    """An RGB image (PIL, or (H, W, 3) uint8) -> pixel_values (N, 3*2*14*14) float32, image_grid_thw (1, 3)."""
    if isinstance(image, np.ndarray):
        if image.ndim != 3 or image.shape[2] not in (3, 4) or image.dtype != np.uint8:
            raise ValueError(f"image array must be (H, W, 3) uint8, got {image.shape} {image.dtype}")
        image = Image.fromarray(image[..., :3])
    if not isinstance(image, Image.Image):
        raise TypeError(f"image must be a PIL image or a uint8 array, got {type(image).__name__}")
    out = processor(images=[image.convert("RGB")], return_tensors="pt")
    return out["pixel_values"].float(), out["image_grid_thw"].long()


def num_image_tokens(image_grid_thw: torch.Tensor, merge_size: int) -> int:
    """Placeholder count of one image: prod(t, h, w) / merge_size**2."""
    return int(torch.as_tensor(image_grid_thw).reshape(-1, 3)[0].prod()) // merge_size**2


def render_prompt(instruction: str, image_tokens: int | None, system_prompt: str = DEFAULT_SYSTEM_PROMPT) -> str:
    """Qwen's chat template up to and including ``<motion_start>`` (the forced start of the answer)."""
    vision = "" if image_tokens is None else f"{VISION_START}{IMAGE_PAD * image_tokens}{VISION_END}"
    return (f"{IM_START}system\n{system_prompt}{IM_END}\n"
            f"{IM_START}user\n{vision}{instruction}{IM_END}\n"
            f"{IM_START}assistant\n{MOTION_START}")


@dataclass
class PromptSample:
    """One tokenized sample."""

    input_ids: torch.Tensor  # (L,) int64
    labels: torch.Tensor | None  # (L,) int64, IGNORE_INDEX outside the motion span; None for a prompt
    pixel_values: torch.Tensor | None  # (N, 1176) float32 patches of the image, None without one
    image_grid_thw: torch.Tensor | None  # (1, 3) int64

    @property
    def has_image(self) -> bool:
        return self.pixel_values is not None


def special_ids(tokenizer) -> frozenset[int]:
    """Ids of the tokenizer's special tokens (chat, vision, motion)."""
    return frozenset(i for i, t in tokenizer.added_tokens_decoder.items() if t.special)


def check_instruction(tokenizer, instruction: str, special: frozenset[int]) -> None:
    """Refuse an empty or overlong instruction, or one that tokenizes to a special token (ids ``special``)."""
    if not isinstance(instruction, str) or not instruction.strip():
        raise ValueError("the instruction must be a non-empty string")
    if len(instruction) > MAX_INSTRUCTION_CHARS:
        raise ValueError(f"the instruction has {len(instruction)} characters (limit {MAX_INSTRUCTION_CHARS})")
    # A special token typed into the instruction would end the turn early or shift the image or the
    # answer: refuse it rather than let text steer the template.
    own = tokenizer(instruction, add_special_tokens=False)["input_ids"]
    if any(i in special for i in own):
        raise ValueError("the instruction contains chat, vision or motion special tokens")


class PromptBuilder:
    """Turns (instruction, image or None, motion codes) into a PromptSample for one tokenizer and image size."""

    def __init__(self, tokenizer, vocab: MotionVocab, processor: Qwen2VLImageProcessorPil,
                 system_prompt: str = DEFAULT_SYSTEM_PROMPT) -> None:
        self.tokenizer = tokenizer
        self.vocab = vocab
        self.processor = processor
        self.system_prompt = system_prompt
        ids = chat_token_ids(tokenizer)
        self.image_token_id = ids[IMAGE_PAD]
        self.video_token_id = ids[VIDEO_PAD]
        self.merge_size = int(processor.merge_size)
        self._special_ids = special_ids(tokenizer)

    def prompt_ids(self, instruction: str, image_tokens: int | None) -> list[int]:
        """Token ids of the rendered prompt (ending with ``<motion_start>``)."""
        check_instruction(self.tokenizer, instruction, self._special_ids)
        ids = self.tokenizer(render_prompt(instruction, image_tokens, self.system_prompt),
                             add_special_tokens=False)["input_ids"]
        if sum(i == self.image_token_id for i in ids) != (image_tokens or 0) or ids[-1] != self.vocab.start_id:
            raise RuntimeError("the rendered prompt did not tokenize to the template's special tokens")
        return ids

    def sample(self, instruction: str, image: Image.Image | np.ndarray | None = None,
               codes: Sequence[int] | np.ndarray | None = None, prefix_codes: Sequence[int] | np.ndarray | None = None
               ) -> PromptSample:
        """A training sample (``codes`` given: the answer is codes + ``<motion_end>``, labelled), or a
        generation prompt (``codes`` None) that may continue after ``prefix_codes`` already generated."""
        if codes is not None and prefix_codes is not None:
            raise ValueError("give codes (a training sample) or prefix_codes (a prompt), not both")
        pixel_values = grid = None
        image_tokens = None
        if image is not None:
            pixel_values, grid = encode_image(self.processor, image)
            image_tokens = num_image_tokens(grid, self.merge_size)
        return answer_sample(self.prompt_ids(instruction, image_tokens), self.vocab, codes, prefix_codes,
                             pixel_values, grid)


def answer_sample(prompt: list[int], vocab: MotionVocab, codes=None, prefix_codes=None, pixel_values=None,
                  image_grid_thw=None) -> PromptSample:
    """The sample of a tokenized prompt (ending with ``<motion_start>``): with ``codes`` a training sample
    (codes + ``<motion_end>``, labelled), else a generation prompt continuing after ``prefix_codes``."""
    if codes is not None and prefix_codes is not None:
        raise ValueError("give codes (a training sample) or prefix_codes (a prompt), not both")
    if codes is None:
        ids = prompt + vocab.codes_to_ids(prefix_codes if prefix_codes is not None else [])
        return PromptSample(torch.tensor(ids, dtype=torch.long), None, pixel_values, image_grid_thw)
    answer = vocab.codes_to_ids(codes)
    if not answer:
        raise ValueError("a training sample needs at least one motion code")
    ids = torch.tensor(prompt + answer + [vocab.end_id], dtype=torch.long)
    return PromptSample(ids, label_motion_span(ids, len(prompt)), pixel_values, image_grid_thw)


def label_motion_span(input_ids: torch.Tensor, prompt_length: int) -> torch.Tensor:
    """Labels (L,) of a training sequence (L,): its ids after the prompt (codes and ``<motion_end>``),
    IGNORE_INDEX over the prompt (system, user turn, image placeholders, ``<motion_start>``).

    Labels are not shifted: the HF loss compares logits[t] with labels[t + 1] itself.
    """
    if not 0 < prompt_length < len(input_ids):
        raise ValueError(f"prompt length {prompt_length} must lie in (0, {len(input_ids)})")
    labels = input_ids.clone()
    labels[:prompt_length] = IGNORE_INDEX
    return labels


def collate(samples: Sequence[PromptSample], pad_id: int, image_token_id: int,
            padding_side: str = "right") -> dict[str, torch.Tensor]:
    """Pad a batch to one length; the model's keyword arguments.

    Returns ``input_ids``, ``attention_mask``, ``mm_token_type_ids`` (1 on image placeholders: Qwen's
    3-D M-RoPE positions are computed from it), ``labels`` when every sample has them, each (B, L);
    and, when any sample has an image, ``pixel_values`` (sum N_i, 1176) and ``image_grid_thw``
    (n_images, 3), concatenated in batch order (the model assigns grids to placeholder runs in that
    order, so text-only samples simply contribute none).

    Padding: ``right`` for training (real tokens sit at columns 0..L_i-1, no row is all padding before
    its tokens, and the loss ignores the tail); ``left`` for generation, where every row's prompt must end
    in the last column so new tokens append to all rows. Positions come from the attention mask in
    both cases, so the side changes no logit of a real token.
    """
    if not samples:
        raise ValueError("collate needs at least one sample")
    if padding_side not in ("left", "right"):
        raise ValueError(f"padding_side must be 'left' or 'right', got {padding_side!r}")
    with_labels = [s.labels is not None for s in samples]
    if any(with_labels) and not all(with_labels):
        raise ValueError("a batch mixes training samples (with labels) and prompts (without)")
    width = max(len(s.input_ids) for s in samples)
    b = len(samples)
    input_ids = torch.full((b, width), pad_id, dtype=torch.long)
    attention = torch.zeros((b, width), dtype=torch.long)
    labels = torch.full((b, width), IGNORE_INDEX, dtype=torch.long) if all(with_labels) else None
    for row, s in enumerate(samples):
        n = len(s.input_ids)
        cols = slice(0, n) if padding_side == "right" else slice(width - n, width)
        input_ids[row, cols] = s.input_ids
        attention[row, cols] = 1
        if labels is not None:
            labels[row, cols] = s.labels
    batch = {"input_ids": input_ids, "attention_mask": attention,
             "mm_token_type_ids": ((input_ids == image_token_id) & attention.bool()).long()}
    if labels is not None:
        batch["labels"] = labels
    images = [s for s in samples if s.has_image]
    if images:
        batch["pixel_values"] = torch.cat([s.pixel_values for s in images], dim=0)
        batch["image_grid_thw"] = torch.cat([s.image_grid_thw.reshape(-1, 3) for s in images], dim=0)
    return batch
