"""Environment steps per second while training (TorchRL PPO) against stepping the same vector env alone.

Run: ``python benchmarks/training_throughput.py [--num-envs 64] [--iterations 6] [--epochs 5]``.
Prints the collection, update and total time per iteration and the ratio of training to
stepping-only throughput at the same batch size (the issue's target is 0.7), and the bound that
the collection alone sets on it (the ratio with a free update).
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np
import torch
from torchrl.collectors import Collector

from agents.torchrl.train import TrainConfig, Trainer


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--num-envs", type=int, default=64)
    parser.add_argument("--steps-per-env", type=int, default=24)
    parser.add_argument("--iterations", type=int, default=6)
    parser.add_argument("--epochs", type=int, default=TrainConfig.epochs)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as out:
        config = TrainConfig(num_envs=args.num_envs, steps_per_env=args.steps_per_env, epochs=args.epochs,
                             out_dir=out, tensorboard=False)
        trainer = Trainer(config)
        frames = args.num_envs * args.steps_per_env
        collector = Collector(trainer.env, trainer.actor, frames_per_batch=frames,
                              total_frames=frames * (args.iterations + 1), auto_register_policy_transforms=False,
                              use_buffers=True)
        collect_times, update_times = [], []
        batches = iter(collector)
        trainer._update(next(batches))  # warm-up iteration (compilation, allocations)
        for _ in range(args.iterations):
            start = time.perf_counter()
            batch = next(batches)
            collect_times.append(time.perf_counter() - start)
            start = time.perf_counter()
            trainer._update(batch)
            update_times.append(time.perf_counter() - start)
        collector.shutdown()
        native = trainer.native
        native.reset(seed=0)
        rng = np.random.default_rng(0)
        start = time.perf_counter()
        for _ in range(args.iterations * args.steps_per_env):
            _, _, terminated, truncated, _ = native.step(rng.normal(size=(args.num_envs, 29)).astype(np.float32))
            done = terminated | truncated
            if done.any():
                native.reset(options={"reset_mask": done})
        stepping = args.iterations * frames / (time.perf_counter() - start)
        trainer.close()
    collect, update = float(np.mean(collect_times)), float(np.mean(update_times))
    training = frames / (collect + update)
    print(f"torch threads {torch.get_num_threads()}, {args.num_envs} envs x {args.steps_per_env} steps per iteration")
    print("| phase | s per iteration |")
    print("|---|---:|")
    print(f"| collection (env + policy + TorchRL) | {collect:.3f} |")
    print(f"| PPO update (GAE, {config.epochs} epochs x {config.minibatches} minibatches) | {update:.3f} |")
    print(f"\ntraining: {training:.0f} env steps/s; stepping only: {stepping:.0f} env steps/s; "
          f"ratio {training / stepping:.2f} (target 0.70)")
    print(f"collection alone: {frames / collect:.0f} env steps/s, ratio {frames / collect / stepping:.2f} "
          "(the bound with a free update)")


if __name__ == "__main__":
    main()
