"""benchmarks/gpu_train.py, the prepared GPU lease, checked on the CPU for everything but speed."""

from __future__ import annotations

import json

import pytest


def test_the_whole_lease_runs_on_the_cpu(tmp_path, load_benchmark):
    script = load_benchmark("gpu_train")
    assert script.main(["--device", "cpu", "--out", str(tmp_path), "--worlds", "4", "8", "--budget-s", "2",
                        "--torch-threads", "1", "--motions", "builtin"]) == 0
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["check"]["ok"] and report["check"]["actor_max_abs_diff"] == 0.0
    assert [row["worlds"] for row in report["throughput"]] == [4, 8]
    assert [row["batch"] for row in report["torch_step"]] == [4, 8]
    assert all(row["ok"] and row["max_gap"] < 1e-9 and row["torch_ms"] > 0 for row in report["torch_step"])
    assert all(row["stepping_env_steps_per_s"] > 0 and row["iteration_s"] > 0 for row in report["throughput"])
    config = report["training"]["config"]
    assert config["num_envs"] == 8 and report["training"]["iterations"] >= 1
    # The CPU run's curriculum: from level 3, the next level after 1,536,000 env steps (8,000 iterations of 8 x 24).
    assert config["start_level"] == 3 and config["level_iterations"] == 8000 and config["epochs"] == 3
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


def test_the_curriculum_timer_is_the_cpu_runs_in_env_steps_and_the_task_set_is_built_once(tmp_path, monkeypatch,
                                                                                        load_benchmark):
    script = load_benchmark("gpu_train")
    assert script.level_iterations(1_536_000, 64) == 1000  # the CPU run's own schedule
    assert script.level_iterations(1_536_000, 4096) == 16 and script.level_iterations(10, 8192) == 1
    commands = []

    def build(command, **_):  # the builder writes its folder
        commands.append(command)
        __import__("pathlib").Path(command[3]).mkdir(parents=True)

    monkeypatch.setattr(script.subprocess, "run", build)
    folder = tmp_path / "task_train"
    assert script.task_motions(folder) == str(folder) == script.task_motions(folder)
    assert len(commands) == 1 and commands[0][1:] == ["-m", "generation.data.heldout", str(folder), "--split", "train",
                                                      "--set", "tasks", "--per-task", "8", "--with-builtin"]


def test_the_lease_carries_the_versions_this_checkout_runs():
    import importlib.metadata
    import re
    from pathlib import Path

    script = (Path(__file__).resolve().parents[1] / "benchmarks" / "gpu_train.sh").read_text()
    pins = re.findall(r"([A-Za-z0-9_.-]+)==([0-9][^\s)]*)", re.search(r"WHEELS=\((.*?)\)", script, re.S).group(1))
    assert {"mujoco", "torchrl", "mink", "qpsolvers", "daqp"} <= {name for name, _ in pins}
    for name, version in pins:
        assert importlib.metadata.version(name) == version, name


def test_bad_settings_and_a_failed_motion_build_are_one_line_and_status_2(tmp_path, capsys, monkeypatch,
                                                                          load_benchmark):
    script = load_benchmark("gpu_train")
    for flags in (["--start-level", "0"], ["--start-level", "11"], ["--level-env-steps", "0"], ["--epochs", "0"]):
        assert script.main(["--device", "cpu", "--out", str(tmp_path / "bad"), *flags]) == 2
        assert "--start-level" in capsys.readouterr().err
    assert script.main(["--device", "cpu", "--out", str(tmp_path / "bad"), "--physics", "warp", "--motions", "tasks"]) == 2
    assert "scene props" in capsys.readouterr().err

    def fail(command, **_):
        raise script.subprocess.CalledProcessError(1, command)

    monkeypatch.setattr(script.subprocess, "run", fail)
    assert script.main(["--device", "cpu", "--out", str(tmp_path / "build")]) == 2
    assert "building the task motions failed" in capsys.readouterr().err
    report = json.loads((tmp_path / "build" / "report.json").read_text())
    assert report["args"]["motions"] == "tasks" and "status 1" in report["motions"]["error"]


BLOCKER = '''
import sys


class _Absent:
    """The packages the lease leaves behind (gpu_train.sh): importing one fails, as on the GPU image."""

    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("mujoco_studio", "mujoco_studio_wasm", "OpenGL", "glfw", "websockets"):
            raise ImportError(f"{name} is not carried to the GPU machine")


sys.meta_path.insert(0, _Absent())
'''


def test_the_lease_runs_without_the_viewer_packages_it_leaves_behind(tmp_path):
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    (tmp_path / "site").mkdir()
    (tmp_path / "site" / "sitecustomize.py").write_text(BLOCKER)
    env = {**os.environ, "PYTHONPATH": f"{tmp_path / 'site'}{os.pathsep}{root}", "OMP_NUM_THREADS": "1"}
    result = subprocess.run([sys.executable, str(root / "benchmarks" / "gpu_train.py"), "--device", "cpu", "--out",
                             str(tmp_path / "out"), "--worlds", "4", "--budget-s", "1", "--torch-threads", "1",
                             "--no-torch-step", "--motions", "builtin"], env=env, capture_output=True, text=True,
                            timeout=600)
    assert result.returncode == 0, result.stderr[-2000:]
    assert json.loads((tmp_path / "out" / "report.json").read_text())["training"]["iterations"] >= 1
    probe = subprocess.run([sys.executable, "-c", "import OpenGL"], env=env, capture_output=True, text=True)
    assert probe.returncode != 0 and "not carried" in probe.stderr  # the blocker works
