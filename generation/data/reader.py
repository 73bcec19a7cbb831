"""Read a built synthetic dataset back: its splits through Hugging Face ``datasets``, its motions as SMPLMotions.

    rows = read_split("data/egosynth", "train", columns=["id", "instruction", "pose", "trans"])
    motions = read_motions("data/egosynth", "test", sources=["ego_interaction"])

Every trainer (tokenizer, evaluator, generator) reads the dataset here, so they agree on what a
split is. Loads go through a throwaway ``datasets`` cache: the shared cache keys on file paths,
and a rebuilt folder would otherwise read as the old build.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from generation.smpl.motion import SMPLMotion

SPLITS = ("train", "test", "zero_shot")
SOURCES = ("ego_interaction", "ego_general", "text_only")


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


def row_motion(row: dict) -> SMPLMotion:
    """The SMPLMotion (Z-up, start frame) of one dataset row (needs ``pose``, ``trans``, ``fps``)."""
    paraphrases = row.get("paraphrases")
    return SMPLMotion(fps=float(row["fps"]), pose=np.asarray(row["pose"], np.float64),
                      trans=np.asarray(row["trans"], np.float64), text=str(row.get("instruction") or ""),
                      texts=[] if paraphrases is None else [str(t) for t in paraphrases],
                      name=str(row.get("id") or ""), source=str(row.get("source") or ""))


def read_motions(dataset_dir: str | os.PathLike, split: str, sources: Sequence[str] | None = None
                 ) -> list[SMPLMotion]:
    """Every motion of ``split`` (with its instruction, paraphrases and id), in file order."""
    columns = ["id", "source", "task", "instruction", "paraphrases", "fps", "pose", "trans"]
    table = read_split(dataset_dir, split, columns=columns, sources=sources)
    # Arrays as numpy, the text columns as Python values.
    table = table.with_format("numpy", columns=["pose", "trans", "fps"], output_all_columns=True)
    return [row_motion(row) for row in table]
