"""The dataset's columns (Hugging Face ``datasets`` features), its Parquet shards and its dataset card.

Columns, one row per sequence (see :data:`FIELD_DOCS`); arrays are float32, motions at 30 fps in
the sample's start frame (Z-up, metres; the pelvis starts at the origin facing +x).

A shard is written with pyarrow directly, in the layout ``datasets.Dataset.to_parquet`` writes (the
features' Arrow types, extension types for arrays, and the features in the schema's
``huggingface`` metadata, so that ``load_dataset`` restores images and arrays), in a third of
its time: the builder's parent process writes while its workers render.
"""

from __future__ import annotations

import os
from typing import Any

import datasets
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from generation.data.samples import BALL_DISTANCE, DEFAULT_MIN_TARGET_FRACTION

FIELD_DOCS: dict[str, str] = {
    "id": "sequence id, `<stream>-<index>` (the stream `zero_shot` holds the chair tasks)",
    "source": "`ego_interaction`, `ego_general` or `text_only`",
    "split": "`train`, `test` (8:2 by sequence, per source and task) or `zero_shot` (chair tasks only)",
    "task": "navigate, avoid_obstacle, kick_ball, sit, carry_box, idle, arm_raise, wave, turn_in_place",
    "object_kind": "the task's prop: sofa, chair, box, ball, obstacle or none",
    "instruction": "the templated instruction the motion performs",
    "paraphrases": "every templated phrasing of the same instruction (the instruction among them)",
    "image": "egocentric RGB image at frame 0 from the chest camera (PNG); null for text_only",
    "target_fraction": "share of the image's pixels showing the task's prop (segmentation; 0 without one)",
    "chair_fraction": "share of the image's pixels showing a chair (0 outside zero_shot)",
    "fps": "motion frame rate (30)",
    "num_frames": "T",
    "pose": "(T, 66) SMPL axis-angle: global orientation, then joints 1-21, Z-up start frame",
    "trans": "(T, 3) SMPL translation (m), Z-up start frame; pelvis joint = trans + the rest pelvis offset",
    "scene": "JSON: `layout` (task, start, prop pose/size/colour, target...), `props` (each with `role` target/"
             "marker/distractor, kind, pose, size, style, colour), `room`, `camera` (height, forward, pitch "
             "rad, fovy deg), `world_from_start` (where the start frame sits in the room), `events` (frames)",
    "g1_clip": "(--retarget) path of the retargeted G1 MotionClip (.npz) relative to the dataset folder",
    "g1_fps": "(--retarget) the clip's frame rate (50)",
    "g1_g_inter": "(--retarget) (T_g1, 33) interaction targets g_inter of the clip",
}


def features(retarget: bool) -> datasets.Features:
    columns: dict[str, Any] = {
        "id": datasets.Value("string"), "source": datasets.Value("string"), "split": datasets.Value("string"),
        "task": datasets.Value("string"), "object_kind": datasets.Value("string"),
        "instruction": datasets.Value("string"), "paraphrases": datasets.Sequence(datasets.Value("string")),
        "image": datasets.Image(), "target_fraction": datasets.Value("float32"),
        "chair_fraction": datasets.Value("float32"), "fps": datasets.Value("float32"),
        "num_frames": datasets.Value("int32"), "pose": datasets.Array2D((None, 66), "float32"),
        "trans": datasets.Array2D((None, 3), "float32"), "scene": datasets.Value("string"),
    }
    if retarget:
        columns.update(g1_clip=datasets.Value("string"), g1_fps=datasets.Value("float32"),
                       g1_g_inter=datasets.Array2D((None, 33), "float32"))
    return datasets.Features(columns)


def _arrays_2d(arrays: list[np.ndarray], width: int) -> pa.Array:
    """list<list<float32>> of (T_i, width) arrays: Array2D's storage, built from offsets without copies per row."""
    lengths = np.array([len(a) for a in arrays], dtype=np.int32)
    flat = pa.array(np.concatenate([np.asarray(a, dtype=np.float32).reshape(-1) for a in arrays]))
    rows = pa.ListArray.from_arrays(pa.array(np.arange(0, width * lengths.sum() + 1, width, dtype=np.int32)), flat)
    return pa.ListArray.from_arrays(pa.array(np.concatenate(([0], np.cumsum(lengths))).astype(np.int32)), rows)


