"""Readers and writers for the G1 motion formats of the field, each read into a :class:`MotionClip`.

=====================  ======================================================================
format                 layout
=====================  ======================================================================
ZeroWBC ``.npz``       :mod:`zerowbc_envs.motion.clip` (has a ``format_version`` key)
BeyondMimic / mjlab    ``.npz``: ``fps``, ``joint_pos (T,29)``, ``joint_vel``, ``body_pos_w (T,Nb,3)``,
                       ``body_quat_w (T,Nb,4)`` wxyz, ``body_lin_vel_w``, ``body_ang_vel_w``; bodies
                       unnamed with the root (pelvis) first; optional ``joint_names`` /
                       ``body_names``. Unnamed joints are in Unitree/MuJoCo order (mjlab) or Isaac
                       Lab order (BeyondMimic), told apart by forward kinematics against
                       ``body_pos_w`` (:mod:`~zerowbc_envs.motion.joint_order`)
full-qpos ``.npz``     the same keys with ``joint_pos (T,36)`` MuJoCo's whole qpos (root xyz, root
                       quaternion wxyz, 29 joints) and ``joint_vel (T,35)`` the whole qvel; the root
                       comes from qpos, body arrays are optional
Unitree CSV            ``.csv``, no header, one row per frame (30 fps unless told): root xyz,
                       root quaternion **xyzw** (``quat_order="wxyz"`` for scalar-first files),
                       29 joint angles in Unitree's order
GMR pickle             ``.pkl``: dict with ``fps``, ``root_pos (T,3)``, ``root_rot (T,4)`` xyzw,
                       ``dof_pos (T,29)``, ``local_body_pos (T,Nb,3)`` (pelvis frame, may be None),
                       ``link_body_list`` (Nb names, may be None)
=====================  ======================================================================

Readers take only joint angles and the root trajectory from a file and rebuild
everything else with :func:`clip_from_joint_angles`, so body quantities always
come from this project's G1 and no other simulator's body order can leak in.
Stored velocities are recomputed the same way. Errors are
:class:`MotionFormatError` naming the file, the field (or CSV row and column) and
the expected shape. Writers produce files in the real layouts (the tests use
them) and write atomically. GMR pickles are read with an unpickler that only
builds numpy arrays, so a pickle cannot run code.
"""

from __future__ import annotations

import io
import os
import pickle
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from zerowbc_envs.motion.clip import FPS_RANGE, N_JOINTS, MotionClip, MotionFormatError, clip_name, reorder_joints
from zerowbc_envs.motion.joint_order import (
    BODY_ORDERS,
    JOINT_ORDERS,
    MATCH_TOLERANCE_M,
    check_order_name,
    detect_joint_order,
    to_unitree_order,
)
from zerowbc_envs.motion.kinematics import (
    QUAT_NORM_TOL,
    body_ids,
    check_unit_quats,
    clip_body_states,
    clip_from_joint_angles,
    default_model,
)
from zerowbc_envs.robots.g1 import ROOT_BODY
from zerowbc_envs.robots.g1_data import JOINT_NAMES, LEGACY_JOINT_NAMES
from zerowbc_envs.utils.arrays import checked_array
from zerowbc_envs.utils.atomic import atomic_write
from zerowbc_envs.utils.npz import NpzSizeError, load_npz
from zerowbc_envs.utils.rotations import (
    projected_gravity,
    quat_normalize,
    quat_rotate_inverse,
    quat_wxyz_to_xyzw,
    quat_xyzw_to_wxyz,
)

