"""Generator training: exact resume, a falling loss, stage 2 from stage 1's folder, refused configs, CLI errors."""

from __future__ import annotations

import dataclasses
import importlib.util
import json

import numpy as np
import pytest
import torch

from generation.data.reader import read_split, row_target
from generation.training_state import load_state
from generation.vlm import cli
from generation.vlm.model import MotionGenerator
from generation.vlm.training import (
    CHECKPOINT_NAME,
    FINAL_DIR,
    INITIAL_DIR,
    STATE_FORMAT,
    VLMTrainConfig,
    VLMTrainer,
)


def tiny_config(small_dataset, vqvae_dir, out_dir, **changes) -> VLMTrainConfig:
    return VLMTrainConfig.preset("tiny-test", dataset=str(small_dataset), out_dir=str(out_dir),
                                 motion_tokenizer=str(vqvae_dir), **changes)


@pytest.fixture(scope="module")
def stage1_run(small_dataset, vqvae_dir, tmp_path_factory):
    """A stage-1 run trained to its end through the CLI (its final/ is where stage 2 starts)."""
    run = tmp_path_factory.mktemp("stage1") / "run"
    args = ["-q", "train", "--preset", "tiny-test", "--dataset", str(small_dataset), "--out-dir", str(run),
            "--motion-tokenizer", str(vqvae_dir), "--epochs", "1"]
    assert cli.main(args) == 0
    return run, args


def test_resume_continues_the_loss_curve_exactly(small_dataset, vqvae_dir, tmp_path):
    straight = VLMTrainer(tiny_config(small_dataset, vqvae_dir, tmp_path / "a", epochs=3))
    steps = straight.total_steps
    assert straight.steps_per_epoch == 2 and steps == 6
    straight.train(progress=False)

    first = VLMTrainer(tiny_config(small_dataset, vqvae_dir, tmp_path / "b", epochs=3))
    first.train(progress=False, stop_after=3)  # mid-epoch, mid-warmup-to-cosine
    assert not (tmp_path / "b" / FINAL_DIR).exists()
    (tmp_path / "b").rename(tmp_path / "c")  # a run folder may move between sessions
    resumed = VLMTrainer(tiny_config(small_dataset, vqvae_dir, tmp_path / "c", epochs=3), resume=True)
    assert resumed.step == 3
    resumed.train(progress=False)

    a = [h["loss"] for h in straight.history.train]
    b = [h["loss"] for h in resumed.history.train]
    assert len(a) == len(b) == steps and a == b
    assert [h["lr"] for h in straight.history.train] == [h["lr"] for h in resumed.history.train]
    for name, value in straight.parameters.items():
        assert torch.equal(value, resumed.parameters[name]), name
    history = json.loads((tmp_path / "c" / "history.json").read_text())
    assert [h["step"] for h in history["train"]] == list(range(1, steps + 1))

    # The checkpoint holds the trainable state only, and names the folder the frozen part comes from.
    tensors, meta = load_state(tmp_path / "c" / CHECKPOINT_NAME, STATE_FORMAT)
    assert meta["start_folder"] == INITIAL_DIR  # relative: the run folder may move
    assert not any(k.startswith("model/model.visual.") for k in tensors)
    assert {k[len("model/"):] for k in tensors if k.startswith("model/")} == set(resumed.parameters)
    # Every sample's codes were encoded once; a step's labels are that row's cached codes.
    rows = resumed.rows
    assert set(rows.codes) == set(rows.ids) and len(rows) == 8
    pick, texts = resumed.step_rows(0)
    assert all(t in rows.texts[i] for i, t in zip(pick, texts)) and max(len(t) for t in rows.texts) > 1
    batch = resumed._micro_batches(pick[:1], texts[:1])[0]
    labels = batch["labels"][0][batch["labels"][0] != -100]
    vocab = resumed.generator.vocab
    assert labels[-1] == vocab.end_id
    np.testing.assert_array_equal(vocab.ids_to_codes(labels[:-1]), rows.codes[rows.ids[pick[0]]])


