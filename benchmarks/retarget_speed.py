"""Retargeting speed (frames per second on one core) and quality, SMPL rotations vs joint positions only.

Motions: the procedural human motions of :mod:`generation.data.procedural` (walking, turning,
kicking, sitting, carrying, arm raises, ...) when that module is importable, plus a synthetic
walk built here (flat feet planted by analytic two-link leg angles on the neutral skeleton). Each
motion is retargeted from its SMPL rotations and, again, from its 22 joint positions alone
(:meth:`JointMotion.from_smpl`, as HumanML3D gives them). Speed counts output frames (50 fps)
over the wall time of :meth:`Retargeter.retarget` (resampling, scaling, IK, ground-contact
correction and G1 forward kinematics; the quality metrics are not timed), after one warm-up run,
with the process pinned to one core and BLAS limited to one thread.

The SMPL inputs are timed again without the IK's temporal regularization (``temporal_cost=0``),
in the same run, to show its cost.

Run: ``python benchmarks/retarget_speed.py [--motions 2] [--repeats 1] [--json PATH]``.
Prints two markdown tables (speed, with the ratio to the 1,000 frames/s target; quality).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402

import numpy as np  # noqa: E402

from generation.retarget.ik import Retargeter  # noqa: E402
from generation.retarget.mapping import RetargetConfig  # noqa: E402
from generation.retarget.report import format_markdown, quality_report  # noqa: E402
from generation.smpl import skeleton  # noqa: E402
from generation.smpl.motion import JointMotion, SMPLMotion  # noqa: E402
from zerowbc_envs.utils import rotations as rot  # noqa: E402

TARGET_FPS = 1000.0  # frames/s on one core, with the temporal regularization on
_ANKLE_HEIGHT = 0.077  # neutral flat-foot ankle height above the sole


def _axis_angle(axis: int, angle: np.ndarray) -> np.ndarray:
    v = np.zeros(np.shape(angle) + (3,))
    v[..., axis] = angle
    return v


def synthetic_walk(duration: float = 8.0, fps: float = 30.0, speed: float = 0.8, step: float = 0.5,
                   swing_time: float = 0.38, lift: float = 0.08) -> SMPLMotion:
    """A straight walk (Y-up SMPL): stance feet planted flat, swing feet on minimum-jerk arcs, arms swinging."""
    t = np.arange(int(round(duration * fps)) + 1) / fps
    off = skeleton.REST_OFFSETS
    pelvis = np.stack((np.zeros_like(t), np.full_like(t, _ANKLE_HEIGHT + 0.8), speed * t), axis=-1)
    pose = np.zeros((len(t), skeleton.NUM_POSED_JOINTS, 3))
    stance = 2 * step - swing_time
    for side, (hip_j, knee_j, ankle_j) in enumerate(((1, 4, 7), (2, 5, 8))):
        ankle = np.zeros((len(t), 2))  # (y, z)
        ankle[:, 0] = _ANKLE_HEIGHT
        for land in side * step + 2 * step * np.arange(-2, int(duration / (2 * step)) + 3):
            x = speed * (land + stance / 2) + off[hip_j, 2]
            ankle[(t >= land) & (t < land + stance), 1] = x
            swing = (t >= land + stance) & (t < land + 2 * step)
            s = (t[swing] - land - stance) / swing_time
            ankle[swing, 1] = x + 2 * step * speed * s**3 * (10 - 15 * s + 6 * s**2)
            ankle[swing, 0] += lift * 64 * s**3 * (1 - s) ** 3
        a, b = off[knee_j, 1:], off[ankle_j, 1:]
        d = ankle - (pelvis + off[hip_j])[:, 1:]
        la, lb = np.linalg.norm(a), np.linalg.norm(b)
        phia, phib = np.arctan2(a[1], a[0]), np.arctan2(b[1], b[0])
        dist = np.minimum(np.linalg.norm(d, axis=-1), la + lb - 1e-6)
        gamma = np.arccos(np.clip((dist**2 - la**2 - lb**2) / (2 * la * lb), -1.0, 1.0))
        v = np.stack((a[0] + lb * np.cos(phia + gamma), a[1] + lb * np.sin(phia + gamma)), axis=-1)
        hip = np.arctan2(d[:, 1], d[:, 0]) - np.arctan2(v[:, 1], v[:, 0])
        knee = gamma - (phib - phia)
        pose[:, hip_j], pose[:, knee_j], pose[:, ankle_j] = (_axis_angle(0, hip), _axis_angle(0, knee),
                                                             _axis_angle(0, -(hip + knee)))
    swing_angle = 0.35 * np.sin(np.pi * t / step)
    for sign, shoulder, elbow in ((1.0, 16, 18), (-1.0, 17, 19)):
        q = rot.quat_mul(rot.axis_angle_to_quat(_axis_angle(0, sign * swing_angle)),
                         rot.axis_angle_to_quat(_axis_angle(2, np.full_like(t, -sign * 1.3))))
        pose[:, shoulder] = rot.quat_to_axis_angle(q)
        pose[:, elbow] = _axis_angle(1, np.full_like(t, -sign * 0.35))
    return SMPLMotion(fps=fps, pose=pose.reshape(len(t), -1), trans=pelvis - off[0], up_axis="y",
                      name="synthetic_walk", text="walk forward", source="benchmark")


def benchmark_motions(per_task: int, seed: int) -> list[SMPLMotion]:
    """The synthetic walk, and ``per_task`` procedural motions per task when the generator is available."""
    motions = [synthetic_walk()]
    try:
        from generation.data.procedural import TASK_BUILDERS, generate
        from generation.data.scene import sample_scene
    except ImportError:
        return motions
    rng = np.random.default_rng(seed)
    for task in TASK_BUILDERS:
        for k in range(per_task):
            motion = generate(sample_scene(task, rng), rng)
            motion.name = f"{task}_{k}"
            motions.append(motion)
    return motions


def pin_to_one_core() -> str:
    if hasattr(os, "sched_setaffinity"):
        core = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {core})
        return f"core {core}"
    return "unpinned (no sched_setaffinity)"


def run(per_task: int = 2, repeats: int = 1, seed: int = 0) -> dict:
    pinned = pin_to_one_core()
    motions = benchmark_motions(per_task, seed)
    retargeter = Retargeter()
    plain = Retargeter(RetargetConfig(temporal_cost=0.0))
    for r in (retargeter, plain):
        r.retarget(motions[0])  # warm-up (caches, first-call costs)
    rows, results = {}, []
    runs = (("smpl", lambda m: m, retargeter), ("joints", JointMotion.from_smpl, retargeter),
            ("smpl, no temporal task", lambda m: m, plain))
    for kind, convert, retargeter in runs:
        inputs = [convert(m) for m in motions]
        frames, seconds = 0, 0.0
        for _ in range(repeats):
            for motion in inputs:
                result = retargeter.retarget(motion)
                seconds += result.report["seconds"]  # the retargeting itself, not the quality metrics
                frames += result.clip.num_frames
                if retargeter is not plain:
                    results.append(result)
        rows[kind] = {"motions": len(inputs), "frames": frames, "seconds": seconds, "frames_per_second": frames / seconds}
    quality = quality_report(results[: len(motions)] + results[repeats * len(motions): (repeats + 1) * len(motions)])
    return {"pinned": pinned, "rows": rows, "quality": quality, "motions": [m.name for m in motions]}


def speed_table(rows: dict) -> str:
    lines = [f"| input | motions | frames | seconds | frames/s | vs {TARGET_FPS:.0f} frames/s |", "|---|---|---|---|---|---|"]
    for kind, row in rows.items():
        lines.append(f"| {kind} | {row['motions']} | {row['frames']} | {row['seconds']:.2f} | "
                     f"{row['frames_per_second']:.0f} | {row['frames_per_second'] / TARGET_FPS:.2f}x |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--motions", type=int, default=2, help="procedural motions per task (default 2)")
    parser.add_argument("--repeats", type=int, default=1, help="passes over the motions (default 1)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None, help="also write the numbers to this JSON file")
    args = parser.parse_args()
    out = run(args.motions, args.repeats, args.seed)
    print(f"# Retargeting speed ({out['pinned']}, {len(out['motions'])} motions)\n")
    print(speed_table(out["rows"]))
    print()
    print(format_markdown(out["quality"], title="Retargeting quality (both inputs)"))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as handle:
            json.dump(out, handle, indent=2, default=float)


if __name__ == "__main__":
    main()
