"""Score motion sets with a trained evaluator: real motions against their own texts, and generated ones.

- :func:`score_real`: the reference row of every table: R@1-3, MM-Dist and Diversity of the real
  motions with their own texts, and the FID between two random halves of them (the floor of FID).
- :func:`score_generated`: the same metrics for generated motions paired with the texts they were
  generated from, and their FID against the real motions.
"""

from __future__ import annotations

import numpy as np

from generation.evaluator.metrics import REPETITIONS, Interval, evaluate, fid, interval
from generation.smpl.motion import SMPLMotion


def _texts(motions: list[SMPLMotion]) -> list[list[str]]:
    return [m.texts or [m.text] for m in motions]


def score_real(evaluator, motions: list[SMPLMotion], repetitions: int = REPETITIONS, seed: int = 0,
               emb: np.ndarray | None = None) -> dict[str, Interval]:
    """``emb``: the motions' embeddings when the caller has them already."""
    if len(motions) < 64:
        raise ValueError(f"scoring needs at least 64 motions (two halves of 32), got {len(motions)}")
    emb = evaluator.embed_motions(motions) if emb is None else emb
    report = evaluate(evaluator.embed_texts, emb, _texts(motions), repetitions=repetitions, seed=seed)
    rng = np.random.default_rng(seed + 1)
    halves = []
    for _ in range(repetitions):
        order = rng.permutation(len(emb))
        halves.append(fid(emb[order[: len(emb) // 2]], emb[order[len(emb) // 2:]]))
    report["fid_halves"] = interval(halves)
    return report


def score_generated(evaluator, generated: list[SMPLMotion], texts: list[list[str]], real: list[SMPLMotion],
                    repetitions: int = REPETITIONS, seed: int = 0) -> dict[str, Interval]:
    real_emb = evaluator.embed_motions(real)
    return evaluate(evaluator.embed_texts, evaluator.embed_motions(generated), texts, real_emb=real_emb,
                    repetitions=repetitions, seed=seed)
