"""Dataset build speed: samples per second without retargeting, egocentric rendering included.

Builds the default source mix (ego-interaction 60 : ego-general 40 : text-only 40 : zero-shot 20,
scaled by ``--scale``) at the default image size with ``--workers`` processes (2: both cores), in
a temporary folder, and with one process for the scaling. Each sample: scene, distractors and
room drawn, the procedural motion generated, the first image rendered with its segmentation
(visibility checks) and encoded as PNG, the motion moved to its start frame, Parquet written.

Reported per worker count: the wall time of the whole build (worker start-up included) and the
steady rate between the shard that completes the first quarter of the samples and the last one,
which leaves out the start-up (a fork server importing the modules, numba's cache, the GL
context); every shard mixes the sources in the build's proportions, so the rate is the mix's. The acceptance is
>= 20 samples/s on the two-core development machine. ``--profile`` prints a cProfile of one
process building samples (where the time goes).

Run: ``python benchmarks/dataset_speed.py [--scale 2] [--workers 2] [--image-size 240x320] [--profile]``
(about a minute).
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import tempfile
import threading
import time
from pathlib import Path

from generation.data.dataset import BuildConfig, build

TARGET = 20.0  # samples/s with both cores
DEFAULT_MIX = {"ego_interaction": 60, "ego_general": 40, "text_only": 40, "zero_shot": 20}


class ForeignLoad:
    """CPU seconds used by processes outside this session (another user's tests) while it runs.

    Samples /proc twice a second; a machine shared with other work gives slower numbers, and this
    says how much of it there was. Linux only (elsewhere it reports 0).
    """

    def __init__(self) -> None:
        self.seconds = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, daemon=True)
        self._tick = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100

    def _cpu(self) -> dict[int, float]:
        session = os.getsid(0)
        out = {}
        for entry in os.listdir("/proc") if os.path.isdir("/proc") else []:
            if not entry.isdigit():
                continue
            try:
                with open(f"/proc/{entry}/stat") as handle:
                    fields = handle.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[3]) != session:  # field 6 of stat: the session id
                out[int(entry)] = (int(fields[11]) + int(fields[12])) / self._tick
        return out

    def _watch(self) -> None:
        last = self._cpu()
        while not self._stop.wait(0.5):
            now = self._cpu()
            self.seconds += sum(max(0.0, v - last.get(pid, v)) for pid, v in now.items())
            last = now

    def __enter__(self) -> ForeignLoad:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def run(scale: float, workers: int, image_size: tuple[int, int]) -> dict[str, float]:
    counts = {k: max(1, int(round(v * scale))) for k, v in DEFAULT_MIX.items()}
    config = BuildConfig(seed=123, image_size=image_size, shard_size=16, **counts)
    done: list[tuple[float, int]] = []  # (time, samples written so far) after each shard

    def stamp(path: Path) -> None:
        import pyarrow.parquet as pq

        done.append((time.perf_counter(), (done[-1][1] if done else 0) + pq.read_metadata(path).num_rows))

    with tempfile.TemporaryDirectory() as folder, ForeignLoad() as foreign:
        start = time.perf_counter()
        build(Path(folder) / "ds", config, workers=workers, on_shard=stamp)
        wall = time.perf_counter() - start
    total = sum(counts.values())
    # Steady rate: from the shard that completes the first quarter to the last (shards mix the sources
    # evenly), leaving out worker start-up, warm-up (numba cache, GL context) and the burst of results
    # queued behind the first.
    t0, n0 = next((t, n) for t, n in done if n >= total // 4)
    t1, n1 = done[-1]
    return {"workers": workers, "samples": total, "wall_s": wall, "rate": total / wall,
            "steady_rate": (n1 - n0) / max(t1 - t0, 1e-9), "foreign": foreign.seconds / wall}


def profile(image_size: tuple[int, int], samples: int = 40, sort: str = "cumulative") -> None:
    from generation.data.camera import nominal_chest_camera
    from generation.data.render import EgoRenderer
    from generation.data.samples import SampleOptions, make_sample

    options = SampleOptions(7, image_size, nominal_chest_camera())
    renderer = EgoRenderer(image_size)
    make_sample("ego_general", 0, options, renderer)  # warm-up
    streams = ["ego_interaction"] * 3 + ["ego_general"] * 2 + ["text_only"] * 2 + ["zero_shot"]
    profiler = cProfile.Profile()
    profiler.enable()
    for i in range(samples):
        make_sample(streams[i % len(streams)], i, options, renderer)
    profiler.disable()
    pstats.Stats(profiler).sort_stats(sort).print_stats(25)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scale", type=float, default=2.0, help="multiplies the default mix (160 samples)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--image-size", default="240x320")
    parser.add_argument("--profile", action="store_true")
    args = parser.parse_args()
    size = tuple(int(v) for v in args.image_size.split("x"))
    if args.profile:
        profile(size)
        return
    load = os.getloadavg()[0]
    rows = [run(args.scale, args.workers, size)]
    if args.workers > 1:
        rows.append(run(args.scale, 1, size))
    print(f"Dataset build speed, image {size[0]}x{size[1]}, no retargeting, {os.cpu_count()} CPUs, "
          f"load average before the run {load:.2f}\n")
    print("| workers | samples | wall (s) | samples/s (wall) | samples/s (steady) | other processes' load (cores) |")
    print("|---|---|---|---|---|---|")
    for row in rows:
        print(f"| {row['workers']} | {row['samples']} | {row['wall_s']:.1f} | {row['rate']:.1f} | {row['steady_rate']:.1f} "
              f"| {row['foreign']:.2f} |")
    best = rows[0]["steady_rate"]
    print(f"\ntarget >= {TARGET:g} samples/s with {args.workers} workers: {'met' if best >= TARGET else 'NOT met'} "
          f"(steady {best:.1f}); scaling {rows[0]['steady_rate'] / rows[-1]['steady_rate']:.2f}x" if len(rows) > 1
          else f"\nsteady {best:.1f} samples/s")


if __name__ == "__main__":
    main()
