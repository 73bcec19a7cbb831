"""Build the synthetic egocentric interaction dataset as Parquet shards that Hugging Face ``datasets`` reads.

    python -m generation.data.dataset OUT_DIR [--seed S] [--ego-interaction N] [--ego-general N]
        [--text-only N] [--zero-shot N] [--workers 2] [--image-size HxW] [--retarget]

The default builds a small set (60 ego-interaction, 40 ego-general, 40 text-only, 20 zero-shot chair
samples; 9 MB) in 10-20 s on two cores. A full-size set (the paper fine-tunes on about 1.5k
interaction sequences, 13k HumanML3D and 140k Nymeria samples), about 44k sequences and 2.5 GB, in
roughly half an hour at 20-30 samples/s (``benchmarks/dataset_speed.py``):

    python -m generation.data.dataset data/egosynth_full --ego-interaction 4000 --ego-general 20000 \\
        --text-only 20000 --zero-shot 400 --workers 2

Layout of OUT_DIR: ``data/<split>-<k>-of-<n>.parquet`` (splits ``train``, ``test`` 8:2 by sequence per
source and task, and ``zero_shot``), ``clips/<id>.npz`` with ``--retarget``, ``manifest.json`` and the dataset
card ``README.md``. Samples are seeded from (seed, stream, index) only, so a build is the same for
any ``--workers``; shards are written atomically and a re-run with the same arguments skips the
finished ones (resuming after a kill) before it assembles the card.
"""

from __future__ import annotations

import argparse
import json
import logging
import multiprocessing
import os
import sys
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from generation.data.camera import ChestCamera, nominal_chest_camera
from generation.data.samples import STREAM_CODES, STREAM_TASKS, SampleOptions, make_sample, sample_id
from zerowbc_envs.utils.atomic import atomic_path, atomic_write_text

logger = logging.getLogger(__name__)

GENERATOR_VERSION = "1.0"  # bump when a seed's samples change
SPLITS: tuple[str, ...] = ("train", "test", "zero_shot")
STREAMS: tuple[str, ...] = ("ego_interaction", "ego_general", "text_only", "zero_shot")
TEST_FRACTION = 0.2
SHARD_SIZE = 64
BUILD_FILE = ".build.json"  # the settings of the build in OUT_DIR, written before any shard
MAX_SAMPLES = 1_000_000  # per stream
MAX_IMAGE_SIDE = 1024


@dataclass(frozen=True)
class BuildConfig:
    """The settings that decide a dataset's content (the worker count does not)."""

    seed: int = 0
    ego_interaction: int = 60
    ego_general: int = 40
    text_only: int = 40
    zero_shot: int = 20
    image_size: tuple[int, int] = (240, 320)  # (height, width)
    retarget: bool = False
    shard_size: int = SHARD_SIZE

    def __post_init__(self) -> None:
        if not 0 <= self.seed < 2**63:
            raise ValueError(f"seed must be in 0..2^63-1, got {self.seed}")
        for stream in STREAMS:
            if not 0 <= self.count(stream) <= MAX_SAMPLES:
                raise ValueError(f"--{stream.replace('_', '-')} must be in 0..{MAX_SAMPLES}, got {self.count(stream)}")
        if sum(self.count(s) for s in STREAMS) == 0:
            raise ValueError("nothing to build: every sample count is 0")
        height, width = self.image_size
        if not (16 <= height <= MAX_IMAGE_SIDE and 16 <= width <= MAX_IMAGE_SIDE):
            raise ValueError(f"image size must be 16..{MAX_IMAGE_SIDE} pixels a side, got {height}x{width}")
        if not 1 <= self.shard_size <= 100_000:
            raise ValueError(f"shard_size must be in 1..100000, got {self.shard_size}")

    def count(self, stream: str) -> int:
        return int(getattr(self, stream))


@dataclass(frozen=True)
class Shard:
    split: str
    number: int
    of: int
    samples: tuple[tuple[str, int], ...]  # (stream, index)

    @property
    def name(self) -> str:
        return f"{self.split}-{self.number:05d}-of-{self.of:05d}.parquet"


