"""Evaluator table: real held-out motions against their own texts, the reference row of every generation table.

Per test source (and all together): R-Precision top-1/2/3 and MM-Dist (batches of 32), Diversity,
and the FID between two random halves of the real motions (FID's floor under this evaluator),
each as mean ± 95 % interval over 20 repetitions (a new paraphrase per text, new batches and halves
each time). A shuffled-pairs row (every text against another sample's motion) shows chance.

Two more rows ask how much the scores see *where* a motion goes. The rows of ego-interaction whose
texts (instruction and paraphrases, word for word) another row shares are scored twice: with their
own motions, and with the motions cycled within each group of one text, so that every text meets a
real motion of its own words in another room layout. The gap between the two rows bounds what
R-Precision and MM-Dist can reward a generator for reading the placement from the image. An
evaluator trained on placement texts (``zerowbc evaluator train --texts placement``) is scored
against those texts: the same instruction then comes with a different placement in each layout.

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

from generation.cli_common import benchmark_main, read_input
from generation.data.reader import read_motions, read_split, row_texts
from generation.evaluator.metrics import evaluate
from generation.evaluator.model import MotionTextEvaluator
from generation.evaluator.scoring import score_real
from zerowbc_envs.utils.atomic import atomic_write_text

SOURCES = ("ego_interaction", "ego_general", "text_only")
COLUMNS = ("r1", "r2", "r3", "mm_dist", "diversity", "fid_halves")
MIN_MOTIONS = 64  # score_real's two halves of 32


def placement_swap(texts: list, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Rows whose text (any hashable) another row shares, and for each the row whose motion it gets:
    a cycle within each group of one text, so that no row keeps its own motion."""
    groups: dict = {}
    for i, text in enumerate(texts):
        groups.setdefault(text, []).append(i)
    rng = np.random.default_rng(seed)
    rows, partners = [], []
    for members in groups.values():
        if len(members) > 1:
            order = rng.permutation(members)
            rows += order.tolist()
            partners += np.roll(order, 1).tolist()
    return np.asarray(rows, dtype=np.int64), np.asarray(partners, dtype=np.int64)


def swapped_rows(evaluator, motions: list, emb: np.ndarray, repetitions: int, instructions: list) -> list[dict]:
    """The rows sharing their ``instructions`` (each row's paraphrases), with their own motions and with
    motions of another placement; each scored against its own texts (placement-aware ones included)."""
    all_texts = [m.texts or [m.text] for m in motions]
    shared, partner = placement_swap([tuple(t) for t in instructions])
    if len(shared) < MIN_MOTIONS:
        return []
    texts = [all_texts[i] for i in shared]
    own = evaluate(evaluator.embed_texts, emb[shared], texts, repetitions=repetitions)
    swapped = evaluate(evaluator.embed_texts, emb[partner], texts, repetitions=repetitions)
    return [{"pairs": "real, ego_interaction rows sharing their texts", "motions": len(shared), **own},
            {"pairs": "the same texts, motions of the same texts in other layouts", "motions": len(shared),
             **swapped}]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", required=True)
    parser.add_argument("--evaluator", default="checkpoints/evaluator_cpu")
    parser.add_argument("--split", default="test")
    parser.add_argument("--repetitions", type=int, default=20)
    parser.add_argument("--out", default="outputs/evaluator_table")
    args = parser.parse_args(argv)

    evaluator = read_input("--evaluator", lambda: MotionTextEvaluator.from_pretrained(args.evaluator))
    rows = []
    for source in (*SOURCES, "all"):
        sources = None if source == "all" else [source]
        motions = read_input("--dataset", lambda sources=sources: read_motions(
            args.dataset, args.split, sources=sources, texts=evaluator.config.texts))
        if len(motions) < MIN_MOTIONS:  # a small dataset: the row stays, its scores do not exist
            rows.append({"pairs": f"real, {source} (under {MIN_MOTIONS} motions: not scored)", "motions": len(motions)})
            continue
        emb = evaluator.embed_motions(motions)
        report = score_real(evaluator, motions, repetitions=args.repetitions, emb=emb)
        rows.append({"pairs": f"real, {source}", "motions": len(motions), **report})
        if source == "ego_interaction":
            plain = read_split(args.dataset, args.split, columns=["instruction", "paraphrases"], sources=sources)
            rows += swapped_rows(evaluator, motions, emb, args.repetitions, [row_texts(r) for r in plain])
        if source == "all":
            texts = [m.texts or [m.text] for m in motions]
            shuffled = np.random.default_rng(0).permutation(len(motions))
            chance = evaluate(evaluator.embed_texts, emb[shuffled], texts, repetitions=args.repetitions)
            rows.append({"pairs": "shuffled, all", "motions": len(motions), **chance})

    head = ["pairs", "motions", *COLUMNS]
    lines = ["| " + " | ".join(head) + " |", "|---|---:|" + "---:|" * len(COLUMNS)]
    for row in rows:
        lines.append("| " + " | ".join([row["pairs"], str(row["motions"]),
                                         *(str(row[c]) if c in row else "—" for c in COLUMNS)]) + " |")
    text = (f"Evaluator {args.evaluator} ({evaluator.config.texts} texts) on the {args.split} split of "
            f"{args.dataset}, mean ± 95 % interval over "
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
    raise SystemExit(benchmark_main("evaluator_table", main))
