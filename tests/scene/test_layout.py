"""Scenes as data: JSON round trip and one-line errors for bad input."""

from __future__ import annotations

import numpy as np
import pytest

from zerowbc_envs.scene.layout import MAX_SCENE_PROPS, RoomStyle, SceneSpec
from zerowbc_envs.scene.props import PropSpec


def _scene() -> SceneSpec:
    return SceneSpec(
        props=(PropSpec("sofa", x=-1.2, y=0.3, yaw=0.5, size=(0.9, 1.8, 0.85), seat_height=0.42, color="blue"),
               PropSpec("chair", x=1.0, size=(0.5, 0.5, 0.9), seat_height=0.45, style="sled"),
               PropSpec("box", x=0.6, size=(0.3, 0.35, 0.4), mass=2.5, color="brown"),
               PropSpec("ball", y=1.0, size=(0.22, 0.22, 0.22))),
        room=RoomStyle.sample(np.random.default_rng(3)),
    )


def test_json_round_trip_is_exact():
    scene = _scene()
    text = scene.to_json()
    assert SceneSpec.from_json(text) == scene
    assert SceneSpec.from_json(SceneSpec().to_json()) == SceneSpec()
    assert SceneSpec.from_json('{"props": [{"kind": "box"}]}') == SceneSpec((PropSpec("box"),))  # defaults fill in


@pytest.mark.parametrize(("text", "message"), [
    ("{", "not valid JSON"),
    ("[]", "expected a JSON object"),
    ('{"props": {}}', "'props' must be a list"),
    ('{"walls": 1}', "unknown keys"),
    ('{"props": [{"x": 1}]}', r"props\[0\]: missing 'kind'"),
    ('{"props": [{"kind": "table"}]}', "unknown prop kind"),
    ('{"props": [{"kind": "box", "x": "1"}]}', r"props\[0\].x: expected a finite number"),
    ('{"props": [{"kind": "box", "x": 1e999}]}', "expected a finite number"),
    ('{"props": [{"kind": "box", "x": NaN}]}', "NaN is not a number"),
    ('{"props": [{"kind": "box", "size": [1, 2]}]}', "expected 3 numbers"),
    ('{"props": [{"kind": "box", "size": [1, 2, -3]}]}', "size must be three positive numbers"),
    ('{"props": [{"kind": "sofa", "size": [1, 2, 0.8]}]}', "seat_height must lie between"),
    ('{"props": [{"kind": "box", "colour": "red"}]}', "unknown keys"),
    ('{"room": {"walls": "yes"}}', r"room.walls: expected true or false"),
    ('{"room": {"light_pos": []}}', "at least one light"),
    ('{"room": {"light_pos": [[0, 0]]}}', "expected 3 numbers"),
])
def test_bad_scene_json_is_one_clear_line(text, message):
    with pytest.raises(ValueError, match=message) as error:
        SceneSpec.from_json(text)
    assert "\n" not in str(error.value)


def test_scene_size_limits():
    with pytest.raises(ValueError, match=f"at most {MAX_SCENE_PROPS} props"):
        SceneSpec.from_json('{"props": [' + ",".join(['{"kind": "box"}'] * (MAX_SCENE_PROPS + 1)) + "]}")
    with pytest.raises(ValueError, match="at most"):
        SceneSpec.from_json(" " * 2_000_000)
    with pytest.raises(ValueError, match="PropSpec"):
        SceneSpec(props=("box",))


def test_a_marker_is_seen_but_not_felt():
    import mujoco
    import numpy as np

    from zerowbc_envs.scene.layout import SceneSpec, build_scene_model
    from zerowbc_envs.scene.props import PropSpec, prop_geom_ids

    marker = PropSpec("marker", 0.0, 0.0, 0.0, (0.5, 0.5, 0.005), color="red")
    ball = PropSpec("ball", 0.0, 0.0, 0.0, (0.22, 0.22, 0.22), color="white")
    scene = SceneSpec((marker, ball))
    model = build_scene_model(scene, (64, 64))
    data = mujoco.MjData(model)
    geoms = prop_geom_ids(model, scene.body_names()[0])
    assert model.geom_contype[geoms].max() == 0 and model.geom_conaffinity[geoms].max() == 0
    assert model.geom_rgba[geoms, 3].min() > 0  # visible
    mujoco.mj_step(model, data, 400)  # 2 s: the ball settles on the floor through the marker
    ball_z = data.xpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, scene.body_names()[1])][2]
    assert abs(ball_z - 0.11) < 2e-3
    assert not any(np.isin([c.geom1, c.geom2], geoms).any() for c in data.contact[:data.ncon])
