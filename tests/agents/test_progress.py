"""Progress feedback: bars on stderr for demo, demo --all and evaluate; train's start line and end summary."""

from __future__ import annotations

import re

from agents.cli import main
from zerowbc_envs.motion.builtin import builtin_names

TINY = ["--num-envs", "2", "--steps-per-env", "4", "--epochs", "1", "--minibatches", "1"]


def test_evaluate_shows_a_bar_of_its_episodes_unless_quiet(tmp_path, capsys):
    assert main(["evaluate", "--policy", "feedforward", "--clip", "stand", "--clip", "wave_left",
                 "--out", str(tmp_path / "a")]) == 0
    err = capsys.readouterr().err
    assert "feedforward" in err and "2/2" in err and "episode" in err
    assert main(["-q", "evaluate", "--policy", "feedforward", "--clip", "stand", "--out", str(tmp_path / "b")]) == 0
    assert "1/1" not in capsys.readouterr().err


def test_demo_all_shows_each_clips_steps(tmp_path, capsys):
    assert main(["demo", "--all", "--seconds", "0.1", "--size", "32x48", "--no-inset", "--policy", "feedforward",
                 "--out", str(tmp_path)]) == 0
    err = capsys.readouterr().err
    names = builtin_names()
    for k, name in enumerate(names, 1):
        assert f"{name} ({k}/{len(names)})" in err
    assert err.count("5/5") >= len(names)  # 0.1 s at 50 Hz: five steps each


def test_train_says_what_it_will_do_and_what_it_did(tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["-q", "train", "--out-dir", str(run), "--iterations", "2", "--checkpoint-every", "5", *TINY]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == (f"zerowbc train: variant ours from iteration 0 to 2, 2 envs x 4 steps per iteration, "
                        f"only-positive rewards on, into {run}")
    assert re.fullmatch(rf"zerowbc train: 2 iterations \(16 env steps\) in [0-9.]+ s, now at iteration 2; "
                        rf"checkpoint {re.escape(str(run / 'checkpoint.pt'))}", lines[-1]), lines[-1]
    assert (run / "checkpoint.pt").is_file()
