from __future__ import annotations

import dataclasses
import functools
import io
import pickle
import time

import gymnasium as gym
import numpy as np
import pytest

from zerowbc_envs.curriculum.adaptive import AdaptiveConfig, tempered_probabilities
from zerowbc_envs.curriculum.progressive import UNLOCK_BY_THRESHOLD, ProgressiveConfig
from zerowbc_envs.curriculum.sampler import CurriculumConfig, CurriculumSampler, EpisodeResults, entropy

NO_RAMP = ProgressiveConfig(ramp_updates=0, max_iterations_per_level=None)


def episodes(clip, mpjpe=0.1, mpjae=0.05, success=True, start_bin=None):
    clip = np.atleast_1d(clip)
    return {"clip": clip, "success": np.broadcast_to(success, clip.shape), "start_bin": start_bin,
            "mpjpe": np.broadcast_to(mpjpe, clip.shape), "mpjae": np.broadcast_to(mpjae, clip.shape)}


class FakeTrackingEnv(gym.Env):
    """Samples its reset clip and start bin from pushed weights with its own RNG; episodes last 3 steps."""

    EPISODE_STEPS = 3

    def __init__(self, n_clips: int = 4, n_bins: int = 1) -> None:
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.weights = np.ones((n_clips, n_bins)) if n_bins > 1 else np.ones(n_clips)
        self.clip = self.bin = self.t = 0

    def set_sampling_weights(self, weights: np.ndarray) -> None:
        self.weights = np.asarray(weights, dtype=np.float64).copy()

    def get_sampling_weights(self) -> np.ndarray:
        return self.weights

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        flat = self.weights.ravel()
        unit = int(self.np_random.choice(flat.size, p=flat / flat.sum()))
        self.clip, self.bin = divmod(unit, self.weights.shape[1]) if self.weights.ndim == 2 else (unit, 0)
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.t += 1
        done = self.t >= self.EPISODE_STEPS
        info = {}
        if done:
            info["motion_episode"] = {
                "clip": self.clip, "start_bin": self.bin, "start_frame": 10 * self.bin, "length": self.t,
                "success": self.clip != 0, "mpjpe": 0.1 * (self.clip + 1), "mpjae": 0.02 * (self.clip + 1),
                "mpjve": 0.3, "mpipe": 0.1, "mpive": 0.2,
            }
        return np.zeros(1, np.float32), 0.0, done and self.clip == 0, done and self.clip != 0, info


class NativeVectorEnv:
    """Stands in for the project's vector env: set_sampling_weights on the vector env itself."""

    def __init__(self) -> None:
        self.weights = None

    def set_sampling_weights(self, weights: np.ndarray) -> None:
        self.weights = weights


# ---------------------------------------------------------------------- composition
def test_composition_is_level_share_times_within_level_adaptive():
    ratings = np.array([1, 1, 1, 2, 2])
    cfg = CurriculumConfig(adaptive=AdaptiveConfig(temperature=0.25, uniform_share=0.2),
                           progressive=ProgressiveConfig(newest_share=0.6, min_level_share=0.05, ramp_updates=0,
                                                         max_iterations_per_level=1))
    s = CurriculumSampler(5, ratings, config=cfg)
    np.testing.assert_allclose(s.probabilities()[3:], 0.0)  # level 2 locked
    s.update([0, 1, 2] * 10, [True, True, False] * 10, mpjpe=[0.05, 0.2, 0.5] * 10, mpjae=0.05)
    assert s.step() is not None and s.unlocked_level == 2
    p = s.probabilities()
    r = s.adaptive.scores()
    np.testing.assert_allclose(p[:3], 0.4 * tempered_probabilities(r[:3], 0.25, 0.2))
    np.testing.assert_allclose(p[3:], 0.6 * tempered_probabilities(r[3:], 0.25, 0.2))
    assert p[:3].sum() == pytest.approx(0.4) and p[3:].sum() == pytest.approx(0.6)
    assert p[:3].min() >= 0.4 * 0.2 / 3  # uniform floor inside each unlocked level
    assert p[0] < p[1] < p[2]


