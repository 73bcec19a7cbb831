"""Sets of G1 reference clips: procedural human motions, retargeted, in splits from disjoint seeds.

The built-in clips are robot motions authored in code; these are human motions from the procedural
generator, retargeted to the G1. Two sets:

- ``easy``: idle, arm raises, waves, turning in place (ratings 1-3);
- ``tasks``: the easy kinds plus the interaction tasks' motions with their props in the clip's scene
  (walking to a marker, around an obstacle, kicking a ball, sitting on a sofa, carrying a box),
  retargeted as the pipeline does for scenes (pelvis path unscaled), so that a tracker trains on
  what the end-to-end tasks ask of it.

The splits draw from disjoint generator seeds, so a tracker can train on one (with the built-in
clips), pick its checkpoint on another (val) and be evaluated on clips it never saw (heldout):

    python -m generation.data.heldout OUT_DIR [--per-task 3]                        # held-out set
    python -m generation.data.heldout OUT_DIR --split train --per-task 16 [--with-builtin]
    python -m generation.data.heldout OUT_DIR --split val [--set tasks]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from generation.data.procedural import generate
from generation.data.scene import sample_scene
from generation.retarget.ik import Retargeter
from zerowbc_envs.motion.clip import MotionClip

EASY_TASKS: tuple[str, ...] = ("idle", "arm_raise", "wave", "turn_in_place")
# (task, prop kind); appended after the easy tasks so that their seeds stay as they were.
SCENE_TASKS: tuple[tuple[str, str], ...] = (
    ("navigate", "none"), ("avoid_obstacle", "obstacle"), ("kick_ball", "ball"), ("sit", "sofa"), ("carry_box", "box"),
)
SETS = ("easy", "tasks")
# Clip k of task t uses seed SPLIT_SEEDS[split] + TASK_STRIDE * t + k; the ranges never meet.
SPLIT_SEEDS = {"train": 0, "heldout": 1000, "val": 2000}
TASK_STRIDE = 100
MAX_PER_TASK = TASK_STRIDE


def split_seeds(split: str, per_task: int, tasks: tuple[str, ...] = EASY_TASKS) -> dict[str, list[int]]:
    """The generator seeds of a split's clips, per task (task t of the full list takes stride t)."""
    if split not in SPLIT_SEEDS:
        raise ValueError(f"unknown split {split!r}; choose one of {sorted(SPLIT_SEEDS)}")
    if not 1 <= per_task <= MAX_PER_TASK:
        raise ValueError(f"per_task must be in 1..{MAX_PER_TASK} (beyond, the splits' seeds would overlap)")
    base = SPLIT_SEEDS[split]
    return {task: [base + TASK_STRIDE * t + k for k in range(per_task)] for t, task in enumerate(tasks)}


def clip_name(split: str, task: str, k: int) -> str:
    return f"{task}_{k}" if split == "heldout" else f"{task}_{split}_{k}"


def easy_clips(split: str = "heldout", per_task: int = 3) -> list[MotionClip]:
    """``per_task`` retargeted clips of every easy task (deterministic for a split)."""
    retargeter = Retargeter()
    clips = []
    for task, seeds in split_seeds(split, per_task).items():
        for k, seed in enumerate(seeds):
            rng = np.random.default_rng(seed)
            clip = retargeter.retarget(generate(sample_scene(task, rng), rng)).clip
            clip.name = clip_name(split, task, k)
            clips.append(clip)
    return clips


def heldout_easy_clips(per_task: int = 3) -> list[MotionClip]:
    return easy_clips("heldout", per_task)


def task_clips(split: str = "heldout", per_task: int = 3) -> list[MotionClip]:
    """The easy clips plus ``per_task`` clips of every interaction task, each with its props."""
    import dataclasses

    from generation.data.procedural import generate_with_info
    from generation.data.samples import start_pose, to_start_frame
    from generation.data.scene_props import express, stage
    from generation.retarget.mapping import RetargetConfig

    retargeter = Retargeter(RetargetConfig(root_horizontal_scale=1.0))  # as generation.pipeline.trial
    names = EASY_TASKS + tuple(task for task, _ in SCENE_TASKS)
    kinds = dict(SCENE_TASKS)
    clips = easy_clips(split, per_task)
    for task, seeds in split_seeds(split, per_task, names).items():
        if task not in kinds:
            continue
        for k, seed in enumerate(seeds):
            rng = np.random.default_rng(seed)
            scene = sample_scene(task, rng, object_kind=kinds[task])
            staged = stage(scene, rng)
            motion = generate_with_info(scene, rng).motion
            origin = start_pose(motion)
            local = express(staged, origin)
            clip = retargeter.retarget(to_start_frame(motion, origin)).clip
            props = local.spec if local.spec.props else None
            clips.append(dataclasses.replace(clip, scene=props, name=clip_name(split, task, k)))
    return clips


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out_dir", type=Path)
    parser.add_argument("--split", choices=sorted(SPLIT_SEEDS), default="heldout")
    parser.add_argument("--per-task", type=int, default=3)
    parser.add_argument("--with-builtin", action="store_true", help="also write the built-in clips")
    parser.add_argument("--set", choices=SETS, default="easy", help="easy clips, or the easy ones and the tasks'")
    args = parser.parse_args(argv)
    try:
        clips = (easy_clips if args.set == "easy" else task_clips)(args.split, args.per_task)
    except ValueError as error:
        parser.error(str(error))
    for clip in clips:
        clip.save(args.out_dir / f"{clip.name}.npz")
    count = len(clips)
    if args.with_builtin:
        from zerowbc_envs.motion.builtin import save_builtin_library

        count += len(save_builtin_library(args.out_dir))
    print(f"wrote {count} clips to {args.out_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
