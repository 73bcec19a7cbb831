"""``zerowbc run``: one interaction trial end to end, or the generator on a user's image.

    zerowbc run --task sofa_sitting --seed 3            # scene -> first view -> motion -> G1 -> physics -> verdict
    zerowbc run --image view.png --instruction "sit on the sofa"   # motion file and its G1 clip

A trial writes into ``--out``: ``<stem>.mp4`` (the tracking camera with the interaction targets in
green, the generated human's skeleton in orange, the chest camera inset, and a caption with the
instruction, the time and at the end the verdict), ``<stem>_first_view.png`` (what the generator
saw), ``<stem>_motion.npz`` (the generated SMPL motion), ``<stem>_clip.npz`` (its G1 clip with the
scene) and ``<stem>_result.json`` (layout, verdicts with reasons and numbers, timing per stage).

    zerowbc run --task sofa_sitting --closed-loop [--replan-every 1.0] [--latency-s 0.4] [--dynamic]

``--closed-loop`` replans every ``--replan-every`` s from the robot's current view
(:mod:`generation.pipeline.closed_loop`; a local generator only); ``--dynamic`` moves the task's prop
0.5-1.0 m sideways at 1 s (:mod:`generation.pipeline.dynamic`), with or without replanning. Their
files take the stem ``<task>_seed<seed>_closed`` / ``_dynamic``; the clip is the final spliced
reference and the result lists every replan with its wall time per stage.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from agents.shipped import default_policy_spec
from zerowbc_envs import cli as env_cli

SHIPPED_GENERATOR = Path(__file__).resolve().parents[1] / "checkpoints" / "generator_tiny_cpu"
MAX_IMAGE_SIDE = 4096
MAX_IMAGE_BYTES = 32 * 2**20


def add_parser(commands) -> None:
    from generation.pipeline.closed_loop import add_replanning_arguments
    from generation.vlm.modality import MODALITIES
    from zerowbc_envs.tasks.interaction.success import TASK_IDS

    run = commands.add_parser("run", help="an interaction task end to end: first view + instruction -> motion -> "
                                          "G1 in the physics -> success")
    run.add_argument("--task", default="sofa_sitting", choices=TASK_IDS)
    run.add_argument("--seed", type=int, default=0, help="the trial: layout, start, camera, instruction")
    run.add_argument("--out", default="outputs/run")
    run.add_argument("--policy", default=default_policy_spec(),
                     help=f"tracking policy file or 'feedforward' (default here: {default_policy_spec()})")
    run.add_argument("--generator", default=str(SHIPPED_GENERATOR), help="generator folder (from_pretrained)")
    run.add_argument("--server", help="generate through a running `zerowbc serve` at this URL, as the robot does")
    run.add_argument("--modality", default="image_text", choices=MODALITIES)
    run.add_argument("--max-tokens", dest="max_tokens", type=int)
    run.add_argument("--size", type=env_cli.parse_size, default=(360, 480), help="video frame size HxW")
    run.add_argument("--no-video", dest="video", action="store_false")
    run.add_argument("--image", help="generate from this image file instead of a trial (needs --instruction)")
    run.add_argument("--instruction", help="the instruction for --image")
    run.add_argument("--closed-loop", dest="closed_loop", action="store_true",
                     help="replan from the robot's current view every --replan-every s (beyond the paper)")
    add_replanning_arguments(run)
    run.add_argument("--duration-s", dest="duration_s", type=float, default=15.0,
                     help="closed loop: no new view after this many simulated s")
    run.add_argument("--dynamic", action="store_true", help="move the task's prop 0.5-1.0 m sideways at 1 s")
    run.set_defaults(run=cmd_run)


def cmd_run(args: argparse.Namespace) -> int:
    from generation.pipeline.trial import PipelineConfig

    if (args.image is None) != (args.instruction is None):
        raise env_cli.CLIError("--image and --instruction go together (or leave both out to run a --task trial)")
    if args.image is None and not 0 <= args.seed < 2**63:
        raise env_cli.CLIError(f"--seed must be in 0..2^63-1, got {args.seed}")
    try:
        config = PipelineConfig(modality=args.modality, max_tokens=args.max_tokens, render_size=args.size)
    except ValueError as error:
        raise env_cli.CLIError(str(error)) from error
    closed = _closed_loop_config(args)
    out = env_cli.writable_folder(args.out)
    if closed is not None:
        return _closed_trial(args, config, closed, _generator(args), out)
    generate_fn = _generation(args)
    if args.image is not None:
        return _from_image(args, config, generate_fn, out)
    if args.dynamic:
        return _dynamic_trial(args, config, generate_fn, out)
    return _trial(args, config, generate_fn, out)


def _closed_loop_config(args: argparse.Namespace):
    """The closed loop's settings (None without ``--closed-loop``), refused with one line when impossible."""
    if not args.closed_loop:
        return None
    if args.image is not None or args.server:
        raise env_cli.CLIError("--closed-loop runs a --task trial with a local generator (the server has no "
                               "short-horizon mode); leave out --image and --server")
    from generation.pipeline.closed_loop import ClosedLoopConfig

    try:
        return ClosedLoopConfig(replan_every_s=args.replan_every, horizon_tokens=args.horizon,
                                latency_s=args.latency_s, max_duration_s=args.duration_s)
    except ValueError as error:
        raise env_cli.CLIError(str(error)) from error


