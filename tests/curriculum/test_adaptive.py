from __future__ import annotations

import math

import numpy as np
import pytest

from zerowbc_envs.curriculum.adaptive import (
    AdaptiveConfig,
    AdaptiveScheduler,
    decayed_sum_batch_update,
    difficulty_score,
    ema_batch_update,
    long_clip_mask,
    mix_with_uniform,
    softmax,
    success_probability,
    tempered_probabilities,
)


def test_difficulty_score_by_hand():
    # r = (1 - w) clip(E / c, 0, 1) + w (1 - p)
    assert difficulty_score(0.25, 0.8, w=0.5, c=0.5) == pytest.approx(0.5 * 0.5 + 0.5 * 0.2)
    assert difficulty_score(0.25, 0.8, w=0.2, c=0.5) == pytest.approx(0.8 * 0.5 + 0.2 * 0.2)
    assert difficulty_score(2.0, 0.0, w=0.5, c=0.5) == pytest.approx(1.0)  # error term clipped at 1
    assert difficulty_score(0.0, 1.0, w=0.5, c=0.5) == pytest.approx(0.0)
    np.testing.assert_allclose(difficulty_score(np.array([0.1, 0.6]), np.array([0.5, 0.5]), 0.0, 0.3), [1 / 3, 1.0])


def test_softmax_and_uniform_mix_by_hand():
    p = softmax(np.array([0.0, 0.5, 1.0]), temperature=0.5)
    e = np.exp([0.0, 1.0, 2.0])
    np.testing.assert_allclose(p, e / e.sum())
    np.testing.assert_allclose(mix_with_uniform(np.array([1.0, 0.0, 0.0, 0.0]), 0.2), [0.85, 0.05, 0.05, 0.05])
    q = tempered_probabilities(np.array([0.0, 0.5, 1.0]), 0.5, 0.3)
    np.testing.assert_allclose(q, 0.7 * e / e.sum() + 0.1)
    assert q.sum() == pytest.approx(1.0)


@pytest.mark.parametrize("n", [10, 10_000])
def test_uniform_floor_holds_for_any_library_size(n):
    eps = 0.1
    r = np.zeros(n)
    r[0] = 1.0  # one very hard clip takes all the softmax mass
    p = tempered_probabilities(r, temperature=0.01, eps=eps)
    assert p.sum() == pytest.approx(1.0)
    assert p.min() >= eps / n * (1 - 1e-12)
    np.testing.assert_allclose(p[1:], eps / n, rtol=1e-9)  # the floor is exactly eps/N, not faded
    assert p[0] == pytest.approx(1 - eps + eps / n)


def test_ema_updates_by_hand():
    cfg = AdaptiveConfig(ema_rate=0.1, error_scale=0.5, failure_weight=0.5)
    s = AdaptiveScheduler(2, cfg)
    np.testing.assert_allclose(s.error, [0.5, 0.5])  # unseen clips start at c
    np.testing.assert_allclose(s.success_probability(), [0.5, 0.5])  # Beta(1, 1) prior
    s.update([0], [0.2], [True])  # the first episode replaces the prior
    assert s.error[0] == pytest.approx(0.2)
    s.update([0], [0.4], [False])
    assert s.error[0] == pytest.approx(0.9 * 0.2 + 0.1 * 0.4)
    s.update([0], [0.3], [True])
    assert s.error[0] == pytest.approx(0.9 * 0.22 + 0.1 * 0.3)
    # decayed counts: S = 1 -> 0.9 -> 1.81, F = 0 -> 1 -> 0.9
    assert s.success_probability()[0] == pytest.approx((1.81 + 1) / (1.81 + 0.9 + 2))
    r0 = 0.5 * (0.228 / 0.5) + 0.5 * (1 - 2.81 / 4.71)
    np.testing.assert_allclose(s.scores(), [r0, 0.5 * 1.0 + 0.5 * 0.5])
    assert s.error[1] == 0.5 and s.clips.episodes.tolist() == [3, 0]


def test_batch_update_equals_the_sequential_loop():
    rng = np.random.default_rng(3)
    n, rate = 7, 0.2
    index = rng.integers(0, n, 200)
    obs = rng.random(200)
    seen = np.zeros(n, dtype=bool)
    seen[:3] = True
    values = np.where(seen, 0.5, np.nan)
    expected = values.copy()
    counts = np.zeros(n)
    loop_seen = seen.copy()
    for i, x in zip(index, obs, strict=True):
        expected[i] = x if not loop_seen[i] else (1 - rate) * expected[i] + rate * x
        loop_seen[i] = True
        counts[i] = 0.8 * counts[i] + x
    np.testing.assert_allclose(ema_batch_update(values, seen, index, obs, rate), expected)
    np.testing.assert_allclose(decayed_sum_batch_update(np.zeros(n), index, obs, 0.8), counts)
    # several batches give the same as one
    s1, s2 = AdaptiveScheduler(n), AdaptiveScheduler(n)
    s1.update(index, obs, obs > 0.5)
    s2.update(index[:50], obs[:50], obs[:50] > 0.5)
    s2.update(index[50:], obs[50:], obs[50:] > 0.5)
    np.testing.assert_allclose(s1.scores(), s2.scores())


