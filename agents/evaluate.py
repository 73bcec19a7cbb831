"""Deterministic evaluation of a tracking policy over a motion set: per-clip and mean metrics.

Each clip is played from its first frame with no reset noise, no domain randomization and no
observation noise, until it ends or the robot fails; optionally several episodes per clip from
perturbed start states (the training reset noise, scaled). Reported per clip and as means: MPJPE,
MPJAE, MPJVE, MPIPE, MPIVE (the episode means of the env's per-step metrics), success (no
termination), how the episode ended (``end_reason`` and ``termination_cause``, the fields and
values of ``zerowbc demo``'s report, and ``end_effector``, the wrist or ankle when
``end_effector_height`` ended it) and the fraction of the clip completed.

For notebooks: ``evaluate`` takes a :class:`MotionLibrary` or a list of :class:`MotionClip` as well
as a folder, a motion file or ``"builtin"``, and its result (a dict, written as JSON by ``zerowbc
evaluate``) has :attr:`EvaluationResults.records`, one flat dict per clip, so that
``pandas.DataFrame(results.records)`` is the per-clip table; :func:`to_records` does the same for a
loaded ``evaluation.json``.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agents.policies import CheckpointPolicy, Policy
from agents.viz import EpisodeRenderer
from zerowbc_envs.metrics import METRIC_NAMES
from zerowbc_envs.motion.clip import MotionClip
from zerowbc_envs.motion.library import MotionLibrary
from zerowbc_envs.tasks.tracking.config import ResetNoiseConfig, TerminationConfig, TrackingEnvConfig, ablation
from zerowbc_envs.tasks.tracking.env import G1InteractiveTrackingEnv
from zerowbc_envs.tasks.tracking.terminations import KERNEL_FAILURE_NAMES, episode_end
from zerowbc_envs.utils.atomic import atomic_path, atomic_write_text

Motions = str | Path | MotionLibrary | Sequence[MotionClip]
# Run-level fields repeated in every record, so that records of several runs concatenate.
RECORD_CONTEXT: tuple[str, ...] = ("policy", "motions", "seed")


class EvaluationResults(dict):
    """What :func:`evaluate` returns: the JSON-ready dict (``per_clip``, ``mean``, settings), plus a
    per-clip table for notebooks."""

    @property
    def records(self) -> list[dict[str, Any]]:
        """One flat dict per clip (see :func:`to_records`): ``pandas.DataFrame(results.records)``."""
        return to_records(self)

    def to_dataframe(self):
        """The records as a ``pandas.DataFrame`` (pandas is optional; :attr:`records` needs nothing)."""
        try:
            import pandas as pd
        except ImportError as error:
            raise ImportError("to_dataframe() needs pandas; without it use pandas-free `results.records`") from error
        return pd.DataFrame(self.records)


def to_records(results: dict[str, Any]) -> list[dict[str, Any]]:
    """Per-clip rows of an evaluation (the result of :func:`evaluate` or a loaded evaluation.json):
    ``clip``, the run's policy, motions and seed, then the clip's values (metrics, success, steps,
    completed, end fields; with several episodes ``terminations`` and ``end_effectors`` as one ``;``-joined
    string each, per episode its termination cause and the wrist or ankle that ended it on
    ``end_effector_height``, ``none`` where there is none; ``per_episode`` stays in the JSON)."""
    rows = []
    for name, clip in results["per_clip"].items():
        row: dict[str, Any] = {"clip": name, **{key: results[key] for key in RECORD_CONTEXT}}
        for key, value in clip.items():
            if key == "per_episode":  # the JSON's; a record is one clip
                continue
            row[key] = ";".join(v or "none" for v in value) if isinstance(value, list) else value
        rows.append(row)
    return rows


def motion_source(motions: Motions) -> tuple[str, list[MotionClip] | None]:
    """(label for the results, clips for the env or None to load ``motions`` from its config string)."""
    if isinstance(motions, str | Path):
        return str(motions), None
    clips = list(motions.clips if isinstance(motions, MotionLibrary) else motions)
    wrong = [type(c).__name__ for c in clips if not isinstance(c, MotionClip)]
    if wrong or not clips:
        raise TypeError(f"motions must be 'builtin', a path, a MotionLibrary or a non-empty list of MotionClip; "
                        f"got {'an empty list' if not clips else 'a list holding ' + wrong[0]}")
    return f"{len(clips)} clips in memory", clips


def evaluation_config(policy: Policy, motions: str = "builtin", render_size=(360, 480),
                      reset_noise_scale: float = 0.0, horizon_s: float | None = None,
                      thresholds: Mapping[str, float] | None = None) -> TrackingEnvConfig:
    """The env an evaluation runs: the policy's variant, no randomization; ``thresholds`` replace failure
    thresholds of ``TerminationConfig`` by name (a diagnosis, e.g. how episodes end without one failure)."""
    variant = policy.variant if isinstance(policy, CheckpointPolicy) else "ours"
    terminations = TerminationConfig()
    if thresholds:
        unknown = sorted(set(thresholds) - set(KERNEL_FAILURE_NAMES))
        if unknown:
            raise ValueError(f"no failure thresholds named {unknown}; the failures are {list(KERNEL_FAILURE_NAMES)}")
        terminations = dataclasses.replace(terminations, **thresholds)
    base = TrackingEnvConfig(motions=motions, reset_noise=ResetNoiseConfig(scale=reset_noise_scale),
                             episode_length_s=600.0 if horizon_s is None else horizon_s, render_size=render_size,
                             terminations=terminations)
    return ablation(variant, base)


def run_episode(env: G1InteractiveTrackingEnv, policy: Policy, clip: str, seed: int, frames: list | None,
                render: Callable[[], np.ndarray] | None = None) -> dict:
    """One episode of ``clip`` from its first frame; its mean metrics, success and completion.

    With ``frames``, each frame (``render()``, default ``env.render()``) is appended to it."""
    render = render or env.render
    obs, _ = env.reset(seed=seed, options={"clip": clip, "start_frame": 0})
    if frames is not None:
        frames.append(render())
    while True:
        obs, _, terminated, truncated, info = env.step(policy(env, obs))
        if frames is not None:
            frames.append(render())
        if terminated or truncated:
            break
    episode = info["motion_episode"]
    # Completion is of what the episode could run: the clip, or the evaluation horizon when it is shorter.
    length = min(env.core.bank.lengths[env.core.bank.names.index(clip)] - 1, env.core.max_episode_steps)
    end_reason, cause = episode_end(terminated, info["termination"])
    # Which wrist or ankle, when that failure ended it (the term itself reports only the largest error).
    body = env.core.worst_end_effector(0)[0] if cause and "end_effector_height" in cause else None
    return {**{k: float(episode[k]) for k in METRIC_NAMES}, "success": bool(episode["success"]),
            "steps": int(episode["length"]), "completed": float(episode["length"] / max(length, 1)),
            "end_reason": end_reason, "termination_cause": cause, "end_effector": body}


def training_settings(policy: Policy) -> dict | None:
    """What a checkpoint policy was trained with, as far as it changes what its numbers mean."""
    if not isinstance(policy, CheckpointPolicy):
        return None
    return {"variant": policy.variant, "iteration": policy.iteration,
            "clip_negative_rewards": policy.clip_negative_rewards}


def evaluate(policy: Policy, motions: Motions = "builtin", clips: list[str] | None = None, seed: int = 0,
             video_dir: str | Path | None = None, episodes: int = 1, reset_noise_scale: float = 0.0,
             progress: bool = False, desc: str | None = None, horizon_s: float | None = None,
             thresholds: Mapping[str, float] | None = None) -> EvaluationResults:
    """Run ``policy`` over the clips; returns {"per_clip": {...}, "mean": {...}, ...} with ``.records``.

    ``motions``: ``"builtin"``, a motion file or folder, a :class:`MotionLibrary` or a list of
    :class:`MotionClip` (then ``results["motions"]`` says how many clips were given). Videos
    (``video_dir``) show the reference as a ghost and the labelled targets (:mod:`agents.viz`).

    With ``reset_noise_scale`` > 0 each clip's start state is perturbed (the training reset noise
    times the scale) and ``episodes`` seeds per clip are run; per-clip values are then means over
    the episodes, ``success`` is the share of episodes without a failure and ``terminations`` holds
    each episode's ``termination_cause`` and ``per_episode`` each episode's metrics, success and
    completion. ``progress``: a bar of the episodes on stderr.

    ``horizon_s`` ends every episode after that many seconds (default: at the clip's end), so that
    policies that fall at different times are compared over the same stretch of each clip; ``completed``
    is then the share of that stretch. ``thresholds``: failure thresholds replaced by name (see
    :func:`evaluation_config`), recorded in the results.
    """
    from tqdm import tqdm

    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if episodes > 1 and reset_noise_scale == 0.0:
        raise ValueError("without reset noise every episode of a clip is the same; set reset_noise_scale > 0")
    if horizon_s is not None and not (math.isfinite(horizon_s) and horizon_s > 0):
        raise ValueError(f"horizon_s must be a positive number of seconds, got {horizon_s}")
    label, given = motion_source(motions)
    config = evaluation_config(policy, label if given is None else "builtin", reset_noise_scale=reset_noise_scale,
                               horizon_s=horizon_s, thresholds=thresholds)
    env = G1InteractiveTrackingEnv(config, motions=given)
    renderer = EpisodeRenderer(env) if video_dir else None
    names = clips or list(env.clip_names)
    unknown = sorted(set(names) - set(env.clip_names))
    if unknown:
        raise ValueError(f"unknown clips {unknown}; available: {list(env.clip_names)}")
    per_clip = {}
    bar = tqdm(total=len(names) * episodes, desc=desc or policy.name, unit="episode", disable=not progress,
               dynamic_ncols=True)
    for name in names:
        runs = []
        bar.set_postfix_str(name, refresh=False)
        for k in range(episodes):
            frames = [] if video_dir and k == 0 else None
            runs.append(run_episode(env, policy, name, seed + k, frames, renderer))
            if frames:
                write_video(Path(video_dir) / f"{name}.mp4", frames, env.metadata["render_fps"])
            bar.update(1)
        if episodes == 1:
            per_clip[name] = runs[0]
        else:
            per_clip[name] = {**{k: float(np.mean([r[k] for r in runs])) for k in (*METRIC_NAMES, "completed")},
                              "success": float(np.mean([r["success"] for r in runs])), "episodes": episodes,
                              "terminations": [r["termination_cause"] for r in runs],
                              "end_effectors": [r["end_effector"] for r in runs],
                              "per_episode": [{k: r[k] for k in (*METRIC_NAMES, "success", "completed")}
                                              for r in runs]}
    bar.close()
    if renderer is not None:
        renderer.close()
    env.close()
    mean = {k: float(np.mean([c[k] for c in per_clip.values()])) for k in METRIC_NAMES}
    mean["success_rate"] = float(np.mean([c["success"] for c in per_clip.values()]))
    mean["completed"] = float(np.mean([c["completed"] for c in per_clip.values()]))
    return EvaluationResults(policy=policy.name, training=training_settings(policy), motions=label, seed=seed,
                             episodes=episodes, reset_noise_scale=reset_noise_scale, horizon_s=horizon_s,
                             thresholds=dict(thresholds or {}), per_clip=per_clip, mean=mean)


def write_video(path: Path, frames: list[np.ndarray], fps: int) -> None:
    import imageio.v2 as imageio

    with atomic_path(path) as tmp:
        imageio.mimwrite(tmp, frames, fps=fps, macro_block_size=1)


def to_markdown(results: dict) -> str:
    header = "| clip | " + " | ".join(METRIC_NAMES) + " | success | completed |"
    setting = f"seed {results['seed']}"
    if results.get("episodes", 1) > 1:
        setting += f", {results['episodes']} episodes per clip, reset noise x{results['reset_noise_scale']:g}"
    lines = [f"Policy `{results['policy']}` on `{results['motions']}` ({setting})", "", header,
             "|---|" + "---:|" * (len(METRIC_NAMES) + 2)]
    for name, clip in results["per_clip"].items():
        values = " | ".join(f"{clip[k]:.4f}" for k in METRIC_NAMES)
        success = ("yes" if clip["success"] else "no") if isinstance(clip["success"], bool) else f"{clip['success']:.2f}"
        lines.append(f"| {name} | {values} | {success} | {clip['completed']:.2f} |")
    mean = results["mean"]
    values = " | ".join(f"{mean[k]:.4f}" for k in METRIC_NAMES)
    lines.append(f"| **mean** | {values} | {mean['success_rate']:.2f} | {mean['completed']:.2f} |")
    return "\n".join(lines) + "\n"


def write_results(results: dict, out_dir: str | Path, stem: str = "evaluation") -> tuple[Path, Path]:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for suffix, text in (("json", json.dumps(results, indent=2)), ("md", to_markdown(results))):
        paths.append(atomic_write_text(out_dir / f"{stem}.{suffix}", text))
    return paths[0], paths[1]

