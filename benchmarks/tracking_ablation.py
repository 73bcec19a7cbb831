"""The paper's tracking-table comparison rows, trained here at one equal, stated budget.

Each variant (``ours``, ``wo_curr``, ``wo_as``, ``wo_fc``, ``wo_interact``) is trained from scratch by
``zerowbc train`` with the same motions, seed, iterations and settings, then all of them are scored
by ``benchmarks/tracking_table.py`` on the held-out split, one block of rows per task family, beside
the reference-feedforward baseline and (with ``--shipped``) the shipped CPU tracker.

``wo_interact`` is the paper's general tracker too: both use the field's standard reward set and
drop the interaction targets (``zerowbc_envs.tasks.tracking.config.ablation``), so one run fills
both rows. A run already in ``--out`` is resumed exactly up to ``--iterations``, so the command can
be stopped and rerun; ``--no-train`` only scores what is there.

Without ``--motions`` / ``--heldout`` it builds the task set's train split (``--per-task`` clips of
every family, plus the built-in clips) and held-out split (``--heldout-per-task``) under ``--out``,
with ``python -m generation.data.heldout ... --set tasks``, which rebuilds them bit for bit.

    python benchmarks/tracking_ablation.py --out runs/tracking_ablation --iterations 1200 --init-std 0.3 \\
        --shipped checkpoints/tracker_cpu/policy.pt

At the trainer's default schedule (the paper's: the next difficulty level after 2,000 iterations, or
earlier by MPJPE/MPJAE thresholds that CPU-budget runs do not reach) a 1,200-iteration run trains on
the lowest level only: idle, arm and wave clips. ``--level-iterations 300`` unlocks the task set's four
levels at iterations 300, 600 and 900.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from pathlib import Path

from agents.torchrl.train import CHECKPOINT_NAME, HISTORY_NAME, POLICY_NAME
from zerowbc_envs.tasks.tracking.config import VARIANTS as ALL_VARIANTS

VARIANTS = tuple(v for v in ALL_VARIANTS if v != "general")  # general is wo_interact's configuration
LABELS = {"ours": "ours", "wo_curr": "w/o Curr.", "wo_as": "w/o A.S.", "wo_fc": "w/o F.C.",
          "wo_interact": "w/o Interact. (the general tracker)"}


def trained_iteration(run: Path) -> int:
    """The iteration of the run's last written policy, 0 when it has none."""
    history = run / HISTORY_NAME
    if not history.exists():
        return 0
    records = json.loads(history.read_text())
    return int(records[-1]["iteration"]) if records else 0


def saved_level_iterations(run: Path) -> int | None:
    """The curriculum timer a run in ``run`` trains with (runs older than the setting: the default), or None."""
    from agents.torchrl.checkpoint_io import load_checkpoint
    from agents.torchrl.train import saved_setting

    checkpoint = run / CHECKPOINT_NAME
    return saved_setting(load_checkpoint(checkpoint)["config"], "level_iterations") if checkpoint.exists() else None


def built_set(folder: Path, split: str, per_task: int, with_builtin: bool) -> str:
    """The task set's ``split`` in ``folder``, written by ``generation.data.heldout`` unless it is there."""
    if not folder.is_dir():  # built beside it and renamed, so an interrupted build is not taken for a set
        partial = folder.with_name(folder.name + ".partial")
        shutil.rmtree(partial, ignore_errors=True)
        command = [sys.executable, "-m", "generation.data.heldout", str(partial), "--split", split, "--set", "tasks",
                   "--per-task", str(per_task)] + (["--with-builtin"] if with_builtin else [])
        if subprocess.call(command) != 0:
            raise SystemExit(2)
        partial.rename(folder)
    return str(folder)


