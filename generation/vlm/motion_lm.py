"""What every motion-token language model shares: constrained decoding and decoding codes to SMPL motion.

    class MyModel(MotionTokenLM):      # provides model, vocab, pad_id, settings, motion_tokenizer,
        def sample(...): ...           # sample(instruction, image, codes=, prefix_codes=) and collate()

:class:`generation.vlm.model.MotionGenerator` (Qwen2.5-VL, image + text) and
:class:`generation.vlm.text_gpt.TextMotionGPT` (the text-only MotionGPT-style baseline) both answer
with the same motion vocabulary; the greedy / sampling / short-horizon decoding is written once here.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from transformers import LogitsProcessorList

from generation.smpl.motion import SMPLMotion
from generation.vlm.decoding import MotionTokenConstraint, MotionTokens, generation_config, parse_answer
from generation.vlm.modality import ablate


class MotionTokenLM:
    """Decoding for a causal LM over a motion vocabulary. Subclasses set ``model`` (a transformers
    generator), ``vocab`` (MotionVocab), ``pad_id``, ``settings`` (with ``max_tokens``) and
    ``motion_tokenizer`` (MotionVQVAE), and implement ``sample`` and ``collate``."""

    model: Any
    vocab: Any
    pad_id: int
    settings: Any
    motion_tokenizer: Any

    def sample(self, instruction: str, image=None, codes=None, prefix_codes=None):  # pragma: no cover - abstract
        raise NotImplementedError

    def collate(self, samples, padding_side: str = "right") -> dict[str, torch.Tensor]:  # pragma: no cover
        raise NotImplementedError

    @property
    def device(self) -> torch.device:
        return self.model.device

    def model_inputs(self, image: Any, instruction: str) -> tuple[Any, str]:
        """(image or None, instruction) as this model reads them: what its training modality withheld is
        withheld here too (a text model drops the image; an image model reads the neutral instruction)."""
        return ablate(image, instruction, self.settings.modality)

    @torch.no_grad()
    def generate_tokens_batch(self, images: Sequence[Any], instructions: Sequence[str], mode: str = "greedy",
                              temperature: float = 1.0, top_k: int = 0, max_tokens: int | None = None,
                              prefix_codes: Sequence[Sequence[int] | np.ndarray] | None = None,
                              horizon: int | None = None, seed: int | None = None) -> list[MotionTokens]:
        """Motion codes for each (image or None, instruction), decoded together, each seen as
        :meth:`model_inputs` says.

        Full mode: up to ``max_tokens`` codes (default ``settings.max_tokens``), at least one, ending at
        ``<motion_end>``. Short-horizon mode (``horizon``): at most ``horizon`` *new* codes continuing the
        answer after ``prefix_codes`` (already generated, fed back as the answer's start); zero new codes
        (an immediate ``<motion_end>``) is allowed once a prefix exists. ``seed`` makes sampling
        reproducible without touching the global RNG.
        """
        if len(images) != len(instructions):
            raise ValueError(f"{len(images)} images for {len(instructions)} instructions")
        if not instructions:
            return []
        prefixes = [np.zeros(0, np.int64)] * len(instructions) if prefix_codes is None else \
            [np.asarray(p, np.int64).reshape(-1) for p in prefix_codes]
        if len(prefixes) != len(instructions):
            raise ValueError(f"{len(prefixes)} prefixes for {len(instructions)} instructions")
        if horizon is None:
            if prefix_codes is not None:
                raise ValueError("prefix_codes need a horizon (the short-horizon mode)")
            cap = self.settings.max_tokens if max_tokens is None else max_tokens
            min_codes = 1
        else:
            if not isinstance(horizon, int) or horizon < 1:
                raise ValueError(f"horizon must be a positive integer, got {horizon!r}")
            cap = horizon
            # A continuation may end at once, a fresh answer may not; rows differ only when prefixes do.
            min_codes = 0 if all(len(p) for p in prefixes) else 1
        seen = [self.model_inputs(image, text) for image, text in zip(images, instructions)]
        samples = [self.sample(text, image, prefix_codes=p) for (image, text), p in zip(seen, prefixes)]
        batch = self.collate(samples, padding_side="left")
        width = batch["input_ids"].shape[1]
        config = generation_config(self.vocab, self.pad_id, cap, mode=mode, temperature=temperature, top_k=top_k)
        constraint = LogitsProcessorList([MotionTokenConstraint(self.vocab, width, min_codes=min_codes)])
        with torch.random.fork_rng(devices=[] if self.device.type == "cpu" else [self.device]):
            if seed is not None:
                torch.manual_seed(seed)
            out = self.model.generate(**batch, generation_config=config, logits_processor=constraint)
        return [parse_answer(row[width:], self.vocab) for row in out]

    def generate_tokens(self, image: Any, instruction: str, mode: str = "greedy", temperature: float = 1.0,
                        top_k: int = 0, max_tokens: int | None = None,
                        prefix_codes: Sequence[int] | np.ndarray | None = None, horizon: int | None = None,
                        seed: int | None = None) -> MotionTokens:
        """The motion codes for one image (or None: text only) and instruction (see generate_tokens_batch)."""
        prefixes = None if prefix_codes is None else [prefix_codes]
        if horizon is not None and prefixes is None:
            prefixes = [np.zeros(0, np.int64)]
        return self.generate_tokens_batch([image], [instruction], mode=mode, temperature=temperature, top_k=top_k,
                                          max_tokens=max_tokens, prefix_codes=prefixes, horizon=horizon,
                                          seed=seed)[0]

    def decode_codes(self, codes: Sequence[int] | np.ndarray, text: str = "",
                     start_xy: np.ndarray | None = None) -> SMPLMotion:
        """Codes (N,) -> the SMPLMotion of 4N frames at the tokenizer's fps (30), starting at the origin."""
        arr = np.asarray(codes, dtype=np.int64).reshape(-1)
        if arr.size == 0:
            raise ValueError("no motion codes to decode (an empty answer has no motion)")
        motion = self.motion_tokenizer.decode(arr, fps=self.motion_tokenizer.config.fps, start_xy=start_xy)
        motion.text = text
        return motion

    def generate_motions(self, images: Sequence[Any], instructions: Sequence[str], mode: str = "greedy",
                         temperature: float = 1.0, top_k: int = 0, max_tokens: int | None = None,
                         seed: int | None = None) -> list[SMPLMotion]:
        """One decoded SMPLMotion per (image or None, instruction), generated as one batch."""
        answers = self.generate_tokens_batch(images, instructions, mode=mode, temperature=temperature, top_k=top_k,
                                             max_tokens=max_tokens, seed=seed)
        return [self.decode_codes(a.codes, text=t) for a, t in zip(answers, instructions)]

    def generate_motion(self, image: Any, instruction: str, mode: str = "greedy", temperature: float = 1.0,
                        top_k: int = 0, max_tokens: int | None = None, seed: int | None = None) -> SMPLMotion:
        """The SMPLMotion (30 fps, 4 frames per generated code) for one image (or None) and instruction."""
        return self.generate_motions([image], [instruction], mode=mode, temperature=temperature, top_k=top_k,
                                     max_tokens=max_tokens, seed=seed)[0]
