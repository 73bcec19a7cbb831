"""A small byte-level BPE tokenizer for the tiny CPU generator, laid out like Qwen2.5-VL's.

    tokenizer = train_text_tokenizer(instructions + paraphrases, codebook_size=2048)
    tokenizer.save_pretrained(folder); tokenizer = load_text_tokenizer(folder)

Qwen's 151k-token vocabulary would make a tiny model's embedding 100x larger than the rest of it, so
the CPU model gets a BPE trained on the dataset's own instructions (Hugging Face ``tokenizers``,
byte-level, so any text encodes, unseen words included). Its layout follows Qwen's: the BPE ids
first, then the chat special tokens (``<|endoftext|>``, ``<|im_start|>`` ...), then the motion
tokens (generation.vlm.vocab), so the same prompt and vocab code serves both models.
"""

from __future__ import annotations

import os
from collections.abc import Iterable

from tokenizers import Tokenizer, decoders, models, normalizers, pre_tokenizers, trainers
from transformers import AutoTokenizer, PreTrainedTokenizerFast

from generation.vlm.vocab import add_motion_tokens

ENDOFTEXT = "<|endoftext|>"
IM_START = "<|im_start|>"
IM_END = "<|im_end|>"
VISION_START = "<|vision_start|>"
VISION_END = "<|vision_end|>"
IMAGE_PAD = "<|image_pad|>"
VIDEO_PAD = "<|video_pad|>"
CHAT_SPECIAL_TOKENS = (ENDOFTEXT, IM_START, IM_END, VISION_START, VISION_END, IMAGE_PAD, VIDEO_PAD)
DEFAULT_SYSTEM_PROMPT = "You are a helpful assistant."  # Qwen2.5-VL's chat template default
# The words every prompt carries besides the instruction (roles, system prompt): trained once per corpus
# line, their true frequency in the training prompts, so they become single tokens.
CHAT_SCAFFOLD = f"system\n{DEFAULT_SYSTEM_PROMPT}\nuser\nassistant\n"


def train_text_tokenizer(corpus: Iterable[str], vocab_size: int = 1024, codebook_size: int | None = None,
                         min_frequency: int = 2) -> PreTrainedTokenizerFast:
    """A byte-level BPE of at most ``vocab_size`` merges+bytes trained on ``corpus``, plus the special tokens.

    Qwen's convention for the named tokens: ``eos_token`` is ``<|im_end|>`` (an assistant turn ends
    there) and ``pad_token`` is ``<|endoftext|>``; there is no BOS. With ``codebook_size`` the motion
    tokens are added last.
    """
    texts = [str(t) for t in corpus if str(t).strip()]
    if not texts:
        raise ValueError("the tokenizer corpus is empty")
    if vocab_size < 257:
        raise ValueError(f"vocab_size must exceed the 256 byte symbols, got {vocab_size}")
    backend = Tokenizer(models.BPE())
    backend.normalizer = normalizers.NFC()
    backend.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False, use_regex=True)
    backend.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(vocab_size=vocab_size, min_frequency=min_frequency, show_progress=False,
                                  initial_alphabet=pre_tokenizers.ByteLevel.alphabet(), special_tokens=[])
    backend.train_from_iterator(texts + [CHAT_SCAFFOLD] * len(texts), trainer=trainer)
    tokenizer = PreTrainedTokenizerFast(tokenizer_object=backend, clean_up_tokenization_spaces=False)
    # The chat tokens first (ids in Qwen's order), then name eos and pad among them (no new ids).
    tokenizer.add_special_tokens({"extra_special_tokens": list(CHAT_SPECIAL_TOKENS)})
    tokenizer.add_special_tokens({"eos_token": IM_END, "pad_token": ENDOFTEXT})
    if len(tokenizer) != backend.get_vocab_size(with_added_tokens=False) + len(CHAT_SPECIAL_TOKENS):
        raise RuntimeError("the chat special tokens did not come out as one block after the BPE vocabulary")
    tokenizer.padding_side = "right"
    if codebook_size is not None:
        add_motion_tokens(tokenizer, codebook_size)
    return tokenizer


def load_text_tokenizer(directory: str | os.PathLike) -> PreTrainedTokenizerFast:
    """The tokenizer saved in ``directory`` (this module's or Qwen's own), from local files only."""
    return AutoTokenizer.from_pretrained(str(directory), local_files_only=True)


def chat_token_ids(tokenizer) -> dict[str, int]:
    """Ids of the chat special tokens; a KeyError names the first one the tokenizer lacks."""
    table = tokenizer.get_vocab()
    missing = [t for t in CHAT_SPECIAL_TOKENS if t not in table]
    if missing:
        raise KeyError(f"the tokenizer lacks Qwen's chat token {missing[0]}")
    return {t: table[t] for t in CHAT_SPECIAL_TOKENS}
