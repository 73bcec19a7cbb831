"""Joint-position inputs: every container and skeleton gives back the same 22 Z-up SMPL joints, and bad
files fail with one-line errors that name the file and the field."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from generation.data import procedural, scene
from generation.smpl import joint_positions as jp
from generation.smpl import name_maps as nm
from generation.smpl import skeleton
from generation.smpl.motion import Y_UP_TO_Z_UP, JointMotion, SMPLFormatError

FPS = 30.0


@pytest.fixture(scope="module")
def joints() -> np.ndarray:
    """(20, 22, 3) Z-up metres: the first frames of a procedural wave, heading not along an axis."""
    rng = np.random.default_rng(3)
    motion = procedural.generate(scene.sample_scene("wave", rng), rng, fps=FPS)
    return JointMotion.from_smpl(motion).joints[:20]


def renamed(joints: np.ndarray, skel: str) -> tuple[np.ndarray, list[str]]:
    """The SMPL joints under a built-in skeleton's names, with that skeleton's ignored joints appended."""
    mapping = nm.load_name_map(skel)
    names = [next(iter(mapping[name])) for name in skeleton.JOINT_NAMES]
    extra = list(nm.SKELETONS[skel])
    rng = np.random.default_rng(0)
    wrists = joints[:, [skeleton.index("left_wrist"), skeleton.index("right_wrist")]]
    # Ignored joints: hands near the wrists; Xsens's Pelvis segment origin is the hip centres' midpoint.
    extras = np.repeat(wrists, [len(extra) // 2, len(extra) - len(extra) // 2], axis=1) + 0.05 * rng.random(
        (len(joints), len(extra), 3))
    if skel == "xsens_mvn":
        extras[:, 0] = joints[:, [skeleton.index("left_hip"), skeleton.index("right_hip")]].mean(axis=1)
    return np.concatenate((joints, extras), axis=1), names + extra


def y_up(positions: np.ndarray) -> np.ndarray:
    """Z-up world positions in the right-handed Y-up frame (the inverse of Y_UP_TO_Z_UP)."""
    return positions @ Y_UP_TO_Z_UP


def write_npy(path, positions, **meta) -> None:
    np.save(path, positions)
    path.with_suffix(".json").write_text(json.dumps(meta))


def write_csv(path, positions, names, lead=(), axis_sep="_") -> None:
    header = [*(name for name, _ in lead), *(f"{n}{axis_sep}{a}" for n in names for a in "xyz")]
    table = np.concatenate([np.asarray(column, dtype=float)[:, None] for _, column in lead]
                           + [positions.reshape(len(positions), -1)], axis=1)
    np.savetxt(path, table, delimiter=",", header=",".join(header), comments="", fmt="%.12g")


# ---------------------------------------------------------------------------- round trips
def test_npz_smpl22_z_up_metres(tmp_path, joints):
    path = jp.save_joint_positions(tmp_path / "wave.npz", joints, skeleton.JOINT_NAMES, FPS, text="wave hello")
    motion = jp.load_joint_positions(path)
    np.testing.assert_allclose(motion.joints, joints, atol=1e-6)
    assert (motion.fps, motion.text, motion.texts, motion.name) == (FPS, "wave hello", ["wave hello"], "wave")
    assert motion.source == f"joints:smpl22:{path}"


def test_npy_sidecar_smplh52_y_up_centimetres(tmp_path, joints):
    positions, names = renamed(joints, "smplh52")
    assert positions.shape[1] == 52
    write_npy(tmp_path / "h.npy", 100.0 * y_up(positions), joint_names=names, fps=FPS, up_axis="y", units="cm")
    motion = jp.load_joint_positions(tmp_path / "h.npy")
    np.testing.assert_allclose(motion.joints, joints, atol=1e-6)
    assert motion.source.startswith("joints:smplh52:") and motion.text == ""


def test_csv_mixamo_with_namespace_time_column_and_arguments(tmp_path, joints):
    positions, names = renamed(joints, "mixamo")
    names = [f"mixamorig:{n}" for n in names]
    times = np.arange(len(joints)) / FPS
    write_csv(tmp_path / "m.csv", 1000.0 * y_up(positions), names, lead=[("frame", np.arange(len(joints))),
                                                                          ("time", times)])
    motion = jp.load_joint_positions(tmp_path / "m.csv", up_axis="y", units="mm")
    np.testing.assert_allclose(motion.joints, joints, atol=1e-6)
    assert motion.fps == FPS and motion.source.startswith("joints:mixamo:")


def test_csv_xsens_with_sidecar(tmp_path, joints):
    positions, names = renamed(joints, "xsens_mvn")
    write_csv(tmp_path / "x.csv", positions, names, axis_sep=".")
    (tmp_path / "x.json").write_text(json.dumps({"fps": 60, "up_axis": "z", "units": "m", "text": "a wave"}))
    motion = jp.load_joint_positions(tmp_path / "x.csv")
    np.testing.assert_allclose(motion.joints, joints, atol=1e-6)
    assert motion.fps == 60.0 and motion.text == "a wave" and motion.source.startswith("joints:xsens_mvn:")


def test_custom_json_map_with_a_blended_joint(tmp_path, joints):
    """A skeleton without spine2 but with a "Chest" point: spine2 is the midpoint of spine1 and Chest."""
    names = [f"J{name}" for name in skeleton.JOINT_NAMES]
    positions = joints.copy()
    s1, s2 = skeleton.index("spine1"), skeleton.index("spine2")
    positions[:, s2] = 2.0 * joints[:, s2] - joints[:, s1]
    names[s2] = "Chest"
    mapping = {name: f"J{name}" for name in skeleton.JOINT_NAMES}
    mapping["spine2"] = {"Jspine1": 0.5, "Chest": 0.5}
    (tmp_path / "map.json").write_text(json.dumps(mapping))
    jp.save_joint_positions(tmp_path / "c.npz", positions, names, FPS)
    with pytest.raises(SMPLFormatError, match="match no built-in skeleton"):
        jp.load_joint_positions(tmp_path / "c.npz")
    for name_map in (tmp_path / "map.json", mapping):
        motion = jp.load_joint_positions(tmp_path / "c.npz", name_map=name_map)
        np.testing.assert_allclose(motion.joints, joints, atol=1e-6)
        assert motion.source.startswith("joints:custom:")


def test_builtin_maps_are_complete_and_detected(joints):
    for skel in nm.SKELETONS:
        mapping = nm.load_name_map(skel)
        assert set(mapping) == set(skeleton.JOINT_NAMES)
        assert nm.detect_skeleton(renamed(joints, skel)[1]) == skel
    assert nm.MAPS_DIR.is_dir()  # shipped as package data (setup.cfg [options.package_data])


def test_fps_argument_fills_a_gap_and_must_agree(tmp_path, joints):
    write_npy(tmp_path / "a.npy", joints, joint_names=list(skeleton.JOINT_NAMES), up_axis="z", units="m")
    with pytest.raises(SMPLFormatError, match=r"field 'fps' is missing; pass fps= \(retarget CLI: --input-fps\)"):
        jp.load_joint_positions(tmp_path / "a.npy")
    assert jp.load_joint_positions(tmp_path / "a.npy", fps=24).fps == 24.0
    path = jp.save_joint_positions(tmp_path / "b.npz", joints, skeleton.JOINT_NAMES, FPS)
    assert jp.load_joint_positions(path, fps=FPS, up_axis="z", units="m").fps == FPS  # agreeing is fine
    for kwargs, field in (({"fps": 25}, "fps"), ({"units": "cm"}, "units"), ({"up_axis": "y"}, "up_axis")):
        with pytest.raises(SMPLFormatError, match=f"field '{field}' is .* but .* was passed"):
            jp.load_joint_positions(path, **kwargs)
    with pytest.raises(ValueError, match="units must be one of"):
        jp.load_joint_positions(path, units="inch")


# ---------------------------------------------------------------------------- errors
def _npz(path, joints, names=skeleton.JOINT_NAMES, **overrides):
    fields = {"positions": joints, "joint_names": np.array(list(names)), "fps": np.array(FPS),
              "up_axis": np.array("z"), "units": np.array("m")}
    fields.update(overrides)
    np.savez(path, **fields)
    return path


def _mirrored(j):
    return j * np.array([1.0, -1.0, 1.0])


BAD_NPZ = {
    "2-d positions": (lambda j: {"positions": j[:, :, 0]}, r"field 'positions' has shape \(20, 22\), expected"),
    "one frame": (lambda j: {"positions": j[:1]}, "at least 2 frames, found T=1"),
    "NaN": (lambda j: {"positions": np.where(np.arange(3) == 1, np.nan, j)}, r"non-finite value .* index \(0, 0, 1\)"),
    "strings": (lambda j: {"positions": j.astype(str)}, "field 'positions' has dtype"),
    "unknown units": (lambda j: {"units": np.array("inch")}, r"field 'units' is 'inch', expected one of \['m'"),
    "unknown up axis": (lambda j: {"up_axis": np.array("x")}, "field 'up_axis' is 'x'"),
    "fps too high": (lambda j: {"fps": np.array(5000.0)}, "field 'fps' is 5000, expected 1-1000 Hz"),
    "fps zero": (lambda j: {"fps": np.array(0.0)}, "field 'fps' is 0, expected 1-1000 Hz"),
    "fps text": (lambda j: {"fps": np.array("fast")}, "field 'fps' is 'fast', expected a number"),
    "mm as m": (lambda j: {"positions": 1000.0 * j}, r"pelvis-to-head distance is 5.*units='mm' it would be 0\.5"),
    "name count": (lambda j: {"joint_names": np.array(skeleton.JOINT_NAMES[:-1])}, "22 joints but 'joint_names' has 21"),
    "repeated name": (lambda j: {"joint_names": np.array(("Pelvis",) + skeleton.JOINT_NAMES[1:] + ("pelvis",)),
                                 "positions": np.concatenate((j, j[:, :1]), axis=1)}, r"repeats \['Pelvis', 'pelvis'\]"),
    "pickled names": (lambda j: {"joint_names": np.array(list(skeleton.JOINT_NAMES), dtype=object)},
                      "field 'joint_names' holds pickled Python objects"),
    "mirrored": (lambda j: {"positions": _mirrored(j)}, "the body is mirrored"),
}


@pytest.mark.parametrize("case", list(BAD_NPZ))
def test_bad_npz_files_raise_one_line_errors(tmp_path, joints, case):
    make, message = BAD_NPZ[case]
    path = _npz(tmp_path / "bad.npz", joints, **make(joints))
    with pytest.raises(SMPLFormatError, match=message) as error:
        jp.load_joint_positions(path)
    assert str(error.value).startswith(f"{path}: ") and "\n" not in str(error.value)


def test_bad_companions_and_containers(tmp_path, joints):
    cases = []
    np.save(tmp_path / "lonely.npy", joints)
    cases.append((tmp_path / "lonely.npy", "needs a sidecar lonely.json"))
    write_npy(tmp_path / "typo.npy", joints, joint_names=list(skeleton.JOINT_NAMES), fps=FPS, upaxis="z")
    cases.append((tmp_path / "typo.npy", r"unexpected \['upaxis'\]"))
    (tmp_path / "hdr.csv").write_text("time,pelvis_x,pelvis_y\n0,1,2\n")
    cases.append((tmp_path / "hdr.csv", "triples"))
    names = list(skeleton.JOINT_NAMES)
    write_csv(tmp_path / "gap.csv", joints, names, lead=[("time", np.r_[np.arange(10), np.arange(11, 21)] / FPS)])
    cases.append((tmp_path / "gap.csv", "column 'time' is not uniform"))
    write_csv(tmp_path / "rate.csv", joints, names, lead=[("time", np.arange(20) / FPS)])
    (tmp_path / "rate.json").write_text(json.dumps({"fps": 25, "up_axis": "z", "units": "m"}))
    cases.append((tmp_path / "rate.csv", "column 'time' gives 30 fps, the sidecar says fps=25"))
    write_csv(tmp_path / "cell.csv", joints, names)
    (tmp_path / "cell.csv").write_text((tmp_path / "cell.csv").read_text() + "1,2\n")  # a short row
    cases.append((tmp_path / "cell.csv", "not a numeric CSV table of 66 columns"))
    (tmp_path / "broken.npz").write_bytes(b"PK\x03\x04 not a zip")
    cases.append((tmp_path / "broken.npz", "not a readable .npz"))
    unknown = _npz(tmp_path / "unknown.npz", joints, names=[f"bone{i}" for i in range(22)])
    cases.append((unknown, r"match no built-in skeleton .*lacks \["))
    for path, message in cases:
        with pytest.raises(SMPLFormatError, match=message) as error:
            jp.load_joint_positions(path, up_axis="z", units="m")
        assert "\n" not in str(error.value) and str(tmp_path / path.stem) in str(error.value), path


def test_sizes_are_checked_before_any_data_is_read(tmp_path, joints):
    header = {"descr": "<f8", "fortran_order": False, "shape": (10**9, 22, 3)}  # 528 GB claimed, none there
    with open(tmp_path / "huge.npy", "wb") as handle:
        np.lib.format.write_array_header_1_0(handle, header)
    (tmp_path / "huge.json").write_text(json.dumps({"joint_names": list(skeleton.JOINT_NAMES), "fps": FPS}))
    with pytest.raises(SMPLFormatError, match="holds 1000000000 x 22 points, more than max_points=10000000"):
        jp.load_joint_positions(tmp_path / "huge.npy")
    with zipfile.ZipFile(tmp_path / "huge.npz", "w") as archive:
        with archive.open("positions.npy", "w") as member:
            np.lib.format.write_array_header_1_0(member, header)
        with archive.open("joint_names.npy", "w") as member:
            np.lib.format.write_array(member, np.array(skeleton.JOINT_NAMES))
    with pytest.raises(SMPLFormatError, match="more than max_points"):
        jp.load_joint_positions(tmp_path / "huge.npz")
    path = jp.save_joint_positions(tmp_path / "ok.npz", joints, skeleton.JOINT_NAMES, FPS)
    with pytest.raises(SMPLFormatError, match="max_points=100; split"):
        jp.load_joint_positions(path, max_points=100)
    write_csv(tmp_path / "long.csv", joints, list(skeleton.JOINT_NAMES))
    with pytest.raises(SMPLFormatError, match="more than 4 rows of 22 joints"):
        jp.load_joint_positions(tmp_path / "long.csv", fps=FPS, up_axis="z", units="m", max_points=100)


def test_bad_name_maps(tmp_path):
    good = {name: name for name in skeleton.JOINT_NAMES}
    cases = {
        "weights": ({**good, "spine2": {"spine1": 0.5, "spine3": 0.6}}, "the weights of 'spine2' sum to 1.1, not 1"),
        "missing": ({k: v for k, v in good.items() if k != "head"}, r"no entry for the SMPL joints \['head'\]"),
        "unknown": ({**good, "tail": "tail"}, "key 'tail' is not an SMPL joint"),
        "type": ({**good, "neck": 3}, "'neck' is 3, expected a joint name"),
        "not an object": (["pelvis"], "expected an object"),
    }
    for case, (mapping, message) in cases.items():
        (tmp_path / f"{case}.json").write_text(json.dumps(mapping))
        with pytest.raises(SMPLFormatError, match=message):
            nm.load_name_map(tmp_path / f"{case}.json")
    (tmp_path / "map.yaml").write_text("pelvis: Hips\n")
    with pytest.raises(ValueError, match="name maps are JSON files"):
        nm.load_name_map(tmp_path / "map.yaml")
    with pytest.raises(FileNotFoundError, match="built-in"):
        nm.load_name_map("no_such_skeleton")


def test_auto_detection_of_joint_files(tmp_path, joints):
    jp.save_joint_positions(tmp_path / "a.npz", joints, skeleton.JOINT_NAMES, FPS)
    np.savez(tmp_path / "smpl.npz", poses=np.zeros((2, 156)))
    write_npy(tmp_path / "b.npy", joints, joint_names=list(skeleton.JOINT_NAMES))
    np.save(tmp_path / "c.npy", joints)
    write_csv(tmp_path / "d.csv", joints, list(skeleton.JOINT_NAMES))
    (tmp_path / "narration.csv").write_text("start_time,end_time,text\n0,1,walk\n")
    found = {p.name for p in tmp_path.iterdir() if jp.is_joint_positions_file(p)}
    assert found == {"a.npz", "b.npy", "d.csv"}
