"""TorchRL asymmetric PPO: a few real iterations, exact resume, evaluation and ONNX export."""

from __future__ import annotations

import dataclasses
import importlib.util
import json

import numpy as np
import pytest
import torch

from agents.evaluate import evaluate, write_results
from agents.policies import CheckpointPolicy, FeedforwardPolicy
from agents.torchrl.checkpoint_io import load_checkpoint
from agents.torchrl.models import (
    Actor,
    ActorLayout,
    FutureMotionEncoder,
    ModelConfig,
    PreNormalized,
    RunningNorm,
    row_moments,
)
from agents.torchrl.train import (
    CHECKPOINT_NAME,
    POLICY_NAME,
    TrainConfig,
    Trainer,
    adapt_learning_rate,
    warm_start_state,
)

SMALL = dict(num_envs=4, steps_per_env=8, minibatches=2, epochs=2, checkpoint_every=2,
             model=ModelConfig(actor_hidden=(32,), critic_hidden=(32,), encoder_channels=8, encoder_out=8))


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    trainer = Trainer(TrainConfig(**SMALL, iterations=2, out_dir=str(out)))
    history = trainer.train(progress=False)
    trainer.close()
    return out, history


def test_ppo_iterations_have_finite_losses(trained):
    out, history = trained
    assert len(history) == 2
    for stats in history:
        for key in ("policy_loss", "value_loss", "kl", "reward", "learning_rate"):
            assert np.isfinite(stats[key]), key
    assert (out / CHECKPOINT_NAME).is_file() and json.loads((out / "history.json").read_text())


def test_resume_restores_everything_exactly(trained, tmp_path):
    out, _ = trained
    first = Trainer(TrainConfig(**SMALL, iterations=2, out_dir=str(out)), resume=True)
    state = first.state_dict()
    assert first.iteration == 2
    for name, tensor in first.actor_net.state_dict().items():
        torch.testing.assert_close(tensor, load_checkpoint(out / CHECKPOINT_NAME)["actor"][name])
    assert first.actor_net.norm.count.item() > 1  # the observation normalizer came back
    first.train(iterations=1, progress=False)
    assert first.iteration == 3 and [h["iteration"] for h in first.history] == [1, 2, 3]
    assert first.history[-1]["learning_rate"] <= state["learning_rate"] * 1.5 ** 4  # no jump back to the initial lr
    second = Trainer(TrainConfig(**SMALL, iterations=3, out_dir=str(out)), resume=True)
    assert second.iteration == 3
    assert second.learning_rate == first.learning_rate
    optimizer_a = first.optimizer.state_dict()["state"]
    optimizer_b = second.optimizer.state_dict()["state"]
    for key in optimizer_a:
        torch.testing.assert_close(optimizer_a[key]["exp_avg"], optimizer_b[key]["exp_avg"])
    np.testing.assert_array_equal(first.sampler.probabilities(), second.sampler.probabilities())
    assert first.sampler.state_dict()["episodes"] == second.sampler.state_dict()["episodes"]
    first.close()
    second.close()


def test_warm_start_takes_the_model_and_starts_a_new_run(trained, tmp_path):
    out, _ = trained
    source = load_checkpoint(out / CHECKPOINT_NAME)
    one_clip = tmp_path / "motions"
    from zerowbc_envs.motion.builtin import builtin_clips

    builtin_clips()[0].save(one_clip / "only.npz")  # another motion set: the curriculum cannot carry over
    config = TrainConfig(**SMALL, iterations=1, out_dir=str(tmp_path / "tuned"), motions=str(one_clip),
                         init_from=str(out / CHECKPOINT_NAME), init_norm_samples=10.0)
    tuned = Trainer(config)
    assert tuned.iteration == 0 and tuned.history == [] and tuned.sampler.n_clips == 1
    assert tuned.learning_rate == source["learning_rate"]
    for name, tensor in tuned.critic_net.state_dict().items():
        if not name.startswith("norm."):
            torch.testing.assert_close(tensor, source["critic"][name])
    torch.testing.assert_close(tuned.actor_net.norm.mean, source["actor"]["norm.mean"])
    assert tuned.actor_net.norm.count.item() == 10.0  # reweighed so that the new motions move it
    tuned.close()
    with pytest.raises(ValueError, match="same variant"):
        Trainer(dataclasses.replace(config, variant="wo_fc"))
    with pytest.raises(FileNotFoundError, match="--init-from"):
        Trainer(dataclasses.replace(config, init_from=str(tmp_path / "missing.pt")))
    with pytest.raises(ValueError, match="no critic"):
        Trainer(dataclasses.replace(config, init_from=str(out / POLICY_NAME)))
    # The small warm-start file (models, no optimizer or history) starts the same run.
    small = tmp_path / "warm_start.pt"
    torch.save(warm_start_state(source), small)
    assert small.stat().st_size < (out / CHECKPOINT_NAME).stat().st_size
    from_small = Trainer(dataclasses.replace(config, init_from=str(small)))
    for name, tensor in from_small.actor_net.state_dict().items():
        if not name.startswith("norm."):
            torch.testing.assert_close(tensor, source["actor"][name])
    from_small.close()
    resume_dir = tmp_path / "resume"
    resume_dir.mkdir()
    torch.save(warm_start_state(source), resume_dir / CHECKPOINT_NAME)
    with pytest.raises(ValueError, match="not a full training checkpoint"):
        Trainer(dataclasses.replace(config, out_dir=str(resume_dir)), resume=True)


