"""``zerowbc evaluator train|score``: train the motion-text evaluator, score real motions against their texts.

    zerowbc evaluator train --dataset DIR --out-dir runs/evaluator [--epochs N] [--resume]
    zerowbc evaluator score --evaluator checkpoints/evaluator_cpu --dataset DIR [--split test]

``score`` prints R@1-3, MM-Dist, Diversity and the FID between the two halves of the split, each as
mean ± 95 % interval over 20 repetitions.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import sys

from generation.cli_common import standalone_main
from generation.train_loop import TrainingInterrupted
from zerowbc_envs import cli as env_cli

logger = logging.getLogger(__name__)

_OVERRIDES = (("epochs", int), ("batch_size", int), ("lr", float), ("temperature", float), ("seed", int),
              ("torch_threads", int), ("checkpoint_every", int), ("eval_clips", int))


def _motions(dataset: str, split: str, sources=None):
    from generation.data.reader import DatasetError, read_motions

    try:
        return read_motions(dataset, split, sources=sources)
    except DatasetError as error:
        raise env_cli.CLIError(str(error)) from error


def cmd_train(args: argparse.Namespace) -> int:
    from generation.evaluator import training as tr
    from generation.training_state import StateError
    from zerowbc_envs.utils.run_dir import RunFolderError, RunLock, check_new_run, clean_temporary_files

    logging.getLogger("generation").setLevel(logging.WARNING if args.quiet else logging.INFO)
    overrides = {name: getattr(args, name) for name, _ in _OVERRIDES if getattr(args, name) is not None}
    for name in ("dataset", "out_dir"):
        if getattr(args, name) is not None:
            overrides[name] = getattr(args, name)
    try:
        if args.resume:
            config = dataclasses.replace(tr.saved_config(overrides.get("out_dir", tr.EvaluatorTrainConfig().out_dir)),
                                         **overrides)
        else:
            config = tr.EvaluatorTrainConfig(**overrides)
        if not config.dataset:
            raise ValueError("--dataset is required (a folder built by `python -m generation.data.dataset`)")
    except (TypeError, ValueError, FileNotFoundError) as error:
        raise env_cli.CLIError(str(error)) from error
    from generation.data.reader import DatasetError, split_files

    try:  # the dataset is checked before the run folder is touched
        split_files(config.dataset, "train")
    except DatasetError as error:
        raise env_cli.CLIError(str(error)) from error
    try:
        with RunLock(config.out_dir):
            clean_temporary_files(config.out_dir)
            check_new_run(config.out_dir, tr.CHECKPOINT_NAME, resume=args.resume, init_from=None, force=args.force,
                          run_files=tr.RUN_FILES)
            trainer = tr.EvaluatorTrainer(config, _motions(config.dataset, "train"), _motions(config.dataset, "test"),
                                          resume=args.resume)
            if trainer.step >= trainer.total_steps:
                raise env_cli.CLIError(f"the run in {config.out_dir} is already at step {trainer.step}; "
                                       f"pass --epochs above {config.epochs} to continue")
            logger.info("evaluator: %d training motions, %d steps per epoch, step %d of %d", len(trainer.features),
                        trainer.steps_per_epoch, trainer.step, trainer.total_steps)
            try:
                trainer.train(progress=not args.quiet)
            except TrainingInterrupted as interrupted:
                print(f"zerowbc evaluator train: {interrupted}", file=sys.stderr)
                return 130
    except (StateError, RunFolderError, FileNotFoundError, ValueError) as error:
        raise env_cli.CLIError(str(error)) from error
    return 0


def cmd_score(args: argparse.Namespace) -> int:
    from generation.evaluator.model import MotionTextEvaluator
    from generation.evaluator.scoring import score_real

    try:
        evaluator = MotionTextEvaluator.from_pretrained(args.evaluator)
    except ValueError as error:
        raise env_cli.CLIError(str(error)) from error
    motions = _motions(args.dataset, args.split, args.source)
    try:
        report = score_real(evaluator, motions, repetitions=args.repetitions, seed=args.seed)
    except ValueError as error:
        raise env_cli.CLIError(str(error)) from error
    print(json.dumps({"evaluator": str(args.evaluator), "split": args.split, "motions": len(motions),
                      **{k: {"mean": v.mean, "ci95": v.half} for k, v in report.items()}}, indent=1))
    return 0


def add_parser(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser("evaluator", help="train the motion-text evaluator; score motions against texts")
    sub = parser.add_subparsers(dest="evaluator_command", required=True)
    train = sub.add_parser("train", help="contrastive training on a built dataset's train split (exact resume)")
    train.add_argument("--dataset")
    train.add_argument("--out-dir", dest="out_dir", help="run folder (default: runs/evaluator)")
    for name, kind in _OVERRIDES:
        train.add_argument(f"--{name.replace('_', '-')}", dest=name, type=kind)
    train.add_argument("--resume", action="store_true")
    train.add_argument("--force", action="store_true", help="replace a run that --out-dir already holds")
    train.set_defaults(run=cmd_train)

    score = sub.add_parser("score", help="R-precision, MM-Dist, Diversity, FID between halves of real motions")
    score.add_argument("--evaluator", required=True, help="a save_pretrained folder")
    score.add_argument("--dataset", required=True)
    score.add_argument("--split", default="test", choices=["train", "test", "zero_shot"])
    score.add_argument("--source", action="append", choices=["ego_interaction", "ego_general", "text_only"])
    score.add_argument("--repetitions", type=int, default=20)
    score.add_argument("--seed", type=int, default=0)
    score.set_defaults(run=cmd_score)


def main(argv: list[str] | None = None) -> int:
    return standalone_main("evaluator", add_parser, argv)


if __name__ == "__main__":
    sys.exit(main())