def shard_table(records: list[dict[str, Any]], retarget: bool) -> pa.Table:
    """The records (dicts with every column of :func:`features`) as an Arrow table in the features' layout."""
    feats = features(retarget)
    schema = feats.arrow_schema
    columns = []
    for field in schema:
        values = [r[field.name] for r in records]
        feature = feats[field.name]
        if isinstance(feature, datasets.Array2D):
            for v in values:
                if np.ndim(v) != 2 or np.shape(v)[1] != feature.shape[1]:
                    raise ValueError(f"column {field.name!r}: expected (T, {feature.shape[1]}) arrays, got {np.shape(v)}")
            # The extension type goes into the file's Arrow schema: load_dataset takes a column's feature
            # from the metadata only where the stored type matches it.
            columns.append(pa.ExtensionArray.from_storage(field.type, _arrays_2d(values, feature.shape[1])))
        else:
            columns.append(pa.array(values, type=field.type))
    return pa.Table.from_arrays(columns, schema=schema)


# Dictionary encoding only pays for the few-valued label columns; on images and arrays it doubles the time.
_DICTIONARY_COLUMNS = ["source", "split", "task", "object_kind"]


def write_parquet(path: str | os.PathLike, records: list[dict[str, Any]], retarget: bool) -> None:
    pq.write_table(shard_table(records, retarget), str(path), compression="snappy", use_dictionary=_DICTIONARY_COLUMNS)


def dataset_card(manifest: dict[str, Any]) -> str:
    """README.md of a built dataset from its manifest (config, counts, shards)."""
    config = manifest["config"]
    splits = manifest["splits"]
    yaml_files = "\n".join(f"  - split: {split}\n    path: data/{split}-*.parquet" for split in splits)
    source_table = _table(manifest["by_source"], splits, total=True)
    task_table = _table(manifest["by_task"], splits, total=True)
    fields = [name for name in FIELD_DOCS if config["retarget"] or not name.startswith("g1_")]
    field_table = "\n".join(f"| `{name}` | {FIELD_DOCS[name]} |" for name in fields)
    height, width = config["image_size"]
    camera = manifest["camera"]
    split_header = " | ".join(splits)
    return f"""---
configs:
- config_name: default
  data_files:
{yaml_files}
---

# ZeroWBC synthetic egocentric interaction dataset

Generator version {manifest["generator_version"]}, seed {config["seed"]}, {sum(manifest["counts"].values())} sequences.
Built by `python -m generation.data.dataset` ({manifest["command"]}).

Each sequence pairs a templated instruction (with paraphrases) and a procedural SMPL human motion
that performs it in a MuJoCo scene, and (except `text_only`) the egocentric image the person sees
at the start from a chest camera at the G1 robot's chest-camera pose ({camera["height"]:.3f} m high,
{camera["forward"]:.3f} m ahead of the pelvis, pitched {camera["pitch_deg"]:.1f} deg down in its default
standing pose), varied per sample by +-5 cm in height and +-20 deg in pitch. Images are
{height}x{width} (height x width), vertical field of view {camera["fovy"]:g} deg.

## Sources

- `ego_interaction`: the paper's four interaction tasks (avoid_obstacle, kick_ball, sit on a sofa,
  carry_box), with image; plus chair navigation and chair sitting, which go only to `zero_shot`.
- `ego_general`: daily activities (idle, arm_raise, wave, turn_in_place, navigate to a floor marker
  or a prop), with image.
- `text_only`: motions with text and no image (the role HumanML3D plays in the paper).

In every image the task's prop is visible: its centre projects inside the frame and it covers at
least {DEFAULT_MIN_TARGET_FRACTION:.1%} of the pixels (the football stands {BALL_DISTANCE[0]}-{BALL_DISTANCE[1]} m ahead for that), measured on
MuJoCo's segmentation (`target_fraction`). Distractor props stand
clear of the path the person walks and of the line to the task's prop.

The chair category is held out of `train` and `test`: no instruction or paraphrase there names a
chair, no chair stands in their scenes (so none is in their images; `chair_fraction` = 0), and
no distractor is ever a chair.

| source | {split_header} | total |
|---|{"---|" * len(splits)}---|
{source_table}

| task | {split_header} | total |
|---|{"---|" * len(splits)}---|
{task_table}

## Fields

| field | meaning |
|---|---|
{field_table}

## Loading

```python
import datasets
ds = datasets.load_dataset("path/to/this/folder")  # the splits above, from the card's `configs`
# or: datasets.load_dataset("parquet", data_files={{"train": "path/to/this/folder/data/train-*.parquet", ...}})
sample = ds["train"][0]  # sample["image"] is a PIL image, sample["pose"] a (T, 66) list
```
"""


def _table(counts: dict[str, dict[str, int]], splits: list[str], total: bool) -> str:
    """Markdown rows: one per key, a count per split (and the total)."""
    keys = sorted({key for split in splits for key in counts.get(split, {})})
    lines = []
    for key in keys:
        values = [counts.get(split, {}).get(key, 0) for split in splits]
        cells = [str(v) for v in values] + ([str(sum(values))] if total else [])
        lines.append(f"| {key} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
