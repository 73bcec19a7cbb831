"""benchmarks/gpu_train.py, the prepared GPU lease, checked on the CPU for everything but speed."""

from __future__ import annotations

import json

import pytest


def test_the_whole_lease_runs_on_the_cpu(tmp_path, load_benchmark):
    script = load_benchmark("gpu_train")
    assert script.main(["--device", "cpu", "--out", str(tmp_path), "--worlds", "4", "8", "--budget-s", "2",
                        "--torch-threads", "1"]) == 0
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["check"]["ok"] and report["check"]["actor_max_abs_diff"] == 0.0
    assert [row["worlds"] for row in report["throughput"]] == [4, 8]
    assert [row["batch"] for row in report["torch_step"]] == [4, 8]
    assert all(row["ok"] and row["max_gap"] < 1e-9 and row["torch_ms"] > 0 for row in report["torch_step"])
    assert all(row["stepping_env_steps_per_s"] > 0 and row["iteration_s"] > 0 for row in report["throughput"])
    assert report["training"]["config"]["num_envs"] == 8 and report["training"]["iterations"] >= 1
    assert {p.name for p in (tmp_path / "tracker").iterdir()} >= {"checkpoint.pt", "policy.pt", "history.json"}
    assert "| 8 |" in (tmp_path / "throughput.md").read_text()
    # Everything that comes back fits the device tool's limits: at most 8 files, 16 MiB each.
    files = [p for p in tmp_path.rglob("*") if p.is_file()]
    assert len(files) <= 7 and all(p.stat().st_size < 16 * 2**20 for p in files)


def test_a_missing_gpu_is_one_line_and_status_2(tmp_path, capsys, load_benchmark):
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has a GPU")
    assert load_benchmark("gpu_train").main(["--device", "cuda", "--out", str(tmp_path)]) == 2
    assert "no GPU" in capsys.readouterr().err


@pytest.mark.skipif(__import__("importlib").util.find_spec("mujoco_warp") is None, reason="mujoco_warp not installed")
def test_the_lease_on_warp_physics_checks_it_against_c_mujoco(tmp_path, load_benchmark):
    script = load_benchmark("gpu_train")
    assert script.main(["--device", "cpu", "--out", str(tmp_path), "--worlds", "4", "--budget-s", "1",
                        "--torch-threads", "1", "--physics", "warp", "--no-torch-step"]) == 0
    report = json.loads((tmp_path / "report.json").read_text())
    check = report["physics_check"]
    assert check["ok"] and check["same_terminations"] and check["max_obs_gap"] <= 1e-3
    assert check["max_reward_gap"] <= 1e-5
    assert report["throughput"][0]["physics"] == "warp" and report["training"]["config"]["physics"] == "warp"
