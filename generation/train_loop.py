"""The step loop every generation trainer runs (tokenizer, evaluator, generator), with its run-folder rules.

A trainer provides ``step`` (updates done), ``total_steps``, ``checkpoint_every`` (in its config),
``train_step() -> dict`` (one update; the record it logs), ``log(record)``, ``save() -> Path`` and
optionally ``after_step()`` (an evaluation at epoch ends) and ``finish()`` (what the end of training
writes, e.g. a final model folder). :func:`run_steps` then:

- writes a checkpoint every ``checkpoint_every`` steps, at the end and when it stops;
- stops after step ``stop_after`` (a time budget, or a test of resume) with a checkpoint;
- on Ctrl-C finishes the current step, checkpoints and raises :class:`TrainingInterrupted`
  (a second Ctrl-C aborts), so every checkpoint sits between two steps and resumes exactly;
- shows a tqdm bar with ``postfix(record)``.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

from zerowbc_envs.utils.run_dir import DeferredInterrupt


class TrainingInterrupted(Exception):
    """Ctrl-C during training: a checkpoint of the last finished step was written."""

    def __init__(self, step: int, path: Path) -> None:
        super().__init__(f"interrupted at step {step}; checkpoint written to {path}; continue with --resume")
        self.step = step
        self.path = path


class Trainer(Protocol):
    step: int

    @property
    def total_steps(self) -> int: ...

    def train_step(self) -> dict[str, float]: ...

    def log(self, record: dict[str, float]) -> None: ...

    def save(self) -> Path: ...


def run_steps(trainer: Any, checkpoint_every: int, *, desc: str, progress: bool = True,
              stop_after: int | None = None, postfix: Callable[[dict[str, float]], dict[str, str]] | None = None,
              close: Callable[[], None] | None = None) -> None:
    from tqdm import tqdm

    interrupt = DeferredInterrupt()
    bar = tqdm(total=trainer.total_steps, initial=trainer.step, disable=not progress, unit="step", desc=desc,
               dynamic_ncols=True)
    after_step = getattr(trainer, "after_step", None)
    finish = getattr(trainer, "finish", None)
    try:
        while trainer.step < trainer.total_steps:
            record = trainer.train_step()
            trainer.step += 1
            trainer.log(record)
            bar.update(1)
            if postfix is not None:
                bar.set_postfix(postfix(record))
            if after_step is not None:
                after_step()
            done = trainer.step == trainer.total_steps
            stop = interrupt.requested or (stop_after is not None and trainer.step >= stop_after)
            if trainer.step % checkpoint_every == 0 or done or stop:
                path = trainer.save()
            if done and finish is not None:
                finish()
            if interrupt.requested:
                raise TrainingInterrupted(trainer.step, path)
            if stop:
                break
    finally:
        interrupt.restore()
        bar.close()
        if close is not None:
            close()
