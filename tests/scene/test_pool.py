"""The prop pool: templates resized per sub-environment collide as a freshly compiled prop would,
parked templates touch nothing, and a free prop behaves as a physical object (lifted by two hands)."""

from __future__ import annotations

import copy

import mujoco
import numpy as np
import pytest

from zerowbc_envs.robots import g1, g1_data
from zerowbc_envs.scene.layout import SceneSpec, add_scene
from zerowbc_envs.scene.pool import PARK_ORIGIN, PoolLayout, PropPool, add_pool, refit_bvh
from zerowbc_envs.scene.props import PropSpec

CHAIR_STYLES = ("four_legs", "pedestal", "armchair", "sled")
OBSTACLE_SHAPES = ("block", "cylinder", "pillar", "barrier", "cone")


def _floor_spec() -> mujoco.MjSpec:
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=(0, 0, 0.05))
    return spec


def _placed(model: mujoco.MjModel, layout: PoolLayout, props, data: mujoco.MjData | None = None) -> mujoco.MjData:
    """``model`` given ``props`` (slot order) and a data placed accordingly (after mj_setConst)."""
    layout.apply(model, props)
    data = data or mujoco.MjData(model)
    mujoco.mj_setConst(model, data)
    mujoco.mj_resetData(model, data)
    mocap_pos, mocap_quat = data.mocap_pos.copy(), data.mocap_quat.copy()
    layout.place(props, data.qpos, data.qvel, mocap_pos, mocap_quat)
    data.mocap_pos[:], data.mocap_quat[:] = mocap_pos, mocap_quat
    return data


def _contacts(data: mujoco.MjData) -> np.ndarray:
    """(n, 7) position, distance and |normal| of every contact (geom ids differ between the models)."""
    return np.array([np.concatenate((c.pos, [c.dist], np.abs(c.frame[:3]))) for c in data.contact[:data.ncon]])


def test_pool_is_sized_from_the_busiest_scene_and_refuses_more():
    scenes = [SceneSpec((PropSpec("box"), PropSpec("box", x=1.0))), None,
              SceneSpec((PropSpec("box"), PropSpec("sofa", x=2.0, size=(0.9, 1.8, 0.85), seat_height=0.42)))]
    pool = PropPool.from_scenes(scenes)
    assert pool.counts == (("box", 2), ("sofa", 1))
    assert pool.body_names == ("pool_box0", "pool_box1", "pool_sofa0")
    assert pool.slot_props(scenes[2]) == [scenes[2].props[0], None, scenes[2].props[1]]
    with pytest.raises(ValueError, match=r"names 3 'box' props but the scene pool holds 2"):
        pool.assign(SceneSpec((PropSpec("box"),) * 3))
    with pytest.raises(ValueError, match="unknown prop kind"):
        PropPool({"table": 1})
    with pytest.raises(ValueError, match="non-negative integer"):
        PropPool({"box": -1})
    assert PropPool.from_scenes([None]).is_empty


def test_refit_reproduces_the_compiled_bounding_volumes():
    spec = g1.build_g1_spec()
    props = tuple(PropSpec("chair", x=2.0 * i, size=(0.5, 0.55, 0.9), seat_height=0.45, style=s, yaw=0.4 * i)
                  for i, s in enumerate(CHAIR_STYLES))
    add_scene(spec, SceneSpec(props + (PropSpec("obstacle", x=-2, size=(0.4, 0.4, 0.7), style="cone"),)),
              with_room=False)
    model = spec.compile()
    refitted = copy.copy(model)
    refitted.bvh_aabb[:] = 0.0
    for body in range(model.nbody):
        refit_bvh(refitted, body)
    np.testing.assert_allclose(refitted.bvh_aabb, model.bvh_aabb, atol=1e-12)


