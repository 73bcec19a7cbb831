from __future__ import annotations

import dataclasses
import logging
from pathlib import Path

import numpy as np
import pytest

from zerowbc_envs.motion.builtin import builtin_clips
from zerowbc_envs.motion.clip import MotionClip, MotionFormatError
from zerowbc_envs.motion.formats import save_beyondmimic_npz, save_gmr_pickle, save_unitree_csv
from zerowbc_envs.motion.kinematics import clip_from_joint_angles
from zerowbc_envs.motion.library import MotionLibrary
from zerowbc_envs.robots import g1_data
from zerowbc_envs.utils.rotations import yaw_quat


def small_clip(name: str, fps: float = 30.0, frames: int = 31, difficulty: int = 0) -> MotionClip:
    t = np.arange(frames) / fps
    joint_pos = g1_data.default_joint_pos() + 0.1 * np.sin(2 * np.pi * t)[:, None]
    root_pos = np.stack((0.2 * t, 0 * t, 0.76 + 0 * t), axis=-1)
    return clip_from_joint_angles(fps, joint_pos, root_pos, yaw_quat(0.2 * t), name=name, difficulty=difficulty)


def test_builtin_library() -> None:
    library = MotionLibrary.builtin()
    assert len(library) == 7 and library.fps == 50.0
    assert library.names == tuple(clip.name for clip in builtin_clips())
    assert library.difficulties.dtype.kind == "i"
    np.testing.assert_array_equal(library.difficulties, [1, 1, 1, 1, 2, 2, 3])
    np.testing.assert_array_equal(library.num_frames, [clip.num_frames for clip in library.clips])
    assert library.index("squat") == 4 and library["squat"] is library.clips[4] and library[0].name == "stand"
    assert [clip.name for clip in library] == list(library.names)
    with pytest.raises(KeyError, match="no clip named 'moonwalk'.*'stand'"):
        library.index("moonwalk")


def test_clips_are_resampled_to_the_library_rate() -> None:
    library = MotionLibrary([small_clip("a", difficulty=2), small_clip("b", fps=50.0, frames=40)])
    assert all(clip.fps == 50.0 for clip in library.clips)
    np.testing.assert_array_equal(library.num_frames, [51, 40])
    np.testing.assert_array_equal(library.difficulties, [2, 0])
    assert MotionLibrary([small_clip("a")], fps=30.0).clips[0].fps == 30.0


def test_names_must_be_unique_and_clips_given() -> None:
    with pytest.raises(ValueError, match="duplicate clip name 'a'"):
        MotionLibrary([small_clip("a"), small_clip("a")])
    with pytest.raises(ValueError, match="at least one clip"):
        MotionLibrary([])


def write_folder(folder: Path) -> None:
    clip = small_clip("x")
    dataclasses.replace(clip, name="own", difficulty=5).save(folder / "own.npz")
    save_beyondmimic_npz(clip, folder / "beyondmimic.npz")
    save_unitree_csv(clip, folder / "unitree.csv")
    save_gmr_pickle(clip, folder / "gmr.pkl")
    (folder / "notes.txt").write_text("not a motion")


def test_from_folder_reads_every_format(tmp_path: Path) -> None:
    write_folder(tmp_path)
    library = MotionLibrary.from_folder(tmp_path)
    assert library.names == ("beyondmimic", "gmr", "own", "unitree")  # by file name
    assert library.fps == 50.0 and all(clip.fps == 50.0 for clip in library.clips)
    np.testing.assert_array_equal(library.difficulties, [0, 0, 5, 0])
    np.testing.assert_allclose(library["gmr"].joint_pos, library["unitree"].joint_pos, atol=1e-7)


def test_bad_file_raises_with_its_name_unless_skipped(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    write_folder(tmp_path)
    bad = tmp_path / "broken.csv"
    bad.write_text("1,2,3\n")
    with pytest.raises(MotionFormatError, match=r"broken\.csv: row 1 has 3 columns"):
        MotionLibrary.from_folder(tmp_path)
    with caplog.at_level(logging.WARNING, logger="zerowbc_envs.motion.library"):
        library = MotionLibrary.from_folder(tmp_path, skip_invalid=True)
    assert "broken" not in library.names and len(library) == 4
    assert "broken.csv" in caplog.text


def test_empty_or_missing_folder(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="no readable motion files"):
        MotionLibrary.from_folder(tmp_path)
    with pytest.raises(FileNotFoundError, match="motion folder not found"):
        MotionLibrary.from_folder(tmp_path / "absent")
