"""Entry points of ``ZeroWBC/G1InteractiveTracking-Train-v0``: the tracking env with the training preset.

``gym.make("ZeroWBC/G1InteractiveTracking-Train-v0")`` is ``gym.make("ZeroWBC/G1InteractiveTracking-v0",
config=TrackingEnvConfig.for_training())``; a ``config`` passed explicitly replaces the preset. The
preset is built here, when an env is made, so that importing ``zerowbc_envs`` stays light.
"""

from __future__ import annotations

from typing import Any

from zerowbc_envs.tasks.tracking.config import TrackingEnvConfig
from zerowbc_envs.tasks.tracking.env import G1InteractiveTrackingEnv
from zerowbc_envs.tasks.tracking.vector_env import G1InteractiveTrackingVectorEnv


def training_env(config: TrackingEnvConfig | None = None, **kwargs: Any) -> G1InteractiveTrackingEnv:
    """The single env with :meth:`TrackingEnvConfig.for_training` unless ``config`` is given."""
    return G1InteractiveTrackingEnv(config=config or TrackingEnvConfig.for_training(), **kwargs)


def training_vector_env(num_envs: int, config: TrackingEnvConfig | None = None,
                        **kwargs: Any) -> G1InteractiveTrackingVectorEnv:
    """The native vector env with :meth:`TrackingEnvConfig.for_training` unless ``config`` is given."""
    return G1InteractiveTrackingVectorEnv(num_envs, config=config or TrackingEnvConfig.for_training(), **kwargs)
