"""Closed-loop replanning: the splice, placing a plan at the robot, the moving prop, a trial end to end."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from support.tracking import standing_clip, turning_clip

from agents.cli import main
from agents.policies import FeedforwardPolicy
from generation.data.samples import to_start_frame
from generation.data.scene import Pose2D
from generation.pipeline.closed_loop import ClosedLoopConfig, Planner, render_view, run_closed_loop
from generation.pipeline.dynamic import PropMove, moved_goal, plan_move, shift_before
from generation.pipeline.splice import canonical_start, motion_heading, pelvis_xy, place_motion, splice
from generation.pipeline.tasks import sample_trial
from generation.pipeline.trial import PipelineConfig
from generation.pipeline.worlds import PhysicalWorld
from zerowbc_envs.motion.clip import G_INTER_LAYOUT
from zerowbc_envs.tasks.interaction.success import BodyTrack, PropTrack, judge_kinematic
from zerowbc_envs.utils import rotations as rot

SHORT = PipelineConfig(hold_s=0.5)  # renderer and generator: conftest.py


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


# ---------------------------------------------------------------- the splice
def test_the_splice_starts_on_the_tracked_frame_and_blends_into_the_plan_without_a_jump():
    current = turning_clip(120, name="current")
    plan = turning_clip(100, name="plan")
    g_inter = plan.g_inter.copy()
    g_inter[:, G_INTER_LAYOUT["pos"]] += 0.3  # targets apart from the robot's bodies, velocities still consistent
    plan = dataclasses.replace(plan, joint_pos=plan.joint_pos + 0.05, root_pos=plan.root_pos + [0.5, 0.3, 0.0],
                               root_quat=rot.quat_mul(rot.yaw_quat(np.array(0.3)), plan.root_quat), g_inter=g_inter)
    frame, blend = 40, 15
    out = splice(current, frame, plan, plan_start=0, blend_frames=blend)
    assert out.num_frames == frame + plan.num_frames and out.scene == current.scene and out.name == "current"
    np.testing.assert_allclose(out.joint_pos[frame], current.joint_pos[frame], atol=1e-6)
    np.testing.assert_allclose(out.root_pos[frame], current.root_pos[frame], atol=1e-9)
    assert rot.quat_angle_error(out.root_quat[frame], current.root_quat[frame]) < 1e-6
    for key in ("joint_pos", "joint_vel", "body_pos_w", "body_lin_vel_w", "g_inter"):  # the past is kept
        np.testing.assert_array_equal(getattr(out, key)[:frame - 1], getattr(current, key)[:frame - 1], err_msg=key)
    # After the blend the reference is the plan.
    np.testing.assert_allclose(out.joint_pos[frame + blend:], plan.joint_pos[blend:], atol=1e-12)
    np.testing.assert_allclose(out.root_pos[frame + blend:], plan.root_pos[blend:], atol=1e-12)
    # No jump: the 0.4 m and 0.3 rad gap is spread over 0.3 s, each frame moves a few cm at most.
    steps = np.linalg.norm(np.diff(out.root_pos[frame - 5:frame + blend + 5], axis=0), axis=-1)
    gap = np.linalg.norm(plan.root_pos[0] - current.root_pos[frame])
    assert gap > 0.3 and steps.max() < 1.6 * gap / blend + 0.01
    joint_gap = np.abs(plan.joint_pos[0] - current.joint_pos[frame])
    own = np.maximum(np.abs(np.diff(current.joint_pos, axis=0)).max(0), np.abs(np.diff(plan.joint_pos, axis=0)).max(0))
    joint_steps = np.abs(np.diff(out.joint_pos[frame - 5:frame + blend + 5], axis=0)).max(0)
    assert joint_gap.max() > 0.3 and np.all(joint_steps <= 1.6 * joint_gap / blend + own + 1e-9)
    assert rot.quat_angle_error(out.root_quat[1:], out.root_quat[:-1]).max() < 1.6 * 0.3 / blend + 0.01
    # The velocities follow the blended positions (forward kinematics, and the g_inter blend's derivative).
    window = slice(frame + 1, frame + blend - 1)
    np.testing.assert_allclose(out.root_lin_vel[window], np.gradient(out.root_pos, 0.02, axis=0)[window], atol=1e-9)
    pos, vel = (out.g_inter[:, G_INTER_LAYOUT[k]] for k in ("pos", "lin_vel"))
    np.testing.assert_allclose(vel[window], np.gradient(pos, 0.02, axis=0)[window], atol=0.02)


def test_a_late_plan_is_joined_from_its_own_frame_and_bad_splices_are_refused():
    current, plan = turning_clip(60), turning_clip(80, inter_offset=0.02)
    out = splice(current, 59, plan, plan_start=20, blend_frames=15)
    assert out.num_frames == 59 + 60
    np.testing.assert_allclose(out.joint_pos[59], current.joint_pos[59], atol=1e-6)
    np.testing.assert_allclose(out.joint_pos[59 + 15:], plan.joint_pos[35:], atol=1e-12)
    with pytest.raises(ValueError, match="fps"):
        splice(current, 10, dataclasses.replace(plan, fps=30.0))
    with pytest.raises(ValueError, match="splice frame"):
        splice(current, 60, plan)
    with pytest.raises(ValueError, match="plan start"):
        splice(current, 10, plan, plan_start=79)


# ---------------------------------------------------------------- a plan at the robot's pose
def test_a_generated_motion_is_placed_at_the_robot_pose(generator, renderer):
    trial, image = sample_trial("chair_navigation", 2, renderer)
    codes = generator.generate_tokens(image, trial.instruction, horizon=8).codes
    motion = generator.decode_codes(codes)
    canonical = canonical_start(motion)
    np.testing.assert_allclose(pelvis_xy(canonical), 0.0, atol=1e-9)
    assert abs(motion_heading(canonical)) < 1e-9
    pose = Pose2D(1.3, -0.7, 2.5)
    placed = place_motion(canonical, pose)
    np.testing.assert_allclose(pelvis_xy(placed), [pose.x, pose.y], atol=1e-9)
    assert abs(_wrap(motion_heading(placed) - pose.yaw)) < 1e-9
    back = to_start_frame(placed, pose)  # the dataset's transform undoes it
    np.testing.assert_allclose(back.trans, canonical.trans, atol=1e-9)
    np.testing.assert_allclose(rot.axis_angle_to_quat(back.pose[:, :3]) @ [1, 0, 0, 0],
                               rot.axis_angle_to_quat(canonical.pose[:, :3]) @ [1, 0, 0, 0], atol=1e-9)
    # The plan's G1 clip starts there too (the pelvis path is retargeted unscaled).
    plan = Planner(generator, trial.staged.spec, SHORT).plan(image, trial.instruction, pose, np.zeros(0, np.int64), 8)
    assert len(plan.codes) == 8 and plan.clip.scene == trial.staged.spec
    np.testing.assert_allclose(plan.clip.root_pos[0, :2], [pose.x, pose.y], atol=0.03)
    assert abs(_wrap(float(rot.yaw_of(plan.clip.root_quat[0])) - pose.yaw)) < 0.1
    # The view from the start pose is the trial's first view: the world frame is re-derived exactly.
    assert np.array_equal(render_view(renderer, trial, Pose2D(0.0, 0.0, 0.0), trial.staged.spec), image)


# ---------------------------------------------------------------- the moving prop
@pytest.mark.parametrize("task", ["sofa_sitting", "box_moving"])
def test_the_dynamic_variant_moves_the_prop_in_the_physics(renderer, task):
    trial, _ = sample_trial(task, 1, renderer)
    move = plan_move(trial, PropMove())
    assert move == plan_move(trial, PropMove()) and 0.5 <= math.hypot(*move.delta) <= 1.0
    prop = trial.goal.prop
    assert abs(np.dot(move.delta, [prop.x, prop.y])) < 1e-9  # sideways to the robot's start
    clip = dataclasses.replace(standing_clip(60), scene=trial.staged.spec)
    world = PhysicalWorld(clip, FeedforwardPolicy(), SHORT, trial.staged.index("target"), seed=0, episode_s=2.0)
    body = world.bodies[move.index]
    for _ in range(5):
        world.step()
    before = world.data.xpos[body].copy()
    world.move(move)
    np.testing.assert_allclose(world.data.xpos[body, :2], before[:2] + move.delta, atol=1e-9)
    for _ in range(20):
        world.step()
    seen = world.props().props[move.index]
    np.testing.assert_allclose([seen.x, seen.y], before[:2] + move.delta, atol=0.01)  # a box may settle a little
    tracked = world.tracked()
    world.close()
    # The judge's track: before the move, the prop is where it went (its jump is no travel).
    assert np.abs(tracked.props.position[:, :2] - (before[:2] + move.delta)).max() < 0.01
    goal = moved_goal(trial.goal, move)
    assert (goal.prop.x, goal.prop.y) == pytest.approx((prop.x + move.delta[0], prop.y + move.delta[1]))
    assert goal.goal_xy == trial.goal.goal_xy  # the drop-off target stays


def test_the_judge_sees_the_moved_prop(renderer):
    trial, _ = sample_trial("chair_sitting", 3, renderer)
    move = plan_move(trial, PropMove())
    goal = moved_goal(trial.goal, move)
    seat = goal.prop
    t = np.arange(0, 3.0, 0.02)
    centre = np.array([seat.x + 0.05 * math.cos(seat.yaw), seat.y + 0.05 * math.sin(seat.yaw),
                       seat.seat_height + 0.1])
    track = BodyTrack(time=t, pelvis=np.tile(centre, (len(t), 1)), heading=np.zeros(len(t)), tilt=np.zeros(len(t)),
                      wrists=np.zeros((len(t), 2, 3)), feet=np.zeros((len(t), 2, 3)))
    assert judge_kinematic(goal, track).success  # seated on the moved chair
    assert not judge_kinematic(trial.goal, track).success  # where it stood before, nobody sits
    props = PropTrack(np.zeros((4, 3)), np.zeros(4), np.zeros(4), np.zeros(4), 300.0)
    shifted = shift_before(props, 2, move).position
    np.testing.assert_allclose(shifted[:2, :2], [move.delta] * 2)
    np.testing.assert_allclose(shifted[2:], 0.0)


# ---------------------------------------------------------------- end to end
def test_a_closed_loop_trial_runs_end_to_end_in_the_physics(generator, renderer):
    trial, image = sample_trial("sofa_sitting", 0, renderer)
    config = ClosedLoopConfig(max_duration_s=1.5)
    result = run_closed_loop(trial, image, generator, renderer, FeedforwardPolicy(), config, SHORT, move=PropMove())
    assert [r.capture_s for r in result.replans] == pytest.approx([0.0, 1.0])
    assert result.replans[1].apply_s == pytest.approx(1.0)
    assert set(result.replans[1].seconds) == {"render", "generation", "decoding", "retargeting", "splicing"}
    assert result.replans[1].context == 8 and result.replans[1].tokens == 8 == config.horizon
    # The reference before the splice is the first plan's (generation is greedy: plan it again).
    first = Planner(generator, trial.staged.spec, SHORT).plan(image, trial.instruction, Pose2D(0.0, 0.0, 0.0),
                                                               np.zeros(0, np.int64), 8)
    np.testing.assert_allclose(result.clip.joint_pos[:50], first.clip.joint_pos[:50], atol=1e-9)
    # The episode ran to the spliced reference's end: the second plan plus its held pose.
    tracked = result.tracked
    assert tracked.steps == result.clip.num_frames - 1 and len(tracked.body.time) == tracked.steps + 1
    assert abs(result.clip.num_frames - (50 + 52 + 25)) <= 1  # 32 frames at 30 fps are 52 at 50; 0.5 s held
    # The sofa moved at 1 s; the judge's goal and the recorded sofa are where it went.
    assert result.goal == moved_goal(trial.goal, result.move)
    assert np.abs(tracked.props.position[:, :2] - [result.goal.prop.x, result.goal.prop.y]).max() < 1e-9
    assert result.physical.reason and result.kinematic.reason
    summary = json.loads(json.dumps(result.summary()))
    assert summary["latency"]["replans"] == 1 and summary["latency"]["robot_waits"] is True
    assert summary["move"]["time_s"] == 1.0 and len(summary["replans"]) == 2


def test_with_latency_the_old_plan_runs_on_until_the_new_one_is_due(generator, renderer):
    trial, image = sample_trial("chair_navigation", 2, renderer)
    config = ClosedLoopConfig(latency_s=0.4, max_duration_s=2.5)
    assert config.horizon == 11
    result = run_closed_loop(trial, image, generator, renderer, None, config, SHORT)  # an ideal tracker
    times = np.array([(r.capture_s, r.apply_s) for r in result.replans])
    np.testing.assert_allclose(times, [(0.0, 0.0), (1.0, 1.4), (2.0, 2.4)], atol=1e-9)
    assert result.physical is None and result.tracked is None and result.kinematic.reason
    # The robot's view at 1 s came from the reference where the ideal tracker stood.
    np.testing.assert_allclose([result.replans[1].pose.x, result.replans[1].pose.y], result.clip.root_pos[50, :2],
                               atol=1e-9)
    assert result.summary()["latency"]["robot_waits"] is False


def test_closed_loop_settings_are_validated():
    for kwargs, words in [({"replan_every_s": 0.05}, "replan_every_s"), ({"latency_s": 1.0}, "latency_s"),
                          ({"latency_s": -0.1}, "latency_s"), ({"blend_s": 2.0}, "blend_s"),
                          ({"max_duration_s": 0.0}, "max_duration_s"), ({"horizon_tokens": 0}, "horizon_tokens"),
                          ({"context_tokens": -1}, "context_tokens"), ({"horizon_tokens": True}, "horizon_tokens"),
                          ({"horizon_tokens": 4}, "stop mid-stride"), ({"replan_every_s": float("nan")}, "replan")]:
        with pytest.raises(ValueError, match=words):
            ClosedLoopConfig(**kwargs)
    assert ClosedLoopConfig().horizon == 8 and ClosedLoopConfig(replan_every_s=0.5).horizon == 4
    for kwargs in ({"time_s": 0.0}, {"distance": (1.0, 0.5)}, {"distance": (0.0, 1.0)}):
        with pytest.raises(ValueError, match="PropMove"):
            PropMove(**kwargs)


def test_run_command_closed_loop(tmp_path, capsys):
    argv = ["run", "--task", "ball_kicking", "--seed", "1", "--closed-loop", "--dynamic", "--duration-s", "1.5",
            "--policy", "feedforward", "--no-video", "--out", str(tmp_path)]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "replans, wall time per replan" in out and "tracked (physics):" in out
    result = json.loads((tmp_path / "ball_kicking_seed1_closed_result.json").read_text())
    assert result["closed_loop"]["horizon"] == 8 and result["move"]["distance"] >= 0.5
    assert (tmp_path / "ball_kicking_seed1_closed_clip.npz").stat().st_size > 0
    for bad, words in ([["--closed-loop", "--latency-s", "1.5"], "latency_s"],
                       [["--closed-loop", "--server", "http://127.0.0.1:1"], "local generator"]):
        with pytest.raises(SystemExit) as raised:
            main(["run", "--out", str(tmp_path), *bad])
        assert raised.value.code == 2
        err = capsys.readouterr().err.strip()
        assert words in err and "\n" not in err