def test_ablations_without_progressive_or_adaptive():
    s = CurriculumSampler(4, config=CurriculumConfig(progressive=None))
    s.update([0, 1], [True, False], mpjpe=[0.05, 0.5], mpjae=0.1)
    np.testing.assert_allclose(s.probabilities(), s.adaptive.probabilities())
    u = CurriculumSampler(4, [1, 1, 2, 2], config=CurriculumConfig(adaptive=None, progressive=NO_RAMP))
    u.update([0, 1], [True, False], mpjpe=[0.05, 0.5], mpjae=0.1)
    np.testing.assert_allclose(u.probabilities(), [0.5, 0.5, 0.0, 0.0])  # "w/o A.S.": uniform in the level
    with pytest.raises(ValueError, match="ratings"):
        CurriculumSampler(4)


def test_binned_weights_and_clip_floor():
    cfg = CurriculumConfig(adaptive=AdaptiveConfig(n_bins=4, min_frames_per_bin=10, uniform_share=0.1), progressive=None)
    s = CurriculumSampler(3, config=cfg, num_frames=[200, 200, 20])
    assert s.adaptive.binned.tolist() == [True, True, False]
    s.update(**episodes([0] * 20, mpjpe=np.tile([0.05, 0.05, 0.05, 0.5], 5), start_bin=np.tile(np.arange(4), 5)))
    w = s.weights()
    assert w.shape == (3, 4) and w.sum() == pytest.approx(1.0)
    assert w[0, 3] > w[0, 0]
    assert s.clip_probabilities().min() >= 0.1 / 3
    clips, bins = s.sample(np.random.default_rng(0), 1000)
    assert clips.max() < 3 and bins.max() < 4 and clips.dtype.kind == "i"


def test_sample_matches_probabilities_and_skips_locked_clips():
    s = CurriculumSampler(6, [1, 1, 1, 2, 2, 3], config=CurriculumConfig(progressive=NO_RAMP))
    s.update(**episodes([0, 1, 2] * 10, mpjpe=[0.05, 0.2, 0.5] * 10))
    rng = np.random.default_rng(0)
    clips, bins = s.sample(rng, 200_000)
    freq = np.bincount(clips, minlength=6) / len(clips)
    np.testing.assert_allclose(freq, s.probabilities(), atol=4e-3)
    assert freq[3:].sum() == 0.0 and np.all(bins == 0)


def test_cdf_is_rebuilt_only_when_weights_change():
    s = CurriculumSampler(5, config=CurriculumConfig(progressive=None))
    rng = np.random.default_rng(0)
    s.sample(rng)
    cdf = s._cdf
    s.sample(rng, 10)
    assert s._cdf is cdf
    s.update(**episodes([1]))
    assert s._cdf is None
    s.sample(rng)
    assert s._cdf is not cdf


# ---------------------------------------------------------------------- info parsing and env plumbing
def test_ingest_info_single_vector_and_list():
    single = {"motion_episode": {"clip": 2, "start_bin": 0, "start_frame": 5, "length": 100, "success": False,
                                 "mpjpe": 0.3, "mpjae": 0.1, "mpjve": 0.5, "mpipe": 0.2, "mpive": 0.3}}
    r = EpisodeResults.from_info(single)
    assert r.clip.tolist() == [2] and r.success.tolist() == [False]
    assert set(r.metrics) == {"mpjpe", "mpjae", "mpjve", "mpipe", "mpive"}
    vector = {"motion_episode": {"clip": np.array([0, 3, 1]), "_clip": np.array([True, False, True]),
                                 "success": np.array([True, False, False]), "start_bin": np.array([0, 0, 0]),
                                 "mpjpe": np.array([0.1, 0.0, 0.4]), "mpjae": np.array([0.01, 0.0, 0.04])},
              "_motion_episode": np.array([True, False, True])}
    r = EpisodeResults.from_info(vector)
    assert r.clip.tolist() == [0, 1] and r.metric("mpjpe").tolist() == [0.1, 0.4]
    assert len(EpisodeResults.from_info({})) == 0
    assert len(EpisodeResults.from_info({**vector, "_motion_episode": np.zeros(3, bool)})) == 0
    assert len(EpisodeResults.from_info([single, {}, single])) == 2
    s = CurriculumSampler(4, [1, 1, 2, 2])
    assert s.ingest_info(vector) == 2 and s.ingest_info(single) == 1 and s.episodes == 3
    with pytest.raises(KeyError, match="mpjae"):
        s.ingest_info({"motion_episode": {"clip": 1, "success": True, "mpjpe": 0.2}})