def test_policy_file_acts_like_the_checkpoint(trained):
    out, _ = trained
    assert (out / POLICY_NAME).stat().st_size < (out / CHECKPOINT_NAME).stat().st_size / 2
    obs = torch.randn(8, 880)
    full, slim = CheckpointPolicy(out / CHECKPOINT_NAME), CheckpointPolicy(out / POLICY_NAME)
    assert slim.iteration == full.iteration and slim.variant == full.variant
    torch.testing.assert_close(slim.module(obs), full.module(obs))


def test_resume_with_changed_settings_records_them(trained, tmp_path):
    import shutil

    out, _ = trained
    run = tmp_path / "run"
    shutil.copytree(out, run)
    changed = Trainer(TrainConfig(**SMALL, iterations=9, out_dir=str(run), reset_noise_scale=0.5),
                      resume=True)
    at = load_checkpoint(run / CHECKPOINT_NAME)["iteration"]
    assert changed.config_changes == [{"iteration": at, "changes": {"reset_noise_scale": [1.0, 0.5]}}]
    assert changed.native.core.config.reset_noise.scale == 0.5
    assert changed.state_dict()["config_changes"] == changed.config_changes
    changed.close()


def test_missing_checkpoint_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        Trainer(TrainConfig(**SMALL, out_dir=str(tmp_path)), resume=True)


def test_kl_adaptive_learning_rate():
    assert adapt_learning_rate(1e-3, 0.05, 0.01, (1e-5, 1e-2)) == pytest.approx(1e-3 / 1.5)
    assert adapt_learning_rate(1e-3, 0.001, 0.01, (1e-5, 1e-2)) == pytest.approx(1.5e-3)
    assert adapt_learning_rate(1e-3, 0.01, 0.01, (1e-5, 1e-2)) == pytest.approx(1e-3)
    assert adapt_learning_rate(1e-5, 1.0, 0.01, (1e-5, 1e-2)) == pytest.approx(1e-5)


def test_running_norm_matches_batch_statistics():
    norm = RunningNorm(3)
    data = torch.randn(1000, 3, dtype=torch.float64) * torch.tensor([1.0, 2.0, 3.0]) + 5.0
    for chunk in data.split(128):
        norm.update(chunk)
    torch.testing.assert_close(norm.mean, data.mean(0))
    torch.testing.assert_close(norm.var, data.var(0, unbiased=False), rtol=1e-6, atol=1e-6)


def test_actor_reads_long_horizon_through_the_encoder():
    structure = {"current_target": slice(0, 98), "short_future_targets": slice(98, 294),
                 "long_future_targets": slice(294, 784), "motion_anchor_ori_b": slice(784, 790),
                 "prev_actions": slice(851, 880)}
    actor = Actor(ActorLayout.from_structure(structure), 29, ModelConfig(actor_hidden=(16,)))
    assert isinstance(actor.encoder, FutureMotionEncoder) and actor.layout.long_frames == 5
    obs = torch.randn(2, 880)
    loc, scale = actor(obs)
    changed = obs.clone()
    changed[:, 300] += 3.0  # a long-horizon target value
    assert not torch.allclose(actor(changed)[0], loc)
    without = Actor(ActorLayout.from_structure(structure), 29, ModelConfig(actor_hidden=(16,), use_future_encoder=False))
    torch.testing.assert_close(without(changed)[0], without(obs)[0])  # w/o F.C. ignores the long horizon
    assert scale.shape == (2, 29) and torch.all(scale == 1.0)


