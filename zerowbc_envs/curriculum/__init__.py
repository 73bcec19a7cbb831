"""Curriculum over the motion library: adaptive motion scheduling and progressive difficulty exposure."""

from __future__ import annotations

from zerowbc_envs.curriculum.adaptive import (
    AdaptiveConfig,
    AdaptiveScheduler,
    difficulty_score,
    mix_with_uniform,
    softmax,
    tempered_probabilities,
)
from zerowbc_envs.curriculum.progressive import ProgressiveConfig, ProgressiveExposure
from zerowbc_envs.curriculum.sampler import CurriculumConfig, CurriculumSampler, EpisodeResults

__all__ = [
    "AdaptiveConfig",
    "AdaptiveScheduler",
    "CurriculumConfig",
    "CurriculumSampler",
    "EpisodeResults",
    "ProgressiveConfig",
    "ProgressiveExposure",
    "difficulty_score",
    "mix_with_uniform",
    "softmax",
    "tempered_probabilities",
]
