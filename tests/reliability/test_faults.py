"""Faults during training: SIGKILL at random moments (checkpoint writes included), a full disk, SIGINT.

Each asserts that nothing is lost beyond the last checkpoint and that nothing half-written
remains once the run starts again.
"""

from __future__ import annotations

import errno
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from agents import cli
from agents.torchrl import checkpoint_io
from agents.torchrl.checkpoint_io import load_checkpoint
from agents.torchrl.train import CHECKPOINT_NAME, HISTORY_NAME, POLICY_NAME, TrainConfig, Trainer

TINY = ["--num-envs", "2", "--steps-per-env", "4", "--epochs", "1", "--minibatches", "1", "--checkpoint-every", "1"]
ENV = {**os.environ, "MUJOCO_GL": "egl"}


def _staging(run: Path) -> list[Path]:
    return [p for p in run.glob(".*.tmp*") if p.is_file()]


def _history_iterations(run: Path) -> list[int]:
    path = run / HISTORY_NAME
    return [entry["iteration"] for entry in json.loads(path.read_text())] if path.is_file() else []


def _check_consistent(run: Path) -> int:
    """The checkpoint loads; its companions are never ahead of it. Returns its iteration."""
    iteration = load_checkpoint(run / CHECKPOINT_NAME)["iteration"]
    history = _history_iterations(run)
    assert not history or history[-1] <= iteration
    if (run / POLICY_NAME).is_file():
        assert load_checkpoint(run / POLICY_NAME)["iteration"] <= iteration
    return iteration


@pytest.mark.slow  # four training processes: about 1-2 minutes on two cores, more when loaded
@pytest.mark.skipif(sys.platform == "win32", reason="SIGKILL")
def test_sigkill_at_random_moments_loses_nothing_before_the_last_checkpoint(tmp_path):
    """Kill a tiny run (a checkpoint every iteration, so many kills land inside a write) three times at
    random moments, resume each time, and finish: the history is one unbroken run."""
    run = tmp_path / "run"
    rng = random.Random(7)
    target = 0
    for kill in range(3):
        args = [sys.executable, "-m", "agents.cli", "-q", "train", *TINY, "--out-dir", str(run), "--iterations", "10000"]
        if kill:
            args.append("--resume")
        process = subprocess.Popen(args, env=ENV, stderr=subprocess.DEVNULL)
        try:
            deadline = time.monotonic() + 240
            start = _history_iterations(run)[-1] if kill else 0
            while (not _history_iterations(run) or _history_iterations(run)[-1] < start + 2) \
                    and time.monotonic() < deadline and process.poll() is None:
                time.sleep(0.05)
            time.sleep(rng.uniform(0.0, 0.4))  # somewhere inside the following iterations and their writes
        finally:
            process.send_signal(signal.SIGKILL)
            process.wait()
        target = _check_consistent(run)
    # A staging file from the last kill may be there; the next start removes it and resumes.
    subprocess.run([sys.executable, "-m", "agents.cli", "-q", "train", *TINY, "--out-dir", str(run),
                    "--iterations", str(target + 2), "--resume"], check=True, env=ENV, stderr=subprocess.DEVNULL)
    assert not _staging(run)
    assert _history_iterations(run) == list(range(1, target + 3))  # no gap, no repeat across the kills
    assert _check_consistent(run) == target + 2


def _config(run: Path, iterations: int) -> TrainConfig:
    return TrainConfig(out_dir=str(run), num_envs=2, steps_per_env=4, epochs=1, minibatches=1,
                       iterations=iterations, checkpoint_every=1, tensorboard=False)


def test_a_full_disk_during_a_checkpoint_keeps_the_last_one_and_leaves_no_debris(tmp_path, monkeypatch):
    run = tmp_path / "run"
    trainer = Trainer(_config(run, 2))
    trainer.train(progress=False)
    trainer.close()
    saved = (run / CHECKPOINT_NAME).read_bytes()

    real_save = checkpoint_io.torch.save

    def half_then_full(obj, target, *args, **kwargs):  # writes part of the file, then the disk is full
        real_save(obj, target, *args, **kwargs)
        with open(target, "r+b") as handle:
            handle.truncate(max(1, os.path.getsize(target) // 2))
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(checkpoint_io.torch, "save", half_then_full)
    trainer = Trainer(_config(run, 3), resume=True)
    with pytest.raises(OSError, match="No space left"):
        trainer.train(progress=False)
    trainer.close()
    assert (run / CHECKPOINT_NAME).read_bytes() == saved  # the last good checkpoint, untouched
    assert not _staging(run)  # the half-written staging file is gone
    assert _check_consistent(run) == 2


def test_a_full_disk_is_one_line_from_the_command(tmp_path, capsys, monkeypatch):
    run = tmp_path / "run"

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(checkpoint_io.torch, "save", full)
    with pytest.raises(SystemExit) as raised:
        cli.main(["--quiet", "train", *TINY, "--out-dir", str(run), "--iterations", "1"])
    assert raised.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "No space left on device" in err and "Traceback" not in err
    assert not _staging(run)


def _start(run: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "agents.cli", "-q", "train", *TINY, "--out-dir", str(run), *extra],
                            env=ENV, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


@pytest.mark.skipif(sys.platform == "win32", reason="SIGINT")
def test_sigint_to_the_process_checkpoints_and_exits_130(tmp_path):
    run = tmp_path / "run"
    process = _start(run, "--iterations", "10000", "--checkpoint-every", "1000")
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and process.poll() is None and not (run / "tensorboard").is_dir():
        time.sleep(0.1)  # the trainer exists once its TensorBoard folder does
    time.sleep(3.0)  # some iterations, none checkpointed yet (every 1,000)
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 130, err
    # An acknowledgement when the signal arrives, then one line saying where the checkpoint is.
    assert "Traceback" not in err and "checkpoint written" in err.strip().splitlines()[-1]
    iteration = _check_consistent(run)
    assert iteration >= 1 and _history_iterations(run)[-1] == iteration  # the iterations done are kept
    assert not _staging(run)


@pytest.mark.skipif(sys.platform == "win32", reason="SIGINT")
def test_sigint_while_starting_up_is_one_line_and_130(tmp_path):
    run = tmp_path / "run"
    process = _start(run, "--iterations", "10")
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and process.poll() is None and not (run / "run.lock").is_file():
        time.sleep(0.02)  # the lock is taken before the motions load and the trainer is built
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 130, err
    assert "Traceback" not in err and err.strip().count("\n") == 0 and "interrupted" in err
