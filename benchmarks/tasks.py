"""Task success: the paper's real-world table, in simulation, with 95 % intervals.

For every task and trial seed (a random layout, start and camera, the target in the first view;
:mod:`generation.pipeline.tasks`), each condition is judged by
:mod:`zerowbc_envs.tasks.interaction.success`:

- ``demo_kin``: the procedural demonstration the dataset would hold for this layout, judged
  kinematically (checks the criteria against motions that do the task; the data's ceiling);
- ``demo_tracked``: that demonstration executed by the interactive tracker (what the tracker loses
  on a perfect reference);
- ``gen_kin``: the generated motion (first image + instruction), judged kinematically, before physics;
- ``interactive``: the generated motion executed by the interactive tracker (``--policy``);
- ``general``: the generated motion executed by the general tracker (``--general-policy``, the
  ``general`` variant), when one is given;
- ``text_kin``/``text_tracked`` and ``image_kin``/``image_tracked``: the modality ablation (the
  generator sees only the instruction, or only the image), interactive tracker.

With ``--closed-loop`` (beyond the paper; :mod:`generation.pipeline.closed_loop`), also:

- ``closed_kin``/``closed_tracked``: closed-loop replanning every ``--replan-every`` s from the current
  view, with an ideal tracker (the robot on the reference; the final spliced reference judged
  kinematically) and with the interactive tracker in the physics;
- the dynamic variant, the task's prop displaced 0.5-1.0 m sideways at 1.0 s
  (:mod:`generation.pipeline.dynamic`), judged against the moved prop: ``dyn_open_kin`` and
  ``dyn_open_tracked`` (the open-loop motion, as ``gen_kin``/``interactive``), ``dyn_closed_kin`` and
  ``dyn_closed_tracked``.

Their settings go to ``closed_loop.json`` beside ``settings.json``, so the closed-loop columns can be
added to a folder that holds the default run's results.

Each (task, seed, condition) result is appended to ``trials.jsonl`` under ``--out`` as soon as it
is known, so a stopped run resumes where it stopped (same settings). The report (``tasks.md``,
``tasks.csv``) counts what is there.

    python benchmarks/tasks.py [--trials 50] [--workers 2] [--general-policy PATH] [--out outputs/benchmarks/tasks]
    python benchmarks/tasks.py --quick        # 2 trials per task, short motions: every code path, for CI
    python benchmarks/tasks.py --closed-loop [--replan-every 1.0] [--latency-s 0.4]   # adds the closed-loop columns
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import csv
import hashlib
import io
import json
import math
import os
import platform
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from zerowbc_envs.tasks.interaction.success import TASK_IDS
from zerowbc_envs.utils.atomic import atomic_write_text

ROOT = Path(__file__).resolve().parents[1]
SHIPPED_GENERATOR = ROOT / "checkpoints" / "generator_tiny_cpu"
MAIN_CONDITIONS = ("demo_kin", "demo_tracked", "gen_kin", "interactive", "general")
ABLATION = {"image_text": ("gen_kin", "interactive"), "text": ("text_kin", "text_tracked"),
            "image": ("image_kin", "image_tracked")}
LABELS = {"demo_kin": "demonstration, kinematic", "demo_tracked": "demonstration, tracked",
          "gen_kin": "generated, kinematic", "interactive": "interactive tracker", "general": "general tracker"}
CLOSED_CONDITIONS = ("closed_kin", "closed_tracked", "dyn_open_kin", "dyn_open_tracked", "dyn_closed_kin",
                     "dyn_closed_tracked")
CLOSED_LABELS = {"static": ("gen_kin", "closed_kin", "interactive", "closed_tracked"),
                 "dynamic": ("dyn_open_kin", "dyn_closed_kin", "dyn_open_tracked", "dyn_closed_tracked")}
PAPER = {  # the paper's real-robot success rates (interactive / general tracker; zero-shot: ZeroWBC)
    "ball_kicking": "78 / 60", "sofa_sitting": "84 / 48", "chair_navigation": "90", "chair_sitting": "76",
}


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a success rate k/n (95 % by default)."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, centre - half), min(1.0, centre + half))


# ---------------------------------------------------------------- one trial, in a worker
_STATE: dict = {}


def _init(settings: dict) -> None:
    import torch

    torch.set_num_threads(1)
    os.environ.setdefault("MUJOCO_GL", "egl")
    from agents.policies import load_policy
    from generation.data.render import EgoRenderer
    from generation.pipeline.trial import PipelineConfig, local_generation, scene_retargeter
    from generation.vlm.loading import load_generator

    config = PipelineConfig(max_tokens=settings["max_tokens"], hold_s=settings["hold_s"])
    generator = load_generator(settings["generator"])
    _STATE.update(settings=settings, config=config, renderer=EgoRenderer(), retargeter=scene_retargeter(config),
                  generator=generator, generate=local_generation(generator), policy=load_policy(settings["policy"]),
                  general=load_policy(settings["general_policy"]) if settings["general_policy"] else None)
    closed = settings.get("closed_loop")
    if closed is not None:
        from generation.pipeline.closed_loop import ClosedLoopConfig
        from generation.pipeline.dynamic import PropMove

        _STATE.update(closed=ClosedLoopConfig(replan_every_s=closed["replan_every_s"],
                                              horizon_tokens=closed["horizon_tokens"], latency_s=closed["latency_s"],
                                              max_duration_s=closed["duration_s"]),
                      move=PropMove())


def _physical(clip, trial, policy, seed: int) -> dict:
    from generation.pipeline.trial import track
    from zerowbc_envs.tasks.interaction.success import judge_physical

    start = time.perf_counter()
    tracked = track(clip, policy, _STATE["config"], trial.staged.index("target"), seed=seed,
                    variant=getattr(policy, "variant", "ours"))
    verdict = judge_physical(trial.goal, tracked.body, tracked.props)
    return {**verdict.to_dict(), "seconds": time.perf_counter() - start}


def _kinematic(clip, trial) -> dict:
    from zerowbc_envs.tasks.interaction.record import clip_body_track
    from zerowbc_envs.tasks.interaction.success import judge_kinematic

    return judge_kinematic(trial.goal, clip_body_track(clip)).to_dict()


def _closed_loop(trial, image, policy, move) -> dict:
    from generation.pipeline.closed_loop import run_closed_loop

    start = time.perf_counter()
    result = run_closed_loop(trial, image, _STATE["generator"], _STATE["renderer"], policy, _STATE["closed"],
                             _STATE["config"], _STATE["retargeter"], move, variant=getattr(policy, "variant", "ours"))
    summary = result.summary()
    verdict = result.kinematic if policy is None else result.physical
    extra = {} if policy is None else {"reference_kinematic": result.kinematic.success}
    return {**verdict.to_dict(), **extra, "tokens": summary["tokens"], "latency": summary["latency"],
            "seconds": time.perf_counter() - start}


def _closed_units(trial, image, clip, wanted: set[str]) -> dict[str, dict]:
    """The closed-loop and dynamic conditions of one trial (``clip``: its open-loop generated clip, if needed)."""
    from generation.pipeline.closed_loop import track_with_move
    from generation.pipeline.dynamic import moved_goal, plan_move
    from zerowbc_envs.tasks.interaction.record import clip_body_track
    from zerowbc_envs.tasks.interaction.success import judge_kinematic

    out, move, policy = {}, _STATE["move"], _STATE["policy"]
    if "dyn_open_kin" in wanted:
        goal = moved_goal(trial.goal, plan_move(trial, move))
        out["dyn_open_kin"] = judge_kinematic(goal, clip_body_track(clip)).to_dict()
    if "dyn_open_tracked" in wanted:
        start = time.perf_counter()
        _, verdict, _, _ = track_with_move(trial, clip, policy, move, _STATE["config"],
                                           variant=getattr(policy, "variant", "ours"))
        out["dyn_open_tracked"] = {**verdict.to_dict(), "seconds": time.perf_counter() - start}
    for name, world_policy, moving in (("closed_kin", None, None), ("closed_tracked", policy, None),
                                       ("dyn_closed_kin", None, move), ("dyn_closed_tracked", policy, move)):
        if name in wanted:
            out[name] = _closed_loop(trial, image, world_policy, moving)
    return out


def run_unit(task: str, seed: int, wanted: list[str]) -> list[dict]:
    """The wanted conditions of one trial, as result records."""
    from generation.data.procedural import generate_with_info
    from generation.pipeline.tasks import sample_trial
    from generation.pipeline.trial import to_clip
    from generation.vlm.modality import ablate

    config, retargeter = _STATE["config"], _STATE["retargeter"]
    trial, image = sample_trial(task, seed, _STATE["renderer"])
    out: dict[str, dict] = {}
    if {"demo_kin", "demo_tracked"} & set(wanted):
        demo = generate_with_info(trial.scene, np.random.default_rng([seed, 7])).motion
        clip = to_clip(demo, trial.staged.spec, config, retargeter)
        out["demo_kin"] = _kinematic(clip, trial)
        if "demo_tracked" in wanted:
            out["demo_tracked"] = _physical(clip, trial, _STATE["policy"], seed)
    open_loop = None  # the image + text clip, for the dynamic variant's open-loop columns
    dynamic_open = {"dyn_open_kin", "dyn_open_tracked"} & set(wanted)
    for modality, (kin, tracked) in ABLATION.items():
        physical = [c for c in (tracked, "general" if modality == "image_text" else None) if c in wanted]
        if kin not in wanted and not physical and not (modality == "image_text" and dynamic_open):
            continue
        seen_image, seen_text = ablate(image, trial.instruction, modality)
        generated = _STATE["generate"](seen_image, seen_text, config.max_tokens)
        clip = to_clip(generated.motion, trial.staged.spec, config, retargeter)
        open_loop = clip if modality == "image_text" else open_loop
        out[kin] = {**_kinematic(clip, trial), "tokens": len(generated.tokens)}
        if tracked in wanted:
            out[tracked] = _physical(clip, trial, _STATE["policy"], seed)
        if "general" in wanted and modality == "image_text" and _STATE["general"] is not None:
            out["general"] = _physical(clip, trial, _STATE["general"], seed)
    if set(CLOSED_CONDITIONS) & set(wanted):
        out.update(_closed_units(trial, image, open_loop, set(wanted)))
    return [{"task": task, "seed": seed, "condition": c, **v} for c, v in out.items() if c in wanted]


# ---------------------------------------------------------------- the run
def load_records(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    records = []
    for line in path.read_text().splitlines():
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:  # a line cut by a kill: that result is run again
            continue
    return records


def conditions(args: argparse.Namespace) -> list[str]:
    out = [c for c in MAIN_CONDITIONS if c != "general" or args.general_policy]
    return out + [c for m in ("text", "image") for c in ABLATION[m]] + (list(CLOSED_CONDITIONS) if args.closed_loop
                                                                         else [])


def closed_settings(args: argparse.Namespace) -> dict | None:
    if not args.closed_loop:
        return None
    return {"replan_every_s": args.replan_every, "horizon_tokens": args.horizon, "latency_s": args.latency_s,
            "duration_s": args.closed_duration_s, "move": {"time_s": 1.0, "distance": [0.5, 1.0]}}


def _check_settings(path: Path, settings: dict) -> None:
    """Results in a folder are only resumed under the settings that made them."""
    if path.is_file() and json.loads(path.read_text()) != settings:
        sys.exit(f"tasks: {path.parent} holds results made with other settings ({path}); pass another --out")
    atomic_write_text(path, json.dumps(settings, indent=2) + "\n")


def fingerprint(path: str | os.PathLike | None) -> str | None:
    """SHA-256 of a file, or of every file of a folder (relative names and contents, in sorted order)."""
    if path is None:
        return None
    path = Path(path)
    files = sorted(f for f in path.rglob("*") if f.is_file()) if path.is_dir() else [path]
    digest = hashlib.sha256()
    for file in files:
        digest.update(str(file.relative_to(path) if path.is_dir() else file.name).encode())
        digest.update(file.read_bytes())
    return digest.hexdigest()


def run(args: argparse.Namespace) -> list[dict]:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    # The weights' fingerprints too: a folder retrained or replaced under the same name does not resume.
    settings = {"generator": str(args.generator), "policy": str(args.policy), "general_policy": args.general_policy,
                "max_tokens": args.max_tokens, "hold_s": args.hold_s,
                "weights": {"generator": fingerprint(args.generator), "policy": fingerprint(args.policy),
                            "general_policy": fingerprint(args.general_policy)}}
    closed = closed_settings(args)
    _check_settings(out / "settings.json", settings)
    if closed is not None:
        _check_settings(out / "closed_loop.json", closed)
        settings = {**settings, "closed_loop": closed}  # for the workers; settings.json keeps the base ones
    log = out / "trials.jsonl"
    done = {(r["task"], r["seed"], r["condition"]) for r in load_records(log)}
    units = []
    for task in args.tasks:
        for seed in range(args.trials):
            wanted = [c for c in conditions(args) if (task, seed, c) not in done]
            if wanted:
                units.append((task, seed, wanted))
    print(f"tasks: {len(units)} trials to run ({len(done)} results already in {log})", file=sys.stderr)
    start = time.perf_counter()
    with contextlib.ExitStack() as stack:
        sink = stack.enter_context(log.open("a"))
        if args.workers > 1 and units:
            pool = stack.enter_context(ProcessPoolExecutor(args.workers, initializer=_init, initargs=(settings,)))
            results = (future.result() for future in [pool.submit(run_unit, *unit) for unit in units])
        else:  # in this process (also where the script is loaded by path and cannot be pickled)
            if units:
                _init(settings)
            results = (run_unit(*unit) for unit in units)
        for i, records in enumerate(results, 1):
            for record in records:
                sink.write(json.dumps(record, default=float) + "\n")
            sink.flush()
            if i % 10 == 0 or i == len(units):
                print(f"tasks: {i}/{len(units)} trials, {time.perf_counter() - start:.0f} s", file=sys.stderr)
    return load_records(log)


def tally(records: list[dict]) -> dict[tuple[str, str], tuple[int, int]]:
    counts: dict[tuple[str, str], list[int]] = collections.defaultdict(lambda: [0, 0])
    for r in records:
        counts[(r["task"], r["condition"])][0] += bool(r["success"])
        counts[(r["task"], r["condition"])][1] += 1
    return {k: (v[0], v[1]) for k, v in counts.items()}


def cell(counts, task: str, condition: str) -> str:
    if (task, condition) not in counts:
        return "—"
    k, n = counts[(task, condition)]
    low, high = wilson(k, n)
    return f"{100 * k / n:.0f} % [{100 * low:.0f}, {100 * high:.0f}] (n={n})"


_NUMBER = r"-?\d+(?:\.\d+)?"


def failure_reasons(records: list[dict], condition: str, top: int = 3) -> dict[str, list[str]]:
    """The commonest failure reasons per task: reasons alike but for their numbers group, and each
    number of a group is shown as its median over the group ("20x fell at 1.4 s ..., medians")."""
    import re

    out = {}
    for task in TASK_IDS:
        groups: dict[str, list[list[float]]] = collections.defaultdict(list)
        for r in records:
            if r["task"] == task and r["condition"] == condition and not r["success"]:
                groups[re.sub(_NUMBER, "#", r["reason"])].append([float(v) for v in re.findall(_NUMBER, r["reason"])])
        lines = []
        for template, numbers in sorted(groups.items(), key=lambda item: -len(item[1]))[:top]:
            pieces = template.split("#")
            medians = np.median(np.array(numbers), axis=0) if len(pieces) > 1 else []
            text = pieces[0] + "".join(f"{m:.3g}{piece}" for m, piece in zip(medians, pieces[1:]))
            lines.append(f"{len(numbers)}x {text}" + (", medians" if len(pieces) > 1 and len(numbers) > 1 else ""))
        out[task] = lines
    return out


def report(records: list[dict], args: argparse.Namespace) -> str:
    counts = tally(records)
    tasks = [t for t in TASK_IDS if t in args.tasks]
    main = [c for c in MAIN_CONDITIONS if any((t, c) in counts for t in tasks)]
    lines = ["| task | " + " | ".join(LABELS[c] for c in main) + " | paper (real G1) |",
             "|---" * (len(main) + 2) + "|"]
    for task in tasks:
        lines.append(f"| {task} | " + " | ".join(cell(counts, task, c) for c in main) + f" | {PAPER.get(task, '—')} |")
    lines += ["", "Modality ablation (interactive tracker): kinematic / tracked", "",
              "| task | image + text | text only | image only |", "|---|---|---|---|"]
    for task in tasks:
        row = [" / ".join(cell(counts, task, c).split(" (")[0] for c in ABLATION[m]) for m in ABLATION]
        lines.append(f"| {task} | " + " | ".join(row) + " |")
    lines += ["", "Commonest failures of the interactive tracker on generated motions:", ""]
    for task, reasons in failure_reasons(records, "interactive").items():
        if reasons:
            lines.append(f"- {task}: " + "; ".join(reasons))
    if any(r["condition"] in CLOSED_CONDITIONS for r in records):
        lines += closed_report(records, tasks, args)
    cpu = platform.processor() or platform.machine()
    lines += ["", f"Settings: generator {args.generator}, interactive tracker {args.policy}, general tracker "
                  f"{args.general_policy or 'none given'}, max tokens {args.max_tokens or 'the generator limit'}, "
                  f"hold {args.hold_s} s; 95 % Wilson intervals. Machine: {cpu}, {os.cpu_count()} cores."]
    return "\n".join(lines)


def closed_report(records: list[dict], tasks: list[str], args: argparse.Namespace) -> list[str]:
    """The closed-loop table (open / closed loop per column, on the same trials), the replans' wall latency
    and the failures."""
    paired = {(r["task"], r["seed"]) for r in records if r["condition"] in CLOSED_CONDITIONS}
    counts = tally([r for r in records if (r["task"], r["seed"]) in paired])
    short = lambda task, c: cell(counts, task, c).split(" (")[0]  # noqa: E731
    per_task = ", ".join(f"{t} {sum(p[0] == t for p in paired)}" for t in tasks)
    lines = ["", f"Closed loop (beyond the paper): open loop / closed loop on the same trials ({per_task}), "
                 f"replanning every {args.replan_every} s (latency modelled: {args.latency_s} s); dynamic: the "
                 f"task's prop moved 0.5-1.0 m sideways at 1 s",
             "", "| task | static, kinematic | static, tracked | dynamic, kinematic | dynamic, tracked |",
             "|---|---|---|---|---|"]
    for task in tasks:
        row = [" / ".join(short(task, c) for c in pair) for variant in CLOSED_LABELS.values()
               for pair in (variant[:2], variant[2:])]
        lines.append(f"| {task} | " + " | ".join(row) + " |")
    stages: dict[str, list[float]] = collections.defaultdict(list)
    peaks: dict[str, float] = collections.defaultdict(float)
    replans = within = 0
    for r in records:
        latency = r.get("latency") or {}
        replans += latency.get("replans", 0)
        within += latency.get("within_latency", 0)
        for stage, value in latency.items():
            if isinstance(value, dict):
                stages[stage].append(value["median"])
                peaks[stage] = max(peaks[stage], value["max"])
    if stages:
        lines += ["", f"Wall time per replan, over {replans} replans (median of the trials' medians / max, ms; "
                      "simulated time stands still meanwhile):", "",
                  "| " + " | ".join(stages) + " |", "|---" * len(stages) + "|",
                  "| " + " | ".join(f"{1e3 * float(np.median(v)):.0f} / {1e3 * peaks[k]:.0f}"
                                    for k, v in stages.items()) + " |"]
        if args.latency_s > 0:
            lines += ["", f"{within} of {replans} replans took no longer than the modelled {args.latency_s} s."]
    for condition in ("closed_tracked", "dyn_closed_tracked"):
        reasons = {t: v for t, v in failure_reasons(records, condition).items() if v}
        if reasons:
            lines += ["", f"Commonest failures, {condition}:", ""]
            lines += [f"- {task}: " + "; ".join(v) for task, v in reasons.items()]
    return lines


def write_csv(records: list[dict], path: Path) -> None:
    counts = tally(records)
    buffer = io.StringIO()
    writer = csv.writer(buffer)
    writer.writerow(["task", "condition", "successes", "trials", "rate", "low95", "high95"])
    for (task, condition), (k, n) in sorted(counts.items()):
        low, high = wilson(k, n)
        writer.writerow([task, condition, k, n, f"{k / n:.4f}", f"{low:.4f}", f"{high:.4f}"])
    atomic_write_text(path, buffer.getvalue())


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    from generation.pipeline.closed_loop import add_replanning_arguments

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--trials", type=int, help="trials per task (default 50; --quick: 2)")
    parser.add_argument("--tasks", nargs="+", default=list(TASK_IDS), choices=TASK_IDS)
    parser.add_argument("--policy", default=str(ROOT / "checkpoints" / "tracker_cpu" / "policy.pt"))
    parser.add_argument("--general-policy", dest="general_policy")
    parser.add_argument("--generator", default=str(SHIPPED_GENERATOR))
    parser.add_argument("--max-tokens", dest="max_tokens", type=int)
    parser.add_argument("--hold-s", dest="hold_s", type=float, help="hold the last pose (default 2.5 s; --quick: 0.5)")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--out", default="outputs/benchmarks/tasks")
    parser.add_argument("--quick", action="store_true",
                        help="2 trials per task, 8-token motions, 0.5 s hold (closed loop: 2 s of replanning)")
    parser.add_argument("--closed-loop", dest="closed_loop", action="store_true",
                        help="add the closed-loop and dynamic-prop conditions")
    add_replanning_arguments(parser)
    parser.add_argument("--closed-duration-s", dest="closed_duration_s", type=float,
                        help="closed loop: no view after this many simulated s (default 15; --quick: 2)")
    args = parser.parse_args(argv)
    quick = ({"trials": 2, "max_tokens": 8, "hold_s": 0.5, "closed_duration_s": 2.0} if args.quick
             else {"trials": 50, "hold_s": 2.5, "closed_duration_s": 15.0})
    for name, value in quick.items():  # what the command line leaves out
        if getattr(args, name) is None:
            setattr(args, name, value)
    if args.quick and args.out == "outputs/benchmarks/tasks":
        args.out = "outputs/benchmarks/tasks_quick"
    if not 1 <= args.trials <= 10_000 or not 1 <= args.workers <= 64:
        parser.error("--trials must be in 1..10000 and --workers in 1..64")
    if args.closed_loop:
        from generation.pipeline.closed_loop import ClosedLoopConfig

        try:
            ClosedLoopConfig(replan_every_s=args.replan_every, horizon_tokens=args.horizon, latency_s=args.latency_s,
                             max_duration_s=args.closed_duration_s)
        except ValueError as error:
            parser.error(str(error))
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    records = run(args)
    text = report(records, args)
    out = Path(args.out)
    atomic_write_text(out / "tasks.md", text + "\n")
    write_csv(records, out / "tasks.csv")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
