"""The paper's joint-level tracking table (MPJPE, MPJAE, MPJVE, MPIPE, MPIVE) on motion sets we have.

Every policy runs deterministically over every clip of each motion set (``agents.evaluate``:
first frame, no noise, until the clip ends or the robot fails), beside the reference-feedforward
baseline. Two columns the paper leaves out are added because the metrics are means over the part
of each clip before a fall: the share of clips the policy stays up through and the share of clip
time completed. Without them a policy that falls sooner could look better.

    python benchmarks/tracking_table.py --motions builtin --motions runs/heldout_easy \\
        --policy ours=checkpoints/tracker_cpu/policy.pt [--policy wo_fc=runs/wo_fc/policy.pt] \\
        [--out outputs/tracking_table] [--no-progress] [--by-family]

``--horizon-s T`` scores only the first T seconds of every clip. The metrics are means over the time
before a fall, and a world-frame error grows with time, so a policy that stays up longer looks
worse over whole clips; over one short horizon that most episodes survive, the rows compare alike.

``--versus LABEL`` adds a second table: every other policy's metrics less LABEL's, clip by clip, with a
95 % interval over the clips (not over training seeds).

``--by-family`` adds, after each motion set's rows, its task families (clip names without their ``_N``
index and split: ``sit_0`` .. ``sit_3`` and ``sit_val_0`` are ``sit``), one block of rows each, as issue 17's per-family targets ask.

``--failure-threshold NAME=VALUE`` replaces a failure's threshold for the evaluation (a diagnosis, said in
the settings line): with ``end_effector_height=100`` an episode that a wrist would have ended runs on
until the pelvis fails or the clip ends.

``--endings`` adds a table of how the episodes ended, per motion set (and family) and policy: at the clip's
end or the time limit, or on which failure; for ``end_effector_height``, on which wrist or ankle.

``--targets`` adds issue 17's acceptance, checked per motion set and policy: the share of episodes that stay
up in each group of task families (standing, arm and turning at least 90 %; walking, sitting and box at
least 75 %) and MPIPE over the episodes that stay up (at most 0.10 m). Families in neither group (kicking,
squats, stepping in place) are counted in a row of their own, with no target.

Below the table, a settings line: the evaluation's episodes and reset noise, and for each policy its
variant, iteration and whether it was trained with only-positive step rewards (the paper's were not).

The paper's rows (GMT, SONIC, the ablations) come from trackers trained on two GPUs for 14 days;
the ablation rows here need a checkpoint of each variant (``zerowbc train --variant wo_fc``, ...).
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import numpy as np

from agents.evaluate import evaluate
from agents.policies import FeedforwardPolicy, load_policy
from zerowbc_envs.cli import parse_labelled
from zerowbc_envs.metrics import METRIC_NAMES
from zerowbc_envs.tasks.tracking.config import TerminationConfig
from zerowbc_envs.utils.atomic import atomic_write_text

BASELINE = "reference feedforward"

# Issue 17's acceptance: per group of task families, the share of episodes to stay up (perturbed starts)...
STAY_UP_TARGETS: dict[str, tuple[frozenset[str], float]] = {
    "standing, arm, turning": (frozenset({"idle", "stand", "arm_raise", "wave", "wave_left", "wave_right",
                                          "turn_in_place"}), 0.90),
    "walking, sitting, box": (frozenset({"navigate", "avoid_obstacle", "walk_slow", "sit", "carry_box"}), 0.75),
}
UNTARGETED = "other families (no target)"
# ... and MPIPE (m) over the episodes that stay up.
MPIPE_TARGET = 0.10


def family(clip_name: str) -> str:
    """The task family of a clip: its name without a trailing ``_<index>``, nor the split that
    ``generation.data.heldout.clip_name`` puts before it (``sit_val_2`` is ``sit``)."""
    return re.sub(r"(_(train|val))?_\d+$", "", clip_name)


def by_family(results: dict[str, dict[str, dict]]) -> dict[str, dict[str, dict]]:
    """The same results with each motion set split into one set per task family (``"DATA: FAMILY"``);
    each family's ``mean`` is the mean over its clips, as :func:`agents.evaluate.evaluate` means over clips."""
    out: dict[str, dict[str, dict]] = {}
    for data, by_policy in results.items():
        for label, result in by_policy.items():
            groups: dict[str, dict[str, dict]] = {}
            for name, clip in result["per_clip"].items():
                groups.setdefault(family(name), {})[name] = clip
            for name, clips in sorted(groups.items()):
                mean = {k: float(np.mean([c[k] for c in clips.values()])) for k in (*METRIC_NAMES, "completed")}
                mean["success_rate"] = float(np.mean([c["success"] for c in clips.values()]))
                out.setdefault(f"{data}: {name}", {})[label] = {**result, "per_clip": clips, "mean": mean}
    return out


