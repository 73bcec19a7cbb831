from __future__ import annotations

import pickle

import numpy as np
import pytest

from zerowbc_envs.curriculum.progressive import (
    UNLOCK_BY_ITERATIONS,
    UNLOCK_BY_THRESHOLD,
    ProgressiveConfig,
    ProgressiveExposure,
    apply_min_share,
    ramp_shares,
    target_level_shares,
)

RATINGS = np.array([3, 3, 1, 5, 1, 3, 3, 3, 3, 5])  # levels 1 (2 clips), 3 (6 clips), 5 (2 clips)


def feed(prog: ProgressiveExposure, level_rating: int, n: int, mpjpe: float, mpjae: float) -> None:
    clips = np.flatnonzero(prog.ratings == level_rating)
    prog.update(np.resize(clips, n), np.full(n, mpjpe), np.full(n, mpjae))


def test_training_starts_at_the_lowest_level():
    prog = ProgressiveExposure(RATINGS, ProgressiveConfig())
    assert prog.levels.tolist() == [1, 3, 5]
    assert prog.unlocked_level == 1
    assert prog.unlocked_clips().tolist() == (RATINGS == 1).tolist()
    np.testing.assert_allclose(prog.level_shares(), [1.0, 0.0, 0.0])
    assert ProgressiveExposure(RATINGS, ProgressiveConfig(start_level=3)).unlocked_level == 3
    assert ProgressiveExposure(RATINGS, ProgressiveConfig(start_level=4)).unlocked_level == 3


def test_unlock_by_threshold():
    cfg = ProgressiveConfig(mpjpe_threshold=0.3, mpjae_threshold=0.1, min_episodes=20,
                            max_iterations_per_level=None, ramp_updates=0)
    prog = ProgressiveExposure(RATINGS, cfg)
    feed(prog, 1, 19, 0.1, 0.05)
    assert prog.step() is None  # not enough evidence yet
    feed(prog, 1, 1, 0.1, 0.05)
    assert prog.level_mpjpe[0] == pytest.approx(0.1) and prog.level_episodes[0] == 20
    assert prog.step() == UNLOCK_BY_THRESHOLD
    assert prog.unlocked_level == 3
    # the new level must meet both thresholds on its own episodes
    feed(prog, 3, 50, 0.2, 0.15)  # MPJAE too high
    assert prog.step() is None
    feed(prog, 3, 200, 0.2, 0.05)  # the EMA of MPJAE comes down
    assert prog.level_mpjae[1] < 0.1
    assert prog.step() == UNLOCK_BY_THRESHOLD
    assert prog.unlocked_level == 5 and prog.all_unlocked
    assert prog.step() is None
    assert [h["level"] for h in prog.history] == [3, 5]
    assert [h["reason"] for h in prog.history] == [UNLOCK_BY_THRESHOLD] * 2


def test_level_metric_ema_by_hand():
    prog = ProgressiveExposure(RATINGS, ProgressiveConfig(metric_ema_rate=0.1))
    assert np.isnan(prog.level_mpjpe[0])
    prog.update([2], [0.4], [0.2])
    prog.update([4], [0.2], [0.1])
    assert prog.level_mpjpe[0] == pytest.approx(0.9 * 0.4 + 0.1 * 0.2)
    assert prog.level_mpjae[0] == pytest.approx(0.9 * 0.2 + 0.1 * 0.1)


def test_unlock_by_iteration_count():
    cfg = ProgressiveConfig(max_iterations_per_level=5, ramp_updates=0)
    prog = ProgressiveExposure(RATINGS, cfg)
    feed(prog, 1, 500, 1.0, 1.0)  # far above the thresholds
    reasons = [prog.step() for _ in range(5)]
    assert reasons == [None, None, None, None, UNLOCK_BY_ITERATIONS]
    assert prog.unlocked_level == 3 and prog.iterations_at_level == 0
    assert [prog.step() for _ in range(5)][-1] == UNLOCK_BY_ITERATIONS
    assert prog.history[-1]["iteration"] == 10


def test_target_shares_by_hand():
    counts = np.array([2, 6, 2])
    # newest 0.6, older split 0.4 by clip count (2:6)
    np.testing.assert_allclose(target_level_shares(counts, 3, 0.6, 0.05), [0.1, 0.3, 0.6])
    # minimum 0.15: level 0 pinned, the other two rescaled to 0.85 in proportion 0.3 : 0.6
    np.testing.assert_allclose(target_level_shares(counts, 3, 0.6, 0.15), [0.15, 0.85 / 3, 0.85 * 2 / 3])
    np.testing.assert_allclose(target_level_shares(counts, 1, 0.6, 0.05), [1.0, 0.0, 0.0])
    np.testing.assert_allclose(target_level_shares(counts, 2, 0.6, 0.05), [0.4, 0.6, 0.0])


