"""Per-reset cost of drawing a clip (and start bin) from the curriculum with a 10,000-clip library.

Measures, in one run on this machine:

- ``CurriculumSampler.sample(rng, 1)``: one reset's draw from the cached CDF
  (inverse-CDF ``searchsorted``), unbinned and with start-time bins;
- the same draw amortized over a batch of resets (``sample(rng, batch)``);
- the naive ``rng.choice(n, p=p)`` per reset on the same distribution (it
  re-validates and re-accumulates ``p`` on every call), and the ratio;
- folding in one episode result and rebuilding the distribution (once per change).

Prints a markdown table; the acceptance bound is 20 µs per reset.

    .venv/bin/python benchmarks/curriculum_sampling.py [--clips 10000] [--bins 8]
"""

from __future__ import annotations

import argparse
import timeit
from collections.abc import Callable

import numpy as np

from zerowbc_envs.curriculum import AdaptiveConfig, CurriculumConfig, CurriculumSampler, ProgressiveConfig

BOUND_US = 20.0


def per_call_us(fn: Callable[[], object], number: int, repeat: int = 5) -> float:
    """Best of ``repeat`` runs of ``number`` calls, in µs per call (the least disturbed run)."""
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6


def trained_sampler(n_clips: int, n_bins: int, rng: np.random.Generator) -> CurriculumSampler:
    """A sampler with all ten levels unlocked and statistics for most clips, as mid-training."""
    cfg = CurriculumConfig(
        adaptive=AdaptiveConfig(n_bins=n_bins, min_frames_per_bin=1),
        progressive=ProgressiveConfig(max_iterations_per_level=1, ramp_updates=0),
    )
    sampler = CurriculumSampler(n_clips, rng.integers(1, 11, n_clips), config=cfg,
                                num_frames=rng.integers(100, 2000, n_clips))
    n = 5 * n_clips
    sampler.update(rng.integers(0, n_clips, n), rng.random(n) < 0.7, rng.integers(0, n_bins, n),
                   mpjpe=rng.gamma(2.0, 0.1, n), mpjae=rng.gamma(2.0, 0.03, n))
    for _ in range(10):
        sampler.step()
    return sampler


def measure(n_clips: int, n_bins: int, batch: int, seed: int = 0) -> dict[str, float]:
    rng = np.random.default_rng(seed)
    sampler = trained_sampler(n_clips, n_bins, rng)
    sampler.sample(rng)  # build the CDF once, as the first reset after a weight change does
    p = np.asarray(sampler.probabilities()).ravel()
    size = p.size
    single = per_call_us(lambda: sampler.sample(rng, 1), number=20_000)
    batched = per_call_us(lambda: sampler.sample(rng, batch), number=200) / batch
    naive = per_call_us(lambda: rng.choice(size, p=p), number=1_000)

    def rebuild() -> None:  # one new episode result, then the next reset rebuilds the CDF
        sampler.update(0, True, 0, mpjpe=0.1, mpjae=0.03)
        sampler.sample(rng, 1)

    rebuild_us = per_call_us(rebuild, number=20)
    return {"single": single, "batched": batched, "naive": naive, "rebuild": rebuild_us, "units": float(size)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--clips", type=int, default=10_000)
    parser.add_argument("--bins", type=int, default=8, help="start-time bins per clip for the binned row")
    parser.add_argument("--batch", type=int, default=4096, help="resets per call for the amortized column")
    args = parser.parse_args()

    print(f"## Curriculum sampling cost, {args.clips:,} clips\n")
    print(f"| weights | units | sample(rng, 1) µs | sample(rng, {args.batch}) µs/reset | naive rng.choice(p=) µs "
          "| naive / sample | update + rebuild µs | < 20 µs |")
    print("|---|---|---|---|---|---|---|---|")
    for label, bins in (("unbinned (N,)", 1), (f"binned (N, {args.bins})", args.bins)):
        r = measure(args.clips, bins, args.batch)
        ok = "yes" if r["single"] < BOUND_US else "NO"
        print(f"| {label} | {int(r['units']):,} | {r['single']:.2f} | {r['batched']:.3f} | {r['naive']:.1f} "
              f"| {r['naive'] / r['single']:.1f}x | {r['rebuild']:.0f} | {ok} |")
    print("\nThe CDF is rebuilt once per change of the weights (new episode results or a curriculum step), "
          "not per reset.")


if __name__ == "__main__":
    main()
