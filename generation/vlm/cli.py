"""``zerowbc vlm train``: fine-tune the motion generator on a built dataset, stage 1 then stage 2.

    zerowbc vlm train --dataset DIR --preset stage1 --motion-tokenizer checkpoints/tokenizer_cpu
    zerowbc vlm train --dataset DIR --preset stage2 [--model runs/vlm_stage1/final]
    zerowbc vlm train --out-dir runs/vlm_stage1 --resume [--epochs N]

``--resume`` takes every setting from the run's checkpoint; flags given with it override (``--epochs``
to extend a run). Bad input is one error line and exit status 2; Ctrl-C writes a checkpoint of the
last finished step and exits with 130.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import sys
from pathlib import Path

from generation.cli_common import standalone_main
from generation.train_loop import TrainingInterrupted
from zerowbc_envs import cli as env_cli

logger = logging.getLogger(__name__)

_OVERRIDES = (("stage", str), ("model", str), ("motion_tokenizer", str), ("epochs", int), ("batch_size", int),
              ("grad_accumulation", int), ("lr", float), ("weight_decay", float), ("warmup_steps", int),
              ("schedule", str), ("grad_clip", float), ("precision", str), ("train_mode", str), ("lora_rank", int),
              ("lora_alpha", int), ("text_vocab_size", int), ("device", str), ("seed", int), ("torch_threads", int),
              ("checkpoint_every", int), ("max_train_samples", int))


def cmd_train(args: argparse.Namespace) -> int:
    from generation.data.reader import DatasetError, split_files
    from generation.training_state import StateError
    from generation.vlm import training as tr
    from generation.vlm.vocab import VocabError
    from zerowbc_envs.utils.run_dir import RunFolderError, RunLock, check_new_run, clean_temporary_files

    logging.getLogger("generation").setLevel(logging.WARNING if args.quiet else logging.INFO)
    overrides = {name: getattr(args, name) for name, _ in _OVERRIDES if getattr(args, name) is not None}
    for name in ("dataset", "out_dir"):
        if getattr(args, name) is not None:
            overrides[name] = getattr(args, name)
    if args.source:
        overrides["sources"] = tuple(args.source)
    if args.no_paraphrases:
        overrides["paraphrases"] = False
    if args.gradient_checkpointing:
        overrides["gradient_checkpointing"] = True
    try:
        if args.resume:
            base = tr.saved_config(overrides.get("out_dir", tr.TRAIN_PRESETS[args.preset].out_dir))
            config = dataclasses.replace(base, **overrides)
        else:
            config = tr.VLMTrainConfig.preset(args.preset, **overrides)
        if not config.dataset:
            raise ValueError("--dataset is required (a folder built by `python -m generation.data.dataset`)")
        split_files(config.dataset, "train")  # a missing dataset or model fails before the run folder is touched
        if not args.resume and config.model != "tiny" and not (Path(config.model) / "config.json").is_file():
            raise ValueError(f"--model {config.model} is not a model folder (no config.json); stage 2 starts "
                             f"from a stage-1 run's final/ folder")
        if not args.resume and config.motion_tokenizer and not Path(config.motion_tokenizer).is_dir():
            raise ValueError(f"--motion-tokenizer {config.motion_tokenizer}: no such folder (a VQ-VAE trained by "
                             f"`zerowbc tokenizer train`)")
    except (TypeError, ValueError, FileNotFoundError) as error:  # DatasetError and StateError included
        raise env_cli.CLIError(str(error)) from error
    try:
        with RunLock(config.out_dir):
            for path in clean_temporary_files(config.out_dir):
                logger.info("removed %s, left by an interrupted write", path.name)
            check_new_run(config.out_dir, tr.CHECKPOINT_NAME, resume=args.resume, init_from=None, force=args.force,
                          run_files=tr.RUN_FILES)
            trainer = tr.VLMTrainer(config, resume=args.resume)
            if trainer.step >= trainer.total_steps:
                raise env_cli.CLIError(f"the run in {config.out_dir} is already at step {trainer.step} of "
                                       f"{trainer.total_steps}; pass --epochs above {config.epochs} to continue")
            trained = sum(p.numel() for p in trainer.parameters.values())
            total = sum(p.numel() for p in trainer.generator.model.parameters())
            logger.info("vlm %s from %s: %d rows of %s, %d steps per epoch, step %d of %d, %.2f M of %.2f M "
                        "parameters trained, in %s", config.stage, trainer.start_folder, len(trainer.rows),
                        "+".join(config.sources), trainer.steps_per_epoch, trainer.step, trainer.total_steps,
                        trained / 1e6, total / 1e6, config.out_dir)
            try:
                trainer.train(progress=not args.quiet)
            except TrainingInterrupted as interrupted:
                print(f"zerowbc vlm train: {interrupted}", file=sys.stderr)
                return 130
    except (StateError, RunFolderError, DatasetError, VocabError, FileNotFoundError) as error:
        raise env_cli.CLIError(str(error)) from error
    except ValueError as error:  # a config that does not fit the data or the model folder
        raise env_cli.CLIError(str(error)) from error
    logger.info("trained generator written to %s", trainer.out_dir / tr.FINAL_DIR)
    return 0


def add_parser(commands: argparse._SubParsersAction) -> None:
    from generation.data.reader import SOURCES
    from generation.vlm.training import TRAIN_PRESETS

    parser = commands.add_parser("vlm", help="fine-tune the motion generator (Qwen2.5-VL + motion tokens)")
    sub = parser.add_subparsers(dest="vlm_command", required=True)
    train = sub.add_parser("train", help="fine-tune on a built dataset's train split; checkpoints and resumes exactly")
    train.add_argument("--dataset", help="dataset folder (python -m generation.data.dataset)")
    train.add_argument("--out-dir", dest="out_dir", help="run folder (default: the preset's, runs/vlm_stage1 ...)")
    train.add_argument("--preset", choices=sorted(TRAIN_PRESETS), default="stage1",
                       help="stage, model and schedule (default: %(default)s; qwen-* are the 3B on a GPU)")
    for name, kind in _OVERRIDES:
        train.add_argument(f"--{name.replace('_', '-')}", dest=name, type=kind)
    train.add_argument("--source", action="append", choices=list(SOURCES),
                       help="train on this source (repeatable; default: the stage's)")
    train.add_argument("--no-paraphrases", dest="no_paraphrases", action="store_true",
                       help="always the row's instruction, never a random paraphrase")
    train.add_argument("--gradient-checkpointing", dest="gradient_checkpointing", action="store_true")
    train.add_argument("--resume", action="store_true", help="continue the run in --out-dir exactly")
    train.add_argument("--force", action="store_true", help="replace a run that --out-dir already holds")
    train.set_defaults(run=cmd_train)


def main(argv: list[str] | None = None) -> int:
    return standalone_main("vlm", add_parser, argv)


if __name__ == "__main__":
    sys.exit(main())
