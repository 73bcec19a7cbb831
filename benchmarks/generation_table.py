"""Generation table: motions generated from the test splits' first images and instructions, scored by the evaluator.

For each generator row and each test set (ego-interaction, ego-general), generate one motion per test
sample (``--decoding greedy``, the default, or ``sample``: multinomial, seeded per batch, as T2M-GPT and
MotionGPT decode) from the inputs the row names, and report FID against the real test motions,
R@3 and MM-Dist of the generated motions against the sample's texts (the texts the evaluator was trained
on: the paraphrases, or for one trained with ``zerowbc evaluator train --texts placement`` each followed by
where the prop and goal are, which only the image shows), and the real motions' own row
for reference; mean ± 95 % interval over 20 repetitions (new batches and paraphrases; greedy motions
are fixed). ``goal_m`` is the mean distance from where the motion's pelvis ends to the task's target
(the scene's ``layout.target``, in the start frame: the seat, the point past the obstacle, where the
box goes), over the samples that have one: the image shows where the target is, the text rarely
does, so this is where a generator's use of the image shows. ``ended`` is the share of answers that
reached ``<motion_end>`` within the token cap: greedy decoding of a weak model can repeat one code until
the cap. Rows are ``LABEL=FOLDER[@inputs]`` with inputs ``image_text``, ``text`` (no image) or
``image`` (the instruction replaced by the same neutral sentence for every sample); without ``@`` a row
gets the inputs its model was trained on (its settings' modality). A row whose inputs differ from those
its model was trained on withholds them at inference only; the paper's modality ablation trains a model
per input (benchmarks/generation_ablation.py). FOLDER may be a Qwen2.5-VL generator or the text-only
baseline (generation.vlm.loading); a model never sees an input its training withheld
(MotionTokenLM.model_inputs).

    python benchmarks/generation_table.py --dataset outputs/egosynth_v1 \\
        --generator "ours=runs/vlm_stage2/final" --generator "ours, image withheld=runs/vlm_stage2/final@text" \\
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

from generation.cli_common import benchmark_main, read_input
from generation.data.reader import read_split, row_motion, row_texts
from generation.evaluator.model import MotionTextEvaluator
from generation.evaluator.scoring import score_generated, score_real
from generation.smpl.motion import forward_kinematics
from generation.vlm.decoding import MODES
from generation.vlm.loading import load_generator
from generation.vlm.modality import MODALITIES, ablate
from zerowbc_envs.cli import parse_labelled
from zerowbc_envs.utils.atomic import atomic_write_text

TEST_SETS = ("ego_interaction", "ego_general")
COLUMNS = ("fid", "r3", "mm_dist", "diversity")


def _row(text: str) -> tuple[str, str, str | None]:
    label, rest = parse_labelled(text)
    folder, _, inputs = rest.partition("@")
    if inputs and inputs not in MODALITIES:
        raise argparse.ArgumentTypeError(f"inputs must be one of {MODALITIES}, got {inputs!r}")
    return label, folder, inputs or None


def goal_distance(motions, rows) -> float:
    """Mean distance (m) from each motion's final pelvis position to its row's target (rows without one skipped)."""
    gaps = []
    for motion, row in zip(motions, rows, strict=True):
        target = json.loads(row["scene"]).get("layout", {}).get("target")
        if target is not None:
            gaps.append(np.linalg.norm(forward_kinematics(motion)[0][-1, 0, :2] - np.asarray(target)))
    return float(np.mean(gaps)) if gaps else float("nan")


def generate(generator, rows, inputs: str, decoding: str = "greedy", batch: int = 8) -> tuple[list, float, float]:
    """Generated motions (one per row, from the inputs ``inputs`` lets through), seconds per sample, and the
    share of answers that ended (``<motion_end>`` within the cap). Sampling is seeded by the batch's first row."""
    motions, ended = [], []
    start = time.perf_counter()
    for i in range(0, len(rows), batch):
        seen = [ablate(r["image"], r["instruction"], inputs) for r in rows[i:i + batch]]
        answers = generator.generate_tokens_batch([image for image, _ in seen], [text for _, text in seen],
                                                  mode=decoding, seed=i if decoding == "sample" else None)
        motions += [generator.decode_codes(a.codes, text=text) for a, (_, text) in zip(answers, seen)]
        ended += [bool(a.ended) for a in answers]
    return motions, (time.perf_counter() - start) / max(len(rows), 1), float(np.mean(ended)) if ended else 0.0


def test_rows(dataset: str, test_set: str, per_set: int) -> list[dict]:
    """The first ``per_set`` test rows of one source (0: all)."""
    table = read_split(dataset, "test", sources=[test_set])
    return [table[i] for i in range(len(table) if not per_set else min(per_set, len(table)))]