SUPPORTED_SUFFIXES: tuple[str, ...] = (".npz", ".csv", ".pkl", ".pickle")
UNITREE_CSV_FPS = 30.0
# Column names of a Unitree CSV row (the file itself has no header).
CSV_COLUMNS: tuple[str, ...] = (
    "root_x", "root_y", "root_z", "root_qx", "root_qy", "root_qz", "root_qw", *JOINT_NAMES,
)
_CSV_ROOT_POS = slice(0, 3)
_CSV_ROOT_QUAT = slice(3, 7)
CSV_QUAT_ORDERS = ("xyzw", "wxyz")
# Pelvis up-axis z below this (60 deg from vertical) counts as not upright.
UPRIGHT_MIN_Z = 0.5
_CSV_JOINTS = slice(7, 7 + N_JOINTS)
_CSV_LAYOUT = "root xyz, root quaternion xyzw, 29 joint angles"
_BEYONDMIMIC_REQUIRED = ("fps", "joint_pos")
_GMR_REQUIRED = ("fps", "root_pos", "root_rot", "dof_pos")
# A GMR motion is a few arrays: bounds that no real file reaches and a hostile one cannot pass.
GMR_MAX_BYTES = 1 << 30
GMR_MAX_NUMBERS = 200_000_000
GMR_MAX_DEPTH = 8


# ---------------------------------------------------------------------------- checks
def _fail(path: Path, message: str) -> MotionFormatError:
    return MotionFormatError(f"{path}: {message}")


def _shaped(value: Any, spec: tuple[int | str, ...], path: Path, key: str, dims: dict[str, int]) -> np.ndarray:
    """``value`` as a finite float array of shape ``spec``; named dims ("T") must agree across fields."""
    return checked_array(value, spec, str(path), key, dims, MotionFormatError)


def _require(arrays: Mapping[str, Any], keys: tuple[str, ...], path: Path, what: str) -> None:
    missing = [key for key in keys if key not in arrays]
    if missing:
        raise _fail(path, f"missing fields {missing} of a {what} file (found {sorted(arrays)})")


def _fps(value: Any, path: Path, key: str = "fps") -> float:
    array = np.asarray(value).reshape(-1)
    if array.size != 1 or not np.issubdtype(array.dtype, np.number):
        raise _fail(path, f"field {key!r} must be one number (shape () or (1,)), got {np.asarray(value)!r}")
    fps = float(array[0])
    if not FPS_RANGE[0] <= fps <= FPS_RANGE[1]:
        raise _fail(path, f"field {key!r} must be a frame rate of {FPS_RANGE[0]:g}-{FPS_RANGE[1]:g} Hz, got {fps}")
    return fps


def _frames(dims: dict[str, int], path: Path) -> None:
    if dims.get("T", 0) < 2:
        raise _fail(path, f"a clip needs at least 2 frames, found T={dims.get('T', 0)}")


def canonical_joint_names(names: Any) -> list[str]:
    """Joint names as str, with the old G1 names (``left_elbow_pitch_joint`` ...) mapped to current ones."""
    return [LEGACY_JOINT_NAMES.get(str(name), str(name)) for name in np.asarray(names).reshape(-1)]


def _build(path: Path, fmt: str, fps: float, joint_pos: np.ndarray, root_pos: np.ndarray,
           root_quat: np.ndarray) -> MotionClip:
    # Named by the full path while it is checked, so any error names the file; then by its stem.
    clip = clip_from_joint_angles(fps, joint_pos, root_pos, root_quat, name=str(path), source=f"{fmt}:{path}")
    clip.name = clip_name(path)
    return clip


# ---------------------------------------------------------------------------- io helpers
def _read_npz(path: Path) -> dict[str, np.ndarray]:
    try:
        return load_npz(path)
    except NpzSizeError as error:
        raise _fail(path, str(error)) from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as error:
        raise _fail(path, f"not a readable .npz motion file ({error})") from None


def _existing(path: str | os.PathLike) -> Path:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"motion file not found: {path}")
    return path


def robot_body_names(model: mujoco.MjModel) -> tuple[str, ...]:
    """Every body of the robot tree in MuJoCo's (depth-first) order, the pelvis first."""
    root = int(body_ids(model, (ROOT_BODY,))[0])
    return tuple(model.body(i).name for i in range(model.nbody) if model.body_rootid[i] == root)