def test_minimum_share_for_every_unlocked_level():
    rng = np.random.default_rng(1)
    for _ in range(50):
        n = rng.integers(2, 11)
        shares = rng.dirichlet(np.full(n, 0.3))
        out = apply_min_share(shares, 0.08)
        assert out.sum() == pytest.approx(1.0)
        assert out.min() >= 0.08 - 1e-12
        big = shares > 0.2
        assert np.all(out[big] <= shares[big] + 1e-12)  # mass only moves from the large shares
    # a level with many old clips does not crowd a small old level out
    counts = np.array([1000, 10, 50])
    shares = target_level_shares(counts, 3, 0.6, 0.05)
    assert shares[1] == pytest.approx(0.05) and shares[2] == pytest.approx(0.6 * 0.95 / (0.6 + 0.4 * 1000 / 1010))
    with pytest.raises(ValueError):
        apply_min_share(np.full(5, 0.2), 0.3)


def test_new_level_ramps_in():
    cfg = ProgressiveConfig(newest_share=0.6, ramp_updates=4, max_iterations_per_level=1, min_level_share=0.05)
    prog = ProgressiveExposure(np.array([1, 2]), cfg)
    assert prog.step() == UNLOCK_BY_ITERATIONS
    np.testing.assert_allclose(prog.level_shares(), [1.0, 0.0])  # nothing jumps at the unlock
    seen = []
    for _ in range(5):
        prog.step()
        seen.append(prog.level_shares())
    np.testing.assert_allclose(seen, [[0.85, 0.15], [0.7, 0.3], [0.55, 0.45], [0.4, 0.6], [0.4, 0.6]])
    np.testing.assert_allclose(ramp_shares([1.0, 0.0], [0.4, 0.6], 2, 4), [0.7, 0.3])
    np.testing.assert_allclose(ramp_shares([1.0, 0.0], [0.4, 0.6], 0, 0), [0.4, 0.6])


def test_unlock_during_a_ramp_starts_from_the_current_shares():
    cfg = ProgressiveConfig(newest_share=0.6, ramp_updates=4, max_iterations_per_level=2, min_level_share=0.05)
    prog = ProgressiveExposure(np.array([1, 2, 3]), cfg)
    prog.step(), prog.step()  # unlock level 2 at iteration 2
    prog.step(), prog.step()  # ramp half way: [0.7, 0.3, 0]; level 3 unlocks at iteration 4
    assert prog.unlocked_level == 3
    np.testing.assert_allclose(prog.level_shares(), [0.7, 0.3, 0.0])
    for _ in range(4):
        prog.step()
    np.testing.assert_allclose(prog.level_shares(), [0.2, 0.2, 0.6])
    assert np.all(prog.level_shares()[:2] >= 0.05)


def test_state_round_trip():
    cfg = ProgressiveConfig(max_iterations_per_level=3, ramp_updates=5)
    prog = ProgressiveExposure(RATINGS, cfg)
    feed(prog, 1, 30, 0.2, 0.05)
    for _ in range(4):
        prog.step()
    state = pickle.loads(pickle.dumps(prog.state_dict()))
    other = ProgressiveExposure(RATINGS, cfg)
    other.load_state_dict(state)
    for name in ("n_unlocked", "iteration", "iterations_at_level", "ramp_progress", "history"):
        assert getattr(other, name) == getattr(prog, name)
    np.testing.assert_array_equal(other.level_shares(), prog.level_shares())
    np.testing.assert_array_equal(other.level_mpjpe, prog.level_mpjpe)
    for _ in range(3):
        assert other.step() == prog.step()
    np.testing.assert_array_equal(other.level_shares(), prog.level_shares())
    with pytest.raises(ValueError):
        ProgressiveExposure(RATINGS[::-1], cfg).load_state_dict(state)


@pytest.mark.parametrize(
    "kwargs",
    [{"mpjpe_threshold": 0.0}, {"max_iterations_per_level": 0}, {"newest_share": 0.0}, {"min_level_share": 0.2},
     {"ramp_updates": -1}, {"start_level": 11}, {"metric_ema_rate": 0.0}],
)
def test_config_validation(kwargs):
    with pytest.raises(ValueError):
        ProgressiveConfig(**kwargs)


def test_ratings_must_be_rated():
    with pytest.raises(ValueError, match="1-10"):
        ProgressiveExposure(np.array([0, 1, 2]))
