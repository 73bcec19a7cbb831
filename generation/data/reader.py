"""Read a built synthetic dataset back: its splits through Hugging Face ``datasets``, its motions as SMPLMotions.

    rows = read_split("data/egosynth", "train", columns=["id", "instruction", "pose", "trans"])
    motions = read_motions("data/egosynth", "test", sources=["ego_interaction"])

Every trainer (tokenizer, evaluator, generator) reads the dataset here, so they agree on what a
split is. Loads go through a throwaway ``datasets`` cache: the shared cache keys on file paths,
and a rebuilt folder would otherwise read as the old build.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from generation.data.instructions import placement_phrase
from generation.data.scene_props import scene_from_dict
from generation.smpl.motion import SMPLMotion

SPLITS = ("train", "test", "zero_shot")
SOURCES = ("ego_interaction", "ego_general", "text_only")
# What a motion's texts are: its instruction's paraphrases, or each of them followed by where the
# prop and goal are (generation.data.instructions.placement_phrase), for a placement-aware evaluator.
TEXT_MODES = ("instruction", "placement")


class DatasetError(ValueError):
    """A folder that is not a built dataset, or a split or column it does not have."""


def split_files(dataset_dir: str | os.PathLike, split: str) -> list[str]:
    """The Parquet shards of ``split``, sorted."""
    if split not in SPLITS:
        raise DatasetError(f"unknown split {split!r}; choose from {list(SPLITS)}")
    root = Path(dataset_dir)
    if not (root / "data").is_dir():
        raise DatasetError(f"{root} is not a built dataset (no data/ folder); build one with "
                           f"`python -m generation.data.dataset {root}`")
    files = sorted(str(p) for p in (root / "data").glob(f"{split}-*.parquet"))
    if not files:
        raise DatasetError(f"{root} has no {split!r} split (no data/{split}-*.parquet)")
    return files


def read_split(dataset_dir: str | os.PathLike, split: str, columns: Sequence[str] | None = None,
               sources: Sequence[str] | None = None):
    """The ``split`` as an in-memory ``datasets.Dataset`` with only ``columns`` (all when None).

    ``sources`` keeps the rows of those sources only (``ego_interaction``, ``ego_general``, ``text_only``).
    Images stay encoded until a row's ``image`` is read, so reading without that column is cheap.
    """
    import datasets

    files = split_files(dataset_dir, split)
    if sources is not None:
        unknown = sorted(set(sources) - set(SOURCES))
        if unknown:
            raise DatasetError(f"unknown sources {unknown}; choose from {list(SOURCES)}")
    wanted = None if columns is None else list(dict.fromkeys([*columns, *(["source"] if sources else [])]))
    bars_were_on = not datasets.utils.are_progress_bars_disabled()
    datasets.disable_progress_bars()  # a per-file bar for every load is noise in a trainer's log
    try:
        with tempfile.TemporaryDirectory(prefix="zerowbc-hf-") as cache:
            table = datasets.load_dataset("parquet", data_files=files, split="train", cache_dir=cache,
                                          keep_in_memory=True, columns=wanted)
        if sources is not None:
            keep = set(sources)
            table = table.filter(lambda source: source in keep, input_columns="source", keep_in_memory=True)
            if columns is not None and "source" not in columns:
                table = table.remove_columns("source")
    except (ValueError, KeyError) as error:
        raise DatasetError(f"{dataset_dir}: cannot read split {split!r} ({error})") from None
    finally:
        if bars_were_on:
            datasets.enable_progress_bars()
    return table


def _placement(row: dict) -> str:
    if "scene" not in row:
        raise DatasetError("placement texts need the dataset's scene column")
    return placement_phrase(scene_from_dict(json.loads(row["scene"])["layout"])) if row["scene"] else ""


def _placed(options: list[str], phrase: str) -> list[str]:
    return [f"{t}; {phrase}" for t in options] if phrase else options


def _check_mode(texts: str) -> None:
    if texts not in TEXT_MODES:
        raise DatasetError(f"unknown texts {texts!r}; choose from {list(TEXT_MODES)}")


def row_texts(row: dict, texts: str = "instruction") -> list[str]:
    """A row's texts in one of :data:`TEXT_MODES`: its paraphrases (its instruction when it has none), each
    followed by where its prop and goal are for ``placement`` (which needs the ``scene`` column). A row
    without a place to describe keeps them as they are."""
    _check_mode(texts)
    options = [str(t) for t in (row.get("paraphrases") or [row.get("instruction") or ""])]
    return _placed(options, _placement(row)) if texts == "placement" else options


def row_motion(row: dict, texts: str = "instruction") -> SMPLMotion:
    """The SMPLMotion (Z-up, start frame) of one dataset row (needs ``pose``, ``trans``, ``fps``); its
    ``text`` and ``texts`` are the instruction and paraphrases in mode ``texts`` (:func:`row_texts`)."""
    _check_mode(texts)
    text = [str(row.get("instruction") or "")]
    options = [str(t) for t in row.get("paraphrases") or []]
    if texts == "placement":
        phrase = _placement(row)  # one layout parse for the instruction and its paraphrases
        text, options = _placed(text, phrase), _placed(options, phrase)
    return SMPLMotion(fps=float(row["fps"]), pose=np.asarray(row["pose"], np.float64),
                      trans=np.asarray(row["trans"], np.float64), text=text[0], texts=options,
                      name=str(row.get("id") or ""), source=str(row.get("source") or ""))


def row_target(row: dict) -> np.ndarray | None:
    """Where a row's task ends in its start frame, (x, y) m: the layout's target (the seat, the point past
    the obstacle, where the box goes), else its prop (the ball); None without either (needs ``scene``)."""
    layout = json.loads(row["scene"])["layout"] if row.get("scene") else {}
    if layout.get("target") is not None:
        return np.asarray(layout["target"], np.float64)
    pose = layout.get("object_pose")
    return None if pose is None else np.array([pose["x"], pose["y"]], np.float64)


def read_motions(dataset_dir: str | os.PathLike, split: str, sources: Sequence[str] | None = None,
                 texts: str = "instruction") -> list[SMPLMotion]:
    """Every motion of ``split`` (with its texts in mode ``texts``, its instruction and id), in file order."""
    _check_mode(texts)
    columns = ["id", "source", "task", "instruction", "paraphrases", "fps", "pose", "trans"]
    columns += ["scene"] if texts == "placement" else []
    table = read_split(dataset_dir, split, columns=columns, sources=sources)
    # Arrays as numpy, the text columns as Python values.
    table = table.with_format("numpy", columns=["pose", "trans", "fps"], output_all_columns=True)
    return [row_motion(row, texts) for row in table]