# ---------------------------------------------------------------------------- BeyondMimic / mjlab
def load_beyondmimic_npz(path: str | os.PathLike, joint_order: str | None = None) -> MotionClip:
    """A BeyondMimic / mjlab motion ``.npz`` (also its full-``qpos`` variant).

    The joint order comes from ``joint_names`` when the file has them; otherwise from the stored
    body positions (:func:`~zerowbc_envs.motion.joint_order.detect_joint_order`); otherwise
    ``joint_order`` ("unitree" or "isaaclab") must be given. An explicit ``joint_order`` that the
    body positions contradict is an error.
    """
    path = _existing(path)
    return _beyondmimic_from_arrays(_read_npz(path), path, joint_order)


def _joint_columns(arrays: dict[str, np.ndarray], path: Path, dims: dict[str, int]
                   ) -> tuple[np.ndarray, list[str] | None, np.ndarray | None]:
    """(joint angles (T, n), their names or None, full root qpos (T, 7) or None) of ``joint_pos``.

    ``joint_pos`` is either the joint angles or MuJoCo's whole ``qpos`` (root xyz, root quaternion
    wxyz, then the joints); ``joint_names`` may list the free joint too.
    """
    names = canonical_joint_names(arrays["joint_names"]) if "joint_names" in arrays else None
    hinges = None if names is None else [n for n in names if n in JOINT_NAMES]
    raw = _shaped(arrays["joint_pos"], ("T", "J"), path, "joint_pos", dims)
    width = raw.shape[1]
    n = N_JOINTS if names is None else len(names)
    full = n + 7 if names is None else len(hinges) + 7
    if width == n:
        joint_pos, root_qpos = raw, None
    elif width == full and (names is None or len(names) - len(hinges) <= 1):
        joint_pos, root_qpos, names = raw[:, 7:], raw[:, :7], hinges
        check_unit_quats(root_qpos[:, 3:], "joint_pos[:, 3:7] (root quaternion wxyz)", str(path))
    else:
        raise _fail(path, f"field 'joint_pos' has shape {raw.shape}, expected (T, {n}) joint angles or "
                          f"(T, {full}) full qpos (root xyz, root quaternion wxyz, {full - 7} joints)")
    if "joint_vel" in arrays:
        _shaped(arrays["joint_vel"], ("T", width if root_qpos is None else width - 1), path, "joint_vel", dims)
    return joint_pos, names, root_qpos


def _beyondmimic_from_arrays(arrays: dict[str, np.ndarray], path: Path, joint_order: str | None = None) -> MotionClip:
    _require(arrays, _BEYONDMIMIC_REQUIRED, path, "BeyondMimic/mjlab .npz")
    fps = _fps(arrays["fps"], path)
    dims: dict[str, int] = {}
    joint_pos, joint_names, root_qpos = _joint_columns(arrays, path, dims)
    _frames(dims, path)
    if root_qpos is None:
        _require(arrays, ("body_pos_w", "body_quat_w"), path, "BeyondMimic/mjlab .npz (joint angles only)")
    body_pos = body_names = None
    if "body_pos_w" in arrays:
        body_pos = _shaped(arrays["body_pos_w"], ("T", "Nb", 3), path, "body_pos_w", dims)
    if "body_names" in arrays:
        body_names = [str(n) for n in np.asarray(arrays["body_names"]).reshape(-1)]
        if body_pos is not None and (len(body_names) != dims["Nb"] or ROOT_BODY not in body_names):
            raise _fail(path, f"field 'body_names' must name the {dims['Nb']} bodies of 'body_pos_w' "
                              f"including {ROOT_BODY!r}, got {body_names}")
    if root_qpos is not None:
        root_pos, root_quat = root_qpos[:, :3], root_qpos[:, 3:]
    else:
        body_quat = _shaped(arrays["body_quat_w"], ("T", "Nb", 4), path, "body_quat_w", dims)
        check_unit_quats(body_quat, "body_quat_w", str(path))
        root = 0 if body_names is None else body_names.index(ROOT_BODY)
        root_pos, root_quat = body_pos[:, root], body_quat[:, root]
    if joint_names is not None:
        try:
            joint_pos = reorder_joints(joint_pos, joint_names)
        except MotionFormatError as error:
            raise _fail(path, f"field 'joint_names': {error}") from None
    else:
        joint_pos = to_unitree_order(joint_pos, _joint_order(path, joint_pos, root_pos, root_quat, body_pos,
                                                            body_names, joint_order))
    return _build(path, "beyondmimic", fps, joint_pos, root_pos, root_quat)