def real_row(evaluator, rows, test_set: str, repetitions: int) -> dict:
    """The real test motions' own scores (FID between two halves), the table's reference row."""
    real = [row_motion(r, evaluator.config.texts) for r in rows]
    reference = score_real(evaluator, real, repetitions)
    reference["fid"] = reference.pop("fid_halves")
    return {"test set": test_set, "method": "real motions (FID: between halves)", "samples": len(rows),
            "s_per_sample": 0.0, "goal_m": goal_distance(real, rows), "ended": 1.0, **reference}


def generated_row(evaluator, generator, rows, test_set: str, label: str, inputs: str | None,
                  repetitions: int, decoding: str = "greedy") -> dict:
    """One generator's scores on ``rows``, from ``inputs`` (None: the modality it was trained on)."""
    inputs = inputs or generator.settings.modality
    real = [row_motion(r) for r in rows]
    texts = [row_texts(r, evaluator.config.texts) for r in rows]
    motions, seconds, ended = generate(generator, rows, inputs, decoding)
    report = score_generated(evaluator, motions, texts, real, repetitions=repetitions)
    return {"test set": test_set, "method": f"{label} ({inputs})", "samples": len(rows), "s_per_sample": seconds,
            "goal_m": goal_distance(motions, rows), "ended": ended, **report}


def markdown(results: list[dict], extra: tuple[str, ...] = ()) -> str:
    """The rows as a markdown table (mean ± 95 % interval cells), ``extra`` columns appended verbatim."""
    head = ["test set", "method", "samples", *COLUMNS, "goal_m", "ended", "s/sample", *extra]
    lines = ["| " + " | ".join(head) + " |", "|---|---|---:|" + "---:|" * (len(COLUMNS) + 3) + "---|" * len(extra)]
    for r in results:
        lines.append("| " + " | ".join([r["test set"], r["method"], str(r["samples"]),
                                         *(str(r[c]) if c in r else "—" for c in COLUMNS),
                                         f"{r['goal_m']:.2f}", f"{r['ended']:.2f}", f"{r['s_per_sample']:.2f}",
                                         *(str(r.get(e, "")) for e in extra)]) + " |")
    return "\n".join(lines)


def csv_text(results: list[dict], extra: tuple[str, ...] = ()) -> str:
    out = io.StringIO()
    writer = csv.writer(out)
    writer.writerow(["test_set", "method", "samples", *(f"{c}_{p}" for c in COLUMNS for p in ("mean", "ci95")),
                     "goal_m", "ended", "s_per_sample", *extra])
    for r in results:
        cells = []
        for c in COLUMNS:
            cells += [r[c].mean, r[c].half] if c in r else ["", ""]
        writer.writerow([r["test set"], r["method"], r["samples"], *cells, r["goal_m"], r["ended"], r["s_per_sample"],
                         *(r.get(e, "") for e in extra)])
    return out.getvalue()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", required=True)
    parser.add_argument("--generator", action="append", type=_row, default=[], metavar="LABEL=FOLDER[@inputs]")
    parser.add_argument("--evaluator", default="checkpoints/evaluator_cpu")
    parser.add_argument("--per-set", type=int, default=128, help="test samples per test set (0: all)")
    parser.add_argument("--repetitions", type=int, default=20)
    parser.add_argument("--out", default="outputs/generation_table")
    parser.add_argument("--decoding", choices=MODES, default="greedy")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)

    evaluator = read_input("--evaluator", lambda: MotionTextEvaluator.from_pretrained(args.evaluator))
    generators = {folder: read_input(f"--generator {folder}", lambda folder=folder: load_generator(folder))
                  for _, folder, _ in args.generator}
    results = []
    for test_set in TEST_SETS:
        rows = read_input("--dataset", lambda test_set=test_set: test_rows(args.dataset, test_set, args.per_set))
        results.append(real_row(evaluator, rows, test_set, args.repetitions))
        for label, folder, inputs in args.generator:
            results.append(generated_row(evaluator, generators[folder], rows, test_set, label, inputs,
                                         args.repetitions, args.decoding))
    text = (f"Generated from the test splits' first images and instructions ({args.decoding}), scored by {args.evaluator} "
            f"({evaluator.config.texts} texts); "
            f"mean ± 95 % interval over {args.repetitions} repetitions\n\n" + markdown(results) + "\n")
    print(text)
    atomic_write_text(Path(args.out) / "generation.csv", csv_text(results))
    atomic_write_text(Path(args.out) / "table.md", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(benchmark_main("generation_table", main))
