"""Adaptive motion scheduling: sample clips in proportion to how badly they are tracked.

The paper ("Adaptive Motion Scheduling") keeps, per motion clip ``i``, an EMA of
the tracking error ``E_i`` and EMA success/failure statistics giving a success
probability ``p̂_i``, and scores the clip with

    r_i = (1 − w)·clip(E_i / c, 0, 1) + w·(1 − p̂_i)

Sampling probabilities are a temperature-scaled softmax mixed with a uniform
share *after* normalization (REFERENCES.md: adding the uniform term before
normalizing makes it fade as the library grows):

    p_i = (1 − ε)·softmax(r / τ)_i + ε / N

so every clip keeps at least ``ε / N``, whatever ``N``.

Statistics, as implemented here:

- ``E_i`` is a textbook EMA, ``E ← (1 − α)·E + α·e`` per episode. Before a clip
  is seen its error is ``initial_error`` (default ``c``: unseen clips look hard
  and get visited); its first episode replaces that prior.
- Success and failure are decayed counts, ``S ← (1 − α)·S + s`` and
  ``F ← (1 − α)·F + (1 − s)``, and ``p̂ = (S + a)/(S + F + a + b)`` with the
  pseudo-counts ``(a, b) = success_prior`` (a Beta prior: an unseen clip has
  ``p̂ = a/(a + b)``, and one episode never pushes p̂ to 0 or 1).

Start-time bins (optional, ``n_bins > 1``): long clips are split into ``K``
bins of start frames, bin ``j`` covering the fraction ``[j/K, (j+1)/K)``. The
same statistics are kept per (clip, bin); the clip-level distribution above is
unchanged (computed from all episodes of the clip), and inside a binned clip
the start bin is drawn from the same softmax/uniform mix over its bins, so a
long clip's hard part is sampled more than its easy part while every clip
keeps its own ``ε / N`` floor. Clips too short to bin draw their bins uniformly.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class AdaptiveConfig:
    """Parameters of the adaptive scheduler.

    Attributes:
        failure_weight: ``w``, the share of the score given to failures, in [0, 1].
        error_scale: ``c``, the tracking error (episode-mean MPJPE, m) at which a
            clip counts as maximally hard on the error term. 0.5 m is about the
            world-frame MPJPE of the paper's weakest baseline (GMT).
        temperature: ``τ`` of the softmax over scores in [0, 1]. At 0.25 the
            hardest clip is at most e^4 ≈ 55 times as likely as the easiest
            (before the uniform share).
        uniform_share: ``ε``, the probability mass spread uniformly after
            normalization; each clip keeps at least ``ε / N``.
        ema_rate: ``α``, the EMA rate per episode of a clip (effective memory
            about ``1/α`` episodes).
        initial_error: error assumed for a clip never seen; ``None`` means ``c``.
        success_prior: Beta pseudo-counts ``(a, b)`` added to the decayed
            success and failure counts.
        error_key: which episode metric is the tracking error ``e`` (a key of
            the env's ``info["motion_episode"]``).
        n_bins: start-time bins per clip; 1 disables binning.
        min_frames_per_bin: a clip is binned only when it has at least
            ``n_bins · min_frames_per_bin`` frames (50 frames = 1 s at 50 Hz).
    """

    failure_weight: float = 0.5
    error_scale: float = 0.5
    temperature: float = 0.25
    uniform_share: float = 0.1
    ema_rate: float = 0.1
    initial_error: float | None = None
    success_prior: tuple[float, float] = (1.0, 1.0)
    error_key: str = "mpjpe"
    n_bins: int = 1
    min_frames_per_bin: int = 50

    def __post_init__(self) -> None:
        if not 0.0 <= self.failure_weight <= 1.0:
            raise ValueError(f"failure_weight must be in [0, 1], got {self.failure_weight}")
        if not self.error_scale > 0.0:
            raise ValueError(f"error_scale must be > 0, got {self.error_scale}")
        if not self.temperature > 0.0:
            raise ValueError(f"temperature must be > 0, got {self.temperature}")
        if not 0.0 <= self.uniform_share <= 1.0:
            raise ValueError(f"uniform_share must be in [0, 1], got {self.uniform_share}")
        if not 0.0 < self.ema_rate <= 1.0:
            raise ValueError(f"ema_rate must be in (0, 1], got {self.ema_rate}")
        if self.initial_error is not None and self.initial_error < 0.0:
            raise ValueError(f"initial_error must be >= 0, got {self.initial_error}")
        a, b = self.success_prior
        if a < 0.0 or b < 0.0 or a + b <= 0.0:
            raise ValueError(f"success_prior must be two non-negative pseudo-counts with a positive sum, got {self.success_prior}")
        object.__setattr__(self, "success_prior", (float(a), float(b)))
        if self.n_bins < 1:
            raise ValueError(f"n_bins must be >= 1, got {self.n_bins}")
        if self.min_frames_per_bin < 1:
            raise ValueError(f"min_frames_per_bin must be >= 1, got {self.min_frames_per_bin}")

    @property
    def prior_error(self) -> float:
        return self.error_scale if self.initial_error is None else self.initial_error


# ---------------------------------------------------------------------- formulas
def difficulty_score(error: np.ndarray, p_success: np.ndarray, w: float, c: float) -> np.ndarray:
    """r = (1 − w)·clip(E / c, 0, 1) + w·(1 − p̂), elementwise; in [0, 1]."""
    error = np.asarray(error, dtype=np.float64)
    p_success = np.asarray(p_success, dtype=np.float64)
    return (1.0 - w) * np.clip(error / c, 0.0, 1.0) + w * (1.0 - p_success)


def softmax(x: np.ndarray, temperature: float, axis: int = -1) -> np.ndarray:
    """softmax(x / τ) along ``axis``, shifted by the max for stability."""
    z = np.asarray(x, dtype=np.float64) / temperature
    z = z - np.max(z, axis=axis, keepdims=True)
    e = np.exp(z)
    return e / np.sum(e, axis=axis, keepdims=True)


def mix_with_uniform(p: np.ndarray, eps: float, axis: int = -1) -> np.ndarray:
    """(1 − ε)·p + ε/N along ``axis``, for ``p`` already normalized along it.

    Mixing after normalization keeps the floor at exactly ε/N for any N.
    """
    p = np.asarray(p, dtype=np.float64)
    n = p.shape[axis]
    return (1.0 - eps) * p + eps / n


def tempered_probabilities(r: np.ndarray, temperature: float, eps: float, axis: int = -1) -> np.ndarray:
    """p = (1 − ε)·softmax(r / τ) + ε/N along ``axis``."""
    return mix_with_uniform(softmax(r, temperature, axis=axis), eps, axis=axis)


def success_probability(successes: np.ndarray, failures: np.ndarray, prior: tuple[float, float]) -> np.ndarray:
    """p̂ = (S + a) / (S + F + a + b) from decayed counts and Beta pseudo-counts (a, b)."""
    a, b = prior
    return (np.asarray(successes) + a) / (np.asarray(successes) + np.asarray(failures) + a + b)


def _group_sorted(index: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Stable grouping of observations by unit.

    Returns ``order`` (stable sort of the observations), ``units`` (unique unit
    ids), ``group`` (group number of each sorted observation) and ``remaining``
    (how many later observations of the same unit follow each one).
    """
    order = np.argsort(index, kind="stable")
    units, start, counts = np.unique(index[order], return_index=True, return_counts=True)
    group = np.repeat(np.arange(len(units)), counts)
    rank = np.arange(len(order)) - start[group]
    remaining = counts[group] - 1 - rank
    return order, units, group, remaining


def ema_batch_update(
    values: np.ndarray, seen: np.ndarray, index: np.ndarray, obs: np.ndarray, rate: float
) -> np.ndarray:
    """Apply ``v ← (1 − α)·v + α·x`` for each observation, in order, vectorized.

    ``values`` and ``seen`` (bool, has the unit ever been observed) are flat per
    unit; ``index`` and ``obs`` are the batch. The first observation of an unseen
    unit replaces its prior instead of being averaged into it. Equal to the
    sequential loop for repeated units in one batch. Returns the new values.
    """
    index = np.asarray(index, dtype=np.int64)
    obs = np.asarray(obs, dtype=np.float64)
    new = np.array(values, dtype=np.float64, copy=True)
    if index.size == 0:
        return new
    order, units, group, remaining = _group_sorted(index)
    keep = 1.0 - rate
    weight = rate * keep**remaining
    fresh_unit = ~np.asarray(seen, dtype=bool)[units]
    first = np.r_[True, group[1:] != group[:-1]]
    # A fresh unit's first observation takes the full weight the prior would have had.
    weight = np.where(first & fresh_unit[group], keep**remaining, weight)
    counts = np.bincount(group)
    # np.where, not a product: a fresh unit's prior may be NaN ("no value yet").
    prior = np.where(fresh_unit, 0.0, keep**counts * new[units])
    new[units] = prior + np.bincount(group, weights=weight * obs[order])
    return new


def decayed_sum_batch_update(values: np.ndarray, index: np.ndarray, obs: np.ndarray, decay: float) -> np.ndarray:
    """Apply ``v ← decay·v + x`` for each observation, in order, vectorized. Returns the new values."""
    index = np.asarray(index, dtype=np.int64)
    obs = np.asarray(obs, dtype=np.float64)
    new = np.array(values, dtype=np.float64, copy=True)
    if index.size == 0:
        return new
    order, units, group, remaining = _group_sorted(index)
    counts = np.bincount(group)
    new[units] = decay**counts * new[units] + np.bincount(group, weights=decay**remaining * obs[order])
    return new


def long_clip_mask(num_frames: np.ndarray, n_bins: int, min_frames_per_bin: int) -> np.ndarray:
    """(N,) bool: clips long enough for ``n_bins`` start-time bins."""
    return np.asarray(num_frames) >= n_bins * min_frames_per_bin


class _UnitStats:
    """EMA error and decayed success/failure counts for a flat array of units."""

    _FIELDS = ("error", "successes", "failures", "episodes")

    def __init__(self, n_units: int, config: AdaptiveConfig) -> None:
        self.config = config
        self.error = np.full(n_units, config.prior_error)
        self.successes = np.zeros(n_units)
        self.failures = np.zeros(n_units)
        self.episodes = np.zeros(n_units, dtype=np.int64)  # plain count, for logs and "seen"

    def update(self, unit: np.ndarray, error: np.ndarray, success: np.ndarray) -> None:
        rate = self.config.ema_rate
        self.error = ema_batch_update(self.error, self.episodes > 0, unit, error, rate)
        success = np.asarray(success, dtype=np.float64)
        self.successes = decayed_sum_batch_update(self.successes, unit, success, 1.0 - rate)
        self.failures = decayed_sum_batch_update(self.failures, unit, 1.0 - success, 1.0 - rate)
        self.episodes += np.bincount(unit, minlength=len(self.episodes))

    def p_success(self) -> np.ndarray:
        return success_probability(self.successes, self.failures, self.config.success_prior)

    def scores(self) -> np.ndarray:
        return difficulty_score(self.error, self.p_success(), self.config.failure_weight, self.config.error_scale)

    def state_dict(self) -> dict[str, np.ndarray]:
        return {key: getattr(self, key).copy() for key in self._FIELDS}

    def load_state_dict(self, state: dict[str, np.ndarray], shape: tuple[int, ...]) -> None:
        for key in self._FIELDS:
            value = np.asarray(state[key])
            if value.shape != shape:
                raise ValueError(f"adaptive state {key!r} has shape {value.shape}, expected {shape}")
            setattr(self, key, value.astype(getattr(self, key).dtype).reshape(-1))


class AdaptiveScheduler:
    """Per-clip (and per start-bin) difficulty statistics and the sampling distribution they give.

    Args:
        n_clips: size of the motion library ``N``.
        config: see :class:`AdaptiveConfig`.
        binned: (N,) bool, which clips use start-time bins (only with
            ``config.n_bins > 1``); ``None`` bins every clip. See :func:`long_clip_mask`.

    Feed it episodes with :meth:`update`; read :meth:`probabilities`.
    """

    def __init__(self, n_clips: int, config: AdaptiveConfig | None = None, binned: np.ndarray | None = None) -> None:
        if n_clips < 1:
            raise ValueError(f"n_clips must be >= 1, got {n_clips}")
        self.config = config or AdaptiveConfig()
        self.n_clips = int(n_clips)
        self.n_bins = self.config.n_bins
        if binned is None:
            binned = np.full(self.n_clips, self.n_bins > 1)
        self.binned = np.asarray(binned, dtype=bool) & (self.n_bins > 1)
        if self.binned.shape != (self.n_clips,):
            raise ValueError(f"binned has shape {self.binned.shape}, expected ({self.n_clips},)")
        self.clips = _UnitStats(self.n_clips, self.config)
        self.bins = _UnitStats(self.n_clips * self.n_bins, self.config)

    # ------------------------------------------------------------------ updates
    def update(
        self, clip: np.ndarray, error: np.ndarray, success: np.ndarray, start_bin: np.ndarray | None = None
    ) -> None:
        """Fold a batch of finished episodes (E,) into the statistics, in batch order."""
        clip = np.atleast_1d(np.asarray(clip, dtype=np.int64))
        error = np.broadcast_to(np.asarray(error, dtype=np.float64), clip.shape)
        success = np.broadcast_to(np.asarray(success, dtype=np.float64), clip.shape)
        if clip.size == 0:
            return
        if clip.min() < 0 or clip.max() >= self.n_clips:
            raise IndexError(f"clip ids must be in [0, {self.n_clips}), got {clip.min()}..{clip.max()}")
        self.clips.update(clip, error, success)
        if self.n_bins > 1 and start_bin is not None:
            start_bin = np.broadcast_to(np.asarray(start_bin, dtype=np.int64), clip.shape)
            if start_bin.min() < 0 or start_bin.max() >= self.n_bins:
                raise IndexError(f"start bins must be in [0, {self.n_bins}), got {start_bin.min()}..{start_bin.max()}")
            self.bins.update(clip * self.n_bins + start_bin, error, success)

    # ------------------------------------------------------------------ reading
    @property
    def error(self) -> np.ndarray:
        """(N,) EMA tracking error E_i."""
        return self.clips.error

    def success_probability(self) -> np.ndarray:
        """(N,) estimated success probability p̂_i."""
        return self.clips.p_success()

    def scores(self) -> np.ndarray:
        """(N,) difficulty r_i in [0, 1]."""
        return self.clips.scores()

    def bin_scores(self) -> np.ndarray:
        """(N, K) difficulty of each start-time bin."""
        return self.bins.scores().reshape(self.n_clips, self.n_bins)

    def clip_probabilities(self, subset: np.ndarray | None = None) -> np.ndarray:
        """(N,) p_i = (1 − ε)·softmax(r/τ)_i + ε/|S| over the clips in ``subset`` (bool (N,), default all); 0 outside."""
        cfg = self.config
        r = self.scores()
        if subset is None:
            return tempered_probabilities(r, cfg.temperature, cfg.uniform_share)
        subset = np.asarray(subset, dtype=bool)
        p = np.zeros(self.n_clips)
        if subset.any():
            p[subset] = tempered_probabilities(r[subset], cfg.temperature, cfg.uniform_share)
        return p

    def bin_probabilities(self) -> np.ndarray:
        """(N, K) P(bin | clip), rows summing to 1; uniform rows for unbinned clips."""
        cfg = self.config
        conditional = np.full((self.n_clips, self.n_bins), 1.0 / self.n_bins)
        if self.binned.any():
            conditional[self.binned] = tempered_probabilities(
                self.bin_scores()[self.binned], cfg.temperature, cfg.uniform_share, axis=-1
            )
        return conditional

    def probabilities(self, subset: np.ndarray | None = None) -> np.ndarray:
        """The distribution to push: (N,) when unbinned, else the joint (N, K) = p_i · P(j | i)."""
        p = self.clip_probabilities(subset)
        if self.n_bins == 1:
            return p
        return p[:, None] * self.bin_probabilities()

    # ------------------------------------------------------------------ state
    def state_dict(self) -> dict[str, Any]:
        return {
            "config": asdict(self.config),
            "n_clips": self.n_clips,
            "n_bins": self.n_bins,
            "binned": self.binned.copy(),
            "clips": self.clips.state_dict(),
            "bins": self.bins.state_dict(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if int(state["n_clips"]) != self.n_clips or int(state["n_bins"]) != self.n_bins:
            raise ValueError(
                f"adaptive state is for {state['n_clips']} clips x {state['n_bins']} bins, "
                f"this scheduler has {self.n_clips} x {self.n_bins}"
            )
        if state.get("config") != asdict(self.config):
            logger.warning("restoring adaptive statistics saved with a different config: %s", state.get("config"))
        self.binned = np.asarray(state["binned"], dtype=bool).copy()
        self.clips.load_state_dict(state["clips"], (self.n_clips,))
        self.bins.load_state_dict(state["bins"], (self.n_clips * self.n_bins,))
