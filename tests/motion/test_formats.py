from __future__ import annotations

import os
import pickle
from pathlib import Path

import numpy as np
import pytest

from zerowbc_envs.motion import formats
from zerowbc_envs.motion.clip import MotionClip, MotionFormatError
from zerowbc_envs.motion.formats import (
    CSV_COLUMNS,
    load_beyondmimic_npz,
    load_gmr_pickle,
    load_motion,
    load_unitree_csv,
    robot_body_names,
    save_beyondmimic_npz,
    save_gmr_pickle,
    save_unitree_csv,
)
from zerowbc_envs.motion.kinematics import clip_from_joint_angles, default_model
from zerowbc_envs.robots import g1_data
from zerowbc_envs.robots.g1_data import JOINT_NAMES
from zerowbc_envs.utils.rotations import axis_angle_to_quat, quat_angle_error

FPS = 30.0
FRAMES = 31


@pytest.fixture(scope="module")
def clip() -> MotionClip:
    """One second at 30 fps: joints swinging, the root walking, turning and rocking."""
    t = np.arange(FRAMES) / FPS
    joint_pos = g1_data.default_joint_pos() + 0.25 * np.sin(2 * np.pi * 0.7 * t[:, None] + np.arange(29) / 4)
    root_pos = np.stack((0.4 * t, 0.05 * t, 0.75 + 0.01 * np.sin(6 * t)), axis=-1)
    rotvec = np.stack((0.05 * np.sin(5 * t), 0.03 * t, 0.6 * t), axis=-1)
    return clip_from_joint_angles(FPS, joint_pos, root_pos, axis_angle_to_quat(rotvec), name="walk_turn")


def assert_same_motion(a: MotionClip, b: MotionClip, atol: float) -> None:
    assert a.fps == b.fps and a.num_frames == b.num_frames
    np.testing.assert_allclose(a.joint_pos, b.joint_pos, atol=atol)
    np.testing.assert_allclose(a.root_pos, b.root_pos, atol=atol)
    assert np.max(quat_angle_error(a.root_quat, b.root_quat)) < 100 * atol
    np.testing.assert_allclose(a.body_pos_w, b.body_pos_w, atol=10 * atol)


# ---------------------------------------------------------------------------- round trips
@pytest.mark.parametrize("with_names", [False, True])
def test_beyondmimic_round_trip(clip: MotionClip, tmp_path: Path, with_names: bool) -> None:
    path = save_beyondmimic_npz(clip, tmp_path / "motion.npz", with_names=with_names)
    with np.load(path) as data:
        keys = set(data.files)
        bodies = robot_body_names(default_model())
        assert data["body_pos_w"].shape == (FRAMES, len(bodies), 3) and data["body_pos_w"].dtype == np.float32
        assert data["fps"].shape == (1,)
        np.testing.assert_allclose(data["body_pos_w"][:, 0], clip.root_pos, atol=1e-6)  # body 0 is the pelvis
    expected = {"fps", "joint_pos", "joint_vel", "body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w"}
    assert keys == (expected | {"joint_names", "body_names"} if with_names else expected)
    loaded = load_beyondmimic_npz(path)
    assert_same_motion(loaded, clip, atol=1e-6)
    assert loaded.name == "motion" and "beyondmimic" in loaded.source
    np.testing.assert_allclose(loaded.joint_vel, clip.joint_vel, atol=1e-4)
    assert_same_motion(load_motion(path), clip, atol=1e-6)


def test_unitree_csv_round_trip(clip: MotionClip, tmp_path: Path) -> None:
    path = save_unitree_csv(clip, tmp_path / "dance.csv")
    lines = path.read_text().splitlines()
    assert len(lines) == FRAMES and all(len(line.split(",")) == 36 for line in lines)
    first = np.array(lines[0].split(","), dtype=float)
    np.testing.assert_allclose(first[3:7], np.roll(clip.root_quat[0], -1), atol=1e-9)  # xyzw on disk
    assert_same_motion(load_unitree_csv(path), clip, atol=1e-8)
    assert_same_motion(load_motion(path, fps=30.0), clip, atol=1e-8)
    assert load_unitree_csv(path, fps=60.0).fps == 60.0


def test_gmr_round_trip(clip: MotionClip, tmp_path: Path) -> None:
    path = save_gmr_pickle(clip, tmp_path / "retargeted.pkl")
    with open(path, "rb") as handle:
        data = pickle.load(handle)
    assert set(data) == {"fps", "root_pos", "root_rot", "dof_pos", "local_body_pos", "link_body_list"}
    assert data["local_body_pos"].shape == (FRAMES, len(data["link_body_list"]), 3)
    np.testing.assert_allclose(data["local_body_pos"][:, 0], 0.0, atol=1e-12)  # the pelvis in its own frame
    assert_same_motion(load_gmr_pickle(path), clip, atol=1e-12)
    assert_same_motion(load_motion(path), clip, atol=1e-12)


