"""Training throughput: the project's trainer (TorchRL PPO) beside rsl_rl and SB3 on the same env, and stepping alone.

Run: ``python benchmarks/training_throughput.py [--num-envs 64] [--iterations 6] [--epochs 5]
[--peers rsl_rl sb3 skrl]``.

Every trainer runs in this process on the native vector env with the training preset
(``TrackingEnvConfig.for_training()``, what the project trains on), with the same batch
(``--num-envs`` x ``--steps-per-env`` per iteration), the same PPO update (``--epochs`` x
``--minibatches``) and actor and critic MLPs [512, 256, 128]. Ours runs twice: with the paper's
actor, whose future-motion encoder reads the long-horizon targets, and with the plain MLP actor over
the whole policy observation (``ModelConfig(long_horizon="flat")``), the peers' network, which is the
same work as theirs. Ours and rsl_rl normalize inputs, SB3 does not. All share one process, and so
the allocator setting of agents.torchrl.allocator. The trainers take turns, one iteration each per
round, so that a load that drifts on a shared machine weighs on all of them alike; the first round
is a warm-up and not counted. Prints the collection, update and total time per iteration, the env
steps per second of each and how many times faster ours is, the ratio of our training to
stepping-only throughput (the issue's target is 0.7) and the bound that the collection alone sets
on it. A peer that is not installed is skipped with a note (``pip install -e .[rsl_rl]``, ``.[skrl]``).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import tempfile
import time
from collections.abc import Callable
from importlib import metadata

import numpy as np
import torch
from torchrl.collectors import Collector

from agents.torchrl.models import ModelConfig
from agents.torchrl.train import TrainConfig, Trainer
from zerowbc_envs.tasks.tracking.config import TrackingEnvConfig

HIDDEN = (512, 256, 128)


def _timed(record: list[float], function: Callable) -> Callable:
    """``function`` that appends its duration to ``record``."""
    def wrapper(*args, **kwargs):
        start = time.perf_counter()
        result = function(*args, **kwargs)
        record.append(time.perf_counter() - start)
        return result
    return wrapper


class Ours:
    """agents.torchrl.train's Trainer: TorchRL's collector, then the trainer's own update.

    ``long_horizon="encoder"`` is the paper's actor (the future-motion encoder); ``"flat"`` is the plain
    MLP actor over the whole policy observation, the peers' network: the same work as theirs.
    """

    def __init__(self, args: argparse.Namespace, long_horizon: str = "encoder") -> None:
        self._dir = tempfile.TemporaryDirectory()
        config = TrainConfig(num_envs=args.num_envs, steps_per_env=args.steps_per_env, epochs=args.epochs,
                             minibatches=args.minibatches, out_dir=self._dir.name, tensorboard=False,
                             model=ModelConfig(actor_hidden=HIDDEN, critic_hidden=HIDDEN, long_horizon=long_horizon))
        self.trainer = Trainer(config)
        frames = args.num_envs * args.steps_per_env
        self.collector = Collector(self.trainer.env, self.trainer.actor, frames_per_batch=frames,
                                   total_frames=frames * (args.iterations + 1), auto_register_policy_transforms=False,
                                   use_buffers=True)
        self.batches = iter(self.collector)
        self.name = ("ours (TorchRL PPO), the paper's actor" if long_horizon == "encoder"
                     else "ours (TorchRL PPO), plain MLP actor")

    def iteration(self) -> tuple[float, float]:
        start = time.perf_counter()
        with self.trainer.collection_threads():
            batch = next(self.batches)
        collect = time.perf_counter() - start
        start = time.perf_counter()
        self.trainer._update(batch)
        return collect, time.perf_counter() - start

    def close(self) -> None:
        self.collector.shutdown()
        self.trainer.close()
        self._dir.cleanup()


class RslRl:
    """rsl_rl's OnPolicyRunner on agents.rsl_rl's adapter, one ``learn(1)`` per iteration."""

    def __init__(self, args: argparse.Namespace) -> None:
        from agents.rsl_rl.train import RslRlConfig, make_runner

        config = RslRlConfig(num_envs=args.num_envs, steps_per_env=args.steps_per_env, epochs=args.epochs,
                             minibatches=args.minibatches, actor_hidden=HIDDEN, critic_hidden=HIDDEN, out_dir=None)
        with contextlib.redirect_stdout(sys.stderr):  # rsl_rl prints its models; stdout is the report
            self.runner = make_runner(config)
        self.updates: list[float] = []
        self.runner.alg.update = _timed(self.updates, self.runner.alg.update)
        self.name = f"rsl_rl {metadata.version('rsl-rl-lib')}"

    def iteration(self) -> tuple[float, float]:
        start = time.perf_counter()
        self.runner.learn(1)
        total = time.perf_counter() - start
        return total - self.updates[-1], self.updates[-1]

    def close(self) -> None:
        self.runner.env.close()


class SB3:
    """SB3's PPO with agents.sb3's asymmetric policy and adapter, one ``learn(batch)`` per iteration."""

    def __init__(self, args: argparse.Namespace) -> None:
        from stable_baselines3 import PPO
        from stable_baselines3.common.callbacks import BaseCallback

        from agents.sb3.policy import AsymmetricActorCriticPolicy
        from agents.sb3.vec_env import NativeVecEnvAdapter

        class Clock(BaseCallback):
            """Collection: rollout start to end; update: rollout end to the end of ``train()``."""

            def __init__(self) -> None:
                super().__init__()
                self.collect = self.update = 0.0
                self._mark = 0.0

            def _on_rollout_start(self) -> None:
                self._mark = time.perf_counter()

            def _on_rollout_end(self) -> None:
                now = time.perf_counter()
                self.collect, self._mark = now - self._mark, now

            def _on_training_end(self) -> None:
                self.update = time.perf_counter() - self._mark

            def _on_step(self) -> bool:
                return True

        self.frames = args.num_envs * args.steps_per_env
        ppo = TrainConfig()
        self.env = NativeVecEnvAdapter.make(args.num_envs, config=TrackingEnvConfig.for_training())
        self.model = PPO(AsymmetricActorCriticPolicy, self.env, learning_rate=ppo.learning_rate,
                         n_steps=args.steps_per_env, batch_size=self.frames // args.minibatches, n_epochs=args.epochs,
                         gamma=ppo.gamma, gae_lambda=ppo.lam, clip_range=ppo.clip, ent_coef=ppo.entropy,
                         vf_coef=ppo.value_coef, max_grad_norm=ppo.max_grad_norm, seed=0, device="cpu",
                         policy_kwargs=dict(net_arch=dict(pi=list(HIDDEN), vf=list(HIDDEN)),
                                            activation_fn=torch.nn.ELU))
        self.clock = Clock()
        self.name = f"SB3 {metadata.version('stable_baselines3')}"

    def iteration(self) -> tuple[float, float]:
        self.model.learn(self.frames, callback=self.clock, reset_num_timesteps=False)
        return self.clock.collect, self.clock.update

    def close(self) -> None:
        self.env.close()


class Skrl:
    """skrl's PPO on agents.skrl's wrapper, one ``SequentialTrainer.train()`` of one rollout per iteration."""

    def __init__(self, args: argparse.Namespace) -> None:
        from skrl.trainers.torch import SequentialTrainer

        from agents.skrl.train import SkrlConfig, make_agent, make_env

        config = SkrlConfig(num_envs=args.num_envs, steps_per_env=args.steps_per_env, epochs=args.epochs,
                            minibatches=args.minibatches, actor_hidden=HIDDEN, critic_hidden=HIDDEN, out_dir=None)
        self.env = make_env(config)
        agent = make_agent(config, self.env)
        self.updates: list[float] = []
        agent.update = _timed(self.updates, agent.update)
        self.trainer = SequentialTrainer(env=self.env, agents=agent, cfg={
            "timesteps": args.steps_per_env, "headless": True, "disable_progressbar": True,
            "close_environment_at_exit": False})
        self.name = f"skrl {metadata.version('skrl')}"

    def iteration(self) -> tuple[float, float]:
        start = time.perf_counter()
        self.trainer.train()  # the wrapper resets once: later calls go on from the current state
        total = time.perf_counter() - start
        return total - self.updates[-1], self.updates[-1]

    def close(self) -> None:
        self.env.close()


class Stepping:
    """The native env alone with random actions (no policy, no trainer): the ceiling."""

    def __init__(self, args: argparse.Namespace) -> None:
        from gymnasium.vector import AutoresetMode

        from zerowbc_envs.tasks.tracking.vector_env import G1InteractiveTrackingVectorEnv

        self.args = args
        self.native = G1InteractiveTrackingVectorEnv(args.num_envs, TrackingEnvConfig.for_training(),
                                                     autoreset_mode=AutoresetMode.DISABLED)
        self.native.reset(seed=0)
        self.rng = np.random.default_rng(0)
        self.name = "stepping only"

    def iteration(self) -> tuple[float, float]:
        start = time.perf_counter()
        for _ in range(self.args.steps_per_env):
            actions = self.rng.normal(size=(self.args.num_envs, 29)).astype(np.float32)
            _, _, terminated, truncated, _ = self.native.step(actions)
            done = terminated | truncated
            if done.any():
                self.native.reset(options={"reset_mask": done})
        return time.perf_counter() - start, 0.0

    def close(self) -> None:
        self.native.close()


PEERS = {"rsl_rl": (RslRl, "rsl_rl", "rsl_rl"), "sb3": (SB3, "stable_baselines3", "rl"), "skrl": (Skrl, "skrl", "skrl")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--num-envs", type=int, default=64)
    parser.add_argument("--steps-per-env", type=int, default=24)
    parser.add_argument("--iterations", type=int, default=6)
    parser.add_argument("--epochs", type=int, default=TrainConfig.epochs)
    parser.add_argument("--minibatches", type=int, default=TrainConfig.minibatches)
    parser.add_argument("--peers", nargs="*", choices=sorted(PEERS), default=["rsl_rl", "sb3"],
                        help="other trainers to measure beside ours (default: rsl_rl sb3)")
    args = parser.parse_args()
    frames = args.num_envs * args.steps_per_env
    runs, notes = [Ours(args), Ours(args, long_horizon="flat")], []
    for peer in args.peers:
        cls, module, extra = PEERS[peer]
        try:
            __import__(module)
        except ImportError:
            notes.append(f"{peer}: not installed, skipped (pip install -e .[{extra}])")
            continue
        runs.append(cls(args))
    stepping = Stepping(args)
    load_before = os.getloadavg()[0]
    times: dict[str, list[tuple[float, float]]] = {run.name: [] for run in (*runs, stepping)}
    for round_ in range(args.iterations + 1):
        for run in (*runs, stepping):
            timing = run.iteration()
            if round_:  # round 0 warms up (allocations, first curriculum push, numba dispatch)
                times[run.name].append(timing)
    load_after = os.getloadavg()[0]
    for run in (*runs, stepping):
        run.close()

    def mean(name: str) -> tuple[float, float]:
        collect, update = np.mean(times[name], axis=0)
        return float(collect), float(update)

    print(f"{os.cpu_count()} CPUs, 1-minute load average {load_before:.1f} at the start, {load_after:.1f} at the end; "
          f"torch threads {torch.get_num_threads()}")
    print(f"{args.num_envs} envs x {args.steps_per_env} steps per iteration, {args.epochs} epochs x "
          f"{args.minibatches} minibatches, MLPs {list(HIDDEN)}, {args.iterations} counted iterations each, "
          "trainers taking turns")
    print("\n| trainer | collection s/it | update s/it | total s/it | env steps/s | ours (paper's actor) "
          "faster by | ours (plain MLP) faster by |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    base, plain = (frames / sum(mean(run.name)) for run in runs[:2])
    for run in runs:
        collect, update = mean(run.name)
        rate = frames / (collect + update)
        print(f"| {run.name} | {collect:.3f} | {update:.3f} | {collect + update:.3f} | {rate:.0f} | "
              f"{base / rate:.2f}x | {plain / rate:.2f}x |")
    for note in notes:
        print(f"\n{note}")
    step_rate = frames / mean(stepping.name)[0]
    collect = mean(runs[0].name)[0]
    print(f"\nours: training {base:.0f} env steps/s; stepping only: {step_rate:.0f} env steps/s; "
          f"ratio {base / step_rate:.2f} (target 0.70)")
    print(f"ours, collection alone: {frames / collect:.0f} env steps/s, ratio {frames / collect / step_rate:.2f} "
          "(the bound with a free update)")


if __name__ == "__main__":
    main()
