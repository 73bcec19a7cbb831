"""Name maps from the joint names of common skeletons to the 22 SMPL joints the retargeter uses.

A map gives, for each SMPL joint, one source name or a weighted blend ``{"Spine": 0.5,
"Spine1": 0.5}`` (weights sum to 1). Built in (:data:`SKELETONS`): ``smpl22``, ``smplh52`` (its
30 hand joints ignored), ``mixamo`` and ``xsens_mvn``, the last two as JSON files in
``skeleton_maps/`` that double as templates for a user's own map. Names match ignoring case,
``_ - . space`` and a namespace prefix.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from generation.smpl import skeleton
from generation.smpl.motion import SMPLFormatError

MAX_SMALL_BYTES = 1 << 20  # sidecars, name maps, CSV header rows, npz fields other than positions
_WEIGHT_ATOL = 1e-6
MAPS_DIR = Path(__file__).with_name("skeleton_maps")  # <skeleton>.json: built-in maps, templates for users
_SMPL_HANDS = tuple(f"{side}_{finger}{k}" for side in ("left", "right")
                    for finger in ("index", "middle", "pinky", "ring", "thumb") for k in (1, 2, 3))
# Built-in skeletons -> names of theirs that the map ignores (they count in detection). smpl22 and
# smplh52 map SMPL names to themselves; the others read MAPS_DIR/<name>.json.
SKELETONS: dict[str, tuple[str, ...]] = {"smpl22": (), "smplh52": _SMPL_HANDS, "mixamo": ("HeadTop_End",),
                                         "xsens_mvn": ("Pelvis",)}


def _fail(path: Path | str, message: str) -> SMPLFormatError:
    return SMPLFormatError(f"{path}: {message}")


def normalize_name(name: str) -> str:
    """The matching key of a joint name: no namespace prefix, case or ``_ - . space``."""
    return re.sub(r"[\s_.\-]", "", re.split(r"[:|]", name)[-1]).casefold()


def check_name_map(mapping: Any, where: str = "name map") -> dict[str, dict[str, float]]:
    """``mapping`` as {SMPL joint: {source name: weight}}, every one of the 22 joints, weights summing to 1."""
    if not isinstance(mapping, Mapping):
        raise SMPLFormatError(f"{where}: expected an object {{smpl_joint: name or {{name: weight}}}}")
    smpl = {normalize_name(name): name for name in skeleton.JOINT_NAMES}
    out: dict[str, dict[str, float]] = {}
    for key, value in mapping.items():
        joint = smpl.get(normalize_name(str(key)))
        if joint is None or joint in out:
            raise SMPLFormatError(f"{where}: key {key!r} is {'repeated' if joint else 'not an SMPL joint'}; "
                                  f"keys are {list(skeleton.JOINT_NAMES)}")
        blend = {value: 1.0} if isinstance(value, str) else value
        if not isinstance(blend, Mapping) or not blend or not all(
                isinstance(n, str) and isinstance(w, int | float) and not isinstance(w, bool) and math.isfinite(w)
                for n, w in blend.items()):
            raise SMPLFormatError(f"{where}: {joint!r} is {value!r}, expected a joint name or {{name: weight}}")
        if abs(sum(blend.values()) - 1.0) > _WEIGHT_ATOL:
            raise SMPLFormatError(f"{where}: the weights of {joint!r} sum to {sum(blend.values()):g}, not 1")
        out[joint] = {str(n): float(w) for n, w in blend.items()}
    missing = [name for name in skeleton.JOINT_NAMES if name not in out]
    if missing:
        raise SMPLFormatError(f"{where}: no entry for the SMPL joints {missing} (the retargeter needs all 22)")
    return out


def load_name_map(source: str | os.PathLike | Mapping) -> dict[str, dict[str, float]]:
    """A built-in map by name (:data:`SKELETONS`), a mapping, or a JSON file (YAML: PyYAML is not a dependency)."""
    if isinstance(source, Mapping):
        return check_name_map(source)
    if source in ("smpl22", "smplh52"):
        return check_name_map({name: name for name in skeleton.JOINT_NAMES}, str(source))
    if isinstance(source, str) and source in SKELETONS:
        return check_name_map(read_json(MAPS_DIR / f"{source}.json", "name map"), source)
    path = Path(source)
    if not path.is_file():
        raise FileNotFoundError(f"name map not found: {path} (a JSON file, or a built-in {list(SKELETONS)})")
    if path.suffix.lower() in (".yaml", ".yml"):
        raise ValueError(f"{path}: name maps are JSON files (YAML would need PyYAML, which is not installed)")
    return check_name_map(read_json(path, "name map"), str(path))


def detect_skeleton(names: Sequence[str], where: str = "joint_names") -> str:
    """The built-in skeleton whose map finds all its names in ``names`` and recognizes most of them."""
    keys = {normalize_name(n) for n in names}
    scores, missing = {}, {}
    for skel, extra in SKELETONS.items():
        needed = {s for blend in load_name_map(skel).values() for s in blend}
        missing[skel] = sorted(s for s in needed if normalize_name(s) not in keys)
        if not missing[skel]:
            scores[skel] = len(keys & {normalize_name(s) for s in needed | set(extra)})
    if scores:
        return max(scores, key=scores.get)
    closest = min(missing, key=lambda s: len(missing[s]))
    raise SMPLFormatError(f"{where}: the joint names match no built-in skeleton {list(SKELETONS)}; the closest, "
                          f"{closest}, lacks {missing[closest]}; pass a name map (JSON {{smpl_joint: name}})")


def map_weights(name_map: Mapping[str, Mapping[str, float]], names: Sequence[str], where: str) -> np.ndarray:
    """(22, J) weights taking J named joints to the SMPL joints (rows sum to 1)."""
    index = {normalize_name(n): j for j, n in enumerate(names)}
    weights = np.zeros((skeleton.NUM_POSED_JOINTS, len(names)))
    missing = []
    for i, joint in enumerate(skeleton.JOINT_NAMES):
        for source, weight in name_map[joint].items():
            j = index.get(normalize_name(source))
            if j is None:
                missing.append(source)
            else:
                weights[i, j] += weight
    if missing:
        raise _fail(where, f"field 'joint_names' lacks {sorted(set(missing))} that the name map uses")
    return weights


def read_json(path: Path, what: str) -> Any:
    """A small JSON file (at most MAX_SMALL_BYTES), errors naming it."""
    if not path.is_file():
        raise FileNotFoundError(f"{what} not found: {path}")
    if path.stat().st_size > MAX_SMALL_BYTES:
        raise _fail(path, f"a {what} larger than {MAX_SMALL_BYTES} bytes")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise _fail(path, f"not a readable JSON {what} ({error})") from None
