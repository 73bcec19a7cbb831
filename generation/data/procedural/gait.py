"""Leg and trunk segments on a :class:`Timeline`: foot swings, stand, walk, turn, kick, sit, bend."""

from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline

from generation.data.paths import Path, keyframes, minjerk, planar, rot_x, rot_z, wrap
from generation.data.procedural.body import _REST, ANKLE_BACK, ANKLE_SOLE, SIDE, STEP_MAX, TOE, _toe_offset, stance
from generation.data.procedural.timeline import Timeline
from generation.smpl.motion import Y_UP_TO_Z_UP


def heel_off(data: dict[str, np.ndarray], t: np.ndarray, side: int, t_start: float, t_end: float,
             pitch: float) -> None:
    """Raise the heel of a planted foot over [t_start, t_end], pivoting about the planted toe joint."""
    index = max(int(np.count_nonzero(t < t_start)) - 1, 0)
    ankle, yaw = data["ankle"][index, side].copy(), float(data["foot_yaw"][index, side])
    toe = ankle + _toe_offset(side, yaw, 0.0)
    window = t >= t_start
    p = pitch * minjerk((t[window] - t_start) / max(t_end - t_start, 1e-6))
    data["ankle"][window, side] = toe - _toe_offset(side, np.full(len(p), yaw), p)
    data["foot_pitch"][window, side] = p


def _lift_profile(u: np.ndarray) -> np.ndarray:
    """Swing foot height over the swing, 0 to 1 to 0 with zero end velocities, highest early (u = 0.4):
    the foot clears the floor first, then travels forward and sets down."""
    u = np.clip(u, 0.0, 1.0)
    return u**2 * (1 - u) ** 3 / (0.4**2 * 0.6**3)


def _swing_foot(data: dict[str, np.ndarray], t: np.ndarray, side: int, t_lift: float, t_land: float,
                target: np.ndarray, target_yaw: float, clearance: float, heel: float = 0.0,
                heel_time: float = 0.25, relax: bool = True) -> None:
    """Move one planted foot to ``target``: the heel rises by ``heel`` (rad) over ``heel_time`` before
    lift-off (toe pivot), then the foot swings on a minimum-jerk arc ``clearance`` high and lands flat."""
    index = max(int(np.count_nonzero(t < t_lift)) - 1, 0)
    start = data["ankle"][index, side].copy()
    start_yaw = float(data["foot_yaw"][index, side])
    start_pitch = 0.0
    if heel > 0:
        heel_off(data, t, side, t_lift - heel_time, t_lift, heel)
        start = start + _toe_offset(side, start_yaw, 0.0) - _toe_offset(side, start_yaw, heel)
        start_pitch = heel
    target_yaw = start_yaw + wrap(target_yaw - start_yaw)
    u = (t - t_lift) / (t_land - t_lift)
    moving = u > 0
    w = minjerk(u[moving])
    pos = start + (target - start) * w[:, None]
    pos[:, 2] += clearance * _lift_profile(u[moving])
    data["ankle"][moving, side] = pos
    data["foot_yaw"][moving, side] = start_yaw + (target_yaw - start_yaw) * w
    data["foot_pitch"][moving, side] = start_pitch * (1 - minjerk(u[moving] / 0.5))
    # Mid swing the ankle relaxes (foot following the shin, toes slightly pointed), flat again to land.
    data["foot_relax"][moving, side] = np.sin(np.pi * np.clip(u[moving], 0, 1)) ** 2 if relax else 0.0
    data["foot_point"][moving, side] = np.deg2rad(5.0)


