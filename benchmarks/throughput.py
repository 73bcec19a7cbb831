"""Throughput of the tracking environment against the raw MuJoCo physics it contains.

Measured side by side in one run, on the same states:
1. one environment's ``step`` driven by the reference-feedforward baseline, each step paired with
2. raw ``mj_step`` x decimation replayed right after it from the state and control it started from;
3. the native vector environment at several batch sizes, timing its physics call separately
   so that the work beyond physics is reported as a fraction of the physics time.

Run: ``python benchmarks/throughput.py [--steps 2000] [--batch-sizes 1 8 32 64 128]``.
Prints a markdown table; ``--csv PATH`` also writes the rows.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import threading
import time

import gymnasium as gym
import mujoco
import numpy as np

import zerowbc_envs  # noqa: F401  (registers the environment)
from zerowbc_envs import TRACKING_ENV_ID

STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS


def single_env(steps: int, seed: int) -> dict[str, float]:
    """Paired timing: each env step is followed by raw physics replayed from the state it started in.

    Pairing step by step cancels the machine's speed drifts, which on shared CPUs are larger
    than the difference being measured.
    """
    env = gym.make(TRACKING_ENV_ID).unwrapped
    env.reset(seed=seed)
    physics = env.core.physics
    model, data = physics.models[0], physics.datas[0]
    state = np.empty(mujoco.mj_stateSize(model, STATE_SPEC))
    raw = mujoco.MjData(model)
    for _ in range(200):  # warm up (numba compilation, caches)
        _, _, terminated, truncated, _ = env.step(env.reference_action())
        if terminated or truncated:
            env.reset()
    env_times = np.empty(steps)
    raw_times = np.empty(steps)
    for i in range(steps):
        action = env.reference_action()
        mujoco.mj_getState(model, data, state, STATE_SPEC)
        start = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        env_times[i] = time.perf_counter() - start
        mujoco.mj_setState(model, raw, state, STATE_SPEC)
        raw.ctrl[:] = data.ctrl
        start = time.perf_counter()
        mujoco.mj_step(model, raw, env.config.decimation)
        raw_times[i] = time.perf_counter() - start
        if terminated or truncated:
            env.reset()
    env.close()
    return {"env_step_us": 1e6 * env_times.mean(), "raw_physics_us": 1e6 * raw_times.mean(),
            "median_ratio": float(np.median(env_times / raw_times))}


def vector_env(num_envs: int, steps: int, seed: int, block: int = 5) -> dict[str, float]:
    """Vector-env throughput, its physics time, and a single env stepped in alternating blocks.

    Blocks of ``block`` vector steps alternate with as many single-env steps as the vector block
    made environment steps, so both are measured under the same machine conditions.
    """
    env = gym.make_vec(TRACKING_ENV_ID, num_envs=num_envs, vectorization_mode="vector_entry_point")
    base = env.unwrapped
    base.reset(seed=seed)
    single = gym.make(TRACKING_ENV_ID).unwrapped
    single.reset(seed=seed)
    physics = base.core.physics
    physics_time = [0.0]
    thread_time: dict[int, float] = {}
    step_range, step_all = physics._step_range, physics.step

    def timed_range(envs, ctrl):
        # The step kernel runs on the physics threads right after their chunk: time only the stepping.
        start = time.perf_counter()
        step_range(envs, ctrl)
        key = threading.get_ident()
        thread_time[key] = thread_time.get(key, 0.0) + time.perf_counter() - start

    def timed_physics(ctrl, active=None, after_chunk=None):
        thread_time.clear()
        step_all(ctrl, active, after_chunk)
        physics_time[0] += max(thread_time.values(), default=0.0)  # the slowest thread is the wall time

    def single_steps(n: int) -> float:
        start = time.perf_counter()
        for _ in range(n):
            _, _, terminated, truncated, _ = single.step(single.reference_action())
            if terminated or truncated:
                single.reset()
        return time.perf_counter() - start

    physics._step_range = timed_range
    physics.step = timed_physics
    for _ in range(50):
        base.step(base.reference_action())
    single_steps(200)
    physics_time[0] = 0.0
    vector_time = single_time = 0.0
    for _ in range(max(steps // block, 1)):
        start = time.perf_counter()
        for _ in range(block):
            base.step(base.reference_action())
        vector_time += time.perf_counter() - start
        single_time += single_steps(block * num_envs)
    env_steps = max(steps // block, 1) * block * num_envs
    env.close()
    single.close()
    return {
        "env_steps_per_s": env_steps / vector_time,
        "single_steps_per_s": env_steps / single_time,
        "physics_s": physics_time[0],
        "total_s": vector_time,
        "threads": physics.num_threads,
    }


def physics_thread_scaling(num_envs: int, steps: int, seed: int) -> float:
    """Speed-up of raw physics stepping on all cores over one core, interleaved on the same batch."""
    from zerowbc_envs.tasks.tracking.config import TrackingEnvConfig

    env = gym.make_vec(TRACKING_ENV_ID, num_envs=num_envs, vectorization_mode="vector_entry_point",
                       config=TrackingEnvConfig(terminations=dataclasses.replace(TrackingEnvConfig().terminations,
                                                                                 enabled=False)))
    base = env.unwrapped
    base.reset(seed=seed)
    physics = base.core.physics
    serial = type(physics)(physics.base_model, num_envs, physics.decimation, num_threads=1)
    serial.datas, serial.models = physics.datas, physics.models  # the same robots, stepped on one thread
    ctrl = base.core.ctrl.copy()
    times = {"threads": 0.0, "serial": 0.0}
    for _ in range(steps):
        for name, stepper in (("threads", physics), ("serial", serial)):
            start = time.perf_counter()
            stepper.step(ctrl)
            times[name] += time.perf_counter() - start
    env.close()
    return times["serial"] / times["threads"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=2000, help="control steps for the single env")
    parser.add_argument("--vector-steps", type=int, default=100, help="control steps per vector batch size")
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[8, 32, 64, 128])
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
            "vs_single": vec["env_steps_per_s"] / vec["single_steps_per_s"],
        })

    print(f"single env step: {single['env_step_us']:.1f} us; raw physics of the same states: "
          f"{single['raw_physics_us']:.1f} us; env / raw = {single['env_step_us'] / single['raw_physics_us']:.2f} "
          f"(median of per-step ratios {single['median_ratio']:.2f})")
    print()
    print("| what | batch | env steps/s | ratio to raw physics (1 core) | work beyond physics / physics "
          "| vs single env (interleaved) |")
    print("|---|---:|---:|---:|---:|---:|")
    for row in rows:
        vs = f"{row['vs_single']:.2f}" if "vs_single" in row else "-"
        print(f"| {row['what']} | {row['batch']} | {row['steps_per_s']:.0f} | {row['ratio_to_raw']:.2f} | "
              f"{100 * row['beyond_physics']:.1f}% | {vs} |")
    scaling = physics_thread_scaling(64, args.vector_steps, args.seed)
    print(f"\nraw physics alone, 64 robots: all-core / one-core speed-up, measured interleaved: {scaling:.2f}")
    if args.csv:
        with open(args.csv, "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=list(rows[-1]))
            writer.writeheader()
            writer.writerows(rows)


if __name__ == "__main__":
    main()
