"""Gymnasium wrappers for the ZeroWBC tracking env (flat actor observations, reward re-weighting and statistics)."""

from __future__ import annotations

from zerowbc_envs.wrappers.observation import ActorObservation, ActorObservationVector
from zerowbc_envs.wrappers.reward import (
    RewardTermStatistics,
    RewardTermStatisticsVector,
    RewardWeights,
    RewardWeightsVector,
)

__all__ = [
    "ActorObservation",
    "ActorObservationVector",
    "RewardTermStatistics",
    "RewardTermStatisticsVector",
    "RewardWeights",
    "RewardWeightsVector",
]
