"""How far one Adam-sized step moves a fresh tracker policy: the KL of a sign step, per layer.

    python benchmarks/kl_sensitivity.py [--num-envs 64] [--eps 2e-4] [--init-std 1.0] [--seed 0]

Adam moves every parameter by about the learning rate per step whatever its gradient's size, so 20
steps at lr 1e-5 move each by at most 2e-4. This builds the trainer's actor (default settings), fits
its observation normalizer on three rollouts of the untrained policy, and steps the actor's
parameters by ``eps * sign(grad)`` of a random projection of the mean action: all layers at once,
then one layer at a time. It prints the Gaussian KL against the unstepped policy (the quantity the
KL-adaptive learning rate reads), which shows where the sensitivity sits.
"""

from __future__ import annotations

import argparse
import tempfile

import torch


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--num-envs", type=int, default=64)
    parser.add_argument("--eps", type=float, default=2e-4)
    parser.add_argument("--init-std", type=float, default=1.0)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.num_envs < 1 or not args.eps > 0 or not args.init_std > 0:
        parser.error("--num-envs must be >= 1, --eps and --init-std > 0")
    from torchrl.collectors import Collector

    from agents.torchrl.models import ModelConfig
    from agents.torchrl.train import TrainConfig, Trainer

    torch.manual_seed(args.seed)
    frames = args.num_envs * 24
    with tempfile.TemporaryDirectory() as out:
        trainer = Trainer(TrainConfig(out_dir=out, num_envs=args.num_envs, tensorboard=False, torch_threads=1,
                                      seed=args.seed, model=ModelConfig(init_std=args.init_std)))
        collector = Collector(trainer.env, trainer.actor, frames_per_batch=frames, total_frames=3 * frames,
                              auto_register_policy_transforms=False, use_buffers=True,
                              exploration_type=trainer.exploration)
        for batch in collector:
            trainer.actor_net.norm.update_moments(*trainer.group.moments(batch["policy"]))
        collector.shutdown()
        trainer.close()
    actor = trainer.actor_net
    obs = batch["policy"].reshape(-1, batch["policy"].shape[-1])
    x = actor.norm(obs)
    named = [(n, p) for n, p in actor.named_parameters() if n != "log_std"]
    with torch.no_grad():
        loc0, scale = actor(obs)
    direction = torch.randn(loc0.shape[-1], generator=torch.Generator().manual_seed(args.seed))
    grads = torch.autograd.grad((actor(obs)[0] * direction).sum() / obs.shape[0], [p for _, p in named])

    def kl_after(which: set[str]) -> float:
        with torch.no_grad():
            for (n, p), g in zip(named, grads):
                if n in which:
                    p.add_(args.eps * g.sign())
            loc = actor(obs)[0]
            for (n, p), g in zip(named, grads):
                if n in which:
                    p.sub_(args.eps * g.sign())
        return float((0.5 * ((loc - loc0) / scale) ** 2).sum(-1).mean())

    print(f"policy input {obs.shape[-1]}-d, normalized: mean |x| {x.abs().mean():.3f}, sum |x| per sample "
          f"{x.abs().sum(-1).mean():.0f}, clipped share {(x.abs() >= actor.norm.clip - 1e-6).float().mean():.4f}; "
          f"action std {args.init_std}, sign step {args.eps:g}, {obs.shape[0]} samples\n")
    print("| parameters stepped | shape | KL |\n|---|---|---:|")
    print(f"| all | | {kl_after({n for n, _ in named}):.2e} |")
    for n, p in named:
        print(f"| {n} | {tuple(p.shape)} | {kl_after({n}):.2e} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
