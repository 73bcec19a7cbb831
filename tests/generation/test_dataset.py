"""The synthetic egocentric dataset builder: content, splits, held-out chairs, determinism, resume, format."""

from __future__ import annotations

import io
import json
import math

import datasets
import numpy as np
import pyarrow.parquet as pq
import pytest
from PIL import Image

from generation.data.camera import project
from generation.data.dataset import BUILD_FILE, BuildConfig, build, main, plan, split_of
from generation.data.preview import record_world
from generation.data.render import EgoRenderer
from generation.data.samples import (
    MIN_IMAGE_STD,
    STREAM_TASKS,
    encode_png,
    min_target_fraction,
    prop_centre,
    start_pose,
)
from generation.smpl import skeleton
from generation.smpl.motion import SMPLMotion, forward_kinematics

CONFIG = BuildConfig(seed=7, ego_interaction=8, ego_general=5, text_only=4, zero_shot=2, image_size=(96, 128),
                     shard_size=4)
TOTAL = 8 + 5 + 4 + 2


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    out = tmp_path_factory.mktemp("dataset") / "ds"
    build(out, CONFIG, workers=1)
    return out


@pytest.fixture(scope="module")
def rows(built) -> list[dict]:
    # The card's `configs` name the splits. A private cache: pytest reuses temporary paths, and the
    # datasets cache would hand back an earlier build made at the same path.
    loaded = datasets.load_dataset(str(built), cache_dir=str(built.parent / "hf_cache"))
    return [row for split in loaded for row in loaded[split]]


@pytest.fixture(scope="module")
def renderer():
    r = EgoRenderer(CONFIG.image_size)
    yield r
    r.close()


def contents(out_dir) -> dict[str, tuple]:
    """Every sample's stored bytes (image PNG, float32 arrays) and text, by id, read with pyarrow."""
    out = {}
    for path in sorted((out_dir / "data").glob("*.parquet")):
        for r in pq.read_table(path).to_pylist():
            image = None if r["image"] is None else r["image"]["bytes"]
            out[r["id"]] = (r["split"], r["instruction"], tuple(r["paraphrases"]), image,
                            np.asarray(r["pose"], dtype=np.float32).tobytes(),
                            np.asarray(r["trans"], dtype=np.float32).tobytes(), r["scene"], r["target_fraction"])
    return out


def _rgb(row) -> np.ndarray:
    return np.asarray(row["image"].convert("RGB"))


def _view(renderer, row):
    staged, _, camera, origin = record_world(row)
    return staged, camera, origin, renderer.render_camera(staged.spec, camera, origin.x, origin.y, origin.yaw,
                                                          segmentation=True)


# ---------------------------------------------------------------------------- format
def test_hugging_face_round_trip(built, rows):
    files = {split: str(built / "data" / f"{split}-*.parquet") for split in ("train", "test", "zero_shot")}
    loaded = datasets.load_dataset("parquet", data_files=files, cache_dir=str(built.parent / "hf_cache_parquet"))
    assert {k: len(v) for k, v in loaded.items()} == {"train": 13, "test": 4, "zero_shot": 2}
    features = loaded["train"].features
    assert isinstance(features["image"], datasets.Image)
    assert isinstance(features["pose"], datasets.Array2D) and features["pose"].shape == (None, 66)
    assert len(rows) == TOTAL
    for row in rows:
        if row["source"] == "text_only":
            assert row["image"] is None
        else:
            assert row["image"].size == (128, 96) and _rgb(row).shape == (96, 128, 3)
        json.loads(row["scene"])
    card = (built / "README.md").read_text()
    assert "configs:" in card and "ego_interaction" in card and "Generator version" in card
    manifest = json.loads((built / "manifest.json").read_text())
    assert manifest["counts"] == {"train": 13, "test": 4, "zero_shot": 2}


