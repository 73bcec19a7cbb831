"""The project's PPO settings as the peer trainers' configs take them, and their shared command line.

``agents.torchrl.train.TrainConfig`` is the reference implementation of the paper's method: the
rsl_rl and skrl configs read their defaults from it (:data:`REFERENCE`), so that the three train
with the same values and a change in one place reaches all of them.
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar, TypeVar

from agents.torchrl.train import TrainConfig
from agents.torchrl.train_config import check_levels, curriculum_config
from zerowbc_envs.curriculum.sampler import CurriculumConfig

REFERENCE = TrainConfig()
MODEL = REFERENCE.model
Config = TypeVar("Config")


@dataclass(frozen=True)
class PeerPPOConfig:
    """The PPO settings every peer trainer shares, with ``TrainConfig``'s names and defaults; the
    subclasses add their budget and output. ``WHOLE_NUMBERS`` names the fields checked to be >= 1."""

    WHOLE_NUMBERS: ClassVar[tuple[str, ...]] = ("num_envs", "steps_per_env", "epochs", "minibatches")

    num_envs: int = REFERENCE.num_envs
    steps_per_env: int = REFERENCE.steps_per_env  # rollout length per update
    epochs: int = REFERENCE.epochs
    minibatches: int = REFERENCE.minibatches
    learning_rate: float = REFERENCE.learning_rate
    kl_target: float = REFERENCE.kl_target  # KL-adaptive schedule: lr x1.5 / 1.5 outside [target/2, 2 target]
    gamma: float = REFERENCE.gamma
    lam: float = REFERENCE.lam
    clip: float = REFERENCE.clip
    entropy: float = REFERENCE.entropy
    value_coef: float = REFERENCE.value_coef
    max_grad_norm: float = REFERENCE.max_grad_norm
    actor_hidden: tuple[int, ...] = MODEL.actor_hidden
    critic_hidden: tuple[int, ...] = MODEL.critic_hidden
    init_std: float = MODEL.init_std
    curriculum: bool = True  # feed the adaptive sampler (False: uniform starts, the w/o A.S. ablation)
    start_level: int | None = REFERENCE.start_level  # progressive exposure, as TrainConfig's
    level_iterations: int = REFERENCE.level_iterations
    seed: int = REFERENCE.seed
    device: str = "cpu"

    def __post_init__(self) -> None:
        for name in self.WHOLE_NUMBERS:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a whole number >= 1, got {value!r}")
        if not self.actor_hidden or not self.critic_hidden or min(*self.actor_hidden, *self.critic_hidden) < 1:
            raise ValueError("actor_hidden and critic_hidden must list positive layer sizes")
        check_levels(self.start_level, self.level_iterations)

    def curriculum_config(self) -> CurriculumConfig:
        """The curriculum the trainer's hook feeds (``TrainConfig``'s, from ``start_level`` and
        ``level_iterations``)."""
        return curriculum_config(self.start_level, self.level_iterations)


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
    parser.add_argument("--start-level", type=int, default=defaults.start_level, metavar="RATING",
                        help="progressive exposure starts with the clips rated up to RATING unlocked")
    parser.add_argument("--level-iterations", type=int, default=defaults.level_iterations, metavar="N",
                        help="unlock the next level after N iterations whatever the metrics (0: thresholds only)")
    parser.add_argument("--device", default=defaults.device)
    values = vars(parser.parse_args(argv))
    try:
        return dataclasses.replace(defaults, **values)
    except ValueError as error:
        parser.error(str(error))
        raise  # unreachable: parser.error exits
