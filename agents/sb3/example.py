"""Train the tracker with Stable-Baselines3's PPO, in one of two ways, then evaluate it.

``--asymmetric`` (default): :class:`~agents.sb3.policy.AsymmetricActorCriticPolicy` on the Dict
observation, through :class:`~agents.sb3.vec_env.NativeVecEnvAdapter` (the batched native env):
the actor reads ``policy``, the critic the privileged ``critic`` group.

``--actor-only``: the off-the-shelf path, SB3's ``MlpPolicy`` on
:class:`~zerowbc_envs.wrappers.observation.ActorObservation` single envs in a ``DummyVecEnv``
(actor and critic both read ``policy``).

Either way the curriculum sampler is fed the finished episodes (``info["motion_episode"]``) and
pushes its reset weights to the envs after every rollout. The model is saved to
``<out>/ppo_<variant>.zip`` and evaluated with the project's deterministic protocol
(:func:`agents.evaluate.evaluate`: every clip from its first frame, no noise), written to
``<out>/evaluation_<variant>.json|md``::

    python -m agents.sb3.example --timesteps 20000 --num-envs 8 --asymmetric --out runs/sb3

The defaults finish in about a minute on two CPU cores; they show the plumbing, not a trained
tracker (that takes millions of steps; see ``agents.torchrl.train``). Load a model back with
``PPO.load(path)``; for deployment see :meth:`AsymmetricActorCriticPolicy.actor_network`.
"""

from __future__ import annotations

import argparse
import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecEnv

