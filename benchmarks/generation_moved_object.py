"""Does the generator use the image? Move the object, re-render the first image, and see where the motion ends.

For test samples of one task (default ``sit``: the sofa), the task's prop (and its marker) is moved
sideways by ``--shift`` metres in the sample's start frame and the egocentric image re-rendered from
the same chest camera; the instruction stays the same. The generator (greedy) runs on both images.
Reported, over the samples: where the pelvis ends relative to the old and the new target, and how far
the end point moved along the shift between the two images (the shift itself if the motion followed
the object, 0 if it ignored the image).

    python benchmarks/generation_moved_object.py --dataset outputs/egosynth_v1 \\
        [--generator checkpoints/generator_tiny_cpu] [--task sit] [--samples 32] [--shift 1.0]
"""

from __future__ import annotations

import argparse
import dataclasses
import json

import numpy as np
import torch
from PIL import Image

from generation.cli_common import benchmark_main, read_input
from generation.data.camera import ChestCamera
from generation.data.reader import read_split
from generation.data.render import EgoRenderer
from generation.data.scene import Pose2D
from generation.data.scene_props import StagedScene, place, staged_from_dict
from generation.smpl.motion import forward_kinematics
from generation.vlm.loading import load_generator
from zerowbc_envs.cli import CLIError


def moved(staged: StagedScene, shift: np.ndarray) -> StagedScene:
    """The staged scene (start frame) with its target prop and marker moved by ``shift`` (x, y)."""
    props = list(staged.spec.props)
    for i, role in enumerate(staged.roles):
        if role in ("target", "marker"):
            props[i] = dataclasses.replace(props[i], x=props[i].x + shift[0], y=props[i].y + shift[1])
    return StagedScene(staged.scene, dataclasses.replace(staged.spec, props=tuple(props)), staged.roles)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", required=True)
    parser.add_argument("--generator", default="checkpoints/generator_tiny_cpu")
    parser.add_argument("--task", default="sit")
    parser.add_argument("--samples", type=int, default=32, help="test samples of the task (0: all)")
    parser.add_argument("--shift", type=float, default=1.0, help="metres, sideways (towards the image's centre)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)

    generator = read_input("--generator", lambda: load_generator(args.generator))
    table = read_input("--dataset", lambda: read_split(args.dataset, "test", sources=["ego_interaction"]))
    if args.samples < 0:
        raise CLIError(f"--samples must be >= 0 (0: all), got {args.samples}")
    rows = [table[i] for i in range(len(table)) if table[i]["task"] == args.task][: args.samples or None]
    if not rows:
        raise CLIError(f"{args.dataset}: no {args.task!r} samples in the test split")
    height, width = np.asarray(rows[0]["image"]).shape[:2]
    gaps_old, gaps_new, followed, kept = [], [], [], 0
    with EgoRenderer((height, width)) as renderer:
        for row in rows:
            scene = json.loads(row["scene"])
            target = scene["layout"].get("target")
            if target is None or scene.get("camera") is None:
                continue
            staged = staged_from_dict(scene)
            # Sideways towards the view's centre line, so the object stays in the picture.
            shift = np.array([0.0, -np.sign(target[1]) * args.shift if target[1] else args.shift])
            origin = Pose2D(**scene["world_from_start"])
            view = renderer.render_camera(place(moved(staged, shift), origin).spec, ChestCamera(**scene["camera"]),
                                          origin.x, origin.y, origin.yaw)
            ends = []
            for image in (row["image"], Image.fromarray(view.rgb)):
                motion = generator.generate_motion(image, row["instruction"])
                ends.append(forward_kinematics(motion)[0][-1, 0, :2])
            old, new = np.asarray(target), np.asarray(target) + shift
            gaps_old.append(np.linalg.norm(ends[1] - old))
            gaps_new.append(np.linalg.norm(ends[1] - new))
            followed.append(float((ends[1] - ends[0]) @ shift / np.linalg.norm(shift)))
            kept += 1
    nearer = np.asarray(gaps_old) - np.asarray(gaps_new)
    print(f"{args.generator}: {kept} '{args.task}' test samples, object moved {args.shift:.2f} m sideways; "
          f"95 % interval of the mean: 1.96 std / sqrt(n)\n")
    print("| measure | mean | 95 % interval | std |\n|---|---:|---:|---:|")
    for label, values in (("end of the motion from the moved image to the OLD target (m)", gaps_old),
                          ("end of the motion from the moved image to the NEW target (m)", gaps_new),
                          ("nearer the new target than the old (m; per sample, old gap - new gap)", nearer),
                          (f"end point moved along the shift between the two images (m; {args.shift:.2f} = followed)",
                           followed)):
        values = np.asarray(values)
        half = 1.96 * values.std(ddof=1) / np.sqrt(len(values)) if len(values) > 1 else float("nan")
        print(f"| {label} | {values.mean():.3f} | ± {half:.3f} | {values.std(ddof=1) if len(values) > 1 else 0.0:.3f} |")
    print(f"\nsamples whose motion ends nearer the new target than the old: {int((nearer > 0).sum())} of {kept}")
    return 0


if __name__ == "__main__":
    raise SystemExit(benchmark_main("generation_moved_object", main))
