"""A training process killed with SIGKILL resumes from its last checkpoint without a break in its curves."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

ARGS = ["train", "--num-envs", "4", "--steps-per-env", "8", "--minibatches", "2", "--epochs", "1",
        "--checkpoint-every", "1"]


def _history(run):
    path = run / "history.json"
    return json.loads(path.read_text()) if path.is_file() else []


@pytest.mark.skipif(sys.platform == "win32", reason="SIGKILL")
def test_killed_run_resumes_its_curves(tmp_path):
    run = tmp_path / "run"
    command = [sys.executable, "-m", "agents.cli", "-q", *ARGS, "--out-dir", str(run), "--iterations", "1000"]
    process = subprocess.Popen(command, env={**os.environ, "MUJOCO_GL": "egl"})
    try:
        deadline = time.monotonic() + 240
        while len(_history(run)) < 3 and time.monotonic() < deadline and process.poll() is None:
            time.sleep(0.5)
    finally:
        process.send_signal(signal.SIGKILL)
        process.wait()
    before = _history(run)
    assert len(before) >= 3, "the run did not checkpoint in time"
    done = before[-1]["iteration"]
    subprocess.run([sys.executable, "-m", "agents.cli", "-q", *ARGS, "--out-dir", str(run),
                    "--iterations", str(done + 2), "--resume"], check=True, env={**os.environ, "MUJOCO_GL": "egl"})
    after = _history(run)
    iterations = [entry["iteration"] for entry in after]
    assert iterations == list(range(1, done + 3))  # no reset of the iteration count, no gap, no repeat
    assert after[:done] == before[:done]
    # The learning rate continues from where it was: at most one adaptation step (x1.5) per minibatch.
    lr_before, lr_after = before[-1]["learning_rate"], after[done]["learning_rate"]
    assert lr_after <= lr_before * 1.5 ** 2 + 1e-12 and lr_after >= lr_before / 1.5 ** 2 - 1e-12
