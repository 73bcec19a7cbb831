"""benchmarks/generation_ablation.py: every run of the three tables trains, at the stated budget, and resumes."""

from __future__ import annotations

import json

import pytest

from generation.data.dataset import BuildConfig, build
from generation.data.reader import read_split
from generation.vlm.loading import load_generator
from generation.vlm.text_gpt import TextMotionGPT


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    # Enough training rows per source for a few steps of the presets' batch of 8.
    out = tmp_path_factory.mktemp("ablation") / "ds"
    build(out, BuildConfig(seed=3, ego_interaction=20, ego_general=20, text_only=10, zero_shot=0, image_size=(56, 72),
                           shard_size=16), workers=1)
    return out


def test_every_run_trains_at_its_budget_and_a_second_call_starts_nothing(dataset, tmp_path, capsys, load_benchmark):
    ablation = load_benchmark("generation_ablation")
    runs_dir = tmp_path / "runs"
    runs = ablation.plan(str(dataset), runs_dir, stage1_steps=2, stage2_epochs=1, ground_epochs=1)
    assert [r.name for r in runs][0] == ablation.GROUND and len({r.name for r in runs}) == len(runs) == 9
    ablation.train_all(runs, runs_dir, str(dataset), jobs=2)

    def steps(name):
        return len(json.loads((runs_dir / name / "history.json").read_text())["train"])

    rows = {s: len(read_split(dataset, "train", columns=["id"], sources=[s])) for s in
            ("ego_general", "text_only", "ego_interaction")}
    general = rows["ego_general"] // ablation.BATCH
    both = (rows["ego_general"] + rows["text_only"]) // ablation.BATCH
    assert steps("general") == steps("gpt_general") == general * max(1, round(2 * ablation.BATCH /
                                                                               rows["ego_general"]))
    assert steps("general_text") == steps("text_s1") == steps("image_s1")
    assert steps("general_text") % both == 0
    assert steps("all") == steps("text_all") == steps("image_all") == rows["ego_interaction"] // ablation.BATCH
    modality = {name: load_generator(runs_dir / name / "final").settings.modality
                for name in ("general", "all", "text_all", "image_all", "gpt_general")}
    assert modality == {"general": "image_text", "all": "image_text", "text_all": "text", "image_all": "image",
                        "gpt_general": "text"}
    assert isinstance(load_generator(runs_dir / "gpt_general" / "final"), TextMotionGPT)
    # The budget column is read from the histories.
    assert ablation.budget(runs_dir, ("general_text", "all")).startswith(f"{steps('general_text'):,} + ")

    capsys.readouterr()
    ablation.train_all(runs, runs_dir, str(dataset), jobs=2)
    assert "start" not in capsys.readouterr().out

    # Scoring runs trained with other settings than asked is refused: the table would state the wrong budget.
    assert ablation.mismatches(runs, runs_dir) == []
    other_seed = ablation.plan(str(dataset), runs_dir, stage1_steps=2, stage2_epochs=1, ground_epochs=1, seed=5)
    wrong_seed = ablation.mismatches(other_seed, runs_dir)
    assert len(wrong_seed) == 9 and all("seed 0, the plan asks 5" in m for m in wrong_seed)
    other_epochs = ablation.plan(str(dataset), runs_dir, stage1_steps=2, stage2_epochs=3, ground_epochs=1)
    assert {m.split()[0] for m in ablation.mismatches(other_epochs, runs_dir)} == {"all", "text_all", "image_all"}
    with pytest.raises(SystemExit) as exc:
        ablation.main(["--dataset", str(dataset), "--runs", str(runs_dir), "--no-train", "--stage1-steps", "2",
                       "--stage2-epochs", "1", "--ground-epochs", "1", "--seed", "5", "--out", str(tmp_path / "t")])
    assert exc.value.code == 2 and "holds other runs than planned" in capsys.readouterr().err
    assert not (tmp_path / "t").exists()
    (runs_dir / "all" / "checkpoint.safetensors").write_bytes(b"not safetensors")
    assert "not a readable training checkpoint" in ablation.mismatches(runs, runs_dir)[0]


def test_a_table_plans_only_its_runs_and_the_seed_reaches_every_run(dataset, tmp_path, load_benchmark):
    ablation = load_benchmark("generation_ablation")
    runs = ablation.plan(str(dataset), tmp_path, stage1_steps=2, seed=7, tables=("modality",))
    assert [r.name for r in runs] == [ablation.GROUND, "general_text", "all", "text_s1", "text_all", "image_s1",
                                      "image_all"]
    assert all(r.args[r.args.index("--seed") + 1] == "7" for r in runs)
    assert [r.name for r in ablation.plan(str(dataset), tmp_path, stage1_steps=2, tables=("baseline",))] == [
        ablation.GROUND, "general", "gpt_general"]


def test_bad_arguments_are_one_line_and_status_2(tmp_path, capsys, load_benchmark):
    ablation = load_benchmark("generation_ablation")
    with pytest.raises(SystemExit) as exc:
        ablation.main(["--dataset", str(tmp_path / "nothing")])
    assert exc.value.code == 2 and "not a built dataset" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        ablation.main(["--dataset", str(tmp_path), "--jobs", "0"])
    assert exc.value.code == 2