@pytest.mark.parametrize("trial", range(5))
def test_resized_props_collide_exactly_like_a_freshly_compiled_scene(trial):
    """The robot crouches into props of random sizes: every contact (position, depth, normal) equals
    the contact of a model compiled with those props, though the pool was compiled once at other sizes."""
    rng = np.random.default_rng(trial)
    pool = PropPool({"sofa": 1, "chair": 1, "box": 1, "obstacle": 1})
    spec = g1.build_g1_spec()
    add_pool(spec, pool)
    base = spec.compile()
    layout = PoolLayout(base, pool)
    props = SceneSpec((
        PropSpec("sofa", x=0.25, y=rng.uniform(-0.3, 0.3), yaw=rng.uniform(-1, 1),
                 size=(rng.uniform(0.7, 1.2), rng.uniform(1.2, 2.4), 0.85), seat_height=rng.uniform(0.35, 0.5)),
        PropSpec("chair", x=-0.3, y=0.3, yaw=rng.uniform(-3, 3), size=(0.5, 0.5, 0.9), seat_height=0.45,
                 style=CHAIR_STYLES[trial % 4]),
        PropSpec("box", x=0.3, y=-0.2, size=tuple(rng.uniform(0.3, 0.45, 3))),
        PropSpec("obstacle", x=-0.2, y=-0.3, size=(0.4, 0.4, rng.uniform(0.3, 1.2)), style=OBSTACLE_SHAPES[trial]),
    ))
    fresh_spec = g1.build_g1_spec()
    add_scene(fresh_spec, props, with_room=False)
    fresh = fresh_spec.compile()
    model = copy.copy(base)
    data = _placed(model, layout, pool.slot_props(props))
    fresh_data = mujoco.MjData(fresh)
    joint_pos = g1_data.default_joint_pos() + rng.uniform(-0.3, 0.3, 29)
    for m, d in ((model, data), (fresh, fresh_data)):
        idx = g1.G1Indices.from_model(m)
        d.qpos[idx.root_qpos] = (0.0, 0.0, 0.6, 1.0, 0.0, 0.0, 0.0)
        d.qpos[idx.joint_qpos] = joint_pos
        mujoco.mj_forward(m, d)
    ours, theirs = _contacts(data), _contacts(fresh_data)
    assert len(ours) == len(theirs) > 10
    gap = np.abs(ours[:, None, :] - theirs[None, :, :]).max(axis=-1)
    assert gap.min(axis=1).max() < 1e-9 and gap.min(axis=0).max() < 1e-9


def test_a_resized_prop_collides_at_its_new_size_and_stale_bounds_would_miss_it():
    """A ball rests 0.8 m from the centre of a platform grown from its compiled size to 2 m x 2 m.

    With only geom_size changed (rbound, aabb and the BVH left as compiled) the broadphase drops
    the pair and the ball falls through; the pool updates all of them.
    """
    pool = PropPool({"ball": 1, "platform": 1})
    spec = _floor_spec()
    add_pool(spec, pool)
    base = spec.compile()
    layout = PoolLayout(base, pool)
    platform = PropSpec("platform", size=(2.0, 2.0, 0.2))
    ball = PropSpec("ball", x=0.8, size=(0.22, 0.22, 0.22))
    props = [ball, platform]
    model = copy.copy(base)
    data = _placed(model, layout, props)
    ball_z = 0.2 + 0.11 - 0.002  # resting on the platform's top
    data.qpos[layout.slots[0].qpos + 2] = ball_z
    mujoco.mj_forward(model, data)
    ball_body, platform_body = (slot.body for slot in layout.slots)
    touching = {tuple(sorted(model.geom_bodyid[c.geom])) for c in data.contact[:data.ncon]}
    assert tuple(sorted((ball_body, platform_body))) in touching
    for _ in range(200):
        mujoco.mj_step(model, data)
    assert data.xpos[ball_body][2] == pytest.approx(0.31, abs=0.005)  # held up by the resized top

    stale = copy.copy(base)
    layout.apply(stale, props)
    for name in ("geom_rbound", "geom_aabb", "bvh_aabb"):
        getattr(stale, name)[:] = getattr(base, name)  # as compiled: a 5 cm template
    stale_data = mujoco.MjData(stale)
    stale_data.qpos[:], stale_data.mocap_pos[:] = data.qpos, data.mocap_pos
    stale_data.qpos[layout.slots[0].qpos:layout.slots[0].qpos + 3] = (0.8, 0.0, ball_z)
    mujoco.mj_forward(stale, stale_data)
    assert not any({ball_body, platform_body} == set(stale.geom_bodyid[c.geom]) for c in stale_data.contact[:stale_data.ncon])


