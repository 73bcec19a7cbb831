"""``zerowbc play``: look at a motion, replayed kinematically or tracked by a policy.

    zerowbc play wave_right                                  # a built-in clip, kinematic replay
    zerowbc play data/clip.npz --out clip.mp4                # a motion file, to a video
    zerowbc play builtin --clip stand --policy feedforward   # the baseline tracking it in the physics
    zerowbc play DIR --clip walk --policy runs/tracker/policy.pt --camera front34

Without ``--policy`` the robot is posed from the clip at each of its frames (qpos from the clip,
forward kinematics, no physics), at the clip's own frame rate. With a policy, the policy runs in the
tracking env from the clip's first frame, and the reference is drawn as a translucent ghost
(:mod:`agents.viz`). Either way the interaction targets are drawn as labelled, colour-coded spheres,
and a clip's props stand where its scene puts them.

With a display (DISPLAY or WAYLAND_DISPLAY set) and no ``--out``, MuJoCo's interactive viewer opens
and plays in real time, then stays open until closed; otherwise the frames go to a video,
``--out`` or ``outputs/play/<clip>.mp4``.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from agents import viz
from agents.shipped import default_policy_spec
from zerowbc_envs import cli as env_cli
from zerowbc_envs.motion.builtin import builtin_names
from zerowbc_envs.motion.clip import unpack_g_inter
from zerowbc_envs.motion.library import MotionLibrary
from zerowbc_envs.robots import g1
from zerowbc_envs.tasks.tracking.rendering import has_display
from zerowbc_envs.tasks.tracking.terminations import episode_end
from zerowbc_envs.utils.atomic import atomic_path

logger = logging.getLogger(__name__)

DEFAULT_OUT_DIR = Path("outputs/play")


@dataclasses.dataclass
class Frame:
    """What a frame draws over the env's data: the reference ghost (its qpos, or None) and the targets (5, 3)."""

    ghost_qpos: np.ndarray | None
    targets: np.ndarray


def add_parser(commands) -> None:
    play = commands.add_parser("play", help="replay a motion kinematically, or run a policy on it; viewer or video")
    play.add_argument("motion", metavar="MOTION",
                      help="a motion file, a folder of them, 'builtin', or the name of a built-in clip")
    play.add_argument("--clip", help="which clip of a folder or of 'builtin' (default: wave_right, else the first)")
    play.add_argument("--policy", help="'feedforward' or a policy file: track the clip in the physics "
                                       f"(default: kinematic replay; the shipped tracker is {default_policy_spec()})")
    play.add_argument("--out", type=Path, help="write this .mp4 instead of opening the viewer")
    play.add_argument("--camera", choices=viz.CAMERAS, default=viz.CAMERAS[0],
                      help="'tracking' (side view following the robot) or 'front34' (front-left, above)")
    play.add_argument("--size", type=env_cli.parse_size, default=env_cli.DEFAULT_SIZE, metavar="HxW",
                      help="video frame size (default: 480x640)")
    play.add_argument("--seconds", type=env_cli.positive_float, help="stop after this many seconds")
    play.add_argument("--seed", type=int, default=0)
    play.add_argument("--no-labels", dest="labels", action="store_false", help="leave out the target labels")
    play.set_defaults(run=cmd_play)


def resolve_motion(spec: str, clip: str | None) -> tuple[MotionLibrary, str]:
    """The library MOTION names and the clip to play; bad input is a :class:`CLIError`."""
    path = Path(spec)
    if path.exists():
        library = env_cli.load_library(path)
    elif spec == "builtin" or spec in builtin_names():
        library = MotionLibrary.builtin()
        if spec != "builtin":
            if clip is not None and clip != spec:
                raise env_cli.CLIError(f"MOTION names the built-in clip {spec!r} but --clip names {clip!r}")
            clip = spec
    else:
        raise env_cli.CLIError(f"no motion file, folder or built-in clip named {spec!r}; built-in clips: "
                               f"{', '.join(builtin_names())}")
    (name,) = env_cli.select_clips(library, clip, every=False)
    return library, name


def kinematic_frames(env, clip_name: str, max_frames: int | None) -> Iterator[Frame]:
    """The clip's frames posed kinematically in the env's model (its props placed by a reset)."""
    base = env.unwrapped
    clip = base.core.clips[base.clip_names.index(clip_name)]
    env.reset(seed=0, options={"clip": clip_name, "start_frame": 0})
    positions = unpack_g_inter(clip.g_inter)[0]
    for t in viz.replay(base.model, base.data, clip, base.core.indices, max_frames):
        yield Frame(None, positions[t])