def test_gmr_without_body_positions_and_pickle_suffix(clip: MotionClip, tmp_path: Path) -> None:
    data = {"fps": 30, "root_pos": clip.root_pos, "root_rot": np.roll(clip.root_quat, -1, axis=-1),
            "dof_pos": clip.joint_pos, "local_body_pos": None, "link_body_list": None}
    path = tmp_path / "plain.pickle"
    path.write_bytes(pickle.dumps(data))
    assert_same_motion(load_motion(path), clip, atol=1e-12)


def test_gmr_from_numpy_1_pickles(clip: MotionClip, tmp_path: Path) -> None:
    # numpy 1.x pickles name numpy.core.multiarray; the restricted unpickler maps it.
    data = {"fps": 30.0, "root_pos": clip.root_pos, "root_rot": np.roll(clip.root_quat, -1, axis=-1),
            "dof_pos": clip.joint_pos}
    raw = pickle.dumps(data, protocol=2)  # GLOBAL opcodes: "module\nname\n", no lengths to fix
    assert b"numpy._core.multiarray" in raw
    path = tmp_path / "old.pkl"
    path.write_bytes(raw.replace(b"numpy._core.multiarray", b"numpy.core.multiarray"))
    assert_same_motion(load_gmr_pickle(path), clip, atol=1e-12)


def test_own_format_dispatch(clip: MotionClip, tmp_path: Path) -> None:
    path = clip.save(tmp_path / "own.npz")
    loaded = load_motion(path)
    np.testing.assert_array_equal(loaded.body_quat_w, clip.body_quat_w)
    np.testing.assert_array_equal(loaded.g_inter, clip.g_inter)


def test_beyondmimic_joint_and_body_names_are_used(clip: MotionClip, tmp_path: Path) -> None:
    order = np.random.default_rng(0).permutation(29)
    names = [JOINT_NAMES[i] for i in order]
    names[names.index("left_elbow_joint")] = "left_elbow_pitch_joint"  # an old name
    body_pos = np.stack((clip.body_pos_w[:, 3], clip.root_pos), axis=1)  # pelvis second
    body_quat = np.stack((clip.body_quat_w[:, 3], clip.root_quat), axis=1)
    path = tmp_path / "named.npz"
    np.savez(path, fps=np.array(30.0), joint_pos=clip.joint_pos[:, order], body_pos_w=body_pos,
             body_quat_w=body_quat, joint_names=np.array(names), body_names=np.array(["left_knee_link", "pelvis"]))
    assert_same_motion(load_motion(path), clip, atol=1e-12)