def test_overfitting_a_few_samples_lowers_the_loss(small_dataset, vqvae_dir, tmp_path):
    config = tiny_config(small_dataset, vqvae_dir, tmp_path, max_train_samples=4, batch_size=4, grad_accumulation=1,
                         epochs=15, lr=1e-2, schedule="constant", paraphrases=False)
    trainer = VLMTrainer(config)
    trainer.train(progress=False)
    losses = [h["loss"] for h in trainer.history.train]
    assert len(losses) == 15
    assert np.mean(losses[-3:]) < 0.3 * np.mean(losses[:3])
    assert (tmp_path / FINAL_DIR / "generator.json").is_file()


def test_stage2_starts_from_stage1_final(stage1_run, small_dataset, tmp_path):
    run, _ = stage1_run
    stage1 = MotionGenerator.from_pretrained(run / FINAL_DIR)
    config = VLMTrainConfig.preset("tiny-test", stage="stage2", model=str(run / FINAL_DIR), dataset=str(small_dataset),
                                   out_dir=str(tmp_path), max_train_samples=4, batch_size=2, grad_accumulation=1,
                                   epochs=1)
    assert config.sources == ("ego_interaction",) and config.motion_tokenizer == ""
    trainer = VLMTrainer(config)
    assert trainer.start_folder == (run / FINAL_DIR).resolve() and not (tmp_path / INITIAL_DIR).exists()
    interaction = set(read_split(small_dataset, "train", columns=["id"], sources=["ego_interaction"])["id"])
    assert set(trainer.rows.ids) <= interaction
    trainer.train(progress=False)
    stage2 = MotionGenerator.from_pretrained(tmp_path / FINAL_DIR)
    assert stage2.vocab == stage1.vocab and len(stage2.tokenizer) == len(stage1.tokenizer)
    before, after = dict(stage1.model.named_parameters()), dict(stage2.model.named_parameters())
    assert all(torch.equal(before[n], after[n]) for n in before if n.startswith("model.visual."))  # frozen
    assert not torch.equal(before["lm_head.weight"], after["lm_head.weight"])  # trained
    tensors, meta = load_state(tmp_path / CHECKPOINT_NAME, STATE_FORMAT)
    assert meta["config"]["stage"] == "stage2" and meta["start_folder"] == str((run / FINAL_DIR).resolve())


def test_the_target_head_learns_resumes_exactly_and_stays_out_of_the_model(small_dataset, vqvae_dir, tmp_path):
    config = tiny_config(small_dataset, vqvae_dir, tmp_path / "a", epochs=3, target_weight=1.0, lr=1e-2,
                         max_train_samples=8, batch_size=4, grad_accumulation=1, paraphrases=False,
                         schedule="constant")
    straight = VLMTrainer(config)
    rows = straight.rows
    found = read_split(small_dataset, "train", columns=["id", "scene"], sources=list(config.sources))
    scene = dict(zip(found["id"], found["scene"], strict=True))
    for rid, target in zip(rows.ids, rows.targets, strict=True):  # the row's own target, NaN without one
        expected = row_target({"scene": scene[rid]})
        np.testing.assert_allclose(target, np.full(2, np.nan) if expected is None else expected)
    assert np.isfinite(rows.targets).all(1).any() and not np.isfinite(rows.targets).all()
    straight.train(progress=False)
    record = straight.history.train[-1]
    assert record["target_loss"] >= 0 and {"target_head.weight", "target_head.bias"} <= set(straight.parameters)

    first = VLMTrainer(dataclasses.replace(config, out_dir=str(tmp_path / "b")))
    first.train(progress=False, stop_after=1)
    resumed = VLMTrainer(dataclasses.replace(config, out_dir=str(tmp_path / "b")), resume=True)
    resumed.train(progress=False)
    assert [h["target_loss"] for h in resumed.history.train] == [h["target_loss"] for h in straight.history.train]
    assert torch.equal(resumed.parameters["target_head.weight"], straight.parameters["target_head.weight"])
    final = MotionGenerator.from_pretrained(tmp_path / "b" / FINAL_DIR)  # the head is not part of the model
    assert not any("target_head" in n for n, _ in final.model.named_parameters())


