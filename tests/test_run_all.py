"""benchmarks/run_all.py: every benchmark is in it, and a run writes one report with each one's output."""

from __future__ import annotations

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


@pytest.mark.slow
def test_the_quick_mode_runs_every_benchmark(tmp_path, load_benchmark):
    assert load_benchmark("run_all").main(["--quick", "--out", str(tmp_path)]) == 0
