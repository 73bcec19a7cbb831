"""The ``zerowbc`` command line.

=====================  ====================================================================
command                what it does
=====================  ====================================================================
``zerowbc [demo]``     track a reference motion with the reference-feedforward baseline and
                       write ``<clip>.mp4``, ``<clip>_errors.png`` and ``<clip>_metrics.json``
                       (default: the built-in ``wave_right`` clip, into ``outputs/demo``)
``zerowbc motions``    list motion clips (built-in, or those of a folder); ``--export DIR``
                       writes the built-in clips as ``.npz``
``zerowbc render-camera``  save the egocentric chest-camera image at a clip's first frame
=====================  ====================================================================

Bad input (an unknown clip, an output folder that cannot be written) prints one line,
``zerowbc <command>: error: ...``, and exits with status 2. Every file is written
atomically: to a temporary file in the same folder, then renamed.

The feedforward baseline PD-tracks the next reference frame's joint angles and does not
balance; on dynamic clips it usually falls within a second or two. The demo then reports
that termination as the baseline's result.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import importlib.metadata
import importlib.util
import json
import logging
import math
import os
import platform
import sys
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from zerowbc_envs import TRACKING_ENV_ID
from zerowbc_envs.motion.clip import MotionClip, MotionFormatError
from zerowbc_envs.motion.difficulty import has_label, rating_for
from zerowbc_envs.motion.formats import CSV_QUAT_ORDERS, load_motion
from zerowbc_envs.motion.joint_order import JOINT_ORDERS
from zerowbc_envs.motion.library import MotionLibrary
from zerowbc_envs.tasks.tracking.config import ResetNoiseConfig, TrackingEnvConfig, ablation
from zerowbc_envs.tasks.tracking.terminations import episode_end
from zerowbc_envs.utils.atomic import atomic_path

logger = logging.getLogger(__name__)

DEFAULT_CLIP = "wave_right"
DEFAULT_OUT = Path("outputs/demo")
DEFAULT_SIZE = (480, 640)
MAX_SIZE = (960, 1280)  # the G1 model's offscreen framebuffer (robots/g1.py)
INSET_DOWNSCALE = 3  # the chest-camera inset is 1/3 of the frame in each direction
PLOTTED_METRICS: tuple[tuple[str, str, str], ...] = (  # key, label, unit
    ("mpjpe", "MPJPE", "m"),
    ("mpipe", "MPIPE", "m"),
    ("mpjae", "MPJAE", "rad"),
    ("mpive", "MPIVE", "m/s"),
)
METRIC_UNITS = {"mpjpe": "m", "mpjae": "rad", "mpjve": "rad/s", "mpipe": "m", "mpive": "m/s"}
VERSIONED_PACKAGES = ("zerowbc", "numpy", "mujoco", "gymnasium", "numba", "imageio", "imageio-ffmpeg", "matplotlib")
_NO_LOADER = "trained policies arrive with the agents package (issue 5); use --policy feedforward"


class CLIError(Exception):
    """Bad input: reported as one line on stderr with exit status 2, without a traceback."""


# ---------------------------------------------------------------------------- input helpers
def parse_labelled(text: str) -> tuple[str, str]:
    """``"LABEL=PATH"`` -> (label, path), both non-empty: how benchmarks name the rows they compare."""
    label, sep, path = text.partition("=")
    if not sep or not label or not path:
        raise argparse.ArgumentTypeError(f"expected LABEL=PATH, got {text!r}")
    return label, path


def parse_size(text: str) -> tuple[int, int]:
    """``"HxW"`` -> (height, width): even (the video codec's chroma blocks) and within the framebuffer."""
    try:
        height, width = (int(part) for part in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected HEIGHTxWIDTH such as 480x640, got {text!r}") from None
    if not (16 <= height <= MAX_SIZE[0] and 16 <= width <= MAX_SIZE[1]) or height % 2 or width % 2:
        raise argparse.ArgumentTypeError(f"size must be even, from 16x16 up to {MAX_SIZE[0]}x{MAX_SIZE[1]}; "
                                         f"got {text!r}")
    return height, width


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0 or not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def load_library(source: str | os.PathLike | None, joint_order: str | None = None,
                 csv_quat_order: str = "xyzw", strict: bool = False) -> MotionLibrary:
    """The built-in clips (``None``), every motion file of a folder, or one motion file.

    In a folder, unreadable files are listed in a warning and left out unless ``strict``.
    """
    if source is None:
        return MotionLibrary.builtin()
    path = Path(source)
    read = {"joint_order": joint_order, "csv_quat_order": csv_quat_order}
    try:
        if path.is_dir():
            return MotionLibrary.from_folder(path, skip_invalid=not strict, **read)
        if path.is_file():
            return MotionLibrary([load_motion(path, **read)])
    except (MotionFormatError, ValueError, OSError) as error:
        raise CLIError(f"cannot read motions from {path}: {error}") from error
    raise CLIError(f"motion file or folder not found: {path}")


def select_clips(library: MotionLibrary, name: str | None, every: bool) -> list[str]:
    if every:
        return list(library.names)
    name = name or (DEFAULT_CLIP if DEFAULT_CLIP in library.names else library.names[0])
    if name not in library.names:
        raise CLIError(f"unknown clip {name!r}; available clips: {', '.join(library.names)}")
    return [name]


def writable_folder(folder: str | os.PathLike) -> Path:
    """Create ``folder`` if needed and check that a file can be written in it."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as error:
        raise CLIError(f"cannot write to output folder {folder}: {error.strerror or error}") from error
    return folder


def write_json(path: Path, payload: dict[str, Any]) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(payload, indent=2) + "\n")


def write_png(path: Path, image: np.ndarray) -> None:
    import imageio.v3 as iio

    with atomic_path(path) as tmp:
        iio.imwrite(tmp, image, extension=".png")


def make_env(library: MotionLibrary, size: tuple[int, int], episode_length_s: float,
             variant: str = "ours") -> gym.Env:
    """The tracking env (the config of ``variant``) in ``rgb_array`` mode, starting exactly on the reference."""
    config = dataclasses.replace(ablation(variant), reset_noise=ResetNoiseConfig(scale=0.0), render_size=size,
                                 episode_length_s=episode_length_s)
    return gym.make(TRACKING_ENV_ID, config=config, motions=library, render_mode="rgb_array")


# ---------------------------------------------------------------------------- policies
Policy = Callable[[gym.Env, dict[str, np.ndarray]], np.ndarray]  # (env, observation) -> action


def feedforward(env: gym.Env, observation: dict[str, np.ndarray]) -> np.ndarray:
    """The reference-feedforward baseline: PD-track the next reference frame's joint angles."""
    return env.unwrapped.reference_action()


def policy_label(policy: Policy) -> str:
    return "reference-feedforward baseline" if policy is feedforward else f"policy {getattr(policy, 'name', '?')}"


# The agents package registers its checkpoint loader here (zerowbc_envs never imports agents).
_POLICY_LOADER: Callable[[str], Policy] | None = None


def register_policy_loader(loader: Callable[[str], Policy]) -> None:
    """Let a higher layer (``agents.cli``) teach ``--policy PATH`` to load its checkpoints."""
    global _POLICY_LOADER
    _POLICY_LOADER = loader


def load_policy(spec: str) -> Policy:
    """``"feedforward"``, or the path of a checkpoint read by the registered loader.

    A checkpoint's ``variant`` attribute (an :func:`ablation` name) selects the env config it was
    trained with. Without a registered loader (the agents package) a path is an error.
    """
    if spec == "feedforward":
        return feedforward
    if _POLICY_LOADER is None:
        raise CLIError(f"cannot load policy {spec!r}: {_NO_LOADER}")
    try:
        return _POLICY_LOADER(spec)
    except Exception as error:  # a user's file: missing, not a checkpoint, corrupt (torch and pickle errors vary)
        raise CLIError(f"cannot load policy {spec!r}: {type(error).__name__}: {error}") from error


# ---------------------------------------------------------------------------- demo
@dataclasses.dataclass
class Rollout:
    """What one demo episode produced; per-step arrays are (T,)."""

    clip: str
    times: np.ndarray
    metrics: dict[str, np.ndarray]
    episode_return: float
    terminated: bool
    end_reason: str  # "terminated", "clip_end" or "time_limit"
    termination_cause: str | None  # the failure terms that fired, joined by "+"
    video_frames: int
    reference_seconds: float


def with_inset(frame: np.ndarray, inset_source: np.ndarray) -> np.ndarray:
    """``frame`` with a downscaled copy of ``inset_source`` in its top-right corner, framed in white."""
    k = INSET_DOWNSCALE
    h, w = (s // k for s in inset_source.shape[:2])
    small = inset_source[: h * k, : w * k].reshape(h, k, w, k, 3).mean(axis=(1, 3)).astype(np.uint8)
    out = frame.copy()
    margin, border = 8, 2
    top, left = margin, frame.shape[1] - margin - w
    out[top - border: top + h + border, left - border: left + w + border] = 255
    out[top: top + h, left: left + w] = small
    return out


def rollout(env: gym.Env, policy: Policy, clip: str, seed: int, writer, inset: bool,
            progress: bool = False, desc: str | None = None,
            render: Callable[[], np.ndarray] | None = None) -> Rollout:
    """One episode from the clip's first frame, each frame appended to ``writer``; with ``progress``,
    a bar of its steps on stderr. ``render``: what draws a frame (default ``env.render()``)."""
    from tqdm import tqdm

    base = env.unwrapped
    dt = base.config.control_dt
    clip_index = base.clip_names.index(clip)

    def frame() -> np.ndarray:
        image = render() if render is not None else env.render()
        return with_inset(image, base.render_camera("chest_camera")) if inset else image

    obs, _ = env.reset(seed=seed, options={"clip": clip, "start_frame": 0})
    writer.append_data(frame())
    frames, total, series = 1, 0.0, []
    # At most to the clip's end or the time limit; a fall ends the bar early.
    steps = min(int(base.core.bank.lengths[clip_index]) - 1, base.core.max_episode_steps)
    with tqdm(total=steps, desc=desc or clip, unit="step", disable=not progress, dynamic_ncols=True) as bar:
        while True:
            obs, reward, terminated, truncated, info = env.step(policy(env, obs))
            writer.append_data(frame())
            frames += 1
            total += reward
            series.append([info["metrics"][name] for name in METRIC_UNITS])
            bar.update(1)
            if terminated or truncated:
                break
    end_reason, cause = episode_end(terminated, info["termination"])
    values = np.asarray(series)
    return Rollout(
        clip=clip,
        times=dt * np.arange(1, len(values) + 1),
        metrics={name: values[:, i] for i, name in enumerate(METRIC_UNITS)},
        episode_return=float(total),
        terminated=terminated,
        end_reason=end_reason,
        termination_cause=cause,
        video_frames=frames,
        reference_seconds=(int(base.core.bank.lengths[clip_index]) - 1) * dt,
    )


def plot_errors(path: Path, result: Rollout, policy_label: str, horizon_s: float) -> None:
    """Four stacked panels (MPJPE, MPIPE, MPJAE, MPIVE) over time, the termination marked."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 8.5), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(PLOTTED_METRICS), 1, sharex=True)
    outcome = (f"terminated at {result.times[-1]:.2f} s ({result.termination_cause})" if result.terminated
               else f"no termination ({result.end_reason.replace('_', ' ')} at {result.times[-1]:.2f} s)")
    fig.suptitle(f"{result.clip}: {policy_label}, {outcome}")
    for ax, (key, label, unit) in zip(axes, PLOTTED_METRICS):
        values = result.metrics[key]
        ax.plot(result.times, values, color="tab:blue", lw=1.5, label=f"{label} (mean {values.mean():.3g} {unit})")
        if result.terminated:
            ax.axvline(result.times[-1], color="tab:red", ls="--", lw=1.2, label="termination")
        ax.set_ylabel(f"{label} [{unit}]")
        ax.set_ylim(bottom=0.0)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", fontsize=8)
    axes[-1].set_xlabel("time [s]")
    axes[-1].set_xlim(0.0, max(horizon_s, result.times[-1]))
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=100)


def package_versions() -> dict[str, str | None]:
    versions: dict[str, str | None] = {"python": platform.python_version()}
    for name in VERSIONED_PACKAGES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def config_summary(config: TrackingEnvConfig, motions: str, variant: str) -> dict[str, Any]:
    return {
        "env_id": TRACKING_ENV_ID,
        "variant": variant,
        "motions": motions,
        "physics_dt": config.physics_dt,
        "control_dt": config.control_dt,
        "decimation": config.decimation,
        "episode_length_s": config.episode_length_s,
        "reset_noise_scale": config.reset_noise.scale,
        "observation_noise": config.observation_noise.enabled,
        "domain_randomization": config.domain_randomization.enabled,
        "terminations": dataclasses.asdict(config.terminations),
        "reward_terms": {name: {"weight": term.weight, "sigma": term.sigma}
                         for name, term in config.rewards.active().items()},
        "render_camera": config.render_camera,
        "render_size": list(config.render_size),
    }


def demo_clip(env: gym.Env, policy: Policy, args: argparse.Namespace, clip: str, out: Path,
              motions: str, desc: str | None = None,
              render: Callable[[], np.ndarray] | None = None) -> dict[str, Any]:
    import imageio.v2 as imageio

    base = env.unwrapped
    fps = round(1.0 / base.config.control_dt)
    video, plot, report = out / f"{clip}.mp4", out / f"{clip}_errors.png", out / f"{clip}_metrics.json"
    label = policy_label(policy)
    logger.info("tracking %s with %s (seed %d)", clip, label, args.seed)
    with atomic_path(video) as tmp:
        writer = imageio.get_writer(tmp, format="FFMPEG", fps=fps, codec="libx264", quality=7,
                                    pixelformat="yuv420p", macro_block_size=2, ffmpeg_log_level="error")
        try:
            result = rollout(env, policy, clip, args.seed, writer, inset=not args.no_inset,
                             progress=not args.quiet, desc=desc, render=render)
        finally:
            writer.close()
    horizon = min(result.reference_seconds, args.seconds or math.inf)
    plot_errors(plot, result, label, horizon)
    means = {name: float(values.mean()) for name, values in result.metrics.items()}
    summary = {
        "clip": clip,
        "policy": args.policy,
        "seed": args.seed,
        "success": not result.terminated,
        "terminated": result.terminated,
        "termination_cause": result.termination_cause,
        "end_reason": result.end_reason,
        "episode_length": len(result.times),
        "episode_seconds": float(result.times[-1]),
        "reference_seconds": result.reference_seconds,
        "episode_return": result.episode_return,
        "metrics": means,
        "metric_units": METRIC_UNITS,
        "files": {"video": video.name, "plot": plot.name, "metrics": report.name},
        "video_fps": fps,
        "video_frames": result.video_frames,
        "config": config_summary(base.config, motions, getattr(policy, "variant", "ours")),
        "versions": package_versions(),
    }
    write_json(report, summary)
    outcome = (f"terminated at {result.times[-1]:.2f} s ({result.termination_cause})" if result.terminated
               else f"{result.end_reason} at {result.times[-1]:.2f} s")
    logger.info("%s: %s; MPJPE %.3f m, MPIPE %.3f m; wrote %s, %s, %s", clip, outcome, means["mpjpe"],
                means["mpipe"], video, plot, report)
    return summary


def summary_table(rows: Sequence[dict[str, Any]]) -> str:
    names = list(METRIC_UNITS)
    head = ["clip", "steps", "seconds", "success", "termination"] + [f"{n.upper()} [{METRIC_UNITS[n]}]" for n in names]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        cells = [row["clip"], str(row["episode_length"]), f"{row['episode_seconds']:.2f}",
                 "yes" if row["success"] else "no", row["termination_cause"] or "-"]
        cells += [f"{row['metrics'][n]:.4f}" for n in names]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def cmd_demo(args: argparse.Namespace) -> int:
    library = load_library(args.motions, args.joint_order, args.csv_quat, args.strict)
    clips = select_clips(library, args.clip, args.all)
    policy = load_policy(args.policy)
    out = writable_folder(args.out)
    longest_s = max(library[name].num_frames / library.fps for name in clips)
    env = make_env(library, args.size, args.seconds or longest_s + 1.0, getattr(policy, "variant", "ours"))
    # A higher layer may draw the frames (agents.viz: the reference ghost, labelled targets).
    renderer = args.frame_renderer(env) if getattr(args, "frame_renderer", None) else None
    try:
        motions = str(args.motions) if args.motions else "builtin"
        rows = [demo_clip(env, policy, args, clip, out, motions, desc=f"{clip} ({k}/{len(clips)})", render=renderer)
                for k, clip in enumerate(clips, 1)]
    finally:
        if renderer is not None:
            renderer.close()
        env.close()
    print(summary_table(rows))
    print(f"outputs in {out}")
    return 0


# ---------------------------------------------------------------------------- motions, render-camera
def difficulty_band(rating: int) -> str:
    """The paper's difficulty-grading band of a 1-10 rating."""
    if rating <= 1:
        return "static/upper body"
    if rating <= 4:
        return "basic locomotion"
    if rating <= 7:
        return "dynamic locomotion"
    return "low posture" if rating == 8 else "acrobatic"


def motion_row(clip: MotionClip) -> list[str]:
    rating = rating_for(clip)
    source = "" if has_label(clip) else " (graded)"
    return [clip.name, str(clip.num_frames), f"{(clip.num_frames - 1) / clip.fps:.2f}",
            f"{rating} {difficulty_band(rating)}{source}", clip.text]


def cmd_motions(args: argparse.Namespace) -> int:
    if args.export is not None:
        if args.folder is not None:
            raise CLIError("--export writes the built-in clips; leave out FOLDER")
        from zerowbc_envs.motion.builtin import save_builtin_library

        folder = writable_folder(args.export)
        paths = save_builtin_library(folder)
        logger.info("wrote %d clips to %s", len(paths), folder)
    library = load_library(args.folder, args.joint_order, args.csv_quat, args.strict)
    head = ["clip", "frames", "seconds", "difficulty", "text"]
    rows = [motion_row(clip) for clip in library]
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head) - 1)]
    for row in [head, *rows]:
        print("  ".join(cell.ljust(w) for cell, w in zip(row, widths)) + "  " + row[-1])
    print(f"{len(library)} clips at {library.fps:g} fps"
          + (f", exported to {Path(args.export)}" if args.export is not None else ""))
    return 0


