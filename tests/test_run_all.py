"""benchmarks/run_all.py: every benchmark is in it, and a run writes one report with each one's output."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


def test_every_benchmark_script_is_run(load_benchmark):
    run_all = load_benchmark("run_all")
    scripts = {p.name for p in BENCH.glob("*.py")} - {"run_all.py"} - run_all.DEVICE_ONLY
    assert {s.script for s in run_all.STEPS} == scripts
    assert run_all.DEVICE_ONLY <= {p.name for p in BENCH.glob("*.py")}  # no stale exemption
    assert len({s.name for s in run_all.STEPS}) == len(run_all.STEPS)


def test_a_quick_run_reports_the_output_and_the_failures(tmp_path, monkeypatch, load_benchmark):
    run_all = load_benchmark("run_all")
    assert run_all.main(["--quick", "--only", "curriculum_sampling", "--out", str(tmp_path)]) == 0
    text = (tmp_path / "report.md").read_text()
    assert "## curriculum_sampling" in text and "exit status 0" in text and "machine:" in text
    assert "µs" in text or "us" in text  # the benchmark's own table is in the report
    broken = run_all.Step("broken", "curriculum_sampling.py", (), ("--clips", "not-a-number"))
    monkeypatch.setattr(run_all, "STEPS", (broken,))
    assert run_all.main(["--quick", "--out", str(tmp_path / "b")]) == 1
    assert "failed: broken" in (tmp_path / "b" / "report.md").read_text()


def test_a_rerun_of_one_step_keeps_the_other_sections(tmp_path, monkeypatch, load_benchmark):
    run_all = load_benchmark("run_all")
    first = run_all.Step("first", "curriculum_sampling.py", (), ("--clips", "200", "--batch", "16"))
    second = run_all.Step("second", "curriculum_sampling.py", (), ("--clips", "not-a-number",))
    monkeypatch.setattr(run_all, "STEPS", (first, second))
    assert run_all.main(["--quick", "--out", str(tmp_path)]) == 1
    assert "failed: second" in (tmp_path / "report.md").read_text()
    fixed = run_all.Step("second", "curriculum_sampling.py", (), ("--clips", "300", "--batch", "16"))
    monkeypatch.setattr(run_all, "STEPS", (first, fixed))
    assert run_all.main(["--quick", "--only", "second", "--out", str(tmp_path)]) == 0
    text = (tmp_path / "report.md").read_text()
    assert "2 of 2 benchmarks ran" in text and "failed" not in text
    assert text.index("## first") < text.index("## second")  # the steps' order, not the runs' order
    assert "--clips 300" in text and "--clips 200" in text  # the kept first section and the rerun second
    (tmp_path / "report.md").unlink()
    assert run_all.main(["--quick", "--report-only", "--out", str(tmp_path)]) == 0  # rebuilt, nothing run
    rebuilt = (tmp_path / "report.md").read_text()
    assert rebuilt.split("\n")[3:] == text.split("\n")[3:]  # all but the line with the time it was written
    assert f"{run_all.ROOT}/" not in rebuilt  # paths in the checkout are shown relative to it


def test_the_full_mode_points_the_studies_at_trained_runs(load_benchmark):
    run_all = load_benchmark("run_all")
    steps = {s.name: s for s in run_all.STEPS}
    places = {"out": "/o", "dataset": "/d", "tracking_runs": "runs/t", "generation_runs": "runs/g",
              "tracking_seed": "0", "generation_seed": "1"}
    sets = ["--motions", "runs/task_train", "--heldout", "runs/task_heldout"]
    tracking = run_all.step_args(steps["tracking_ablation"], False, places, sets)
    assert tracking[:4] == ["--out", "runs/t", "--seed", "0"] and tracking[4:8] == sets
    assert "{task_sets}" not in run_all.step_args(steps["tracking_ablation"], False, places, [])
    for name in ("generation_ablation", "generation_ablation_placement"):
        args = run_all.step_args(steps[name], False, places, sets)
        assert args[args.index("--runs") + 1] == "runs/g" and args[args.index("--seed") + 1] == "1"
    tasks = run_all.step_args(steps["tasks"], False, places, sets)
    assert tasks[tasks.index("--general-policy") + 1] == "runs/t/wo_interact/policy.pt"
    for step in run_all.STEPS:  # every placeholder is one that main fills
        for quick in (False, True):
            assert all("{" not in a for a in run_all.step_args(step, quick, places, sets)), step.name


@pytest.mark.slow
def test_the_quick_mode_runs_every_benchmark(tmp_path, load_benchmark):
    assert load_benchmark("run_all").main(["--quick", "--out", str(tmp_path)]) == 0


def test_training_curves_plot_the_runs_and_refuse_what_is_not_a_study(tmp_path, capsys, load_benchmark):
    curves = load_benchmark("training_curves")
    runs = tmp_path / "runs"
    for name, loss in (("a", 2.0), ("b", 1.0)):
        (runs / name).mkdir(parents=True)
        train = [{"step": i, "loss": loss + 1.0 / i, "seconds": 0.5} for i in range(1, 81)]
        (runs / name / "history.json").write_text(json.dumps({"train": train}))
    (runs / "not_a_run").mkdir()
    assert curves.main(["--generation-runs", str(runs), "--shipped", str(tmp_path / "none"),
                        "--out", str(tmp_path / "out")]) == 0
    text = capsys.readouterr().out
    assert "| a | 80 |" in text and "| b | 80 |" in text and "not_a_run" not in text
    assert "| 0.7 |" in text  # 80 steps x 0.5 s
    assert (tmp_path / "out" / "generation.png").stat().st_size > 1000
    for bad in (["--generation-runs", str(tmp_path / "missing")], ["--tracking-runs", str(runs)]):
        with pytest.raises(SystemExit) as exc:
            curves.main([*bad, "--out", str(tmp_path / "o2")])
        assert exc.value.code == 2 and capsys.readouterr().err.count("\n") == 1
