"""Evaluator table: real held-out motions against their own texts, the reference row of every generation table.

Per test source (and all together): R-Precision top-1/2/3 and MM-Dist (batches of 32), Diversity,
and the FID between two random halves of the real motions (FID's floor under this evaluator),
each as mean ± 95 % interval over 20 repetitions (a new paraphrase per text, new batches and halves
each time). A shuffled-pairs row (every text against another sample's motion) shows chance.

    python benchmarks/evaluator_table.py --dataset outputs/egosynth_v1 \\
        [--evaluator checkpoints/evaluator_cpu] [--out outputs/evaluator_table]

Prints markdown and writes ``evaluator.csv`` and ``table.md`` under --out.
"""

from __future__ import annotations

import argparse
import csv
import io
from pathlib import Path

import numpy as np

from generation.data.reader import read_motions
from generation.evaluator.metrics import evaluate
from generation.evaluator.model import MotionTextEvaluator
from generation.evaluator.scoring import score_real
from zerowbc_envs.utils.atomic import atomic_write_text

SOURCES = ("ego_interaction", "ego_general", "text_only")
COLUMNS = ("r1", "r2", "r3", "mm_dist", "diversity", "fid_halves")
MIN_MOTIONS = 64  # score_real's two halves of 32


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", required=True)
    parser.add_argument("--evaluator", default="checkpoints/evaluator_cpu")
    parser.add_argument("--split", default="test")
    parser.add_argument("--repetitions", type=int, default=20)
    parser.add_argument("--out", default="outputs/evaluator_table")
    args = parser.parse_args(argv)

    evaluator = MotionTextEvaluator.from_pretrained(args.evaluator)
    rows = []
    for source in (*SOURCES, "all"):
        motions = read_motions(args.dataset, args.split, sources=None if source == "all" else [source])
        if len(motions) < MIN_MOTIONS:  # a small dataset: the row stays, its scores do not exist
            rows.append({"pairs": f"real, {source} (under {MIN_MOTIONS} motions: not scored)", "motions": len(motions)})
            continue
        report = score_real(evaluator, motions, repetitions=args.repetitions)
        rows.append({"pairs": f"real, {source}", "motions": len(motions), **report})
        if source == "all":
            emb = evaluator.embed_motions(motions)
            texts = [m.texts or [m.text] for m in motions]
            shuffled = np.random.default_rng(0).permutation(len(motions))
            chance = evaluate(evaluator.embed_texts, emb[shuffled], texts, repetitions=args.repetitions)
            rows.append({"pairs": "shuffled, all", "motions": len(motions), **chance})

    head = ["pairs", "motions", *COLUMNS]
    lines = ["| " + " | ".join(head) + " |", "|---|---:|" + "---:|" * len(COLUMNS)]
    for row in rows:
        lines.append("| " + " | ".join([row["pairs"], str(row["motions"]),
                                         *(str(row[c]) if c in row else "—" for c in COLUMNS)]) + " |")
    text = (f"Evaluator {args.evaluator} on the {args.split} split of {args.dataset}, mean ± 95 % interval over "
            f"{args.repetitions} repetitions\n\n" + "\n".join(lines) + "\n")
    print(text)
    out = io.StringIO()
    writer = csv.writer(out)
    writer.writerow(["pairs", "motions", *(f"{c}_{part}" for c in COLUMNS for part in ("mean", "ci95"))])
    for row in rows:
        cells = []
        for c in COLUMNS:
            cells += [row[c].mean, row[c].half] if c in row else ["", ""]
        writer.writerow([row["pairs"], row["motions"], *cells])
    atomic_write_text(Path(args.out) / "evaluator.csv", out.getvalue())
    atomic_write_text(Path(args.out) / "table.md", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
