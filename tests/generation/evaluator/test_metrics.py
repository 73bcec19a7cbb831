"""Guo et al.'s metrics against hand-computed values, and the InfoNCE loss."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from generation.evaluator.metrics import diversity, evaluate, fid, interval, r_precision
from generation.evaluator.training import contrastive_loss


def test_r_precision_ranks_within_batches_of_32():
    rng = np.random.default_rng(0)
    motion = rng.standard_normal((64, 8))
    motion[1] = motion[0] + 0.01  # a near twin: each is the other's runner-up
    text = motion.copy()
    hits, mm = r_precision(text, motion)
    np.testing.assert_allclose(hits, [1.0, 1.0, 1.0])
    assert mm == 0.0
    # Swap the texts of pairs (0, 1) within the first batch: those two now find the other's motion first.
    swapped = text.copy()
    swapped[[0, 1]] = swapped[[1, 0]]
    hits, _ = r_precision(swapped, motion)
    assert hits[0] == pytest.approx(62 / 64) and hits[1] == pytest.approx(1.0)
    # 70 pairs: drop_last keeps 64.
    hits, _ = r_precision(np.concatenate([text, text[:6]]), np.concatenate([motion, motion[:6] + 50]))
    np.testing.assert_allclose(hits, 1.0)
    with pytest.raises(ValueError, match="at least 32"):
        r_precision(text[:31], motion[:31])


def test_mm_dist_is_the_mean_paired_distance():
    motion = np.zeros((32, 3))
    text = np.zeros((32, 3))
    text[:, 0] = np.arange(32)
    _, mm = r_precision(text, motion)
    assert mm == pytest.approx(np.arange(32).mean())


def test_fid_of_gaussians_matches_the_closed_form():
    rng = np.random.default_rng(1)
    a = rng.standard_normal((20000, 3))
    b = 2.0 * rng.standard_normal((20000, 3)) + np.array([1.0, 0.0, 0.0])
    # |mu|^2 + Tr(I + 4I - 2 * 2I) = 1 + 3 = 4
    assert fid(a, b) == pytest.approx(4.0, rel=0.05)
    assert fid(a, a) == pytest.approx(0.0, abs=1e-6)


def test_diversity_never_pairs_a_motion_with_itself():
    emb = np.eye(4)
    assert diversity(emb, np.random.default_rng(0)) == pytest.approx(np.sqrt(2.0))


def test_interval_is_1_96_sigma_over_root_n():
    values = [1.0, 2.0, 3.0, 4.0]
    assert interval(values).mean == 2.5
    assert interval(values).half == pytest.approx(1.96 * np.std(values) / 2.0)


def test_evaluate_draws_paraphrases_and_reports_every_metric():
    rng = np.random.default_rng(2)
    motion = rng.standard_normal((64, 4))
    table = {f"t{i}": motion[i] for i in range(64)} | {f"u{i}": -motion[i] for i in range(64)}
    texts = [[f"t{i}", f"u{i}"] for i in range(64)]  # the u texts point away from their motion
    report = evaluate(lambda words: np.stack([table[w] for w in words]), motion, texts,
                      real_emb=motion, repetitions=10)
    assert set(report) == {"r1", "r2", "r3", "mm_dist", "diversity", "fid"}
    assert 0.3 < report["r1"].mean < 0.8 and report["r1"].half > 0  # about half the draws are the true text
    assert report["fid"].mean == pytest.approx(0.0, abs=1e-6)


def test_contrastive_loss_treats_identical_texts_as_positives():
    motion = torch.nn.functional.normalize(torch.tensor([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0]]), dim=-1)
    text = motion.clone()
    distinct = torch.eye(3, dtype=torch.bool)
    same = torch.tensor([[1, 1, 0], [1, 1, 0], [0, 0, 1]], dtype=torch.bool)
    # With the first two texts equal, their motions may match either: a lower loss than one-hot targets.
    assert contrastive_loss(motion, text, same, 0.1) < contrastive_loss(motion, text, distinct, 0.1)
    logits = motion @ text.T / 0.1
    expected = -(torch.log_softmax(logits, 1).diag().mean() + torch.log_softmax(logits.T, 1).diag().mean()) / 2
    assert contrastive_loss(motion, text, distinct, 0.1) == pytest.approx(float(expected), rel=1e-5)


def test_placement_swap_gives_each_shared_text_another_rows_motion_of_the_same_text(load_benchmark):
    swap = load_benchmark("evaluator_table").placement_swap
    texts = [("sit",), ("kick",), ("sit",), ("carry",), ("sit",), ("kick",)]  # "carry" is alone
    rows, partners = swap(texts, seed=3)
    assert sorted(rows.tolist()) == [0, 1, 2, 4, 5]  # the lone text is left out
    assert sorted(partners.tolist()) == sorted(rows.tolist())  # every motion is used once
    for row, partner in zip(rows, partners):
        assert partner != row and texts[partner] == texts[row]
