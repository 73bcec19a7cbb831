"""The paper's three generation tables, each model trained here at an equal, stated budget.

    python benchmarks/generation_ablation.py --dataset outputs/egosynth_v1 [--runs runs/gen_ablation] \\
        [--jobs 2] [--per-set 0] [--repetitions 20] [--out outputs/generation_ablation] [--no-train] \\
        [--stage1-steps 1200] [--stage2-epochs 30] [--ground-epochs 30]     # smaller: a quick check

Trains (resuming whatever a killed earlier call left; a run with a ``final/`` is done) and then scores:

- **training data** (the paper's "different fine-tuning data"): ego-general only (its Nymeria), + text-only
  (its HumanML3D), + stage 2 on ego-interaction (its self-collected data); on both test sets.
- **modality** (its modality ablation): one model per input, image only, text only, image + text, each
  trained on all data through both stages, and given only its input at test time.
- **text-only baseline** (its MotionGPT comparison, "under the same Nymeria training and testing
  setting"): a GPT-2 of the tiny generator's width and depth over the same BPE and motion tokens
  (generation.vlm.text_gpt), against ours, both trained on ego-general only; ego-general test set.

Budgets, the same for every row of a table: stage 1 is 1,200 optimizer steps of 8 samples (the shipped
recipe: 2 epochs of the 4,800 ego-general + text-only rows; ego-general alone gets 4 epochs of its 2,400;
on another dataset the nearest whole number of epochs, with a warning), stage 2 is the preset's 30
epochs of the 1,600 ego-interaction rows (6,000 steps). Every image model
starts from one shared stage-0 grounding run (the tiny tower's stand-in for the 3B model's pretraining,
generation.vlm.grounding); its 30 epochs are stated once, not per row. The budget column gives each
row's optimizer steps and the minutes they took (the summed wall time of its steps, one thread each;
runs that share cores take longer) from the runs' histories.

Scores as benchmarks/generation_table.py: greedy motions from each test row's first image and
instruction, FID / R@3 / MM-Dist / diversity by the shipped evaluator, mean ± 95 % interval over
``--repetitions`` repetitions; ``goal_m`` is where the pelvis ends against the task's target.
Writes ``data.csv``, ``modality.csv``, ``baseline.csv`` and ``tables.md`` under --out.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import torch

from generation.data.reader import read_split
from generation.vlm.decoding import MODES
from zerowbc_envs.utils.atomic import atomic_write_text

BATCH = 8  # the stage presets' samples per step
GROUND = "ground"


@dataclass(frozen=True)
class Run:
    """One training run: ``zerowbc vlm <command> <args>``, started once ``after`` has its final/."""

    name: str
    command: str  # "ground" or "train"
    args: tuple[str, ...]
    after: str | None = None


def stage1_epochs(dataset: str, sources: tuple[str, ...], steps: int) -> int:
    """Whole epochs of ``sources``' training rows that make ``steps`` optimizer steps (the nearest, >= 1)."""
    rows = len(read_split(dataset, "train", columns=["id"], sources=list(sources)))
    epochs = max(1, round(steps * BATCH / rows))
    if epochs * (rows // BATCH) != steps:
        print(f"generation_ablation: warning: {rows} training rows of {'+'.join(sources)} make "
              f"{epochs * (rows // BATCH)} steps in {epochs} epochs, not {steps}", file=sys.stderr)
    return epochs


def plan(dataset: str, runs: Path, stage1_steps: int = 1_200, stage2_epochs: int = 30,
         ground_epochs: int = 30, seed: int = 0, tables: tuple[str, ...] | None = None) -> list[Run]:
    """The runs of ``tables`` (default: all three) and the runs they start from, in dependency order.

    ``seed`` seeds every run (initialisation and data order); another seed in another ``runs`` folder
    repeats the study.
    """
    general, both = ("ego_general",), ("ego_general", "text_only")

    def stage1(name, sources, model, modality, after=GROUND):
        args = ["--preset", "stage1", "--model", model, "--modality", modality,
                "--epochs", str(stage1_epochs(dataset, sources, stage1_steps))]
        for source in sources:
            args += ["--source", source]
        return Run(name, "train", (*args, "--seed", str(seed)), after)

    def stage2(name, start, modality):
        return Run(name, "train", ("--preset", "stage2", "--model", str(runs / start / "final"), "--modality",
                                   modality, "--epochs", str(stage2_epochs), "--seed", str(seed)), start)

    ground = str(runs / GROUND / "final")
    every = [
        Run(GROUND, "ground", ("--epochs", str(ground_epochs), "--seed", str(seed))),
        stage1("general", general, ground, "image_text"),
        stage1("general_text", both, ground, "image_text"),
        stage2("all", "general_text", "image_text"),
        stage1("text_s1", both, ground, "text"),
        stage2("text_all", "text_s1", "text"),
        stage1("image_s1", both, ground, "image"),
        stage2("image_all", "image_s1", "image"),
        stage1("gpt_general", general, "tiny-gpt", "text", after=None),
    ]
    by_name = {run.name: run for run in every}
    needed = {name for table in (tables or TABLES) for _, _, steps in TABLES[table][0] for name in steps}
    for name in list(needed):
        while (after := by_name[name].after) is not None:
            needed.add(after)
            name = after
    return [run for run in every if run.name in needed]


def train_all(runs: list[Run], runs_dir: Path, dataset: str, jobs: int) -> None:
    """Run ``runs`` with up to ``jobs`` at once, each resumed from its checkpoint where one exists."""
    pending = list(runs)
    running: dict[str, tuple[subprocess.Popen, object]] = {}

    def done(name: str) -> bool:
        return (runs_dir / name / "final" / "config.json").is_file()

    pending = [r for r in pending if not done(r.name)]
    while pending or running:
        for run in [r for r in pending if (r.after is None or done(r.after))][:max(0, jobs - len(running))]:
            out = runs_dir / run.name
            resume = (out / "checkpoint.safetensors").is_file()
            cmd = [sys.executable, "-m", "generation.vlm", "-q", run.command, "--out-dir", str(out)]
            cmd += ["--resume"] if resume else ["--dataset", dataset, *run.args]
            out.mkdir(parents=True, exist_ok=True)
            log = open(runs_dir / f"{run.name}.log", "a")
            print(f"[{time.strftime('%H:%M:%S')}] {'resume' if resume else 'start'} {run.name}", flush=True)
            running[run.name] = (subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT), log)
            pending.remove(run)
        time.sleep(5)
        for name, (proc, log) in list(running.items()):
            if proc.poll() is not None:
                log.close()
                del running[name]
                if proc.returncode != 0:
                    for other, _ in running.values():
                        other.terminate()
                    raise SystemExit(f"generation_ablation: run {name} failed (status {proc.returncode}); see "
                                     f"{runs_dir / (name + '.log')}")
                print(f"[{time.strftime('%H:%M:%S')}] done {name}", flush=True)
        if pending and not running and not any(r.after is None or done(r.after) for r in pending):
            raise SystemExit("generation_ablation: runs wait on a run that did not finish")


