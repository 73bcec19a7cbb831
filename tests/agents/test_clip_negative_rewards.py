"""Only-positive step rewards are an explicit training option: a flag, recorded, kept on resume, read from old runs."""

from __future__ import annotations

import dataclasses

import pytest

from agents.cli import _train_overrides, build_parser, main
from agents.policies import CheckpointPolicy
from agents.shipped import SHIPPED_POLICY
from agents.torchrl.checkpoint_io import load_checkpoint
from agents.torchrl.train import CHECKPOINT_NAME, TrainConfig, config_changes

TINY = ["--num-envs", "2", "--steps-per-env", "4", "--epochs", "1", "--minibatches", "1"]


def overrides(*argv: str) -> dict:
    return _train_overrides(build_parser().parse_args(["train", *argv]))


def test_flag_sets_the_option_and_its_absence_leaves_it_to_the_config():
    assert TrainConfig(**overrides("--clip-negative-rewards")).clip_negative_rewards is True
    off = TrainConfig(**overrides("--no-clip-negative-rewards"))
    assert off.clip_negative_rewards is False and off.env_config().rewards.clip_negative is False
    assert "clip_negative_rewards" not in overrides()  # None: the resumed run's value, else the default
    assert TrainConfig().clip_negative_rewards is True  # new runs: unchanged default


def test_a_checkpoint_from_before_the_field_was_trained_without_clipping():
    saved = dataclasses.asdict(TrainConfig())
    del saved["clip_negative_rewards"]  # what runs saved before the option existed hold
    assert TrainConfig.from_saved(saved).clip_negative_rewards is False
    assert config_changes(saved, TrainConfig.from_saved(saved)) == {}  # resuming it changes nothing
    assert config_changes(saved, TrainConfig()) == {"clip_negative_rewards": [False, True]}


@pytest.mark.skipif(not SHIPPED_POLICY.is_file(), reason="this checkout ships no tracker")
def test_the_shipped_files_load_with_the_value_they_were_trained_with():
    assert CheckpointPolicy(SHIPPED_POLICY).clip_negative_rewards is True
    warm = load_checkpoint(SHIPPED_POLICY.parent / "warm_start.pt")
    config = TrainConfig.from_saved(warm["config"])
    assert config.clip_negative_rewards is True and config.env_config().rewards.clip_negative is True


def test_recorded_in_the_checkpoint_and_kept_on_resume(tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["-q", "train", "--out-dir", str(run), "--iterations", "1", *TINY,
                 "--no-clip-negative-rewards"]) == 0
    assert "only-positive rewards off" in capsys.readouterr().out
    assert load_checkpoint(run / CHECKPOINT_NAME)["config"]["clip_negative_rewards"] is False
    assert main(["-q", "train", "--out-dir", str(run), "--iterations", "2", "--resume"]) == 0
    state = load_checkpoint(run / CHECKPOINT_NAME)
    assert state["config"]["clip_negative_rewards"] is False and state["config_changes"] == []
    assert CheckpointPolicy(run / "policy.pt").clip_negative_rewards is False


def test_one_switch_the_env_preset_holds_the_default_and_the_trainer_follows_it():
    # Issue 18: the default was written twice (RewardConfig via for_training and TrainConfig); now the
    # trainer's fields take their defaults from the preset, and its env is the preset plus its choices.
    from zerowbc_envs.tasks.tracking.config import TrackingEnvConfig

    preset = TrackingEnvConfig.for_training()
    config = TrainConfig()
    assert config.clip_negative_rewards is preset.rewards.clip_negative
    assert config.domain_randomization is preset.domain_randomization.enabled
    assert config.observation_noise is preset.observation_noise.enabled
    for variant in ("ours", "general"):
        for clip in (True, False):
            env = TrainConfig(variant=variant, clip_negative_rewards=clip, observation_noise=False).env_config()
            assert env.rewards.clip_negative is clip and not env.observation_noise.enabled
            # Everything the run did not choose is the preset's: noise magnitudes, DR ranges, thresholds.
            assert env.domain_randomization == preset.domain_randomization
            assert env.observation_noise == dataclasses.replace(preset.observation_noise, enabled=False)
            assert env.rewards.contact_force_threshold == preset.rewards.contact_force_threshold
