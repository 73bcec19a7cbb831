"""Data-parallel training over ``torch.distributed``: one process per GPU (or per CPU group), each with its own envs.

Under ``torchrun`` every rank collects its own batch of environments; after each backward pass
the gradients are averaged, so that all ranks take the same optimizer step and hold the same
parameters. Everything else that the update reads across the batch is reduced too: the
advantage standardization of each minibatch, the KL that adapts the learning rate, the
observation normalizers' moments, and the finished episodes that feed the curriculum. With equal
per-rank batches this is, up to floating-point summation order, the update of one process on
the combined batch. A single process uses the same code with a group of one, where every
reduction is the identity.
"""

from __future__ import annotations

import datetime
import os
from dataclasses import dataclass

import numpy as np
import torch
import torch.distributed as dist

from agents.torchrl.models import row_moments

TORCHRUN_VARIABLES = ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT")


@dataclass(frozen=True)
class Group:
    """The processes that train one policy; ``world_size == 1`` is a plain single-process run."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    local_world_size: int = 1
    device: str = "cpu"  # where the collectives' tensors live: the CPU for gloo, this rank's GPU for NCCL

    @property
    def is_main(self) -> bool:
        """Rank 0 writes checkpoints, logs and the progress bar."""
        return self.rank == 0

    @property
    def active(self) -> bool:
        return self.world_size > 1

    # ------------------------------------------------------------------ reductions
    def average_gradients(self, parameters) -> None:
        """Replace every gradient by its mean over the ranks (one flat all-reduce)."""
        if not self.active:
            return
        grads = [p.grad for p in parameters if p.grad is not None]
        flat = torch.cat([g.reshape(-1) for g in grads])
        dist.all_reduce(flat)
        flat /= self.world_size
        offset = 0
        for g in grads:
            g.copy_(flat[offset:offset + g.numel()].view_as(g))
            offset += g.numel()

    def mean(self, value: float) -> float:
        """The mean of a per-rank number (each rank's value weighs equally: equal batches)."""
        if not self.active:
            return value
        t = torch.tensor([value], dtype=torch.float64, device=self.device)
        dist.all_reduce(t)
        return float(t) / self.world_size

    def standardize(self, x: torch.Tensor, eps: float = 1e-6) -> torch.Tensor:
        """``(x - mean) / std`` with the mean and unbiased std of ``x`` over all ranks (TorchRL's formula)."""
        if not self.active:
            return (x - x.mean()) / x.std().clamp_min(eps)
        local = x.detach().to(torch.float64)
        count = torch.tensor(float(local.numel()), dtype=torch.float64, device=local.device)
        sums = torch.stack([count, local.sum(), local.pow(2).sum()])
        dist.all_reduce(sums)
        n, total, squares = sums
        mean = total / n
        std = ((squares - n * mean**2) / (n - 1)).clamp_min(0.0).sqrt()
        return (x - mean.to(x.dtype)) / std.to(x.dtype).clamp_min(eps)

    def moments(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, int]:
        """Mean, population variance and count of the rows of ``x`` (N, D) over all ranks, in float64.

        Each rank's (count, mean, variance) is gathered and merged exactly (Chan et al.'s pairwise rule),
        which keeps the precision of the two-pass moments of one process.
        """
        mean, var, n = row_moments(x)
        if not self.active:
            return mean, var, n
        packed = torch.cat([torch.tensor([float(n)], dtype=torch.float64, device=x.device), mean, var])
        gathered = [torch.empty_like(packed) for _ in range(self.world_size)]
        dist.all_gather(gathered, packed)
        d = mean.numel()
        total, mean, m2 = 0.0, torch.zeros_like(mean), torch.zeros_like(var)
        for row in gathered:
            count, m, v = float(row[0]), row[1:1 + d], row[1 + d:]
            merged = total + count
            delta = m - mean
            m2 = m2 + v * count + delta**2 * total * count / merged
            mean = mean + delta * count / merged
            total = merged
        return mean, m2 / total, int(total)

    def gather_episodes(self, episodes: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Every rank's finished-episode summaries, concatenated in rank order (identical on all ranks)."""
        if not self.active:
            return episodes
        parts: list = [None] * self.world_size
        dist.all_gather_object(parts, episodes)
        parts = [p for p in parts if p]
        if not parts:
            return {}
        return {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}

    def broadcast_module(self, module: torch.nn.Module) -> None:
        """Rank 0's parameters and buffers on every rank."""
        if not self.active:
            return
        for tensor in [*module.parameters(), *module.buffers()]:
            dist.broadcast(tensor.data, src=0)

    def barrier(self) -> None:
        if self.active:
            dist.barrier()

    def close(self) -> None:
        if self.active and dist.is_initialized():
            dist.destroy_process_group()


def from_environment(device: torch.device) -> Group:
    """The group ``torchrun`` describes in the environment (gloo on CPU, NCCL on GPUs)."""
    missing = [name for name in TORCHRUN_VARIABLES if name not in os.environ]
    if missing:
        raise ValueError(f"--distributed runs under torchrun (e.g. `torchrun --nproc-per-node 2 -m agents.cli "
                         f"train --distributed ...`); {', '.join(missing)} not set")
    rank, world = int(os.environ["RANK"]), int(os.environ["WORLD_SIZE"])
    local_rank = int(os.environ["LOCAL_RANK"])
    local_world = int(os.environ.get("LOCAL_WORLD_SIZE", world))
    on_gpu = device.type == "cuda"
    if on_gpu:
        torch.cuda.set_device(local_rank)
    if not dist.is_initialized():
        dist.init_process_group("nccl" if on_gpu else "gloo", rank=rank, world_size=world,
                                timeout=datetime.timedelta(minutes=10))
    return Group(rank, world, local_rank, local_world, f"cuda:{local_rank}" if on_gpu else "cpu")
