"""Sets of easy G1 reference clips: procedural human motions, retargeted.

The built-in clips are robot motions authored in code; these are human motions of the same easy
kinds (idle, arm raises, waves, turning in place: ratings 1-3) from the procedural generator,
retargeted to the G1. The splits draw from disjoint generator seeds, so a tracker can train on
one (with the built-in clips), pick its checkpoint on another (val) and be evaluated on clips
it never saw (heldout):

    python -m generation.data.heldout OUT_DIR [--per-task 3]                        # held-out set
    python -m generation.data.heldout OUT_DIR --split train --per-task 16 [--with-builtin]
    python -m generation.data.heldout OUT_DIR --split val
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
# Clip k of task t uses seed SPLIT_SEEDS[split] + TASK_STRIDE * t + k; the ranges never meet.
SPLIT_SEEDS = {"train": 0, "heldout": 1000, "val": 2000}
TASK_STRIDE = 100
MAX_PER_TASK = TASK_STRIDE


def split_seeds(split: str, per_task: int) -> dict[str, list[int]]:
    """The generator seeds of a split's clips, per task."""
    if split not in SPLIT_SEEDS:
        raise ValueError(f"unknown split {split!r}; choose one of {sorted(SPLIT_SEEDS)}")
    if not 1 <= per_task <= MAX_PER_TASK:
        raise ValueError(f"per_task must be in 1..{MAX_PER_TASK} (beyond, the splits' seeds would overlap)")
    base = SPLIT_SEEDS[split]
    return {task: [base + TASK_STRIDE * t + k for k in range(per_task)] for t, task in enumerate(EASY_TASKS)}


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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out_dir", type=Path)
    parser.add_argument("--split", choices=sorted(SPLIT_SEEDS), default="heldout")
    parser.add_argument("--per-task", type=int, default=3)
    parser.add_argument("--with-builtin", action="store_true", help="also write the built-in clips")
    args = parser.parse_args(argv)
    try:
        clips = easy_clips(args.split, args.per_task)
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