def _joint_order(path: Path, joint_pos: np.ndarray, root_pos: np.ndarray, root_quat: np.ndarray,
                 body_pos: np.ndarray | None, body_names: list[str] | None, asked: str | None) -> str:
    """The joint order of an unnamed ``joint_pos``: checked against the body positions when stored."""
    if asked is not None:
        check_order_name(asked)
    if body_pos is None:
        if asked is None:
            raise _fail(path, f"no 'joint_names' and no 'body_pos_w' to tell the joint order from; pass "
                              f"joint_order= (CLI --joint-order) one of {sorted(JOINT_ORDERS)}")
        return asked
    match = detect_joint_order(joint_pos, root_pos, root_quat, body_pos, body_names)
    if match.order is None:
        raise _fail(path, f"'joint_pos' matches 'body_pos_w' in no known joint order (best residual per order: "
                          f"{match.describe()}; a match is within {MATCH_TOLERANCE_M * 1000:.0f} mm); the file "
                          f"may be for another robot or model, or add 'joint_names'")
    if asked is not None and match.residuals[asked] > MATCH_TOLERANCE_M:
        raise _fail(path, f"joint_order={asked!r} contradicts 'body_pos_w' (residuals: {match.describe()}); "
                          f"the file is in {match.order!r} order")
    return asked or match.order


def save_beyondmimic_npz(clip: MotionClip, path: str | os.PathLike, *, with_names: bool = False,
                         joint_order: str = "unitree", full_qpos: bool = False,
                         model: mujoco.MjModel | None = None) -> Path:
    """Write ``clip`` as mjlab's ``csv_to_npz`` does: float32 arrays for every robot body, the
    pelvis first, ``fps`` as a 1-element array; names only ``with_names``.

    ``joint_order="isaaclab"`` writes joints and bodies in Isaac Lab's order, as BeyondMimic
    does. ``full_qpos`` writes MuJoCo's whole ``qpos``/``qvel`` as ``joint_pos``/``joint_vel``.
    """
    path = Path(path)
    model = default_model() if model is None else model
    names = robot_body_names(model) if check_order_name(joint_order) == "unitree" else BODY_ORDERS[joint_order]
    joints = JOINT_ORDERS[joint_order]
    columns = [JOINT_NAMES.index(n) for n in joints]
    bodies = clip_body_states(clip, names, model)
    joint_pos, joint_vel = clip.joint_pos[:, columns], clip.joint_vel[:, columns]
    if full_qpos:
        ang_vel_b = quat_rotate_inverse(clip.root_quat, clip.root_ang_vel)  # MuJoCo's free joint: body frame
        joint_pos = np.concatenate((clip.root_pos, clip.root_quat, joint_pos), axis=-1)
        joint_vel = np.concatenate((clip.root_lin_vel, ang_vel_b, joint_vel), axis=-1)
    arrays = {
        "fps": np.array([clip.fps]), "joint_pos": joint_pos, "joint_vel": joint_vel,
        "body_pos_w": bodies.pos_w, "body_quat_w": bodies.quat_w,
        "body_lin_vel_w": bodies.lin_vel_w, "body_ang_vel_w": bodies.ang_vel_w,
    }
    arrays = {key: value.astype(np.float32) for key, value in arrays.items()}
    if with_names:
        arrays.update(joint_names=np.array(joints), body_names=np.array(names))
    return atomic_write(path, lambda handle: np.savez(handle, **arrays))


