"""The committed tracker (checkpoints/tracker_cpu/): its evaluation JSON is what evaluating it gives."""

from __future__ import annotations

import json

import pytest

from agents.evaluate import evaluate
from agents.policies import CheckpointPolicy
from agents.shipped import SHIPPED_POLICY

EVALUATION = SHIPPED_POLICY.parent / "eval_builtin" / "evaluation.json"
pytestmark = pytest.mark.skipif(not SHIPPED_POLICY.is_file(), reason="this checkout ships no tracker")


@pytest.mark.parametrize("clip", ["stand", "wave_right"])
def test_committed_evaluation_is_reproducible(clip):
    committed = json.loads(EVALUATION.read_text())["per_clip"][clip]
    fresh = evaluate(CheckpointPolicy(SHIPPED_POLICY), clips=[clip])["per_clip"][clip]
    assert fresh["success"] == committed["success"] and fresh["steps"] == committed["steps"]
    for metric in ("mpjpe", "mpjae", "mpjve", "mpipe", "mpive"):
        # Same numbers on this machine; elsewhere BLAS summation order may differ slightly.
        assert fresh[metric] == pytest.approx(committed[metric], rel=0.02), metric


def test_a_horizon_ends_every_episode_there_and_completion_is_of_that_stretch():
    policy = CheckpointPolicy(SHIPPED_POLICY)
    whole = evaluate(policy, clips=["stand"])["per_clip"]["stand"]
    short = evaluate(policy, clips=["stand"], horizon_s=0.5)
    clip = short["per_clip"]["stand"]
    assert short["horizon_s"] == 0.5 and clip["steps"] == 25 < whole["steps"]  # 0.5 s at 50 Hz
    assert clip["success"] and clip["completed"] == 1.0 and clip["end_reason"] == "time_limit"
    with pytest.raises(ValueError, match="horizon_s"):
        evaluate(policy, clips=["stand"], horizon_s=0.0)
