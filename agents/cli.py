"""The ``zerowbc`` command: the environment's commands (demo, motions, render-camera) plus train,
evaluate and export. It lives here because it joins both layers: agents may import zerowbc_envs,
never the reverse.

    zerowbc train --out-dir runs/tracker --iterations 2000 --num-envs 64 [--variant wo_fc] [--resume]
    zerowbc train --out-dir runs/tuned --motions DIR --init-from runs/tracker/checkpoint.pt
    zerowbc evaluate --policy runs/tracker/checkpoint.pt --out runs/tracker/eval [--videos]
    zerowbc export --policy runs/tracker/checkpoint.pt --out runs/tracker/export
    zerowbc play wave_right [--policy PATH|feedforward] [--out video.mp4] [--camera tracking|front34]
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import functools
import logging
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from agents.shipped import default_policy_spec
from zerowbc_envs import cli as env_cli
from zerowbc_envs.tasks.tracking.config import VARIANTS

logger = logging.getLogger(__name__)


def _user_errors(command):
    """Checkpoint files a user names that are missing, corrupt or unsafe: one error line, exit 2."""

    @functools.wraps(command)
    def run(args: argparse.Namespace) -> int:
        from agents.torchrl.checkpoint_io import CheckpointError
        from zerowbc_envs.utils.run_dir import RunFolderError

        try:
            return command(args)
        except (CheckpointError, FileNotFoundError, RunFolderError) as error:
            raise env_cli.CLIError(str(error)) from error

    return run


def _load_policy(spec: str):
    from agents.policies import load_policy

    return load_policy(spec)


def _demo_frames(env):
    from agents.viz import EpisodeRenderer

    return EpisodeRenderer(env)


def _train_overrides(args: argparse.Namespace) -> dict:
    from agents.torchrl.train import TrainConfig

    names = {f.name for f in dataclasses.fields(TrainConfig)}
    overrides = {k: v for k, v in vars(args).items() if k in names and v is not None}
    if "lr_bounds" in overrides:
        overrides["lr_bounds"] = tuple(overrides["lr_bounds"])
    if "start_level" in overrides and args.resume:
        raise env_cli.CLIError("--start-level sets where a new run's curriculum starts; a resumed run keeps the "
                               "levels it has unlocked")
    model = {name: getattr(args, name) for name in ("init_std", "long_horizon") if getattr(args, name, None) is not None}
    if model:
        from agents.torchrl.models import ModelConfig

        if args.resume or getattr(args, "init_from", None):
            flags = " and ".join(f"--{name.replace('_', '-')}" for name in model)
            raise env_cli.CLIError(f"{flags} shape a new policy; a resumed or warm-started run keeps the "
                                   "policy it has")
        try:
            overrides["model"] = ModelConfig(**model)
        except ValueError as error:
            raise env_cli.CLIError(str(error)) from error
    return overrides


def cmd_train(args: argparse.Namespace) -> int:
    from agents.torchrl.train import CHECKPOINT_NAME, TrainConfig, Trainer, TrainingInterrupted
    from zerowbc_envs.utils.run_dir import RunLock, check_new_run, clean_temporary_files

    overrides = _train_overrides(args)
    try:
        if args.resume:
            # Resume exactly: what the command line does not say comes from the run, not the defaults.
            from agents.torchrl.checkpoint_io import load_checkpoint

            out_dir = Path(overrides.get("out_dir", TrainConfig().out_dir))
            saved = load_checkpoint(out_dir / CHECKPOINT_NAME)["config"]
            config = dataclasses.replace(TrainConfig.from_saved(saved), **overrides)
        else:
            config = TrainConfig(**overrides)
    except (TypeError, ValueError) as error:
        raise env_cli.CLIError(str(error)) from error
    # Under torchrun, rank 0 owns the run folder; the others join it once its checks are done
    # (the Trainer's process-group start waits for rank 0).
    main_rank = not config.distributed or os.environ.get("RANK", "0") == "0"
    with RunLock(config.out_dir) if main_rank else contextlib.nullcontext():
        if main_rank:
            for path in clean_temporary_files(config.out_dir):
                logger.info("removed %s, left by an interrupted write", path.name)
            check_new_run(config.out_dir, CHECKPOINT_NAME, resume=args.resume, init_from=config.init_from,
                          force=args.force)
        try:
            trainer = Trainer(config, resume=args.resume)
        except ValueError as error:  # a checkpoint that does not fit this run
            raise env_cli.CLIError(str(error)) from error
        if trainer.iteration >= config.iterations:
            trainer.close()
            raise env_cli.CLIError(f"the run in {config.out_dir} is already at iteration {trainer.iteration}; "
                                   f"pass --iterations above it to continue")
        first, batch = trainer.iteration, config.num_envs * config.steps_per_env * trainer.group.world_size
        report = print if main_rank else (lambda *a, **k: None)
        report(f"zerowbc train: variant {config.variant} from iteration {first} to {config.iterations}, "
              f"{config.num_envs} envs x {config.steps_per_env} steps per iteration, only-positive rewards "
              f"{'on' if config.clip_negative_rewards else 'off'}"
              + (f", on {trainer.group.world_size} ranks" if trainer.group.active else "")
              + f", into {config.out_dir}", flush=True)
        start = time.perf_counter()
        try:
            trainer.train(progress=not args.quiet)
        except TrainingInterrupted as interrupted:
            print(f"zerowbc train: {interrupted}", file=sys.stderr)
            return 130
        finally:
            trainer.close()
    done = trainer.iteration - first
    report(f"zerowbc train: {done} iteration{'s' if done != 1 else ''} ({done * batch:,} env steps) in "
          f"{time.perf_counter() - start:.1f} s, now at iteration {trainer.iteration}; checkpoint "
          f"{Path(config.out_dir) / CHECKPOINT_NAME}", flush=True)
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from agents.evaluate import evaluate, to_markdown, write_results

    env_cli.writable_folder(args.out)
    policy = env_cli.load_policy(args.policy)
    if policy is env_cli.feedforward:
        from agents.policies import FeedforwardPolicy

        policy = FeedforwardPolicy()
    try:
        results = evaluate(policy, motions=args.motions, clips=args.clip, seed=args.seed,
                           video_dir=Path(args.out) / "videos" if args.videos else None,
                           episodes=args.episodes, reset_noise_scale=args.reset_noise_scale,
                           progress=not args.quiet)
    except ValueError as error:
        raise env_cli.CLIError(str(error)) from error
    json_path, _ = write_results(results, args.out)
    print(to_markdown(results))
    print(f"written: {json_path}")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from agents.export import export

    env_cli.writable_folder(args.out)  # before the work: a file or a read-only place is one error line
    onnx_path, manifest_path = export(args.policy, args.out)
    print(f"written: {onnx_path}, {manifest_path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = env_cli.build_parser()
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    # The demo runs the shipped tracker when the checkout has one (`--policy feedforward` for the baseline).
    demo = commands.choices["demo"]
    demo.set_defaults(policy=default_policy_spec())
    next(a for a in demo._actions if a.dest == "policy").help = (
        "'feedforward' (the reference-feedforward baseline) or a policy file "
        f"(default here: {default_policy_spec()})")
    demo.set_defaults(frame_renderer=_demo_frames)  # the reference ghost and labelled targets (agents.viz)

    train = commands.add_parser("train", help="train the asymmetric PPO tracker (TorchRL); checkpoints and resumes")
    train.add_argument("--out-dir", dest="out_dir", help="run folder (checkpoint.pt, history.json, tensorboard/)")
    train.add_argument("--variant", choices=VARIANTS)
    train.add_argument("--motions", help="'builtin', a motion file or a folder")
    train.add_argument("--strict", dest="strict_motions", action="store_true", default=None,
                       help="fail on any unreadable motion file of --motions (default: list them and go on)")
    for name, kind in (("iterations", int), ("num_envs", int), ("steps_per_env", int), ("epochs", int),
                       ("minibatches", int), ("learning_rate", float), ("entropy", float), ("seed", int),
                       ("checkpoint_every", int), ("torch_threads", int), ("collection_threads", int),
                       ("reset_noise_scale", float), ("kl_target", float)):
        train.add_argument(f"--{name.replace('_', '-')}", dest=name, type=kind)
    train.add_argument("--clip-negative-rewards", dest="clip_negative_rewards", action=argparse.BooleanOptionalAction,
                       help="floor every step reward at 0 (only-positive rewards; the paper does not); default: the "
                            "resumed run's setting, else on")
    train.add_argument("--device", help="where the networks and the update run: cpu (default), cuda or cuda:N; "
                                        "physics stays on the CPU unless --physics warp")
    train.add_argument("--physics", choices=["mujoco", "warp"],
                       help="mujoco (default: C MuJoCo on the CPU cores) or warp (MuJoCo Warp worlds on --device, "
                            "the env stepping there)")
    train.add_argument("--kl-adapt", dest="kl_adapt", choices=["minibatch", "update"],
                       help="adapt the learning rate after every minibatch (rsl_rl, default) or once per iteration "
                            "on the mean KL")
    train.add_argument("--distributed", action=argparse.BooleanOptionalAction, default=None,
                       help="data-parallel under torchrun, e.g. `torchrun --nproc-per-node 2 -m agents.cli train "
                            "--distributed ...` (gloo on CPU, NCCL with --device cuda); --num-envs is per rank; "
                            "--no-distributed resumes such a run in one process")
    train.add_argument("--init-std", dest="init_std", type=float,
                       help="a new policy's initial action std (default 1.0, the field's; the early penalties grow "
                            "with its square)")
    train.add_argument("--long-horizon", dest="long_horizon", metavar="{encoder,flat}",
                       help="how the actor reads the long-horizon targets: through the future-motion encoder "
                            "(default, the paper's) or flat into its MLP (the plain MLP actor)")
    train.add_argument("--lr-bounds", dest="lr_bounds", type=float, nargs=2, metavar=("LOW", "HIGH"),
                       help="range of the KL-adaptive learning rate")
    train.add_argument("--start-level", dest="start_level", type=int, metavar="RATING",
                       help="progressive exposure starts with the clips rated up to RATING unlocked (default: the "
                            "lowest rating present; for a warm start that holds the easy levels)")
    train.add_argument("--level-iterations", dest="level_iterations", type=int, metavar="N",
                       help="unlock the next difficulty level after N iterations at the current one whatever the "
                            "metrics (default 2000; 0: by the MPJPE/MPJAE thresholds only)")
    train.add_argument("--resume", action="store_true", help="continue the run in --out-dir exactly")
    train.add_argument("--force", action="store_true",
                       help="start a new run in an --out-dir that holds one (its checkpoint and logs are removed)")
    train.add_argument("--init-from", dest="init_from",
                       help="start a new run from another run's checkpoint.pt (model, optimizer, normalizers)")
    train.set_defaults(run=_user_errors(cmd_train))

    evaluate = commands.add_parser("evaluate", help="run a policy deterministically over a motion set")
    # The same default as the demo's: the shipped tracker when the checkout has one.
    evaluate.add_argument("--policy", default=default_policy_spec(),
                          help=f"'feedforward' or a checkpoint path (default here: {default_policy_spec()})")
    evaluate.add_argument("--motions", default="builtin")
    evaluate.add_argument("--clip", action="append", help="evaluate only this clip (repeatable)")
    evaluate.add_argument("--seed", type=int, default=0)
    evaluate.add_argument("--out", default="outputs/evaluation")
    evaluate.add_argument("--videos", action="store_true", help="also write one video per clip")
    evaluate.add_argument("--episodes", type=int, default=1, help="episodes per clip (needs --reset-noise-scale)")
    evaluate.add_argument("--reset-noise-scale", dest="reset_noise_scale", type=float, default=0.0,
                          help="perturb each start state by the training reset noise times this (default 0)")
    evaluate.set_defaults(run=_user_errors(cmd_evaluate))

    export = commands.add_parser("export", help="write policy.onnx and its layout manifest policy.json")
    export.add_argument("--policy", required=True, help="checkpoint path")
    export.add_argument("--out", default="outputs/export")
    export.set_defaults(run=_user_errors(cmd_export))

    from generation.evaluator.cli import add_parser as add_evaluator_commands
    from generation.tokenizer.cli import add_parser as add_tokenizer_commands
    from generation.vlm.cli import add_parser as add_vlm_commands

    add_tokenizer_commands(commands)
    add_evaluator_commands(commands)
    add_vlm_commands(commands)

    from generation.server.cli import add_parser as add_serve_command

    add_serve_command(commands)

    from agents.run_task import add_parser as add_run_command

    add_run_command(commands)

    from agents.play import add_parser as add_play_command

    add_play_command(commands)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    env_cli.register_policy_loader(_load_policy)
    return env_cli.main(argv, parser=build_parser())


if __name__ == "__main__":
    sys.exit(main())
