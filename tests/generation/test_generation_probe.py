"""benchmarks/generation_probe.py: ridge probes to the target, and what each stage of a generator gives them;
the generation benchmarks' one-line errors for a dataset or model folder they cannot read."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from generation.data.reader import read_split, row_target
from generation.vlm.loading import load_generator

SHIPPED = Path(__file__).resolve().parents[2] / "checkpoints" / "generator_tiny_cpu"


def test_a_probe_finds_a_linear_target_and_not_noise(load_benchmark):
    probe = load_benchmark("generation_probe")
    rng = np.random.default_rng(0)
    y = rng.uniform(-2, 2, size=(400, 2))
    mixed = np.concatenate([y @ rng.normal(size=(2, 6)), rng.normal(size=(400, 10))], axis=1)
    found = probe.probe_error(mixed[:300], y[:300], mixed[300:], y[300:])
    assert found["mean_m"] < 0.01
    noise = rng.normal(size=(400, 16))
    blind = probe.probe_error(noise[:300], y[:300], noise[300:], y[300:])
    baseline = np.linalg.norm(y[300:] - y[:300].mean(0), axis=1).mean()
    assert blind["mean_m"] > 0.9 * baseline  # no better than answering the mean


def test_targets_and_features_of_the_shipped_generator(small_dataset, load_benchmark):
    assert row_target({"scene": ""}) is None
    probe = load_benchmark("generation_probe")
    rows = read_split(small_dataset, "test", sources=["ego_interaction"])
    rows = [rows[i] for i in range(len(rows))]
    for row in rows:
        layout = json.loads(row["scene"])["layout"]
        expected = layout["target"] or [layout["object_pose"]["x"], layout["object_pose"]["y"]]
        np.testing.assert_allclose(row_target(row), expected)
    generator = load_generator(SHIPPED)
    feats = probe.features(generator, rows, batch=1)
    width = generator.model.config.text_config.hidden_size
    assert feats["image tokens, pooled"].shape == (len(rows), 2 * width)
    tokens = feats["image tokens, concatenated"].shape[1] // width
    assert feats["image tokens, concatenated"].shape == (len(rows), tokens * width) and tokens > 1
    layers = [k for k in feats if k == "LM, last layer" or k.startswith("LM, layer ")]
    assert len(layers) == generator.model.config.text_config.num_hidden_layers and "LM, last layer" in layers
    np.testing.assert_array_equal(feats["LM, last layer + image tokens"],
                                  np.concatenate([feats["LM, last layer"], feats["image tokens, concatenated"]], 1))
    # Left padding: a row's state at <motion_start> is the same alone as in a padded batch.
    together = probe.features(generator, rows, batch=len(rows))
    for name in feats:
        np.testing.assert_allclose(together[name], feats[name], atol=1e-4)


# Per script: the arguments that name a model folder, given a folder that does not hold one.
MODEL_ARGS = {
    "generation_probe.py": lambda model: ["--generator", f"a={model}"],
    "generation_table.py": lambda model: ["--generator", f"a={model}"],
    "evaluator_table.py": lambda model: ["--evaluator", str(model)],
    "tokenizer_table.py": lambda model: ["--tokenizer", f"a={model}"],
    "generation_moved_object.py": lambda model: ["--generator", str(model)],
    "generation_latency.py": lambda model: ["--generator", str(model)],
}


@pytest.mark.parametrize("script", sorted(MODEL_ARGS))
def test_a_missing_dataset_or_model_folder_is_one_line_and_status_2(tmp_path, small_dataset, script):
    bench = Path(__file__).resolve().parents[2] / "benchmarks" / script
    shipped = {"evaluator_table.py": SHIPPED.parent / "evaluator_cpu",
               "tokenizer_table.py": SHIPPED.parent / "tokenizer_cpu"}.get(script, SHIPPED)
    for args in (["--dataset", str(tmp_path / "none"), *MODEL_ARGS[script](shipped)],
                 ["--dataset", str(small_dataset), *MODEL_ARGS[script](tmp_path / "no_model")]):
        done = subprocess.run([sys.executable, str(bench), *args], capture_output=True, text=True, timeout=300,
                              env={**os.environ, "MUJOCO_GL": "egl"})
        errors = [line for line in done.stderr.splitlines() if "error" in line]
        assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
        assert len(errors) == 1 and errors[0].startswith(script[:-3] + ": error: "), done.stderr
