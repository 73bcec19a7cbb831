"""``zerowbc vlm train``: fine-tune the motion generator on a built dataset, stage 1 then stage 2.

    zerowbc vlm train --dataset DIR --preset stage1 --motion-tokenizer checkpoints/tokenizer_cpu
    zerowbc vlm train --dataset DIR --preset stage2 [--model runs/vlm_stage1/final]
    zerowbc vlm train --out-dir runs/vlm_stage1 --resume [--epochs N]
    zerowbc vlm ground --dataset DIR [--out-dir runs/vlm_ground]      # stage 0 for the tiny model (grounding.py)

``--resume`` takes every setting from the run's checkpoint; flags given with it override (``--epochs``
to extend a run). Bad input is one error line and exit status 2; Ctrl-C writes a checkpoint of the
last finished step and exits with 130.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from generation.cli_common import run_training, standalone_main, train_config, train_overrides
from zerowbc_envs import cli as env_cli

logger = logging.getLogger(__name__)

_OVERRIDES = (("stage", str), ("model", str), ("modality", str), ("motion_tokenizer", str), ("epochs", int), ("batch_size", int),
              ("grad_accumulation", int), ("lr", float), ("weight_decay", float), ("warmup_steps", int),
              ("schedule", str), ("grad_clip", float), ("precision", str), ("train_mode", str), ("lora_rank", int),
              ("lora_alpha", int), ("text_vocab_size", int), ("device", str), ("seed", int), ("torch_threads", int),
              ("checkpoint_every", int), ("max_train_samples", int), ("target_weight", float),
              ("endpoint_weight", float))


def cmd_train(args: argparse.Namespace) -> int:
    from generation.vlm import training as tr

    overrides = train_overrides(args, [name for name, _ in _OVERRIDES])
    if args.source:
        overrides["sources"] = tuple(args.source)
    if args.no_paraphrases:
        overrides["paraphrases"] = False
    if args.gradient_checkpointing:
        overrides["gradient_checkpointing"] = True
    config = train_config(args, overrides, saved=tr.saved_config,
                          fresh=lambda o: tr.VLMTrainConfig.preset(args.preset, **o),
                          default_out_dir=tr.TRAIN_PRESETS[args.preset].out_dir)
    # The starting folders are checked before the run folder is touched, too.
    if not args.resume and config.model not in tr.NEW_MODELS and not (Path(config.model) / "config.json").is_file():
        raise env_cli.CLIError(f"--model {config.model} is not a model folder (no config.json); stage 2 starts "
                               f"from a stage-1 run's final/ folder")
    if not args.resume and config.motion_tokenizer and not Path(config.motion_tokenizer).is_dir():
        raise env_cli.CLIError(f"--motion-tokenizer {config.motion_tokenizer}: no such folder (a VQ-VAE trained by "
                               f"`zerowbc tokenizer train`)")

    def describe(trainer: tr.VLMTrainer) -> str:
        trained = sum(p.numel() for p in trainer.parameters.values())
        total = sum(p.numel() for p in trainer.generator.model.parameters())
        return (f"{config.stage} from {trainer.start_folder}, {len(trainer.rows)} rows of {'+'.join(config.sources)}, "
                f"{trainer.steps_per_epoch} steps per epoch, {trained / 1e6:.2f} M of {total / 1e6:.2f} M parameters "
                f"trained")

    status = run_training(args, "vlm", config, checkpoint_name=tr.CHECKPOINT_NAME, run_files=tr.RUN_FILES,
                          build=lambda: tr.VLMTrainer(config, resume=args.resume), describe=describe)
    if status == 0:
        logger.info("trained generator written to %s", Path(config.out_dir) / tr.FINAL_DIR)
    return status


_GROUND_OVERRIDES = (("motion_tokenizer", str), ("text_vocab_size", int), ("epochs", int), ("batch_size", int),
                     ("lr", float), ("warmup_steps", int), ("seed", int), ("torch_threads", int),
                     ("checkpoint_every", int), ("eval_samples", int), ("max_train_samples", int))


def cmd_ground(args: argparse.Namespace) -> int:
    from generation.vlm import grounding as gr

    overrides = train_overrides(args, [name for name, _ in _GROUND_OVERRIDES])
    if args.source:
        overrides["sources"] = tuple(args.source)
    config = train_config(args, overrides, saved=gr.saved_config, fresh=lambda o: gr.GroundingConfig(**o),
                          default_out_dir=gr.GroundingConfig().out_dir)
    if not args.resume and not Path(config.motion_tokenizer).is_dir():
        raise env_cli.CLIError(f"--motion-tokenizer {config.motion_tokenizer}: no such folder (a VQ-VAE trained by "
                               f"`zerowbc tokenizer train`)")
    status = run_training(args, "vlm", config, checkpoint_name=gr.CHECKPOINT_NAME, run_files=gr.RUN_FILES,
                          build=lambda: gr.GroundingTrainer(config, resume=args.resume),
                          describe=lambda t: f"grounding pretraining of the tiny vision tower, {len(t.rows)} "
                                             f"training images of {'+'.join(config.sources)}, {t.steps_per_epoch} "
                                             f"steps per epoch")
    if status == 0:
        logger.info("grounded model written to %s; train stage 1 from it with --model", Path(config.out_dir) /
                    gr.FINAL_DIR)
    return status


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

    ground = sub.add_parser("ground", help="stage 0: grounding pretraining of the tiny model's vision tower "
                                           "(where each prop kind is, per image token)")
    ground.add_argument("--dataset", help="dataset folder (python -m generation.data.dataset)")
    ground.add_argument("--out-dir", dest="out_dir", help="run folder (default: runs/vlm_ground)")
    for name, kind in _GROUND_OVERRIDES:
        ground.add_argument(f"--{name.replace('_', '-')}", dest=name, type=kind)
    ground.add_argument("--source", action="append", choices=["ego_interaction", "ego_general"],
                        help="images of this source (repeatable; default: both)")
    ground.add_argument("--resume", action="store_true", help="continue the run in --out-dir exactly")
    ground.add_argument("--force", action="store_true", help="replace a run that --out-dir already holds")
    ground.set_defaults(run=cmd_ground)


def main(argv: list[str] | None = None) -> int:
    return standalone_main("vlm", add_parser, argv)


if __name__ == "__main__":
    sys.exit(main())
