"""Train the tracker with skrl's PPO, asymmetric: the policy reads ``observations``, the value ``states``.

:class:`SkrlConfig` carries the project's PPO values (``agents.torchrl.train.TrainConfig``'s
defaults: learning rate 1e-3 adapted to a KL of 0.01 within [1e-5, 1e-2], clip 0.2, entropy
0.005, gamma 0.99, lambda 0.95, 5 epochs of 4 minibatches, 64 envs x 24 steps, MLPs [512, 256,
128] with ELU on standardized inputs, initial std 1, time-outs bootstrapped, the value loss
unclipped). skrl adapts the learning rate once per epoch (rsl_rl and the project's trainer: per
minibatch) and normalizes advantages over the whole rollout. The env is the training preset and
the adaptive curriculum is fed once per rollout::

    python -m agents.skrl.train --timesteps 24000 --num-envs 64 --out runs/skrl
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium as gym
import torch
from skrl.agents.torch.ppo import PPO, PPO_CFG
from skrl.memories.torch import RandomMemory
from skrl.models.torch import DeterministicMixin, GaussianMixin, Model
from skrl.resources.preprocessors.torch import RunningStandardScaler
from skrl.resources.schedulers.torch import KLAdaptiveLR
from skrl.trainers.torch import SequentialTrainer
from torch import nn

from agents.peer_config import REFERENCE, PeerPPOConfig, parse_peer_args
from agents.same_step import CurriculumHook
from agents.skrl.vec_env import SkrlVecEnv
from zerowbc_envs import TRAINING_ENV_ID
from zerowbc_envs.tasks.tracking.config import TrackingEnvConfig

logger = logging.getLogger(__name__)


def mlp(sizes: Sequence[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ELU())
    return nn.Sequential(*layers)


class Policy(GaussianMixin, Model):
    """Gaussian policy on ``inputs["observations"]`` (the deployable ``policy`` group), state-independent std."""

    def __init__(self, observation_space: gym.Space, action_space: gym.Space, device: torch.device,
                 hidden: Sequence[int], init_std: float = 1.0) -> None:
        Model.__init__(self, observation_space=observation_space, action_space=action_space, device=device)
        GaussianMixin.__init__(self, clip_actions=False, clip_log_std=True, min_log_std=-20.0, max_log_std=2.0)
        self.net = mlp([self.num_observations, *hidden, self.num_actions])
        self.log_std = nn.Parameter(torch.full((self.num_actions,), float(torch.log(torch.tensor(init_std)))))

    def compute(self, inputs: dict[str, Any], role: str = "") -> tuple[torch.Tensor, dict[str, Any]]:
        return self.net(inputs["observations"]), {"log_std": self.log_std}


class Value(DeterministicMixin, Model):
    """State value on ``inputs["states"]``: the privileged ``critic`` group (what makes the PPO asymmetric)."""

    def __init__(self, state_space: gym.Space, action_space: gym.Space, device: torch.device,
                 hidden: Sequence[int]) -> None:
        Model.__init__(self, state_space=state_space, action_space=action_space, device=device)
        DeterministicMixin.__init__(self, clip_actions=False)
        self.net = mlp([self.num_states, *hidden, 1])

    def compute(self, inputs: dict[str, Any], role: str = "") -> tuple[torch.Tensor, dict[str, Any]]:
        return self.net(inputs["states"]), {}


@dataclass(frozen=True)
class SkrlConfig(PeerPPOConfig):
    """skrl's budget, learning-rate bounds and output on top of the shared PPO settings
    (:class:`agents.peer_config.PeerPPOConfig`)."""

    WHOLE_NUMBERS: ClassVar[tuple[str, ...]] = (*PeerPPOConfig.WHOLE_NUMBERS, "timesteps")

    timesteps: int = 24_000  # env steps per sub-env (skrl's trainer timesteps): 1000 updates
    lr_bounds: tuple[float, float] = REFERENCE.lr_bounds
    out_dir: str | None = "runs/skrl"  # None: no TensorBoard and no checkpoints

    def ppo_cfg(self, env: SkrlVecEnv) -> PPO_CFG:
        """skrl's PPO configuration for ``env`` (the preprocessors are sized from its spaces)."""
        experiment = ({"directory": self.out_dir, "write_interval": "auto", "checkpoint_interval": "auto"}
                      if self.out_dir else {"write_interval": 0, "checkpoint_interval": 0})
        return PPO_CFG(
            rollouts=self.steps_per_env, learning_epochs=self.epochs, mini_batches=self.minibatches,
            discount_factor=self.gamma, gae_lambda=self.lam, learning_rate=self.learning_rate,
            learning_rate_scheduler=KLAdaptiveLR,
            learning_rate_scheduler_kwargs={"kl_threshold": self.kl_target, "min_lr": self.lr_bounds[0],
                                            "max_lr": self.lr_bounds[1]},
            observation_preprocessor=RunningStandardScaler,
            observation_preprocessor_kwargs={"size": env.observation_space, "device": env.device},
            state_preprocessor=RunningStandardScaler,
            state_preprocessor_kwargs={"size": env.state_space, "device": env.device},
            ratio_clip=self.clip, value_clip=0.0, entropy_loss_scale=self.entropy,
            value_loss_scale=self.value_coef, grad_norm_clip=self.max_grad_norm,
            time_limit_bootstrap=True,  # truncation is not failure
            experiment=experiment,
        )


def make_agent(config: SkrlConfig, env: SkrlVecEnv) -> PPO:
    """The asymmetric PPO agent (policy on observations, value on states) with its rollout memory."""
    models = {
        "policy": Policy(env.observation_space, env.action_space, env.device, config.actor_hidden, config.init_std),
        "value": Value(env.state_space, env.action_space, env.device, config.critic_hidden),
    }
    memory = RandomMemory(memory_size=config.steps_per_env, num_envs=env.num_envs, device=env.device)
    return PPO(models=models, memory=memory, observation_space=env.observation_space,
               state_space=env.state_space, action_space=env.action_space, device=env.device,
               cfg=config.ppo_cfg(env))


def make_env(config: SkrlConfig, env_config: TrackingEnvConfig | None = None, **env_kwargs: Any) -> SkrlVecEnv:
    """The env (training preset unless ``env_config``) with its curriculum hook."""
    curriculum = CurriculumHook(every=config.steps_per_env, config=config.curriculum_config()) if config.curriculum else None
    if env_config is not None:
        env_kwargs["config"] = env_config
    return SkrlVecEnv.make(config.num_envs, TRAINING_ENV_ID, config.device, curriculum, config.seed, **env_kwargs)


def train(config: SkrlConfig, env_config: TrackingEnvConfig | None = None,
          **env_kwargs: Any) -> tuple[PPO, SkrlVecEnv]:
    """Train for ``config.timesteps`` steps of every sub-env; returns the agent and the (open) env."""
    torch.manual_seed(config.seed)
    env = make_env(config, env_config, **env_kwargs)
    agent = make_agent(config, env)
    trainer = SequentialTrainer(env=env, agents=agent, cfg={
        "timesteps": config.timesteps, "headless": True, "disable_progressbar": True,
        "close_environment_at_exit": False,  # the caller closes the env (tests make many)
    })
    trainer.train()
    return agent, env


def parse_args(argv: Sequence[str] | None = None) -> SkrlConfig:
    return parse_peer_args(SkrlConfig(), "python -m agents.skrl.train", __doc__.split("\n")[0], "timesteps", argv)


def main(argv: Sequence[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    config = parse_args(argv)
    _, env = train(config)
    env.close()
    logger.info("trained %d steps per env; runs in %s", config.timesteps, config.out_dir)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
