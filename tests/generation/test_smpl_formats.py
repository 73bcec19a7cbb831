"""Readers of the human-motion datasets, on small files written here in the datasets' real layouts."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from generation.smpl import formats, skeleton
from generation.smpl.formats import (
    Caption,
    TextSegment,
    frame_rate_from_timestamps,
    humanml3d_caption_clip,
    humanml3d_to_world,
    iter_humanml3d,
    load_amass,
    load_humanml3d,
    load_humanml3d_captions,
    load_nymeria,
    load_smpl,
    load_smpl_motion,
    nymeria_segments,
    resample_joints,
    resample_smpl,
    save_smpl_motion,
    world_to_humanml3d,
)
from generation.smpl.motion import JointMotion, SMPLFormatError, SMPLMotion, forward_kinematics
from zerowbc_envs.utils.rotations import (
    axis_angle_to_quat,
    quat_angle_error,
    quat_mul,
    quat_to_axis_angle,
    quat_to_matrix,
)

FPS = 30.0
FRAMES = 31
J = skeleton.index
T0_US = 1_712_345_678_901_234  # a device clock far from 0


def smooth_pose(frames: int, fps: float, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.arange(frames)[:, None] / fps
    return 0.4 * np.sin(2 * np.pi * rng.uniform(0.2, 0.8, 66) * t + rng.uniform(0, 2 * np.pi, 66))


@pytest.fixture()
def motion() -> SMPLMotion:
    t = np.arange(FRAMES)[:, None] / FPS
    return SMPLMotion(fps=FPS, pose=smooth_pose(FRAMES, FPS), trans=np.hstack((0.8 * t, 0.1 * t, 0.9 + 0 * t)),
                      betas=np.linspace(-1, 1, 10), text="walk forward", texts=["walk forward", "a person walks"],
                      up_axis="z", name="walk", source="test", gender="female")


def expect_error(match: str, call, *args, **kwargs) -> SMPLFormatError:
    with pytest.raises(SMPLFormatError, match=match) as info:
        call(*args, **kwargs)
    return info.value


def truncate(path: Path) -> Path:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    return path


# ---------------------------------------------------------------------------- ZeroWBC SMPL .npz
def test_own_format_round_trip(motion: SMPLMotion, tmp_path: Path) -> None:
    path = save_smpl_motion(motion, tmp_path / "sub" / "walk.npz")
    assert [p.name for p in path.parent.iterdir()] == ["walk.npz"]  # no temporary file left behind
    with np.load(path, allow_pickle=False) as data:
        assert {"fps", "pose", "trans", "betas", "text", "texts", "up_axis", "name", "source", "gender",
                "format_version"} <= set(data.files)
    loaded = load_smpl_motion(path)
    np.testing.assert_array_equal(loaded.pose, motion.pose)
    np.testing.assert_array_equal(loaded.trans, motion.trans)
    np.testing.assert_array_equal(loaded.betas, motion.betas)
    for key in ("fps", "text", "texts", "up_axis", "name", "source", "gender"):
        assert getattr(loaded, key) == getattr(motion, key), key
    bare = SMPLMotion(fps=20.0, pose=motion.pose, trans=motion.trans, up_axis="y")
    loaded = load_smpl_motion(save_smpl_motion(bare, tmp_path / "bare.npz"))
    assert loaded.betas is None and loaded.texts == [] and loaded.up_axis == "y" and loaded.name == "bare"
    assert load_smpl(path).name == "walk"


def test_own_format_errors(motion: SMPLMotion, tmp_path: Path) -> None:
    path = save_smpl_motion(motion, tmp_path / "walk.npz")
    arrays = dict(np.load(path, allow_pickle=False))
    np.savez(tmp_path / "clip.npz", format_version=np.array(1), joint_pos=np.zeros((3, 29)))
    expect_error(r"clip\.npz: not a ZeroWBC SMPL motion file .*G1 MotionClip", load_smpl_motion, tmp_path / "clip.npz")
    np.savez(tmp_path / "v9.npz", **(arrays | {"format_version": np.array(9)}))
    expect_error(r"v9\.npz: field 'format_version' is 9", load_smpl_motion, tmp_path / "v9.npz")
    np.savez(tmp_path / "shape.npz", **(arrays | {"pose": np.zeros((FRAMES, 72))}))
    expect_error(r"shape\.npz: field 'pose' has shape \(31, 72\), expected \(N, 66\)", load_smpl_motion,
                 tmp_path / "shape.npz")
    nan = arrays["trans"].copy()
    nan[4, 2] = np.nan
    np.savez(tmp_path / "nan.npz", **(arrays | {"trans": nan}))
    expect_error(r"nan\.npz: field 'trans' has a non-finite value \(NaN or inf\) at index \(4, 2\)", load_smpl_motion,
                 tmp_path / "nan.npz")
    np.savez(tmp_path / "short.npz", **(arrays | {"trans": arrays["trans"][:-1]}))
    expect_error(r"field 'trans' has shape \(30, 3\), expected \(N, 3\) = \(31, 3\)", load_smpl_motion,
                 tmp_path / "short.npz")
    expect_error(r"walk\.npz: not a readable \.npz file", load_smpl_motion, truncate(path))
    with pytest.raises(FileNotFoundError, match="missing.npz"):
        load_smpl_motion(tmp_path / "missing.npz")
    with pytest.raises(ValueError, match="saved as .npz"):
        save_smpl_motion(motion, tmp_path / "walk.pkl")


# ---------------------------------------------------------------------------- AMASS
def write_smplh(path: Path, poses: np.ndarray, trans: np.ndarray, **extra) -> Path:
    fields = {"poses": poses, "trans": trans, "betas": np.linspace(0, 1, 16), "gender": np.array("female"),
              "mocap_framerate": np.array(120.0), "dmpls": np.zeros((len(poses), 8))} | extra
    np.savez(path, **fields)
    return path


def write_smplx(path: Path, poses: np.ndarray, trans: np.ndarray, split: bool = True, flat: bool = True) -> Path:
    n = len(poses)
    fields = {"trans": trans, "betas": np.zeros(16), "num_betas": np.array(16), "gender": np.array("male"),
              "surface_model_type": np.array("smplx"), "mocap_frame_rate": np.array(60.0),
              "mocap_time_length": np.array(n / 60.0),
              "markers_latent_vids": np.array([{"C7": 3832}], dtype=object)}  # a pickled field, never needed
    if flat:
        fields["poses"] = poses
    if split:
        fields |= {"root_orient": poses[:, :3], "pose_body": poses[:, 3:66], "pose_jaw": poses[:, 66:69],
                   "pose_eye": poses[:, 69:75], "pose_hand": poses[:, 75:165]}
    np.savez(path, **fields)
    return path


def test_amass_smplh(tmp_path: Path) -> None:
    poses = np.random.default_rng(0).uniform(-1, 1, (20, 156))
    trans = np.random.default_rng(1).normal(size=(20, 3))
    loaded = load_amass(write_smplh(tmp_path / "01_01_poses.npz", poses, trans))
    np.testing.assert_array_equal(loaded.pose, poses[:, :66])
    np.testing.assert_array_equal(loaded.trans, trans)
    assert (loaded.fps, loaded.up_axis, loaded.gender, loaded.name) == (120.0, "z", "female", "01_01_poses")
    assert loaded.betas.shape == (16,) and loaded.source.startswith("amass:")
    old = load_amass(write_smplh(tmp_path / "old.npz", poses, trans, gender=np.array(b"male")))  # bytes gender
    assert old.gender == "male"
    assert load_smpl(tmp_path / "old.npz").fps == 120.0


@pytest.mark.parametrize(("split", "flat"), [(True, True), (True, False), (False, True)])
def test_amass_smplx_layouts(tmp_path: Path, split: bool, flat: bool) -> None:
    poses = np.random.default_rng(2).uniform(-1, 1, (15, 165))
    trans = np.random.default_rng(3).normal(size=(15, 3))
    loaded = load_amass(write_smplx(tmp_path / "seq_stageii.npz", poses, trans, split=split, flat=flat))
    np.testing.assert_array_equal(loaded.pose, poses[:, :66])
    assert (loaded.fps, loaded.up_axis, loaded.gender) == (60.0, "z", "male")


def test_amass_errors(tmp_path: Path) -> None:
    poses, trans = np.zeros((10, 156)), np.zeros((10, 3))
    np.savez(tmp_path / "shape.npz", betas=np.zeros(16), gender=np.array("male"))  # AMASS's per-subject shape file
    expect_error(r"shape\.npz: missing the frame rate field .*mocap_framerate or mocap_frame_rate", load_amass,
                 tmp_path / "shape.npz")
    np.savez(tmp_path / "nopose.npz", trans=trans, mocap_framerate=np.array(60.0))
    expect_error(r"nopose\.npz: missing the pose fields .*'poses \(N,156\|165\)'", load_amass, tmp_path / "nopose.npz")
    np.savez(tmp_path / "notrans.npz", poses=poses, mocap_framerate=np.array(60.0))
    expect_error(r"notrans\.npz: missing fields \['trans'\]", load_amass, tmp_path / "notrans.npz")
    write_smplh(tmp_path / "width.npz", np.zeros((10, 100)), trans)
    expect_error(r"width\.npz: field 'poses' has shape \(10, 100\), expected \(N, W\) with W in \[72, 156, 165\]",
                 load_amass, tmp_path / "width.npz")
    write_smplh(tmp_path / "trans.npz", poses, np.zeros((10, 2)))
    expect_error(r"field 'trans' has shape \(10, 2\), expected \(N, 3\) = \(10, 3\)", load_amass,
                 tmp_path / "trans.npz")
    bad = poses.copy()
    bad[3, 40] = np.nan
    write_smplh(tmp_path / "nan.npz", bad, trans)
    expect_error(r"nan\.npz: field 'poses' has a non-finite value \(NaN or inf\) at index \(3, 40\)", load_amass,
                 tmp_path / "nan.npz")
    write_smplh(tmp_path / "rate.npz", poses, trans, mocap_framerate=np.array(0.0))
    expect_error(r"field 'mocap_framerate' must be a positive frame rate", load_amass, tmp_path / "rate.npz")
    write_smplh(tmp_path / "gender.npz", poses, trans, gender=np.array("robot"))
    expect_error(r"field 'gender' is 'robot'", load_amass, tmp_path / "gender.npz")
    write_smplh(tmp_path / "pickled.npz", poses, trans, gender=np.array(["male"], dtype=object))
    expect_error(r"field 'gender' holds a pickled Python object", load_amass, tmp_path / "pickled.npz")
    write_smplh(tmp_path / "one.npz", poses[:1], trans[:1])
    expect_error(r"one\.npz: a motion needs at least 2 frames", load_amass, tmp_path / "one.npz")
    expect_error(r"cut\.npz: not a readable \.npz file", load_amass,
                 truncate(write_smplh(tmp_path / "cut.npz", poses, trans)))
    (tmp_path / "text.npz").write_text("not an archive")
    expect_error(r"text\.npz: not a readable \.npz file", load_amass, tmp_path / "text.npz")
    np.save(tmp_path / "array.npy", poses)
    expect_error(r"array\.npy: a single \.npy array", load_amass, tmp_path / "array.npy")


# ---------------------------------------------------------------------------- Nymeria
def nymeria_arrays(frames: int, fps: float = 30.0, stamps: np.ndarray | None = None) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(4)
    t = np.arange(frames) / fps
    if stamps is None:
        stamps = T0_US + np.round(t * 1e6).astype(np.int64)
    return {
        "betas": np.tile(rng.normal(size=10), (frames, 1)), "body_pose": rng.uniform(-0.5, 0.5, (frames, 69)),
        "global_orient": rng.uniform(-0.5, 0.5, (frames, 3)),
        "transl": np.stack((0.5 * t, -0.2 * t, 0.9 + 0 * t), axis=-1), "timestamps": stamps,
    }


def write_narrations(path: Path, rows: list[tuple[float, float, str]], scale: float = 1.0) -> Path:
    with open(path, "w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(["start_time", "end_time", "Describe my focus attention", "Describe my atomic actions"])
        for start, end, text in rows:
            writer.writerow([f"{start * scale:.0f}" if scale == 1.0 else start * scale,
                             f"{end * scale:.0f}" if scale == 1.0 else end * scale, "the table", text])
    return path


def test_nymeria_round_trip_with_narrations(tmp_path: Path) -> None:
    arrays = nymeria_arrays(301)
    np.savez(tmp_path / "seq.npz", **arrays)
    rows = [(T0_US + 1e6, T0_US + 3.5e6, "I pick up a cup, with my right hand"),
            (T0_US + 4e6, T0_US + 4e6, "I look at the door"),  # a point in time
            (T0_US + 9e6, T0_US + 20e6, "I walk to the door"),  # ends past the motion: clipped to 10 s
            (T0_US + 2e6, T0_US + 3e6, ""),  # no text: skipped
            (T0_US - 9e6, T0_US - 8e6, "before the recording")]  # outside: dropped
    write_narrations(tmp_path / "atomic.csv", rows)
    motion, segments = load_nymeria(tmp_path / "seq.npz", tmp_path / "atomic.csv")
    assert (motion.fps, motion.num_frames, motion.up_axis, motion.name) == (30.0, 301, "z", "seq")
    np.testing.assert_array_equal(motion.pose[:, :3], arrays["global_orient"])
    np.testing.assert_array_equal(motion.pose[:, 3:], arrays["body_pose"][:, :63])
    np.testing.assert_array_equal(motion.trans, arrays["transl"])
    np.testing.assert_allclose(motion.betas, arrays["betas"][0])
    assert segments == [TextSegment(1.0, 3.5, "I pick up a cup, with my right hand"),
                        TextSegment(4.0, 4.0, "I look at the door"), TextSegment(9.0, 10.0, "I walk to the door")]
    # The same narrations in seconds on the same clock, and another text column.
    write_narrations(tmp_path / "seconds.csv", rows, scale=1e-6)
    seconds = load_nymeria(tmp_path / "seq.npz", tmp_path / "seconds.csv")[1]
    assert [s.text for s in seconds] == [s.text for s in segments]
    np.testing.assert_allclose([s[:2] for s in seconds], [s[:2] for s in segments], atol=1e-6)
    focus = load_nymeria(tmp_path / "seq.npz", tmp_path / "atomic.csv", "Describe my focus attention")[1]
    assert [s.text for s in focus] == ["the table"] * 4  # every row there has text; the outside one is dropped
    assert load_nymeria(tmp_path / "seq.npz")[1] == [] and load_smpl(tmp_path / "seq.npz").fps == 30.0


def test_nymeria_time_origin_near_zero_prefers_seconds(tmp_path: Path) -> None:
    arrays = nymeria_arrays(301, stamps=np.round(np.arange(301) / 30.0 * 1e6).astype(np.int64))
    np.savez(tmp_path / "seq.npz", **arrays)
    (tmp_path / "s.csv").write_text("start_time,end_time,Describe my atomic actions\n1.0,3.0,I sit down\n")  # s from 0
    assert load_nymeria(tmp_path / "seq.npz", tmp_path / "s.csv")[1] == [TextSegment(1.0, 3.0, "I sit down")]
    (tmp_path / "us.csv").write_text("start_time,end_time,Describe my atomic actions\n1000000,3000000,I sit down\n")
    assert load_nymeria(tmp_path / "seq.npz", tmp_path / "us.csv")[1] == [TextSegment(1.0, 3.0, "I sit down")]
    forced = load_nymeria(tmp_path / "seq.npz", tmp_path / "s.csv", time_unit="us")[1]
    assert forced == [TextSegment(1e-6, 3e-6, "I sit down")]
    with pytest.raises(ValueError, match="time_unit must be 'us', 's' or None"):
        load_nymeria(tmp_path / "seq.npz", tmp_path / "s.csv", time_unit="ms")


def test_nymeria_frame_rates(tmp_path: Path) -> None:
    # Jitter of a tenth of a frame: the frames are kept as they are.
    jitter = T0_US + np.round(np.arange(60) / 30 * 1e6 + np.random.default_rng(5).uniform(-3e3, 3e3, 60))
    np.savez(tmp_path / "jitter.npz", **nymeria_arrays(60, stamps=jitter.astype(np.int64)))
    motion, _ = load_nymeria(tmp_path / "jitter.npz")
    assert motion.fps == 30.0 and motion.num_frames == 60
    # A dropped frame: resampled on the timestamps, so the linear translation stays linear in time.
    arrays = nymeria_arrays(61)
    keep = np.delete(np.arange(61), 20)
    np.savez(tmp_path / "dropped.npz", **{key: value[keep] for key, value in arrays.items()})
    motion, _ = load_nymeria(tmp_path / "dropped.npz")
    assert motion.num_frames == 61
    np.testing.assert_allclose(motion.trans, arrays["transl"], atol=1e-6)  # timestamps are whole µs
    np.testing.assert_allclose(motion.pose[19:22:2], np.concatenate(
        (arrays["global_orient"], arrays["body_pose"][:, :63]), axis=1)[19:22:2], atol=1e-5)
    # A 29.97 Hz clock drifts off the 30 Hz grid and is resampled onto it.
    drift = T0_US + np.round(np.arange(301) / 29.97 * 1e6).astype(np.int64)
    np.savez(tmp_path / "ntsc.npz", **nymeria_arrays(301, stamps=drift))
    motion, _ = load_nymeria(tmp_path / "ntsc.npz")
    assert motion.fps == 30.0 and motion.num_frames == round(300 / 29.97 * 30) + 1

    stamps = T0_US + np.round(np.arange(40) / 37.0 * 1e6).astype(np.int64)
    np.savez(tmp_path / "odd.npz", **nymeria_arrays(40, stamps=stamps))
    expect_error(r"odd\.npz: unknown frame rate: the median step of field 'timestamps' is 27027\.\d µs = 37\.000 Hz",
                 load_nymeria, tmp_path / "odd.npz")
    assert load_nymeria(tmp_path / "odd.npz", fps=37.0)[0].fps == 37.0
    back = stamps.copy()
    back[10] = back[8]
    np.savez(tmp_path / "back.npz", **nymeria_arrays(40, stamps=back))
    expect_error(r"unknown frame rate: field 'timestamps' is not strictly increasing \(frame 9:", load_nymeria,
                 tmp_path / "back.npz")
    gap = T0_US + np.round(np.r_[np.arange(20), np.arange(30, 50)] / 30 * 1e6).astype(np.int64)
    np.savez(tmp_path / "gap.npz", **nymeria_arrays(40, stamps=gap))
    expect_error(r"gap of 0\.367 s between frames 19 and 20", load_nymeria, tmp_path / "gap.npz")
    with pytest.raises(SMPLFormatError, match=r"timestamps: unknown frame rate: field 'timestamps' needs shape"):
        frame_rate_from_timestamps(np.array([5]))
    assert frame_rate_from_timestamps(np.arange(10) * 4167) == 240.0


def test_nymeria_errors(tmp_path: Path) -> None:
    arrays = nymeria_arrays(30)
    for key, value, match in [
        ("body_pose", np.zeros((30, 66)),
         r"field 'body_pose' has shape \(30, 66\), expected \(N, W\) with W in \[63, 69\]"),
        ("transl", np.zeros((29, 3)), r"field 'transl' has shape \(29, 3\), expected \(N, 3\) = \(30, 3\)"),
        ("global_orient", np.full((30, 3), np.inf), r"field 'global_orient' has a non-finite value"),
        ("timestamps", np.zeros((30, 2)), r"field 'timestamps' has shape \(30, 2\) .*expected \(30,\)"),
    ]:
        np.savez(tmp_path / f"{key}.npz", **(arrays | {key: value}))
        expect_error(rf"{key}\.npz: {match}", load_nymeria, tmp_path / f"{key}.npz")
    np.savez(tmp_path / "nopose.npz", **{k: v for k, v in arrays.items() if k != "body_pose"})
    expect_error(r"nopose\.npz: missing fields \['body_pose'\] of a NymeriaPlus SMPL \.npz file", load_nymeria,
                 tmp_path / "nopose.npz")
    np.savez(tmp_path / "nostamps.npz", **{k: v for k, v in arrays.items() if k != "timestamps"})
    expect_error(r"missing field 'timestamps' \(µs\) .*pass fps=", load_nymeria, tmp_path / "nostamps.npz")
    assert load_nymeria(tmp_path / "nostamps.npz", fps=30.0)[0].num_frames == 30
    np.savez(tmp_path / "yup.npz", **(arrays | {"up_axis": np.array("y")}))
    assert load_nymeria(tmp_path / "yup.npz")[0].up_axis == "y"
    assert load_nymeria(tmp_path / "yup.npz", up_axis="z")[0].up_axis == "z"
    np.savez(tmp_path / "seq.npz", **arrays)
    expect_error(r"seq\.npz: not a readable \.npz file", load_nymeria, truncate(tmp_path / "seq.npz"))

    np.savez(tmp_path / "ok.npz", **arrays)
    (tmp_path / "cols.csv").write_text("begin,end_time,Describe my atomic actions\n1,2,x\n")
    expect_error(r"cols\.csv: missing columns \['start_time'\] of a Nymeria narration CSV", load_nymeria,
                 tmp_path / "ok.npz", tmp_path / "cols.csv")
    (tmp_path / "text.csv").write_text("start_time,end_time,Describe my atomic actions\n1,2,x\n")
    expect_error(r"missing columns \['Describe my body motion'\]", load_nymeria, tmp_path / "ok.npz",
                 tmp_path / "text.csv", "Describe my body motion")
    (tmp_path / "value.csv").write_text("start_time,end_time,Describe my atomic actions\n0.1,0.2,x\nsoon,0.5,y\n")
    expect_error(r"value\.csv: row 3 column 'start_time' is 'soon', expected a number", load_nymeria,
                 tmp_path / "ok.npz", tmp_path / "value.csv")
    (tmp_path / "order.csv").write_text("start_time,end_time,Describe my atomic actions\n0.5,0.2,x\n")
    expect_error(r"row 2: end_time 0.2 is before start_time 0.5", load_nymeria, tmp_path / "ok.npz",
                 tmp_path / "order.csv")
    (tmp_path / "far.csv").write_text("start_time,end_time,Describe my atomic actions\n5,6,x\n")
    expect_error(r"far\.csv: columns 'start_time'/'end_time' span \[5, 6\], which neither as µs nor as s overlaps",
                 load_nymeria, tmp_path / "ok.npz", tmp_path / "far.csv")
    with pytest.raises(FileNotFoundError, match="narration file not found"):
        load_nymeria(tmp_path / "ok.npz", tmp_path / "none.csv")


def test_nymeria_segments_are_5_to_10_seconds(tmp_path: Path) -> None:
    frames = 40 * 30 + 1
    motion = SMPLMotion(fps=30.0, pose=smooth_pose(frames, 30.0), trans=np.zeros((frames, 3)), name="seq",
                        source="nymeria:seq.npz")
    narrations = [TextSegment(20.0, 22.0, "short"), TextSegment(0.5, 1.0, "at the start"),
                  TextSegment(10.0, 17.0, "medium"), TextSegment(12.0, 37.0, "long"),
                  TextSegment(39.0, 40.0, "at the end"), TextSegment(50.0, 55.0, "after the motion")]
    clips = nymeria_segments(motion, narrations)
    assert [c.text for c in clips] == ["short", "at the start", "medium", "long", "long", "long", "at the end"]
    for clip in clips:
        assert 5.0 - 1 / 30 <= clip.duration <= 10.0 + 1 / 30 and clip.texts == [clip.text]
        start = round(float(clip.source.split("@")[1].split("-")[0]) * 30)
        np.testing.assert_array_equal(clip.pose, motion.pose[start:start + clip.num_frames])
    starts = [float(c.source.split("@")[1].split("-")[0]) for c in clips]
    assert starts == pytest.approx([18.5, 0.0, 10.0, 12.0, 12.0 + 25 / 3, 12.0 + 50 / 3, 35.0], abs=1 / 30)
    assert len({c.name for c in clips}) == len(clips)
    assert nymeria_segments(motion, [TextSegment(0.0, 14.0, "x")], min_s=9.0, max_s=10.0)[0].duration == 10.0
    assert nymeria_segments(SMPLMotion(fps=30.0, pose=motion.pose[:90], trans=motion.trans[:90]),
                            [TextSegment(0.0, 2.0, "x")]) == []
    with pytest.raises(ValueError, match="min_s <= max_s"):
        nymeria_segments(motion, narrations, min_s=10.0, max_s=5.0)


# ---------------------------------------------------------------------------- HumanML3D
HML_TRANS = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])  # HumanML3D's trans_matrix


def humanml3d_process(amass_joints: np.ndarray) -> np.ndarray:
    """What HumanML3D does to AMASS (Z-up) joints: y/z swap, x negated, floor at 0, frame 0 at the origin
    facing +z (raw_pose_processing.ipynb and motion_representation.ipynb)."""
    data = amass_joints @ HML_TRANS
    data[..., 0] *= -1
    data[..., 1] -= data[..., 1].min()
    data[..., [0, 2]] -= data[0, 0, [0, 2]]
    r_hip, l_hip, sdr_r, sdr_l = 2, 1, 17, 16
    across = data[0, r_hip] - data[0, l_hip] + data[0, sdr_r] - data[0, sdr_l]
    forward = np.cross([0.0, 1.0, 0.0], across)
    angle = np.arctan2(forward[0], forward[2])  # rotate about +y by -angle so forward becomes +z
    c, s = np.cos(-angle), np.sin(-angle)
    rot_y = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return data @ rot_y.T


def amass_walk(frames: int = 40) -> np.ndarray:
    """FK of a Z-up SMPL motion walking along a diagonal heading, as AMASS would hold it."""
    pose = 0.3 * smooth_pose(frames, 20.0, seed=7)
    yaw = axis_angle_to_quat(np.array([0.0, 0.0, 2.2]))
    stand = axis_angle_to_quat(np.array([np.pi / 2, 0.0, 0.0]))  # SMPL Y-up body -> Z-up
    pose[:, :3] = quat_to_axis_angle(quat_mul(yaw, stand))
    t = np.arange(frames)[:, None] / 20.0
    trans = np.hstack((0.5 * t, 0.7 * t, 0.95 + 0 * t))
    return forward_kinematics(SMPLMotion(fps=20.0, pose=pose, trans=trans, up_axis="z"))[0]


def write_humanml3d(root: Path, motion_id: str, joints: np.ndarray, lines: list[str]) -> None:
    (root / "new_joints").mkdir(parents=True, exist_ok=True)
    (root / "texts").mkdir(parents=True, exist_ok=True)
    np.save(root / "new_joints" / f"{motion_id}.npy", joints.astype(np.float32))
    (root / "texts" / f"{motion_id}.txt").write_text("\n".join(lines) + "\n")


CAPTIONS = [
    "a person walks forward.#a/DET person/NOUN walk/VERB forward/ADV#0.0#0.0",
    "someone strides ahead, then stops#someone/PRON stride/VERB ahead/ADV then/ADV stop/VERB#0.0#0.0",
    "a person takes a step#a/DET person/NOUN take/VERB a/DET step/NOUN#0.5#1.5",
    "walking#walk/VERB#nan#nan",
]


def test_humanml3d_round_trip_and_world_frame(tmp_path: Path) -> None:
    source = amass_walk()
    write_humanml3d(tmp_path, "000001", humanml3d_process(source), CAPTIONS)
    motion = load_humanml3d(tmp_path, "000001")
    assert isinstance(motion, JointMotion) and motion.fps == 20.0 and motion.joints.shape == (40, 22, 3)
    assert motion.name == "000001" and motion.text == "a person walks forward."
    assert motion.texts == ["a person walks forward.", "someone strides ahead, then stops", "walking"]
    p = motion.joints[0]
    assert motion.joints[..., 2].min() == pytest.approx(0.0, abs=1e-6)  # floor at z = 0
    assert p[J("head"), 2] > p[J("pelvis"), 2] + 0.4
    across = p[J("right_hip")] - p[J("left_hip")] + p[J("right_shoulder")] - p[J("left_shoulder")]
    forward = np.cross([0.0, 0.0, 1.0], across)
    np.testing.assert_allclose(forward / np.linalg.norm(forward), [1.0, 0.0, 0.0], atol=1e-5)  # faces +x
    assert p[J("left_hip"), 1] > p[J("right_hip"), 1]  # left at +y
    # Up to a rotation and a shift, the loaded joints are the AMASS ones: no mirror image.
    a = (source - source.mean(axis=(0, 1))).reshape(-1, 3)
    b = (motion.joints - motion.joints.mean(axis=(0, 1))).reshape(-1, 3)
    u, _, vt = np.linalg.svd(a.T @ b)
    rotation = (u @ vt).T
    assert np.linalg.det(rotation) > 0.999
    np.testing.assert_allclose(a @ rotation.T, b, atol=1e-5)
    np.testing.assert_allclose(world_to_humanml3d(humanml3d_to_world(source)), source, atol=1e-12)


def test_humanml3d_captions_and_spans(tmp_path: Path) -> None:
    write_humanml3d(tmp_path, "000002", humanml3d_process(amass_walk()), CAPTIONS)
    captions = load_humanml3d_captions(tmp_path / "texts" / "000002.txt")
    assert captions[0] == Caption("a person walks forward.", ("a/DET", "person/NOUN", "walk/VERB", "forward/ADV"))
    assert (captions[2].start_s, captions[2].end_s, captions[2].whole_clip) == (0.5, 1.5, False)
    assert captions[3].whole_clip  # nan#nan is the whole clip, as in HumanML3D's loader
    motion = load_humanml3d(tmp_path, "000002")
    part = humanml3d_caption_clip(motion, captions[2])
    assert part.num_frames == 20 and part.text == "a person takes a step" and part.texts == [part.text]
    np.testing.assert_array_equal(part.joints, motion.joints[10:30])
    assert humanml3d_caption_clip(motion, captions[1]).num_frames == 40
    with pytest.raises(SMPLFormatError, match="holds 0 frames"):
        humanml3d_caption_clip(motion, Caption("late", (), 5.0, 6.0))


def test_humanml3d_splits(tmp_path: Path) -> None:
    joints = humanml3d_process(amass_walk())
    for motion_id in ("000003", "000001", "M000001"):
        write_humanml3d(tmp_path, motion_id, joints, CAPTIONS[:1])
    (tmp_path / "train.txt").write_text("000001\nM000001\n\n")
    (tmp_path / "test.txt").write_text("000003\n")
    assert [m.name for m in iter_humanml3d(tmp_path)] == ["000001", "000003", "M000001"]
    assert [m.name for m in iter_humanml3d(tmp_path, "train")] == ["000001", "M000001"]
    assert [m.name for m in iter_humanml3d(tmp_path, "test.txt")] == ["000003"]
    assert [m.name for m in iter_humanml3d(tmp_path, tmp_path / "train.txt")] == ["000001", "M000001"]
    with pytest.raises(FileNotFoundError, match="HumanML3D split file not found"):
        list(iter_humanml3d(tmp_path, "val"))


def test_humanml3d_errors(tmp_path: Path) -> None:
    joints = humanml3d_process(amass_walk())
    for line, match in [
        ("a person walks forward", r"line 2 is 'a person walks forward', expected 'caption#word/POS"),
        ("a person walks#a/DET#0.0", r"line 2 is .*expected 'caption#word/POS word/POS \.\.\.#start#end'"),
        ("a person walks#a/DET#soon#1.0", r"line 2: start is 'soon', expected seconds"),
        ("a person walks#a/DET#2.0#1.0", r"line 2: span 2.0#1.0 is not 0 <= start <= end"),
    ]:
        write_humanml3d(tmp_path, "bad", joints, [CAPTIONS[0], line])
        expect_error(rf"bad\.txt: {match}", load_humanml3d, tmp_path, "bad")
    write_humanml3d(tmp_path, "ok", joints, CAPTIONS)
    np.save(tmp_path / "new_joints" / "ok.npy", joints[:, :21])
    expect_error(r"ok\.npy: joint array has shape \(40, 21, 3\), expected \(T, 22, 3\)", load_humanml3d, tmp_path, "ok")
    nan = joints.copy()
    nan[5, 3, 1] = np.nan
    np.save(tmp_path / "new_joints" / "ok.npy", nan)
    expect_error(r"ok\.npy: joint array has a non-finite value \(NaN or inf\) at index \(5, 3, 1\)", load_humanml3d,
                 tmp_path, "ok")
    np.save(tmp_path / "new_joints" / "ok.npy", joints)
    truncate(tmp_path / "new_joints" / "ok.npy")
    expect_error(r"ok\.npy: not a readable \.npy joint array", load_humanml3d, tmp_path, "ok")
    np.save(tmp_path / "new_joints" / "notext.npy", joints)
    with pytest.raises(FileNotFoundError, match="HumanML3D text file not found: .*notext.txt"):
        load_humanml3d(tmp_path, "notext")
    with pytest.raises(FileNotFoundError, match="HumanML3D joint file not found"):
        load_humanml3d(tmp_path, "nothing")


# ---------------------------------------------------------------------------- frame rate
def test_resample_smpl_slerps_rotations_and_lerps_translation(motion: SMPLMotion) -> None:
    assert resample_smpl(motion, 30.0) is motion
    up = resample_smpl(motion, 60.0)
    assert up.fps == 60.0 and up.num_frames == 61 and up.duration == pytest.approx(motion.duration)
    np.testing.assert_allclose(up.pose[::2], motion.pose, atol=1e-9)  # shared frames kept
    np.testing.assert_allclose(up.trans[1::2], 0.5 * (motion.trans[:-1] + motion.trans[1:]), atol=1e-12)
    q = axis_angle_to_quat(up.pose.reshape(-1, 22, 3))
    q0 = axis_angle_to_quat(motion.pose.reshape(-1, 22, 3))
    # Each in-between rotation lies halfway (by angle) between its two neighbours.
    np.testing.assert_allclose(quat_angle_error(q[1::2], q0[:-1]), quat_angle_error(q[1::2], q0[1:]), atol=1e-9)
    back = resample_smpl(up, 30.0)
    np.testing.assert_allclose(back.pose, motion.pose, atol=1e-9)
    assert back.text == motion.text and back.texts == motion.texts
    np.testing.assert_array_equal(back.betas, motion.betas)

    # One joint turning at a constant rate about a fixed axis: slerp is exact.
    spin = np.zeros((11, 66))
    spin[:, 3 * J("left_elbow"):3 * J("left_elbow") + 3] = np.outer(np.linspace(0.0, 2.0, 11), [0.0, 0.6, 0.8])
    down = resample_smpl(SMPLMotion(fps=10.0, pose=spin, trans=np.zeros((11, 3))), 25.0)
    angles = np.linalg.norm(down.pose[:, 3 * J("left_elbow"):3 * J("left_elbow") + 3], axis=-1)
    np.testing.assert_allclose(angles, np.linspace(0.0, 2.0, 26), atol=1e-9)
    matrices = quat_to_matrix(axis_angle_to_quat(down.pose[:, :3]))
    np.testing.assert_allclose(matrices, np.broadcast_to(np.eye(3), matrices.shape), atol=1e-12)
    with pytest.raises(ValueError, match="fps must be a positive number"):
        resample_smpl(motion, 0.0)


def test_resample_joints_lerps() -> None:
    t = np.arange(21) / 20.0
    joints = np.broadcast_to((np.stack((t, 2 * t, 0 * t + 1), axis=-1))[:, None], (21, 22, 3))
    motion = JointMotion(fps=20.0, joints=joints, text="x", name="lin")
    assert resample_joints(motion, 20.0) is motion
    fast = resample_joints(motion, 50.0)
    t50 = np.arange(51) / 50.0
    assert fast.num_frames == 51 and fast.text == "x"
    np.testing.assert_allclose(fast.joints[:, 5], np.stack((t50, 2 * t50, 0 * t50 + 1), axis=-1), atol=1e-12)
    with pytest.raises(ValueError, match="fps must be a positive number"):
        resample_joints(motion, float("nan"))


def test_load_smpl_rejects_unknown_files(tmp_path: Path) -> None:
    np.savez(tmp_path / "other.npz", joints=np.zeros((3, 22, 3)))
    expect_error(r"other\.npz: not a known SMPL motion file", load_smpl, tmp_path / "other.npz")
    assert formats.SMPL_FORMAT == "zerowbc-smpl"
