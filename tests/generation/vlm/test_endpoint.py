"""The end-point loss: zero on the true codes, the decoded end distance on others, gradient to the LM only."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from generation.vlm.endpoint import endpoint_loss
from generation.vlm.training import VLMTrainConfig, VLMTrainer


def _batch(generator, image, codes_per_row):
    samples = [generator.sample("walk to the sofa and sit down", image, codes=np.asarray(c)) for c in codes_per_row]
    return generator.collate(samples)


def _peaked_logits(generator, labels, codes_per_row, vocab_size):
    """Logits (B, L, V) whose motion positions put all mass on ``codes_per_row``'s codes."""
    vocab = generator.vocab
    logits = torch.zeros(*labels.shape, vocab_size)
    for row, codes in enumerate(codes_per_row):
        at = ((labels[row, 1:] >= vocab.first_code_id) & (labels[row, 1:] < vocab.stop_id)).nonzero().squeeze(1)
        assert len(at) == len(codes)
        logits[row, at, vocab.first_code_id + torch.as_tensor(codes)] = 1e4
    return logits


def _end(generator, codes) -> np.ndarray:
    trans = generator.motion_tokenizer.decode(np.asarray(codes)).trans
    return trans[-1, :2] - trans[0, :2]


def test_zero_on_the_true_codes_and_the_decoded_end_distance_on_others(generator, image):
    rng = np.random.default_rng(0)
    true = [rng.integers(0, 64, 6), rng.integers(0, 64, 9)]
    other = [rng.integers(0, 64, 6), rng.integers(0, 64, 9)]
    batch = _batch(generator, image, true)
    vocab_size = generator.model.get_output_embeddings().weight.shape[0]
    vqvae = generator.motion_tokenizer.requires_grad_(False)
    on_true = endpoint_loss(_peaked_logits(generator, batch["labels"], true, vocab_size), batch["labels"],
                            generator.vocab, vqvae)
    assert float(on_true) == pytest.approx(0.0, abs=1e-10)
    # Predicting other codes costs the squared distance between where the two decoded motions end (the
    # tokenizer's own numpy decode path, which integrates the steps into a trajectory).
    expected = np.mean([np.sum((_end(generator, o) - _end(generator, t)) ** 2) for o, t in zip(other, true)])
    on_other = endpoint_loss(_peaked_logits(generator, batch["labels"], other, vocab_size), batch["labels"],
                             generator.vocab, vqvae)
    assert expected > 1e-6
    assert float(on_other) == pytest.approx(expected, rel=1e-4)


def test_gradient_reaches_the_logits_and_not_the_tokenizer(generator, image):
    batch = _batch(generator, image, [np.arange(8)])
    generator.motion_tokenizer.requires_grad_(False)
    output = generator.model(**batch, use_cache=False)
    loss = endpoint_loss(output.logits, batch["labels"], generator.vocab, generator.motion_tokenizer)
    loss.backward()
    assert float(loss) > 0
    assert generator.model.lm_head.weight.grad is not None and generator.model.lm_head.weight.grad.abs().sum() > 0
    assert all(p.grad is None for p in generator.motion_tokenizer.parameters())


def test_rows_without_codes_are_left_out(generator, image):
    batch = _batch(generator, image, [np.arange(5)])
    labels = torch.full_like(batch["labels"], -100)
    logits = torch.randn(*labels.shape, generator.model.get_output_embeddings().weight.shape[0], requires_grad=True)
    loss = endpoint_loss(logits, labels, generator.vocab, generator.motion_tokenizer)
    assert float(loss) == 0.0 and loss.requires_grad


def test_the_trainer_adds_it_resumes_exactly_and_leaves_the_vqvae_alone(small_dataset, vqvae_dir, tmp_path):
    config = VLMTrainConfig.preset("tiny-test", dataset=str(small_dataset), out_dir=str(tmp_path / "a"),
                                   motion_tokenizer=str(vqvae_dir), epochs=2, endpoint_weight=1.0)
    straight = VLMTrainer(config)
    before = {n: t.clone() for n, t in straight.generator.motion_tokenizer.state_dict().items()}
    straight.train(progress=False)
    losses = [h["endpoint_loss"] for h in straight.history.train]
    assert all(np.isfinite(losses)) and min(losses) > 0
    after = straight.generator.motion_tokenizer.state_dict()
    assert all(torch.equal(before[n], after[n]) for n in before)

    first = VLMTrainer(dataclasses.replace(config, out_dir=str(tmp_path / "b")))
    first.train(progress=False, stop_after=1)
    resumed = VLMTrainer(dataclasses.replace(config, out_dir=str(tmp_path / "b")), resume=True)
    resumed.train(progress=False)
    assert [h["endpoint_loss"] for h in resumed.history.train] == losses
    assert [h["loss"] for h in resumed.history.train] == [h["loss"] for h in straight.history.train]


@pytest.mark.parametrize("weight", [-0.5, float("nan"), 101.0, True])
def test_bad_weights_are_refused(weight):
    with pytest.raises(ValueError, match="endpoint_weight"):
        VLMTrainConfig(endpoint_weight=weight)
