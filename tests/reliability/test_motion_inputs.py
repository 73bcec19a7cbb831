"""Hostile and faulty motion files: resource bombs are refused before they allocate, impossible values
are errors, and a folder with some bad files loads the good ones and names the bad."""

from __future__ import annotations

import io
import pickle
import tracemalloc
import zipfile
from pathlib import Path

import numpy as np
import pytest

from zerowbc_envs import cli as env_cli
from zerowbc_envs.motion.builtin import builtin_clips
from zerowbc_envs.motion.clip import MotionFormatError
from zerowbc_envs.motion.formats import load_motion, save_beyondmimic_npz, save_gmr_pickle, save_unitree_csv
from zerowbc_envs.motion.kinematics import clip_from_joint_angles
from zerowbc_envs.motion.library import MotionLibrary
from zerowbc_envs.motion.resample import resample
from zerowbc_envs.robots.g1_data import JOINT_NAMES


@pytest.fixture(scope="module")
def clip():
    return builtin_clips()[0]


def _rewrite(path: Path, **changes) -> Path:
    arrays = dict(np.load(path))
    arrays.update(changes)
    np.savez(path, **arrays)
    return path


@pytest.mark.parametrize("fps", [0.001, 0.5, 1e9, float("nan")])
def test_frame_rate_out_of_bounds_is_refused_in_every_format(clip, tmp_path, fps):
    bm = _rewrite(save_beyondmimic_npz(clip, tmp_path / "bm.npz"), fps=np.array([fps]))
    own = _rewrite(clip.save(tmp_path / "own.npz"), fps=np.array(fps))
    gmr = save_gmr_pickle(clip, tmp_path / "g.pkl")
    data = pickle.loads(gmr.read_bytes())
    gmr.write_bytes(pickle.dumps({**data, "fps": fps}))
    for path in (bm, own, gmr):
        with pytest.raises(MotionFormatError, match="frame rate of 1-1000 Hz"):
            load_motion(path)
    with pytest.raises(MotionFormatError, match="frame rate of 1-1000 Hz"):
        load_motion(save_unitree_csv(clip, tmp_path / "c.csv"), fps=fps)
    with pytest.raises(ValueError, match="frame rate of 1-1000 Hz"):
        resample(clip, fps)


def test_an_npz_header_that_asks_for_terabytes_is_refused_before_reading(tmp_path):
    path = tmp_path / "bomb.npz"
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False, "shape": (10**11, 29)})
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("joint_pos.npy", header.getvalue() + b"\0" * 64)
        archive.writestr("fps.npy", _npy(np.array([50.0])))
    tracemalloc.start()
    with pytest.raises(MotionFormatError, match=r"declares shape \(100000000000, 29\)"):
        load_motion(path)
    assert tracemalloc.get_traced_memory()[1] < 50e6
    tracemalloc.stop()


def _npy(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array)
    return buffer.getvalue()


def test_a_gmr_pickle_of_nested_references_is_refused_cheaply(tmp_path):
    row = [0.0] * 1000
    block = [row] * 1000
    path = tmp_path / "nested.pkl"
    path.write_bytes(pickle.dumps({"fps": 30.0, "root_pos": [block] * 1000, "root_rot": [], "dof_pos": []}))
    assert path.stat().st_size < 50_000  # 10^9 numbers implied by a tiny file
    tracemalloc.start()
    with pytest.raises(MotionFormatError, match="holds more than"):
        load_motion(path)
    assert tracemalloc.get_traced_memory()[1] < 50e6
    tracemalloc.stop()


def test_deeply_nested_gmr_pickle_is_refused(tmp_path):
    deep: list = [0.0]
    for _ in range(50):
        deep = [deep]
    path = tmp_path / "deep.pkl"
    path.write_bytes(pickle.dumps({"fps": 30.0, "root_pos": deep, "root_rot": [], "dof_pos": []}))
    with pytest.raises(MotionFormatError, match="nested more than"):
        load_motion(path)


@pytest.mark.parametrize("angle", [50.0, 100.0, -12.0])
def test_joint_angles_no_g1_can_reach_are_refused(clip, angle):
    joints = clip.joint_pos.copy()
    joints[:, JOINT_NAMES.index("left_knee_joint")] = angle
    with pytest.raises(MotionFormatError, match="'left_knee_joint' is .* rad beyond its range"):
        clip_from_joint_angles(clip.fps, joints, clip.root_pos, clip.root_quat, name="degrees")