def _generation(args: argparse.Namespace):
    from generation.pipeline.trial import local_generation

    if args.server:
        from generation.pipeline.remote import remote_generation

        return remote_generation(args.server)
    return local_generation(_generator(args))


def _generator(args: argparse.Namespace):
    from generation.vlm.loading import load_generator

    folder = Path(args.generator)
    if not (folder / "config.json").is_file():
        raise env_cli.CLIError(f"no generator at {folder} (a folder written by `zerowbc vlm train`)")
    try:
        return load_generator(folder)
    except (OSError, ValueError, KeyError) as error:
        raise env_cli.CLIError(f"cannot load the generator in {folder}: {error}") from error


def read_image(path: str) -> np.ndarray:
    """An RGB image file (PNG, JPEG, ...) as (H, W, 3) uint8, its size checked before decoding."""
    from PIL import Image, UnidentifiedImageError

    file = Path(path)
    if not file.is_file():
        raise env_cli.CLIError(f"image not found: {file}")
    if file.stat().st_size > MAX_IMAGE_BYTES:
        raise env_cli.CLIError(f"{file}: image file over {MAX_IMAGE_BYTES >> 20} MiB")
    try:
        with Image.open(file) as image:  # reads the header only
            if max(image.size) > MAX_IMAGE_SIDE:
                raise env_cli.CLIError(f"{file}: {image.size[0]}x{image.size[1]} pixels, at most {MAX_IMAGE_SIDE} a side")
            return np.asarray(image.convert("RGB"))
    except (UnidentifiedImageError, OSError, Image.DecompressionBombError) as error:
        raise env_cli.CLIError(f"{file}: not a readable image ({error})") from error


def _from_image(args, config, generate_fn, out: Path) -> int:
    from generation.pipeline.trial import to_clip
    from generation.smpl.formats import save_smpl_motion
    from generation.vlm.modality import ablate

    image = read_image(args.image)
    seen_image, seen_text = ablate(image, args.instruction, config.modality)
    generated = generate_fn(seen_image, seen_text, config.max_tokens)
    motion = generated.motion
    motion.name, motion.text = Path(args.image).stem, args.instruction
    t0 = time.perf_counter()
    clip = to_clip(motion, None, config)
    generated.seconds["retargeting"] = time.perf_counter() - t0
    stem = Path(args.image).stem
    motion_path = save_smpl_motion(motion, out / f"{stem}_motion.npz")
    clip_path = out / f"{stem}_clip.npz"
    clip.save(clip_path)
    print(f"{len(generated.tokens)} motion tokens -> {motion.num_frames} frames ({motion.num_frames / motion.fps:.1f} s); "
          + ", ".join(f"{k} {v * 1e3:.0f} ms" for k, v in generated.seconds.items()))
    print(f"written: {motion_path}, {clip_path}")
    return 0