def test_ingest_info_reads_only_the_episodes_flagged_done():
    # The env reports the running episode in every info; only those with done=True have ended.
    running = {"clip": 2, "start_bin": 0, "start_frame": 5, "length": 40, "success": True, "mpjpe": 0.3,
               "mpjae": 0.1, "termination": ""}
    assert len(EpisodeResults.from_info({"motion_episode": {**running, "done": False}})) == 0
    ended = EpisodeResults.from_info({"motion_episode": {**running, "done": True, "termination": "clip_end"}})
    assert ended.clip.tolist() == [2] and set(ended.metrics) == {"mpjpe", "mpjae"}  # no "done" metric
    # Sync/async vector infos of such envs: every sub-env has the key (mask all True), the flag tells.
    vector = {"motion_episode": {"clip": np.array([0, 3, 1]), "success": np.array([True, True, False]),
                                 "done": np.array([False, True, True]), "mpjpe": np.array([0.1, 0.2, 0.4])},
              "_motion_episode": np.ones(3, dtype=bool)}
    r = EpisodeResults.from_info(vector)
    assert r.clip.tolist() == [3, 1] and r.success.tolist() == [True, False]
    compact = {"motion_episode": dict(vector["motion_episode"])}  # no mask
    assert EpisodeResults.from_info(compact).clip.tolist() == [3, 1]


def test_push_to_single_native_and_gymnasium_vector_envs():
    s = CurriculumSampler(4, [1, 1, 2, 2])
    wrapped = gym.wrappers.TimeLimit(FakeTrackingEnv(), 100)
    assert s.push_to(wrapped) == "unwrapped.set_sampling_weights"
    np.testing.assert_allclose(wrapped.unwrapped.weights, s.probabilities())
    native = NativeVectorEnv()
    assert s.push_to(native) == "set_sampling_weights"
    np.testing.assert_allclose(native.weights, s.probabilities())
    envs = gym.vector.SyncVectorEnv([lambda: FakeTrackingEnv()] * 2)
    assert s.push_to(envs) == "call"
    for weights in envs.call("get_sampling_weights"):
        np.testing.assert_allclose(weights, s.probabilities())
    with pytest.raises(TypeError):
        s.push_to(object())


