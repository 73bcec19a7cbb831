"""Tokenizer reconstruction table and CPU encode/decode throughput.

For each trained tokenizer (a ``save_pretrained`` folder), on the dataset's test split per source:
MPJPE through SMPL forward kinematics, root error (mean and at the last frame), foot slide on the
original's planted frames (with the original's own as its floor), share of codes used and
perplexity. Then the throughput of ``encode`` and ``decode`` (frames per second, one CPU thread
and all threads) for every preset's architecture; speed does not depend on the weights, so the
``paper`` preset is timed with random weights.

    python benchmarks/tokenizer_table.py --dataset outputs/egosynth_v1 \\
        --tokenizer cpu=checkpoints/tokenizer_cpu [--out outputs/tokenizer_table]

Prints markdown and writes ``reconstruction.csv``, ``throughput.csv`` and ``table.md`` under --out.
"""

from __future__ import annotations

import argparse
import csv
import io
import time
from pathlib import Path

import torch

from generation.cli_common import benchmark_main, read_input
from generation.data.reader import read_motions
from generation.tokenizer.config import PRESETS
from generation.tokenizer.metrics import METRICS, reconstruction_metrics
from generation.tokenizer.model import MotionVQVAE
from generation.tokenizer.pretrained import load_pretrained
from zerowbc_envs.cli import parse_labelled
from zerowbc_envs.utils.atomic import atomic_write_text

SOURCES = ("ego_interaction", "ego_general", "text_only")


def throughput(model: MotionVQVAE, frames: int = 240, batch: int = 16, repeats: int = 5) -> tuple[float, float]:
    """(encode, decode) frames per second on (batch, frames) inputs: the best of ``repeats``."""
    x = torch.randn(batch, frames, model.config.feature_dim)
    ids = model.encode_tensor(x)
    best_enc = best_dec = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        model.encode_tensor(x)
        best_enc = min(best_enc, time.perf_counter() - start)
        start = time.perf_counter()
        model.decode_tensor(ids)
        best_dec = min(best_dec, time.perf_counter() - start)
    return batch * frames / best_enc, batch * frames / best_dec


def _csv(rows: list[dict]) -> str:
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    return out.getvalue()


def _markdown(rows: list[dict], columns: list[str]) -> str:
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for row in rows:
        lines.append("| " + " | ".join(f"{row[c]:.3g}" if isinstance(row[c], float) else str(row[c])
                                       for c in columns) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", required=True)
    parser.add_argument("--tokenizer", action="append", type=parse_labelled, default=[], metavar="LABEL=FOLDER")
    parser.add_argument("--split", default="test")
    parser.add_argument("--max-clips", type=int, default=0, help="per source (0: all)")
    parser.add_argument("--out", default="outputs/tokenizer_table")
    args = parser.parse_args(argv)

    recon_rows = []
    for label, folder in args.tokenizer:
        model = read_input(f"--tokenizer {folder}", lambda folder=folder: load_pretrained(folder))
        for source in (*SOURCES, "all"):
            motions = read_input("--dataset", lambda source=source: read_motions(
                args.dataset, args.split, sources=None if source == "all" else [source]))
            if args.max_clips:
                motions = motions[: args.max_clips * (len(SOURCES) if source == "all" else 1)]
            metrics = reconstruction_metrics(model, motions)
            recon_rows.append({"tokenizer": label, "source": source, "clips": len(motions),
                               **{m: round(metrics[m], 4) for m in METRICS}})
    speed_rows = []
    threads = torch.get_num_threads()
    for preset, config in PRESETS.items():
        if preset == "tiny":
            continue
        torch.manual_seed(0)
        model = MotionVQVAE(config).eval()
        params = sum(p.numel() for p in model.parameters())
        for n in sorted({1, threads}):
            torch.set_num_threads(n)
            enc, dec = throughput(model)
            speed_rows.append({"preset": preset, "params_M": round(params / 1e6, 2), "threads": n,
                               "encode_fps": round(enc), "decode_fps": round(dec)})
    torch.set_num_threads(threads)

    text = ""
    if recon_rows:
        text += (f"### Reconstruction ({args.split} split, neutral-skeleton FK)\n\n"
                 + _markdown(recon_rows, ["tokenizer", "source", "clips", *METRICS]) + "\n")
    text += "### Encode / decode throughput (frames/s, batch 16 x 240 frames, CPU)\n\n"
    text += _markdown(speed_rows, ["preset", "params_M", "threads", "encode_fps", "decode_fps"])
    print(text)
    out = Path(args.out)
    if recon_rows:
        atomic_write_text(out / "reconstruction.csv", _csv(recon_rows))
    atomic_write_text(out / "throughput.csv", _csv(speed_rows))
    atomic_write_text(out / "table.md", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(benchmark_main("tokenizer_table", main))