def split_of(config: BuildConfig) -> dict[tuple[str, int], str]:
    """Split per sample: zero_shot for the chair stream; else a seeded 20% of each stream's samples
    go to test, stratified by task (each task's share as close to 20% as the stream's total allows)."""
    out: dict[tuple[str, int], str] = {}
    for stream in STREAMS:
        n = config.count(stream)
        if stream == "zero_shot":
            out.update({(stream, i): "zero_shot" for i in range(n)})
            continue
        entries = len(STREAM_TASKS[stream])
        groups = [list(range(e, n, entries)) for e in range(entries)]  # sample i performs task entry i % entries
        quotas = _largest_remainder([TEST_FRACTION * len(g) for g in groups], int(round(TEST_FRACTION * n)))
        rng = np.random.default_rng([config.seed, STREAM_CODES[stream], 2**31])
        test = {i for group, quota in zip(groups, quotas, strict=True) for i in rng.permutation(group)[:quota]}
        out.update({(stream, i): "test" if i in test else "train" for i in range(n)})
    return out


def _largest_remainder(shares: list[float], total: int) -> list[int]:
    """Integers summing to ``total``, each the floor of its share or one more (largest fractions first)."""
    counts = [int(np.floor(x)) for x in shares]
    order = sorted(range(len(shares)), key=lambda k: (-(shares[k] - counts[k]), k))
    for k in order[: total - sum(counts)]:
        counts[k] += 1
    return counts


def plan(config: BuildConfig) -> list[Shard]:
    """The shards of a build: each split's samples cut every ``shard_size``, the streams interleaved.

    Within a split, sample i of a stream of n sits at i / n of the way, so every shard mixes the
    sources in the build's proportions (and costs about as much to build as the next one).
    """
    splits = split_of(config)

    def position(key: tuple[str, int]) -> tuple[float, int, int]:
        stream, index = key
        return (index / config.count(stream), STREAMS.index(stream), index)

    shards = []
    for split in SPLITS:
        members = [key for key in sorted(splits, key=position) if splits[key] == split]
        chunks = [members[i:i + config.shard_size] for i in range(0, len(members), config.shard_size)]
        shards += [Shard(split, k, len(chunks), tuple(chunk)) for k, chunk in enumerate(chunks)]
    return shards


# ---------------------------------------------------------------------------- workers
@dataclass
class _Worker:
    """Per-process state: the options and, built on first use, a renderer and a retargeter."""

    options: SampleOptions
    renderer: Any = None
    retargeter: Any = None

    def __call__(self, item: tuple[str, int]) -> dict[str, Any]:
        stream, index = item
        if stream != "text_only" and self.renderer is None:
            from generation.data.render import EgoRenderer

            self.renderer = EgoRenderer(self.options.image_size)
        if self.options.retarget_dir is not None and self.retargeter is None:
            from generation.retarget.ik import Retargeter

            self.retargeter = Retargeter()
        return make_sample(stream, index, self.options, self.renderer, self.retargeter)


_WORKER: _Worker | None = None


def _init_worker(options: SampleOptions) -> None:
    global _WORKER
    logging.basicConfig(level=logging.WARNING)
    # One software-rasterizer thread per worker: the workers already fill the cores.
    os.environ.setdefault("LP_NUM_THREADS", "1")
    _WORKER = _Worker(options)


def _run_in_worker(item: tuple[str, int]) -> dict[str, Any]:
    assert _WORKER is not None
    return _WORKER(item)


def _results(items: list[tuple[str, int]], options: SampleOptions, workers: int) -> Iterator[dict[str, Any]]:
    """Records of ``items`` in order, built in this process (``workers`` 1) or by ``workers`` processes."""
    if workers <= 1 or len(items) <= 1:
        worker = _Worker(options)
        try:
            for item in items:
                yield worker(item)
        finally:
            if worker.renderer is not None:
                worker.renderer.close()
        return
    # Not fork: the parent may hold threads (Arrow) or a GL context. A fork server imports the sample
    # modules once and forks clean workers from itself (spawn would import them in every worker).
    if "forkserver" in multiprocessing.get_all_start_methods():
        context = multiprocessing.get_context("forkserver")
        context.set_forkserver_preload(["generation.data.samples", "generation.data.render"])
    else:
        context = multiprocessing.get_context("spawn")
    with context.Pool(workers, initializer=_init_worker, initargs=(options,)) as pool:
        yield from pool.imap(_run_in_worker, items, chunksize=1)


