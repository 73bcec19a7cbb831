"""Train the tracker with rsl_rl's PPO on the native vector env; a reference config with the paper's values.

:class:`RslRlConfig` holds the PPO settings of the project's own trainer
(``agents.torchrl.train.TrainConfig``'s defaults: learning rate 1e-3 adapted to a KL of 0.01,
clip 0.2, entropy 0.005, gamma 0.99, lambda 0.95, 5 epochs of 4 minibatches, 64 envs x 24 steps,
actor and critic MLPs [512, 256, 128] on normalized inputs, initial std 1), the advantage
normalized per minibatch and the value loss unclipped as there. The actor reads the ``policy``
group and the critic the privileged ``critic`` group. rsl_rl's actor is a plain MLP: the
project's future-motion encoder (agents/torchrl/models.py) is not part of this config. The env
is the training preset (``ZeroWBC/G1InteractiveTracking-Train-v0``) and the adaptive curriculum
is fed once per iteration::

    python -m agents.rsl_rl.train --iterations 1000 --num-envs 64 --out runs/rsl_rl

Checkpoints are rsl_rl's ``model_<iteration>.pt`` in the output folder, with its TensorBoard logs.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import torch
from rsl_rl.runners import OnPolicyRunner

from agents.peer_config import PeerPPOConfig, parse_peer_args
from agents.rsl_rl.vec_env import RslRlVecEnv
from agents.same_step import CurriculumHook
from zerowbc_envs import TRAINING_ENV_ID
from zerowbc_envs.tasks.tracking.config import TrackingEnvConfig

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class RslRlConfig(PeerPPOConfig):
    """Runner settings on top of the shared PPO ones (:class:`agents.peer_config.PeerPPOConfig`)."""

    WHOLE_NUMBERS: ClassVar[tuple[str, ...]] = (*PeerPPOConfig.WHOLE_NUMBERS, "iterations", "save_interval")

    iterations: int = 1000
    init_at_random_ep_len: bool = True  # spread the first time-outs, so the batch does not reset in lockstep
    save_interval: int = 50  # iterations between checkpoints
    out_dir: str | None = "runs/rsl_rl"  # None: no logs, no checkpoints

    def __post_init__(self) -> None:
        super().__post_init__()
        if (self.num_envs * self.steps_per_env) % self.minibatches:
            raise ValueError("num_envs * steps_per_env must be divisible by minibatches")

    def train_cfg(self) -> dict[str, Any]:
        """The ``train_cfg`` dict of rsl_rl's ``OnPolicyRunner`` (rsl-rl-lib 4.x+ model layout)."""
        def model(hidden: tuple[int, ...], distribution: dict | None) -> dict[str, Any]:
            return {"class_name": "MLPModel", "hidden_dims": list(hidden), "activation": "elu",
                    "obs_normalization": True, "distribution_cfg": distribution}

        return {
            "num_steps_per_env": self.steps_per_env,
            "save_interval": self.save_interval,
            "obs_groups": {"actor": ["policy"], "critic": ["critic"]},
            "actor": model(self.actor_hidden, {"class_name": "GaussianDistribution", "init_std": self.init_std,
                                               "std_type": "scalar"}),
            "critic": model(self.critic_hidden, None),
            "algorithm": {
                "class_name": "PPO", "learning_rate": self.learning_rate, "schedule": "adaptive",
                "desired_kl": self.kl_target, "clip_param": self.clip, "entropy_coef": self.entropy,
                "gamma": self.gamma, "lam": self.lam, "num_learning_epochs": self.epochs,
                "num_mini_batches": self.minibatches, "value_loss_coef": self.value_coef,
                "max_grad_norm": self.max_grad_norm,
                # As agents.torchrl.train: ClipPPOLoss normalizes per minibatch and does not clip the value.
                "normalize_advantage_per_mini_batch": True, "use_clipped_value_loss": False,
            },
            "logger": "tensorboard",
        }


def make_runner(config: RslRlConfig, env_config: TrackingEnvConfig | None = None,
                **env_kwargs: Any) -> OnPolicyRunner:
    """The env (training preset unless ``env_config``), its curriculum hook and rsl_rl's runner."""
    torch.manual_seed(config.seed)
    curriculum = CurriculumHook(every=config.steps_per_env, config=config.curriculum_config()) if config.curriculum else None
    if env_config is not None:
        env_kwargs["config"] = env_config
    env = RslRlVecEnv.make(config.num_envs, TRAINING_ENV_ID, config.device, curriculum, config.seed, **env_kwargs)
    return OnPolicyRunner(env, config.train_cfg(), log_dir=config.out_dir, device=config.device)


def train(config: RslRlConfig, env_config: TrackingEnvConfig | None = None, **env_kwargs: Any) -> OnPolicyRunner:
    """Build the runner and run ``config.iterations`` iterations; returns the runner (its env still open)."""
    runner = make_runner(config, env_config, **env_kwargs)
    runner.learn(config.iterations, init_at_random_ep_len=config.init_at_random_ep_len)
    return runner


def parse_args(argv: Sequence[str] | None = None) -> RslRlConfig:
    return parse_peer_args(RslRlConfig(), "python -m agents.rsl_rl.train", __doc__.split("\n")[0], "iterations", argv)


def main(argv: Sequence[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    config = parse_args(argv)
    runner = train(config)
    runner.env.close()
    logger.info("trained %d iterations; checkpoints in %s", config.iterations, config.out_dir)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