from agents.evaluate import evaluate, write_results
from agents.sb3.policy import AsymmetricActorCriticPolicy
from agents.sb3.vec_env import NativeVecEnvAdapter
from zerowbc_envs import TRACKING_ENV_ID
from zerowbc_envs.curriculum.sampler import CurriculumSampler
from zerowbc_envs.tasks.tracking.config import TrackingEnvConfig
from zerowbc_envs.tasks.tracking.core import load_motions
from zerowbc_envs.wrappers.observation import ActorObservation

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class Args:
    """Run settings (PPO values are SB3's defaults except the rollout and batch sizes)."""

    timesteps: int = 20_000  # environment steps to train for, all envs together
    num_envs: int = 8  # parallel sub-environments
    asymmetric: bool = True  # True: AsymmetricActorCriticPolicy on the Dict obs; False: MlpPolicy on ActorObservation
    out: str = "runs/sb3"  # folder for the model and the evaluation
    seed: int = 0
    n_steps: int = 256  # rollout length per env (PPO update every n_steps * num_envs steps)
    batch_size: int = 512  # PPO minibatch size
    epochs: int = 5  # PPO epochs per rollout
    learning_rate: float = 3e-4
    hidden: tuple[int, ...] = (256, 128)  # hidden layers of the actor and of the critic
    curriculum: bool = True  # feed the curriculum sampler and push its reset weights after every rollout
    eval_clips: tuple[str, ...] | None = None  # clips to evaluate on; None: all of them
    verbose: int = 0  # SB3's verbosity (1 prints its training tables)

    def __post_init__(self) -> None:
        for name in ("timesteps", "num_envs", "n_steps", "batch_size", "epochs"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not self.hidden or min(self.hidden) < 1:
            raise ValueError(f"hidden must list positive layer sizes, got {self.hidden}")

    @property
    def variant(self) -> str:
        return "asymmetric" if self.asymmetric else "actor_only"


class CurriculumCallback(BaseCallback):
    """Feeds ``sampler`` the episodes in every step's infos and pushes its weights after each rollout."""

    def __init__(self, sampler: CurriculumSampler) -> None:
        super().__init__()
        self.sampler = sampler

    def _push(self) -> None:
        # env_method reaches set_sampling_weights through both the adapter and DummyVecEnv's wrappers.
        self.training_env.env_method("set_sampling_weights", self.sampler.weights())

    def _on_training_start(self) -> None:
        self._push()

    def _on_step(self) -> bool:
        finished = [info for info in self.locals["infos"] if "motion_episode" in info]
        if finished:
            self.sampler.ingest_info(finished)
        return True

    def _on_rollout_end(self) -> None:
        self.sampler.step()
        self._push()
        for key, value in self.sampler.log_stats().items():
            if isinstance(value, (int, float)):
                self.logger.record(f"curriculum/{key}", value)


class SB3Policy:
    """An SB3 model as a :class:`agents.policies.Policy` (deterministic actions) for :func:`agents.evaluate.evaluate`."""

    def __init__(self, model: BaseAlgorithm, name: str) -> None:
        self.model = model
        self.name = name
        self._dict_obs = isinstance(model.observation_space, spaces.Dict)

    def __call__(self, env: gym.Env, observation: dict[str, np.ndarray]) -> np.ndarray:
        obs = observation if self._dict_obs else observation["policy"]
        return self.model.predict(obs, deterministic=True)[0]


def make_env(args: Args, config: TrackingEnvConfig) -> VecEnv:
    if args.asymmetric:
        return NativeVecEnvAdapter.make(args.num_envs, config=config)
    return make_vec_env(lambda: ActorObservation(gym.make(TRACKING_ENV_ID, config=config)), n_envs=args.num_envs)


def make_model(args: Args, env: VecEnv) -> PPO:
    policy = AsymmetricActorCriticPolicy if args.asymmetric else "MlpPolicy"
    layers = list(args.hidden)
    return PPO(policy, env, learning_rate=args.learning_rate, n_steps=args.n_steps, batch_size=args.batch_size,
               n_epochs=args.epochs, seed=args.seed, verbose=args.verbose, device="cpu",
               policy_kwargs=dict(net_arch=dict(pi=layers, vf=layers)))


def train(args: Args, config: TrackingEnvConfig | None = None) -> tuple[PPO, Path]:
    """Train, save to ``<out>/ppo_<variant>.zip``; returns the model and the path."""
    config = config or TrackingEnvConfig()
    env = make_env(args, config)
    model = make_model(args, env)
    callback = CurriculumCallback(CurriculumSampler.from_clips(load_motions(config))) if args.curriculum else None
    start = time.perf_counter()
    model.learn(args.timesteps, callback=callback)
    logger.info("trained %s for %d steps in %.1f s", args.variant, model.num_timesteps, time.perf_counter() - start)
    path = Path(args.out) / f"ppo_{args.variant}.zip"
    path.parent.mkdir(parents=True, exist_ok=True)
    model.save(path)
    env.close()
    return model, path


def parse_args(argv: Sequence[str] | None = None) -> Args:
    defaults = Args()
    parser = argparse.ArgumentParser(prog="python -m agents.sb3.example", description=__doc__.split("\n")[0])
    parser.add_argument("--timesteps", type=int, default=defaults.timesteps)
    parser.add_argument("--num-envs", type=int, default=defaults.num_envs)
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--asymmetric", dest="asymmetric", action="store_true", default=defaults.asymmetric,
                       help="asymmetric actor-critic on the Dict observation (default)")
    group.add_argument("--actor-only", dest="asymmetric", action="store_false",
                       help="SB3's MlpPolicy on ActorObservation (actor and critic read 'policy')")
    parser.add_argument("--out", default=defaults.out)
    parser.add_argument("--seed", type=int, default=defaults.seed)
    parser.add_argument("--n-steps", type=int, default=defaults.n_steps)
    parser.add_argument("--batch-size", type=int, default=defaults.batch_size)
    parser.add_argument("--epochs", type=int, default=defaults.epochs)
    parser.add_argument("--learning-rate", type=float, default=defaults.learning_rate)
    parser.add_argument("--hidden", type=int, nargs="+", default=list(defaults.hidden))
    parser.add_argument("--no-curriculum", dest="curriculum", action="store_false", default=defaults.curriculum)
    parser.add_argument("--eval-clips", nargs="+", default=None, help="clips to evaluate on (default: all)")
    parser.add_argument("--verbose", type=int, default=defaults.verbose)
    namespace = parser.parse_args(argv)
    values = vars(namespace)
    values["hidden"] = tuple(values["hidden"])
    values["eval_clips"] = tuple(values["eval_clips"]) if values["eval_clips"] else None
    try:
        return Args(**values)
    except ValueError as error:
        parser.error(str(error))
        raise  # unreachable: parser.error exits


def main(argv: Sequence[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    args = parse_args(argv)
    torch.manual_seed(args.seed)
    model, path = train(args)
    logger.info("saved %s", path)
    results = evaluate(SB3Policy(model, f"sb3-{args.variant}"),
                       clips=list(args.eval_clips) if args.eval_clips else None, seed=args.seed)
    write_results(results, args.out, stem=f"evaluation_{args.variant}")
    steps = [clip["steps"] for clip in results["per_clip"].values()]
    mean = results["mean"]
    logger.info("evaluation over %d clips: mean episode length %.1f steps, MPJPE %.4f m, success rate %.2f",
                len(steps), float(np.mean(steps)), mean["mpjpe"], mean["success_rate"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
