"""A clip names its scene: stored as JSON in the .npz, optional, validated on load."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from support.tracking import turning_clip

from zerowbc_envs.motion.clip import FORMAT_VERSION, MotionClip, MotionFormatError
from zerowbc_envs.motion.library import MotionLibrary
from zerowbc_envs.motion.resample import resample
from zerowbc_envs.scene.layout import SceneSpec
from zerowbc_envs.scene.props import PropSpec

SCENE = SceneSpec((PropSpec("sofa", x=-1.0, size=(0.9, 1.8, 0.85), seat_height=0.42),
                   PropSpec("ball", x=1.0, size=(0.22, 0.22, 0.22))))


@pytest.fixture(scope="module")
def clip():
    return dataclasses.replace(turning_clip(frames=20, name="sit_down"), scene=SCENE)


def test_scene_round_trips_through_the_npz(clip, tmp_path):
    path = clip.save(tmp_path / "sit_down.npz")
    with np.load(path, allow_pickle=False) as data:  # plain data: no object arrays
        assert data["scene_json"].dtype.kind == "U"
        assert int(data["format_version"]) == FORMAT_VERSION == 1  # an optional key, same version
    loaded = MotionClip.load(path)
    assert loaded.scene == SCENE
    assert MotionLibrary.from_folder(tmp_path)["sit_down"].scene == SCENE  # resampled to 50 fps, scene kept
    assert resample(loaded, 30.0).scene == SCENE


def test_clips_without_a_scene_write_no_key_and_old_files_load(clip, tmp_path):
    bare = dataclasses.replace(clip, scene=None)
    path = bare.save(tmp_path / "bare.npz")
    with np.load(path, allow_pickle=False) as data:
        assert "scene_json" not in data.files  # byte-for-byte the files written before scenes existed
    assert MotionClip.load(path).scene is None


@pytest.mark.parametrize(("value", "message"), [
    ("{not json", "field 'scene_json': scene: not valid JSON"),
    ('{"props": [{"kind": "table"}]}', "field 'scene_json': scene.props\\[0\\]: unknown prop kind"),
    (np.array(["{}", "{}"]), "field 'scene_json' must be one string"),
    (np.array(3.0), "field 'scene_json' must be one string"),
])
def test_bad_scene_json_is_a_one_line_motion_format_error(clip, tmp_path, value, message):
    arrays = clip.to_arrays()
    arrays["scene_json"] = np.asarray(value)
    path = tmp_path / "bad.npz"
    np.savez(path, **arrays)
    with pytest.raises(MotionFormatError, match=message) as error:
        MotionClip.load(path)
    assert "\n" not in str(error.value) and str(path) in str(error.value)


def test_scene_must_be_a_scene_spec(clip):
    with pytest.raises(MotionFormatError, match="field 'scene' must be a SceneSpec"):
        dataclasses.replace(clip, scene={"props": []})
