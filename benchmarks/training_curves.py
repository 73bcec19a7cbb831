"""Training curves of the two training studies and of the shipped models, for the benchmark report.

    python benchmarks/training_curves.py [--tracking-runs runs/tracking_ablation] \\
        [--generation-runs runs/gen_ablation_seed1] [--out outputs/benchmarks/training_curves]

- ``tracking.png``: every tracker run in ``--tracking-runs`` (the tracking ablation's variants) on
  one figure: reward, episode length and MPIPE per iteration against env steps (25-iteration means,
  from each run's history through ``agents.torchrl.curve``);
- ``generation.png``: the training loss of every run in ``--generation-runs`` (the generation
  ablation's; the motion-token loss, the grounding run's own) per optimizer step (50-step means);
- ``shipped/``: the curves the shipped checkpoints carry, copied so that the report folder stands alone.

It prints a markdown table per study: each run's length and its last smoothed values.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TRACKER_PANELS = ("reward", "episode_length", "mpipe")


def tracker_runs(folder: Path) -> list[Path]:
    from agents.torchrl.train import CHECKPOINT_NAME

    return sorted(p for p in folder.iterdir() if (p / CHECKPOINT_NAME).is_file())


def generation_runs(folder: Path) -> list[Path]:
    runs = []
    for path in sorted(folder.iterdir()):
        history = path / "history.json"
        if history.is_file() and json.loads(history.read_text()).get("train"):
            runs.append(path)
    return runs


def _figure(panels: int):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt, *plt.subplots(1, panels, figsize=(4.5 * panels, 3.4), squeeze=False)


def tracking_figure(runs: list[Path], out: Path) -> list[str]:
    from agents.torchrl.curve import chain_rows, smooth
    from zerowbc_envs.utils.atomic import atomic_path

    plt, figure, axes = _figure(len(TRACKER_PANELS))
    table = ["| run | iterations | env steps (M) | reward | episode length | MPIPE (m) |", "|---|---:|---:|---:|---:|---:|"]
    for run in runs:
        rows = chain_rows([run])
        steps = np.array([r["env_steps"] for r in rows]) / 1e6
        last = {}
        for axis, key in zip(axes[0], TRACKER_PANELS):
            raw = np.array([r[key] for r in rows], dtype=float)
            axis.plot(steps, smooth(raw), label=run.name)
            last[key] = float(np.nanmean(raw[-25:]))  # the table: the last 25 iterations
        table.append(f"| {run.name} | {len(rows):,} | {steps[-1]:.2f} | {last['reward']:.4f} | "
                     f"{last['episode_length']:.1f} | {last['mpipe']:.3f} |")
    for axis, key in zip(axes[0], TRACKER_PANELS):
        axis.set_title(key)
        axis.set_xlabel("env steps (M)")
        axis.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    figure.suptitle("tracker runs (centred 25-iteration running means)")
    figure.tight_layout()
    with atomic_path(out) as tmp:
        figure.savefig(tmp, format="png", dpi=90)
    plt.close(figure)
    return table


def generation_figure(runs: list[Path], out: Path) -> list[str]:
    from generation.curves import _smooth
    from zerowbc_envs.utils.atomic import atomic_path

    plt, figure, axes = _figure(1)
    table = ["| run | optimizer steps | loss, mean of the last 50 steps | minutes |", "|---|---:|---:|---:|"]
    for run in runs:
        train = json.loads((run / "history.json").read_text())["train"]
        raw = [h["loss"] for h in train]
        axes[0][0].plot(np.arange(1, len(train) + 1), _smooth(raw), label=run.name)
        minutes = sum(h.get("seconds", 0.0) for h in train) / 60
        table.append(f"| {run.name} | {len(train):,} | {np.mean(raw[-50:]):.3f} | {minutes:.1f} |")
    axis = axes[0][0]
    axis.set_yscale("log")
    axis.set_xlabel("optimizer step of the run")
    axis.set_title("training loss (50-step means)")
    axis.grid(alpha=0.3)
    axis.legend(fontsize=7)
    figure.tight_layout()
    with atomic_path(out) as tmp:
        figure.savefig(tmp, format="png", dpi=90)
    plt.close(figure)
    return table


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--tracking-runs", type=Path, help="folder of tracker runs (one per subfolder)")
    parser.add_argument("--generation-runs", type=Path, help="folder of generation runs (one per subfolder)")
    parser.add_argument("--shipped", type=Path, default=ROOT / "checkpoints", help="the shipped checkpoints")
    parser.add_argument("--out", type=Path, default=Path("outputs/benchmarks/training_curves"))
    args = parser.parse_args(argv)
    for name in ("tracking_runs", "generation_runs"):
        folder = getattr(args, name)
        if folder is not None and not folder.is_dir():
            parser.exit(2, f"training_curves: --{name.replace('_', '-')} {folder} is not a folder\n")
    args.out.mkdir(parents=True, exist_ok=True)
    studies = (("tracking_runs", tracker_runs, tracking_figure, "tracking.png", "tracker runs (no checkpoint.pt)",
                "Tracker runs in {} (means of the last 25 iterations)"),
               ("generation_runs", generation_runs, generation_figure, "generation.png",
                "generation runs (no history.json)", "Generation runs in {}"))
    for name, find, draw, png, missing, title in studies:
        folder = getattr(args, name)
        if folder is None:
            continue
        runs = find(folder)
        if not runs:
            parser.exit(2, f"training_curves: {folder} holds no {missing}\n")
        table = draw(runs, args.out / png)
        print(f"### {title.format(folder)}\n\n" + "\n".join(table) + "\n")
    copied = []
    for curve in sorted(args.shipped.glob("*/curve*.png")) if args.shipped.is_dir() else []:
        target = args.out / "shipped" / f"{curve.parent.name}_{curve.name}"
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(curve, target)
        copied.append(target.name)
    print(f"shipped checkpoints' curves: {', '.join(copied) if copied else 'none'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
