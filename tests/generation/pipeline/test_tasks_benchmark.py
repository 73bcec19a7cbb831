"""benchmarks/tasks.py: every condition of the task table, resumable results, Wilson intervals."""

from __future__ import annotations

import json

import pytest


def test_wilson_interval_by_hand(load_benchmark):
    script = load_benchmark("tasks")
    # p = 0.8, n = 10: centre (0.8 + 1.96^2/20) / (1 + 1.96^2/10) = 0.7167,
    # half 1.96 sqrt(0.016 + 1.96^2/400) / 1.3842 = 0.2266.
    low, high = script.wilson(8, 10)
    assert low == pytest.approx(0.4902, abs=1e-3) and high == pytest.approx(0.9433, abs=1e-3)
    assert script.wilson(0, 5)[0] == 0.0 and script.wilson(5, 5)[1] == 1.0


def test_failure_reasons_group_alike_reasons_and_show_their_medians(load_benchmark):
    script = load_benchmark("tasks")
    records = [{"task": "sofa_sitting", "condition": "interactive", "success": False,
                "reason": f"fell at {t} s (pelvis {p} m, torso tilt {a} deg)"} for t, p, a in
               ((1.2, 0.40, 60), (1.8, 0.30, 80), (2.0, 0.35, 70))]
    records += [{"task": "sofa_sitting", "condition": "interactive", "success": False,
                 "reason": "the pelvis never comes over the seat"},
                {"task": "sofa_sitting", "condition": "interactive", "success": True, "reason": "sat 2.5 s"},
                {"task": "sofa_sitting", "condition": "gen_kin", "success": False, "reason": "fell at 9 s"}]
    reasons = script.failure_reasons(records, "interactive")["sofa_sitting"]
    assert reasons == ["3x fell at 1.8 s (pelvis 0.35 m, torso tilt 70 deg), medians",
                       "1x the pelvis never comes over the seat"]


def test_quick_run_fills_every_condition_and_resumes(tmp_path, capsys, load_benchmark):
    script = load_benchmark("tasks")
    argv = ["--quick", "--tasks", "chair_navigation", "--trials", "1", "--out", str(tmp_path)]
    assert script.main(argv) == 0
    records = [json.loads(line) for line in (tmp_path / "trials.jsonl").read_text().splitlines()]
    conditions = {"demo_kin", "demo_tracked", "gen_kin", "interactive", "text_kin", "text_tracked", "image_kin",
                  "image_tracked"}
    assert {(r["task"], r["condition"]) for r in records} == {(t, c) for t in ("chair_navigation",)
                                                              for c in conditions}
    assert all(isinstance(r["success"], bool) and r["reason"] for r in records)
    # The procedural demonstrations do the task (the criteria's check).
    assert all(r["success"] for r in records if r["condition"] == "demo_kin")
    table = (tmp_path / "tasks.md").read_text()
    assert "| chair_navigation |" in table and "demonstration, kinematic" in table
    # A second run finds every result and runs nothing.
    assert script.main(argv) == 0
    assert len((tmp_path / "trials.jsonl").read_text().splitlines()) == len(records)
    assert "0 trials to run" in capsys.readouterr().err
    # Other settings into the same folder are refused.
    with pytest.raises(SystemExit, match="other settings"):
        script.main([*argv, "--hold-s", "1.0"])


def test_closed_loop_columns_are_added_behind_a_flag_and_resume(tmp_path, capsys, load_benchmark):
    script = load_benchmark("tasks")
    argv = ["--quick", "--tasks", "ball_kicking", "--trials", "1", "--out", str(tmp_path)]
    assert script.main([*argv, "--closed-loop", "--closed-duration-s", "1.5"]) == 0
    records = [json.loads(line) for line in (tmp_path / "trials.jsonl").read_text().splitlines()]
    closed = {r["condition"]: r for r in records if r["condition"] in script.CLOSED_CONDITIONS}
    assert set(closed) == set(script.CLOSED_CONDITIONS)
    assert all(isinstance(r["success"], bool) and r["reason"] for r in closed.values())
    assert closed["closed_tracked"]["latency"]["replans"] == 1 and "reference_kinematic" in closed["closed_tracked"]
    assert "Closed loop (beyond the paper)" in (tmp_path / "tasks.md").read_text()
    # The default run's settings are untouched (its results resume), the closed loop's are kept apart.
    assert "closed_loop" not in json.loads((tmp_path / "settings.json").read_text())
    assert json.loads((tmp_path / "closed_loop.json").read_text())["duration_s"] == 1.5
    assert script.main(argv) == 0
    assert "0 trials to run" in capsys.readouterr().err
    with pytest.raises(SystemExit, match="other settings"):
        script.main([*argv, "--closed-loop", "--closed-duration-s", "1.5", "--replan-every", "0.5"])
    with pytest.raises(SystemExit):
        script.parse_args([*argv, "--closed-loop", "--latency-s", "2.0"])


def test_results_made_with_other_weights_under_the_same_path_are_not_resumed(tmp_path, load_benchmark):
    import shutil

    script = load_benchmark("tasks")
    generator = tmp_path / "generator"
    shutil.copytree(script.SHIPPED_GENERATOR, generator)
    out = tmp_path / "out"
    argv = ["--quick", "--tasks", "chair_navigation", "--trials", "1", "--out", str(out), "--generator", str(generator)]
    assert script.main(argv) == 0
    before = json.loads((out / "settings.json").read_text())["weights"]["generator"]
    assert before == script.fingerprint(generator)
    (generator / "generation_config.json").write_text("{}\n")  # the same folder, other contents
    with pytest.raises(SystemExit, match="other settings"):
        script.main(argv)