def stand(tl: Timeline, seconds: float, sway: float = 0.008, look: float = 0.0, breathe: bool = True) -> None:
    """Stand (or stay seated) with a slow weight shift, breathing and an optional look around."""
    n = tl.count(seconds)
    data, t = tl.block(n)
    envelope = minjerk(t / 0.6) * minjerk((t[-1] - t) / 0.6) if n > 2 else np.zeros(n)
    rng = tl.rng
    if sway:
        phase = rng.uniform(0, 2 * np.pi)
        period = rng.uniform(2.5, 4.5)
        lateral = sway * np.sin(2 * np.pi * t / period + phase) * envelope
        data["pelvis"][:, :2] += planar(data["heading"], np.stack((0 * t, lateral, 0 * t), -1))[:, :2]
    if breathe:
        data["spine_flex"] += np.deg2rad(1.0) * np.sin(2 * np.pi * t / rng.uniform(3.0, 4.5)) * envelope
    if look:
        data["neck_yaw"] += look * np.sin(2 * np.pi * t / rng.uniform(3.5, 6.0) + rng.uniform(0, 6)) * envelope
        data["neck_pitch"] += 0.3 * look * np.sin(2 * np.pi * t / rng.uniform(4.0, 7.0)) * envelope
    tl.append(data)


def _foot_on_path(path: Path, s: float, side: int, half_width: float) -> np.ndarray:
    xy = path.point(s) + SIDE[side] * half_width * path.left(s) - ANKLE_BACK * path.forward(s)
    return np.append(xy, ANKLE_SOLE[side])


def walk(tl: Timeline, path: Path, end: str = "close", support: int | None = None, lean: float | None = None,
         first: int | None = None) -> dict[str, float]:
    """Walk along ``path`` (starting at the current pelvis position and heading).

    end="close": the trailing foot closes beside the leading one and the pelvis stops at the
    path's end. end="support": the walk stops on the ``support`` foot's final footfall with the
    other foot planted a step behind (for a kick). Returns the step length and time used.
    """
    style = tl.style
    length = path.length
    n = max(int(round(length / style.step_length)), int(np.ceil(length / STEP_MAX)), 1)
    step = length / n
    period = style.step_time
    swing = style.swing_fraction * period
    double = period - swing
    pre = 0.3
    if end == "support":
        if support is None:
            raise ValueError("end='support' needs the support foot")
        first = support if n % 2 == 1 else 1 - support
    elif first is None:
        first = int(tl.rng.integers(2))
    lean = style.lean if lean is None else lean
    heading0 = float(tl.last("heading"))
    offset = 2 * np.pi * np.round((heading0 - path.heading(0.0)) / (2 * np.pi))

    falls = []  # (side, s, t_lift)
    for k in range(1, n + 1):
        side = first if k % 2 == 1 else 1 - first
        falls.append((side, k * step, pre + (k - 1) * period))
    if end == "close":
        falls.append((1 - falls[-1][0], length, pre + n * period))
    t_end = falls[-1][2] + swing + (0.45 if end == "close" else double)
    frames = tl.count(t_end)
    data, t = tl.block(frames)

    # Pelvis progress: midway between the feet in each double support, still at both ends.
    key_t, key_s = [0.0, pre], [0.0, 0.0]
    previous = 0.0
    for _side, s, t_lift in falls[:n]:
        key_t.append(t_lift + swing + 0.5 * double)
        key_s.append(0.5 * (s + previous))
        previous = s
    if end == "close":
        key_t.append(t_end)
        key_s.append(length)
    else:
        key_t.append(t_end)
        key_s.append(key_s[-1] + 0.5 * double * step / period)
    progress = keyframes(key_t, key_s, t)

    # Feet: each swing starts with a heel rise scaled by how far the foot trails the pelvis at lift-off.
    foot_s = [0.0, 0.0]
    for side, s, t_lift in falls:
        trailing = float(keyframes(key_t, key_s, np.array([t_lift]))[0]) - foot_s[side]
        heel = np.deg2rad(50.0) * float(np.clip((trailing - 0.05) / 0.3, 0.0, 1.0))
        target = _foot_on_path(path, s, side, style.half_width)
        _swing_foot(data, t, side, t_lift, t_lift + swing, target, float(path.heading(s) + offset), style.clearance,
                    heel=heel, heel_time=min(0.4, 0.75 * period))
        foot_s[side] = s
    if end == "support":
        trailing = key_s[-1] - foot_s[1 - support]
        heel = np.deg2rad(50.0) * float(np.clip((trailing - 0.05) / 0.3, 0.0, 1.0))
        heel_off(data, t, 1 - support, t_end - min(0.4, 0.75 * period), t_end, heel)

    # Lateral sway towards the stance foot, pelvic rotation and list, each step.
    sway_t, sway_v, yaw_t, yaw_v, roll_t, roll_v = [0.0, pre], [0.0, 0.0], [0.0, pre], [0.0, 0.0], [0.0], [0.0]
    for k, (side, _s, t_lift) in enumerate(falls[:n]):
        scale = 0.6 if k in (0, n - 1) else 1.0
        sway_t += [t_lift + 0.5 * swing, t_lift + swing + 0.5 * double]
        sway_v += [-SIDE[side] * style.sway * scale, 0.0]
        yaw_t.append(t_lift + swing)
        yaw_v.append(-SIDE[side] * style.pelvis_rotation * scale * step / 0.6)
        roll_t.append(t_lift + 0.5 * swing)
        roll_v.append(SIDE[side] * np.deg2rad(2.0) * scale)
    for keys_t, keys_v in ((sway_t, sway_v), (yaw_t, yaw_v), (roll_t, roll_v)):
        keys_t.append(t_end)
        keys_v.append(0.0)
    lateral = keyframes(sway_t, sway_v, t)
    data["pelvis"][:, :2] = path.point(progress) + lateral[:, None] * path.left(progress)
    data["heading"] = path.heading(progress) + offset
    speed = np.gradient(progress, 1.0 / tl.fps) / (step / period)
    envelope = np.clip(speed, 0.0, 1.0)
    data["yaw_osc"] = keyframes(yaw_t, yaw_v, t)
    data["roll"] = keyframes(roll_t, roll_v, t)
    data["pitch"] = data["pitch"] + lean * envelope
    data["spine_twist"] = -1.2 * data["yaw_osc"]
    data["spine_flex"] = data["spine_flex"] + np.deg2rad(2.0) * envelope
    if end == "close":
        # End exactly on the path's end pose.
        data["pelvis"][-1, :2] = path.point(length)
    tl.append(data)
    return {"step_length": step, "step_time": period, "steps": n}