def test_a_folder_with_bad_files_loads_the_good_ones_and_names_the_bad(clip, tmp_path, caplog):
    for i, c in enumerate(builtin_clips()[:2]):
        c.save(tmp_path / f"good{i}.npz")
    (tmp_path / "broken.npz").write_bytes(b"not a zip")
    (tmp_path / "empty.csv").write_text("")
    _rewrite(clip.save(tmp_path / "slow.npz"), fps=np.array(0.001))
    library = MotionLibrary.from_folder(tmp_path, skip_invalid=True)
    assert sorted(library.names) == ["good0", "good1"]  # named by file
    message = " ".join(r.getMessage() for r in caplog.records)  # one warning, every bad file with its reason
    assert "skipped 3 of 5" in message and all(n in message for n in ("broken.npz", "empty.csv", "slow.npz"))
    with pytest.raises(MotionFormatError):
        MotionLibrary.from_folder(tmp_path)
    with pytest.raises(env_cli.CLIError, match="cannot read motions"):
        env_cli.load_library(tmp_path, strict=True)
    assert len(env_cli.load_library(tmp_path)) == 2


def test_cli_strict_flag(tmp_path, capsys):
    builtin_clips()[0].save(tmp_path / "good.npz")
    (tmp_path / "broken.npz").write_bytes(b"junk")
    assert env_cli.main(["--quiet", "motions", str(tmp_path)]) == 0
    with pytest.raises(SystemExit) as exit_info:
        env_cli.main(["--quiet", "motions", str(tmp_path), "--strict"])
    assert exit_info.value.code == 2
    assert "broken.npz" in capsys.readouterr().err


def test_render_camera_out_at_a_folder_and_a_full_disk_are_one_line(tmp_path, capsys, monkeypatch):
    folder = tmp_path / "shot.png"
    folder.mkdir()
    with pytest.raises(SystemExit) as exit_info:
        env_cli.main(["--quiet", "render-camera", "--out", str(folder)])
    assert exit_info.value.code == 2 and "(a folder)" in capsys.readouterr().err

    import errno

    def full_disk(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp_path / "x.png"))

    monkeypatch.setattr(env_cli, "write_png", full_disk)
    with pytest.raises(SystemExit) as exit_info:
        env_cli.main(["--quiet", "render-camera", "--out", str(tmp_path / "x.png"), "--size", "64x64"])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and "No space left on device" in err and "Traceback" not in err
    assert not (tmp_path / "x.png").exists()


def test_retargeting_a_folder_with_a_symlink_loop(tmp_path, capsys):
    from generation.data.procedural import generate
    from generation.data.scene import sample_scene
    from generation.retarget.cli import main as retarget_main
    from generation.smpl.formats import save_smpl_motion

    source = tmp_path / "in"
    (source / "a").mkdir(parents=True)
    (source / "a" / "back").symlink_to(source, target_is_directory=True)  # a loop
    rng = np.random.default_rng(0)
    motion = generate(sample_scene("idle", rng), rng)
    save_smpl_motion(motion, source / "a" / "idle.npz")
    assert retarget_main([str(source), str(tmp_path / "out")]) == 0
    assert (tmp_path / "out" / "a" / "idle.npz").is_file()
    assert "retargeted 1 motions" in capsys.readouterr().out


def test_a_file_name_that_is_not_utf8_runs_the_demo(tmp_path):
    import os

    folder = tmp_path / "clips"
    folder.mkdir()
    name = os.fsdecode(b"caf\xe9_walk.npz")  # Latin-1 bytes: not UTF-8
    builtin_clips()[0].save(folder / name)
    out = tmp_path / "demo"
    code = env_cli.main(["--quiet", "demo", "--motions", str(folder), "--seconds", "0.2", "--size", "64x80",
                         "--out", str(out)])
    assert code == 0
    metrics = list(out.glob("*_metrics.json"))
    import json

    assert len(metrics) == 1 and json.loads(metrics[0].read_text(encoding="utf-8"))["clip"] == "caf\ufffd_walk"