def test_motion_in_start_frame(rows):
    pelvis_offset = skeleton.REST_OFFSETS[0]
    for row in rows:
        pose, trans = np.asarray(row["pose"]), np.asarray(row["trans"])
        assert pose.shape == (row["num_frames"], 66) and trans.shape == (row["num_frames"], 3)
        assert row["fps"] == 30.0 and row["num_frames"] >= 5 * 30 - 1
        start = start_pose(SMPLMotion(fps=30.0, pose=pose, trans=trans))
        assert np.hypot(start.x, start.y) < 1e-5, row["id"]  # the pelvis joint starts at the origin
        assert abs(start.yaw) < 1e-5, row["id"]  # facing +x
        assert np.allclose(trans[0, :2], -pelvis_offset[:2], atol=1e-5)


# ---------------------------------------------------------------------------- images
def test_images_not_blank_and_reproduced_from_the_scene(rows, renderer):
    for row in rows:
        if row["image"] is None:
            continue
        rgb = _rgb(row)
        assert rgb.std() > MIN_IMAGE_STD, row["id"]
        _, _, _, view = _view(renderer, row)
        assert np.array_equal(view.rgb, rgb), f"{row['id']}: the scene JSON does not reproduce the image"


def test_target_prop_visible_in_every_interaction_image(rows, renderer):
    checked = 0
    for row in rows:
        scene = json.loads(row["scene"])
        if row["source"] != "ego_interaction" or not any(p["role"] == "target" for p in scene["props"]):
            continue
        staged, camera, origin, view = _view(renderer, row)
        target = staged.index("target")
        fraction = view.prop_fraction(target)
        kind = staged.spec.props[target].kind
        assert fraction >= min_target_fraction(kind), f"{row['id']}: the {kind} covers {fraction:.4%} (stored {row['target_fraction']:.4%})"
        assert fraction == pytest.approx(row["target_fraction"], rel=1e-5)
        pos, quat = camera.world_pose(origin.x, origin.y, origin.yaw)
        pixel, depth = project(prop_centre(staged, target)[None], pos, quat, CONFIG.image_size, camera.fovy)
        (u, v), (height, width) = pixel[0], CONFIG.image_size
        assert depth[0] > 0 and 0 <= u <= width and 0 <= v <= height, f"{row['id']}: centre projects to {u, v}"
        # The projected centre lies on (or right next to) the prop's pixels.
        ys, xs = np.nonzero(view.segmentation == target)
        assert np.min(np.hypot(xs + 0.5 - u, ys + 0.5 - v)) < 3.0, row["id"]
        checked += 1
    assert checked == CONFIG.ego_interaction + CONFIG.zero_shot


# ---------------------------------------------------------------------------- held-out chairs
def test_no_chair_in_training_splits_by_text_or_image(rows, renderer):
    for row in rows:
        scene = json.loads(row["scene"])
        texts = [row["instruction"], *row["paraphrases"]]
        kinds = [p["kind"] for p in scene["props"]]
        if row["split"] == "zero_shot":
            assert row["object_kind"] == "chair" and row["task"] in ("navigate", "sit")
            assert all("chair" in t for t in texts) and row["chair_fraction"] > 0
            continue
        assert not any("chair" in t.lower() for t in texts), row["id"]
        assert "chair" not in kinds and row["object_kind"] != "chair" and row["chair_fraction"] == 0
        if row["image"] is not None:
            staged, _, _, view = _view(renderer, row)
            chairs = [i for i, k in enumerate(staged.kinds()) if k == "chair"]
            assert not np.isin(view.segmentation, chairs).any()


def test_no_stream_but_zero_shot_can_draw_a_chair():
    from generation.data.samples import DISTRACTORS, sample_rng, task_of
    from generation.data.scene import sample_scene
    from generation.data.scene_props import stage

    for stream in ("ego_interaction", "ego_general", "text_only"):
        assert all(kind != "chair" for _, kind in STREAM_TASKS[stream])
        for index in range(60):
            rng = sample_rng(3, stream, index)
            task, kind = task_of(stream, index, rng)
            scene = sample_scene(task, rng, object_kind=kind)
            staged = stage(scene, rng, distractors=DISTRACTORS.get(stream, (0, 3))[1])
            assert "chair" not in staged.kinds()