def test_flat_actor_is_a_plain_mlp_over_the_whole_observation():
    structure = {"current_target": slice(0, 98), "short_future_targets": slice(98, 294),
                 "long_future_targets": slice(294, 784), "motion_anchor_ori_b": slice(784, 790),
                 "prev_actions": slice(851, 880)}
    layout = ActorLayout.from_structure(structure)
    actor = Actor(layout, 29, ModelConfig(actor_hidden=(16,), long_horizon="flat"))
    assert not hasattr(actor, "encoder") and actor.body[0].in_features == 880
    obs = torch.randn(2, 880)
    expected = actor.body(torch.clamp((obs - actor.norm.mean.float()) / (1 + 1e-4) ** 0.5, -5, 5))
    torch.testing.assert_close(actor(obs)[0], expected)
    with pytest.raises(ValueError, match="long_horizon"):
        ModelConfig(long_horizon="conv")
    swapped = {**structure, "long_future_targets": slice(0, 490), "current_target": slice(490, 588),
               "short_future_targets": slice(588, 784)}
    with pytest.raises(ValueError, match="in order"):
        ActorLayout.from_structure(swapped)


def test_loss_reads_normalized_inputs_with_the_parameters_in_checkpoint_order(tmp_path):
    trainer = Trainer(TrainConfig(**SMALL, out_dir=str(tmp_path), tensorboard=False))
    # Optimizer states in checkpoints are keyed by position: actor then critic, as before the wrappers.
    expected = [*trainer.actor_net.parameters(), *trainer.critic_net.parameters()]
    assert [id(p) for p in trainer.loss.parameters()] == [id(p) for p in expected]
    for net, width in ((trainer.actor_net, 880), (trainer.critic_net, trainer.critic_net.body[0].in_features)):
        net.norm.update(torch.randn(64, width) * 3 + 1)
        x = torch.randn(5, width) * 3 + 1
        torch.testing.assert_close(PreNormalized(net)(net.norm(x)), net(x))
    trainer.close()


def test_row_moments_match_torch():
    x = torch.randn(300, 7) * torch.arange(1.0, 8.0) + 3.0
    mean, var, n = row_moments(x)
    assert mean.dtype == torch.float64 and n == 300
    torch.testing.assert_close(mean, x.double().mean(0))
    torch.testing.assert_close(var, x.double().var(0, unbiased=False))


def test_evaluate_and_export_replay(trained, tmp_path):
    out, _ = trained
    policy = CheckpointPolicy(out / CHECKPOINT_NAME)
    results = evaluate(policy, clips=["stand"])
    json_path, md_path = write_results(results, tmp_path)
    loaded = json.loads(json_path.read_text())
    assert set(loaded["mean"]) >= {"mpjpe", "mpjae", "mpjve", "mpipe", "mpive", "success_rate"}
    assert "| stand |" in md_path.read_text()
    baseline = evaluate(FeedforwardPolicy(), clips=["stand"])
    assert baseline["per_clip"]["stand"]["steps"] > 0

    onnxruntime = pytest.importorskip("onnxruntime")
    from agents.export import export

    onnx_path, manifest_path = export(out / CHECKPOINT_NAME, tmp_path / "export")
    manifest = json.loads(manifest_path.read_text())
    assert manifest["input"]["dim"] == 880 and manifest["output"]["joint_order"][0] == "left_hip_pitch_joint"
    assert manifest["input"]["layout"]["long_future_targets"] == [294, 784]
    session = onnxruntime.InferenceSession(str(onnx_path))
    obs = np.random.default_rng(0).normal(size=(16, 880)).astype(np.float32) * 3
    onnx_actions = session.run(None, {"policy": obs})[0]
    with torch.no_grad():
        torch_actions = policy.module(torch.as_tensor(obs)).numpy()
    np.testing.assert_allclose(onnx_actions, torch_actions, atol=1e-5)


