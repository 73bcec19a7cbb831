"""Training runs are never lost: an existing run is refused, one trainer holds a folder, Ctrl-C
checkpoints, kills leave no debris, and bad settings are one error line before anything is written."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from agents import cli
from agents.torchrl.checkpoint_io import load_checkpoint, save_checkpoint
from agents.torchrl.train import (
    CHECKPOINT_NAME,
    HISTORY_NAME,
    POLICY_NAME,
    TrainConfig,
    Trainer,
    TrainingInterrupted,
    policy_state,
)
from zerowbc_envs.utils.run_dir import LOCK_NAME, RunLock

TINY = ["--num-envs", "2", "--steps-per-env", "4", "--epochs", "1", "--minibatches", "1"]


def _train(capsys, *args: str) -> tuple[int, str]:
    try:
        code = cli.main(["--quiet", "train", *args])
    except SystemExit as exit_info:
        code = exit_info.code
    return code, capsys.readouterr().err


def _config(run: Path, iterations: int) -> TrainConfig:
    return TrainConfig(out_dir=str(run), num_envs=2, steps_per_env=4, epochs=1, minibatches=1,
                       iterations=iterations, checkpoint_every=1, tensorboard=False)


@pytest.mark.parametrize("args, message", [
    (["--num-envs", "0"], "num_envs must be a whole number >= 1"),
    (["--checkpoint-every", "0"], "checkpoint_every must be a whole number >= 1"),
    (["--iterations", "0"], "iterations must be a whole number >= 1"),
    (["--lr-bounds", "1", "0"], "lr_bounds must be LOW HIGH with 0 < LOW <= HIGH"),
    (["--learning-rate", "nan"], "learning_rate must be a finite number"),
    (["--reset-noise-scale", "1e6"], "reset_noise_scale must be in"),
    (["--num-envs", "2", "--steps-per-env", "3", "--minibatches", "4"], "divisible by minibatches"),
])
def test_bad_settings_are_one_line_and_write_nothing(tmp_path, capsys, args, message):
    run = tmp_path / "run"
    code, err = _train(capsys, "--out-dir", str(run), *args)
    assert code == 2 and message in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    assert not run.exists()


def test_existing_run_needs_resume_or_force(tmp_path, capsys):
    run = tmp_path / "run"
    (run / "tensorboard").mkdir(parents=True)
    (run / "tensorboard" / "events.old").write_text("old")
    save_checkpoint({"format": "zerowbc.tracker", "iteration": 7}, run / CHECKPOINT_NAME)
    code, err = _train(capsys, "--out-dir", str(run), "--iterations", "1", *TINY)
    assert code == 2 and "already holds a run" in err and "--force" in err
    assert load_checkpoint(run / CHECKPOINT_NAME)["iteration"] == 7  # untouched

    leftover = run / ".checkpoint.x1y2.tmp.pt"  # what a SIGKILL during a write leaves
    leftover.write_bytes(b"\0" * 1024)
    code, err = _train(capsys, "--out-dir", str(run), "--iterations", "1", *TINY, "--force")
    assert code == 0, err
    assert load_checkpoint(run / CHECKPOINT_NAME)["iteration"] == 1
    assert not (run / "tensorboard" / "events.old").exists() and not leftover.exists()


def test_resume_needs_a_checkpoint_and_more_iterations(tmp_path, capsys):
    run = tmp_path / "run"
    code, err = _train(capsys, "--out-dir", str(run), "--iterations", "1", *TINY, "--resume")
    assert code == 2 and "no checkpoint at" in err
    trainer = Trainer(_config(run, 1))
    trainer.train(progress=False)
    trainer.close()
    code, err = _train(capsys, "--out-dir", str(run), "--iterations", "1", *TINY, "--resume")
    assert code == 2 and "already at iteration 1" in err


def test_a_second_trainer_is_refused_with_the_holder_named(tmp_path, capsys):
    run = tmp_path / "run"
    with RunLock(run):
        code, err = _train(capsys, "--out-dir", str(run), "--iterations", "1", *TINY)
    assert code == 2 and f"pid {os.getpid()}" in err and "another process" in err


def test_a_killed_holder_does_not_block(tmp_path):
    run = tmp_path / "run"
    holder = subprocess.Popen([sys.executable, "-c", (
        "import sys, time; from zerowbc_envs.utils.run_dir import RunLock\n"
        f"RunLock({str(run)!r}).acquire(); print('held', flush=True); time.sleep(60)")],
        stdout=subprocess.PIPE, text=True, cwd=Path(__file__).resolve().parents[2])
    assert holder.stdout.readline().strip() == "held"
    with pytest.raises(ValueError, match=f"pid {holder.pid}"):
        RunLock(run).acquire()
    holder.send_signal(signal.SIGKILL)
    holder.wait()
    assert json.loads((run / LOCK_NAME).read_text())["pid"] == holder.pid  # the file stays, the lock does not
    with RunLock(run):
        assert json.loads((run / LOCK_NAME).read_text())["pid"] == os.getpid()


def test_ctrl_c_finishes_the_iteration_and_checkpoints(tmp_path, monkeypatch):
    run = tmp_path / "run"
    trainer = Trainer(_config(run, 10))
    update = trainer._update
    calls = []

    def update_then_interrupt(batch):
        calls.append(1)
        if len(calls) == 2:
            os.kill(os.getpid(), signal.SIGINT)  # arrives mid-iteration
        return update(batch)

    monkeypatch.setattr(trainer, "_update", update_then_interrupt)
    # What the process had before: the default handler, or SIG_IGN under `nohup ... &` (a background CI run).
    before = signal.getsignal(signal.SIGINT)
    with pytest.raises(TrainingInterrupted, match="interrupted at iteration 2"):
        trainer.train(progress=False)
    trainer.close()
    state = load_checkpoint(run / CHECKPOINT_NAME)
    assert state["iteration"] == 2 and len(state["history"]) == 2
    assert load_checkpoint(run / POLICY_NAME)["iteration"] == 2
    assert len(json.loads((run / HISTORY_NAME).read_text())) == 2
    assert signal.getsignal(signal.SIGINT) is before  # restored

    resumed = Trainer(_config(run, 3), resume=True)
    assert resumed.iteration == 2
    resumed.train(progress=False)
    resumed.close()
    assert load_checkpoint(run / CHECKPOINT_NAME)["iteration"] == 3


def test_companions_that_lag_the_checkpoint_are_rewritten(tmp_path):
    run = tmp_path / "run"
    trainer = Trainer(_config(run, 2))
    trainer.train(progress=False)
    trainer.close()
    stale = policy_state(load_checkpoint(run / CHECKPOINT_NAME)) | {"iteration": 1}
    save_checkpoint(stale, run / POLICY_NAME)  # as a kill between the two writes once left it
    (run / HISTORY_NAME).write_text("[]")
    resumed = Trainer(_config(run, 3), resume=True)
    resumed.close()
    assert load_checkpoint(run / POLICY_NAME)["iteration"] == 2
    assert len(json.loads((run / HISTORY_NAME).read_text())) == 2


def test_resume_keeps_the_runs_settings_not_the_defaults(tmp_path, capsys):
    # Issue 10, defect 1: a resume that repeats none of the run's settings used to fall back to 64 envs,
    # 24 steps and 5 epochs.
    run = tmp_path / "run"
    code, err = _train(capsys, "--out-dir", str(run), "--iterations", "1", *TINY, "--learning-rate", "0.0005")
    assert code == 0, err
    code, err = _train(capsys, "--out-dir", str(run), "--iterations", "2", "--resume")
    assert code == 0, err
    state = load_checkpoint(run / CHECKPOINT_NAME)
    config = state["config"]
    assert state["iteration"] == 2
    assert (config["num_envs"], config["steps_per_env"], config["epochs"], config["minibatches"]) == (2, 4, 1, 1)
    assert config["learning_rate"] == 0.0005 and state["config_changes"] == []
    code, err = _train(capsys, "--out-dir", str(run), "--iterations", "3", "--resume", "--epochs", "2")
    assert code == 0, err
    changes = load_checkpoint(run / CHECKPOINT_NAME)["config_changes"]
    assert changes == [{"iteration": 2, "changes": {"epochs": [1, 2]}}]  # a setting given is applied and recorded
