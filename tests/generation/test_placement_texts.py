"""Placement texts: where the prop and the goal are, in words, for the placement-aware evaluator."""

from __future__ import annotations

import json

import numpy as np
import pytest

from generation.data.instructions import placement_phrase
from generation.data.procedural import generate
from generation.data.reader import DatasetError, read_motions, read_split, row_motion, row_texts
from generation.data.scene import Pose2D, Scene
from generation.data.scene_props import scene_from_dict
from generation.smpl.motion import forward_kinematics


def _sofa(start: Pose2D, xy) -> Scene:
    return Scene(task="sit", start=start, object_kind="sofa", object_pose=Pose2D(*xy), object_size=(0.8, 1.6, 0.8),
                 target=tuple(xy), seat_height=0.45)


def test_phrases_against_hand_computed_bearings_and_distances():
    # (2.5, 0.5): 2.55 m rounds to 2.5; atan(0.2) = 11.3 degrees, between 10 and 25.
    assert placement_phrase(_sofa(Pose2D(0, 0), (2.5, 0.5))) == "the sofa is 2.5 metres away slightly to your left"
    # Facing +y, a ball at (1, 3): 3.16 m rounds to 3; atan2(3, 1) - 90 = -18.4 degrees.
    ball = Scene(task="kick_ball", start=Pose2D(0, 0, np.pi / 2), object_kind="ball", object_pose=Pose2D(1, 3),
                 object_size=(0.22,) * 3, side="left")
    assert placement_phrase(ball) == "the ball is 3 metres away slightly to your right"
    box = Scene(task="carry_box", start=Pose2D(0, 0), object_kind="box", object_pose=Pose2D(1.5, -1.0),
                object_size=(0.3, 0.3, 0.3), target=(3.0, 0.0))
    assert placement_phrase(box) == ("the box is 2 metres away ahead on your right, "
                                     "put it down 3 metres away straight ahead")
    marker = Scene(task="navigate", start=Pose2D(0, 0), target=(0.0, 2.0))
    assert placement_phrase(marker) == "the goal is 2 metres away ahead on your left"
    assert placement_phrase(Scene(task="idle", start=Pose2D(0, 0))) == ""


def _obstacle(y: float) -> Scene:
    return Scene(task="avoid_obstacle", start=Pose2D(0, 0), object_kind="obstacle", object_pose=Pose2D(2.0, y),
                 object_size=(0.4, 0.4, 0.5), target=(4.0, 0.0))


def test_obstacle_side_is_the_side_the_procedural_walker_keeps_it_on():
    assert placement_phrase(_obstacle(0.03)) == "the obstacle is 2 metres away straight ahead, stop 4 metres away straight ahead"
    for y, side in ((0.2, "left"), (-0.2, "right")):
        scene = _obstacle(y)
        assert f"keep it on your {side}," in placement_phrase(scene)
        pelvis = forward_kinematics(generate(scene, np.random.default_rng(0)).to_z_up())[0][:, 0]
        beside = pelvis[np.argmin(np.abs(pelvis[:, 0] - 2.0)), 1]  # the pelvis's y where it passes x = 2
        assert (beside < y) == (side == "left"), (y, beside)


def test_rows_get_placement_texts_and_keep_their_instructions(small_dataset):
    rows = read_split(small_dataset, "test", columns=["instruction", "paraphrases", "scene", "fps", "pose", "trans"],
                      sources=["ego_interaction"])
    row = rows[0]
    phrase = placement_phrase(scene_from_dict(json.loads(row["scene"])["layout"]))
    assert phrase.startswith("the ")
    assert row_texts(row) == row["paraphrases"]
    assert row_texts(row, "placement") == [f"{t}; {phrase}" for t in row["paraphrases"]]
    motion = row_motion(row, "placement")
    assert motion.text == f"{row['instruction']}; {phrase}" and motion.texts == row_texts(row, "placement")
    placed = read_motions(small_dataset, "test", texts="placement")
    plain = read_motions(small_dataset, "test")
    assert [m.name for m in placed] == [m.name for m in plain]
    for a, b in zip(placed, plain, strict=True):
        assert len(a.texts) == len(b.texts)
        assert all(t.startswith(u) for t, u in zip(a.texts, b.texts, strict=True))
        np.testing.assert_array_equal(a.pose, b.pose)
    assert any(a.texts != b.texts for a, b in zip(placed, plain, strict=True))
    with pytest.raises(DatasetError, match="scene column"):
        row_texts({"instruction": "sit", "paraphrases": ["sit"]}, "placement")
    with pytest.raises(DatasetError, match="unknown texts"):
        read_motions(small_dataset, "test", texts="layout")
