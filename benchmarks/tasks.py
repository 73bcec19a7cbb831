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

Each (task, seed, condition) result is appended to ``trials.jsonl`` under ``--out`` as soon as it
is known, so a stopped run resumes where it stopped (same settings). The report (``tasks.md``,
``tasks.csv``) counts what is there.

    python benchmarks/tasks.py [--trials 50] [--workers 2] [--general-policy PATH] [--out outputs/benchmarks/tasks]
    python benchmarks/tasks.py --quick        # 2 trials per task, short motions: every code path, for CI
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import csv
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
    from generation.vlm.model import MotionGenerator

    config = PipelineConfig(max_tokens=settings["max_tokens"], hold_s=settings["hold_s"])
    _STATE.update(settings=settings, config=config, renderer=EgoRenderer(), retargeter=scene_retargeter(config),
                  generate=local_generation(MotionGenerator.from_pretrained(settings["generator"])),
                  policy=load_policy(settings["policy"]),
                  general=load_policy(settings["general_policy"]) if settings["general_policy"] else None)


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


def run_unit(task: str, seed: int, wanted: list[str]) -> list[dict]:
    """The wanted conditions of one trial, as result records."""
    from generation.data.procedural import generate_with_info
    from generation.pipeline.tasks import sample_trial
    from generation.pipeline.trial import ablate, to_clip

    config, retargeter = _STATE["config"], _STATE["retargeter"]
    trial, image = sample_trial(task, seed, _STATE["renderer"])
    out: dict[str, dict] = {}
    if {"demo_kin", "demo_tracked"} & set(wanted):
        demo = generate_with_info(trial.scene, np.random.default_rng([seed, 7])).motion
        clip = to_clip(demo, trial.staged.spec, config, retargeter)
        out["demo_kin"] = _kinematic(clip, trial)
        if "demo_tracked" in wanted:
            out["demo_tracked"] = _physical(clip, trial, _STATE["policy"], seed)
    for modality, (kin, tracked) in ABLATION.items():
        physical = [c for c in (tracked, "general" if modality == "image_text" else None) if c in wanted]
        if kin not in wanted and not physical:
            continue
        seen_image, seen_text = ablate(image, trial.instruction, modality)
        generated = _STATE["generate"](seen_image, seen_text, config.max_tokens)
        clip = to_clip(generated.motion, trial.staged.spec, config, retargeter)
        out[kin] = {**_kinematic(clip, trial), "tokens": len(generated.tokens)}
        if tracked in wanted:
            out[tracked] = _physical(clip, trial, _STATE["policy"], seed)
        if "general" in wanted and modality == "image_text" and _STATE["general"] is not None:
            out["general"] = _physical(clip, trial, _STATE["general"], seed)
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
    return out + [c for m in ("text", "image") for c in ABLATION[m]]


def run(args: argparse.Namespace) -> list[dict]:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    settings = {"generator": str(args.generator), "policy": str(args.policy), "general_policy": args.general_policy,
                "max_tokens": args.max_tokens, "hold_s": args.hold_s}
    settings_path = out / "settings.json"
    if settings_path.is_file() and json.loads(settings_path.read_text()) != settings:
        sys.exit(f"tasks: {out} holds results made with other settings ({settings_path}); pass another --out")
    atomic_write_text(settings_path, json.dumps(settings, indent=2) + "\n")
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


def failure_reasons(records: list[dict], condition: str, top: int = 3) -> dict[str, list[str]]:
    """The commonest failure reasons per task (numbers stripped so that alike reasons group)."""
    import re

    out = {}
    for task in TASK_IDS:
        reasons = collections.Counter(re.sub(r"[-\d.]+", "#", r["reason"]) for r in records
                                      if r["task"] == task and r["condition"] == condition and not r["success"])
        out[task] = [f"{n}x {reason}" for reason, n in reasons.most_common(top)]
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
    cpu = platform.processor() or platform.machine()
    lines += ["", f"Settings: generator {args.generator}, interactive tracker {args.policy}, general tracker "
                  f"{args.general_policy or 'none given'}, max tokens {args.max_tokens or 'the generator limit'}, "
                  f"hold {args.hold_s} s; 95 % Wilson intervals. Machine: {cpu}, {os.cpu_count()} cores."]
    return "\n".join(lines)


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
    parser.add_argument("--quick", action="store_true", help="2 trials per task, 8-token motions, 0.5 s hold")
    args = parser.parse_args(argv)
    quick = {"trials": 2, "max_tokens": 8, "hold_s": 0.5} if args.quick else {"trials": 50, "hold_s": 2.5}
    for name, value in quick.items():  # what the command line leaves out
        if getattr(args, name) is None:
            setattr(args, name, value)
    if args.quick and args.out == "outputs/benchmarks/tasks":
        args.out = "outputs/benchmarks/tasks_quick"
    if not 1 <= args.trials <= 10_000 or not 1 <= args.workers <= 64:
        parser.error("--trials must be in 1..10000 and --workers in 1..64")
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
