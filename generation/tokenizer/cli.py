"""``zerowbc tokenizer train|evaluate``: train the VQ-VAE on a built dataset, measure its reconstruction.

    zerowbc tokenizer train --dataset DIR --out-dir runs/tokenizer [--preset cpu] [--epochs N] [--resume]
    zerowbc tokenizer evaluate --tokenizer runs/tokenizer/tokenizer --dataset DIR [--split test]

``train --resume`` takes every setting from the run's checkpoint; flags given with it override
(``--epochs`` to extend a run). Bad input is one error line and exit status 2; Ctrl-C writes a
checkpoint of the last finished step and exits with 130.
"""

from __future__ import annotations

import argparse
import json
import sys

from generation.cli_common import load_motions, run_training, standalone_main, train_config, train_overrides
from zerowbc_envs import cli as env_cli

_OVERRIDES = (("epochs", int), ("batch_size", int), ("window", int), ("lr", float), ("seed", int),
              ("torch_threads", int), ("checkpoint_every", int), ("eval_every", int), ("eval_clips", int),
              ("max_train_clips", int), ("device", str))


def cmd_train(args: argparse.Namespace) -> int:
    from generation.tokenizer import training as tr

    config = train_config(args, train_overrides(args, [name for name, _ in _OVERRIDES]), saved=tr.saved_config,
                          fresh=lambda o: tr.TokenizerTrainConfig.preset(args.preset, **o),
                          default_out_dir=tr.TokenizerTrainConfig().out_dir)

    def build() -> tr.TokenizerTrainer:
        return tr.TokenizerTrainer(config, load_motions(config.dataset, "train"), load_motions(config.dataset, "test"),
                                   resume=args.resume)

    return run_training(args, "tokenizer", config, checkpoint_name=tr.CHECKPOINT_NAME, run_files=tr.RUN_FILES,
                        build=build, describe=lambda t: f"{config.model} preset, {len(t.data.lengths)} training "
                                                        f"clips, {t.steps_per_epoch} steps per epoch")


def cmd_evaluate(args: argparse.Namespace) -> int:
    from generation.tokenizer.metrics import reconstruction_metrics
    from generation.tokenizer.pretrained import load_pretrained

    try:
        model = load_pretrained(args.tokenizer)
    except ValueError as error:
        raise env_cli.CLIError(str(error)) from error
    motions = load_motions(args.dataset, args.split, args.source)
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

