"""Decoding constrained to motion tokens: the logits processor, the generation config, the answer parser.

Every step may emit only a motion code or ``<motion_end>`` (the latter once ``min_codes`` codes are
out, so a full answer is never empty); generation stops at ``<motion_end>`` (the config's EOS) or at
the token cap. The generation config is built whole here, not merged with a checkpoint's
``generation_config.json``: Qwen's ships sampling defaults (top_p, repetition penalty) that would
otherwise fill every field left unset and change what "greedy" means.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from transformers import GenerationConfig, LogitsProcessor

from generation.vlm.vocab import MotionVocab

MODES = ("greedy", "sample")


class MotionTokenConstraint(LogitsProcessor):
    """Sets every logit to -inf except the K motion codes and, after ``min_codes`` new tokens, ``<motion_end>``.

    ``prompt_length`` is the (padded) prompt width, so ``input_ids.shape[1] - prompt_length`` tokens are new.
    Custom processors run before generate's temperature / top-k warpers, so top-k picks among codes only.
    """

    def __init__(self, vocab: MotionVocab, prompt_length: int, min_codes: int = 1) -> None:
        if min_codes < 0:
            raise ValueError(f"min_codes must be >= 0, got {min_codes}")
        self.vocab = vocab
        self.prompt_length = int(prompt_length)
        self.min_codes = int(min_codes)
        self._masks: dict[tuple[int, bool, torch.device], torch.Tensor] = {}

    def _mask(self, width: int, allow_end: bool, device: torch.device) -> torch.Tensor:
        key = (width, allow_end, device)
        if key not in self._masks:
            blocked = torch.ones(width, dtype=torch.bool, device=device)
            blocked[self.vocab.first_code_id:self.vocab.stop_id] = False
            if allow_end:
                blocked[self.vocab.end_id] = False
            self._masks[key] = blocked
        return self._masks[key]

    def __call__(self, input_ids: torch.LongTensor, scores: torch.FloatTensor) -> torch.FloatTensor:
        """scores (B, V) -> scores (B, V) with the disallowed ids at -inf."""
        if scores.shape[1] < self.vocab.stop_id:
            raise ValueError(f"the model's {scores.shape[1]} logits do not cover the motion ids (< {self.vocab.stop_id})")
        new = input_ids.shape[1] - self.prompt_length
        return scores.masked_fill(self._mask(scores.shape[1], new >= self.min_codes, scores.device), float("-inf"))


def generation_config(vocab: MotionVocab, pad_id: int, max_new_tokens: int, mode: str = "greedy",
                      temperature: float = 1.0, top_k: int = 0) -> GenerationConfig:
    """A complete config: greedy or sampling (temperature, top-k; 0 = no top-k cut), EOS = ``<motion_end>``."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    if not isinstance(max_new_tokens, int) or max_new_tokens < 1:
        raise ValueError(f"the token cap must be a positive integer, got {max_new_tokens!r}")
    if mode == "sample" and not temperature > 0:
        raise ValueError(f"temperature must be > 0, got {temperature}")
    if not isinstance(top_k, int) or top_k < 0:
        raise ValueError(f"top_k must be a non-negative integer, got {top_k!r}")
    sample = mode == "sample"
    # Greedy leaves temperature / top_k unset (generate warns about sampling flags it ignores).
    return GenerationConfig(
        max_new_tokens=max_new_tokens, min_new_tokens=0, do_sample=sample, num_beams=1,
        temperature=float(temperature) if sample else None, top_k=top_k if sample else None, top_p=1.0,
        min_p=None, typical_p=1.0, repetition_penalty=1.0, no_repeat_ngram_size=0,
        eos_token_id=vocab.end_id, pad_token_id=pad_id, bos_token_id=None, use_cache=True,
    )


@dataclass
class MotionTokens:
    """The codes of one answer."""

    codes: np.ndarray  # (N,) int64 in [0, K), without <motion_end>
    ended: bool  # True when <motion_end> was emitted, False when the token cap stopped it

    def __len__(self) -> int:
        return len(self.codes)


def parse_answer(new_ids: torch.Tensor, vocab: MotionVocab) -> MotionTokens:
    """The generated ids of one row (M,) -> its codes up to the first ``<motion_end>`` (padding after it)."""
    ids = new_ids.tolist()
    ended = vocab.end_id in ids
    if ended:
        ids = ids[: ids.index(vocab.end_id)]
    return MotionTokens(vocab.ids_to_codes(ids), ended)
