"""`zerowbc play`: a video headless (kinematic replay and a policy), one error line and exit 2 on bad input;
the demo's and evaluate's videos go through the ghost renderer."""

from __future__ import annotations

import imageio_ffmpeg
import pytest

from agents import viz
from agents.cli import main
from zerowbc_envs.motion.builtin import builtin_clips

SIZE = "64x96"


@pytest.fixture(autouse=True)
def headless(monkeypatch):
    for name in ("DISPLAY", "WAYLAND_DISPLAY"):
        monkeypatch.delenv(name, raising=False)


def frames_of(video) -> int:
    return imageio_ffmpeg.count_frames_and_secs(str(video))[0]


def test_kinematic_replay_writes_a_video(tmp_path, capsys):
    out = tmp_path / "stand.mp4"
    assert main(["-q", "play", "stand", "--seconds", "0.2", "--size", SIZE, "--camera", "front34",
                 "--out", str(out)]) == 0
    assert frames_of(out) == 11  # 0.2 s at the clip's 50 fps, and the first frame
    assert "kinematic replay" in capsys.readouterr().out


def test_policy_run_writes_a_video_to_the_default_place(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    clip = builtin_clips()[0]
    clip.save(tmp_path / "mine.npz")
    assert main(["-q", "play", "mine.npz", "--policy", "feedforward", "--seconds", "0.1", "--size", SIZE]) == 0
    assert frames_of(tmp_path / "outputs" / "play" / "mine.mp4") == 6  # the reset frame, then 5 steps


def test_a_policy_video_draws_the_ghost(tmp_path, monkeypatch):
    ghosts = []
    original = viz.Ghost.add

    def counting(self, scene, qpos):
        ghosts.append(qpos.copy())
        original(self, scene, qpos)

    monkeypatch.setattr(viz.Ghost, "add", counting)
    assert main(["-q", "play", "builtin", "--clip", "squat", "--policy", "feedforward", "--seconds", "0.1",
                 "--size", SIZE, "--out", str(tmp_path / "squat.mp4")]) == 0
    assert len(ghosts) == 6
    ghosts.clear()
    assert main(["-q", "play", "squat", "--seconds", "0.1", "--size", SIZE, "--out", str(tmp_path / "k.mp4")]) == 0
    assert ghosts == []  # kinematic replay: the robot is the reference


@pytest.mark.parametrize("argv, message", [
    (["moonwalk"], "no motion file, folder or built-in clip named 'moonwalk'"),
    (["builtin", "--clip", "moonwalk"], "unknown clip 'moonwalk'"),
    (["stand", "--clip", "squat"], "--clip names 'squat'"),
    (["stand", "--out", "{tmp}/video.gif"], "--out must name a .mp4 file"),
    (["{tmp}/broken.npz"], "cannot read motions from"),
    (["stand", "--policy", "{tmp}/absent.pt"], "absent.pt"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, argv, message):
    (tmp_path / "broken.npz").write_bytes(b"not a zip file")
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    with pytest.raises(SystemExit) as raised:
        main(["play", *argv, "--size", SIZE])
    assert raised.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("zerowbc play: error: ") and err.count("\n") == 1 and message in err


def test_demo_and_evaluate_videos_use_the_ghost_renderer(tmp_path, monkeypatch):
    made = []
    original = viz.EpisodeRenderer.__init__

    def recording(self, env, *args, **kwargs):
        made.append(env)
        original(self, env, *args, **kwargs)

    monkeypatch.setattr(viz.EpisodeRenderer, "__init__", recording)
    assert main(["-q", "demo", "--clip", "stand", "--seconds", "0.1", "--size", SIZE, "--policy", "feedforward",
                 "--no-inset", "--out", str(tmp_path / "demo")]) == 0
    assert len(made) == 1 and frames_of(tmp_path / "demo" / "stand.mp4") == 6
    assert main(["-q", "evaluate", "--policy", "feedforward", "--clip", "stand", "--videos",
                 "--out", str(tmp_path / "eval")]) == 0
    assert len(made) == 2 and frames_of(tmp_path / "eval" / "videos" / "stand.mp4") > 1


class FakeViewer:
    """What play uses of mujoco.viewer's passive handle; 'closed by the user' after the last frame."""

    def __init__(self, model, data, frames: int) -> None:
        import contextlib

        import mujoco

        self.cam, self.user_scn = mujoco.MjvCamera(), mujoco.MjvScene(model, maxgeom=500)
        self.frames, self.syncs, self.drawn = frames, 0, []
        self.lock = contextlib.nullcontext

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        pass

    def is_running(self) -> bool:
        return self.syncs < self.frames

    def sync(self) -> None:
        self.syncs += 1
        self.drawn.append([self.user_scn.geoms[i].label for i in range(self.user_scn.ngeom)])


def test_with_a_display_the_viewer_shows_ghost_and_targets(monkeypatch, capsys):
    import mujoco.viewer

    from agents import play

    opened = []

    def launch(model, data):
        opened.append(FakeViewer(model, data, frames=6))
        return opened[-1]

    monkeypatch.setattr(play, "has_display", lambda: True)
    monkeypatch.setattr(mujoco.viewer, "launch_passive", launch)
    assert main(["-q", "play", "stand", "--policy", "feedforward", "--seconds", "0.1", "--camera", "front34"]) == 0
    (viewer,) = opened
    assert viewer.syncs == 6 and viewer.cam.type == mujoco.mjtCamera.mjCAMERA_FREE
    labels = [style.label for style in viz.TARGET_STYLES.values()]
    for drawn in viewer.drawn:  # the ghost's geoms (no labels), then the five labelled targets
        assert drawn[-5:] == labels and len(drawn) > 20 and not any(drawn[:-5])
    assert "shown (stand" in capsys.readouterr().out
