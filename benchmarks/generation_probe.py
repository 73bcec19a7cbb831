"""Where does the image's placement get lost? Linear probes from each stage of a generator to the target.

A generator that reads the image should know where the task's target is before it emits its first
motion code. For the ego-interaction rows, this fits a ridge regression (scikit-learn's ``RidgeCV``,
on the training split) from three representations to the target's start-frame (x, y) (the scene's
``layout.target``, else the prop's position: the seat, the point past the obstacle, where the box
goes, the ball) and reports its error on the test split:

- ``image tokens, pooled`` / ``concatenated``: the merger's output (what the language model receives in
  place of the image), as its mean and max over tokens, or as every token side by side (which keeps
  which part of the view each token shows; every image of a dataset has the same token count);
- ``LM, last layer`` / ``LM, layer k``: the language model's hidden state at ``<motion_start>``, the
  position that predicts the first code, with each model's own inputs (a text model sees no image);
- ``LM, last layer + image tokens``: both side by side; where it beats the LM's state alone, the image
  tokens hold placement the language model did not take up;
- the training split's mean target, the floor any useful probe must beat.

A linear probe only bounds what is there from below: picking the token that shows the instructed
prop is not linear, which is why the grounding head, told the target kind, reads 0.66 m from it.

    python benchmarks/generation_probe.py --dataset outputs/egosynth_v1 \\
        --generator "image + text=runs/gen_ablation_seed1/all/final" --generator "text only=runs/gen_ablation_seed1/text_all/final"

Prints markdown and writes ``probe.csv`` and ``probe.md`` under --out.
"""

from __future__ import annotations

import argparse
import csv
import io
from pathlib import Path

import numpy as np
import torch

from generation.cli_common import benchmark_main, read_input
from generation.data.reader import read_split, row_target
from zerowbc_envs.cli import parse_labelled
from zerowbc_envs.utils.atomic import atomic_write_text

ALPHAS = np.logspace(-3, 3, 13)


@torch.no_grad()
def features(generator, rows: list[dict], batch: int = 16) -> dict[str, np.ndarray]:
    """Per row: the pooled image tokens (image models) and the LM's hidden state at ``<motion_start>``
    after each layer, from the inputs this model reads (:meth:`model_inputs`)."""
    from generation.vlm.grounding import image_tokens

    out: dict[str, list[np.ndarray]] = {}
    generator.model.eval()
    for start in range(0, len(rows), batch):
        chunk = rows[start:start + batch]
        seen = [generator.model_inputs(r["image"], r["instruction"]) for r in chunk]
        samples = [generator.sample(text, image) for image, text in seen]
        inputs = generator.collate(samples, padding_side="left")  # the last position is <motion_start>
        hidden = generator.model(**inputs, output_hidden_states=True).hidden_states
        for layer in range(1, len(hidden)):
            name = "LM, last layer" if layer == len(hidden) - 1 else f"LM, layer {layer}"
            out.setdefault(name, []).append(hidden[layer][:, -1].float().numpy())
        if "pixel_values" in inputs:
            tokens = image_tokens(generator, inputs["pixel_values"], inputs["image_grid_thw"])
            out.setdefault("image tokens, pooled", []).append(torch.cat([tokens.mean(1), tokens.amax(1)], -1).numpy())
            out.setdefault("image tokens, concatenated", []).append(tokens.flatten(1).numpy())
    joined = {name: np.concatenate(parts) for name, parts in out.items()}
    if "image tokens, concatenated" in joined:  # what the LM holds plus what it was handed
        joined["LM, last layer + image tokens"] = np.concatenate([joined["LM, last layer"],
                                                                  joined["image tokens, concatenated"]], 1)
    return joined


def probe_error(train_x: np.ndarray, train_y: np.ndarray, test_x: np.ndarray, test_y: np.ndarray) -> dict:
    """Mean and median test distance (m) of a standardised ridge probe, alpha chosen by leave-one-out."""
    from sklearn.linear_model import RidgeCV
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    model = make_pipeline(StandardScaler(), RidgeCV(alphas=ALPHAS)).fit(train_x, train_y)
    gap = np.linalg.norm(model.predict(test_x) - test_y, axis=1)
    return {"mean_m": float(gap.mean()), "median_m": float(np.median(gap)),
            "alpha": float(model[-1].alpha_)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", required=True)
    parser.add_argument("--generator", action="append", type=parse_labelled, default=[], metavar="LABEL=FOLDER", required=True)
    parser.add_argument("--max-train", type=int, default=0, help="training rows for the probes (0: all)")
    parser.add_argument("--out", default="outputs/generation_probe")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    from generation.vlm.loading import load_generator

    split = {s: read_input("--dataset", lambda s=s: read_split(args.dataset, s, sources=["ego_interaction"]))
             for s in ("train", "test")}
    rows = {s: [t[i] for i in range(len(t) if not (s == "train" and args.max_train) else min(args.max_train, len(t)))]
            for s, t in split.items()}
    y = {s: np.stack([row_target(r) for r in rows[s]]) for s in rows}
    mean_gap = np.linalg.norm(y["test"] - y["train"].mean(0), axis=1)
    results = [{"model": "—", "representation": "the training split's mean target", "mean_m": float(mean_gap.mean()),
                "median_m": float(np.median(mean_gap)), "alpha": float("nan")}]
    for label, folder in args.generator:
        generator = read_input(f"generator {label!r}", lambda folder=folder: load_generator(folder))
        train, test = features(generator, rows["train"]), features(generator, rows["test"])
        for name in train:
            results.append({"model": label, "representation": name,
                            **probe_error(train[name], y["train"], test[name], y["test"])})
    lines = ["| model | representation | mean error (m) | median (m) | ridge alpha |", "|---|---|---:|---:|---:|"]
    lines += [f"| {r['model']} | {r['representation']} | {r['mean_m']:.2f} | {r['median_m']:.2f} | {r['alpha']:.3g} |"
              for r in results]
    text = (f"Ridge probes to the target's start-frame position, {len(rows['train'])} training and {len(rows['test'])} "
            f"test ego-interaction rows of {args.dataset}\n\n" + "\n".join(lines) + "\n")
    print(text)
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=["model", "representation", "mean_m", "median_m", "alpha"])
    writer.writeheader()
    writer.writerows(results)
    atomic_write_text(Path(args.out) / "probe.csv", buffer.getvalue())
    atomic_write_text(Path(args.out) / "probe.md", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(benchmark_main("generation_probe", main))