@pytest.mark.parametrize(
    ("vector_cls", "autoreset"),
    [(gym.vector.SyncVectorEnv, gym.vector.AutoresetMode.NEXT_STEP),
     (gym.vector.SyncVectorEnv, gym.vector.AutoresetMode.SAME_STEP),
     (gym.vector.AsyncVectorEnv, gym.vector.AutoresetMode.NEXT_STEP)],
)
def test_training_loop_with_gymnasium_vector_env(vector_cls, autoreset):
    n_bins = 2
    cfg = CurriculumConfig(adaptive=AdaptiveConfig(n_bins=n_bins, min_frames_per_bin=1),
                           progressive=ProgressiveConfig(ramp_updates=0, max_iterations_per_level=2))
    s = CurriculumSampler(4, [1, 1, 2, 2], config=cfg)
    envs = vector_cls([functools.partial(FakeTrackingEnv, 4, n_bins)] * 3, autoreset_mode=autoreset)
    try:
        s.push_to(envs)
        envs.reset(seed=0)
        ingested = 0
        for _ in range(3):
            for _ in range(2 * FakeTrackingEnv.EPISODE_STEPS + 1):
                *_, info = envs.step(envs.action_space.sample())
                ingested += s.ingest_info(info)
            s.step()
            s.push_to(envs)
        weights = envs.call("get_sampling_weights")
    finally:
        envs.close()
    # 3 envs x 21 steps of 3-step episodes; next-step autoreset spends one extra step per reset
    steps = 3 * (2 * FakeTrackingEnv.EPISODE_STEPS + 1)
    per_episode = FakeTrackingEnv.EPISODE_STEPS + (autoreset == gym.vector.AutoresetMode.NEXT_STEP)
    assert ingested == 3 * (steps // per_episode) and s.episodes == ingested
    assert s.unlocked_level == 2
    for w in weights:  # the workers hold the latest weights
        np.testing.assert_allclose(w, s.probabilities())
    assert s.adaptive.clips.episodes[:2].sum() > 0


def test_log_stats():
    s = CurriculumSampler(3, [1, 1, 2], config=CurriculumConfig(progressive=NO_RAMP, top_k=2),
                          names=["stand", "wave", "walk"])
    stats = s.log_stats()
    assert stats["curriculum/entropy"] == pytest.approx(np.log(2))  # two unseen clips, equal
    assert stats["curriculum/entropy_max"] == pytest.approx(np.log(2))
    assert stats["curriculum/unlocked_level"] == 1 and stats["curriculum/unlocked_clips"] == 2
    assert stats["curriculum/level_share/1"] == 1.0 and stats["curriculum/level_share/2"] == 0.0
    s.update(**episodes([0] * 10, mpjpe=0.01))
    stats = s.log_stats()
    assert stats["curriculum/top1_clip"] == "wave"  # the unseen clip looks harder
    assert stats["curriculum/top1_prob"] > stats["curriculum/top2_prob"]
    assert stats["curriculum/episodes"] == 10
    assert stats["curriculum/entropy"] == pytest.approx(entropy(s.clip_probabilities()))
    assert set(s.log_stats()) == set(stats)  # stable keys
    assert entropy(np.full(4, 0.25)) == pytest.approx(np.log(4))


# ---------------------------------------------------------------------- state
def _trained_sampler(seed: int = 0) -> CurriculumSampler:
    cfg = CurriculumConfig(adaptive=AdaptiveConfig(n_bins=3, min_frames_per_bin=1),
                           progressive=ProgressiveConfig(max_iterations_per_level=4, ramp_updates=6))
    s = CurriculumSampler(8, [1, 1, 2, 2, 3, 3, 5, 5], config=cfg, names=[f"m{i}" for i in range(8)])
    rng = np.random.default_rng(seed)
    for _ in range(7):
        clips, bins = s.sample(rng, 16)
        s.update(clips, rng.random(16) > 0.3, bins, mpjpe=rng.random(16), mpjae=rng.random(16) * 0.2)
        s.step()
    return s


def test_state_round_trip_pickle_and_torch():
    s = _trained_sampler()
    assert 1 < s.unlocked_level < 5 and 0 < s.progressive.ramp_progress < 6  # mid-ramp
    payload = pickle.dumps({"curriculum": s.state_dict()})
    restored = CurriculumSampler(8, [1, 1, 2, 2, 3, 3, 5, 5], config=s.config, names=s.names)
    restored.load_state_dict(pickle.loads(payload)["curriculum"])
    np.testing.assert_array_equal(restored.probabilities(), s.probabilities())
    for key, value in s.log_stats().items():
        other = restored.log_stats()[key]
        assert other == value or (isinstance(value, float) and np.isnan(value) and np.isnan(other))
    # both continue identically
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    for sampler, rng in ((s, rng_a), (restored, rng_b)):
        for _ in range(5):
            clips, bins = sampler.sample(rng, 8)
            sampler.update(clips, rng.random(8) > 0.5, bins, mpjpe=rng.random(8), mpjae=rng.random(8))
            sampler.step()
    np.testing.assert_array_equal(restored.probabilities(), s.probabilities())
    assert restored.progressive.history == s.progressive.history

    torch = pytest.importorskip("torch")
    buffer = io.BytesIO()
    torch.save({"curriculum": s.state_dict()}, buffer)
    buffer.seek(0)
    again = CurriculumSampler(8, [1, 1, 2, 2, 3, 3, 5, 5], config=s.config, names=s.names)
    from agents.torchrl.checkpoint_io import NUMPY_SAFE_GLOBALS

    with torch.serialization.safe_globals(list(NUMPY_SAFE_GLOBALS)):  # what a checkpoint load allows
        again.load_state_dict(torch.load(buffer, weights_only=True)["curriculum"])
    np.testing.assert_array_equal(again.probabilities(), s.probabilities())


def test_load_state_rejects_other_libraries():
    state = _trained_sampler().state_dict()
    with pytest.raises(ValueError):
        CurriculumSampler(7, [1] * 7).load_state_dict(state)
    with pytest.raises(ValueError):
        CurriculumSampler(8, [1] * 8, config=CurriculumConfig(adaptive=AdaptiveConfig(n_bins=3))).load_state_dict(state)
    with pytest.raises(ValueError):
        CurriculumSampler(8, config=CurriculumConfig(adaptive=AdaptiveConfig(n_bins=3), progressive=None)
                          ).load_state_dict(state)


# ---------------------------------------------------------------------- simulated training
RATINGS_SIM = np.repeat([1, 3, 6], 6)
SLOW_SIM = np.tile([False, False, False, True, True, True], 3)


def simulate_training(adaptive: AdaptiveConfig | None, iterations: int = 300, batch: int = 32, seed: int = 0):
    """A fake learner whose per-clip error falls with practice, at a clip-specific rate.

    Returns the sampler, the episodes spent per clip and the (iteration, level) of each unlock.
    """
    rate = np.where(SLOW_SIM, 0.004, 0.04)  # error decay per episode of practice
    cfg = CurriculumConfig(
        adaptive=adaptive,
        progressive=ProgressiveConfig(mpjpe_threshold=0.25, mpjae_threshold=0.08, min_episodes=50,
                                      max_iterations_per_level=400, ramp_updates=10),
    )
    s = CurriculumSampler(len(RATINGS_SIM), RATINGS_SIM, config=cfg)
    rng = np.random.default_rng(seed)
    practice = np.zeros(len(RATINGS_SIM))
    unlocks = []
    for iteration in range(iterations):
        clips, _ = s.sample(rng, batch)
        np.add.at(practice, clips, 1.0)
        mpjpe = 0.05 + 0.55 * np.exp(-rate[clips] * practice[clips]) + rng.normal(0.0, 0.01, len(clips))
        success = rng.random(len(clips)) > 0.8 * np.clip(mpjpe / 0.6, 0.0, 1.0)
        s.update(clips, success, mpjpe=mpjpe, mpjae=0.3 * mpjpe)
        if s.step() is not None:
            unlocks.append((iteration, s.unlocked_level))
    return s, practice, unlocks


def slow_to_fast(counts: np.ndarray, level: int) -> float:
    members = RATINGS_SIM == level
    return counts[members & SLOW_SIM].sum() / counts[members & ~SLOW_SIM].sum()


def test_simulated_training_spends_samples_on_slow_clips_and_unlocks_in_order():
    s, counts, unlocks = simulate_training(AdaptiveConfig(temperature=0.2, uniform_share=0.1))
    history = s.progressive.history
    assert [h["level"] for h in history] == [3, 6]  # in order
    assert [h["reason"] for h in history] == [UNLOCK_BY_THRESHOLD] * 2
    assert [level for _, level in unlocks] == [3, 6] and unlocks[0][0] < unlocks[1][0]
    for level in (1, 3, 6):
        assert slow_to_fast(counts, level) > 1.5, level
    assert counts.min() > 0  # every clip was still visited (the uniform floor)
    # control: uniform sampling inside the levels ("w/o A.S.") spends about evenly
    _, uniform_counts, _ = simulate_training(None)
    for level in (1, 3, 6):
        assert slow_to_fast(uniform_counts, level) < 1.2, level


# ---------------------------------------------------------------------- cost
def test_sampling_a_reset_is_cheap_with_10000_clips():
    rng = np.random.default_rng(0)
    n = 10_000
    s = CurriculumSampler(n, rng.integers(1, 11, n), config=CurriculumConfig(progressive=None))
    s.update(**episodes(rng.integers(0, n, 20_000), mpjpe=rng.random(20_000)))
    s.sample(rng)  # builds the CDF
    calls = 2_000
    best = np.inf
    for _ in range(3):
        start = time.perf_counter()
        for _ in range(calls):
            s.sample(rng)
        best = min(best, (time.perf_counter() - start) / calls)
    # the acceptance bound is 20 us (benchmarks/curriculum_sampling.py); this leaves room for a loaded CI
    assert best < 60e-6, f"{best * 1e6:.1f} us per reset"


def test_from_clips_uses_labels_then_the_grader():
    builtin = pytest.importorskip("zerowbc_envs.motion.builtin")
    clips = builtin.builtin_clips()
    clips = [dataclasses.replace(clips[0], difficulty=0)] + list(clips[1:])  # one unrated clip
    s = CurriculumSampler.from_clips(clips)
    assert s.names == tuple(c.name for c in clips)
    expected = [1 if i == 0 else c.difficulty for i, c in enumerate(clips)]  # the grader rates standing 1
    assert s.progressive.ratings.tolist() == expected
    assert s.unlocked_level == min(expected)
