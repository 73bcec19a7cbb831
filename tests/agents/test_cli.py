"""`zerowbc train / evaluate / export` and `demo --policy` end to end, on a tiny budget."""

from __future__ import annotations

import json

from agents.cli import main


def test_train_evaluate_export_and_demo_with_the_policy(tmp_path):
    run = tmp_path / "run"
    assert main(["-q", "train", "--out-dir", str(run), "--iterations", "1", "--num-envs", "4",
                 "--steps-per-env", "8", "--minibatches", "2", "--epochs", "1", "--checkpoint-every", "1"]) == 0
    checkpoint = run / "checkpoint.pt"
    assert checkpoint.is_file()
    assert main(["-q", "train", "--out-dir", str(run), "--iterations", "2", "--num-envs", "4",
                 "--steps-per-env", "8", "--minibatches", "2", "--epochs", "1", "--resume"]) == 0
    assert [h["iteration"] for h in json.loads((run / "history.json").read_text())] == [1, 2]

    assert main(["evaluate", "--policy", str(checkpoint), "--clip", "stand", "--out", str(tmp_path / "eval")]) == 0
    results = json.loads((tmp_path / "eval" / "evaluation.json").read_text())
    assert list(results["per_clip"]) == ["stand"] and "mpipe" in results["mean"]

    assert main(["export", "--policy", str(checkpoint), "--out", str(tmp_path / "export")]) == 0
    assert (tmp_path / "export" / "policy.onnx").stat().st_size > 0

    assert main(["-q", "demo", "--clip", "stand", "--seconds", "0.2", "--size", "64x96", "--policy", str(checkpoint),
                 "--out", str(tmp_path / "demo")]) == 0
    report = json.loads((tmp_path / "demo" / "stand_metrics.json").read_text())
    assert report["policy"] != "feedforward"


def test_demo_runs_the_shipped_policy_when_present(tmp_path, monkeypatch):
    from agents import shipped
    from agents.cli import build_parser

    monkeypatch.setattr(shipped, "SHIPPED_POLICY", tmp_path / "absent.pt")
    assert build_parser().parse_args(["demo"]).policy == "feedforward"
    (tmp_path / "policy.pt").write_bytes(b"")
    monkeypatch.setattr(shipped, "SHIPPED_POLICY", tmp_path / "policy.pt")
    assert build_parser().parse_args(["demo"]).policy == str(tmp_path / "policy.pt")
    assert build_parser().parse_args(["demo", "--policy", "feedforward"]).policy == "feedforward"


def test_train_overrides_reach_the_config():
    from agents.cli import _train_overrides, build_parser
    from agents.torchrl.train import TrainConfig

    args = build_parser().parse_args(["train", "--lr-bounds", "1e-6", "1e-2", "--kl-target", "0.005",
                                      "--reset-noise-scale", "0.3", "--init-from", "run/checkpoint.pt"])
    config = TrainConfig(**_train_overrides(args))
    assert config.lr_bounds == (1e-6, 1e-2) and config.kl_target == 0.005
    assert config.env_config().reset_noise.scale == 0.3 and config.init_from == "run/checkpoint.pt"


def test_init_std_sets_a_new_policy_and_is_refused_on_resume(tmp_path):
    import dataclasses

    import pytest
    import torch

    from agents.cli import _train_overrides, build_parser
    from agents.torchrl.train import TrainConfig, Trainer
    from zerowbc_envs.cli import CLIError

    config = TrainConfig(**_train_overrides(build_parser().parse_args(["train", "--init-std", "0.3",
                                                                       "--variant", "wo_fc"])))
    assert config.model.init_std == 0.3 and not config.model_config().use_future_encoder
    trainer = Trainer(dataclasses.replace(config, num_envs=2, tensorboard=False, out_dir=str(tmp_path)))
    assert torch.allclose(trainer.actor_net.log_std.exp(), torch.full((29,), 0.3))
    trainer.close()
    flat = TrainConfig(**_train_overrides(build_parser().parse_args(["train", "--long-horizon", "flat"])))
    assert flat.model.long_horizon == "flat" and flat.model.init_std == 1.0
    for argv in (["train", "--init-std", "0.3", "--resume"], ["train", "--init-std", "0"],
                 ["train", "--init-std", "0.3", "--init-from", "x.pt"], ["train", "--long-horizon", "conv"],
                 ["train", "--long-horizon", "flat", "--resume"]):
        with pytest.raises(CLIError):
            _train_overrides(build_parser().parse_args(argv))


def test_curriculum_flags_reach_the_config_and_start_level_is_refused_on_resume():
    import pytest

    from agents.cli import _train_overrides, build_parser
    from agents.torchrl.train import TrainConfig
    from zerowbc_envs.cli import CLIError

    parse = build_parser().parse_args
    config = TrainConfig(**_train_overrides(parse(["train", "--start-level", "4", "--level-iterations", "0"])))
    assert (config.start_level, config.level_iterations) == (4, 0)
    assert _train_overrides(parse(["train", "--resume", "--level-iterations", "300"]))["level_iterations"] == 300
    with pytest.raises(CLIError, match="--start-level"):
        _train_overrides(parse(["train", "--resume", "--start-level", "3"]))