def test_the_target_loss_reads_the_state_at_motion_start(small_dataset, vqvae_dir, tmp_path):
    trainer = VLMTrainer(tiny_config(small_dataset, vqvae_dir, tmp_path, target_weight=1.0, max_train_samples=8,
                                     batch_size=8, grad_accumulation=1))
    pick, texts = trainer.step_rows(0)
    batch = trainer._micro_batches(pick, texts)[0]
    target = batch.pop("target_head")
    output = trainer.generator.model(**batch, use_cache=False, output_hidden_states=True)
    start = [int((ids == trainer.generator.vocab.start_id).nonzero()[0]) for ids in batch["input_ids"]]
    state = torch.stack([output.hidden_states[-1][i, at] for i, at in enumerate(start)])
    with torch.no_grad():  # the head set to read the state's first two channels: the loss is their error
        trainer.target_head.weight.zero_()
        trainer.target_head.weight[0, 0] = trainer.target_head.weight[1, 1] = 1.0
        trainer.target_head.bias.zero_()
        valid = torch.isfinite(target).all(1)
        expected = ((state[valid, :2] - target[valid]) ** 2).sum(1).mean()
        torch.testing.assert_close(trainer._target_loss(batch, target, output), expected)


@pytest.mark.parametrize("change, message", [
    ({"stage": "stage3"}, "stage must be one of"), ({"sources": ("nymeria",)}, "sources must be distinct"), ({"text_vocab_size": 100}, "text_vocab_size"),
    ({"lr": 0.0}, "lr must be in"), ({"grad_accumulation": 0}, "grad_accumulation must be an integer >= 1"),
    ({"precision": "fp16"}, "precision must be"), ({"train_mode": "full"}, "train_mode must be"),
    ({"schedule": "step"}, "schedule must be"), ({"warmup_steps": -1}, "warmup_steps"), ({"model": ""}, "model must"),
    ({"stage": "stage2", "model": "tiny"}, "stage 2 fine-tunes stage 1"), ({"grad_clip": 0.0}, "grad_clip"),
    ({"target_weight": -1.0}, "target_weight"), ({"target_weight": float("nan")}, "target_weight"),
])
def test_bad_configs_are_refused_where_built(change, message):
    with pytest.raises(ValueError, match=message):
        dataclasses.replace(VLMTrainConfig(), **change)


def test_schedule_warms_up_linearly_then_decays_by_cosine():
    config = VLMTrainConfig(lr=1e-3, warmup_steps=4)
    assert [config.learning_rate(s, 14) for s in range(4)] == pytest.approx([2.5e-4, 5e-4, 7.5e-4, 1e-3])
    assert config.learning_rate(9, 14) == pytest.approx(5e-4)  # half way through the decay
    assert config.learning_rate(14, 14) == pytest.approx(0.0)
    assert dataclasses.replace(config, schedule="constant").learning_rate(13, 14) == 1e-3


@pytest.mark.skipif(importlib.util.find_spec("peft") is not None, reason="peft is installed")
def test_lora_without_peft_is_a_clear_error(tmp_path, capsys, small_dataset):
    with pytest.raises(ValueError, match=r"pip install peft"):
        VLMTrainConfig(train_mode="lora")
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["train", "--dataset", str(small_dataset), "--out-dir", str(tmp_path), "--train-mode", "lora"])
    err = capsys.readouterr().err.strip()
    assert exit_info.value.code == 2 and len(err.splitlines()) == 1 and "pip install peft" in err


def test_cli_errors_are_one_line_with_status_2(tmp_path, capsys, stage1_run, small_dataset):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["train", "--dataset", str(tmp_path / "missing"), "--out-dir", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip()
    assert exit_info.value.code == 2 and len(err.splitlines()) == 1 and "not a built dataset" in err
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["train", "--resume", "--out-dir", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip()
    assert exit_info.value.code == 2 and len(err.splitlines()) == 1 and "no checkpoint" in err
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["train", "--preset", "stage2", "--dataset", str(small_dataset), "--model",
                  str(tmp_path / "no_model"), "--out-dir", str(tmp_path / "s2")])
    assert exit_info.value.code == 2 and "not a model folder" in capsys.readouterr().err
    assert not (tmp_path / "s2").exists()
    run, args = stage1_run
    with pytest.raises(SystemExit) as exit_info:  # a second start over a finished run is refused
        cli.main(args)
    err = capsys.readouterr().err.strip()
    assert exit_info.value.code == 2 and "already holds a run" in err
    with pytest.raises(SystemExit) as exit_info:  # so is resuming it without more epochs
        cli.main(["-q", "train", "--out-dir", str(run), "--resume"])
    assert exit_info.value.code == 2 and "already at step" in capsys.readouterr().err