# ---------------------------------------------------------------------------- Unitree CSV
def load_unitree_csv(path: str | os.PathLike, fps: float = UNITREE_CSV_FPS, quat_order: str = "xyzw") -> MotionClip:
    """A Unitree-style (LAFAN1 retargeted) CSV: 36 comma-separated numbers a row, no header.

    The root quaternion is xyzw, as Unitree writes it; ``quat_order="wxyz"`` reads files that
    store it scalar-first. A quaternion that leaves the pelvis upside down, or never upright
    while the other order would be, is refused with that hint (:func:`_check_upright`).
    """
    path = _existing(path)
    fps = _fps(fps, path, "fps argument")
    if quat_order not in CSV_QUAT_ORDERS:
        raise _fail(path, f"quat_order must be one of {list(CSV_QUAT_ORDERS)}, got {quat_order!r}")
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except UnicodeDecodeError as error:
        raise _fail(path, f"not a text CSV file ({error})") from None
    rows: list[list[float]] = []
    for line_number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        cells = line.strip().split(",")
        if len(cells) != len(CSV_COLUMNS):
            raise _fail(path, f"row {line_number} has {len(cells)} columns, expected {len(CSV_COLUMNS)} "
                              f"({_CSV_LAYOUT})")
        rows.append([_csv_number(cell, path, line_number, column) for column, cell in enumerate(cells)])
    if len(rows) < 2:
        raise _fail(path, f"a clip needs at least 2 rows (frames), found {len(rows)}")
    table = np.array(rows)
    if not np.all(np.isfinite(table)):
        row, column = np.argwhere(~np.isfinite(table))[0]
        raise _fail(path, f"row {row + 1} column {column + 1} ({CSV_COLUMNS[column]!r}) is {table[row, column]}")
    stored = table[:, _CSV_ROOT_QUAT]
    off = np.abs(np.linalg.norm(stored, axis=-1) - 1.0)
    if np.any(off > QUAT_NORM_TOL):
        row = int(np.argmax(off > QUAT_NORM_TOL))
        columns = ", ".join(f"root_q{c}" for c in quat_order)
        raise _fail(path, f"row {row + 1} columns 4-7 ({columns}) hold a quaternion of norm "
                          f"{np.linalg.norm(stored[row]):.6f}; expected a unit quaternion in {quat_order} order")
    quat_wxyz = quat_xyzw_to_wxyz(stored) if quat_order == "xyzw" else stored
    _check_upright(path, quat_wxyz, quat_order)
    return _build(path, "unitree_csv", fps, table[:, _CSV_JOINTS], table[:, _CSV_ROOT_POS], quat_wxyz)


def pelvis_up_z(quat_wxyz: np.ndarray) -> np.ndarray:
    """(T,) world z of the pelvis's up axis: 1 upright, 0 lying, -1 upside down."""
    return -projected_gravity(quat_normalize(quat_wxyz))[..., 2]  # up-z in the world = -gravity-z in the body


def _check_upright(path: Path, quat_wxyz: np.ndarray, quat_order: str) -> None:
    """Refuse a root orientation that a swapped component order explains better.

    Upside down for most of the clip is never a real motion. Never upright is (crawling), so it is
    refused only when the other order keeps the pelvis upright.
    """
    up = pelvis_up_z(quat_wxyz)
    other = "wxyz" if quat_order == "xyzw" else "xyzw"
    # The same four stored numbers read in the other order.
    stored = quat_wxyz_to_xyzw(quat_wxyz) if quat_order == "xyzw" else quat_wxyz
    up_other = pelvis_up_z(quat_xyzw_to_wxyz(stored) if other == "xyzw" else stored)
    upside_down = np.median(up) < -UPRIGHT_MIN_Z
    never_upright = np.max(up) < UPRIGHT_MIN_Z and np.median(up_other) > UPRIGHT_MIN_Z
    if upside_down or never_upright:
        state = "upside down" if upside_down else "far from upright in every frame"
        raise _fail(path, f"the root quaternion read as {quat_order} leaves the pelvis {state} (median up-axis "
                          f"z {np.median(up):+.2f}; read as {other}: {np.median(up_other):+.2f}); if the file "
                          f"stores {other}, pass quat_order={other!r} (CLI --csv-quat {other})")


