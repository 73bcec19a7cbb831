"""Data-parallel training: 2 CPU ranks on gloo under torchrun against one process on the combined batch."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from agents.torchrl.checkpoint_io import load_checkpoint
from agents.torchrl.train import TrainConfig, Trainer

ROOT = Path(__file__).resolve().parents[2]
ENVS_PER_RANK = 2
SETTINGS = dict(steps_per_env=8, epochs=2, minibatches=1, tensorboard=False, checkpoint_every=1, seed=3,
                torch_threads=1)

# Each rank trains with mean actions (so that collection does not depend on how the action noise is
# drawn), records the gradient its first optimizer step applies (averaged over the ranks and clipped),
# checks after every update that both ranks hold the same parameters, and writes what it recorded.
WORKER = """
import sys, torch, torch.distributed as dist
from torchrl.envs import ExplorationType
from agents.torchrl.train import TrainConfig, Trainer

out = sys.argv[1]
trainer = Trainer(TrainConfig(distributed=True, num_envs={envs}, out_dir=out, **{settings}))
trainer.exploration = ExplorationType.DETERMINISTIC
grads = []
trainer.optimizer.register_step_pre_hook(
    lambda optimizer, args, kwargs: grads.append(torch.cat([p.grad.reshape(-1) for p in trainer.loss.parameters()])))
for _ in range(2):
    trainer.train(1, progress=False)
    flat = torch.cat([p.detach().reshape(-1) for p in trainer.loss.parameters()])
    gathered = [torch.empty_like(flat) for _ in range(2)]
    dist.all_gather(gathered, flat)
    assert torch.equal(gathered[0], gathered[1]), "ranks disagree after an update"
    if trainer.iteration == 1:
        torch.save({{"grad": grads[0], "lr": torch.tensor(trainer.learning_rate, dtype=torch.float64), "norm": trainer.actor_net.norm.mean,
                     "var": trainer.critic_net.norm.var}}, f"{{out}}/rank{{trainer.group.rank}}.pt")
trainer.close()
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _torchrun(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": "egl", "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    command = [sys.executable, "-m", "torch.distributed.run", "--nproc-per-node", "2", "--master-addr", "127.0.0.1",
               "--master-port", str(_free_port()), *args]
    return subprocess.run(command, cwd=cwd, env=env, capture_output=True, text=True, timeout=600)


def test_two_gloo_ranks_match_one_process_on_the_combined_batch(tmp_path):
    """The averaged gradient of the first step equals the single process's on the combined batch.

    Parameters after Adam steps are not compared elementwise: Adam's first step moves each
    parameter by about the learning rate in the direction of its gradient's sign, so a gradient
    of 1e-9 whose float32 sum differs in order can flip and move by 2 x lr. Measured on this
    test: gradients agree to 4e-7 relative (L2); the parameters after two steps differ by up to 1.4e-3.
    """
    script = tmp_path / "worker.py"
    script.write_text(WORKER.format(envs=ENVS_PER_RANK, settings=SETTINGS))
    done = _torchrun([str(script), str(tmp_path / "ranks")], ROOT)
    assert done.returncode == 0, done.stderr[-3000:]
    ranks = [torch.load(tmp_path / "ranks" / f"rank{r}.pt", weights_only=True) for r in range(2)]
    assert all(torch.equal(ranks[0][k], ranks[1][k]) for k in ranks[0])

    from torchrl.envs import ExplorationType

    single = Trainer(TrainConfig(num_envs=2 * ENVS_PER_RANK, out_dir=str(tmp_path / "single"), **SETTINGS))
    single.exploration = ExplorationType.DETERMINISTIC
    grads = []
    single.optimizer.register_step_pre_hook(
        lambda optimizer, args, kwargs: grads.append(torch.cat([p.grad.reshape(-1) for p in single.loss.parameters()])))
    single.train(1, progress=False)
    single.close()
    grad, ranked = grads[0], ranks[0]["grad"]
    assert grad.abs().max() > 1e-2  # a real gradient, so agreement is not trivial
    assert float((ranked - grad).norm() / grad.norm()) < 1e-5
    torch.testing.assert_close(ranked, grad, rtol=0, atol=1e-6)
    assert float(ranks[0]["lr"]) == single.learning_rate  # the KL-adapted rate, from the all-reduced KL
    # Normalizer moments merged over the ranks in float64.
    torch.testing.assert_close(ranks[0]["norm"], single.actor_net.norm.mean, rtol=1e-9, atol=1e-7)
    torch.testing.assert_close(ranks[0]["var"], single.critic_net.norm.var, rtol=1e-7, atol=1e-7)


def test_the_cli_trains_under_torchrun_and_rank_0_alone_writes_the_run(tmp_path):
    out = tmp_path / "run"
    done = _torchrun(["-m", "agents.cli", "-q", "train", "--distributed", "--out-dir", str(out), "--iterations", "1",
                      "--num-envs", "2", "--steps-per-env", "8", "--epochs", "1", "--minibatches", "1",
                      "--torch-threads", "1"], ROOT)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.count("zerowbc train: 1 iteration (32 env steps)") == 1  # both ranks' steps, said once
    checkpoint = load_checkpoint(out / "checkpoint.pt", "zerowbc.tracker")
    assert checkpoint["iteration"] == 1 and checkpoint["config"]["distributed"]


def test_distributed_outside_torchrun_is_one_clear_error(monkeypatch):
    for name in ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT"):
        monkeypatch.delenv(name, raising=False)
    with pytest.raises(ValueError, match="--distributed runs under torchrun"):
        Trainer(TrainConfig(distributed=True, num_envs=2, tensorboard=False))

