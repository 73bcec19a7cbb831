"""``zerowbc evaluator train|score``: train the motion-text evaluator, score real motions against their texts.

    zerowbc evaluator train --dataset DIR --out-dir runs/evaluator [--epochs N] [--resume]
    zerowbc evaluator score --evaluator checkpoints/evaluator_cpu --dataset DIR [--split test]

``score`` prints R@1-3, MM-Dist, Diversity and the FID between the two halves of the split, each as
mean ± 95 % interval over 20 repetitions, against the texts the evaluator was trained on (its
``texts``: the instructions, or the instructions with the placement, ``train --texts placement``).
"""

from __future__ import annotations

import argparse
import json
import sys

from generation.cli_common import load_motions, run_training, standalone_main, train_config, train_overrides
from generation.data.reader import TEXT_MODES
from zerowbc_envs import cli as env_cli

_OVERRIDES = (("epochs", int), ("batch_size", int), ("lr", float), ("temperature", float), ("seed", int),
              ("torch_threads", int), ("checkpoint_every", int), ("eval_clips", int))


def cmd_train(args: argparse.Namespace) -> int:
    from generation.evaluator import training as tr

    config = train_config(args, train_overrides(args, [*(name for name, _ in _OVERRIDES), "texts"]),
                          saved=tr.saved_config,
                          fresh=lambda o: tr.EvaluatorTrainConfig(**o),
                          default_out_dir=tr.EvaluatorTrainConfig().out_dir)

    def build() -> tr.EvaluatorTrainer:
        return tr.EvaluatorTrainer(config, load_motions(config.dataset, "train", texts=config.texts),
                                   load_motions(config.dataset, "test", texts=config.texts), resume=args.resume)

    return run_training(args, "evaluator", config, checkpoint_name=tr.CHECKPOINT_NAME, run_files=tr.RUN_FILES,
                        build=build, describe=lambda t: f"{len(t.features)} training motions, "
                                                        f"{t.steps_per_epoch} steps per epoch")


def cmd_score(args: argparse.Namespace) -> int:
    from generation.evaluator.model import MotionTextEvaluator
    from generation.evaluator.scoring import score_real

    try:
        evaluator = MotionTextEvaluator.from_pretrained(args.evaluator)
    except ValueError as error:
        raise env_cli.CLIError(str(error)) from error
    motions = load_motions(args.dataset, args.split, args.source, texts=evaluator.config.texts)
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
    train.add_argument("--texts", choices=TEXT_MODES,
                       help="instruction (default) or placement: each text followed by where the prop and goal are")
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