def budget(runs_dir: Path, names: tuple[str, ...]) -> str:
    """Optimizer steps per stage and the minutes they took (summed step wall time, the runs' histories)."""
    parts, seconds = [], 0.0
    for name in names:
        history = json.loads((runs_dir / name / "history.json").read_text())["train"]
        parts.append(f"{len(history):,}")
        seconds += sum(h["seconds"] for h in history)
    return f"{' + '.join(parts)} steps, {seconds / 60:.1f} min"


def mismatches(runs: list[Run], runs_dir: Path) -> list[str]:
    """Where a trained run's checkpoint disagrees with the plan's ``--epochs`` / ``--seed`` (scored as it is,
    such a run would be labelled with a budget or seed it was not trained with)."""
    from safetensors import safe_open

    from generation.training_state import META_KEY

    found = []
    for run in runs:
        planned = {run.args[i].lstrip("-"): run.args[i + 1] for i in range(len(run.args) - 1)
                   if run.args[i] in ("--epochs", "--seed")}
        path = runs_dir / run.name / "checkpoint.safetensors"
        try:
            with safe_open(str(path), "pt") as handle:
                trained = json.loads(handle.metadata()[META_KEY])["config"]
        except Exception as error:  # safetensors raises its own types for corrupt headers
            found.append(f"{path}: not a readable training checkpoint ({type(error).__name__})")
            continue
        found += [f"{run.name} was trained with {key} {trained.get(key)}, the plan asks {value}"
                  for key, value in planned.items() if str(trained.get(key)) != value]
    return found


