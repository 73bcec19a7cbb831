"""The motion vocabulary: contiguous special-token ids, id <-> code mapping, embeddings grown and never shrunk."""

from __future__ import annotations

import pytest
import torch
from transformers import Qwen2_5_VLForConditionalGeneration

from generation.vlm.config import GeneratorArch
from generation.vlm.model import MotionGenerator
from generation.vlm.text_tokenizer import load_text_tokenizer
from generation.vlm.vocab import (
    MOTION_END,
    MOTION_START,
    MotionVocab,
    VocabError,
    add_motion_tokens,
    motion_token,
    resize_embeddings,
)


def test_motion_tokens_get_contiguous_special_ids(new_text_tokenizer, tmp_path):
    tokenizer = new_text_tokenizer()
    before = len(tokenizer)
    vocab, added = add_motion_tokens(tokenizer, 2048)
    assert added and len(tokenizer) == before + 2050
    assert (vocab.start_id, vocab.end_id, vocab.first_code_id, vocab.stop_id) == (before, before + 1, before + 2,
                                                                                  before + 2050)
    table = tokenizer.get_vocab()
    assert [table[MOTION_START], table[MOTION_END]] + [table[motion_token(k)] for k in range(2048)] == \
        list(range(before, before + 2050))
    # Special: one id each inside running text, and dropped by skip_special_tokens.
    ids = tokenizer("sit<motion_start><motion_token_17><motion_token_2047><motion_end>",
                    add_special_tokens=False)["input_ids"]
    assert ids[-4:] == [vocab.start_id, vocab.first_code_id + 17, vocab.first_code_id + 2047, vocab.end_id]
    assert tokenizer.decode(ids, skip_special_tokens=True) == "sit"
    assert vocab.ids_to_codes(vocab.codes_to_ids([0, 5, 2047])).tolist() == [0, 5, 2047]
    # Adding again is a no-op; a saved tokenizer keeps the ids.
    assert add_motion_tokens(tokenizer, 2048) == (vocab, False)
    tokenizer.save_pretrained(tmp_path)
    assert MotionVocab.from_tokenizer(load_text_tokenizer(tmp_path), 2048) == vocab


def test_vocab_refuses_partial_or_mismatched_tokens(new_text_tokenizer):
    tokenizer = new_text_tokenizer()
    tokenizer.add_special_tokens({"extra_special_tokens": [MOTION_START, MOTION_END, motion_token(0)]},
                                 replace_extra_special_tokens=False)
    with pytest.raises(VocabError, match="only some"):
        add_motion_tokens(tokenizer, 4)
    full = new_text_tokenizer(codebook_size=8)
    with pytest.raises(VocabError, match="more motion code tokens"):
        MotionVocab.from_tokenizer(full, 4)
    with pytest.raises(VocabError, match="no motion tokens"):
        MotionVocab.from_tokenizer(new_text_tokenizer(), 8)
    vocab = MotionVocab.from_tokenizer(full, 8)
    with pytest.raises(ValueError, match="must lie in"):
        vocab.codes_to_ids([8])
    with pytest.raises(ValueError, match="not a motion code"):
        vocab.ids_to_codes([vocab.end_id])


def _tiny_model(tokenizer, rows: int) -> Qwen2_5_VLForConditionalGeneration:
    torch.manual_seed(0)
    return Qwen2_5_VLForConditionalGeneration(GeneratorArch.preset("tiny").hf_config(tokenizer, vocab_rows=rows))


def test_resize_never_shrinks_a_larger_embedding(new_text_tokenizer):
    # Qwen's checkpoint: 151,936 rows for ~151,665 tokenizer entries. Simulated at tiny scale.
    tokenizer = new_text_tokenizer(codebook_size=64)
    rows = len(tokenizer) + 150
    model = _tiny_model(tokenizer, rows)
    weight = model.get_input_embeddings().weight.detach().clone()
    assert resize_embeddings(model, len(tokenizer)) == rows
    assert model.get_input_embeddings().weight.shape[0] == rows == model.lm_head.weight.shape[0]
    assert model.config.text_config.vocab_size == rows
    assert torch.equal(model.get_input_embeddings().weight, weight)


def test_resize_grows_and_sets_new_rows_near_the_mean(new_text_tokenizer):
    tokenizer = new_text_tokenizer()
    old = len(tokenizer)
    model = _tiny_model(tokenizer, old)
    emb_before = model.get_input_embeddings().weight.detach().clone()
    head_before = model.lm_head.weight.detach().clone()
    vocab, _ = add_motion_tokens(tokenizer, 64)
    rows = resize_embeddings(model, len(tokenizer), init_rows=range(vocab.start_id, vocab.stop_id), init_from=old)
    assert rows == len(tokenizer) == old + 66 == model.config.text_config.vocab_size
    for weight, before in ((model.get_input_embeddings().weight, emb_before), (model.lm_head.weight, head_before)):
        assert torch.equal(weight[:old], before)  # trained rows untouched
        new = weight[old:].detach()
        mean, std = before.mean(0), before.std(0)
        assert (new - mean).abs().max() < 0.1 * std.max()  # the mean plus 1 % noise
        assert not torch.equal(new[0], new[1])  # the noise breaks the tie between codes


def test_plain_qwen_folder_gets_motion_tokens_without_losing_rows(tmp_path, new_text_tokenizer,
                                                                  new_motion_tokenizer, new_image):
    # A "Qwen" folder: the HF model + a tokenizer without motion tokens, more rows than tokenizer entries.
    for name, extra_rows in (("roomy", 100), ("tight", 0)):
        tokenizer = new_text_tokenizer()
        old = len(tokenizer)
        model = _tiny_model(tokenizer, old + extra_rows)
        folder = tmp_path / name
        model.save_pretrained(folder)
        tokenizer.save_pretrained(folder)
        gen = MotionGenerator.from_pretrained(folder, motion_tokenizer=new_motion_tokenizer())
        assert gen.vocab.start_id == old and len(gen.tokenizer) == old + 66
        rows = gen.model.get_input_embeddings().weight.shape[0]
        assert rows == max(old + extra_rows, old + 66)  # grown when needed, never shrunk
        emb = gen.model.get_input_embeddings().weight
        assert torch.equal(emb[:old], model.get_input_embeddings().weight[:old])
        # The motion rows (padding rows of the checkpoint when there was room) are re-initialised at the mean.
        assert (emb[old:old + 66] - model.get_input_embeddings().weight[:old].mean(0)).abs().max() < 0.05
        answer = gen.generate_tokens(new_image(), "kick the ball", max_tokens=3)  # random weights: 1-3 codes
        assert 1 <= len(answer) <= 3 and (answer.ended or len(answer) == 3)
        assert ((answer.codes >= 0) & (answer.codes < 64)).all()
