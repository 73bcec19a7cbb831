"""A held-out set of easy G1 reference clips: procedural human motions, retargeted.

The built-in clips that trackers train on are robot motions authored in code; these are human
motions of the same easy kinds (idle, arm raises, waves, turning in place: ratings 1-3) from the
procedural generator, retargeted to the G1, so they were never seen in training.

    python -m generation.data.heldout OUT_DIR [--per-task 3] [--seed 1000]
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


def heldout_easy_clips(per_task: int = 3, seed: int = 1000) -> list[MotionClip]:
    """``per_task`` retargeted clips of every easy task, named ``<task>_<k>`` (deterministic for a seed)."""
    retargeter = Retargeter()
    clips = []
    for t, task in enumerate(EASY_TASKS):
        for k in range(per_task):
            rng = np.random.default_rng(seed + 100 * t + k)
            clip = retargeter.retarget(generate(sample_scene(task, rng), rng)).clip
            clip.name = f"{task}_{k}"
            clips.append(clip)
    return clips


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out_dir", type=Path)
    parser.add_argument("--per-task", type=int, default=3)
    parser.add_argument("--seed", type=int, default=1000)
    args = parser.parse_args(argv)
    for clip in heldout_easy_clips(args.per_task, args.seed):
        clip.save(args.out_dir / f"{clip.name}.npz")
    print(f"wrote {len(EASY_TASKS) * args.per_task} clips to {args.out_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
