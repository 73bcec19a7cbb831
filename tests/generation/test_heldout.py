"""The held-out easy set: deterministic, loadable, easy, and disjoint from the built-in clips."""

from __future__ import annotations

import numpy as np
import pytest

from generation.data.heldout import EASY_TASKS, MAX_PER_TASK, easy_clips, heldout_easy_clips, main, split_seeds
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


def test_train_and_heldout_splits_never_share_a_seed(tmp_path):
    seeds = {split: {s for task_seeds in split_seeds(split, MAX_PER_TASK).values() for s in task_seeds}
             for split in ("train", "val", "heldout")}
    assert all(len(s) == MAX_PER_TASK * len(EASY_TASKS) for s in seeds.values())
    assert not seeds["train"] & seeds["heldout"] and not seeds["val"] & (seeds["train"] | seeds["heldout"])
    with pytest.raises(ValueError, match="overlap"):
        split_seeds("train", MAX_PER_TASK + 1)
    clips = easy_clips("train", per_task=1)
    assert [c.name for c in clips] == [f"{task}_train_0" for task in EASY_TASKS]
    assert not np.allclose(clips[0].joint_pos[:50], heldout_easy_clips(per_task=1)[0].joint_pos[:50])
    assert main([str(tmp_path), "--split", "train", "--per-task", "1", "--with-builtin"]) == 0
    assert len(MotionLibrary.from_folder(tmp_path)) == len(EASY_TASKS) + len(builtin_names())


def test_task_set_holds_the_interaction_motions_with_their_props():
    from generation.data.heldout import SCENE_TASKS, task_clips
    from zerowbc_envs.tasks.interaction.record import clip_body_track
    from zerowbc_envs.tasks.interaction.success import seat_rectangle

    clips = task_clips("val", per_task=1)
    names = [c.name for c in clips]
    assert names == [f"{task}_val_0" for task in EASY_TASKS + tuple(t for t, _ in SCENE_TASKS)]
    by_task = dict(zip(EASY_TASKS + tuple(t for t, _ in SCENE_TASKS), clips))
    assert all(by_task[t].scene is None for t in EASY_TASKS)
    kinds = {t: {p.kind for p in by_task[t].scene.props} for t, _ in SCENE_TASKS}
    assert kinds["sit"] == {"sofa"} and kinds["kick_ball"] == {"ball"} and "box" in kinds["carry_box"]
    # The pelvis path is unscaled: the retargeted robot ends seated over the sofa's seat.
    sofa = by_task["sit"].scene.props[0]
    pelvis = clip_body_track(by_task["sit"]).pelvis[-1]
    centre, half = seat_rectangle(sofa)
    local = np.array([[np.cos(sofa.yaw), np.sin(sofa.yaw)], [-np.sin(sofa.yaw), np.cos(sofa.yaw)]]) \
        @ (pelvis[:2] - [sofa.x, sofa.y])
    assert np.all(np.abs(local - centre) <= half) and pelvis[2] < sofa.seat_height + 0.25
    again = task_clips("val", per_task=1)
    np.testing.assert_array_equal(again[-1].joint_pos, clips[-1].joint_pos)
