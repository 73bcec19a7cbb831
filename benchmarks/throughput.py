"""Throughput of the tracking environment against the raw MuJoCo physics it contains.

Measured side by side in one run, on the same states:
1. one environment's ``step`` driven by the reference-feedforward baseline, recording the
   physics state and control before every step;
2. raw ``mj_step`` x decimation replayed from exactly those states and controls;
3. the native vector environment at several batch sizes, timing its physics call separately
   so that the work beyond physics is reported as a fraction of the physics time.

Run: ``python benchmarks/throughput.py [--steps 2000] [--batch-sizes 1 8 32 64 128]``.
Prints a markdown table; ``--csv PATH`` also writes the rows.
"""

from __future__ import annotations

import argparse
import csv
import time

import gymnasium as gym
import mujoco
import numpy as np

import zerowbc_envs  # noqa: F401  (registers the environment)
from zerowbc_envs import TRACKING_ENV_ID

STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS


def single_env(steps: int, seed: int) -> dict[str, float]:
    env = gym.make(TRACKING_ENV_ID).unwrapped
    env.reset(seed=seed)
    physics = env.core.physics
    model, data = physics.models[0], physics.datas[0]
    states = np.empty((steps, mujoco.mj_stateSize(model, STATE_SPEC)))
    controls = np.empty((steps, model.nu))
    for _ in range(200):  # warm up (numba compilation, caches)
        _, _, terminated, truncated, _ = env.step(env.reference_action())
        if terminated or truncated:
            env.reset()
    elapsed = 0.0
    for i in range(steps):
        action = env.reference_action()
        mujoco.mj_getState(model, data, states[i], STATE_SPEC)
        start = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        elapsed += time.perf_counter() - start
        controls[i] = data.ctrl
        if terminated or truncated:
            env.reset()
    raw = mujoco.MjData(model)
    raw_elapsed = 0.0
    for i in range(steps):
        mujoco.mj_setState(model, raw, states[i], STATE_SPEC)
        raw.ctrl[:] = controls[i]
        start = time.perf_counter()
        mujoco.mj_step(model, raw, env.config.decimation)
        raw_elapsed += time.perf_counter() - start
    env.close()
    return {"env_step_us": 1e6 * elapsed / steps, "raw_physics_us": 1e6 * raw_elapsed / steps}


def vector_env(num_envs: int, steps: int, seed: int) -> dict[str, float]:
    env = gym.make_vec(TRACKING_ENV_ID, num_envs=num_envs, vectorization_mode="vector_entry_point")
    base = env.unwrapped
    base.reset(seed=seed)
    physics = base.core.physics
    physics_time = [0.0]
    step_physics = physics.step

    def timed_physics(ctrl, active=None):
        start = time.perf_counter()
        step_physics(ctrl, active)
        physics_time[0] += time.perf_counter() - start

    physics.step = timed_physics
    for _ in range(50):
        base.step(base.reference_action())
    physics_time[0] = 0.0
    start = time.perf_counter()
    for _ in range(steps):
        base.step(base.reference_action())
    elapsed = time.perf_counter() - start
    env.close()
    return {
        "env_steps_per_s": num_envs * steps / elapsed,
        "physics_s": physics_time[0],
        "total_s": elapsed,
        "threads": physics.num_threads,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=2000, help="control steps for the single env")
    parser.add_argument("--vector-steps", type=int, default=200, help="control steps per vector batch size")
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[1, 8, 32, 64, 128])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--csv", type=str, default=None)
    args = parser.parse_args()

    single = single_env(args.steps, args.seed)
    raw_sps = 1e6 / single["raw_physics_us"]
    single_sps = 1e6 / single["env_step_us"]
    rows = [
        {"what": "raw mj_step x decimation (same states)", "batch": 1, "steps_per_s": raw_sps,
         "ratio_to_raw": 1.0, "beyond_physics": 0.0},
        {"what": "single env step", "batch": 1, "steps_per_s": single_sps, "ratio_to_raw": single_sps / raw_sps,
         "beyond_physics": single["env_step_us"] / single["raw_physics_us"] - 1.0},
    ]
    for b in args.batch_sizes:
        vec = vector_env(b, args.vector_steps, args.seed)
        rows.append({
            "what": f"vector env ({vec['threads']} threads)", "batch": b, "steps_per_s": vec["env_steps_per_s"],
            "ratio_to_raw": vec["env_steps_per_s"] / raw_sps,
            "beyond_physics": (vec["total_s"] - vec["physics_s"]) / vec["physics_s"],
        })

    print(f"single env step: {single['env_step_us']:.1f} us; raw physics of the same states: "
          f"{single['raw_physics_us']:.1f} us; env / raw = {single['env_step_us'] / single['raw_physics_us']:.2f}")
    print()
    print("| what | batch | env steps/s | ratio to raw physics (1 core) | work beyond physics / physics |")
    print("|---|---:|---:|---:|---:|")
    for row in rows:
        print(f"| {row['what']} | {row['batch']} | {row['steps_per_s']:.0f} | {row['ratio_to_raw']:.2f} | "
              f"{100 * row['beyond_physics']:.1f}% |")
    best = max(r["steps_per_s"] for r in rows if r["what"].startswith("vector"))
    print(f"\nvector env (best batch) / single env steps per second: {best / single_sps:.2f}")
    if args.csv:
        with open(args.csv, "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)


if __name__ == "__main__":
    main()
