"""Constrained decoding: only motion tokens, stop at <motion_end>, determinism, text-only, short horizon, motions."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from transformers import LogitsProcessorList

from generation.smpl.motion import SMPLMotion
from generation.vlm.decoding import MotionTokenConstraint, generation_config


def overfit(generator, samples, steps: int = 100, lr: float = 1e-2) -> float:
    """Train the unfrozen part on a few samples until it has memorised them; the last loss."""
    generator.freeze_vision()
    batch = generator.collate(samples)
    opt = torch.optim.Adam([p for p in generator.model.parameters() if p.requires_grad], lr=lr)
    generator.model.train()
    for _ in range(steps):
        loss = generator.loss(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
    generator.model.eval()
    return float(loss.detach())


def test_constraint_allows_only_codes_and_end_after_min_codes(generator):
    vocab = generator.vocab
    constraint = MotionTokenConstraint(vocab, prompt_length=10, min_codes=1)
    scores = torch.zeros(2, generator.model.lm_head.out_features)
    scores[:, 5] = 100.0  # a text token is the model's favourite
    scores[:, vocab.end_id] = 50.0
    first = constraint(torch.zeros(2, 10, dtype=torch.long), scores)
    assert torch.isinf(first[:, vocab.end_id]).all() and torch.isinf(first[:, 5]).all()
    assert torch.isfinite(first[:, vocab.first_code_id:vocab.stop_id]).all()
    assert torch.isfinite(first).sum() == 2 * vocab.codebook_size
    later = constraint(torch.zeros(2, 11, dtype=torch.long), scores)
    assert (later.argmax(-1) == vocab.end_id).all()


def test_random_model_emits_only_codes_up_to_the_cap(generator, image):
    for cap in (1, 7):
        answer = generator.generate_tokens(image, "walk to the sofa", max_tokens=cap)
        assert len(answer) == cap and not answer.ended
        assert answer.codes.dtype == np.int64 and ((answer.codes >= 0) & (answer.codes < 64)).all()
    # The raw ids too: nothing but codes after the forced <motion_start>.
    batch = generator.collate([generator.sample("walk to the sofa", image)], padding_side="left")
    width = batch["input_ids"].shape[1]
    config = generation_config(generator.vocab, generator.pad_id, 6)
    out = generator.model.generate(**batch, generation_config=config,
                                   logits_processor=LogitsProcessorList([MotionTokenConstraint(generator.vocab, width)]))
    new = out[0, width:]
    assert batch["input_ids"][0, -1] == generator.vocab.start_id
    assert ((new >= generator.vocab.first_code_id) & (new < generator.vocab.stop_id)).all()


def test_stops_at_motion_end_when_it_is_most_likely(generator, image):
    samples = [generator.sample("walk to the sofa", image, codes=[5, 9, 17]),
               generator.sample("kick the ball", None, codes=[40, 2])]
    assert overfit(generator, samples) < 0.05
    for (img, text), codes in (((image, "walk to the sofa"), [5, 9, 17]), ((None, "kick the ball"), [40, 2])):
        answer = generator.generate_tokens(img, text, max_tokens=10)
        assert answer.ended and answer.codes.tolist() == codes
    # With the cap below the answer's length, the cap wins and the answer is marked unfinished.
    short = generator.generate_tokens(image, "walk to the sofa", max_tokens=2)
    assert short.codes.tolist() == [5, 9] and not short.ended


def test_greedy_is_deterministic_and_batching_changes_nothing(generator, image):
    images, texts = [image, None], ["walk to the sofa", "kick the ball"]
    singles = [generator.generate_tokens(i, t, max_tokens=8) for i, t in zip(images, texts)]
    again = [generator.generate_tokens(i, t, max_tokens=8) for i, t in zip(images, texts)]
    batch = generator.generate_tokens_batch(images, texts, max_tokens=8)
    for a, b, c in zip(singles, again, batch):
        assert a.codes.tolist() == b.codes.tolist() == c.codes.tolist()
    # Sampling is reproducible under a seed and leaves the global RNG alone.
    state = torch.random.get_rng_state()
    one = generator.generate_tokens(image, "walk", mode="sample", temperature=0.8, top_k=10, max_tokens=8, seed=3)
    two = generator.generate_tokens(image, "walk", mode="sample", temperature=0.8, top_k=10, max_tokens=8, seed=3)
    assert one.codes.tolist() == two.codes.tolist()
    assert torch.equal(torch.random.get_rng_state(), state)


def test_text_only_generation(generator):
    answer = generator.generate_tokens(None, "just stand there", max_tokens=5)
    assert len(answer) == 5
    motion = generator.generate_motion(None, "just stand there", max_tokens=3)
    assert motion.num_frames == 12


def test_short_horizon_continues_the_answer(generator, image):
    full = generator.generate_tokens(image, "walk to the sofa", max_tokens=12)
    step = generator.generate_tokens(image, "walk to the sofa", prefix_codes=full.codes[:4], horizon=4)
    assert step.codes.tolist() == full.codes[4:8].tolist()
    first = generator.generate_tokens(image, "walk to the sofa", horizon=4)
    assert first.codes.tolist() == full.codes[:4].tolist()
    with pytest.raises(ValueError, match="horizon"):
        generator.generate_tokens_batch([image], ["walk"], prefix_codes=[[1, 2]])


def test_generate_motion_is_a_30_fps_smpl_motion_of_4_frames_per_token(generator, image):
    codes = generator.generate_tokens(image, "walk to the sofa", max_tokens=6).codes
    motion = generator.generate_motion(image, "walk to the sofa", max_tokens=6)
    assert isinstance(motion, SMPLMotion) and motion.fps == 30.0
    assert motion.num_frames == 4 * len(codes) == 24
    assert motion.pose.shape == (24, 66) and motion.trans.shape == (24, 3) and np.isfinite(motion.pose).all()
    assert motion.text == "walk to the sofa"
    reference = generator.motion_tokenizer.decode(codes)  # the VQ-VAE's decoding, start frame at the origin
    assert np.array_equal(reference.pose, motion.pose) and np.array_equal(reference.trans, motion.trans)
    motions = generator.generate_motions([image, None], ["walk to the sofa", "kick the ball"], max_tokens=6)
    assert [m.num_frames for m in motions] == [24, 24] and np.array_equal(motions[0].pose, motion.pose)


def test_bad_requests_are_clear_errors(generator, image):
    with pytest.raises(ValueError, match="no motion codes"):
        generator.decode_codes([])
    with pytest.raises(ValueError, match="positive integer"):
        generator.generate_tokens(image, "walk", max_tokens=0)
    with pytest.raises(ValueError, match="mode"):
        generator.generate_tokens(image, "walk", mode="beam")
    with pytest.raises(ValueError, match="temperature"):
        generator.generate_tokens(image, "walk", mode="sample", temperature=0.0)
    with pytest.raises(ValueError, match="instructions"):
        generator.generate_motions([image], ["a", "b"])
