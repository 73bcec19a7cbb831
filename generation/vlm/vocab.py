"""The motion vocabulary: ``<motion_start>``, ``<motion_end>``, ``<motion_token_0>`` ... ``<motion_token_{K-1}>``.

    vocab = add_motion_tokens(tokenizer, codebook_size=2048)      # MotionVocab; ids contiguous
    resize_embeddings(model, len(tokenizer), init_from=vocab.start_id)
    ids = vocab.codes_to_ids(codes); codes = vocab.ids_to_codes(ids)

The 2 + K tokens are added as special tokens in that order, so they take the ids
``start_id, start_id + 1, start_id + 2 ...`` and a code is ``id - first_code_id``: no lookup table.
Embeddings are resized to ``max(rows, len(tokenizer))``: Qwen2.5-VL's checkpoint has 151,936 rows for
about 151,665 tokenizer entries, and resizing to ``len(tokenizer)`` alone would cut rows off.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

MOTION_START = "<motion_start>"
MOTION_END = "<motion_end>"


def motion_token(code: int) -> str:
    return f"<motion_token_{code}>"


def motion_token_strings(codebook_size: int) -> list[str]:
    """The 2 + K token strings in id order: start, end, then the K codes."""
    return [MOTION_START, MOTION_END, *(motion_token(k) for k in range(codebook_size))]


class VocabError(ValueError):
    """A tokenizer whose motion tokens are missing, partial, out of order or of another codebook size."""


@dataclass(frozen=True)
class MotionVocab:
    """Where the motion tokens sit in one tokenizer (ids ``start_id`` .. ``start_id + 1 + K``, contiguous)."""

    start_id: int  # <motion_start>
    codebook_size: int  # K

    @property
    def end_id(self) -> int:  # <motion_end>
        return self.start_id + 1

    @property
    def first_code_id(self) -> int:  # <motion_token_0>
        return self.start_id + 2

    @property
    def stop_id(self) -> int:
        """One past the last motion token id."""
        return self.first_code_id + self.codebook_size

    def code_ids(self) -> range:
        return range(self.first_code_id, self.stop_id)

    def codes_to_ids(self, codes: Sequence[int] | np.ndarray) -> list[int]:
        """Codes (N,) in [0, K) -> token ids (N,)."""
        arr = np.asarray(codes, dtype=np.int64).reshape(-1)
        if arr.size and (arr.min() < 0 or arr.max() >= self.codebook_size):
            raise ValueError(f"motion codes must lie in [0, {self.codebook_size})")
        return (arr + self.first_code_id).tolist()

    def ids_to_codes(self, ids: Sequence[int] | np.ndarray) -> np.ndarray:
        """Token ids (N,) of motion codes -> codes (N,) int64; any other id is an error."""
        arr = np.asarray(ids, dtype=np.int64).reshape(-1)
        if arr.size and (arr.min() < self.first_code_id or arr.max() >= self.stop_id):
            raise ValueError("ids_to_codes got an id that is not a motion code token")
        return arr - self.first_code_id

    @classmethod
    def from_tokenizer(cls, tokenizer, codebook_size: int) -> MotionVocab:
        """The vocab of a tokenizer that already holds all 2 + K motion tokens, contiguous and in order."""
        vocab = _find(tokenizer, codebook_size)
        if vocab is None:
            raise VocabError(f"the tokenizer has no motion tokens for a codebook of {codebook_size}")
        return vocab


def _find(tokenizer, codebook_size: int) -> MotionVocab | None:
    """The vocab when every motion token is there, None when none is; VocabError for anything in between."""
    if not isinstance(codebook_size, int) or codebook_size < 1:
        raise VocabError(f"codebook size must be a positive integer, got {codebook_size!r}")
    table = tokenizer.get_vocab()
    names = motion_token_strings(codebook_size)
    ids = [table.get(name) for name in names]
    present = sum(i is not None for i in ids)
    if present == 0:
        if motion_token(codebook_size) in table:
            raise VocabError("the tokenizer has motion code tokens but not <motion_start>/<motion_end>")
        return None
    if present < len(names):
        missing = [n for n, i in zip(names, ids) if i is None]
        raise VocabError(f"the tokenizer has only some motion tokens ({len(missing)} missing, e.g. {missing[0]})")
    start = ids[0]
    if ids != list(range(start, start + len(names))):
        raise VocabError("the tokenizer's motion token ids are not contiguous in the order start, end, codes")
    if motion_token(codebook_size) in table:
        raise VocabError(f"the tokenizer has more motion code tokens than the codebook size {codebook_size}")
    return MotionVocab(start_id=start, codebook_size=codebook_size)


def add_motion_tokens(tokenizer, codebook_size: int) -> tuple[MotionVocab, bool]:
    """Add the 2 + K motion tokens as special tokens (unless all are there); (vocab, whether added).

    Asserts the ids came out contiguous: ``add_special_tokens`` appends at ``len(tokenizer)``, and a token
    that already existed (a half-added set) would break that, which ``_find`` refuses beforehand.
    """
    found = _find(tokenizer, codebook_size)
    if found is not None:
        return found, False
    start = len(tokenizer)
    names = motion_token_strings(codebook_size)
    # replace_extra_special_tokens=False keeps the tokenizer's own extra special tokens (Qwen's chat tokens).
    added = tokenizer.add_special_tokens({"extra_special_tokens": names}, replace_extra_special_tokens=False)
    if added != len(names):
        raise VocabError(f"adding the motion tokens added {added} tokens, expected {len(names)}")
    vocab = _find(tokenizer, codebook_size)
    if vocab is None or vocab.start_id != start:
        raise VocabError("the motion tokens did not get the contiguous ids after the existing vocabulary")
    return vocab, True


def resize_embeddings(model, num_tokens: int, init_rows: range | None = None, init_from: int | None = None,
                      seed: int = 0) -> int:
    """Grow the input (and untied output) embeddings to ``max(rows, num_tokens)``; the new row count.

    Never shrinks. ``init_rows`` (the ids of freshly added tokens, which may include checkpoint padding
    rows that were never trained) are set to the mean of rows ``[0, init_from)`` plus Gaussian noise of
    1 % of those rows' per-dimension std: the mean keeps the new tokens' first logits and inputs at an
    average token's scale (a fresh N(0, 0.02) row is far off the trained rows' norm), the noise breaks
    the tie between codes so inputs differ from the first step.
    """
    rows = model.get_input_embeddings().weight.shape[0]
    target = max(rows, int(num_tokens))
    if target > rows:
        # mean_resizing=False: HF's version estimates a full covariance (d x d); the rows are set below anyway.
        model.resize_token_embeddings(target, mean_resizing=False)
    if init_rows is not None and len(init_rows):
        if init_from is None or not 0 < init_from <= init_rows.start:
            raise ValueError("init_from must be the number of pre-existing rows (> 0, <= the first new id)")
        if init_rows.stop > target:
            raise ValueError(f"rows up to {init_rows.stop} requested, the embedding has {target}")
        generator = torch.Generator().manual_seed(seed)
        matrices = [model.get_input_embeddings().weight]
        head = model.get_output_embeddings()
        if head is not None and head.weight is not matrices[0]:  # tied weights are one matrix
            matrices.append(head.weight)
        with torch.no_grad():
            for weight in matrices:
                ref = weight[:init_from].float()
                mean, std = ref.mean(0), ref.std(0)
                noise = torch.randn((len(init_rows), weight.shape[1]), generator=generator) * (0.01 * std)
                weight[init_rows.start:init_rows.stop] = (mean + noise).to(weight.dtype)
    return target
