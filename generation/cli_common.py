"""What the generation commands share: running one outside ``zerowbc`` (``python -m generation.tokenizer``)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from zerowbc_envs import cli as env_cli


def standalone_main(command: str, add_parser: Callable[[argparse._SubParsersAction], None],
                    argv: Sequence[str] | None = None) -> int:
    """``zerowbc <command> ...`` with only that command's parser; errors are one line, exit status 2."""
    parser = argparse.ArgumentParser(prog="zerowbc")
    parser.add_argument("-q", "--quiet", action="store_true", help="log warnings only")
    add_parser(parser.add_subparsers(dest="command"))
    argv = list(sys.argv[1:] if argv is None else argv)
    quiet = [a for a in argv[:1] if a in ("-q", "--quiet")]  # the global flag goes before the command
    return env_cli.main([*quiet, command, *argv[len(quiet):]], parser=parser)
