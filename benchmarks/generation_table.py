"""Generation table: motions generated from the test splits' first images and instructions, scored by the evaluator.

For each generator row and each test set (ego-interaction, ego-general), generate one motion per test
sample (greedy decoding) from the inputs the row names, and report FID against the real test motions,
R@3 and MM-Dist of the generated motions against the sample's texts, and the real motions' own row
for reference; mean ± 95 % interval over 20 repetitions (new batches and paraphrases; greedy motions
are fixed). ``goal_m`` is the mean distance from where the motion's pelvis ends to the task's target
(the scene's ``layout.target``, in the start frame: the seat, the point past the obstacle, where the
box goes), over the samples that have one: the image shows where the target is, the text rarely
does, so this is where a generator's use of the image shows. Rows are ``LABEL=FOLDER[@inputs]`` with inputs ``image+text`` (default), ``text`` (no
image) or ``image`` (the instruction replaced by the same neutral sentence for every sample). A row whose inputs differ from those its model was
trained on withholds them at inference only; the paper's modality ablation trains a model per input.

    python benchmarks/generation_table.py --dataset outputs/egosynth_v1 \\
        --generator "ours=runs/vlm_stage2/final" --generator "ours, text only=runs/vlm_stage2/final@text" \\
        [--per-set 128] [--out outputs/generation_table]

Prints markdown and writes ``generation.csv`` and ``table.md`` under --out.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import time
from pathlib import Path

import numpy as np
import torch

from generation.data.reader import read_split, row_motion
from generation.evaluator.model import MotionTextEvaluator
from generation.evaluator.scoring import score_generated, score_real
from generation.pipeline.trial import NEUTRAL_INSTRUCTION
from generation.smpl.motion import forward_kinematics
from generation.vlm.model import MotionGenerator
from zerowbc_envs.utils.atomic import atomic_write_text

TEST_SETS = ("ego_interaction", "ego_general")
INPUTS = ("image+text", "text", "image")
COLUMNS = ("fid", "r3", "mm_dist", "diversity")


def _row(text: str) -> tuple[str, str, str]:
    label, sep, rest = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"--generator takes LABEL=FOLDER[@inputs], got {text!r}")
    folder, _, inputs = rest.partition("@")
    inputs = inputs or "image+text"
    if inputs not in INPUTS:
        raise argparse.ArgumentTypeError(f"inputs must be one of {INPUTS}, got {inputs!r}")
    return label, folder, inputs


def goal_distance(motions, rows) -> float:
    """Mean distance (m) from each motion's final pelvis position to its row's target (rows without one skipped)."""
    gaps = []
    for motion, row in zip(motions, rows, strict=True):
        target = json.loads(row["scene"]).get("layout", {}).get("target")
        if target is not None:
            gaps.append(np.linalg.norm(forward_kinematics(motion)[0][-1, 0, :2] - np.asarray(target)))
    return float(np.mean(gaps)) if gaps else float("nan")


def generate(generator: MotionGenerator, rows, inputs: str, batch: int = 8) -> tuple[list, float]:
    """Generated motions (one per row) and the seconds per sample."""
    motions = []
    start = time.perf_counter()
    for i in range(0, len(rows), batch):
        chunk = rows[i:i + batch]
        images = [None if inputs == "text" else r["image"] for r in chunk]
        texts = [NEUTRAL_INSTRUCTION if inputs == "image" else r["instruction"] for r in chunk]
        motions += generator.generate_motions(images, texts)
    return motions, (time.perf_counter() - start) / max(len(rows), 1)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", required=True)
    parser.add_argument("--generator", action="append", type=_row, default=[], metavar="LABEL=FOLDER[@inputs]")
    parser.add_argument("--evaluator", default="checkpoints/evaluator_cpu")
    parser.add_argument("--per-set", type=int, default=128, help="test samples per test set (0: all)")
    parser.add_argument("--repetitions", type=int, default=20)
    parser.add_argument("--out", default="outputs/generation_table")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)

    evaluator = MotionTextEvaluator.from_pretrained(args.evaluator)
    results = []
    for test_set in TEST_SETS:
        table = read_split(args.dataset, "test", sources=[test_set])
        rows = [table[i] for i in range(len(table) if not args.per_set else min(args.per_set, len(table)))]
        real = [row_motion(r) for r in rows]
        texts = [r["paraphrases"] or [r["instruction"]] for r in rows]
        reference = score_real(evaluator, real, args.repetitions)
        reference["fid"] = reference.pop("fid_halves")
        results.append({"test set": test_set, "method": "real motions (FID: between halves)", "samples": len(rows),
                        "s_per_sample": 0.0, "goal_m": goal_distance(real, rows), **reference})
        for label, folder, inputs in args.generator:
            generator = MotionGenerator.from_pretrained(folder)
            motions, seconds = generate(generator, rows, inputs)
            report = score_generated(evaluator, motions, texts, real, repetitions=args.repetitions)
            results.append({"test set": test_set, "method": f"{label} ({inputs})", "samples": len(rows),
                            "s_per_sample": seconds, "goal_m": goal_distance(motions, rows), **report})

    head = ["test set", "method", "samples", *COLUMNS, "goal_m", "s/sample"]
    lines = ["| " + " | ".join(head) + " |", "|---|---|---:|" + "---:|" * (len(COLUMNS) + 2)]
    for r in results:
        lines.append("| " + " | ".join([r["test set"], r["method"], str(r["samples"]),
                                         *(str(r[c]) if c in r else "—" for c in COLUMNS),
                                         f"{r['goal_m']:.2f}", f"{r['s_per_sample']:.2f}"]) + " |")
    text = (f"Generated from the test splits' first images and instructions (greedy), scored by {args.evaluator}; "
            f"mean ± 95 % interval over {args.repetitions} repetitions\n\n" + "\n".join(lines) + "\n")
    print(text)
    out = io.StringIO()
    writer = csv.writer(out)
    writer.writerow(["test_set", "method", "samples", *(f"{c}_{p}" for c in COLUMNS for p in ("mean", "ci95")),
                     "goal_m", "s_per_sample"])
    for r in results:
        cells = []
        for c in COLUMNS:
            cells += [r[c].mean, r[c].half] if c in r else ["", ""]
        writer.writerow([r["test set"], r["method"], r["samples"], *cells, r["goal_m"], r["s_per_sample"]])
    atomic_write_text(Path(args.out) / "generation.csv", out.getvalue())
    atomic_write_text(Path(args.out) / "table.md", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
