"""Reward terms are declared once (rewards.py); columns, config checks and infos derive from the declarations."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from zerowbc_envs.tasks.tracking import rewards
from zerowbc_envs.tasks.tracking.config import GENERAL_TERMS, INTERACTIVE_TERMS, RewardConfig, RewardTerm

PACKAGE = Path(rewards.__file__).resolve().parents[3]
DERIVED_MARKER = "# Everything below is derived from the declarations above."

# The whole of adding a term: this function, inserted among the declarations of rewards.py ...
NEW_TERM = '''
@reward_term("penalty", kernel=False)
def pelvis_height(x: TermInputs) -> float:
    """Squared height error of the pelvis (the anchor) against the reference."""
    return (x.body_pos[ANCHOR, 2] - x.ref[_R_BP + 3 * ANCHOR + 2]) ** 2


'''

# ... and this config entry. The script checks the term's value by hand and its share of the reward.
SCRIPT = '''
import json, sys
import numpy as np
import gymnasium as gym
import zerowbc_envs
from zerowbc_envs.tasks.tracking import torch_step
from zerowbc_envs.tasks.tracking.config import INTERACTIVE_TERMS, RewardConfig, RewardTerm, TrackingEnvConfig
from zerowbc_envs.tasks.tracking.reference import REF_COLUMNS
from zerowbc_envs.tasks.tracking.rewards import KERNEL_TERMS

terms = {**INTERACTIVE_TERMS, "pelvis_height": RewardTerm(weight=-2.0)}
results = {"package": zerowbc_envs.__file__, "columns": list(KERNEL_TERMS), "steps": []}
for with_term in (True, False):
    config = TrackingEnvConfig(rewards=RewardConfig(terms=terms if with_term else INTERACTIVE_TERMS))
    env = gym.make(zerowbc_envs.TRACKING_ENV_ID, config=config).unwrapped
    env.reset(seed=4)
    rng = np.random.default_rng(0)
    for _ in range(3):
        action = env.reference_action() + 0.2 * rng.standard_normal(29)
        _, reward, _, _, info = env.step(action)
        core = env.core
        ref = core.bank.table[min(core.row_start[0] + core.frame[0], core.last_row[0])]
        pelvis = env.data.body("pelvis").xpos
        by_hand = (pelvis[2] - ref[REF_COLUMNS["body_pos_w"]][2]) ** 2
        # The same state on the torch path (torch_step): the new term is there too, not written again.
        _, out = torch_step.evaluate(*torch_step.core_inputs(core))
        on_torch = out[0, core.output_layout["terms"]][KERNEL_TERMS.index("pelvis_height")] if with_term else np.nan
        results["steps"].append({"with": with_term, "reward": float(reward), "by_hand": float(by_hand),
                                 "term": float(info["reward_terms"].get("pelvis_height", np.nan)),
                                 "dt": config.control_dt, "torch": float(on_torch),
                                 "torch_reward": float(out[0, core.output_layout["reward"].start])})
json.dump(results, sys.stdout)
'''


def test_the_term_columns_are_the_declared_functions_in_order():
    names = [spec.name for spec in rewards.REWARD_TERMS]
    assert list(rewards.KERNEL_TERMS) == names and len(set(names)) == len(names)
    assert rewards.PENALTY_TERMS == {spec.name for spec in rewards.REWARD_TERMS if not spec.kernel}
    assert set(INTERACTIVE_TERMS) | set(GENERAL_TERMS) <= set(names)
    assert all(spec.function.__name__ == spec.name for spec in rewards.REWARD_TERMS)


def test_an_undeclared_term_in_the_config_is_refused_with_the_known_names():
    with pytest.raises(ValueError, match="unknown reward terms \\['pelvis_height'\\]; known terms: \\['wrist_pos'"):
        RewardConfig(terms={**INTERACTIVE_TERMS, "pelvis_height": RewardTerm(weight=-1.0)})


@pytest.mark.parametrize("jit", [pytest.param(False, id="interpreted"),
                                 pytest.param(True, id="compiled", marks=pytest.mark.slow)])
def test_adding_a_term_takes_one_function_and_one_config_entry(tmp_path, jit):
    """A copy of the package with one function added to rewards.py; the env gains the term's column,
    its info entry and its weighted share of the reward, and the value matches a hand computation;
    the torch path (``torch_step``) gives the same value and reward.

    ``interpreted`` runs numba's functions as Python (NUMBA_DISABLE_JIT) to stay fast; ``compiled``
    compiles the kernel with the new term from scratch (about 40 s).
    """
    copy = tmp_path / "src"
    shutil.copytree(PACKAGE / "zerowbc_envs", copy / "zerowbc_envs", ignore=shutil.ignore_patterns("__pycache__"))
    source = copy / "zerowbc_envs" / "tasks" / "tracking" / "rewards.py"
    text = source.read_text()
    assert text.count(DERIVED_MARKER) == 1
    source.write_text(text.replace(DERIVED_MARKER, NEW_TERM + DERIVED_MARKER))
    env = {**os.environ, "PYTHONPATH": str(copy), "MUJOCO_GL": "egl", "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    if not jit:
        env["NUMBA_DISABLE_JIT"] = "1"
    done = subprocess.run([sys.executable, "-c", SCRIPT], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    results = json.loads(done.stdout)
    assert Path(results["package"]).is_relative_to(copy)  # the copy ran, not the installed package
    assert results["columns"][-4:] == ["action_rate", "joint_limit", "undesired_contacts", "pelvis_height"]
    with_term = [s for s in results["steps"] if s["with"]]
    without = [s for s in results["steps"] if not s["with"]]
    for a, b in zip(with_term, without):
        assert a["term"] == pytest.approx(a["by_hand"], rel=1e-9, abs=1e-12)
        assert a["term"] > 0
        assert a["torch"] == pytest.approx(a["term"], rel=1e-12, abs=1e-15)
        assert a["torch_reward"] == pytest.approx(a["reward"], rel=1e-12, abs=1e-15)
        # Same seed and actions: the only difference in reward is the new term's weighted value.
        assert a["reward"] - b["reward"] == pytest.approx(-2.0 * a["dt"] * a["term"], rel=1e-6, abs=1e-12)


def test_failures_are_declared_once_and_read_their_thresholds_by_name():
    from zerowbc_envs.tasks.tracking import terminations
    from zerowbc_envs.tasks.tracking.config import TerminationConfig
    from zerowbc_envs.tasks.tracking.kernel import FLAG_NAMES

    names = terminations.KERNEL_FAILURE_NAMES
    assert names == ("anchor_height", "anchor_orientation", "end_effector_height")
    assert terminations.FAILURE_NAMES == (*names, "physics_unstable")
    assert FLAG_NAMES[-len(terminations.FAILURE_NAMES):] == terminations.FAILURE_NAMES
    config = TerminationConfig(anchor_height=0.3, anchor_orientation=0.7, end_effector_height=0.2)
    assert terminations.threshold_vector(config).tolist() == [0.3, 0.7, 0.2]

    class Partial:  # a config without the threshold of one declared failure
        anchor_height = anchor_orientation = 1.0

    with pytest.raises(ValueError, match="no threshold for the declared failures \\['end_effector_height'\\]"):
        terminations.threshold_vector(Partial())
