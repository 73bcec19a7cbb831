"""Plot a generation training run's curves (tokenizer or evaluator) from its history.json.

    python -m generation.curves RUN_DIR OUT.png

Tokenizer runs: every loss term, perplexity and dead-code resets per step (a 50-step running mean over the
raw points) and the held-out MPJPE per epoch. Evaluator runs: the InfoNCE loss and in-batch top-1
per step, and held-out R@1/R@3 per epoch. Generator runs: the motion-token loss (and the target and
end-point losses of runs trained with them), the learning rate and tokens per second per step.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from zerowbc_envs.utils.atomic import atomic_path


def _smooth(values: list[float], window: int = 50) -> np.ndarray:
    values = np.asarray(values, dtype=np.float64)
    if len(values) < window:
        return values
    kernel = np.ones(window) / window
    return np.concatenate([np.cumsum(values[: window - 1]) / np.arange(1, window), np.convolve(values, kernel, "valid")])


def plot_history(history: dict, out: str | Path, title: str = "") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    train, evals = history.get("train", []), history.get("eval", [])
    if not train:
        raise ValueError("the history has no training steps")
    steps = [h["step"] for h in train]
    tokenizer = "recon" in train[0]
    if tokenizer:
        panels = (["recon", "vel", "root_rot", "root_pos", "commit"], ["perplexity"], ["mpjpe_mm", "root_error_mm"])
    elif "batch_top1" in train[0]:
        panels = (["loss"], ["batch_top1"], ["r1", "r3"])
    else:  # the generator: no held-out evaluation during training; its auxiliary losses (m^2) when trained
        panels = (["loss", *(n for n in ("target_loss", "endpoint_loss") if n in train[0])], ["lr"], [])
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    for name in panels[0]:
        axes[0].plot(steps, _smooth([h[name] for h in train]), label=name)
    axes[0].set_yscale("log")
    axes[0].set_title("loss terms (50-step mean)" if tokenizer else "loss (50-step mean)")
    for name in panels[1]:
        axes[1].plot(steps, _smooth([h[name] for h in train]), label=name)
    if tokenizer:
        usage = axes[1].twinx()
        usage.plot(steps, _smooth([h["codes_reset"] for h in train]), color="gray", label="dead codes re-drawn")
        usage.legend(loc="lower right")
    axes[1].set_title("codebook perplexity" if tokenizer else panels[1][0])
    for name in panels[2]:
        axes[2].plot([h["step"] for h in evals], [h[name] for h in evals], marker="o", label=name)
    axes[2].set_title("held-out (test split)")
    if not panels[2]:
        axes[2].plot(steps, _smooth([h["tokens_per_s"] for h in train]), label="tokens/s")
        axes[2].set_title("throughput (50-step mean)")
    for ax in axes:
        ax.set_xlabel("step")
        ax.legend(loc="upper right" if ax is not axes[1] else "upper left")
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    with atomic_path(out) as tmp:
        fig.savefig(tmp, dpi=80)
    plt.close(fig)
    return Path(out)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print("usage: python -m generation.curves RUN_DIR OUT.png", file=sys.stderr)
        return 2
    path = Path(argv[0]) / "history.json"
    try:
        history = json.loads(path.read_text())
        plot_history(history, argv[1], title=str(argv[0]))
    except (OSError, ValueError, KeyError) as error:
        print(f"generation.curves: error: {path}: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