def table(results: dict[str, dict[str, dict]]) -> str:
    """Markdown in the paper's layout: one block of rows per motion set."""
    head = ["Data", "Method", *(m.upper() for m in METRIC_NAMES), "stays up (episodes)", "completed"]
    lines = ["| " + " | ".join(head) + " |", "|---|---|" + "---:|" * (len(head) - 2)]
    for data, by_policy in results.items():
        for label, result in by_policy.items():
            mean = result["mean"]
            clips = result["per_clip"].values()
            total = sum(c.get("episodes", 1) for c in clips)
            up = round(sum(c["success"] * c.get("episodes", 1) for c in clips))
            cells = [data, label, *(f"{mean[m]:.4f}" for m in METRIC_NAMES), f"{up}/{total}",
                     f"{mean['completed']:.2f}"]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def versus(results: dict[str, dict[str, dict]], reference: str) -> str:
    """Markdown: each policy's metrics less ``reference``'s, clip by clip, as mean ± 95 % interval over the
    clips of each motion set (1.96 standard errors of the paired differences). The interval is over clips
    and their episodes, not over training seeds."""
    head = ["Data", f"Method − {reference}", *(m.upper() for m in METRIC_NAMES), "clips"]
    lines = ["| " + " | ".join(head) + " |", "|---|---|" + "---:|" * (len(head) - 2)]
    for data, by_policy in results.items():
        if reference not in by_policy:
            raise ValueError(f"--versus {reference!r} is not one of the policies: {sorted(by_policy)}")
        base = by_policy[reference]["per_clip"]
        for label, result in by_policy.items():
            if label == reference:
                continue
            cells = [data, label]
            for metric in METRIC_NAMES:
                diff = np.array([clip[metric] - base[name][metric] for name, clip in result["per_clip"].items()])
                half = 1.96 * diff.std(ddof=1) / np.sqrt(len(diff)) if len(diff) > 1 else float("nan")
                cells.append(f"{diff.mean():+.4f} ± {half:.4f}")
            lines.append("| " + " | ".join([*cells, str(len(base))]) + " |")
    return "\n".join(lines) + "\n"


def episode_endings(clip: dict) -> list[str]:
    """How each episode of one clip's result ended: "up" (no failure), a failure's name, or
    ``end_effector_height (BODY)``."""
    if "terminations" in clip:
        causes = clip["terminations"]
        bodies = clip.get("end_effectors", [None] * len(causes))  # evaluations saved before the field
    else:
        causes, bodies = [clip["termination_cause"]], [clip.get("end_effector")]
    return [("up" if cause is None else cause.replace("end_effector_height", f"end_effector_height ({body})")
             if body else cause) for cause, body in zip(causes, bodies)]


def endings(results: dict[str, dict[str, dict]]) -> str:
    """Markdown: per motion set (or family) and policy, how many episodes ended each way."""
    lines = ["| Data | Method | episodes | how they ended |", "|---|---|---:|---|"]
    for data, by_policy in results.items():
        for label, result in by_policy.items():
            counts: dict[str, int] = {}
            for clip in result["per_clip"].values():
                for ending in episode_endings(clip):
                    counts[ending] = counts.get(ending, 0) + 1
            ways = ", ".join(f"{way} {n}" for way, n in sorted(counts.items(), key=lambda item: (-item[1], item[0])))
            lines.append(f"| {data} | {label} | {sum(counts.values())} | {ways} |")
    return "\n".join(lines) + "\n"


def clip_episodes(clip: dict) -> list[dict]:
    """Each episode of one clip's result (metrics, success): ``per_episode``, or the clip itself for one episode."""
    if "per_episode" in clip:
        return clip["per_episode"]
    if clip.get("episodes", 1) > 1:
        raise ValueError("an evaluation of several episodes per clip without 'per_episode' (saved before the field)")
    return [clip]


def target_group(family_name: str) -> str:
    return next((group for group, (families, _) in STAY_UP_TARGETS.items() if family_name in families), UNTARGETED)


def targets(results: dict[str, dict[str, dict]]) -> str:
    """Markdown: per motion set, target group and policy, the episodes that stay up against the group's target
    and MPIPE over those episodes against :data:`MPIPE_TARGET`; ``met`` when both hold."""
    lines = ["| Data | families | Method | stays up | needed | MPIPE, episodes up | needed | met |",
             "|---|---|---|---:|---:|---:|---:|---|"]
    for data, by_policy in results.items():
        for label, result in by_policy.items():
            groups: dict[str, list[dict]] = {}
            for name, clip in result["per_clip"].items():
                groups.setdefault(target_group(family(name)), []).extend(clip_episodes(clip))
            for group in (*STAY_UP_TARGETS, UNTARGETED):
                if group not in groups:
                    continue
                episodes = groups[group]
                up = [e for e in episodes if e["success"]]
                mpipe = float(np.mean([e["mpipe"] for e in up])) if up else float("nan")
                share = len(up) / len(episodes)
                if group == UNTARGETED:
                    needed, mpipe_needed, met = "", "", ""
                else:
                    target = STAY_UP_TARGETS[group][1]
                    ok = share >= target and mpipe <= MPIPE_TARGET  # no episode up: MPIPE is nan, not met
                    needed, mpipe_needed, met = f"{target:.0%}", f"{MPIPE_TARGET:.2f}", "yes" if ok else "no"
                mpipe_cell = f"{mpipe:.4f}" if up else "–"
                lines.append(f"| {data} | {group} | {label} | {len(up)}/{len(episodes)} ({share:.0%}) | {needed} "
                             f"| {mpipe_cell} | {mpipe_needed} | {met} |")
    return "\n".join(lines) + "\n"