def test_variant_switches_reach_env_and_model():
    config = TrainConfig(**SMALL, variant="wo_fc")
    assert config.model_config().use_future_encoder is False
    assert config.env_config().command.include_long_horizon is False
    assert TrainConfig(**SMALL, variant="wo_interact").env_config().command.include_interaction is False
    with pytest.raises(ValueError, match="divisible"):
        dataclasses.replace(config, minibatches=3)


def test_temporal_conv_equals_conv1d():
    from agents.torchrl.models import TemporalConv

    torch.manual_seed(0)
    ours = TemporalConv(6, 4, 3)
    reference = torch.nn.Conv1d(6, 4, 3, padding=1)
    with torch.no_grad():
        # Conv1d weight (out, in, k) -> our Linear over [x(t-1), x(t), x(t+1)] blocks.
        ours.linear.weight.copy_(reference.weight.permute(0, 2, 1).reshape(4, -1))
        ours.linear.bias.copy_(reference.bias)
    x = torch.randn(2, 5, 6)
    torch.testing.assert_close(ours(x), reference(x.transpose(1, 2)).transpose(1, 2))


def test_gaussian_kl_matches_torch():
    from agents.torchrl.train import gaussian_kl

    loc0, scale0 = torch.randn(8, 29), torch.rand(8, 29) + 0.5
    loc1, scale1 = loc0 + 0.1 * torch.randn(8, 29), scale0 * 1.1
    expected = torch.distributions.kl_divergence(torch.distributions.Normal(loc0, scale0),
                                                 torch.distributions.Normal(loc1, scale1)).sum(-1).mean()
    assert gaussian_kl(loc0, scale0, loc1, scale1) == pytest.approx(float(expected), rel=1e-5)


def test_training_curve_of_a_chain_of_runs(trained, tmp_path):
    import csv

    from agents.torchrl.curve import chain_rows, main

    out, _ = trained
    n = len(json.loads((out / "history.json").read_text()))
    rows = chain_rows([out, out])
    assert [r["iteration"] for r in rows] == list(range(1, 2 * n + 1))
    assert [r["stage"] for r in rows] == [1] * n + [2] * n
    assert rows[-1]["env_steps"] == 2 * n * SMALL["num_envs"] * SMALL["steps_per_env"]
    assert main([str(out), "--out", str(tmp_path)]) == 0
    with open(tmp_path / "curve.csv") as handle:
        assert len(list(csv.DictReader(handle))) == n
    assert (tmp_path / "curve.png").stat().st_size > 1000
    with pytest.raises(FileNotFoundError, match="zerowbc train"):
        chain_rows([tmp_path / "nothing"])


def test_evaluation_over_perturbed_starts():
    clean = evaluate(FeedforwardPolicy(), clips=["stand"])
    noisy = evaluate(FeedforwardPolicy(), clips=["stand"], episodes=2, reset_noise_scale=1.0)
    row = noisy["per_clip"]["stand"]
    assert row["episodes"] == 2 and len(row["terminations"]) == 2 and 0.0 <= row["success"] <= 1.0
    assert row["mpjpe"] != clean["per_clip"]["stand"]["mpjpe"]  # the starts were perturbed
    again = evaluate(FeedforwardPolicy(), clips=["stand"], episodes=2, reset_noise_scale=1.0)
    assert again["per_clip"]["stand"]["mpjpe"] == row["mpjpe"]  # seeded
    with pytest.raises(ValueError, match="reset_noise_scale"):
        evaluate(FeedforwardPolicy(), clips=["stand"], episodes=3)


def test_device_is_checked_where_it_is_built(tmp_path, capsys):
    from agents.cli import main

    with pytest.raises(ValueError, match="device"):
        TrainConfig(device="tpu")
    assert TrainConfig(device="cuda:1").device == "cuda:1"
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="no GPU"):
            Trainer(TrainConfig(**SMALL, device="cuda", out_dir=str(tmp_path / "gpu")))
        with pytest.raises(SystemExit) as exit_info:
            main(["-q", "train", "--device", "cuda", "--out-dir", str(tmp_path / "cli"), "--iterations", "1"])
        err = capsys.readouterr().err
        assert exit_info.value.code == 2 and len(err.strip().splitlines()) == 1 and "no GPU" in err and not (tmp_path / "cli" / "checkpoint.pt").exists()


