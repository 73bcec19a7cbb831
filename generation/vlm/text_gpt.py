"""TextMotionGPT: the text-only baseline, a GPT-2 that answers an instruction with the same motion tokens.

    gpt = TextMotionGPT.from_pretrained("runs/gpt_stage1/final")
    motion = gpt.generate_motion(None, "walk forward and wave")   # SMPLMotion; an image is refused

The paper compares its generator with MotionGPT, a text-to-motion model over discrete motion tokens,
"under the same Nymeria training and testing setting". This is that baseline at the tiny generator's
size: transformers' own ``GPT2LMHeadModel`` over the same BPE + motion vocabulary and the same VQ-VAE,
trained by the same trainer (``VLMTrainConfig(model="tiny-gpt", modality="text")``) and decoded by the
same constrained decoding (generation.vlm.motion_lm). The sequence is ``{instruction}<motion_start>``
then the codes and ``<motion_end>``, labels -100 over the prompt, as in the VLM's template without the
chat turns and the image. A folder is the VLM's without the image processor; its generator.json has
the format ``zerowbc-text-motion-gpt``.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from transformers import GenerationConfig, GPT2Config, GPT2LMHeadModel

from generation.tokenizer.model import MotionVQVAE
from generation.vlm.inputs import PromptSample, answer_sample, check_instruction, collate, special_ids
from generation.vlm.model import (
    MOTION_TOKENIZER_DIR,
    SETTINGS_NAME,
    GeneratorSettings,
    quiet_progress,
    read_codebook_size,
    read_settings,
    write_generator_folder,
)
from generation.vlm.motion_lm import MotionTokenLM
from generation.vlm.text_tokenizer import ENDOFTEXT, load_text_tokenizer
from generation.vlm.vocab import MotionVocab, add_motion_tokens

FORMAT = "zerowbc-text-motion-gpt"
# The tiny generator's language model: width 64, 2 layers, 4 heads, MLP 128, untied head.
TINY_GPT = {"n_embd": 64, "n_layer": 2, "n_head": 4, "n_inner": 128, "n_positions": 512}


class TextMotionGPT(MotionTokenLM):
    """GPT-2 + motion vocabulary + VQ-VAE decoder. Build with :meth:`from_config` or :meth:`from_pretrained`."""

    def __init__(self, model: GPT2LMHeadModel, tokenizer, motion_tokenizer: MotionVQVAE,
                 settings: GeneratorSettings | None = None) -> None:
        self.model = model
        self.tokenizer = tokenizer
        self.motion_tokenizer = motion_tokenizer.eval()
        self.settings = settings or GeneratorSettings(modality="text")
        if self.settings.modality != "text":
            raise ValueError(f"a text-only model has modality 'text', its settings say {self.settings.modality!r}")
        self.vocab = MotionVocab.from_tokenizer(tokenizer, motion_tokenizer.config.codebook_size)
        rows = model.get_input_embeddings().weight.shape[0]
        if rows < len(tokenizer):
            raise ValueError(f"the model has {rows} embedding rows for {len(tokenizer)} tokenizer entries")
        pad = tokenizer.pad_token_id
        self.pad_id = int(pad if pad is not None else tokenizer.convert_tokens_to_ids(ENDOFTEXT))
        self._special = special_ids(tokenizer)
        model.generation_config = GenerationConfig(eos_token_id=self.vocab.end_id, pad_token_id=self.pad_id)

    # -- construction --------------------------------------------------------------------------
    @classmethod
    def from_config(cls, tokenizer, motion_tokenizer: MotionVQVAE, settings: GeneratorSettings | None = None,
                    dtype: torch.dtype | None = None, **arch: int) -> TextMotionGPT:
        """A randomly initialised GPT-2 (:data:`TINY_GPT`, overridden by ``arch``; seed torch beforehand)."""
        vocab, _ = add_motion_tokens(tokenizer, motion_tokenizer.config.codebook_size)
        pad = tokenizer.pad_token_id
        config = GPT2Config(vocab_size=len(tokenizer), bos_token_id=pad, eos_token_id=vocab.end_id, pad_token_id=pad,
                            tie_word_embeddings=False, **{**TINY_GPT, **arch})
        model = GPT2LMHeadModel(config).to(dtype or torch.get_default_dtype())
        return cls(model.eval(), tokenizer, motion_tokenizer, settings)

    @classmethod
    def from_pretrained(cls, directory: str | os.PathLike, motion_tokenizer: MotionVQVAE | str | os.PathLike |
                        None = None, settings: GeneratorSettings | None = None, dtype: torch.dtype | str = "auto",
                        device: str | torch.device = "cpu", seed: int = 0) -> TextMotionGPT:
        """A folder written by :meth:`save_pretrained` (``seed`` is accepted for the VLM's signature)."""
        root = Path(directory)
        if not (root / "config.json").is_file() or not (root / SETTINGS_NAME).is_file():
            raise ValueError(f"{root}: not a saved text motion model (config.json and {SETTINGS_NAME})")
        doc = read_settings(root, fmt=FORMAT)
        if motion_tokenizer is None:
            motion_tokenizer = root / MOTION_TOKENIZER_DIR
        if not isinstance(motion_tokenizer, MotionVQVAE):
            motion_tokenizer = MotionVQVAE.from_pretrained(str(motion_tokenizer), device=device)
        if read_codebook_size(root) != motion_tokenizer.config.codebook_size:
            raise ValueError(f"{root}: the model was trained on {read_codebook_size(root)} motion codes, the "
                             f"motion tokenizer has {motion_tokenizer.config.codebook_size}")
        tokenizer = load_text_tokenizer(root)
        with quiet_progress():
            model = GPT2LMHeadModel.from_pretrained(str(root), dtype=dtype, local_files_only=True)
        return cls(model.to(device).eval(), tokenizer, motion_tokenizer.to(device), settings or doc)

    def save_pretrained(self, directory: str | os.PathLike) -> Path:
        return write_generator_folder(directory, self, FORMAT)

    # -- training ------------------------------------------------------------------------------
    def freeze_vision(self) -> dict[str, int]:
        """Nothing to freeze (no vision part): every parameter trains; the counts."""
        for p in self.model.parameters():
            p.requires_grad_(True)
        return self.parameter_counts()

    def parameter_counts(self) -> dict[str, int]:
        params = {id(p): p for p in self.model.parameters()}.values()
        total = sum(p.numel() for p in params)
        trainable = sum(p.numel() for p in params if p.requires_grad)
        return {"vision": 0, "trainable": trainable, "frozen": total - trainable, "total": total}

    def sample(self, instruction: str, image=None, codes: Sequence[int] | np.ndarray | None = None,
               prefix_codes: Sequence[int] | np.ndarray | None = None) -> PromptSample:
        """A training sample (with ``codes``) or a generation prompt; an image is refused."""
        if image is not None:
            raise ValueError("the text-only baseline takes no image (train and run it with modality 'text')")
        check_instruction(self.tokenizer, instruction, self._special)
        prompt = self.tokenizer(instruction, add_special_tokens=False)["input_ids"] + [self.vocab.start_id]
        return answer_sample(prompt, self.vocab, codes, prefix_codes)

    def collate(self, samples: Sequence[PromptSample], padding_side: str = "right") -> dict[str, torch.Tensor]:
        """The padded batch (input_ids, attention_mask, labels) on the model's device."""
        batch = collate(samples, self.pad_id, image_token_id=-1, padding_side=padding_side)
        del batch["mm_token_type_ids"]
        return {k: v.to(self.device) for k, v in batch.items()}