def train_command(variant: str, run: Path, args: argparse.Namespace) -> list[str]:
    command = [sys.executable, "-m", "agents.cli", "train", "--out-dir", str(run), "--iterations", str(args.iterations)]
    if (run / CHECKPOINT_NAME).exists():
        return command + ["--resume"]
    command += ["--variant", variant, "--motions", args.motions, "--seed", str(args.seed),
                "--num-envs", str(args.num_envs), "--force"]
    if args.init_std is not None:
        command += ["--init-std", str(args.init_std)]
    if args.level_iterations is not None:
        command += ["--level-iterations", str(args.level_iterations)]
    return command


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, required=True, help="one run folder per variant, and table/")
    parser.add_argument("--variants", nargs="+", choices=VARIANTS, default=list(VARIANTS))
    parser.add_argument("--iterations", type=int, default=1200, help="the equal budget, per variant")
    parser.add_argument("--num-envs", type=int, default=64)
    parser.add_argument("--motions", help="training motions: 'builtin' or a folder (default: the task set's train split)")
    parser.add_argument("--heldout", help="evaluation motions: 'builtin' or a folder (default: its held-out split)")
    parser.add_argument("--per-task", type=int, default=8, help="train clips per family of the built set")
    parser.add_argument("--heldout-per-task", type=int, default=4, help="held-out clips per family of the built set")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--init-std", type=float, help="initial action std of every variant (default: the trainer's)")
    parser.add_argument("--level-iterations", type=int,
                        help="progressive exposure's per-level timer of every variant (default: the trainer's 2,000, "
                             "which keeps a run shorter than that on the lowest level; the task set has 4 levels)")
    parser.add_argument("--shipped", help="also score this policy (the shipped tracker) as a reference row")
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--reset-noise-scale", type=float, default=0.3)
    parser.add_argument("--horizon-s", type=float, help="score only the first seconds of each clip (tracking_table)")
    parser.add_argument("--table", default="table", help="folder under --out for the table (or an absolute path)")
    parser.add_argument("--no-train", action="store_true", help="score the runs in --out as they are")
    args = parser.parse_args(argv)
    if min(args.iterations, args.num_envs, args.episodes, args.per_task, args.heldout_per_task) < 1:
        parser.error("--iterations, --num-envs, --episodes, --per-task and --heldout-per-task must be >= 1")
    if args.level_iterations is not None and args.level_iterations < 0:
        parser.error("--level-iterations must be >= 0")
    if args.motions is None and not args.no_train:
        args.motions = built_set(args.out / "motions_train", "train", args.per_task, with_builtin=True)
    if args.heldout is None:
        args.heldout = built_set(args.out / "motions_heldout", "heldout", args.heldout_per_task, with_builtin=False)
    if not args.no_train:  # every row of one table trains at one curriculum schedule
        from agents.torchrl.train import TrainConfig

        wanted = TrainConfig().level_iterations if args.level_iterations is None else args.level_iterations
        for variant in args.variants:
            held = saved_level_iterations(args.out / variant)
            if held is not None and held != wanted:
                print(f"tracking_ablation: {args.out / variant} trained with --level-iterations {held}, not "
                      f"{wanted}; give a new --out for a comparison at another schedule", file=sys.stderr)
                return 2
    for variant in args.variants:
        run = args.out / variant
        if not args.no_train and trained_iteration(run) < args.iterations:
            print(f"training {variant} to iteration {args.iterations} in {run}", flush=True)
            if subprocess.call(train_command(variant, run, args)) != 0:
                print(f"tracking_ablation: training {variant} failed; its run is left in {run}", file=sys.stderr)
                return 2
    missing = [v for v in args.variants if not (args.out / v / POLICY_NAME).exists()]
    if missing:
        print(f"tracking_ablation: no {POLICY_NAME} for {', '.join(missing)} in {args.out}", file=sys.stderr)
        return 2
    table_args = [sys.executable, str(Path(__file__).with_name("tracking_table.py")), "--motions", args.heldout,
                  "--episodes", str(args.episodes), "--reset-noise-scale", str(args.reset_noise_scale),
                  "--by-family", "--no-progress", "--out", str(args.out / args.table)]
    if args.horizon_s is not None:
        table_args += ["--horizon-s", str(args.horizon_s)]
    if "ours" in args.variants:
        table_args += ["--versus", "ours"]
    if args.shipped:
        table_args += ["--policy", f"shipped CPU tracker={args.shipped}"]
    for variant in args.variants:
        table_args += ["--policy", f"{LABELS[variant]}={args.out / variant / POLICY_NAME}"]
    return subprocess.call(table_args)


if __name__ == "__main__":
    raise SystemExit(main())
