"""benchmarks/tracking_ablation.py: every variant trains from scratch at one budget, runs resume, then one table."""

from __future__ import annotations

import json
import sys
from pathlib import Path


def _fake_run(run, iteration):
    run.mkdir(parents=True)
    (run / "checkpoint.pt").write_bytes(b"")
    (run / "policy.pt").write_bytes(b"")
    (run / "history.json").write_text(json.dumps([{"iteration": i} for i in range(1, iteration + 1)]))


def test_each_variant_trains_once_to_the_budget_and_all_are_scored_together(tmp_path, monkeypatch, load_benchmark):
    ablation = load_benchmark("tracking_ablation")
    calls = []
    monkeypatch.setattr(ablation.subprocess, "call", lambda command: calls.append(command) or 0)
    out = tmp_path / "abl"
    _fake_run(out / "ours", 5)  # done
    _fake_run(out / "wo_fc", 3)  # interrupted
    (out / "wo_as").mkdir(parents=True)  # never started: its policy is missing after the (faked) training
    monkeypatch.setattr(ablation, "saved_level_iterations", lambda run: 2 if (run / "checkpoint.pt").exists() else None)
    code = ablation.main(["--out", str(out), "--iterations", "5", "--variants", "ours", "wo_fc", "wo_as",
                          "--motions", "builtin", "--heldout", "builtin", "--init-std", "0.3", "--seed", "4",
                          "--level-iterations", "2"])
    trains = [c for c in calls if "train" in c]
    assert [c[c.index("--out-dir") + 1] for c in trains] == [str(out / "wo_fc"), str(out / "wo_as")]
    assert trains[0][-1] == "--resume" and "--variant" not in trains[0]  # a run keeps its own settings
    fresh = trains[1]
    for flag, value in (("--variant", "wo_as"), ("--motions", "builtin"), ("--seed", "4"), ("--init-std", "0.3"),
                        ("--iterations", "5"), ("--level-iterations", "2")):
        assert fresh[fresh.index(flag) + 1] == value
    assert code == 2  # wo_as wrote no policy, so nothing is scored
    assert not any("tracking_table.py" in " ".join(c) for c in calls)

    calls.clear()
    (out / "wo_fc" / "history.json").write_text(json.dumps([{"iteration": 5}]))
    code = ablation.main(["--out", str(out), "--iterations", "5", "--variants", "ours", "wo_fc", "--no-train",
                          "--heldout", "builtin", "--shipped", "ship.pt"])
    assert code == 0 and len(calls) == 1
    table = calls[0]
    assert table[0] == sys.executable and table[1].endswith("tracking_table.py")
    policies = [table[i + 1] for i, arg in enumerate(table) if arg == "--policy"]
    assert policies == ["shipped CPU tracker=ship.pt", f"ours={out / 'ours' / 'policy.pt'}",
                        f"w/o F.C.={out / 'wo_fc' / 'policy.pt'}"]
    assert "--by-family" in table
    parse = load_benchmark("tracking_table").parse_labelled  # the parser tracking_table reads --policy with
    assert all(parse(f"{label}=x.pt") == (label, "x.pt") for label in ablation.LABELS.values())  # no "=" in a label


def test_the_task_sets_are_built_once_and_never_taken_half_written(tmp_path, monkeypatch, load_benchmark):
    ablation = load_benchmark("tracking_ablation")
    calls = []

    def build(command):
        calls.append(command)
        folder = command[command.index("generation.data.heldout") + 1]
        Path(folder).mkdir(parents=True, exist_ok=True)
        return 1 if len(calls) == 1 else 0  # the first build fails part-way

    monkeypatch.setattr(ablation.subprocess, "call", build)
    target = tmp_path / "sets" / "motions_train"
    try:
        ablation.built_set(target, "train", 2, with_builtin=True)
    except SystemExit as stop:
        assert stop.code == 2
    assert not target.exists()  # the failed build is not taken for a set
    assert ablation.built_set(target, "train", 2, with_builtin=True) == str(target)
    assert target.is_dir() and "--with-builtin" in calls[-1] and calls[-1][calls[-1].index("--split") + 1] == "train"
    assert ablation.built_set(target, "train", 2, with_builtin=True) == str(target) and len(calls) == 2


def test_runs_of_another_curriculum_schedule_are_refused_not_rescored(tmp_path, capsys, load_benchmark):
    from agents.torchrl.checkpoint_io import save_checkpoint

    ablation = load_benchmark("tracking_ablation")
    old = tmp_path / "abl" / "ours"
    old.mkdir(parents=True)
    save_checkpoint({"config": {"variant": "ours"}}, old / "checkpoint.pt")  # saved before the setting: 2,000
    assert ablation.saved_level_iterations(old) == 2000 and ablation.saved_level_iterations(tmp_path) is None
    code = ablation.main(["--out", str(tmp_path / "abl"), "--iterations", "5", "--variants", "ours",
                          "--motions", "builtin", "--heldout", "builtin", "--level-iterations", "300"])
    assert code == 2 and "trained with --level-iterations 2000" in capsys.readouterr().err
    save_checkpoint({"config": {"variant": "ours", "level_iterations": 300}}, old / "checkpoint.pt")
    code = ablation.main(["--out", str(tmp_path / "abl"), "--iterations", "5", "--variants", "ours",
                          "--motions", "builtin", "--heldout", "builtin"])  # the flag left out: the default
    assert code == 2 and "trained with --level-iterations 300, not 2000" in capsys.readouterr().err