def _trial(args, config, generate_fn, out: Path) -> int:
    from generation.data.render import EgoRenderer
    from generation.pipeline.tasks import describe, sample_trial
    from generation.pipeline.trial import run_trial
    from generation.smpl.formats import save_smpl_motion

    policy = load_trial_policy(args.policy)
    t0 = time.perf_counter()
    with EgoRenderer() as renderer:
        trial, image = sample_trial(args.task, args.seed, renderer)
    scene_s = time.perf_counter() - t0
    stem = f"{args.task}_seed{args.seed}"
    print(f"{args.task} seed {args.seed}: \"{trial.instruction}\" ({trial.goal.prop.kind} "
          f"{np.hypot(trial.goal.prop.x, trial.goal.prop.y):.1f} m ahead)")
    result = run_trial(trial, image, generate_fn, policy, config, variant=getattr(policy, "variant", "ours"),
                       video=args.video, inset=env_cli.with_inset)
    result.seconds = {"scene_and_first_view": scene_s, **result.seconds}
    env_cli.write_png(out / f"{stem}_first_view.png", image)
    save_smpl_motion(result.generated.motion, out / f"{stem}_motion.npz")
    result.clip.save(out / f"{stem}_clip.npz")
    summary = {**describe(trial), **result.summary(), "policy": getattr(policy, "name", str(args.policy)),
               "generator": args.server or args.generator, "modality": config.modality}
    env_cli.write_json(out / f"{stem}_result.json", json.loads(json.dumps(summary, default=float)))
    written = [out / f"{stem}_result.json"]
    if args.video:
        from agents.evaluate import write_video

        frames = caption(result.tracked.frames, trial.instruction, result.physical, fps=50)
        write_video(out / f"{stem}.mp4", frames, fps=50)
        written.insert(0, out / f"{stem}.mp4")
    print(f"reference (kinematic): {'success' if result.kinematic.success else 'failure'}: {result.kinematic.reason}")
    print(f"tracked (physics):     {'success' if result.physical.success else 'failure'}: {result.physical.reason}")
    print("time: " + ", ".join(f"{k} {v:.2f} s" for k, v in result.seconds.items()))
    print("written: " + ", ".join(str(p) for p in written))
    return 0


def _closed_trial(args, config, closed, generator, out: Path) -> int:
    """A closed-loop trial (with ``--dynamic``, the moving prop): replans logged, the final reference saved."""
    from generation.data.render import EgoRenderer
    from generation.pipeline.closed_loop import run_closed_loop
    from generation.pipeline.dynamic import PropMove
    from generation.pipeline.tasks import describe, sample_trial

    policy = load_trial_policy(args.policy)
    stem = f"{args.task}_seed{args.seed}_closed"
    with EgoRenderer() as renderer:  # the replans' views use it too
        trial, image = _announce(args, sample_trial(args.task, args.seed, renderer))
        result = run_closed_loop(trial, image, generator, renderer, policy, closed, config,
                                 move=PropMove() if args.dynamic else None, variant=getattr(policy, "variant", "ours"),
                                 video=args.video, inset=env_cli.with_inset)
    summary = {**describe(trial), **result.summary(), "policy": getattr(policy, "name", str(args.policy)),
               "generator": args.generator, "modality": config.modality}
    latency = summary["latency"]
    if latency["replans"]:
        print(f"{latency['replans']} replans, wall time per replan (median): " + ", ".join(
            f"{k} {v['median'] * 1e3:.0f} ms" for k, v in latency.items() if isinstance(v, dict)))
    return _finish(args, out, stem, trial, image, summary, result.clip, None, result.kinematic, result.physical,
                   result.tracked.frames, result.seconds)


