"""Training curves of one run or of a chain of runs (a warm start continues the previous run).

    python -m agents.torchrl.curve RUN_DIR [RUN_DIR ...] --out DIR

Reads each run's ``history.json`` (or the history inside its ``checkpoint.pt``) and writes
``curve.csv`` (one row per iteration: stage, iteration counted over the chain, env steps, the
main statistics, and the settings a resume changed before it) and ``curve.png``. Runs are stages
in the order given.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import sys
from pathlib import Path

import numpy as np

from agents.torchrl.train import CHECKPOINT_FORMAT, CHECKPOINT_NAME, TrainConfig
from zerowbc_envs.utils.atomic import atomic_path, atomic_write_text

COLUMNS = ("reward", "episode_length", "success_rate", "mpjpe", "mpipe", "action_std", "learning_rate",
           "env_steps_per_s")
PLOTTED = ("reward", "episode_length", "mpjpe", "mpipe")


BATCH_FIELDS = ("num_envs", "steps_per_env")


def read_run(run: Path) -> tuple[list[dict], dict, list[dict]]:
    """(history, final config, settings changed on resume) of a run folder."""
    from agents.torchrl.checkpoint_io import load_checkpoint

    history_file, checkpoint = run / "history.json", run / CHECKPOINT_NAME
    if not checkpoint.is_file():
        raise FileNotFoundError(f"{run} holds no {CHECKPOINT_NAME}; pass the folder of a `zerowbc train` run")
    state = load_checkpoint(checkpoint, CHECKPOINT_FORMAT)
    config = {**TrainConfig().__dict__, **state["config"]}
    history = json.loads(history_file.read_text()) if history_file.is_file() else state["history"]
    return history, config, state.get("config_changes", [])


def batch_size_at(iteration: int, config: dict, changes: list[dict]) -> int:
    """Env steps of iteration ``iteration`` (1-based): the final batch, unless a later resume changed it.

    A change recorded at iteration i (``{field: [before, after]}``) means iterations up to i ran with
    ``before``; the earliest such change after ``iteration`` holds the value it ran with.
    """
    values = {name: int(config[name]) for name in BATCH_FIELDS}
    for change in sorted(changes, key=lambda c: c["iteration"], reverse=True):
        if iteration <= change["iteration"]:
            for name in BATCH_FIELDS:
                if name in change["changes"]:
                    values[name] = int(change["changes"][name][0])
    return values["num_envs"] * values["steps_per_env"]


def chain_rows(runs: list[Path]) -> list[dict]:
    rows, iteration, steps = [], 0, 0
    for stage, run in enumerate(runs, start=1):
        history, config, changes = read_run(run)
        changed_at = {change["iteration"] + 1: change["changes"] for change in changes}
        for n, entry in enumerate(history, start=1):
            iteration += 1
            steps += batch_size_at(int(entry.get("iteration", n)), config, changes)
            changed = changed_at.get(entry.get("iteration"))
            rows.append({"stage": stage, "run": run.name, "iteration": iteration, "env_steps": steps,
                         **{k: entry.get(k, float("nan")) for k in COLUMNS},
                         "changed_settings": json.dumps(changed) if changed else ""})
    return rows


def smooth(values: np.ndarray, window: int = 25) -> np.ndarray:
    values = np.asarray(values, dtype=float)
    ok = np.isfinite(values)
    kernel = np.ones(min(window, len(values)))
    total = np.convolve(np.where(ok, values, 0.0), kernel, mode="same")
    count = np.convolve(ok.astype(float), kernel, mode="same")
    return np.divide(total, count, out=np.full_like(total, np.nan), where=count > 0)


def write_curve(rows: list[dict], out: Path) -> tuple[Path, Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    csv_path = atomic_write_text(out / "curve.csv", buffer.getvalue())
    steps = np.array([r["env_steps"] for r in rows]) / 1e6
    figure, axes = plt.subplots(1, len(PLOTTED), figsize=(4 * len(PLOTTED), 3.2))
    boundaries = [steps[i] for i in range(1, len(rows)) if rows[i]["stage"] != rows[i - 1]["stage"]]
    changes = [steps[i] for i, r in enumerate(rows) if r["changed_settings"]]
    for axis, key in zip(axes, PLOTTED):
        axis.plot(steps, smooth([r[key] for r in rows]))
        for x in boundaries:
            axis.axvline(x, color="gray", linestyle="--", linewidth=0.8)
        for x in changes:
            axis.axvline(x, color="tab:red", linestyle=":", linewidth=0.8)
        axis.set_xlabel("env steps (M)")
        axis.set_title(key)
    figure.suptitle("training curve (25-iteration mean; dashed: next stage; dotted: settings changed on resume)")
    figure.tight_layout()
    png_path = out / "curve.png"
    with atomic_path(png_path) as tmp:
        figure.savefig(tmp, format="png", dpi=100)
    plt.close(figure)
    return csv_path, png_path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    csv_path, png_path = write_curve(chain_rows(args.runs), args.out)
    print(f"written: {csv_path}, {png_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
