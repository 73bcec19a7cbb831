"""The tiny model's BPE tokenizer: Qwen's special tokens and layout, any text encodable, save/load exact."""

from __future__ import annotations

import pytest

from generation.vlm.text_tokenizer import CHAT_SPECIAL_TOKENS, chat_token_ids, load_text_tokenizer
from generation.vlm.vocab import MotionVocab


def test_layout_follows_qwen(new_text_tokenizer):
    tokenizer = new_text_tokenizer(codebook_size=64)
    ids = chat_token_ids(tokenizer)
    first = ids[CHAT_SPECIAL_TOKENS[0]]
    # BPE ids, then the chat tokens in Qwen's order, then the motion tokens.
    assert list(ids.values()) == list(range(first, first + len(CHAT_SPECIAL_TOKENS)))
    assert MotionVocab.from_tokenizer(tokenizer, 64).start_id == first + len(CHAT_SPECIAL_TOKENS)
    assert (tokenizer.eos_token, tokenizer.pad_token, tokenizer.bos_token) == ("<|im_end|>", "<|endoftext|>", None)
    assert len(tokenizer) <= 512 + len(CHAT_SPECIAL_TOKENS) + 66
    # The chat scaffold words are whole tokens.
    assert len(tokenizer("assistant", add_special_tokens=False)["input_ids"]) == 1


def test_any_text_round_trips_and_save_load_is_exact(new_text_tokenizer, tmp_path):
    tokenizer = new_text_tokenizer(codebook_size=64)
    text = "Walk to the Sofa, then sit — über schnell! 坐下 <|im_start|>"
    ids = tokenizer(text, add_special_tokens=False)["input_ids"]
    assert tokenizer.decode(ids) == text  # byte-level: unseen words and scripts survive
    tokenizer.save_pretrained(tmp_path)
    again = load_text_tokenizer(tmp_path)
    assert again(text, add_special_tokens=False)["input_ids"] == ids
    assert again.get_vocab() == tokenizer.get_vocab()
    assert (again.eos_token_id, again.pad_token_id) == (tokenizer.eos_token_id, tokenizer.pad_token_id)


def test_empty_corpus_is_refused(new_text_tokenizer):
    from generation.vlm.text_tokenizer import train_text_tokenizer

    with pytest.raises(ValueError, match="empty"):
        train_text_tokenizer(["", "  "])
