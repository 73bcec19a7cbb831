"""ZeroWBC environments: interactive whole-body motion tracking for the Unitree G1 in MuJoCo."""

from __future__ import annotations

import os

# MuJoCo picks its GL backend when its rendering module is first imported: on a machine without
# a display, default to EGL so that offscreen rendering works headless (set MUJOCO_GL to override).
if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
    os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402

from zerowbc_envs.tasks.tracking.config import TrackingEnvConfig  # noqa: E402

__version__ = "0.1.0"

TRACKING_ENV_ID = "ZeroWBC/G1InteractiveTracking-v0"
# The same task with TrackingEnvConfig.for_training(): only-positive step rewards, domain randomization and
# observation noise, what the project's trainer learns on (the plain id is the task as evaluated).
TRAINING_ENV_ID = "ZeroWBC/G1InteractiveTracking-Train-v0"

# No max_episode_steps: the env truncates itself at its config's episode_length_s (and at the clip's
# end). A registered TimeLimit would cut longer episodes at the default's 500 steps, before the
# env's own truncation could report the episode to the curriculum.
if TRACKING_ENV_ID not in gym.registry:
    gym.register(
        id=TRACKING_ENV_ID,
        entry_point="zerowbc_envs.tasks.tracking.env:G1InteractiveTrackingEnv",
        vector_entry_point="zerowbc_envs.tasks.tracking.vector_env:G1InteractiveTrackingVectorEnv",
    )
if TRAINING_ENV_ID not in gym.registry:
    gym.register(
        id=TRAINING_ENV_ID,
        entry_point="zerowbc_envs.tasks.tracking.presets:training_env",
        vector_entry_point="zerowbc_envs.tasks.tracking.presets:training_vector_env",
    )

__all__ = ["TRACKING_ENV_ID", "TRAINING_ENV_ID", "TrackingEnvConfig"]
