"""The project's PPO settings as the peer trainers' configs take them, and their shared command line.

``agents.torchrl.train.TrainConfig`` is the reference implementation of the paper's method: the
rsl_rl and skrl configs read their defaults from it (:data:`REFERENCE`), so that the three train
with the same values and a change in one place reaches all of them.
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Sequence
from typing import TypeVar

from agents.torchrl.train import TrainConfig

REFERENCE = TrainConfig()
MODEL = REFERENCE.model
Config = TypeVar("Config")


def parse_peer_args(defaults: Config, prog: str, description: str, budget: str,
                    argv: Sequence[str] | None = None) -> Config:
    """``defaults`` with the command line's budget (``--iterations`` or ``--timesteps``), batch, output,
    seed, curriculum and device; an impossible value is the parser's one-line error."""
    parser = argparse.ArgumentParser(prog=prog, description=description)
    parser.add_argument(f"--{budget}", type=int, default=getattr(defaults, budget))
    parser.add_argument("--num-envs", type=int, default=defaults.num_envs)
    parser.add_argument("--steps-per-env", type=int, default=defaults.steps_per_env)
    parser.add_argument("--out", dest="out_dir", default=defaults.out_dir)
    parser.add_argument("--seed", type=int, default=defaults.seed)
    parser.add_argument("--no-curriculum", dest="curriculum", action="store_false", default=defaults.curriculum)
    parser.add_argument("--device", default=defaults.device)
    values = vars(parser.parse_args(argv))
    try:
        return dataclasses.replace(defaults, **values)
    except ValueError as error:
        parser.error(str(error))
        raise  # unreachable: parser.error exits
