"""agents.evaluate.evaluate from a notebook: in-memory motions, per-clip records, the CLI's JSON unchanged."""

from __future__ import annotations

import json

import pytest
from support.tracking import standing_clip, turning_clip

from agents.evaluate import EvaluationResults, evaluate, to_markdown, to_records, write_results
from agents.policies import FeedforwardPolicy
from zerowbc_envs.metrics import METRIC_NAMES
from zerowbc_envs.motion.library import MotionLibrary


@pytest.fixture(scope="module")
def clips():
    return [standing_clip(frames=30, name="still"), turning_clip(frames=40, name="turn")]


@pytest.fixture(scope="module")
def results(clips):
    return evaluate(FeedforwardPolicy(), motions=MotionLibrary(clips))


def test_a_library_evaluates_like_the_same_clips_in_a_folder(clips, results, tmp_path):
    for clip in clips:
        clip.save(tmp_path / f"{clip.name}.npz")
    from_folder = evaluate(FeedforwardPolicy(), motions=str(tmp_path))
    from_list = evaluate(FeedforwardPolicy(), motions=clips, clips=["turn"])
    assert list(results["per_clip"]) == ["still", "turn"]
    assert results["per_clip"] == from_folder["per_clip"]
    assert from_list["per_clip"] == {"turn": results["per_clip"]["turn"]}
    assert results["motions"] == "2 clips in memory" and from_folder["motions"] == str(tmp_path)


def test_records_are_one_flat_row_per_clip(results):
    assert isinstance(results, EvaluationResults)
    records = results.records
    assert [r["clip"] for r in records] == ["still", "turn"]
    for record in records:
        assert all(not isinstance(v, dict | list) for v in record.values())
        assert record["policy"] == "feedforward" and record["seed"] == 0
        assert set(METRIC_NAMES) <= set(record) and {"success", "steps", "completed", "end_reason"} <= set(record)
        assert record["mpjpe"] == results["per_clip"][record["clip"]]["mpjpe"]


def test_records_become_a_dataframe(results):
    pd = pytest.importorskip("pandas")
    frame = pd.DataFrame(results.records)
    assert frame.shape[0] == 2 and frame.set_index("clip").loc["turn", "steps"] == results["per_clip"]["turn"]["steps"]
    assert results.to_dataframe().equals(frame)


def test_json_and_markdown_keep_their_format(results, tmp_path):
    json_path, md_path = write_results(results, tmp_path)
    loaded = json.loads(json_path.read_text())
    assert loaded == dict(results)
    assert list(loaded) == ["policy", "training", "motions", "seed", "episodes", "reset_noise_scale", "horizon_s",
                            "thresholds", "per_clip", "mean"]
    assert loaded["horizon_s"] is None  # whole clips unless a horizon is asked for
    assert loaded["thresholds"] == {}  # the configured failure thresholds unless a diagnosis replaces one
    assert to_records(loaded) == results.records  # a saved evaluation.json gives the same rows
    assert md_path.read_text() == to_markdown(results) and "| turn |" in md_path.read_text()


def test_several_episodes_join_their_terminations(clips):
    noisy = evaluate(FeedforwardPolicy(), motions=clips[:1], episodes=2, reset_noise_scale=1.0)
    (record,) = noisy.records
    causes = noisy["per_clip"]["still"]["terminations"]
    assert record["terminations"] == ";".join(c or "none" for c in causes) and record["episodes"] == 2


@pytest.mark.parametrize("motions", [[], ["still.npz"]])
def test_wrong_in_memory_motions_are_refused(motions):
    with pytest.raises(TypeError, match="MotionClip"):
        evaluate(FeedforwardPolicy(), motions=motions)
