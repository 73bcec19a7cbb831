"""benchmarks/tracking_table.py: the paper's table layout, baseline beside the given policies."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agents.torchrl.models import ModelConfig
from agents.torchrl.train import POLICY_NAME, TrainConfig, Trainer
from zerowbc_envs.motion.builtin import builtin_clips


def test_table_rows_for_baseline_and_policy(tmp_path, capsys, load_benchmark):
    script = load_benchmark("tracking_table")
    motions = tmp_path / "motions"
    stand = next(c for c in builtin_clips() if c.name == "stand")
    stand.save(motions / "stand.npz")
    run = tmp_path / "run"
    trainer = Trainer(TrainConfig(num_envs=2, steps_per_env=8, minibatches=1, epochs=1, iterations=1,
                                  out_dir=str(run), tensorboard=False, motions=str(motions),
                                  model=ModelConfig(actor_hidden=(16,), critic_hidden=(16,), encoder_channels=4,
                                                    encoder_out=4)))
    trainer.train(progress=False)
    trainer.close()
    assert script.main(["--motions", str(motions), "--policy", f"tiny={run / POLICY_NAME}",
                        "--out", str(tmp_path / "out")]) == 0
    results = json.loads((tmp_path / "out" / "tracking_table.json").read_text())
    rows = results[str(motions)]
    assert list(rows) == [script.BASELINE, "tiny"]
    assert list(rows["tiny"]["per_clip"]) == ["stand"]
    lines = (tmp_path / "out" / "tracking_table.md").read_text().splitlines()
    assert lines[0].startswith("| Data | Method | MPJPE | MPJAE | MPJVE | MPIPE | MPIVE | stays up (episodes) |")
    assert len(lines) == 6 and "| tiny |" in lines[3] and lines[4] == ""
    # The settings line says what each policy was trained with, the reward clipping included.
    assert lines[5].startswith("Settings: 1 episode per clip, reset noise x0, seed 0;")
    assert "tiny: variant ours, iteration 1, only-positive step rewards (clip_negative_rewards=True)" in lines[5]
    # A progress bar per motion set and policy, on stderr.
    err = capsys.readouterr().err
    assert f"{motions}: {script.BASELINE}" in err and f"{motions}: tiny" in err and "1/1" in err
    with pytest.raises(SystemExit):
        script.main(["--policy", "no-equals-sign"])


def test_by_family_splits_a_set_into_its_task_families(load_benchmark):
    tt = load_benchmark("tracking_table")

    def clip(mpjpe, success, episodes=2):
        return {**{m: mpjpe for m in tt.METRIC_NAMES}, "completed": 1.0 if success == 1 else 0.5,
                "success": success, "episodes": episodes}

    per_clip = {"sit_0": clip(0.10, 1.0), "sit_1": clip(0.20, 0.5), "carry_box_0": clip(0.30, 0.0)}
    results = {"heldout": {"ours": {"per_clip": per_clip, "mean": {}, "seed": 0}}}
    split = tt.by_family(results)
    assert list(split) == ["heldout: carry_box", "heldout: sit"]
    sit = split["heldout: sit"]["ours"]
    assert sit["mean"]["mpjpe"] == pytest.approx(0.15) and sit["mean"]["success_rate"] == pytest.approx(0.75)
    assert list(sit["per_clip"]) == ["sit_0", "sit_1"]
    rows = tt.table(split).splitlines()
    assert "| heldout: sit | ours | 0.1500 |" in rows[3] and rows[3].endswith("| 3/4 | 0.75 |")
    assert tt.family("turn_in_place_12") == "turn_in_place" and tt.family("squat") == "squat"
    assert tt.family("sit_val_2") == "sit" and tt.family("wave_train_11") == "wave" and tt.family("wave_left") == "wave_left"


def test_versus_gives_the_paired_per_clip_differences_with_their_interval(load_benchmark):
    tt = load_benchmark("tracking_table")

    def clips(*mpjpe):
        return {f"c_{i}": {m: v for m in tt.METRIC_NAMES} for i, v in enumerate(mpjpe)}

    results = {"held": {"ours": {"per_clip": clips(0.10, 0.20, 0.30)}, "other": {"per_clip": clips(0.15, 0.21, 0.37)}}}
    row = tt.versus(results, "ours").splitlines()[2]
    diff = np.array([0.05, 0.01, 0.07])  # by hand: other - ours, clip by clip
    half = 1.96 * diff.std(ddof=1) / np.sqrt(3)
    assert row.startswith("| held | other | ") and row.endswith(" | 3 |")
    assert f"+{diff.mean():.4f} ± {half:.4f}" in row
    with pytest.raises(ValueError, match="not one of the policies"):
        tt.versus(results, "missing")
    with pytest.raises(SystemExit):
        tt.main(["--versus", "nobody", "--policy", "a=b.pt"])


def test_endings_name_the_failure_and_the_end_effector(load_benchmark):
    from agents.evaluate import evaluate
    from agents.policies import FeedforwardPolicy
    from zerowbc_envs.tasks.tracking.terminations import END_EFFECTOR_NAMES

    script = load_benchmark("tracking_table")
    clips = [c for c in builtin_clips() if c.name in ("stand", "walk_slow")]
    result = evaluate(FeedforwardPolicy(), motions=clips, episodes=2, reset_noise_scale=0.5)
    walk = result["per_clip"]["walk_slow"]
    assert walk["success"] == 0.0  # the feedforward falls on the walk (and from perturbed standing starts)
    for cause, body in zip(walk["terminations"], walk["end_effectors"]):
        assert (body is not None) == ("end_effector_height" in cause)
        assert body is None or body in END_EFFECTOR_NAMES
    text = script.endings({"builtin": {"ff": result}})
    row = next(line for line in text.splitlines() if "| ff |" in line)
    counts = [int(part.strip().rsplit(" ", 1)[1]) for part in row.split("|")[4].split(",")]
    assert row.split("|")[3].strip() == "4" and sum(counts) == 4
    assert "end_effector_height (" in row
    single = evaluate(FeedforwardPolicy(), motions=clips)  # one episode per clip: the body is in its row
    for clip in single["per_clip"].values():
        assert (clip["end_effector"] is not None) == ("end_effector_height" in (clip["termination_cause"] or ""))
    assert sum(int(p.strip().rsplit(" ", 1)[1]) for p in
               next(line for line in script.endings({"b": {"ff": single}}).splitlines() if "| ff |" in line)
               .split("|")[4].split(",")) == 2


def test_the_worst_end_effector_is_the_one_past_the_threshold():
    from zerowbc_envs.tasks.tracking import terminations
    from zerowbc_envs.tasks.tracking.reference import REF_COLUMNS

    body_pos = np.zeros((len(terminations.TRACKED_BODIES), 3))
    ref = np.zeros(REF_COLUMNS["body_pos_w"].stop + 8)
    ankle = terminations.END_EFFECTORS[terminations.END_EFFECTOR_NAMES.index("left_ankle_roll_link")]
    wrist = terminations.END_EFFECTORS[terminations.END_EFFECTOR_NAMES.index("right_wrist_yaw_link")]
    body_pos[ankle, 2], body_pos[wrist, 2] = 0.30, -0.10
    body_pos[ankle, 0] = 5.0  # horizontal errors do not count
    assert terminations.worst_end_effector(body_pos, ref) == ("left_ankle_roll_link", pytest.approx(0.30))
    start = REF_COLUMNS["body_pos_w"].start
    ref[start + 3 * ankle + 2] = 0.28  # the reference's ankle is up there too: now the wrist is worst
    assert terminations.worst_end_effector(body_pos, ref) == ("right_wrist_yaw_link", pytest.approx(0.10))


def test_a_failure_threshold_can_be_replaced_for_a_diagnosis(tmp_path, load_benchmark):
    script = load_benchmark("tracking_table")
    out = tmp_path / "out"
    assert script.main(["--motions", "builtin", "--clip", "walk_slow", "--clip", "arm_raise", "--no-progress",
                        "--failure-threshold", "end_effector_height=100", "--endings", "--out", str(out)]) == 0
    results = json.loads((out / "tracking_table.json").read_text())["builtin"][script.BASELINE]
    assert results["thresholds"] == {"end_effector_height": 100.0}
    causes = [clip["termination_cause"] for clip in results["per_clip"].values()]
    assert all(cause is None or "end_effector_height" not in cause for cause in causes)
    assert any(cause and "anchor" in cause for cause in causes)  # the feedforward still falls, on the pelvis
    assert "end_effector_height threshold 100" in (out / "tracking_table.md").read_text()
    for bad in ("bogus=1", "end_effector_height=-1", "end_effector_height=x"):
        with pytest.raises(SystemExit) as exit_info:
            script.main(["--motions", "builtin", "--failure-threshold", bad])
        assert exit_info.value.code == 2


def test_targets_count_the_episodes_up_per_group_and_their_mpipe(load_benchmark):
    tt = load_benchmark("tracking_table")

    def episode(success, mpipe):
        return {**{m: 0.5 for m in tt.METRIC_NAMES}, "mpipe": mpipe, "success": success, "completed": 1.0}

    per_clip = {
        "idle_0": {"episodes": 2, "per_episode": [episode(True, 0.05), episode(False, 0.30)]},
        "turn_in_place_0": {"episodes": 2, "per_episode": [episode(True, 0.08), episode(True, 0.12)]},
        "sit_0": episode(True, 0.09),  # one episode per clip: the clip is the episode
        "kick_ball_0": {"episodes": 2, "per_episode": [episode(False, 0.2), episode(False, 0.2)]},
    }
    rows = tt.targets({"held": {"ours": {"per_clip": per_clip}}}).splitlines()[2:]
    assert len(rows) == 3
    # By hand: 3 of 4 up (75 % < 90 %); MPIPE over the three up, (0.05 + 0.08 + 0.12) / 3.
    assert rows[0] == "| held | standing, arm, turning | ours | 3/4 (75%) | 90% | 0.0833 | 0.10 | no |"
    assert rows[1] == "| held | walking, sitting, box | ours | 1/1 (100%) | 75% | 0.0900 | 0.10 | yes |"
    assert rows[2] == f"| held | {tt.UNTARGETED} | ours | 0/2 (0%) |  | – |  |  |"
    with pytest.raises(ValueError, match="per_episode"):
        tt.targets({"held": {"ours": {"per_clip": {"idle_0": {"episodes": 3, "success": 1.0}}}}})


def test_evaluation_keeps_each_episode_and_the_targets_read_them(tmp_path, load_benchmark):
    from agents.evaluate import evaluate
    from agents.policies import FeedforwardPolicy

    tt = load_benchmark("tracking_table")
    clips = [c for c in builtin_clips() if c.name == "walk_slow"]
    result = evaluate(FeedforwardPolicy(), motions=clips, episodes=3, reset_noise_scale=0.5)
    clip = result["per_clip"]["walk_slow"]
    assert len(clip["per_episode"]) == 3
    for metric in (*tt.METRIC_NAMES, "completed"):
        assert clip[metric] == pytest.approx(np.mean([e[metric] for e in clip["per_episode"]]))
    assert clip["success"] == pytest.approx(np.mean([e["success"] for e in clip["per_episode"]]))
    assert "per_episode" not in result.records[0]
    row = tt.targets({"builtin": {"ff": result}}).splitlines()[2]
    assert row.startswith("| builtin | walking, sitting, box | ff | 0/3 (0%) | 75% | – |") and row.endswith("| no |")