def test_success_probability_prior():
    assert success_probability(0.0, 0.0, (1.0, 1.0)) == 0.5
    assert success_probability(1.0, 0.0, (1.0, 1.0)) == pytest.approx(2 / 3)
    assert success_probability(0.0, 1.0, (2.0, 1.0)) == pytest.approx(0.5)


def test_probabilities_favour_hard_clips():
    s = AdaptiveScheduler(3, AdaptiveConfig(temperature=0.25, uniform_share=0.1))
    s.update([0, 1, 2] * 20, [0.05, 0.25, 0.5] * 20, [True, True, False] * 20)
    p = s.probabilities()
    assert p.shape == (3,) and p.sum() == pytest.approx(1.0)
    assert p[0] < p[1] < p[2]
    expected = 0.9 * softmax(s.scores(), 0.25) + 0.1 / 3
    np.testing.assert_allclose(p, expected)
    # a subset: normalized inside it, floor eps/|subset|, zero outside
    sub = s.clip_probabilities(np.array([True, True, False]))
    assert sub[2] == 0.0 and sub.sum() == pytest.approx(1.0) and sub.min(initial=1.0, where=sub > 0) >= 0.05


def test_start_bins_sample_the_hard_part_of_a_long_clip():
    cfg = AdaptiveConfig(n_bins=4, min_frames_per_bin=50, uniform_share=0.1)
    binned = long_clip_mask(np.array([400, 100]), cfg.n_bins, cfg.min_frames_per_bin)
    assert binned.tolist() == [True, False]
    s = AdaptiveScheduler(2, cfg, binned=binned)
    # clip 0: bin 3 is hard, the others easy; clip 1 (short) reports bins too but is not binned
    clip = np.array([0, 0, 0, 0, 1, 1] * 30)
    bins = np.array([0, 1, 2, 3, 0, 2] * 30)
    err = np.where((clip == 0) & (bins == 3), 0.5, 0.05)
    s.update(clip, err, err < 0.3, start_bin=bins)
    cond = s.bin_probabilities()
    np.testing.assert_allclose(cond.sum(axis=1), 1.0)
    assert cond[0, 3] > 3 * cond[0, 0]
    assert cond[0, :3].min() >= 0.1 / 4  # floor inside the clip
    np.testing.assert_allclose(cond[1], 0.25)  # short clip: uniform over its start frames
    joint = s.probabilities()
    assert joint.shape == (2, 4) and joint.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(joint.sum(axis=1), s.clip_probabilities())  # bins only redistribute inside a clip
    assert joint.sum(axis=1).min() >= 0.1 / 2


def test_update_rejects_bad_ids():
    s = AdaptiveScheduler(3, AdaptiveConfig(n_bins=2))
    with pytest.raises(IndexError):
        s.update([3], [0.1], [True])
    with pytest.raises(IndexError):
        s.update([0], [0.1], [True], start_bin=[2])
    s.update([], [], [])  # empty batches are fine


def test_state_round_trip():
    rng = np.random.default_rng(0)
    s = AdaptiveScheduler(5, AdaptiveConfig(n_bins=3))
    s.update(rng.integers(0, 5, 40), rng.random(40), rng.random(40) > 0.5, start_bin=rng.integers(0, 3, 40))
    t = AdaptiveScheduler(5, AdaptiveConfig(n_bins=3))
    t.load_state_dict(s.state_dict())
    np.testing.assert_array_equal(t.probabilities(), s.probabilities())
    with pytest.raises(ValueError):
        AdaptiveScheduler(4, AdaptiveConfig(n_bins=3)).load_state_dict(s.state_dict())


@pytest.mark.parametrize(
    "kwargs",
    [{"failure_weight": 1.5}, {"error_scale": 0.0}, {"temperature": -1.0}, {"uniform_share": 2.0},
     {"ema_rate": 0.0}, {"success_prior": (0.0, 0.0)}, {"n_bins": 0}, {"initial_error": -1.0}],
)
def test_config_validation(kwargs):
    with pytest.raises(ValueError):
        AdaptiveConfig(**kwargs)


def test_defaults_are_documented_values():
    cfg = AdaptiveConfig()
    assert (cfg.failure_weight, cfg.error_scale, cfg.temperature, cfg.uniform_share, cfg.ema_rate) == (
        0.5, 0.5, 0.25, 0.1, 0.1)
    assert cfg.prior_error == cfg.error_scale
    assert math.isfinite(AdaptiveScheduler(10).probabilities().sum())