def policy_frames(env, policy, clip_name: str, seed: int) -> Iterator[Frame]:
    """The policy's episode from the clip's first frame: one frame after the reset and after each step."""
    obs, _ = env.reset(seed=seed, options={"clip": clip_name, "start_frame": 0})
    yield Frame(*viz.reference_frame(env))
    while True:
        obs, _, terminated, truncated, info = env.step(policy(env, obs))
        yield Frame(*viz.reference_frame(env))
        if terminated or truncated:
            end, cause = episode_end(terminated, info["termination"])
            logger.info("%s: %s%s after %d steps", clip_name, end, f" ({cause})" if cause else "",
                        info["motion_episode"]["length"])
            return


def write_video(path: Path, frames: Iterator[Frame], env, camera: str, size: tuple[int, int], fps: float,
                labels: bool) -> int:
    """Render ``frames`` offscreen into the .mp4 ``path`` (atomically); returns the frame count."""
    import imageio.v2 as imageio

    base = env.unwrapped
    renderer = viz.FrameRenderer(base.model, *size, camera=camera, labels=labels)
    count = 0
    try:
        with atomic_path(path) as tmp:
            writer = imageio.get_writer(tmp, format="FFMPEG", fps=fps, codec="libx264", quality=7,
                                        pixelformat="yuv420p", macro_block_size=2, ffmpeg_log_level="error")
            try:
                for frame in frames:
                    writer.append_data(renderer.render(base.data, frame.ghost_qpos, frame.targets, model=base.model))
                    count += 1
            finally:
                writer.close()
    finally:
        renderer.close()
    return count


def show(frames: Iterator[Frame], env, camera: str, fps: float, labels: bool) -> int:
    """MuJoCo's passive viewer, in real time; it stays open on the last frame until the user closes it.
    Returns the number of frames shown."""
    import mujoco
    import mujoco.viewer

    base = env.unwrapped
    ghost, front34 = viz.Ghost(base.model), viz.Front34Camera()
    root = mujoco.mj_name2id(base.model, mujoco.mjtObj.mjOBJ_BODY, g1.ROOT_BODY)
    shown = 0
    with mujoco.viewer.launch_passive(base.model, base.data) as viewer:
        if camera != "front34":
            viewer.cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
            viewer.cam.fixedcamid = mujoco.mj_name2id(base.model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        while viewer.is_running():
            start = time.perf_counter()
            with viewer.lock():  # the next frame changes the data the viewer's thread draws
                frame = next(frames, None)
                if frame is None:
                    break
                if camera == "front34":
                    view = front34.update(base.data.xpos[root], base.data.xquat[root])
                    viewer.cam.type, viewer.cam.lookat[:] = view.type, view.lookat
                    viewer.cam.distance, viewer.cam.azimuth, viewer.cam.elevation = \
                        view.distance, view.azimuth, view.elevation
                viewer.user_scn.ngeom = 0
                viz.decorate(viewer.user_scn, ghost, frame.ghost_qpos, frame.targets, labels)
            viewer.sync()
            shown += 1
            time.sleep(max(0.0, 1.0 / fps - (time.perf_counter() - start)))
        while viewer.is_running():
            time.sleep(0.05)
    return shown


def video_path(out: Path | None, clip_name: str) -> Path:
    path = out or DEFAULT_OUT_DIR / f"{clip_name}.mp4"
    if path.suffix.lower() != ".mp4" or path.is_dir():
        raise env_cli.CLIError(f"--out must name a .mp4 file, got {path}")
    env_cli.writable_folder(path.parent)
    return path


def cmd_play(args: argparse.Namespace) -> int:
    library, clip_name = resolve_motion(args.motion, args.clip)
    clip = library[clip_name]
    out = None if args.out is None and has_display() else video_path(args.out, clip_name)
    policy = env_cli.load_policy(args.policy) if args.policy else None
    # One clip in the env: its props, and (with a policy) an episode long enough for the whole clip.
    env = env_cli.make_env(MotionLibrary([clip], library.fps), args.size, args.seconds or clip.duration + 1.0,
                           getattr(policy, "variant", "ours"))
    try:
        if policy is None:
            fps = clip.fps
            frames = kinematic_frames(env, clip_name, int(round(args.seconds * fps)) + 1 if args.seconds else None)
        else:
            fps = 1.0 / env.unwrapped.config.control_dt
            frames = policy_frames(env, policy, clip_name, args.seed)
        if out is None:
            count = show(frames, env, args.camera, fps, args.labels)
        else:
            count = write_video(out, frames, env, args.camera, args.size, fps, args.labels)
    finally:
        env.close()
    what = f"{env_cli.policy_label(policy)} tracking it" if policy else "kinematic replay"
    print(f"{'written: ' + str(out) if out else 'shown'} ({clip_name}, {what}, {count} frames at {fps:g} fps)")
    return 0
