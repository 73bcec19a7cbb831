"""The training-process curriculum: progressive exposure × adaptive scheduling, fed by episode results.

Composition. With ``s_ℓ`` the share of level ℓ (:mod:`.progressive`: newest
favoured, minimum shares, ramp) and, inside each unlocked level, the adaptive
distribution over that level's clips (:mod:`.adaptive`),

    P(i)    = s_ℓ(i) · q_i,    q_i = (1 − ε)·softmax_{k ∈ ℓ(i)}(r_k / τ)_i + ε / N_ℓ(i)
    P(i, j) = P(i) · P(j | i)  (start-time bins, when configured)

Locked clips get 0. The uniform exploration floor lives inside each unlocked
level: every unlocked clip keeps at least ``s_ℓ · ε / N_ℓ`` whatever the scores,
and a level's share is exactly ``s_ℓ`` whatever its clips' scores (so the level
shares reported by :meth:`CurriculumSampler.log_stats` are what is sampled).
With ``progressive=None`` all clips form one level with share 1 (the paper's
adaptive scheduler alone); with ``adaptive=None`` clips are uniform inside their
level (the paper's "w/o A.S." ablation).

Use in a trainer::

    sampler = CurriculumSampler.from_clips(library.clips)
    sampler.push_to(envs)                     # env samples its resets from these weights
    for iteration in range(n_iterations):
        for step in range(n_steps):
            obs, reward, terminated, truncated, info = envs.step(actions)
            sampler.ingest_info(info)         # picks up info["motion_episode"] at episode ends
        sampler.step()                        # one iteration: unlock checks, ramp
        sampler.push_to(envs)
        logger.log(sampler.log_stats())
    checkpoint["curriculum"] = sampler.state_dict()

The env keeps its own RNG and samples from the pushed weights; :meth:`sample`
is for trainers that sample centrally (and for the benchmark).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from zerowbc_envs.curriculum.adaptive import AdaptiveConfig, AdaptiveScheduler, long_clip_mask, tempered_probabilities
from zerowbc_envs.curriculum.progressive import ProgressiveConfig, ProgressiveExposure

if TYPE_CHECKING:
    from zerowbc_envs.motion.clip import MotionClip

logger = logging.getLogger(__name__)

STATE_FORMAT = "zerowbc.curriculum"
STATE_VERSION = 1
INFO_KEY = "motion_episode"
INFO_MASK_KEY = "_motion_episode"
INFO_DONE_KEY = "done"
FINAL_INFO_KEY = "final_info"
SET_WEIGHTS = "set_sampling_weights"
LOG_PREFIX = "curriculum/"


@dataclass(frozen=True)
class CurriculumConfig:
    """The combined curriculum.

    Attributes:
        adaptive: adaptive scheduling inside each level; ``None`` samples a
            level's clips uniformly (the "w/o A.S." ablation).
        progressive: progressive difficulty exposure; ``None`` exposes every
            clip from the start as one level.
        top_k: how many most-likely clips :meth:`CurriculumSampler.log_stats` reports.
    """

    adaptive: AdaptiveConfig | None = field(default_factory=AdaptiveConfig)
    progressive: ProgressiveConfig | None = field(default_factory=ProgressiveConfig)
    top_k: int = 5

    def __post_init__(self) -> None:
        if self.top_k < 0:
            raise ValueError(f"top_k must be >= 0, got {self.top_k}")

    @property
    def n_bins(self) -> int:
        return 1 if self.adaptive is None else self.adaptive.n_bins


@dataclass(frozen=True)
class EpisodeResults:
    """A batch of finished episodes, batch-first: every array is (E,).

    Attributes:
        clip: index of the clip in the env's motion library.
        success: True unless the episode was terminated by failure.
        start_bin: start-time bin used (0 when unbinned).
        metrics: per-episode means, e.g. ``mpjpe`` (m), ``mpjae`` (rad), ``mpjve``, ``mpipe``, ``mpive``.
    """

    clip: np.ndarray
    success: np.ndarray
    start_bin: np.ndarray
    metrics: Mapping[str, np.ndarray]

    def __len__(self) -> int:
        return len(self.clip)

    def metric(self, key: str) -> np.ndarray:
        try:
            return self.metrics[key]
        except KeyError:
            raise KeyError(f"episode results have no metric {key!r}; they have {sorted(self.metrics)}") from None

    @classmethod
    def from_arrays(
        cls, clip: Any, success: Any, start_bin: Any | None = None, **metrics: Any
    ) -> EpisodeResults:
        clip = np.atleast_1d(np.asarray(clip)).astype(np.int64)
        shape = clip.shape
        success = np.broadcast_to(np.atleast_1d(np.asarray(success)).astype(bool), shape)
        start_bin = np.zeros(shape, np.int64) if start_bin is None else np.atleast_1d(np.asarray(start_bin))
        values = {k: np.broadcast_to(np.atleast_1d(np.asarray(v, dtype=np.float64)), shape) for k, v in metrics.items()}
        return cls(clip, success, np.broadcast_to(start_bin.astype(np.int64), shape), values)

    @classmethod
    def empty(cls) -> EpisodeResults:
        return cls.from_arrays(np.zeros(0, np.int64), np.zeros(0, bool))

    @classmethod
    def concatenate(cls, batches: Sequence[EpisodeResults]) -> EpisodeResults:
        batches = [b for b in batches if len(b)]
        if not batches:
            return cls.empty()
        keys = set.intersection(*(set(b.metrics) for b in batches))
        return cls(
            np.concatenate([b.clip for b in batches]),
            np.concatenate([b.success for b in batches]),
            np.concatenate([b.start_bin for b in batches]),
            {k: np.concatenate([b.metrics[k] for b in batches]) for k in sorted(keys)},
        )

    @classmethod
    def from_info(cls, info: Mapping[str, Any] | Sequence[Mapping[str, Any]]) -> EpisodeResults:
        """Episodes in an env ``info``; empty when no episode ended.

        Accepts a single env's info (``info["motion_episode"]`` a dict of
        scalars), a Gymnasium vector env's info (arrays with the boolean mask
        ``info["_motion_episode"]`` per sub-env; inner ``_key`` masks are
        ignored), a dict of arrays without a mask (read as a compact batch), or
        a list of per-env info dicts (Stable-Baselines3 VecEnv). Where the
        episode has a ``done`` flag (the env reports the running episode in
        every info), only the episodes it marks are read. Episodes under
        ``info["final_info"]`` (Gymnasium's same-step autoreset) are read too.
        """
        if isinstance(info, (Sequence, np.ndarray)) and not isinstance(info, (str, bytes)):
            return cls.concatenate([cls.from_info(item) for item in info if isinstance(item, Mapping)])
        own = cls._from_own_info(info)
        final = info.get(FINAL_INFO_KEY)
        if final is None:
            return own
        return cls.concatenate([own, cls.from_info(final)])

    @classmethod
    def _from_own_info(cls, info: Mapping[str, Any]) -> EpisodeResults:
        episode = info.get(INFO_KEY)
        if episode is None:
            return cls.empty()
        mask = info.get(INFO_MASK_KEY)
        # The env reports the running episode in every info; its "done" flag marks the ended ones
        # (infos without the flag hold ended episodes only).
        done = episode.get(INFO_DONE_KEY)
        if mask is not None:
            mask = np.asarray(mask, dtype=bool)
            if done is not None:
                mask = mask & np.asarray(done, dtype=bool)
            if not mask.any():
                return cls.empty()
            values = {k: np.asarray(v)[mask] for k, v in episode.items() if not k.startswith("_")}
        else:
            values = {k: np.atleast_1d(np.asarray(v)) for k, v in episode.items() if not k.startswith("_")}
            if done is not None:
                ended = np.atleast_1d(np.asarray(done, dtype=bool))
                if not ended.any():
                    return cls.empty()
                values = {k: v[ended] for k, v in values.items()}
        values.pop(INFO_DONE_KEY, None)
        if "clip" not in values or "success" not in values:
            raise KeyError(f"info[{INFO_KEY!r}] needs 'clip' and 'success', it has {sorted(values)}")
        clip, success, start_bin = values.pop("clip"), values.pop("success"), values.pop("start_bin", None)
        metrics = {k: v for k, v in values.items() if np.issubdtype(v.dtype, np.number) and k not in ("start_frame", "length")}
        return cls.from_arrays(clip, success, start_bin, **metrics)


def entropy(p: np.ndarray) -> float:
    """Shannon entropy in nats of a normalized distribution (0·log 0 = 0)."""
    p = np.asarray(p, dtype=np.float64).ravel()
    nz = p[p > 0]
    return float(-np.sum(nz * np.log(nz)))


class CurriculumSampler:
    """Progressive exposure and adaptive scheduling over a motion library of ``n_clips`` clips.

    Args:
        n_clips: size of the env's motion library (clip ids are its indices).
        ratings: (N,) difficulty ratings 1–10; required with progressive exposure.
        config: see :class:`CurriculumConfig`.
        names: (N,) clip names for :meth:`log_stats`.
        num_frames: (N,) clip lengths; with start-time bins, only clips of at least
            ``n_bins · min_frames_per_bin`` frames are binned (all when ``None``).
    """

    def __init__(
        self,
        n_clips: int,
        ratings: Sequence[int] | np.ndarray | None = None,
        *,
        config: CurriculumConfig | None = None,
        names: Sequence[str] | None = None,
        num_frames: Sequence[int] | np.ndarray | None = None,
    ) -> None:
        self.config = cfg = config or CurriculumConfig()
        self.n_clips = int(n_clips)
        if self.n_clips < 1:
            raise ValueError(f"n_clips must be >= 1, got {n_clips}")
        self.n_bins = cfg.n_bins
        self.names = tuple(str(n) for n in names) if names is not None else tuple(f"clip{i}" for i in range(self.n_clips))
        if len(self.names) != self.n_clips:
            raise ValueError(f"{len(self.names)} names for {self.n_clips} clips")

        self.adaptive: AdaptiveScheduler | None = None
        if cfg.adaptive is not None:
            binned = None
            if num_frames is not None:
                num_frames = np.asarray(num_frames)
                if num_frames.shape != (self.n_clips,):
                    raise ValueError(f"num_frames has shape {num_frames.shape}, expected ({self.n_clips},)")
                binned = long_clip_mask(num_frames, cfg.adaptive.n_bins, cfg.adaptive.min_frames_per_bin)
            self.adaptive = AdaptiveScheduler(self.n_clips, cfg.adaptive, binned=binned)

        self.progressive: ProgressiveExposure | None = None
        if cfg.progressive is not None:
            if ratings is None:
                raise ValueError("progressive exposure needs clip ratings: pass ratings=, use from_clips(), "
                                 "or set CurriculumConfig(progressive=None)")
            ratings = np.asarray(ratings)
            if ratings.shape != (self.n_clips,):
                raise ValueError(f"ratings has shape {ratings.shape}, expected ({self.n_clips},)")
            self.progressive = ProgressiveExposure(ratings, cfg.progressive)
            level_of = self.progressive.level_of
        else:
            level_of = np.zeros(self.n_clips, dtype=np.int64)
        self._members = [np.flatnonzero(level_of == lv) for lv in range(int(level_of.max()) + 1)]
        self.episodes = 0
        self.iteration = 0
        self._probs: np.ndarray | None = None
        self._cdf: np.ndarray | None = None

    @classmethod
    def from_clips(cls, clips: Sequence[MotionClip], config: CurriculumConfig | None = None) -> CurriculumSampler:
        """Ratings from each clip's label, else the kinematic grader; names and lengths from the clips."""
        from zerowbc_envs.motion.difficulty import rating_for

        config = config or CurriculumConfig()
        ratings = [rating_for(c) for c in clips] if config.progressive is not None else None
        return cls(
            len(clips), ratings, config=config,
            names=[c.name or f"clip{i}" for i, c in enumerate(clips)],
            num_frames=[c.num_frames for c in clips],
        )

    # ------------------------------------------------------------------ feeding
    def update(self, clip: Any, success: Any, start_bin: Any | None = None, **metrics: Any) -> int:
        """Fold a batch of finished episodes (E,) in: ``mpjpe`` and ``mpjae`` (and the adaptive
        ``error_key``) are needed as keyword metrics. Returns E."""
        return self.ingest(EpisodeResults.from_arrays(clip, success, start_bin, **metrics))

    def ingest(self, results: EpisodeResults) -> int:
        if len(results) == 0:
            return 0
        if results.clip.min() < 0 or results.clip.max() >= self.n_clips:
            raise IndexError(f"clip ids must be in [0, {self.n_clips}), got {results.clip.min()}..{results.clip.max()}")
        if self.adaptive is not None:
            bins = results.start_bin if self.n_bins > 1 else None
            self.adaptive.update(results.clip, results.metric(self.adaptive.config.error_key), results.success, bins)
        if self.progressive is not None:
            self.progressive.update(results.clip, results.metric("mpjpe"), results.metric("mpjae"))
        self.episodes += len(results)
        self._invalidate()
        return len(results)

    def ingest_info(self, info: Mapping[str, Any] | Sequence[Mapping[str, Any]]) -> int:
        """Fold in the episodes that ended in this step's ``info`` (single env, vector env, or list). Returns how many."""
        return self.ingest(EpisodeResults.from_info(info))

    def step(self) -> str | None:
        """One training iteration: progressive unlock check and ramp. Returns the unlock reason, or None."""
        self.iteration += 1
        reason = self.progressive.step() if self.progressive is not None else None
        if self.progressive is not None:
            self._invalidate()  # the ramp moves the level shares
        return reason

    # ------------------------------------------------------------------ distribution
    def _invalidate(self) -> None:
        self._probs = None
        self._cdf = None

    def _compute(self) -> np.ndarray:
        if self.progressive is not None:
            shares = self.progressive.level_shares()
        else:
            shares = np.ones(1)
        scores = self.adaptive.scores() if self.adaptive is not None else None
        p = np.zeros(self.n_clips)
        for level, members in enumerate(self._members):
            if shares[level] <= 0.0 or len(members) == 0:
                continue
            if scores is None:
                within = np.full(len(members), 1.0 / len(members))
            else:
                cfg = self.adaptive.config
                within = tempered_probabilities(scores[members], cfg.temperature, cfg.uniform_share)
            p[members] = shares[level] * within
        if self.n_bins > 1:
            p = p[:, None] * self.adaptive.bin_probabilities()
        return p

    def probabilities(self) -> np.ndarray:
        """(N,) or (N, K) sampling distribution (sums to 1, 0 for locked clips); read-only, cached."""
        if self._probs is None:
            probs = self._compute()
            probs.flags.writeable = False
            self._probs = probs
        return self._probs

    def weights(self) -> np.ndarray:
        """The array to push to the env: a writable copy of :meth:`probabilities`."""
        return np.array(self.probabilities(), dtype=np.float64, copy=True)

    def clip_probabilities(self) -> np.ndarray:
        """(N,) per-clip probability (bins summed)."""
        p = self.probabilities()
        return p if p.ndim == 1 else p.sum(axis=1)

    def sample(self, rng: np.random.Generator, n: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """Draw ``n`` (clip, start_bin) pairs: (n,) int arrays.

        Inverse-CDF lookup in a cumulative array built once per change of the
        weights, so a draw costs one ``searchsorted`` (O(log(N·K))).
        """
        cdf = self._cdf
        if cdf is None:
            cdf = self._cdf = np.cumsum(self.probabilities().ravel())
        flat = cdf.searchsorted(rng.random(n) * cdf[-1], side="right")
        np.minimum(flat, cdf.size - 1, out=flat)  # guards u·total rounding onto the last edge
        if self.n_bins == 1:
            return flat, np.zeros_like(flat)
        return np.divmod(flat, self.n_bins)

    def push_to(self, env: Any) -> str:
        """Send the weights to an env; returns the route taken.

        Order: a ``set_sampling_weights`` method on ``env`` itself (the project's
        vector env, or an unwrapped env), then on ``env.unwrapped`` (a wrapped
        single env, or a wrapped native vector env), then Gymnasium's
        ``call("set_sampling_weights", w)`` on ``env`` or ``env.unwrapped``
        (Sync/AsyncVectorEnv; the array is sent to every worker).
        """
        weights = self.weights()
        unwrapped = getattr(env, "unwrapped", None)
        if callable(getattr(env, SET_WEIGHTS, None)):
            getattr(env, SET_WEIGHTS)(weights)
            return SET_WEIGHTS
        if unwrapped is not None and callable(getattr(unwrapped, SET_WEIGHTS, None)):
            getattr(unwrapped, SET_WEIGHTS)(weights)
            return f"unwrapped.{SET_WEIGHTS}"
        for target, route in ((env, "call"), (unwrapped, "unwrapped.call")):
            if target is not None and callable(getattr(target, "call", None)):
                target.call(SET_WEIGHTS, weights)
                return route
        raise TypeError(f"{type(env).__name__} has no {SET_WEIGHTS}() (directly, via .unwrapped, or via .call())")

    # ------------------------------------------------------------------ logging
    @property
    def unlocked_level(self) -> int | None:
        return self.progressive.unlocked_level if self.progressive is not None else None

    def log_stats(self) -> dict[str, float | int | str]:
        """A flat dict for the trainer's logger; keys are stable across iterations.

        Scalars: ``entropy`` (nats, over clips, bins summed), ``entropy_max``
        (log of the number of clips with non-zero probability), ``effective_clips``
        (exp entropy), ``episodes``, ``unlocked_level``, ``unlocked_clips``,
        ``level_share/<rating>`` for every rating present, ``level_mpjpe`` /
        ``level_mpjae`` of the highest unlocked level, ``mean_score`` (mean r of
        the unlocked clips). The top-k clips by probability: ``top<k>_prob``
        (float) and ``top<k>_clip`` (the clip's name, a str).
        """
        p = self.clip_probabilities()
        h = entropy(p)
        n_active = int(np.count_nonzero(p))
        stats: dict[str, float | int | str] = {
            "entropy": h,
            "entropy_max": float(np.log(n_active)) if n_active else 0.0,
            "effective_clips": float(np.exp(h)),
            "episodes": self.episodes,
            "iteration": self.iteration,
        }
        if self.progressive is not None:
            prog = self.progressive
            top = prog.n_unlocked - 1
            stats["unlocked_level"] = prog.unlocked_level
            stats["unlocked_clips"] = int(prog.unlocked_clips().sum())
            for rating, share in zip(prog.levels, prog.level_shares(), strict=True):
                stats[f"level_share/{int(rating)}"] = float(share)
            stats["level_mpjpe"] = float(prog.level_mpjpe[top])
            stats["level_mpjae"] = float(prog.level_mpjae[top])
        if self.adaptive is not None:
            active = p > 0
            stats["mean_score"] = float(self.adaptive.scores()[active].mean()) if active.any() else float("nan")
        k = min(self.config.top_k, self.n_clips)
        order = np.argsort(-p, kind="stable")[:k]
        for rank, i in enumerate(order, start=1):
            stats[f"top{rank}_clip"] = self.names[i]
            stats[f"top{rank}_prob"] = float(p[i])
        return {LOG_PREFIX + key: value for key, value in stats.items()}

    # ------------------------------------------------------------------ state
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to resume: plain Python and numpy, picklable (``torch.save`` works;
        a weights-only ``torch.load`` needs numpy's array globals allowlisted)."""
        return {
            "format": STATE_FORMAT,
            "version": STATE_VERSION,
            "n_clips": self.n_clips,
            "n_bins": self.n_bins,
            "names": list(self.names),
            "config": asdict(self.config),
            "episodes": self.episodes,
            "iteration": self.iteration,
            "adaptive": self.adaptive.state_dict() if self.adaptive is not None else None,
            "progressive": self.progressive.state_dict() if self.progressive is not None else None,
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        if state.get("format") != STATE_FORMAT or int(state.get("version", -1)) != STATE_VERSION:
            raise ValueError(f"not a curriculum state (format {state.get('format')!r}, version {state.get('version')})")
        if int(state["n_clips"]) != self.n_clips or int(state["n_bins"]) != self.n_bins:
            raise ValueError(f"state is for {state['n_clips']} clips x {state['n_bins']} bins, "
                             f"this sampler has {self.n_clips} x {self.n_bins}")
        if list(state["names"]) != list(self.names):
            logger.warning("restoring curriculum state saved for clips with different names")
        for key, part in (("adaptive", self.adaptive), ("progressive", self.progressive)):
            if (state[key] is None) != (part is None):
                raise ValueError(f"state {'has' if state[key] is not None else 'lacks'} {key} statistics, "
                                 f"this sampler {'lacks' if part is None else 'has'} them")
            if part is not None:
                part.load_state_dict(state[key])
        self.episodes = int(state["episodes"])
        self.iteration = int(state["iteration"])
        self._invalidate()