def test_files_are_written_atomically(clip: MotionClip, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    target = tmp_path / "new" / "folder" / "m.csv"
    save_unitree_csv(clip, target)
    assert target.is_file() and os.listdir(target.parent) == ["m.csv"]

    def broken(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(formats.np, "savez", broken)
    with pytest.raises(RuntimeError, match="disk full"):
        save_beyondmimic_npz(clip, tmp_path / "new" / "bm.npz")
    assert os.listdir(target.parent) == ["m.csv"]


# ---------------------------------------------------------------------------- malformed files
def beyondmimic_arrays(clip: MotionClip) -> dict[str, np.ndarray]:
    return {"fps": np.array([30.0]), "joint_pos": clip.joint_pos, "joint_vel": clip.joint_vel,
            "body_pos_w": clip.body_pos_w, "body_quat_w": clip.body_quat_w}


def with_nan(a: np.ndarray) -> np.ndarray:
    a = a.copy()
    a[5, 0, 1] = np.nan
    return a


def scaled_quat(a: np.ndarray) -> np.ndarray:
    a = a.copy()
    a[7, 2] *= 1.2
    return a


@pytest.mark.parametrize(
    ("change", "pattern"),
    [
        (lambda a: a.pop("body_quat_w"), r"missing fields \['body_quat_w'\]"),
        (lambda a: a.update(joint_pos=a["joint_pos"][:, :28]), r"'joint_pos' has shape \(31, 28\), expected \(T, 29\)"),
        (lambda a: a.update(body_pos_w=a["body_pos_w"][:20]),
         r"'body_pos_w' has shape \(20, 14, 3\), expected \(T, Nb, 3\) = \(31, Nb, 3\)"),
        (lambda a: a.update(body_pos_w=with_nan(a["body_pos_w"])), r"'body_pos_w' has a non-finite value \(NaN or inf\) at index \(5, 0, 1\)"),
        (lambda a: a.update(body_quat_w=scaled_quat(a["body_quat_w"])), r"'body_quat_w' holds a quaternion of norm 1\.\d+ at index \(7, 2\)"),
        (lambda a: a.update(fps=np.array([30.0, 50.0])), r"'fps' must be one number"),
        (lambda a: a.update(joint_names=np.array(JOINT_NAMES[:-1] + ("wrist",))), r"'joint_names'.*right_wrist_yaw_joint"),
    ],
)
def test_bad_beyondmimic_file(clip: MotionClip, tmp_path: Path, change, pattern: str) -> None:
    arrays = beyondmimic_arrays(clip)
    change(arrays)
    path = tmp_path / "bad_motion.npz"
    np.savez(path, **arrays)
    with pytest.raises(MotionFormatError, match=pattern) as error:
        load_motion(path)
    assert str(path) in str(error.value)


def test_not_an_npz(tmp_path: Path) -> None:
    path = tmp_path / "junk.npz"
    path.write_bytes(b"not a zip at all")
    with pytest.raises(MotionFormatError, match=r"junk\.npz: not a readable \.npz"):
        load_motion(path)


def csv_rows(clip: MotionClip) -> list[str]:
    table = np.concatenate((clip.root_pos, np.roll(clip.root_quat, -1, axis=-1), clip.joint_pos), axis=-1)
    return [",".join(f"{v:.10g}" for v in row) for row in table]


@pytest.mark.parametrize(
    ("edit", "pattern"),
    [
        (lambda rows: rows.__setitem__(2, rows[2].rsplit(",", 1)[0]), r"row 3 has 35 columns, expected 36"),
        (lambda rows: rows.__setitem__(4, rows[4].replace(rows[4].split(",")[10], "nan", 1)),
         r"row 5 column 11 \('left_knee_joint'\) is nan"),
        (lambda rows: rows.__setitem__(0, ",".join(CSV_COLUMNS)), r"row 1 column 1 \('root_x'\) is 'root_x', expected a number"),
        (lambda rows: rows.__setitem__(6, ",".join(["0"] * 6 + ["2"] + rows[6].split(",")[7:])),
         r"row 7 columns 4-7 \(root_qx, root_qy, root_qz, root_qw\) hold a quaternion of norm 2\.0"),
        (lambda rows: rows.__delitem__(slice(1, None)), r"at least 2 rows"),
    ],
)
def test_bad_unitree_csv(clip: MotionClip, tmp_path: Path, edit, pattern: str) -> None:
    rows = csv_rows(clip)
    edit(rows)
    path = tmp_path / "bad.csv"
    path.write_text("\n".join(rows) + "\n")
    with pytest.raises(MotionFormatError, match=pattern) as error:
        load_motion(path)
    assert str(path) in str(error.value)


def gmr_dict(clip: MotionClip) -> dict:
    return {"fps": 30, "root_pos": clip.root_pos, "root_rot": np.roll(clip.root_quat, -1, axis=-1),
            "dof_pos": clip.joint_pos, "local_body_pos": None, "link_body_list": None}


@pytest.mark.parametrize(
    ("change", "pattern"),
    [
        (lambda d: d.pop("dof_pos"), r"missing fields \['dof_pos'\]"),
        (lambda d: d.update(dof_pos=d["dof_pos"][:, :23]), r"'dof_pos' has shape \(31, 23\), expected \(T, 29\)"),
        (lambda d: d.update(root_rot=d["root_rot"] * 0.5), r"'root_rot' holds a quaternion of norm 0\.5"),
        (lambda d: d.update(root_pos=d["root_pos"][:, :2]), r"'root_pos' has shape \(31, 2\), expected \(T, 3\) = \(31, 3\)"),
        (lambda d: d.update(local_body_pos=np.zeros((31, 5, 3)), link_body_list=["pelvis"]),
         r"'local_body_pos' has shape \(31, 5, 3\), expected \(T, 1, 3\)"),
    ],
)
def test_bad_gmr_pickle(clip: MotionClip, tmp_path: Path, change, pattern: str) -> None:
    data = gmr_dict(clip)
    change(data)
    path = tmp_path / "bad.pkl"
    path.write_bytes(pickle.dumps(data))
    with pytest.raises(MotionFormatError, match=pattern) as error:
        load_motion(path)
    assert str(path) in str(error.value)


class _Exploit:
    def __reduce__(self):
        return (os.system, ("echo pwned",))


def test_gmr_pickle_cannot_run_code(tmp_path: Path) -> None:
    path = tmp_path / "evil.pkl"
    path.write_bytes(pickle.dumps({"fps": 30, "root_pos": _Exploit()}))
    with pytest.raises(MotionFormatError, match=r"evil\.pkl: not a readable GMR pickle \(refusing to load"):
        load_motion(path)
    path.write_bytes(pickle.dumps([1, 2, 3]))
    with pytest.raises(MotionFormatError, match="holds a dict, found list"):
        load_motion(path)


def test_dispatch_errors(clip: MotionClip, tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="nothing.npz"):
        load_motion(tmp_path / "nothing.npz")
    path = tmp_path / "motion.bvh"
    path.write_text("HIERARCHY")
    with pytest.raises(MotionFormatError, match=r"motion\.bvh: unknown motion file type '\.bvh'"):
        load_motion(path)
    npz = save_beyondmimic_npz(clip, tmp_path / "m.npz")
    with pytest.raises(MotionFormatError, match=r"m\.npz: file 'fps' is 30\.0, but fps=50"):
        load_motion(npz, fps=50)
