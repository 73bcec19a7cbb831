"""Progressive difficulty exposure: unlock difficulty levels one at a time.

The paper ("Progressive Difficulty Exposure") groups clips by their 1–10
difficulty rating. Training starts with the lowest level present; with
``l_max`` the highest unlocked level, the next level unlocks when

    MPJPE_{l_max} < θ_pos  and  MPJAE_{l_max} < θ_ang

or after a fixed number of iterations at ``l_max``. Inside the unlocked set the
newest level is favoured, every unlocked level keeps a minimum share, and a
newly unlocked level ramps in gradually.

As implemented here:

- A *level* is one distinct rating present in the library (ratings that no clip
  has are skipped). The per-level MPJPE and MPJAE are EMAs over the episodes of
  that level's clips; the threshold test needs ``min_episodes`` episodes of the
  highest level (evidence, not one lucky episode).
- An *iteration* is one call to :meth:`ProgressiveExposure.step`, made by the
  trainer once per training iteration. Unlock checks and the ramp advance there.
- Target shares with ``n`` levels unlocked: the newest gets ``newest_share``,
  the older ones split the rest in proportion to their clip counts (an old clip
  is as likely as any other old clip), then every level is raised to at least
  ``min_level_share`` with the excess taken proportionally from the others
  (:func:`apply_min_share`). One level unlocked: share 1.
- Ramp: at an unlock the current shares are frozen as ``ramp_from`` (the new
  level at 0) and the shares move linearly to the new targets over
  ``ramp_updates`` iterations, ``s = (1 − ρ)·ramp_from + ρ·target`` with
  ``ρ = min(1, iterations since unlock / ramp_updates)``. Both ends sum to 1, so
  every intermediate does, and old levels never drop below their minimum.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from zerowbc_envs.curriculum.adaptive import ema_batch_update

logger = logging.getLogger(__name__)

MIN_RATING = 1
MAX_RATING = 10
UNLOCK_BY_THRESHOLD = "threshold"
UNLOCK_BY_ITERATIONS = "iterations"


@dataclass(frozen=True)
class ProgressiveConfig:
    """Parameters of progressive difficulty exposure.

    Attributes:
        mpjpe_threshold: ``θ_pos`` (m). The paper's final world-frame MPJPE on
            HumanML3D is 0.26 m; 0.30 m leaves headroom for mid-training.
        mpjae_threshold: ``θ_ang`` (rad). The paper's final MPJAE is 0.07 rad.
        max_iterations_per_level: unlock the next level after this many
            iterations at the current highest level whatever the metrics;
            ``None`` unlocks by threshold only.
        min_episodes: episodes of the highest level needed before the threshold
            test may unlock.
        metric_ema_rate: EMA rate per episode of the level MPJPE / MPJAE.
        newest_share: target share of the most recently unlocked level.
        min_level_share: minimum share of every unlocked level (against forgetting).
        ramp_updates: iterations over which a newly unlocked level ramps in;
            0 switches it in at once.
        start_level: rating to start at (with every lower rating unlocked as
            well); ``None`` starts at the lowest rating present.
    """

    mpjpe_threshold: float = 0.30
    mpjae_threshold: float = 0.10
    max_iterations_per_level: int | None = 2000
    min_episodes: int = 100
    metric_ema_rate: float = 0.05
    newest_share: float = 0.6
    min_level_share: float = 0.05
    ramp_updates: int = 100
    start_level: int | None = None

    def __post_init__(self) -> None:
        if not self.mpjpe_threshold > 0.0 or not self.mpjae_threshold > 0.0:
            raise ValueError(f"thresholds must be > 0, got {self.mpjpe_threshold}, {self.mpjae_threshold}")
        if self.max_iterations_per_level is not None and self.max_iterations_per_level < 1:
            raise ValueError(f"max_iterations_per_level must be >= 1 or None, got {self.max_iterations_per_level}")
        if self.min_episodes < 0:
            raise ValueError(f"min_episodes must be >= 0, got {self.min_episodes}")
        if not 0.0 < self.metric_ema_rate <= 1.0:
            raise ValueError(f"metric_ema_rate must be in (0, 1], got {self.metric_ema_rate}")
        if not 0.0 < self.newest_share <= 1.0:
            raise ValueError(f"newest_share must be in (0, 1], got {self.newest_share}")
        # Ten levels at most, so ten minimum shares must fit in 1.
        if not 0.0 <= self.min_level_share <= 1.0 / (MAX_RATING - MIN_RATING + 1):
            raise ValueError(f"min_level_share must be in [0, 0.1], got {self.min_level_share}")
        if self.ramp_updates < 0:
            raise ValueError(f"ramp_updates must be >= 0, got {self.ramp_updates}")
        if self.start_level is not None and not MIN_RATING <= self.start_level <= MAX_RATING:
            raise ValueError(f"start_level must be a rating 1-10 or None, got {self.start_level}")


# ---------------------------------------------------------------------- formulas
def apply_min_share(shares: np.ndarray, min_share: float) -> np.ndarray:
    """Raise every share to at least ``min_share``, taking the excess proportionally from the others.

    ``shares`` sums to 1 and ``len(shares)·min_share <= 1``. Water-filling: levels
    pinned at the minimum stay pinned, the rest are rescaled to the remaining
    mass, repeated until no free level falls below the minimum.
    """
    shares = np.asarray(shares, dtype=np.float64)
    n = len(shares)
    if n * min_share > 1.0 + 1e-12:
        raise ValueError(f"{n} levels cannot each keep a share of {min_share}")
    pinned = np.zeros(n, dtype=bool)
    out = shares.copy()
    for _ in range(n):
        low = ~pinned & (out < min_share)
        if not low.any():
            break
        pinned |= low
        free_mass = 1.0 - min_share * pinned.sum()
        free_total = shares[~pinned].sum()
        out = np.where(pinned, min_share, shares * (free_mass / free_total if free_total > 0 else 0.0))
    return out


def target_level_shares(clip_counts: np.ndarray, n_unlocked: int, newest_share: float, min_share: float) -> np.ndarray:
    """(L,) target shares with the first ``n_unlocked`` levels unlocked (locked levels 0).

    Newest level ``newest_share``; older levels split the rest by clip count; then
    :func:`apply_min_share` over the unlocked levels.
    """
    clip_counts = np.asarray(clip_counts, dtype=np.float64)
    shares = np.zeros(len(clip_counts))
    if n_unlocked == 1:
        shares[0] = 1.0
        return shares
    older = clip_counts[: n_unlocked - 1]
    shares[: n_unlocked - 1] = (1.0 - newest_share) * older / older.sum()
    shares[n_unlocked - 1] = newest_share
    shares[:n_unlocked] = apply_min_share(shares[:n_unlocked], min_share)
    return shares


def ramp_shares(ramp_from: np.ndarray, target: np.ndarray, progress: int, ramp_updates: int) -> np.ndarray:
    """(1 − ρ)·ramp_from + ρ·target with ρ = min(1, progress / ramp_updates)."""
    rho = 1.0 if ramp_updates == 0 else min(1.0, progress / ramp_updates)
    return (1.0 - rho) * np.asarray(ramp_from) + rho * np.asarray(target)


class ProgressiveExposure:
    """Which levels are unlocked, the per-level shares, and the unlock rule.

    Args:
        ratings: (N,) int ratings 1–10 of the clips (see
            :func:`zerowbc_envs.motion.difficulty.rating_for`).
        config: see :class:`ProgressiveConfig`.
    """

    def __init__(self, ratings: np.ndarray, config: ProgressiveConfig | None = None) -> None:
        self.config = cfg = config or ProgressiveConfig()
        ratings = np.asarray(ratings)
        if ratings.ndim != 1 or ratings.size == 0:
            raise ValueError(f"ratings must be a non-empty (N,) array, got shape {ratings.shape}")
        if not np.all((ratings >= MIN_RATING) & (ratings <= MAX_RATING)) or not np.all(ratings == np.round(ratings)):
            bad = ratings[(ratings < MIN_RATING) | (ratings > MAX_RATING) | (ratings != np.round(ratings))]
            raise ValueError(f"ratings must be integers 1-10 (rate unrated clips first), got {bad[:5]}")
        self.ratings = ratings.astype(np.int64)
        self.levels, self.level_of = np.unique(self.ratings, return_inverse=True)  # levels: sorted ratings
        self.clip_counts = np.bincount(self.level_of, minlength=self.n_levels)
        if cfg.start_level is None:
            start = 1
        else:
            start = max(1, int(np.searchsorted(self.levels, cfg.start_level, side="right")))
        self.n_unlocked = start
        self.iteration = 0
        self.iterations_at_level = 0
        self.level_mpjpe = np.full(self.n_levels, np.nan)
        self.level_mpjae = np.full(self.n_levels, np.nan)
        self.level_episodes = np.zeros(self.n_levels, dtype=np.int64)
        self.ramp_from = self.target_shares()
        self.ramp_progress = cfg.ramp_updates  # the starting set is in at once
        self.history: list[dict[str, Any]] = []

    # ------------------------------------------------------------------ properties
    @property
    def n_levels(self) -> int:
        return len(self.levels)

    @property
    def unlocked_level(self) -> int:
        """Rating of the highest unlocked level (``l_max``)."""
        return int(self.levels[self.n_unlocked - 1])

    @property
    def all_unlocked(self) -> bool:
        return self.n_unlocked == self.n_levels

    def unlocked_clips(self) -> np.ndarray:
        """(N,) bool."""
        return self.level_of < self.n_unlocked

    def target_shares(self) -> np.ndarray:
        cfg = self.config
        return target_level_shares(self.clip_counts, self.n_unlocked, cfg.newest_share, cfg.min_level_share)

    def level_shares(self) -> np.ndarray:
        """(L,) current probability share of each level (ramp included); 0 for locked levels."""
        return ramp_shares(self.ramp_from, self.target_shares(), self.ramp_progress, self.config.ramp_updates)

    # ------------------------------------------------------------------ updates
    def update(self, clip: np.ndarray, mpjpe: np.ndarray, mpjae: np.ndarray) -> None:
        """Fold a batch of finished episodes (E,) into the per-level MPJPE / MPJAE EMAs."""
        clip = np.atleast_1d(np.asarray(clip, dtype=np.int64))
        if clip.size == 0:
            return
        level = self.level_of[clip]
        rate = self.config.metric_ema_rate
        seen = self.level_episodes > 0
        self.level_mpjpe = ema_batch_update(self.level_mpjpe, seen, level, np.broadcast_to(mpjpe, clip.shape), rate)
        self.level_mpjae = ema_batch_update(self.level_mpjae, seen, level, np.broadcast_to(mpjae, clip.shape), rate)
        self.level_episodes += np.bincount(level, minlength=self.n_levels)

    def ready_by_threshold(self) -> bool:
        cfg = self.config
        top = self.n_unlocked - 1
        return bool(
            self.level_episodes[top] >= cfg.min_episodes
            and self.level_mpjpe[top] < cfg.mpjpe_threshold
            and self.level_mpjae[top] < cfg.mpjae_threshold
        )

    def step(self) -> str | None:
        """Advance one training iteration; unlock the next level if due. Returns the reason, or None."""
        cfg = self.config
        self.iteration += 1
        self.iterations_at_level += 1
        self.ramp_progress += 1
        if self.all_unlocked:
            return None
        if self.ready_by_threshold():
            reason = UNLOCK_BY_THRESHOLD
        elif cfg.max_iterations_per_level is not None and self.iterations_at_level >= cfg.max_iterations_per_level:
            reason = UNLOCK_BY_ITERATIONS
        else:
            return None
        self.unlock(reason)
        return reason

    def unlock(self, reason: str = "manual") -> None:
        """Unlock the next level now (no-op when all are unlocked)."""
        if self.all_unlocked:
            return
        top = self.n_unlocked - 1
        self.ramp_from = self.level_shares()
        self.n_unlocked += 1
        self.iterations_at_level = 0
        self.ramp_progress = 0
        self.history.append({
            "iteration": self.iteration, "level": self.unlocked_level, "reason": reason,
            "mpjpe": float(self.level_mpjpe[top]), "mpjae": float(self.level_mpjae[top]),
        })
        logger.info("unlocked difficulty level %d at iteration %d (%s)", self.unlocked_level, self.iteration, reason)

    # ------------------------------------------------------------------ state
    def state_dict(self) -> dict[str, Any]:
        return {
            "config": asdict(self.config),
            "ratings": self.ratings.copy(),
            "n_unlocked": self.n_unlocked,
            "iteration": self.iteration,
            "iterations_at_level": self.iterations_at_level,
            "level_mpjpe": self.level_mpjpe.copy(),
            "level_mpjae": self.level_mpjae.copy(),
            "level_episodes": self.level_episodes.copy(),
            "ramp_from": self.ramp_from.copy(),
            "ramp_progress": self.ramp_progress,
            "history": [dict(h) for h in self.history],
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        ratings = np.asarray(state["ratings"])
        if ratings.shape != self.ratings.shape or not np.array_equal(ratings, self.ratings):
            raise ValueError("progressive state was saved for a library with different clip ratings")
        if state.get("config") != asdict(self.config):
            logger.warning("restoring progressive state saved with a different config: %s", state.get("config"))
        self.n_unlocked = int(state["n_unlocked"])
        self.iteration = int(state["iteration"])
        self.iterations_at_level = int(state["iterations_at_level"])
        self.level_mpjpe = np.asarray(state["level_mpjpe"], dtype=np.float64).copy()
        self.level_mpjae = np.asarray(state["level_mpjae"], dtype=np.float64).copy()
        self.level_episodes = np.asarray(state["level_episodes"], dtype=np.int64).copy()
        self.ramp_from = np.asarray(state["ramp_from"], dtype=np.float64).copy()
        self.ramp_progress = int(state["ramp_progress"])
        self.history = [dict(h) for h in state["history"]]
