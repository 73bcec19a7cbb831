"""The observation normalizer's std floor: 1e-2 for new runs, stored with the model; old checkpoints keep 1e-4."""

from __future__ import annotations

import pytest
import torch

from agents.policies import CheckpointPolicy
from agents.shipped import SHIPPED_POLICY
from agents.torchrl.models import LEGACY_STD_FLOOR, STD_FLOOR, Actor, ActorLayout, ModelConfig, RunningNorm

# The shipped policy's action on a fixed observation (the normalizer's mean plus an alternating
# +-1e-3 offset), computed with the code before the floor was stored: its first six joints and sums.
SHIPPED_ACTION_HEAD = [0.11121103167533875, -0.3790665864944458, 0.7096312642097473, -0.455735445022583,
                       0.564788281917572, -2.4810783863067627]
SHIPPED_ACTION_SUM, SHIPPED_ACTION_ABS_SUM = -0.2231365442276001, 16.534893035888672


def constant_norm(values: list[float], **kwargs) -> RunningNorm:
    norm = RunningNorm(len(values), **kwargs)
    norm.update(torch.tensor([values], dtype=torch.float64).repeat(256, 1))  # never varies: var 0
    return norm


def test_an_input_that_never_varied_is_divided_by_the_floor():
    norm = constant_norm([1.0, 3.0, -2.0])
    assert float(norm.var.max()) < 1e-8 and float(norm.std_floor) == STD_FLOOR == 1e-2  # var: the prior's trace
    # (x - mean) / sqrt(0 + 0.01**2): 0.02 away -> 2.0, 0.1 away -> 10 -> clipped to 5; -0.03 -> -3.
    # With the old floor (1e-4) all three were saturated at +-5.
    out = norm(torch.tensor([[1.02, 3.1, -2.03]], dtype=torch.float64))
    torch.testing.assert_close(out, torch.tensor([[2.0, 5.0, -3.0]], dtype=torch.float64), rtol=1e-4, atol=0)


def test_the_floor_is_stored_and_old_state_dicts_keep_theirs():
    norm = constant_norm([1.0, 3.0], std_floor=0.05)
    state = norm.state_dict()
    assert float(state["std_floor"]) == 0.05
    restored = RunningNorm(2)
    restored.load_state_dict(state)
    assert float(restored.std_floor) == 0.05
    # The older format: moments and count, no floor.
    old = {"mean": torch.tensor([1.0, 3.0], dtype=torch.float64), "var": torch.zeros(2, dtype=torch.float64),
           "count": torch.tensor(1e6, dtype=torch.float64)}
    legacy = RunningNorm(2)
    legacy.load_state_dict(old)
    assert float(legacy.std_floor) == LEGACY_STD_FLOOR == 1e-4
    # 2e-4 / 1e-4 = 2 (the floor it was trained with), not 2e-4 / 1e-2.
    torch.testing.assert_close(legacy(torch.tensor([[1.0002, 3.0]], dtype=torch.float64)),
                               torch.tensor([[2.0, 0.0]], dtype=torch.float64), rtol=1e-6, atol=1e-9)


def test_new_models_save_the_new_floor():
    structure = {"current_target": slice(0, 98), "short_future_targets": slice(98, 294),
                 "long_future_targets": slice(294, 784), "motion_anchor_ori_b": slice(784, 790),
                 "prev_actions": slice(851, 880)}
    actor = Actor(ActorLayout.from_structure(structure), 29, ModelConfig(actor_hidden=(8,)))
    assert float(actor.state_dict()["norm.std_floor"]) == STD_FLOOR


@pytest.mark.skipif(not SHIPPED_POLICY.is_file(), reason="this checkout ships no tracker")
def test_the_shipped_policy_acts_as_before():
    policy = CheckpointPolicy(SHIPPED_POLICY)
    norm = policy.module.actor.norm
    assert float(norm.std_floor) == LEGACY_STD_FLOOR
    assert int((norm.var < 1e-8).sum()) == 48  # the inputs that never varied in its training
    offset = 1e-3 * torch.where(torch.arange(norm.var.shape[0]) % 2 == 0, 1.0, -1.0).double()
    with torch.no_grad():
        action = policy.module((norm.mean + offset).float()[None])[0]
    # Under the new floor the 48 constant inputs would read 0.1 instead of 5 and the action would change.
    torch.testing.assert_close(action[:6], torch.tensor(SHIPPED_ACTION_HEAD), atol=1e-5, rtol=0)
    assert float(action.sum()) == pytest.approx(SHIPPED_ACTION_SUM, abs=1e-4)
    assert float(action.abs().sum()) == pytest.approx(SHIPPED_ACTION_ABS_SUM, abs=1e-4)