def turn(tl: Timeline, heading: float | None = None, delta: float | None = None,
         step_angle: float = np.deg2rad(55.0)) -> None:
    """Stepping turn in place to ``heading`` (by the shorter way) or by the signed angle ``delta``: the foot
    on the turning side opens, the other follows, as many times as needed for steps of at most ``step_angle``."""
    style = tl.style
    heading0 = float(tl.last("heading"))
    if delta is None:
        delta = float(wrap(heading - heading0))
    if abs(delta) < 1e-3:
        return
    count = int(np.ceil(abs(delta) / step_angle))
    each = delta / count
    swing, double = 0.33, 0.08
    lead = 0 if delta > 0 else 1
    center = tl.last("pelvis")[:2]
    plan = []
    t0 = 0.15
    for i in range(count):
        new_heading = heading0 + (i + 1) * each
        feet = stance(center, new_heading, style.half_width)
        for j, side in enumerate((lead, 1 - lead)):
            t_lift = t0 + (2 * i + j) * (swing + double)
            plan.append((side, t_lift, feet[side], new_heading))
    t_end = plan[-1][1] + swing + 0.25
    data, t = tl.block(tl.count(t_end))
    sway_t, sway_v = [0.0], [0.0]
    for side, t_lift, target, new_heading in plan:
        _swing_foot(data, t, side, t_lift, t_lift + swing, target, new_heading, 0.07, relax=False)
        sway_t += [t_lift + 0.5 * swing, t_lift + swing + 0.5 * double]
        sway_v += [-SIDE[side] * 0.012, 0.0]
    sway_t.append(t_end)
    sway_v.append(0.0)
    data["heading"] = heading0 + data["foot_yaw"].mean(axis=1) - tl.last("foot_yaw").mean()
    lateral = keyframes(sway_t, sway_v, t)
    data["pelvis"][:, :2] = center + planar(data["heading"], np.stack((0 * t, lateral, 0 * t), -1))[:, :2]
    tl.append(data)


