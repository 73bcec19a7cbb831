"""Text-to-motion metrics in the evaluator's space, following Guo et al. (HumanML3D's protocol).

- R-Precision top-k: the pairs are cut into batches of 32 (``drop_last``); for each text, its batch's
  32 motions are ranked by Euclidean distance to it, and a hit is the paired motion within the k
  nearest. ``r1``, ``r2``, ``r3`` are hit rates.
- MM-Dist: mean distance between each text and its paired motion.
- FID: ``|mu_1 - mu_2|^2 + Tr(S_1 + S_2 - 2 (S_1 S_2)^1/2)`` between two sets of motion embeddings
  (the real part of the matrix square root, with a small diagonal offset when it is singular).
- Diversity: mean distance between 300 random pairs of motions of one set.

:func:`evaluate` repeats the protocol (new batches, a new paraphrase per text, new diversity pairs)
and reports each metric as mean and 95 % half-interval, 1.96 * std / sqrt(repetitions).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import linalg

BATCH = 32
DIVERSITY_PAIRS = 300
REPETITIONS = 20
TOP_K = 3


def r_precision(text_emb: np.ndarray, motion_emb: np.ndarray, batch: int = BATCH, top_k: int = TOP_K
                ) -> tuple[np.ndarray, float]:
    """Hit rates (top_k,) for k = 1..top_k and the MM-Dist of paired (N, D) embeddings, in file order."""
    n = (len(text_emb) // batch) * batch
    if n == 0:
        raise ValueError(f"R-precision needs at least {batch} pairs, got {len(text_emb)}")
    hits = np.zeros(top_k)
    for start in range(0, n, batch):
        t, m = text_emb[start:start + batch], motion_emb[start:start + batch]
        dist = np.linalg.norm(t[:, None] - m[None], axis=-1)  # (batch, batch): text i to motion j
        # The true motion's place in each text's stable ranking (ties go to the lower index, as argsort does).
        rank = np.argmax(np.argsort(dist, axis=1, kind="stable") == np.arange(len(t))[:, None], axis=1)
        hits += [(rank < k).sum() for k in range(1, top_k + 1)]
    mm_dist = float(np.linalg.norm(text_emb[:n] - motion_emb[:n], axis=-1).mean())
    return hits / n, mm_dist


def fid(a: np.ndarray, b: np.ndarray) -> float:
    """Fréchet distance between Gaussians fitted to embeddings a (N, D) and b (M, D)."""
    mu_a, mu_b = a.mean(0), b.mean(0)
    cov_a, cov_b = np.cov(a, rowvar=False), np.cov(b, rowvar=False)
    with np.errstate(all="ignore"):
        root = linalg.sqrtm(cov_a @ cov_b)
    if not np.isfinite(root).all():
        offset = np.eye(len(cov_a)) * 1e-6
        root = linalg.sqrtm((cov_a + offset) @ (cov_b + offset))
    root = np.real(root)
    return float(np.sum((mu_a - mu_b) ** 2) + np.trace(cov_a + cov_b - 2.0 * root))


def diversity(emb: np.ndarray, rng: np.random.Generator, pairs: int = DIVERSITY_PAIRS) -> float:
    if len(emb) < 2:
        raise ValueError("diversity needs at least two motions")
    first = rng.integers(len(emb), size=pairs)
    second = (first + rng.integers(1, len(emb), size=pairs)) % len(emb)  # never a motion with itself
    return float(np.linalg.norm(emb[first] - emb[second], axis=-1).mean())


@dataclass(frozen=True)
class Interval:
    mean: float
    half: float  # 95 % half-width

    def __str__(self) -> str:
        return f"{self.mean:.3f} ± {self.half:.3f}"


def interval(values: Sequence[float]) -> Interval:
    values = np.asarray(values, dtype=np.float64)
    half = 1.96 * values.std() / np.sqrt(len(values)) if len(values) > 1 else 0.0
    return Interval(float(values.mean()), float(half))


def evaluate(text_emb_of, motion_emb: np.ndarray, texts: Sequence[Sequence[str]], real_emb: np.ndarray | None = None,
             repetitions: int = REPETITIONS, seed: int = 0) -> dict[str, Interval]:
    """The metrics of motions (N, D) embedded, against their texts, over ``repetitions`` shuffles.

    ``texts[i]`` are the paraphrases of sample i (one is drawn per repetition); ``text_emb_of(list of
    strings) -> (N, D)`` embeds them. ``real_emb`` (the real motions' embeddings) adds FID; without
    it FID is left out. Motion embeddings are fixed across repetitions (a generator that samples
    anew per repetition calls this once per sample set and pools the results).
    """
    if len(texts) != len(motion_emb):
        raise ValueError(f"{len(texts)} text lists for {len(motion_emb)} motions")
    if any(len(t) == 0 for t in texts):
        raise ValueError("every sample needs at least one text")
    rng = np.random.default_rng(seed)
    unique = sorted({t for options in texts for t in options})
    table = dict(zip(unique, text_emb_of(unique), strict=True))
    runs: dict[str, list[float]] = {"r1": [], "r2": [], "r3": [], "mm_dist": [], "diversity": []}
    if real_emb is not None:
        runs["fid"] = [fid(real_emb, motion_emb)] * repetitions  # no randomness in FID over the whole set
    for _ in range(repetitions):
        order = rng.permutation(len(texts))
        chosen = np.stack([table[texts[i][rng.integers(len(texts[i]))]] for i in order])
        hits, mm = r_precision(chosen, motion_emb[order])
        for k in range(TOP_K):
            runs[f"r{k + 1}"].append(float(hits[k]))
        runs["mm_dist"].append(mm)
        runs["diversity"].append(diversity(motion_emb, rng))
    return {name: interval(values) for name, values in runs.items()}