def _csv_number(cell: str, path: Path, line_number: int, column: int) -> float:
    try:
        return float(cell)
    except ValueError:
        raise _fail(path, f"row {line_number} column {column + 1} ({CSV_COLUMNS[column]!r}) is {cell.strip()!r}, "
                          f"expected a number ({_CSV_LAYOUT}; no header)") from None


def save_unitree_csv(clip: MotionClip, path: str | os.PathLike) -> Path:
    """Write ``clip`` as a Unitree CSV (no header; the frame rate is not stored)."""
    table = np.concatenate((clip.root_pos, quat_wxyz_to_xyzw(clip.root_quat), clip.joint_pos), axis=-1)
    text = io.StringIO()
    np.savetxt(text, table, delimiter=",", fmt="%.10g")
    return atomic_write(Path(path), lambda handle: handle.write(text.getvalue().encode("utf-8")))


# ---------------------------------------------------------------------------- GMR pickle
class _ArrayUnpickler(pickle.Unpickler):
    """Builds only numpy arrays, dtypes and scalars (files from numpy 1.x name ``numpy.core``;
    protocol-2 pickles spell array bytes with ``_codecs.encode``)."""

    _ALLOWED = {
        ("numpy._core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "scalar"),
        ("numpy._core.numeric", "_frombuffer"), ("numpy", "ndarray"), ("numpy", "dtype"),
        ("_codecs", "encode"),
    }

    def find_class(self, module: str, name: str) -> Any:
        module = module.replace("numpy.core", "numpy._core", 1) if module.startswith("numpy.core") else module
        if (module, name) not in self._ALLOWED:
            raise pickle.UnpicklingError(f"refusing to load {module}.{name} (only numpy arrays are allowed)")
        return super().find_class(module, name)


def _implied_size(obj: Any, limit: int, depth: int = 0, seen: dict[int, int] | None = None) -> int:
    """Numbers that ``np.asarray`` would expand ``obj`` into, counted without expanding it.

    Shared sub-lists (pickle memo references) are counted once per reference but visited once, so
    a small file of nested references cannot blow up the count's own cost; past ``limit`` elements
    or :data:`GMR_MAX_DEPTH` levels the count stops with an error.
    """
    seen = {} if seen is None else seen
    if isinstance(obj, np.ndarray):
        return int(obj.size)
    if isinstance(obj, dict):
        items = list(obj.values())
    elif isinstance(obj, list | tuple):
        items = obj
    else:
        return 1
    if id(obj) in seen:
        return seen[id(obj)]
    if depth > GMR_MAX_DEPTH:
        raise ValueError(f"nested more than {GMR_MAX_DEPTH} levels deep")
    total = 0
    for item in items:
        total += _implied_size(item, limit, depth + 1, seen)
        if total > limit:
            raise ValueError(f"holds more than {limit} numbers")
    seen[id(obj)] = total
    return total


def load_gmr_pickle(path: str | os.PathLike) -> MotionClip:
    """A GMR (General Motion Retargeting) ``.pkl`` for the 29-DoF G1."""
    path = _existing(path)
    if path.stat().st_size > GMR_MAX_BYTES:
        raise _fail(path, f"a GMR pickle of {path.stat().st_size / 2**20:.0f} MiB is over the "
                          f"{GMR_MAX_BYTES / 2**20:.0f} MiB limit")
    try:
        with open(path, "rb") as handle:
            data = _ArrayUnpickler(handle).load()
    except (pickle.UnpicklingError, EOFError, AttributeError, ImportError, IndexError, TypeError, ValueError) as error:
        raise _fail(path, f"not a readable GMR pickle ({error})") from None
    if not isinstance(data, dict):
        raise _fail(path, f"a GMR pickle holds a dict, found {type(data).__name__}")
    try:
        _implied_size(data, GMR_MAX_NUMBERS)
    except (ValueError, RecursionError) as error:
        raise _fail(path, f"not a GMR motion: the pickle {error}") from None
    _require(data, _GMR_REQUIRED, path, "GMR .pkl")
    fps = _fps(data["fps"], path)
    dims: dict[str, int] = {}
    dof_pos = _shaped(data["dof_pos"], ("T", N_JOINTS), path, "dof_pos", dims)
    _frames(dims, path)
    root_pos = _shaped(data["root_pos"], ("T", 3), path, "root_pos", dims)
    root_rot = _shaped(data["root_rot"], ("T", 4), path, "root_rot", dims)
    check_unit_quats(root_rot, "root_rot", str(path))
    if data.get("local_body_pos") is not None:
        names = data.get("link_body_list")
        bodies: int | str = "Nb" if names is None else len(names)
        _shaped(data["local_body_pos"], ("T", bodies, 3), path, "local_body_pos", dims)
    return _build(path, "gmr", fps, dof_pos, root_pos, quat_xyzw_to_wxyz(root_rot))


def save_gmr_pickle(clip: MotionClip, path: str | os.PathLike, *, model: mujoco.MjModel | None = None) -> Path:
    """Write ``clip`` as GMR does, with every robot body's position in the pelvis frame."""
    model = default_model() if model is None else model
    names = robot_body_names(model)
    bodies = clip_body_states(clip, names, model)
    local = quat_rotate_inverse(clip.root_quat[:, None], bodies.pos_w - clip.root_pos[:, None])
    data = {
        "fps": clip.fps, "root_pos": clip.root_pos.copy(), "root_rot": quat_wxyz_to_xyzw(clip.root_quat),
        "dof_pos": clip.joint_pos.copy(), "local_body_pos": local, "link_body_list": list(names),
    }
    return atomic_write(Path(path), lambda handle: pickle.dump(data, handle))


# ---------------------------------------------------------------------------- dispatch
def load_motion(path: str | os.PathLike, fps: float | None = None, *, joint_order: str | None = None,
                csv_quat_order: str = "xyzw") -> MotionClip:
    """Read any supported motion file into a clip, choosing the reader by content and suffix.

    ``.npz`` with a ``format_version`` key: :meth:`MotionClip.load`; other ``.npz``:
    BeyondMimic/mjlab (``joint_order`` for files without joint names or body positions);
    ``.csv``: Unitree (``fps`` is its frame rate, default 30; ``csv_quat_order`` its quaternion
    order); ``.pkl`` / ``.pickle``: GMR. Formats that store their frame rate are read at it;
    an ``fps`` that disagrees raises (use :func:`~zerowbc_envs.motion.resample.resample`
    to change the rate).
    """
    path = _existing(path)
    suffix = path.suffix.lower()
    if suffix == ".csv":
        return load_unitree_csv(path, UNITREE_CSV_FPS if fps is None else fps, csv_quat_order)
    if suffix == ".npz":
        arrays = _read_npz(path)
        clip = (MotionClip.load(path) if "format_version" in arrays
                else _beyondmimic_from_arrays(arrays, path, joint_order))
    elif suffix in (".pkl", ".pickle"):
        clip = load_gmr_pickle(path)
    else:
        raise _fail(path, f"unknown motion file type {path.suffix!r}; supported: {list(SUPPORTED_SUFFIXES)}")
    if fps is not None and abs(float(fps) - clip.fps) > 1e-9:
        raise _fail(path, f"file 'fps' is {clip.fps}, but fps={fps} was asked; resample() changes the rate")
    return clip
