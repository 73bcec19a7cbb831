"""Generator latency on this machine: time to the first motion token, to 4 tokens, to a full sequence.

The paper reports about 300 ms for 4 tokens with Qwen2.5-VL-3B on an RTX 4090 (its short-horizon
mode: 4 new tokens continuing the ones already generated). Here, for a generator folder (default the
shipped tiny CPU model), one test image and instruction of the dataset, greedy, batch 1:

- first token: the prompt's prefill (image encoding included) and one decoded token;
- 4 tokens, fresh: prefill and 4 tokens;
- 4 tokens, continuing: the short-horizon mode after 8 tokens already generated;
- full sequence: until ``<motion_end>`` (or the 150-token cap), with the number of tokens.

Each is the median (and min–max) of ``--repeats`` runs after one warm-up.

    python benchmarks/generation_latency.py --dataset outputs/egosynth_v1 [--generator checkpoints/generator_tiny_cpu]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from generation.cli_common import benchmark_main, read_input
from generation.data.reader import read_split
from generation.vlm.loading import load_generator
from zerowbc_envs.cli import CLIError


def timed(fn, repeats: int) -> tuple[float, float, float, object]:
    fn()  # warm-up
    times, out = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times), min(times), max(times), out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", required=True)
    parser.add_argument("--generator", default="checkpoints/generator_tiny_cpu")
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)

    generator = read_input("--generator", lambda: load_generator(args.generator))
    rows = read_input("--dataset", lambda: read_split(args.dataset, "test", sources=["ego_interaction"]))
    if not len(rows):
        raise CLIError(f"{args.dataset}: no ego-interaction rows in the test split")
    row = rows[0]
    image, text = row["image"], row["instruction"]
    prefix = generator.generate_tokens(image, text, max_tokens=8).codes
    cases = {
        "first token": lambda: generator.generate_tokens(image, text, max_tokens=1),
        "4 tokens, fresh": lambda: generator.generate_tokens(image, text, max_tokens=4),
        "4 tokens, continuing 8": lambda: generator.generate_tokens(image, text, prefix_codes=prefix, horizon=4),
        "full sequence": lambda: generator.generate_tokens(image, text),
    }
    lines = ["| case | tokens | median (ms) | min–max (ms) |", "|---|---:|---:|---:|"]
    for name, fn in cases.items():
        median, low, high, out = timed(fn, args.repeats)
        lines.append(f"| {name} | {len(out.codes)} | {1000 * median:.1f} | {1000 * low:.1f}–{1000 * high:.1f} |")
    print(f"{args.generator}, {args.threads} CPU thread(s), batch 1, greedy, \"{text}\"\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(benchmark_main("generation_latency", main))
