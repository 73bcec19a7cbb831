"""The held-out easy set: deterministic, loadable, easy, and disjoint from the built-in clips."""

from __future__ import annotations

import numpy as np

from generation.data.heldout import EASY_TASKS, heldout_easy_clips, main
from zerowbc_envs.motion.builtin import builtin_names
from zerowbc_envs.motion.difficulty import grade_clip
from zerowbc_envs.motion.library import MotionLibrary


def test_heldout_set_is_deterministic_easy_and_new(tmp_path):
    clips = heldout_easy_clips(per_task=1)
    again = heldout_easy_clips(per_task=1)
    assert [c.name for c in clips] == [f"{task}_0" for task in EASY_TASKS]
    for a, b in zip(clips, again):
        np.testing.assert_array_equal(a.joint_pos, b.joint_pos)
    assert not {c.name for c in clips} & set(builtin_names())
    assert all(grade_clip(c).rating <= 3 for c in clips)  # turning in place rates 3 (the table: 2-4)
    assert main([str(tmp_path), "--per-task", "1"]) == 0
    assert len(MotionLibrary.from_folder(tmp_path)) == len(EASY_TASKS)