# ---------------------------------------------------------------------------- splits, text
def test_split_by_sequence_8_to_2(rows):
    ids = [row["id"] for row in rows]
    assert len(set(ids)) == len(ids)
    for source, n in (("ego_interaction", 8), ("ego_general", 5), ("text_only", 4)):
        splits = [row["split"] for row in rows if row["source"] == source and row["split"] != "zero_shot"]
        assert len(splits) == n and splits.count("test") == round(0.2 * n)
    assert {row["id"].split("-")[0] for row in rows if row["split"] == "zero_shot"} == {"zero_shot"}
    big = BuildConfig(seed=1, ego_interaction=1000, ego_general=1000, text_only=1000, zero_shot=0)
    split = split_of(big)
    assert split == split_of(big)
    assert sum(v == "test" for (s, _), v in split.items() if s == "ego_general") == 200
    tasks = STREAM_TASKS["ego_interaction"]
    per_task = [sum(split[("ego_interaction", i)] == "test" for i in range(t, 1000, len(tasks))) for t in range(len(tasks))]
    assert per_task == [50] * len(tasks)  # stratified by task
    assert split != split_of(BuildConfig(seed=2, ego_interaction=1000, ego_general=1000, text_only=1000, zero_shot=0))
    names = [shard.name for shard in plan(CONFIG)]
    assert len(names) == len(set(names)) and names[0] == "train-00000-of-00004.parquet"


def test_instructions_are_diverse(rows):
    by_task: dict[str, set[str]] = {}
    for row in rows:
        assert row["instruction"] in row["paraphrases"]
        assert len(set(row["paraphrases"])) >= 4, row["paraphrases"]
        by_task.setdefault(row["task"], set()).update(row["paraphrases"])
    assert all(len(texts) >= 4 for texts in by_task.values()), by_task


def test_distractors_clear_of_the_motion(rows):
    checked = 0
    for row in rows:
        scene = json.loads(row["scene"])
        distractors = [p for p in scene["props"] if p["role"] == "distractor"]
        if not distractors:
            continue
        joints, _ = forward_kinematics(SMPLMotion(fps=30.0, pose=np.asarray(row["pose"]),
                                                  trans=np.asarray(row["trans"])))
        xy = joints[..., :2].reshape(-1, 2)
        for prop in distractors:
            c, s = math.cos(prop["yaw"]), math.sin(prop["yaw"])
            d = xy - (prop["x"], prop["y"])
            local = np.stack((c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]), axis=-1)
            inside = np.all(np.abs(local) <= 0.5 * np.array(prop["size"][:2]) + 0.05, axis=-1)
            assert not inside.any(), f"{row['id']} walks through a {prop['kind']}"
            checked += 1
    assert checked > 0


# ---------------------------------------------------------------------------- determinism, resume
def test_same_seed_same_bytes_for_any_worker_count(built, tmp_path):
    build(tmp_path / "two", CONFIG, workers=2)
    assert contents(tmp_path / "two") == contents(built)
    files = sorted(p.relative_to(built) for p in built.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(tmp_path / "two") for p in (tmp_path / "two").rglob("*") if p.is_file())
    assert all((built / f).read_bytes() == (tmp_path / "two" / f).read_bytes() for f in files)  # the files too


