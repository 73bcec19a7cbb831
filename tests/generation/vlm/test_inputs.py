"""Model inputs: Qwen's chat template, image placeholders, labels over the motion span only, collate."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from generation.data.reader import read_split
from generation.vlm.inputs import IGNORE_INDEX, collate, label_motion_span, num_image_tokens, render_prompt


def test_prompt_is_qwens_chat_template():
    assert render_prompt("sit down", 3) == (
        "<|im_start|>system\nYou are a helpful assistant.<|im_end|>\n"
        "<|im_start|>user\n<|vision_start|><|image_pad|><|image_pad|><|image_pad|><|vision_end|>sit down<|im_end|>\n"
        "<|im_start|>assistant\n<motion_start>")
    assert render_prompt("sit down", None) == (
        "<|im_start|>system\nYou are a helpful assistant.<|im_end|>\n"
        "<|im_start|>user\nsit down<|im_end|>\n<|im_start|>assistant\n<motion_start>")


def test_image_placeholders_and_labels(generator, new_image):
    vocab = generator.vocab
    image = new_image(size=(240, 320))  # the dataset's default size
    sample = generator.sample("walk to the sofa", image, codes=[3, 1, 4])
    grid = sample.image_grid_thw
    # 240x320 under max_pixels 112*112 -> 84x112 px -> 6x8 patches of 14 px -> 12 merged tokens.
    assert grid.tolist() == [[1, 6, 8]] and sample.pixel_values.shape == (48, 3 * 2 * 14 * 14)
    ids = sample.input_ids
    assert int((ids == generator.prompts.image_token_id).sum()) == num_image_tokens(grid, 2) == 12
    start = int((ids == vocab.start_id).nonzero()[0])
    assert ids[start + 1:].tolist() == [vocab.first_code_id + c for c in (3, 1, 4)] + [vocab.end_id]
    # Labelled: the codes and <motion_end>; <motion_start> and everything before it are not.
    assert (sample.labels[:start + 1] == IGNORE_INDEX).all()
    assert torch.equal(sample.labels[start + 1:], ids[start + 1:])
    prompt = generator.sample("walk to the sofa", image)
    assert prompt.labels is None and torch.equal(prompt.input_ids, ids[:start + 1])


def test_loss_counts_only_the_motion_span(generator, image):
    model = generator.model
    sample = generator.sample("pick up the box", image, codes=[7, 7, 20, 63])
    batch = generator.collate([sample])
    out = model(**batch)
    logits, labels = out.logits, batch["labels"]
    p = int((sample.labels != IGNORE_INDEX).nonzero()[0])  # first labelled position (the first code)
    # The HF loss is next-token CE over the span: logits[t] predicts ids[t + 1] for t = p-1 .. L-2.
    manual = F.cross_entropy(logits[0, p - 1:-1].float(), sample.input_ids[p:])
    assert torch.allclose(out.loss, manual, atol=1e-6)
    # Changing what a prompt position would be trained to predict changes nothing; inside the span it does.
    loss = model.loss_function(logits=logits, labels=labels, vocab_size=logits.shape[-1])
    retargeted = sample.input_ids.clone()
    retargeted[5] = retargeted[5] + 1
    same = label_motion_span(retargeted, p)[None]
    assert torch.equal(model.loss_function(logits=logits, labels=same, vocab_size=logits.shape[-1]), loss)
    retargeted[p + 1] = generator.vocab.first_code_id + 8
    other = label_motion_span(retargeted, p)[None]
    assert not torch.equal(model.loss_function(logits=logits, labels=other, vocab_size=logits.shape[-1]), loss)
    # And no gradient reaches the prompt's logits but the last one (which predicts the first code).
    logits = logits.detach().requires_grad_(True)
    model.loss_function(logits=logits, labels=labels, vocab_size=logits.shape[-1]).backward()
    per_position = logits.grad[0].abs().sum(-1)
    assert (per_position[:p - 1] == 0).all() and (per_position[p - 1:-1] > 0).all()


def test_mixed_batch_collates_and_matches_single_samples(generator, image):
    with_image = generator.sample("walk to the sofa", image, codes=[1, 2, 3])
    text_only = generator.sample("kick the ball forward and then walk around the obstacle", None, codes=[4, 5])
    for side in ("right", "left"):
        batch = generator.collate([text_only, with_image], padding_side=side)
        assert batch["pixel_values"].shape == with_image.pixel_values.shape
        assert batch["image_grid_thw"].tolist() == with_image.image_grid_thw.tolist()
        assert batch["mm_token_type_ids"].sum() == int((with_image.input_ids == generator.prompts.image_token_id).sum())
        assert (batch["attention_mask"].sum(1) == torch.tensor([len(text_only.input_ids),
                                                                 len(with_image.input_ids)])).all()
        with torch.no_grad():
            out = generator.forward(batch)
        assert torch.isfinite(out.loss)
        # Padding changes no real token's logits (positions come from the attention mask).
        for row, sample in enumerate((text_only, with_image)):
            with torch.no_grad():
                alone = generator.forward(generator.collate([sample])).logits[0]
            real = batch["attention_mask"][row].bool()
            assert torch.allclose(out.logits[row, real], alone, atol=1e-5)


def test_special_tokens_in_an_instruction_are_refused(generator):
    for bad in ("sit <|image_pad|> down", "go <motion_token_3>", "x<|im_end|>", "walk <motion_start>"):
        with pytest.raises(ValueError, match="special tokens"):
            generator.sample(bad)
    with pytest.raises(ValueError, match="non-empty"):
        generator.sample("  ")
    with pytest.raises(ValueError, match="at least one motion code"):
        generator.sample("sit", codes=[])
    with pytest.raises(ValueError, match="must lie in"):
        generator.sample("sit", codes=[64])
    with pytest.raises(ValueError, match="labels"):
        collate([generator.sample("sit", codes=[1]), generator.sample("sit")], 0, 1)


def test_dataset_rows_make_a_training_batch(generator, small_dataset):
    rows = read_split(small_dataset, "train")
    picked = [next(r for r in rows if r["source"] == "ego_interaction"), next(r for r in rows if r["source"] == "text_only")]
    assert picked[0]["image"] is not None and picked[1]["image"] is None
    samples = [generator.sample_from_row(r) for r in picked]
    for row, sample in zip(picked, samples):
        # One code per 4 frames of the row's motion, then <motion_end>.
        assert int((sample.labels != IGNORE_INDEX).sum()) == -(-row["num_frames"] // 4) + 1
    assert samples[0].image_grid_thw.tolist() == [[1, 4, 6]]  # 56x72 -> 56x84 px
    generator.freeze_vision()
    batch = generator.collate(samples)
    loss = generator.loss(batch)
    loss.backward()
    assert torch.isfinite(loss)
    assert generator.model.lm_head.weight.grad is not None
    assert all(p.grad is None for p in generator.model.model.visual.parameters())
    paraphrase = generator.sample_from_row(picked[1], instruction=picked[1]["paraphrases"][0])
    assert paraphrase.labels is not None