def _dynamic_trial(args, config, generate_fn, out: Path) -> int:
    """The open-loop trial with the task's prop moved sideways at 1 s, judged against where it went."""
    from generation.data.render import EgoRenderer
    from generation.pipeline.closed_loop import track_with_move
    from generation.pipeline.dynamic import PropMove
    from generation.pipeline.tasks import describe, sample_trial
    from generation.pipeline.trial import run_trial
    from zerowbc_envs.tasks.interaction.record import clip_body_track
    from zerowbc_envs.tasks.interaction.success import judge_kinematic

    policy = load_trial_policy(args.policy)
    with EgoRenderer() as renderer:
        trial, image = _announce(args, sample_trial(args.task, args.seed, renderer))
    result = run_trial(trial, image, generate_fn, None, config)  # generation and retargeting only
    t0 = time.perf_counter()
    goal, physical, tracked, move = track_with_move(trial, result.clip, policy, PropMove(), config,
                                                    variant=getattr(policy, "variant", "ours"), video=args.video,
                                                    inset=env_cli.with_inset)
    seconds = {**result.seconds, "tracking": time.perf_counter() - t0}
    kinematic = judge_kinematic(goal, clip_body_track(result.clip))
    summary = {**describe(trial), **result.summary(), "move": move.to_dict(), "kinematic": kinematic.to_dict(),
               "physical": physical.to_dict(), "policy": getattr(policy, "name", str(args.policy)),
               "generator": args.server or args.generator, "modality": config.modality}
    return _finish(args, out, f"{args.task}_seed{args.seed}_dynamic", trial, image, summary, result.clip,
                   result.generated.motion, kinematic, physical, tracked.frames, seconds)


def _announce(args, sampled):
    trial, _ = sampled
    print(f"{args.task} seed {args.seed}: \"{trial.instruction}\" ({trial.goal.prop.kind} "
          f"{np.hypot(trial.goal.prop.x, trial.goal.prop.y):.1f} m ahead)"
          + ("; the prop moves sideways at 1 s" if args.dynamic else ""))
    return sampled


def _finish(args, out: Path, stem: str, trial, image, summary: dict, clip, motion, kinematic, physical,
            frames, seconds: dict) -> int:
    """Write a trial's files (first view, motion, clip, result, video) and print its verdicts."""
    from generation.smpl.formats import save_smpl_motion

    summary["seconds"] = {k: round(v, 3) for k, v in seconds.items()}
    env_cli.write_png(out / f"{stem}_first_view.png", image)
    if motion is not None:
        save_smpl_motion(motion, out / f"{stem}_motion.npz")
    clip.save(out / f"{stem}_clip.npz")
    env_cli.write_json(out / f"{stem}_result.json", json.loads(json.dumps(summary, default=float)))
    written = [out / f"{stem}_result.json"]
    if args.video:
        from agents.evaluate import write_video

        write_video(out / f"{stem}.mp4", caption(frames, trial.instruction, physical, fps=50), fps=50)
        written.insert(0, out / f"{stem}.mp4")
    print(f"reference (kinematic): {'success' if kinematic.success else 'failure'}: {kinematic.reason}")
    print(f"tracked (physics):     {'success' if physical.success else 'failure'}: {physical.reason}")
    print("time: " + ", ".join(f"{k} {v:.2f} s" for k, v in seconds.items()))
    print("written: " + ", ".join(str(p) for p in written))
    return 0


def load_trial_policy(spec: str):
    """The tracking policy of ``--policy``: a checkpoint, or the feedforward baseline."""
    policy = env_cli.load_policy(spec)
    if policy is env_cli.feedforward:
        from agents.policies import FeedforwardPolicy

        policy = FeedforwardPolicy()
    return policy


def caption(frames: list[np.ndarray], instruction: str, verdict, fps: int) -> list[np.ndarray]:
    """Frames with a caption bar: the instruction and the time; the verdict over the last second."""
    from PIL import Image, ImageDraw

    out = []
    last = len(frames) - fps
    for i, frame in enumerate(frames):
        image = Image.fromarray(frame)
        draw = ImageDraw.Draw(image)
        height = image.size[1]
        draw.rectangle((0, height - 22, image.size[0], height), fill=(0, 0, 0))
        text = f'"{instruction}"  t={i / fps:.1f} s'
        if i >= last and verdict is not None:
            text = f"{'SUCCESS' if verdict.success else 'FAILURE'}: {verdict.reason}"
        draw.text((6, height - 18), text, fill=(255, 255, 255))
        out.append(np.asarray(image))
    return out