def test_resume_after_a_failure_finishes_with_identical_output(built, tmp_path):
    out = tmp_path / "resumed"
    written = []

    def killed_after_two(path):
        written.append(path)
        if len(written) == 2:
            raise RuntimeError("killed")

    with pytest.raises(RuntimeError, match="killed"):
        build(out, CONFIG, workers=1, on_shard=killed_after_two)
    assert len(list((out / "data").glob("*.parquet"))) == 2 and not (out / "README.md").exists()
    (out / "data" / ".train-00002-of-00004.abcd.tmp.parquet").write_bytes(b"half")  # a kill mid-write
    summary = build(out, CONFIG, workers=1)
    assert summary.built == TOTAL - 8  # two shards of four came from the first run
    assert contents(out) == contents(built)
    assert not list((out / "data").glob(".*"))
    assert (out / "README.md").read_text() == (built / "README.md").read_text()
    # A kill after the last shard, before the card: the re-run only assembles.
    (out / "README.md").unlink()
    (out / "manifest.json").unlink()
    assert build(out, CONFIG, workers=1).built == 0
    assert (out / "README.md").read_text() == (built / "README.md").read_text()


# ---------------------------------------------------------------------------- CLI
@pytest.mark.parametrize("args", [
    ["--ego-interaction", "-1"], ["--image-size", "96by128"], ["--image-size", "8x8"], ["--workers", "0"],
    ["--seed", "x"], ["--ego-interaction", "0", "--ego-general", "0", "--text-only", "0", "--zero-shot", "0"],
    ["--frobnicate"],
])
def test_bad_arguments_one_line_exit_2_nothing_written(tmp_path, capsys, args):
    out = tmp_path / "out"
    assert main([str(out), *args, "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1
    assert not out.exists()


def test_cli_refuses_foreign_or_differently_built_folders(built, tmp_path, capsys):
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    assert main([str(foreign), "--text-only", "1", "--no-progress"]) == 2
    assert sorted(p.name for p in foreign.iterdir()) == ["notes.txt"]
    before = {p: p.stat().st_mtime_ns for p in built.rglob("*")}
    assert main([str(built), "--seed", "8", "--no-progress"]) == 2
    assert {p: p.stat().st_mtime_ns for p in built.rglob("*")} == before
    assert capsys.readouterr().err.count("\n") == 2
    assert (built / BUILD_FILE).is_file()


def test_cli_builds_a_text_only_set(tmp_path, capsys):
    out = tmp_path / "text"
    assert main([str(out), "--ego-interaction", "0", "--ego-general", "0", "--zero-shot", "0", "--text-only", "3",
                 "--workers", "1", "--no-progress"]) == 0
    assert "wrote 3 sequences" in capsys.readouterr().out
    table = pq.read_table(out / "data" / "train-00000-of-00001.parquet")
    assert table.num_rows == 2 and table.column("image").to_pylist() == [None, None]


def test_png_bytes_decode_to_the_stored_view(built):
    images = [r["image"] for path in sorted((built / "data").glob("*.parquet"))
              for r in pq.read_table(path, columns=["image"]).to_pylist() if r["image"] is not None]
    assert len(images) == TOTAL - CONFIG.text_only
    for image in images:
        assert image["path"] is None and Image.open(io.BytesIO(image["bytes"])).format == "PNG"
    noise = np.random.default_rng(0).integers(0, 256, (7, 5, 3), dtype=np.uint8)
    assert np.array_equal(np.asarray(Image.open(io.BytesIO(encode_png(noise)))), noise)


@pytest.mark.slow
def test_retargeted_clips_beside_the_shards(tmp_path):
    from zerowbc_envs.motion.clip import MotionClip

    config = BuildConfig(seed=3, ego_interaction=1, ego_general=0, text_only=1, zero_shot=0, image_size=(64, 96),
                         retarget=True)
    build(tmp_path / "ds", config, workers=1)
    rows = [r for path in sorted((tmp_path / "ds" / "data").glob("*.parquet")) for r in pq.read_table(path).to_pylist()]
    assert len(rows) == 2
    for row in rows:
        clip = MotionClip.load(tmp_path / "ds" / row["g1_clip"])
        assert clip.fps == row["g1_fps"] == 50.0
        assert np.allclose(clip.g_inter, np.asarray(row["g1_g_inter"]), atol=1e-5)
        assert np.hypot(*clip.root_pos[0, :2]) < 0.05  # the robot starts where the human did: the origin