def settings(results: dict[str, dict[str, dict]]) -> str:
    """One line: how the policies were evaluated and what each was trained with."""
    first = next(iter(next(iter(results.values())).values()))
    episodes = first.get("episodes", 1)
    parts = [f"Settings: {episodes} episode{'s' if episodes > 1 else ''} per clip, reset noise "
             f"x{first.get('reset_noise_scale', 0.0):g}, seed {first['seed']}"
             + (f", the first {first['horizon_s']:g} s of each clip" if first.get("horizon_s") else "")
             + "".join(f", {name} threshold {value:g}" for name, value in (first.get("thresholds") or {}).items())]
    for label, result in next(iter(results.values())).items():
        trained = result.get("training")
        if trained:
            rewards = "only-positive" if trained["clip_negative_rewards"] else "unclipped"
            parts.append(f"{label}: variant {trained['variant']}, iteration {trained['iteration']}, "
                         f"{rewards} step rewards (clip_negative_rewards={trained['clip_negative_rewards']})")
    return "; ".join(parts) + ".\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--motions", action="append", help="'builtin' or a folder of clips (repeatable)")
    parser.add_argument("--policy", action="append", type=parse_labelled, default=[], metavar="LABEL=PATH")
    parser.add_argument("--clip", action="append", help="only these clips of every motion set (repeatable)")
    parser.add_argument("--episodes", type=int, default=1, help="episodes per clip (needs --reset-noise-scale)")
    parser.add_argument("--reset-noise-scale", type=float, default=0.0)
    parser.add_argument("--out", type=Path, help="folder for tracking_table.md and tracking_table.json")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars (on stderr)")
    parser.add_argument("--by-family", action="store_true", help="also one block of rows per task family of each set")
    parser.add_argument("--versus", metavar="LABEL", help="also the paired per-clip differences from this policy")
    parser.add_argument("--failure-threshold", action="append", type=parse_labelled, default=[],
                        metavar="NAME=METERS", help="replace a failure's threshold for this evaluation (a diagnosis: "
                        "e.g. end_effector_height=100 shows how episodes end without that failure)")
    parser.add_argument("--endings", action="store_true", help="also how the episodes ended (failure, and which "
                        "wrist or ankle for end_effector_height)")
    parser.add_argument("--targets", action="store_true", help="also issue 17's acceptance: stays up per group of "
                        "families against its target, and MPIPE over the episodes that stay up")
    parser.add_argument("--horizon-s", type=float, help="end every episode after this many seconds (default: at the "
                        "clip's end), to compare policies that fall at different times over the same stretch")
    args = parser.parse_args(argv)
    if args.versus is not None and args.versus not in (BASELINE, *(label for label, _ in args.policy)):
        parser.error(f"--versus {args.versus!r} is not a --policy label (or {BASELINE!r})")
    try:
        thresholds = {name: float(value) for name, value in args.failure_threshold}
        TerminationConfig(**thresholds)
    except (TypeError, ValueError) as error:
        parser.error(f"--failure-threshold: {error}")
    policies = {BASELINE: FeedforwardPolicy(), **{label: load_policy(path) for label, path in args.policy}}
    results = {data: {label: evaluate(policy, motions=data, clips=args.clip, episodes=args.episodes,
                                      reset_noise_scale=args.reset_noise_scale, progress=not args.no_progress,
                                      desc=f"{data}: {label}", horizon_s=args.horizon_s, thresholds=thresholds)
                      for label, policy in policies.items()}
               for data in args.motions or ["builtin"]}
    checked = targets(results) + "\n" if args.targets else ""  # over whole sets, before the family split
    if args.by_family:  # each whole set first, then its families
        results = {**results, **by_family(results)}
    text = (table(results) + "\n" + (versus(results, args.versus) + "\n" if args.versus else "") + checked
            + (endings(results) + "\n" if args.endings else "") + settings(results))
    print(text)
    if args.out:
        atomic_write_text(args.out / "tracking_table.md", text)
        atomic_write_text(args.out / "tracking_table.json", json.dumps(results, indent=2))
        print(f"written: {args.out / 'tracking_table.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