# ---------------------------------------------------------------------------- writing
def _write_shard(path: Path, records: list[dict[str, Any]], retarget: bool) -> None:
    from generation.data.features import write_parquet

    with atomic_path(path) as tmp:
        write_parquet(tmp, records, retarget)


def _settings(config: BuildConfig) -> dict[str, Any]:
    return {"generator_version": GENERATOR_VERSION, "config": asdict(config)}


def _check_out_dir(out_dir: Path, config: BuildConfig) -> None:
    """Refuse a folder that holds something other than a build with these settings (before writing)."""
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"{out_dir} is not a folder")
    build_file = out_dir / BUILD_FILE
    if build_file.is_file():
        try:
            found = json.loads(build_file.read_text())
        except (OSError, ValueError) as error:
            raise ValueError(f"{build_file} is unreadable ({error}); remove the folder to start again") from None
        if found != json.loads(json.dumps(_settings(config))):
            raise ValueError(f"{out_dir} holds a build with other settings ({found['config']}); "
                             "use another folder or the same arguments")
    elif out_dir.is_dir() and any(out_dir.iterdir()):
        raise ValueError(f"{out_dir} is not empty and holds no dataset build; choose an empty or new folder")


@dataclass
class BuildSummary:
    out_dir: Path
    counts: dict[str, int] = field(default_factory=dict)  # per split
    built: int = 0  # samples built by this run (the rest came from finished shards)
    shards: int = 0


def build(out_dir: str | Path, config: BuildConfig, workers: int = 1, progress: bool = False,
          on_shard: Callable[[Path], None] | None = None, camera: ChestCamera | None = None) -> BuildSummary:
    """Build (or finish) the dataset of ``config`` in ``out_dir``; returns what it holds.

    ``on_shard(path)`` runs after each shard is written (tests inject a failure there).
    """
    out_dir = Path(out_dir)
    if not 1 <= workers <= 64:
        raise ValueError(f"workers must be in 1..64, got {workers}")
    _check_out_dir(out_dir, config)
    shards = plan(config)
    # The settings first: a folder holding anything of a build names the build, so a re-run resumes it.
    atomic_write_text(out_dir / BUILD_FILE, json.dumps(_settings(config), indent=1, sort_keys=True))
    data_dir = out_dir / "data"
    data_dir.mkdir(parents=True, exist_ok=True)
    for folder in (data_dir, out_dir / "clips"):
        for stale in folder.glob(".*.tmp*"):  # a killed run's half-written temporary files
            stale.unlink()
    camera = camera or nominal_chest_camera()
    options = SampleOptions(config.seed, tuple(config.image_size), camera, out_dir if config.retarget else None)
    todo = [shard for shard in shards if not (data_dir / shard.name).is_file()]
    items = [item for shard in todo for item in shard.samples]
    summary = BuildSummary(out_dir, built=len(items), shards=len(shards))
    bar = _progress(len(items), progress)
    results = _results(items, options, workers)
    try:
        for shard in todo:
            records = []
            for stream, index in shard.samples:
                record = next(results)
                if record["id"] != sample_id(stream, index):
                    raise RuntimeError(f"sample order broken: got {record['id']} for {stream} {index}")
                record["split"] = shard.split
                records.append(record)
                bar.update(1)
            _write_shard(data_dir / shard.name, records, config.retarget)
            if on_shard is not None:
                on_shard(data_dir / shard.name)
    finally:
        results.close()  # stops the pool when a shard fails
        bar.close()
    manifest = _assemble(out_dir, config, shards, camera)
    summary.counts = {split: sum(len(s.samples) for s in shards if s.split == split) for split in SPLITS}
    logger.info("dataset in %s: %s", out_dir, manifest["counts"])
    return summary


def _progress(total: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, unit="sample", desc="samples", disable=not enabled or total == 0, dynamic_ncols=True)