def kick(tl: Timeline, ball: np.ndarray, radius: float, direction: float, foot: int) -> None:
    """Kick from the walk's last footfall (support foot planted beside the ball, kicking foot behind):
    back swing, the foot accelerates through the back of the ball, follows through, and comes back down
    beside the support foot, a little behind the ball's spot."""
    style = tl.style
    support = 1 - foot
    fwd = np.array([np.cos(direction), np.sin(direction), 0.0])
    ball3 = np.array([ball[0], ball[1], radius])
    start = tl.last("ankle")
    support_pos = start[support]
    toe_pitch = np.deg2rad(30.0)
    toe_offset = (rot_z(direction) @ Y_UP_TO_Z_UP @ rot_x(toe_pitch)) @ _REST[TOE[foot]]
    toe_contact = ball3 - fwd * (radius + 0.01)
    toe_contact[2] = max(0.065, 0.6 * radius)
    ball_floor = ball3 * np.array([1, 1, 0])
    along_support = float((support_pos - ball_floor) @ fwd)
    back_swing = ball_floor + fwd * (along_support - 0.32) + np.array([0, 0, 0.26])
    follow = ball_floor + fwd * 0.32 + np.array([0, 0, 0.30])
    land = support_pos + planar(direction, np.array([-0.18, -SIDE[support] * 2 * style.half_width, 0.0]))
    land[2] = ANKLE_SOLE[foot]
    key_t = np.array([0.0, 0.30, 0.50, 0.64, 1.15])
    keys = np.stack((start[foot], back_swing, toe_contact - toe_offset, follow, land))
    pitches = np.array([float(tl.last("foot_pitch")[foot]), np.deg2rad(25.0), toe_pitch, np.deg2rad(15.0), 0.0])
    t_end = 1.6
    data, t = tl.block(tl.count(t_end))
    spline = CubicSpline(key_t, keys, bc_type="clamped")
    pitch_spline = CubicSpline(key_t, pitches, bc_type="clamped")
    active = t <= key_t[-1]
    data["ankle"][active, foot] = spline(t[active])
    data["foot_pitch"][active, foot] = pitch_spline(t[active])
    data["ankle"][~active, foot] = land
    data["foot_pitch"][~active, foot] = 0.0
    # The ankle relaxes through the swing (toes pointed), the foot flat again to land.
    data["foot_relax"][:, foot] = minjerk(t / 0.25) * (1 - minjerk((t - 0.75) / 0.35))
    data["foot_point"][:, foot] = np.deg2rad(25.0)
    start_yaw = float(tl.last("foot_yaw")[foot])
    data["foot_yaw"][:, foot] = start_yaw + wrap(direction - start_yaw) * minjerk(t / 0.4)
    tl.events["kick_contact"] = tl.frames - 1 + int(round(0.50 * tl.fps))

    # Pelvis: over the support foot through the kick, leaning back a little, then centred again.
    pelvis0 = tl.last("pelvis")
    over_support = support_pos[:2] + planar(direction, np.array([ANKLE_BACK - 0.04, -SIDE[support] * 0.03, 0]))[:2]
    final_center = 0.5 * (support_pos[:2] + land[:2]) + fwd[:2] * ANKLE_BACK
    key_pt = [0.0, 0.3, 0.55, 1.15, t_end]
    xy = np.stack((pelvis0[:2], over_support, over_support + 0.05 * fwd[:2], final_center, final_center))
    z = [pelvis0[2], style.stand_height - 0.03, style.stand_height - 0.04, style.stand_height, style.stand_height]
    data["pelvis"] = np.concatenate((keyframes(key_pt, xy, t), keyframes(key_pt, z, t)[:, None]), axis=1)
    heading0 = float(tl.last("heading"))
    target_heading = heading0 + wrap(direction - heading0)
    data["heading"] = heading0 + (target_heading - heading0) * minjerk(t / 0.5)
    spin = SIDE[foot] * np.deg2rad(-8.0)
    data["yaw_osc"] = keyframes([0.0, 0.3, 0.55, 1.15], [float(tl.last("yaw_osc")), -spin, spin, 0.0], t)
    data["pitch"] = keyframes([0.0, 0.5, 1.2], [float(tl.last("pitch")), np.deg2rad(-6.0), 0.0], t)
    data["roll"] = keyframes([0.0, 0.5, 1.2], [float(tl.last("roll")), SIDE[support] * np.deg2rad(3.0), 0.0], t)
    data["spine_twist"] = -1.0 * data["yaw_osc"]
    data["spine_flex"] = keyframes([0.0, 0.5, 1.2], [float(tl.last("spine_flex")), np.deg2rad(4.0), 0.0], t)
    tl.append(data)