def test_one_critic_pass_gives_torchrl_gae(tmp_path):
    # The trainer computes the values itself (the next observation of a step within an episode is the
    # following step's observation) and hands them to GAE; the result is TorchRL's GAE with the critic.
    from torchrl.collectors import Collector
    from torchrl.objectives.value import GAE

    trainer = Trainer(TrainConfig(num_envs=8, steps_per_env=40, tensorboard=False, out_dir=str(tmp_path)))
    with torch.no_grad():
        for p in trainer.critic_net.parameters():
            p.add_(0.1 * torch.randn_like(p))  # a critic that is not ~0 everywhere
    collector = Collector(trainer.env, trainer.actor, frames_per_batch=320, total_frames=320,
                          auto_register_policy_transforms=False, use_buffers=True)
    batch = next(iter(collector))
    collector.shutdown()
    assert batch["next", "done"].any()  # episode ends inside the batch, where the shortcut must not apply
    reference, ours = batch.clone(), batch.clone()
    with torch.no_grad():
        GAE(gamma=0.99, lmbda=0.95, value_network=trainer.critic, average_gae=False)(reference)
        trainer._values(ours)
        trainer.gae(ours)
    torch.testing.assert_close(ours["advantage"], reference["advantage"], atol=1e-4, rtol=1e-5)
    torch.testing.assert_close(ours["value_target"], reference["value_target"], atol=1e-4, rtol=1e-5)
    trainer.close()


def test_collection_runs_torch_at_its_own_thread_count(tmp_path):
    before = torch.get_num_threads()
    trainer = Trainer(TrainConfig(**{**SMALL, "checkpoint_every": 1}, iterations=1, torch_threads=2,
                                  out_dir=str(tmp_path), tensorboard=False))
    seen = {"collect": set(), "update": set()}
    step, update = trainer.env._step, trainer._update

    def counted_step(td):
        seen["collect"].add(torch.get_num_threads())
        return step(td)

    def counted_update(batch):
        seen["update"].add(torch.get_num_threads())
        return update(batch)

    trainer.env._step, trainer._update = counted_step, counted_update
    trainer.train(progress=False)
    trainer.close()
    after = torch.get_num_threads()
    torch.set_num_threads(before)
    assert seen == {"collect": {1}, "update": {2}} and after == 2
    with pytest.raises(ValueError, match="collection_threads"):
        TrainConfig(collection_threads=0)


@pytest.mark.skipif(importlib.util.find_spec("mujoco_warp") is None, reason="mujoco_warp not installed")
def test_training_on_warp_steps_the_env_on_the_device(tmp_path):
    trainer = Trainer(TrainConfig(**SMALL, iterations=2, out_dir=str(tmp_path), physics="warp", tensorboard=False))
    assert trainer.env.device_step and trainer.native.core.config.backend == "warp"
    history = trainer.train(progress=False)
    trainer.close()
    assert len(history) == 2
    for stats in history:
        for key in ("policy_loss", "value_loss", "kl", "reward"):
            assert np.isfinite(stats[key]), key
    assert all(np.isfinite(v) for k, v in history[-1].items() if k.startswith("reward_terms/"))
    with pytest.raises(ValueError, match="physics must be"):
        TrainConfig(physics="isaac")


def test_the_curriculum_starts_and_advances_as_configured(tmp_path):
    # The built-in clips are rated 1 (stand, arm raise, waves), 2 (squat, step in place) and 3 (slow walk).
    started = Trainer(TrainConfig(**SMALL, iterations=1, out_dir=str(tmp_path / "high"), start_level=2))
    exposure = started.sampler.progressive
    assert exposure.unlocked_level == 2 and exposure.unlocked_clips().sum() == 6
    probabilities = started.sampler.probabilities().reshape(len(exposure.ratings), -1).sum(1)
    assert probabilities[exposure.ratings == 2].sum() > 0 and probabilities[exposure.ratings == 3].sum() == 0
    started.close()
    timed = Trainer(TrainConfig(**SMALL, iterations=2, out_dir=str(tmp_path / "timed"), level_iterations=1))
    assert timed.sampler.progressive.unlocked_level == 1
    timed.train(progress=False)
    assert timed.sampler.progressive.unlocked_level == 3  # one level per iteration, whatever the metrics
    timed.close()
    for bad in (dict(start_level=0), dict(start_level=11), dict(level_iterations=-1)):
        with pytest.raises(ValueError, match="start_level|level_iterations"):
            TrainConfig(**SMALL, **bad)
