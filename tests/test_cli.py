"""The ``zerowbc`` command line: demo outputs, clip listing, camera image, and errors on bad input."""

from __future__ import annotations

import importlib.util
import json
import math
import subprocess

import imageio.v3 as iio
import imageio_ffmpeg
import numpy as np
import pytest

from zerowbc_envs.cli import main
from zerowbc_envs.motion.builtin import builtin_names

SIZE = (96, 128)
SIZE_ARG = f"{SIZE[0]}x{SIZE[1]}"


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    assert main(["-q", "demo", "--clip", "stand", "--seconds", "1", "--size", SIZE_ARG, "--out", str(out)]) == 0
    return out


def test_demo_writes_video_plot_and_metrics(demo_dir):
    names = sorted(p.name for p in demo_dir.iterdir())
    assert names == ["stand.mp4", "stand_errors.png", "stand_metrics.json"]  # no temporary files left behind


def test_demo_metrics_json(demo_dir):
    report = json.loads((demo_dir / "stand_metrics.json").read_text())
    for key in ("clip", "policy", "seed", "success", "termination_cause", "episode_length", "metrics", "config",
                "versions", "video_frames"):
        assert key in report
    assert report["clip"] == "stand" and report["policy"] == "feedforward" and report["seed"] == 0
    assert set(report["metrics"]) == {"mpjpe", "mpjae", "mpjve", "mpipe", "mpive"}
    assert all(math.isfinite(v) and v >= 0 for v in report["metrics"].values())
    # --seconds 1 at 50 Hz: at most 50 steps, exactly 50 unless the baseline fell first.
    assert 0 < report["episode_length"] <= 50
    assert report["success"] == (report["termination_cause"] is None)
    if report["success"]:
        assert report["episode_length"] == 50 and report["end_reason"] == "time_limit"
    assert report["config"]["reset_noise_scale"] == 0.0
    assert report["config"]["render_size"] == list(SIZE)
    assert report["versions"]["mujoco"]


def test_demo_video_has_one_frame_per_step(demo_dir):
    report = json.loads((demo_dir / "stand_metrics.json").read_text())
    video = demo_dir / "stand.mp4"
    frames, seconds = imageio_ffmpeg.count_frames_and_secs(str(video))
    assert frames == report["video_frames"] == report["episode_length"] + 1  # the reset frame, then each step
    assert seconds == pytest.approx(frames / 50.0, abs=0.03)
    first = first_frame(video)
    assert first.shape == (*SIZE, 3)
    assert first.std() > 1.0  # a rendered scene, not a blank frame


def first_frame(video) -> np.ndarray:
    """Decode frame 0 with imageio-ffmpeg's ffmpeg (its frame generator leaves pipes to the garbage collector)."""
    command = [imageio_ffmpeg.get_ffmpeg_exe(), "-v", "error", "-i", str(video), "-frames:v", "1",
               "-f", "rawvideo", "-pix_fmt", "rgb24", "-"]
    raw = subprocess.run(command, capture_output=True, check=True).stdout
    return np.frombuffer(raw, np.uint8).reshape(*SIZE, 3)


def test_demo_plot_loads(demo_dir):
    image = iio.imread(demo_dir / "stand_errors.png")
    assert image.ndim == 3 and image.shape[0] > 300 and image.shape[1] > 300


def test_motions_lists_builtin_clips(capsys):
    assert main(["motions"]) == 0
    out = capsys.readouterr().out
    assert len(builtin_names()) == 7
    for name in builtin_names():
        assert name in out
    assert "7 clips at 50 fps" in out


def test_motions_export_then_list_folder(tmp_path, capsys):
    assert main(["-q", "motions", "--export", str(tmp_path)]) == 0
    assert sorted(p.stem for p in tmp_path.glob("*.npz")) == sorted(builtin_names())
    capsys.readouterr()
    assert main(["motions", str(tmp_path)]) == 0
    assert "7 clips" in capsys.readouterr().out


def test_unknown_clip_names_the_available_ones(tmp_path, capsys):
    with pytest.raises(SystemExit) as raised:
        main(["demo", "--clip", "moonwalk", "--out", str(tmp_path)])
    assert raised.value.code not in (0, None)
    err = capsys.readouterr().err
    assert "moonwalk" in err and all(name in err for name in builtin_names())


def test_unwritable_output_folder_is_an_error(tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    with pytest.raises(SystemExit) as raised:
        main(["demo", "--clip", "stand", "--out", str(blocker / "demo")])
    assert raised.value.code not in (0, None)
    assert "cannot write to output folder" in capsys.readouterr().err


def test_policy_path_that_cannot_be_loaded(tmp_path, capsys):
    missing = tmp_path / "policy.pt"
    with pytest.raises(SystemExit) as raised:
        main(["demo", "--clip", "stand", "--policy", str(missing), "--out", str(tmp_path / "out")])
    assert raised.value.code not in (0, None)
    err = capsys.readouterr().err
    assert str(missing) in err
    if importlib.util.find_spec("agents") is None:
        assert "agents package (issue 5)" in err
    assert not (tmp_path / "out").exists()  # nothing written for a policy that does not load


@pytest.mark.parametrize("size", ["96", "97x128", "0x128", "2000x128"])
def test_bad_size_is_a_usage_error(size, tmp_path):
    with pytest.raises(SystemExit) as raised:
        main(["demo", "--size", size, "--out", str(tmp_path)])
    assert raised.value.code == 2


def test_render_camera_writes_png_of_requested_size(tmp_path):
    out = tmp_path / "camera" / "chest.png"
    assert main(["-q", "render-camera", "--clip", "wave_left", "--size", SIZE_ARG, "--out", str(out)]) == 0
    image = iio.imread(out)
    assert image.shape == (*SIZE, 3)
    assert sorted(p.name for p in out.parent.iterdir()) == ["chest.png"]


def test_labelled_rows_split_at_the_first_equals_sign_and_need_both_parts():
    import argparse

    from zerowbc_envs.cli import parse_labelled

    assert parse_labelled("tiny, text only=runs/a=b/final@text") == ("tiny, text only", "runs/a=b/final@text")
    for bad in ("no-equals", "=path", "label="):
        with pytest.raises(argparse.ArgumentTypeError, match="expected LABEL=PATH"):
            parse_labelled(bad)