def sit_down(tl: Timeline, seat_xy: np.ndarray, pelvis_height: float, seconds: float) -> None:
    """Lower the pelvis backwards onto the seat (hips and knees flexing to about 90 degrees), the trunk
    leaning forward on the way down and upright again once seated. Starts standing, facing away."""
    n = tl.count(seconds)
    data, t = tl.block(n)
    p0 = tl.last("pelvis")
    u = [0.0, 0.3, 0.65, 1.0]
    times = [seconds * x for x in u]
    back = np.array([0.0, 0.15, 0.75, 1.0])
    down = np.array([0.0, 0.12, 0.85, 1.0])
    xy = p0[:2] + back[:, None] * (np.asarray(seat_xy) - p0[:2])
    z = p0[2] + down * (pelvis_height - p0[2])
    data["pelvis"] = np.concatenate((keyframes(times, xy, t), keyframes(times, z, t)[:, None]), axis=1)
    data["pitch"] = keyframes(times, np.deg2rad([0.0, 22.0, 30.0, 4.0]) + tl.last("pitch") * np.array([1, 0, 0, 0]), t)
    data["spine_flex"] = keyframes(times, np.deg2rad([0.0, 12.0, 18.0, 6.0]) + tl.last("spine_flex") * np.array(
        [1, 0, 0, 0]), t)
    tl.events["seated"] = tl.frames - 1 + n
    tl.append(data)


def bend_pose(center: np.ndarray, heading: float, depth: float, stand_height: float) -> dict[str, np.ndarray]:
    """Channel values of a forward bend of ``depth`` in [0, 1] (0 standing, 1 deepest) at a standing spot."""
    depth = np.asarray(depth, dtype=float)
    fwd = np.array([np.cos(heading), np.sin(heading)])
    xy = np.asarray(center, dtype=float)[:2] - np.multiply.outer(0.2 * depth, fwd)
    z = stand_height - 0.42 * depth
    return {"pelvis": np.concatenate((xy, z[..., None]), axis=-1), "pitch": np.deg2rad(38.0) * depth,
            "spine_flex": np.deg2rad(46.0) * depth, "neck_pitch": np.deg2rad(12.0) * depth}


def _blend_to(tl: Timeline, seconds: float, values: dict[str, np.ndarray]) -> None:
    """Minimum-jerk blend of the given channels from their current values to ``values``."""
    n = tl.count(seconds)
    data, t = tl.block(n)
    w = minjerk(t / seconds)
    for name, value in values.items():
        start = tl.last(name)
        data[name] = start + np.multiply.outer(w, np.asarray(value) - start)
    tl.append(data)