TABLES = {
    # table -> rows of (label, final run, the runs whose steps it took), and the test sets
    "data": ([("ego-general", "general", ("general",)),
              ("ego-general + text-only", "general_text", ("general_text",)),
              ("ego-general + text-only, then ego-interaction", "all", ("general_text", "all"))],
             ("ego_general", "ego_interaction")),
    "modality": ([("image only", "image_all", ("image_s1", "image_all")),
                  ("text only", "text_all", ("text_s1", "text_all")),
                  ("image + text", "all", ("general_text", "all"))],
                 ("ego_general", "ego_interaction")),
    "baseline": ([("MotionGPT-style GPT-2, text only", "gpt_general", ("gpt_general",)),
                  ("ours (Qwen2.5-VL tiny), image + text", "general", ("general",))],
                 ("ego_general",)),
}
TITLES = {"data": "Training data (each row also includes the rows above it)",
          "modality": "Modality: one model per input, trained on all data, both stages",
          "baseline": "Text-only baseline: both trained on ego-general only (the paper's Nymeria setting)"}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", required=True)
    parser.add_argument("--runs", default="runs/gen_ablation")
    parser.add_argument("--jobs", type=int, default=2, help="training runs at once (one CPU thread each)")
    parser.add_argument("--evaluator", default="checkpoints/evaluator_cpu")
    parser.add_argument("--per-set", type=int, default=0, help="test samples per test set (0: all)")
    parser.add_argument("--repetitions", type=int, default=20)
    parser.add_argument("--out", default="outputs/generation_ablation")
    parser.add_argument("--no-train", dest="train", action="store_false", help="score the runs that exist")
    parser.add_argument("--stage1-steps", type=int, default=1_200)
    parser.add_argument("--stage2-epochs", type=int, default=30)
    parser.add_argument("--ground-epochs", type=int, default=30)
    parser.add_argument("--seed", type=int, default=0, help="seed of every run (use another --runs folder)")
    parser.add_argument("--decoding", choices=MODES, default="greedy",
                        help="how the scored motions are decoded (benchmarks/generation_table.py)")
    parser.add_argument("--tables", nargs="+", choices=list(TABLES), default=list(TABLES),
                        help="the tables to train and score (default: all three)")
    args = parser.parse_args(argv)
    if args.jobs < 1 or args.per_set < 0 or args.repetitions < 2:
        parser.error("--jobs must be >= 1, --per-set >= 0 and --repetitions >= 2")
    if min(args.stage1_steps, args.stage2_epochs, args.ground_epochs) < 1:
        parser.error("--stage1-steps, --stage2-epochs and --ground-epochs must be >= 1")
    if not (Path(args.dataset) / "manifest.json").is_file():
        parser.exit(2, f"generation_ablation: {args.dataset} is not a built dataset (no manifest.json)\n")
    runs_dir = Path(args.runs)
    runs = plan(args.dataset, runs_dir, args.stage1_steps, args.stage2_epochs, args.ground_epochs, args.seed,
                tuple(args.tables))
    if args.train:
        train_all(runs, runs_dir, args.dataset, args.jobs)
    missing = [r.name for r in runs if not (runs_dir / r.name / "history.json").is_file()]
    if missing:
        parser.exit(2, f"generation_ablation: {runs_dir} lacks the trained runs {missing}; train them first "
                       f"(without --no-train)\n")
    wrong = mismatches(runs, runs_dir)
    if wrong:  # training would have refused these too (a resume with other settings)
        parser.exit(2, f"generation_ablation: {runs_dir} holds other runs than planned: {wrong[0]}"
                       f"{f' (and {len(wrong) - 1} more)' if len(wrong) > 1 else ''}; pass the settings they "
                       f"were trained with (--seed, --stage1-steps, --stage2-epochs, --ground-epochs)\n")
    torch.set_num_threads(1)

    from generation_table import csv_text, generated_row, markdown, real_row, test_rows  # benchmarks/, beside this

    from generation.evaluator.model import MotionTextEvaluator
    from generation.vlm.loading import load_generator

    evaluator = MotionTextEvaluator.from_pretrained(args.evaluator)
    rows_of = {s: test_rows(args.dataset, s, args.per_set) for s in ("ego_general", "ego_interaction")}
    scored: dict[tuple[str, str], dict] = {}
    text = [f"Generation ablations on {args.dataset} (test splits, {args.decoding}), scored by {args.evaluator} "
            f"({evaluator.config.texts} texts); "
            f"mean ± 95 % interval over {args.repetitions} repetitions. Budget (one thread per run): stage 1 "
            f"{args.stage1_steps:,} steps, stage 2 {args.stage2_epochs} epochs of ego-interaction, batch {BATCH}, "
            f"seed {args.seed}; the image models share one stage-0 grounding run "
            f"({budget(runs_dir, (GROUND,))}).\n"]
    for table in args.tables:
        entries, test_sets = TABLES[table]
        results = []
        for test_set in test_sets:
            results.append(real_row(evaluator, rows_of[test_set], test_set, args.repetitions))
            for label, run, steps in entries:
                key = (run, test_set)
                if key not in scored:
                    generator = load_generator(runs_dir / run / "final")
                    scored[key] = generated_row(evaluator, generator, rows_of[test_set], test_set, label, None,
                                                args.repetitions, args.decoding)
                results.append({**scored[key], "method": f"{label} ({scored[key]['method'].rsplit('(', 1)[1]}",
                                "budget": budget(runs_dir, steps)})
        atomic_write_text(Path(args.out) / f"{table}.csv", csv_text(results, extra=("budget",)))
        text.append(f"### {TITLES[table]}\n\n{markdown(results, extra=('budget',))}\n")
    report = "\n".join(text)
    print(report)
    atomic_write_text(Path(args.out) / "tables.md", report)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