def cmd_render_camera(args: argparse.Namespace) -> int:
    out = Path(args.out)
    if out.suffix.lower() != ".png" or out.is_dir():
        raise CLIError(f"--out must name a .png file, got {out}{' (a folder)' if out.is_dir() else ''}")
    library = load_library(args.motions, args.joint_order, args.csv_quat, args.strict)
    (clip,) = select_clips(library, args.clip, every=False)
    writable_folder(out.parent)
    env = make_env(library, args.size, 1.0)
    try:
        env.reset(seed=0, options={"clip": clip, "start_frame": 0})
        image = env.unwrapped.render_camera("chest_camera")
    finally:
        env.close()
    write_png(out, image)
    logger.info("wrote the chest-camera view of %s (%dx%d) to %s", clip, image.shape[0], image.shape[1], out)
    return 0


# ---------------------------------------------------------------------------- entry point
def _add_read_flags(parser: argparse.ArgumentParser) -> None:
    """How to read motion files that do not say it themselves."""
    parser.add_argument("--joint-order", dest="joint_order", choices=sorted(JOINT_ORDERS),
                        help="joint order of .npz files with neither joint names nor body positions")
    parser.add_argument("--csv-quat", dest="csv_quat", choices=CSV_QUAT_ORDERS, default="xyzw",
                        help="root quaternion order of Unitree CSV files (default: xyzw)")
    parser.add_argument("--strict", action="store_true",
                        help="fail on any unreadable motion file of a folder (default: list them and go on)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="zerowbc", description="ZeroWBC: G1 interactive motion tracking in MuJoCo. "
                                     "Without a command, runs `zerowbc demo`.")
    parser.add_argument("-q", "--quiet", action="store_true", help="log warnings only")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")

    demo = commands.add_parser("demo", help="track a reference motion; write a video, an error plot and metrics")
    which = demo.add_mutually_exclusive_group()
    which.add_argument("--clip", help=f"clip name (default: {DEFAULT_CLIP})")
    which.add_argument("--all", action="store_true", help="every clip of the library")
    demo.add_argument("--motions", help="a motion file or folder instead of the built-in clips")
    demo.add_argument("--policy", default="feedforward",
                      help="'feedforward' (the reference-feedforward baseline) or a trained policy file")
    demo.add_argument("--seconds", type=positive_float, help="stop after this many seconds (default: the whole clip)")
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"output folder (default: {DEFAULT_OUT})")
    demo.add_argument("--size", type=parse_size, default=DEFAULT_SIZE, metavar="HxW",
                      help="video frame size (default: 480x640)")
    demo.add_argument("--no-inset", action="store_true", help="leave out the chest-camera picture-in-picture")
    _add_read_flags(demo)
    demo.set_defaults(run=cmd_demo)

    motions = commands.add_parser("motions", help="list motion clips (built-in, or those of FOLDER)")
    motions.add_argument("folder", nargs="?", metavar="FOLDER")
    motions.add_argument("--export", metavar="DIR", help="write the built-in clips as .npz files into DIR")
    _add_read_flags(motions)
    motions.set_defaults(run=cmd_motions)

    camera = commands.add_parser("render-camera", help="save the chest-camera image at a clip's first frame")
    camera.add_argument("--clip", help=f"clip name (default: {DEFAULT_CLIP})")
    camera.add_argument("--motions", help="a motion file or folder instead of the built-in clips")
    camera.add_argument("--out", default="outputs/chest_camera.png", help="PNG path (default: %(default)s)")
    camera.add_argument("--size", type=parse_size, default=DEFAULT_SIZE, metavar="HxW",
                        help="image size (default: 480x640)")
    _add_read_flags(camera)
    camera.set_defaults(run=cmd_render_camera)
    return parser


def main(argv: Sequence[str] | None = None, parser: argparse.ArgumentParser | None = None) -> int:
    parser = parser or build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(argv)
    if args.command is None:
        args = parser.parse_args([*argv, "demo"])
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(levelname)s %(message)s", datefmt="%H:%M:%S")
    logging.getLogger("zerowbc_envs").setLevel(logging.WARNING if args.quiet else logging.INFO)
    try:
        return args.run(args)
    except CLIError as error:
        parser.exit(2, f"zerowbc {args.command}: error: {error}\n")
    except KeyboardInterrupt:  # Ctrl-C outside a trainer's own handler (e.g. while loading): one line
        parser.exit(130, f"zerowbc {args.command}: interrupted\n")
    except OSError as error:  # a full disk, a vanished folder: what the system said, not a traceback
        where = f" ({error.filename})" if getattr(error, "filename", None) else ""
        parser.exit(2, f"zerowbc {args.command}: error: {error.strerror or error}{where}\n")


if __name__ == "__main__":
    sys.exit(main())
