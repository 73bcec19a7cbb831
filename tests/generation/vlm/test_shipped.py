"""The shipped tiny generator, end to end: an egocentric image and an instruction to a G1 clip in the env."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from generation.data.reader import read_split
from generation.retarget.ik import Retargeter
from generation.vlm.model import MotionGenerator
from zerowbc_envs.tasks.tracking.config import ResetNoiseConfig, TrackingEnvConfig
from zerowbc_envs.tasks.tracking.env import G1InteractiveTrackingEnv

SHIPPED = Path(__file__).resolve().parents[3] / "checkpoints" / "generator_tiny_cpu"


@pytest.fixture(scope="module")
def generator() -> MotionGenerator:
    return MotionGenerator.from_pretrained(SHIPPED)


def test_generated_motion_retargets_and_runs_in_the_env(generator, small_dataset):
    table = read_split(small_dataset, "test", sources=["ego_interaction"])
    row = table[0]
    motion = generator.generate_motion(row["image"], row["instruction"], max_tokens=40)
    assert motion.fps == 30.0 and motion.num_frames % 4 == 0 and 4 <= motion.num_frames <= 160
    assert np.isfinite(motion.pose).all() and np.isfinite(motion.trans).all()
    again = generator.generate_motion(row["image"], row["instruction"], max_tokens=40)
    np.testing.assert_array_equal(again.pose, motion.pose)  # greedy decoding is deterministic
    clip = Retargeter().retarget(motion).clip
    env = G1InteractiveTrackingEnv(TrackingEnvConfig(reset_noise=ResetNoiseConfig(scale=0.0)), motions=[clip])
    env.reset(seed=0, options={"clip": clip.name, "start_frame": 0})
    for _ in range(5):
        _, reward, _, _, info = env.step(env.reference_action())
    assert np.isfinite(reward) and info["metrics"]["mpjpe"] < 0.1