def test_parked_props_are_far_away_inert_and_touch_nothing():
    pool = PropPool({"box": 1, "sofa": 1, "ball": 1})
    spec = _floor_spec()
    add_pool(spec, pool)
    model = spec.compile()
    layout = PoolLayout(model, pool)
    data = _placed(model, layout, [None, None, None])
    mujoco.mj_forward(model, data)
    start = data.xpos.copy()
    for _ in range(400):  # 2 s
        mujoco.mj_step(model, data)
    assert data.ncon == 0
    bodies = [slot.body for slot in layout.slots]
    np.testing.assert_allclose(data.xpos[bodies], start[bodies], atol=1e-9)  # free ones float, gravity-compensated
    assert np.all(data.xpos[bodies][:, 2] == PARK_ORIGIN[2])
    assert len({tuple(p) for p in data.xpos[bodies]}) == 3  # spread apart


def test_box_squeezed_between_two_hands_rises_with_them():
    """Two hands (free bodies welded to mocap targets, so they move with real velocities) squeeze a
    1.5 kg pool box from its sides and rise 0.3 m in 1 s: the box rises with them, upright."""
    half, pad, squeeze, rise = 0.15, 0.02, 0.01, 0.3
    pool = PropPool({"box": 1})
    spec = _floor_spec()
    add_pool(spec, pool)
    for side in (1, -1):
        y = side * (half + pad + 0.05)
        spec.worldbody.add_body(name=f"target{side}", mocap=True, pos=(0, y, half))
        hand = spec.worldbody.add_body(name=f"hand{side}", pos=(0, y, half))
        hand.add_freejoint()
        hand.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=(0.08, pad, 0.08), mass=0.5)
        weld = spec.add_equality(type=mujoco.mjtEq.mjEQ_WELD, name1=f"hand{side}", name2=f"target{side}",
                                 objtype=mujoco.mjtObj.mjOBJ_BODY)
        weld.data = [0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 1, 1]  # hand frame on the target frame
    model = spec.compile()
    layout = PoolLayout(model, pool)
    data = _placed(model, layout, [PropSpec("box", size=(2 * half,) * 3, mass=1.5)])
    mujoco.mj_forward(model, data)
    box = layout.slots[0].body
    hand = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "hand1")
    targets = [model.body_mocapid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"target{s}")] for s in (1, -1)]
    steps = lambda seconds: int(round(seconds / model.opt.timestep))  # noqa: E731

    def move(gap: float, z: float) -> None:
        for side, target in zip((1, -1), targets):
            data.mocap_pos[target] = (0.0, side * (half + pad - gap), z)

    for k in range(steps(0.5)):  # close in over 0.3 s, then hold
        move(-0.05 + (0.05 + squeeze) * min(1.0, (k + 1) / steps(0.3)), half)
        mujoco.mj_step(model, data)
    box_start, hand_start = data.xpos[box][2], data.xpos[hand][2]
    assert box_start == pytest.approx(half, abs=0.003)  # still on the floor
    for k in range(steps(1.0)):
        move(squeeze, half + rise * (k + 1) / steps(1.0))
        mujoco.mj_step(model, data)
    for _ in range(steps(0.5)):
        mujoco.mj_step(model, data)
    hand_rise, box_rise = data.xpos[hand][2] - hand_start, data.xpos[box][2] - box_start
    assert hand_rise == pytest.approx(rise, abs=0.01)
    assert box_rise == pytest.approx(hand_rise, abs=0.02)
    assert abs(data.xquat[box][0]) > 0.995  # lifted level, not tipped