def _assemble(out_dir: Path, config: BuildConfig, shards: list[Shard], camera: ChestCamera) -> dict[str, Any]:
    """The manifest and the dataset card, from the finished shards."""
    import pyarrow.parquet as pq

    from generation.data.features import dataset_card

    tables: dict[str, dict[str, Counter]] = {"source": {}, "task": {}}
    for shard in shards:
        columns = pq.read_table(out_dir / "data" / shard.name, columns=["source", "task"]).to_pydict()
        for key in tables:
            tables[key].setdefault(shard.split, Counter()).update(columns[key])
    splits = [s for s in SPLITS if any(sh.split == s for sh in shards)]
    manifest = {
        "generator_version": GENERATOR_VERSION, "config": asdict(config), "splits": splits,
        "counts": {split: sum(len(s.samples) for s in shards if s.split == split) for split in splits},
        "by_source": {split: dict(sorted(tables["source"][split].items())) for split in splits},
        "by_task": {split: dict(sorted(tables["task"][split].items())) for split in splits},
        "shards": {split: [s.name for s in shards if s.split == split] for split in splits},
        "camera": {"height": camera.height, "forward": camera.forward, "pitch": camera.pitch,
                   "pitch_deg": float(np.degrees(camera.pitch)), "fovy": camera.fovy},
        "command": _command(config),
    }
    atomic_write_text(out_dir / "manifest.json", json.dumps(manifest, indent=1))
    atomic_write_text(out_dir / "README.md", dataset_card(manifest))
    return manifest


def _command(config: BuildConfig) -> str:
    height, width = config.image_size
    parts = [f"--seed {config.seed}"] + [f"--{s.replace('_', '-')} {config.count(s)}" for s in STREAMS]
    parts.append(f"--image-size {height}x{width}")
    if config.retarget:
        parts.append("--retarget")
    return " ".join(parts)


# ---------------------------------------------------------------------------- CLI
class _UsageError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line and exit status 2 from main, not usage + SystemExit
        raise _UsageError(message)


def _image_size(text: str) -> tuple[int, int]:
    try:
        height, width = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected HxW such as 240x320, got {text!r}") from None
    return height, width


def build_parser() -> argparse.ArgumentParser:
    defaults = BuildConfig()
    parser = _Parser(prog="python -m generation.data.dataset", description=__doc__.splitlines()[0])
    parser.add_argument("out_dir", type=Path, help="output folder (new, empty, or an unfinished build to resume)")
    parser.add_argument("--seed", type=int, default=defaults.seed, help="dataset seed (default: %(default)s)")
    for stream, what in (("ego_interaction", "interaction samples with image"),
                         ("ego_general", "daily-activity samples with image"),
                         ("text_only", "motion + text samples without image"),
                         ("zero_shot", "held-out chair samples")):
        parser.add_argument(f"--{stream.replace('_', '-')}", type=int, default=defaults.count(stream),
                            metavar="N", help=f"{what} (default: %(default)s)")
    parser.add_argument("--workers", type=int, default=2, help="processes (default: %(default)s)")
    parser.add_argument("--image-size", type=_image_size, default=defaults.image_size, metavar="HxW",
                        help="egocentric image size (default: 240x320)")
    parser.add_argument("--retarget", action="store_true", help="also retarget every motion to the G1")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        config = BuildConfig(seed=args.seed, ego_interaction=args.ego_interaction, ego_general=args.ego_general,
                             text_only=args.text_only, zero_shot=args.zero_shot, image_size=args.image_size,
                             retarget=args.retarget)
        if not 1 <= args.workers <= 64:
            raise ValueError(f"--workers must be in 1..64, got {args.workers}")
        _check_out_dir(args.out_dir, config)
    except (_UsageError, ValueError) as error:
        print(f"error: {error} (see --help)", file=sys.stderr)
        return 2
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        summary = build(args.out_dir, config, workers=args.workers, progress=not args.no_progress)
    except (OSError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    counts = ", ".join(f"{split} {n}" for split, n in summary.counts.items() if n)
    print(f"wrote {sum(summary.counts.values())} sequences ({counts}) to {summary.out_dir} "
          f"({summary.built} built now, {summary.shards} shards)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
