"""The pipeline end to end: a trial's layout and first view, generation, retargeting, tracking, the verdicts."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from agents.cli import main
from agents.policies import FeedforwardPolicy
from generation.pipeline.tasks import TASK_SCENES, sample_trial
from generation.pipeline.trial import PipelineConfig, local_generation, run_trial
from generation.vlm.modality import NEUTRAL_INSTRUCTION
from zerowbc_envs.tasks.interaction.success import TASK_IDS


@pytest.fixture(scope="module")
def generate(generator):  # renderer and generator: conftest.py
    return local_generation(generator)


@pytest.mark.parametrize("task", TASK_IDS)
def test_trials_are_fixed_by_task_and_seed_with_the_target_in_view(renderer, task):
    trial, image = sample_trial(task, 5, renderer)
    again, image_again = sample_trial(task, 5, renderer)
    assert trial == again and np.array_equal(image, image_again)
    assert sample_trial(task, 6, renderer)[0] != trial
    target = trial.staged.spec.props[trial.staged.index("target")]
    assert target.kind == TASK_SCENES[task][1] == trial.goal.prop.kind
    # Start frame: the robot at the origin facing +x, the prop ahead within the camera's half-angle.
    assert trial.scene.start.x == pytest.approx(0.0, abs=1e-9) and trial.scene.start.yaw == pytest.approx(0.0, abs=1e-9)
    assert target.x > 0 and abs(np.arctan2(target.y, target.x)) < np.deg2rad(45)
    assert image.shape == (*renderer.size, 3) and image.std() > 8


def test_a_trial_runs_end_to_end_and_is_judged(renderer, generate):
    trial, image = sample_trial("sofa_sitting", 0, renderer)
    config = PipelineConfig(max_tokens=12, hold_s=1.0)
    result = run_trial(trial, image, generate, FeedforwardPolicy(), config)
    motion = result.generated.motion
    assert len(result.generated.tokens) <= 12 and motion.num_frames == 4 * len(result.generated.tokens)
    # The clip: the retargeted motion at 50 fps plus the held last pose, with the trial's props.
    assert result.clip.scene == trial.staged.spec
    assert result.clip.num_frames == pytest.approx(motion.num_frames / 30 * 50 + 50, abs=3)
    assert np.allclose(result.clip.joint_vel[-40:], 0.0)
    tracked = result.tracked
    assert tracked.steps == result.clip.num_frames - 1 and len(tracked.body.time) == tracked.steps + 1
    # The sofa is a static prop: it never moves, and the robot starts 2 m or more away from it.
    assert np.allclose(tracked.props.position, tracked.props.position[0])
    assert np.linalg.norm(tracked.props.position[0, :2]) > 2.0
    assert tracked.props.robot_weight == pytest.approx(33.34 * 9.81, rel=0.01)
    assert result.kinematic.reason and result.physical.reason
    assert set(result.seconds) == {"generation", "decoding", "retargeting", "tracking"}
    # 1.4 s of walking motion cannot seat anyone: both judges say no.
    assert not result.kinematic.success and not result.physical.success


def test_text_only_generation_sees_no_image(renderer, generate):
    seen = []

    def spy(image, instruction, max_tokens):
        seen.append((image, instruction))
        return generate(image, instruction, max_tokens)

    trial, image = sample_trial("chair_navigation", 0, renderer)
    for modality in ("text", "image"):
        run_trial(trial, image, spy, None, PipelineConfig(modality=modality, max_tokens=8))
    assert seen[0] == (None, trial.instruction)
    assert seen[1][0] is image and seen[1][1] == NEUTRAL_INSTRUCTION


def test_run_command_writes_the_trial_and_its_verdict(tmp_path, capsys):
    code = main(["run", "--task", "chair_navigation", "--seed", "2", "--max-tokens", "8", "--policy", "feedforward",
                 "--out", str(tmp_path), "--size", "96x128"])
    assert code == 0
    out = capsys.readouterr().out
    assert "reference (kinematic):" in out and "tracked (physics):" in out
    stem = tmp_path / "chair_navigation_seed2"
    result = json.loads(Path(f"{stem}_result.json").read_text())
    assert result["task"] == "chair_navigation" and result["tokens"] <= 8
    assert isinstance(result["physical"]["success"], bool) and result["physical"]["reason"]
    for suffix in (".mp4", "_first_view.png", "_motion.npz", "_clip.npz"):
        assert Path(f"{stem}{suffix}").stat().st_size > 0


def test_run_command_on_a_user_image(tmp_path, capsys, renderer):
    from zerowbc_envs import cli as env_cli
    from zerowbc_envs.motion.clip import MotionClip

    _, image = sample_trial("box_moving", 1, renderer)
    env_cli.write_png(tmp_path / "view.png", image)
    assert main(["run", "--image", str(tmp_path / "view.png"), "--instruction", "pick up the box",
                 "--max-tokens", "8", "--out", str(tmp_path / "out")]) == 0
    clip = MotionClip.load(tmp_path / "out" / "view_clip.npz")
    assert clip.num_frames > 50 and clip.text == "pick up the box"


@pytest.mark.parametrize("argv, words", [
    (["--image", "x.png"], "--image and --instruction go together"),
    (["--image", "missing.png", "--instruction", "sit"], "image not found"),
    (["--task", "sofa_sitting", "--seed", "-1"], "--seed must be"),
    (["--generator", "nowhere"], "no generator at nowhere"),
    (["--max-tokens", "0"], "max_tokens must be"),
])
def test_run_command_bad_input_is_one_line_exit_2(argv, words, capsys, tmp_path):
    with pytest.raises(SystemExit) as raised:
        main(["run", "--out", str(tmp_path), *argv])
    assert raised.value.code == 2
    err = capsys.readouterr().err.strip()
    assert words in err and "\n" not in err


def test_run_command_refuses_a_file_that_is_not_an_image(tmp_path, capsys):
    (tmp_path / "notes.png").write_text("not an image")
    with pytest.raises(SystemExit) as raised:
        main(["run", "--image", str(tmp_path / "notes.png"), "--instruction", "sit", "--out", str(tmp_path)])
    assert raised.value.code == 2
    assert "not a readable image" in capsys.readouterr().err
