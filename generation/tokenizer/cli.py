"""``zerowbc tokenizer train|evaluate``: train the VQ-VAE on a built dataset, measure its reconstruction.

    zerowbc tokenizer train --dataset DIR --out-dir runs/tokenizer [--preset cpu] [--epochs N] [--resume]
    zerowbc tokenizer evaluate --tokenizer runs/tokenizer/tokenizer --dataset DIR [--split test]

``train --resume`` takes every setting from the run's checkpoint; flags given with it override
(``--epochs`` to extend a run). Bad input is one error line and exit status 2; Ctrl-C writes a
checkpoint of the last finished step and exits with 130.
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

_OVERRIDES = (("epochs", int), ("batch_size", int), ("window", int), ("lr", float), ("seed", int),
              ("torch_threads", int), ("checkpoint_every", int), ("eval_every", int), ("eval_clips", int),
              ("max_train_clips", int), ("device", str))


def _load_motions(dataset: str, split: str, sources: list[str] | None = None):
    from generation.data.reader import DatasetError, read_motions

    try:
        return read_motions(dataset, split, sources=sources)
    except DatasetError as error:
        raise env_cli.CLIError(str(error)) from error


def cmd_train(args: argparse.Namespace) -> int:
    from generation.tokenizer import training as tr
    from generation.training_state import StateError
    from zerowbc_envs.utils.run_dir import RunFolderError, RunLock, check_new_run, clean_temporary_files

    logging.getLogger("generation").setLevel(logging.WARNING if args.quiet else logging.INFO)
    overrides = {name: getattr(args, name) for name, _ in _OVERRIDES if getattr(args, name) is not None}
    for name in ("dataset", "out_dir"):
        if getattr(args, name) is not None:
            overrides[name] = getattr(args, name)
    try:
        if args.resume:
            base = tr.saved_config(overrides.get("out_dir", tr.TokenizerTrainConfig().out_dir))
            config = dataclasses.replace(base, **overrides)
        else:
            config = tr.TokenizerTrainConfig.preset(args.preset, **overrides)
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
            for path in clean_temporary_files(config.out_dir):
                logger.info("removed %s, left by an interrupted write", path.name)
            check_new_run(config.out_dir, tr.CHECKPOINT_NAME, resume=args.resume, init_from=None, force=args.force,
                          run_files=tr.RUN_FILES)
            train = _load_motions(config.dataset, "train")
            heldout = _load_motions(config.dataset, "test")
            trainer = tr.TokenizerTrainer(config, train, heldout, resume=args.resume)
            if trainer.step >= trainer.total_steps:
                raise env_cli.CLIError(f"the run in {config.out_dir} is already at step {trainer.step} of "
                                       f"{trainer.total_steps}; pass --epochs above {config.epochs} to continue")
            logger.info("tokenizer %s: %d training clips, %d steps per epoch, step %d of %d, in %s", config.model,
                        len(trainer.data.lengths), trainer.steps_per_epoch, trainer.step, trainer.total_steps, config.out_dir)
            try:
                trainer.train(progress=not args.quiet)
            except TrainingInterrupted as interrupted:
                print(f"zerowbc tokenizer train: {interrupted}", file=sys.stderr)
                return 130
    except (StateError, RunFolderError, FileNotFoundError) as error:
        raise env_cli.CLIError(str(error)) from error
    except ValueError as error:  # a config that does not fit the data (window, device)
        raise env_cli.CLIError(str(error)) from error
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from generation.tokenizer.metrics import reconstruction_metrics
    from generation.tokenizer.pretrained import load_pretrained

    try:
        model = load_pretrained(args.tokenizer)
    except ValueError as error:
        raise env_cli.CLIError(str(error)) from error
    motions = _load_motions(args.dataset, args.split, args.source)
    if args.max_clips:
        motions = motions[: args.max_clips]
    metrics = reconstruction_metrics(model, motions)
    print(json.dumps({"tokenizer": str(args.tokenizer), "split": args.split, "clips": len(motions), **metrics},
                     indent=1))
    return 0


def add_parser(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser("tokenizer", help="train and evaluate the VQ-VAE motion tokenizer")
    sub = parser.add_subparsers(dest="tokenizer_command", required=True)
    train = sub.add_parser("train", help="train on a built dataset's train split; checkpoints and resumes exactly")
    train.add_argument("--dataset", help="dataset folder (python -m generation.data.dataset)")
    train.add_argument("--out-dir", dest="out_dir", help="run folder (default: runs/tokenizer)")
    from generation.tokenizer.training import TRAIN_PRESETS

    train.add_argument("--preset", choices=sorted(TRAIN_PRESETS), default="cpu",
                       help="model and schedule (default: %(default)s; 'paper' is the paper's table, for a GPU)")
    for name, kind in _OVERRIDES:
        train.add_argument(f"--{name.replace('_', '-')}", dest=name, type=kind)
    train.add_argument("--resume", action="store_true", help="continue the run in --out-dir exactly")
    train.add_argument("--force", action="store_true", help="replace a run that --out-dir already holds")
    train.set_defaults(run=cmd_train)

    evaluate = sub.add_parser("evaluate", help="reconstruction MPJPE, root error, foot slide and code usage")
    evaluate.add_argument("--tokenizer", required=True, help="a save_pretrained folder")
    evaluate.add_argument("--dataset", required=True)
    evaluate.add_argument("--split", default="test", choices=["train", "test", "zero_shot"])
    evaluate.add_argument("--source", action="append", choices=["ego_interaction", "ego_general", "text_only"],
                          help="only this source (repeatable)")
    evaluate.add_argument("--max-clips", dest="max_clips", type=int, default=0)
    evaluate.set_defaults(run=cmd_evaluate)


def main(argv: list[str] | None = None) -> int:
    return standalone_main("tokenizer", add_parser, argv)


if __name__ == "__main__":
    sys.exit(main())

