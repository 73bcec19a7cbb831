"""What the generation commands share: a training command's steps, and running one outside ``zerowbc``.

Every ``zerowbc <model> train`` (tokenizer, evaluator, vlm) goes the same way:
:func:`train_config` builds the config (from the run's checkpoint with ``--resume``, the flags given
overriding it) and checks the dataset before any folder is touched; :func:`run_training` takes the
run folder's lock, clears what a killed write left, refuses to start over a run unless asked,
builds the trainer and trains. Bad input is one line with exit status 2, Ctrl-C exit status 130.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import sys
from collections.abc import Callable, Sequence
from typing import Any

from zerowbc_envs import cli as env_cli

logger = logging.getLogger(__name__)


def train_overrides(args: argparse.Namespace, names: Sequence[str]) -> dict[str, Any]:
    """The config fields among ``names`` (plus dataset and out_dir) that the command line gave."""
    fields = (*names, "dataset", "out_dir")
    return {name: getattr(args, name) for name in fields if getattr(args, name, None) is not None}


def train_config(args: argparse.Namespace, overrides: dict[str, Any], *, saved: Callable[[str], Any],
                 fresh: Callable[[dict[str, Any]], Any], default_out_dir: str):
    """The run's config: the checkpoint's with ``--resume`` (flags override it), else ``fresh(overrides)``."""
    from generation.data.reader import split_files

    try:
        if args.resume:
            config = dataclasses.replace(saved(overrides.get("out_dir", default_out_dir)), **overrides)
        else:
            config = fresh(overrides)
        if not config.dataset:
            raise ValueError("--dataset is required (a folder built by `python -m generation.data.dataset`)")
        split_files(config.dataset, "train")  # a missing dataset fails before the run folder is touched
    except (TypeError, ValueError, FileNotFoundError) as error:  # DatasetError and StateError included
        raise env_cli.CLIError(str(error)) from error
    return config


def load_motions(dataset: str, split: str, sources: Sequence[str] | None = None, texts: str = "instruction"):
    from generation.data.reader import DatasetError, read_motions

    try:
        return read_motions(dataset, split, sources=sources, texts=texts)
    except DatasetError as error:
        raise env_cli.CLIError(str(error)) from error


def run_training(args: argparse.Namespace, command: str, config: Any, *, checkpoint_name: str,
                 run_files: tuple[str, ...], build: Callable[[], Any], describe: Callable[[Any], str]) -> int:
    """Lock and check the run folder, ``build()`` the trainer, log ``describe(trainer)``, train."""
    from generation.train_loop import TrainingInterrupted
    from zerowbc_envs.utils.run_dir import RunFolderError, RunLock, check_new_run, clean_temporary_files

    logging.getLogger("generation").setLevel(logging.WARNING if args.quiet else logging.INFO)
    try:
        with RunLock(config.out_dir):
            for path in clean_temporary_files(config.out_dir):
                logger.info("removed %s, left by an interrupted write", path.name)
            check_new_run(config.out_dir, checkpoint_name, resume=args.resume, init_from=None, force=args.force,
                          run_files=run_files)
            trainer = build()
            if trainer.step >= trainer.total_steps:
                raise env_cli.CLIError(f"the run in {config.out_dir} is already at step {trainer.step} of "
                                       f"{trainer.total_steps}; pass --epochs above {config.epochs} to continue")
            logger.info("%s: %s, step %d of %d, in %s", command, describe(trainer), trainer.step, trainer.total_steps,
                        config.out_dir)
            try:
                trainer.train(progress=not args.quiet)
            except TrainingInterrupted as interrupted:
                print(f"zerowbc {command} train: {interrupted}", file=sys.stderr)
                return 130
    # A checkpoint or model folder that does not fit (StateError, VocabError, DatasetError are ValueErrors).
    except (RunFolderError, FileNotFoundError, ValueError) as error:
        raise env_cli.CLIError(str(error)) from error
    return 0


def standalone_main(command: str, add_parser: Callable[[argparse._SubParsersAction], None],
                    argv: Sequence[str] | None = None) -> int:
    """``zerowbc <command> ...`` with only that command's parser; errors are one line, exit status 2."""
    parser = argparse.ArgumentParser(prog="zerowbc")
    parser.add_argument("-q", "--quiet", action="store_true", help="log warnings only")
    add_parser(parser.add_subparsers(dest="command"))
    argv = list(sys.argv[1:] if argv is None else argv)
    quiet = [a for a in argv[:1] if a in ("-q", "--quiet")]  # the global flag goes before the command
    return env_cli.main([*quiet, command, *argv[len(quiet):]], parser=parser)


def read_input(what: str, load: Callable[[], Any]) -> Any:
    """``load()``, with a folder or file it cannot read (a ValueError or OSError: a dataset that is not one, a
    model folder without its config) raised as the CLIError that :func:`benchmark_main` prints as one line."""
    try:
        return load()
    except (ValueError, OSError) as error:
        raise env_cli.CLIError(f"{what}: {error}") from error


def benchmark_main(name: str, main: Callable[[], int]) -> int:
    """A benchmark script's entry point: bad input (:class:`~zerowbc_envs.cli.CLIError`) is one line on
    stderr and exit status 2, without a traceback."""
    try:
        return main()
    except env_cli.CLIError as error:
        print(f"{name}: error: {error}", file=sys.stderr)
        return 2
