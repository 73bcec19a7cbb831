"""Throughput of the tracking environment against the raw MuJoCo physics it contains.

Measured side by side in one run, on the same states:
1. one environment's ``step`` driven by the reference-feedforward baseline, each step paired with
2. raw ``mj_step`` x decimation replayed right after it from the state and control it started from;
3. the native vector environment at several batch sizes, timing its physics call separately
   so that the work beyond physics is reported as a fraction of the physics time;
4. the cost of scenes: the same clips on the empty floor and with a typical scene (a sofa, a
   chair, a box and a ball around the robot, from the prop pool), with and without the robot-prop
   contact sensors of the undesired-contacts term, stepped in alternating blocks; and the cost of
   a reset that changes the scene (props resized on the sub-environment's model, mj_setConst);
5. with ``--warp``: the MuJoCo Warp physics (``TrackingEnvConfig(backend="warp")``) against the C
   stepper at the same batch, from the same states and controls, interleaved. On warp's "cpu"
   device this is the correctness path (float32 kernels run one thread at a time), not a speed path.
   Then the whole env step at that batch, interleaved: C MuJoCo, warp stepped from the host (actions
   and observations as NumPy arrays), and warp stepped on its device (``step_device``: tensors there).
   And a partial reset on the warp device's env, domain randomization on: drawn on the host and copied
   over (``reset_device(resets="host")``) against drawn and written there (``resets="device"``).

Run: ``python benchmarks/throughput.py [--steps 2000] [--batch-sizes 1 8 32 64 128] [--scene-batch 32]
[--warp [--warp-batch 32] [--warp-device cpu]]``.
Prints a markdown table; ``--csv PATH`` also writes the rows.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import os
import sys
import threading
import time

import gymnasium as gym
import mujoco
import numpy as np

import zerowbc_envs  # noqa: F401  (registers the environment)
from zerowbc_envs import TRACKING_ENV_ID

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # physics_scaling.py sits beside this script
from physics_scaling import physics_thread_scaling  # noqa: E402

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
    step_envs, step_all = physics._step_envs, physics.step

    def timed_envs(envs, ctrl):
        # The step kernel runs on the physics threads right after their chunk: time only the stepping.
        start = time.perf_counter()
        step_envs(envs, ctrl)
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

    physics._step_envs = timed_envs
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


def warp_physics(num_envs: int, steps: int, seed: int, device: str = "cpu", rounds: int = 5) -> dict[str, float]:
    """Env steps/s of the physics alone, C MuJoCo (all cores) against MuJoCo Warp on ``device``, and their gap.

    Both start every round from the same reset states and step the same controls; each takes ``rounds``
    turns of ``steps // rounds`` control steps (after one untimed round that compiles warp's kernels), and
    steps/s come from the medians of the per-round times. ``qpos_gap`` is the largest qpos difference
    between the two at the end of a round.
    """
    from zerowbc_envs.tasks.tracking.physics import BatchedPhysics
    from zerowbc_envs.tasks.tracking.warp_physics import WarpPhysics

    env = gym.make_vec(TRACKING_ENV_ID, num_envs=num_envs, vectorization_mode="vector_entry_point")
    base = env.unwrapped
    base.reset(seed=seed)
    source = base.core.physics
    model, decimation = source.base_model, source.decimation
    ctrl = base.core.ctrl.copy()
    states = [(data.qpos.copy(), data.qvel.copy()) for data in source.datas]
    steppers = {"C MuJoCo": BatchedPhysics(model, num_envs, decimation, source.num_threads),
                "MuJoCo Warp": WarpPhysics(model, num_envs, decimation, source.num_threads, device=device)}
    per_round = max(steps // rounds, 1)
    times: dict[str, list[float]] = {name: [] for name in steppers}
    gap = 0.0
    for _ in range(rounds + 1):  # the first round compiles and warms up
        for name, physics in steppers.items():
            for i, (qpos, qvel) in enumerate(states):
                physics.set_state(i, qpos, qvel, ctrl[i])
            start = time.perf_counter()
            for _ in range(per_round):
                physics.step(ctrl)
            times[name].append(time.perf_counter() - start)
        gap = max(gap, float(np.abs(steppers["C MuJoCo"].qpos - steppers["MuJoCo Warp"].qpos).max()))
    threads = steppers["C MuJoCo"].num_threads
    for physics in steppers.values():
        physics.close()
    env.close()
    rate = {name: num_envs * per_round / float(np.median(t[1:])) for name, t in times.items()}
    return {"c_steps_per_s": rate["C MuJoCo"], "warp_steps_per_s": rate["MuJoCo Warp"],
            "warp_over_c": rate["MuJoCo Warp"] / rate["C MuJoCo"], "qpos_gap": gap, "c_threads": threads,
            "control_steps": per_round * rounds}


def warp_env_step(num_envs: int, steps: int, seed: int, device: str = "cpu", rounds: int = 5) -> dict[str, float]:
    """Env steps/s of the whole vector env step at ``num_envs``: C MuJoCo, warp from the host, warp on its device.

    Each of ``rounds`` interleaved rounds steps every env ``steps // rounds`` times with the same actions
    from a reset; no episode is reset inside a round (a fall only ends its episode's rewards). Medians.
    """
    import torch
    from gymnasium.vector import AutoresetMode

    from zerowbc_envs.tasks.tracking.config import TrackingEnvConfig
    from zerowbc_envs.tasks.tracking.vector_env import G1InteractiveTrackingVectorEnv

    def make(backend: str):
        config = TrackingEnvConfig(backend=backend, warp_device=device)
        return G1InteractiveTrackingVectorEnv(num_envs, config, autoreset_mode=AutoresetMode.DISABLED)

    envs = {"C MuJoCo": make("mujoco"), "warp, host step": make("warp"), "warp, device step": make("warp")}
    actions = np.random.default_rng(seed).uniform(-0.2, 0.2, (num_envs, 29)).astype(np.float32)
    device_actions = torch.as_tensor(actions)
    per_round = max(steps // rounds, 1)
    times: dict[str, list[float]] = {name: [] for name in envs}
    for _ in range(rounds + 1):  # the first round compiles and warms up
        for name, env in envs.items():
            on_device = name == "warp, device step"
            if on_device:
                env.reset_device(seed=seed)
                device_actions = device_actions.to(env.device_tracking.device)
            else:
                env.reset(seed=seed)
            start = time.perf_counter()
            for _ in range(per_round):
                if on_device:
                    env.step_device(device_actions)
                else:
                    env.step(actions)
            times[name].append(time.perf_counter() - start)
    for env in envs.values():
        env.close()
    rate = {name: num_envs * per_round / float(np.median(t[1:])) for name, t in times.items()}
    return {"rates": rate, "control_steps": per_round * rounds}


def warp_reset_cost(num_envs: int, share: float, seed: int, device: str = "cpu", rounds: int = 5) -> dict:
    """Milliseconds per ``reset_device(mask)`` of ``share`` of ``num_envs`` worlds (at least one), randomized
    physics on: host resets against device resets, interleaved, medians of ``rounds`` (after one untimed)."""
    import torch
    from gymnasium.vector import AutoresetMode

    from zerowbc_envs.tasks.tracking.config import TrackingEnvConfig
    from zerowbc_envs.tasks.tracking.vector_env import G1InteractiveTrackingVectorEnv

    config = TrackingEnvConfig.for_training(backend="warp", warp_device=device)
    envs = {where: G1InteractiveTrackingVectorEnv(num_envs, config, autoreset_mode=AutoresetMode.DISABLED)
            for where in ("host", "device")}
    for where, env in envs.items():
        env.reset_device(seed=seed, resets=where)
    rng = np.random.default_rng(seed)
    count = max(1, round(share * num_envs))
    times: dict[str, list[float]] = {where: [] for where in envs}
    for _ in range(rounds + 1):
        mask = np.zeros(num_envs, dtype=bool)
        mask[rng.choice(num_envs, count, replace=False)] = True
        for where, env in envs.items():
            start = time.perf_counter()
            policy, _ = env.reset_device(torch.as_tensor(mask))
            policy.sum().item()  # waits for the device
            times[where].append(time.perf_counter() - start)
    for env in envs.values():
        env.close()
    ms = {where: 1e3 * float(np.median(t[1:])) for where, t in times.items()}
    return {"resets": count, "host_ms": ms["host"], "device_ms": ms["device"], "host_over_device": ms["host"] / ms["device"]}


TORCH_STEP_ATOL = 1e-9  # float64 on both sides, the same operations: measured <= 2.2e-16


def torch_step_cost(batch_sizes: list[int], seed: int, device: str = "cpu", rounds: int = 5) -> list[dict]:
    """Milliseconds per batch evaluation (observations, terms, reward, flags, metrics): the numba kernel
    (one thread) against ``torch_step.evaluate`` on ``device``, interleaved, medians of ``rounds``, on the
    states of a vector env 30 control steps after reset under noisy actions (robots falling, failures
    set). The outputs are compared first: ``max_gap``, and ``ok`` when it is within TORCH_STEP_ATOL."""
    import torch

    from zerowbc_envs.tasks.tracking import kernel, torch_step

    rows = []
    for batch in batch_sizes:
        env = gym.make_vec(TRACKING_ENV_ID, num_envs=batch, vectorization_mode="vector_entry_point")
        base = env.unwrapped
        base.reset(seed=seed)
        rng = np.random.default_rng(seed)
        for _ in range(30):  # the core steps without resets: fallen robots keep their failure flags
            base.core.step(base.reference_action() + 2.0 * rng.standard_normal((batch, 29)))
        obs, out, args = base.core._kernel_buffers(np.zeros(batch, dtype=bool))
        inputs = torch_step.core_inputs(base.core, device)
        out.fill(0.0)  # the physics flag's column is written by the host after the kernel
        kernel.evaluate_batch(*args)
        t_obs, t_out = torch_step.evaluate(*inputs)
        gap = max(float(np.abs(t_obs.cpu().numpy() - obs).max()), float(np.abs(t_out.cpu().numpy() - out).max()))
        times: dict[str, list[float]] = {"numba": [], "torch": []}
        for _ in range(rounds):
            start = time.perf_counter()
            kernel.evaluate_batch(*args)
            times["numba"].append(time.perf_counter() - start)
            start = time.perf_counter()
            torch_step.evaluate(*inputs)
            if device.startswith("cuda"):
                torch.cuda.synchronize()
            times["torch"].append(time.perf_counter() - start)
        env.close()
        numba_ms, torch_ms = (1e3 * float(np.median(times[k])) for k in ("numba", "torch"))
        rows.append({"batch": batch, "numba_ms": numba_ms, "torch_ms": torch_ms, "torch_over_numba": torch_ms / numba_ms,
                     "max_gap": gap, "ok": gap <= TORCH_STEP_ATOL,
                     "terminated": int(out[:, base.core.output_layout["flags"].start].sum())})
    return rows


def typical_scene():
    """Props around the origin as the egocentric dataset places them: a sofa behind, a chair to the
    side, a box and a ball ahead (near enough that some clips touch them)."""
    from zerowbc_envs.scene.layout import SceneSpec
    from zerowbc_envs.scene.props import PropSpec

    return SceneSpec((
        PropSpec("sofa", x=-1.2, size=(0.9, 1.8, 0.85), seat_height=0.42),
        PropSpec("chair", x=0.2, y=1.2, yaw=-1.57, size=(0.5, 0.5, 0.9), seat_height=0.45, style="four_legs"),
        PropSpec("box", x=0.9, y=0.4, size=(0.35, 0.35, 0.35)),
        PropSpec("ball", x=1.0, y=-0.5, size=(0.22, 0.22, 0.22)),
    ))


def scene_cost(num_envs: int, steps: int, seed: int, block: int = 5) -> dict[str, dict[str, float]]:
    """Env steps/s of the builtin clips on the empty floor, with the typical scene, and with the scene but
    no robot-prop contact sensors, stepped in alternating blocks; and the time of a scene-changing reset."""
    from zerowbc_envs.motion.library import MotionLibrary
    from zerowbc_envs.tasks.tracking.config import SceneConfig, TrackingEnvConfig

    clips = list(MotionLibrary.builtin().clips)
    scene = typical_scene()
    with_scene = [dataclasses.replace(clip, scene=scene) for clip in clips]
    variants = {
        "empty floor": (TrackingEnvConfig(), clips),
        "typical scene": (TrackingEnvConfig(), with_scene),
        "typical scene, no prop-contact sensors": (
            TrackingEnvConfig(scene=SceneConfig(allowed_contacts=())), with_scene),
    }
    envs = {}
    for name, (config, motions) in variants.items():
        env = gym.make_vec(TRACKING_ENV_ID, num_envs=num_envs, vectorization_mode="vector_entry_point",
                           config=config, motions=motions).unwrapped
        env.reset(seed=seed)
        for _ in range(20):
            env.step(env.reference_action())
        envs[name] = env
    times = dict.fromkeys(envs, 0.0)
    for _ in range(max(steps // block, 1)):
        for name, env in envs.items():
            start = time.perf_counter()
            for _ in range(block):
                env.step(env.reference_action())
            times[name] += time.perf_counter() - start
    env_steps = max(steps // block, 1) * block * num_envs
    out = {name: {"env_steps_per_s": env_steps / t, "nsensor": envs[name].core.model.nsensor,
                  "nq": envs[name].core.model.nq} for name, t in times.items()}
    # A reset that changes the scene: two scenes alternate on every sub-environment.
    other = dataclasses.replace(clips[0], name="other", scene=dataclasses.replace(scene, props=scene.props[:2]))
    core_env = gym.make_vec(TRACKING_ENV_ID, num_envs=num_envs, vectorization_mode="vector_entry_point",
                            motions=[with_scene[0], other]).unwrapped
    core = core_env.core
    ids = np.arange(num_envs)
    rngs = [np.random.default_rng(seed + i) for i in ids]
    for kind, clip_of in (("scene change", lambda k: k % 2), ("same scene", lambda k: 0)):
        start = time.perf_counter()
        for k in range(10):
            core.reset_envs(ids, rngs, start=(clip_of(k), 0))
        out[f"reset, {kind}"] = {"reset_us": 1e6 * (time.perf_counter() - start) / (10 * num_envs)}
    for env in (*envs.values(), core_env):
        env.close()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=2000, help="control steps for the single env")
    parser.add_argument("--vector-steps", type=int, default=100, help="control steps per vector batch size")
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[8, 32, 64, 128])
    parser.add_argument("--scene-batch", type=int, default=32, help="batch size of the scene-cost rows (0: skip)")
    parser.add_argument("--warp", action="store_true", help="also compare the MuJoCo Warp physics with C MuJoCo's")
    parser.add_argument("--warp-batch", type=int, default=32, help="batch size of the warp comparison")
    parser.add_argument("--warp-device", type=str, default="cpu", help="warp device: cpu, cuda or cuda:N")
    parser.add_argument("--torch-step", type=int, nargs="*", metavar="BATCH",
                        help="also time the kernel's evaluation on torch (torch_step) against numba at these batches")
    parser.add_argument("--torch-device", type=str, default="cpu", help="torch device of --torch-step")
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
    print(f"\nraw physics alone, 64 robots, {scaling.pop('cores')} cores over 1 (medians of interleaved rounds): "
          + ", ".join(f"{name} {value:.2f}x" for name, value in scaling.items()))
    if args.scene_batch > 0:
        cost = scene_cost(args.scene_batch, args.vector_steps, args.seed)
        empty = cost["empty floor"]["env_steps_per_s"]
        print(f"\nscenes, vector env of {args.scene_batch}, builtin clips, alternating blocks:\n")
        print("| variant | model nq / sensors | env steps/s | vs empty floor |")
        print("|---|---:|---:|---:|")
        for name, row in cost.items():
            if "env_steps_per_s" in row:
                print(f"| {name} | {row['nq']} / {row['nsensor']} | {row['env_steps_per_s']:.0f} | "
                      f"{row['env_steps_per_s'] / empty:.2f} |")
        print(f"\nreset per sub-environment: {cost['reset, scene change']['reset_us']:.0f} us when the scene changes "
              f"(props resized, mj_setConst), {cost['reset, same scene']['reset_us']:.0f} us when it stays")
    if args.warp:
        warp = warp_physics(args.warp_batch, args.vector_steps, args.seed, args.warp_device)
        print(f"\nphysics alone, {args.warp_batch} robots, {warp['control_steps']} control steps (medians of "
              f"interleaved rounds): C MuJoCo ({warp['c_threads']} threads) {warp['c_steps_per_s']:.0f} env steps/s, "
              f"MuJoCo Warp on {args.warp_device} {warp['warp_steps_per_s']:.0f} env steps/s, warp / C = "
              f"{warp['warp_over_c']:.4f}; largest qpos gap after a round {warp['qpos_gap']:.1e}")
        step = warp_env_step(args.warp_batch, args.vector_steps, args.seed, args.warp_device)
        c_rate = step["rates"]["C MuJoCo"]
        print(f"\nthe whole env step, {args.warp_batch} robots, {step['control_steps']} control steps (medians of "
              "interleaved rounds):\n\n| path | env steps/s | / C MuJoCo |\n|---|---:|---:|")
        for name, rate in step["rates"].items():
            print(f"| {name} | {rate:.0f} | {rate / c_rate:.4f} |")
        print(f"\na partial reset of the device-stepped env, {args.warp_batch} robots, randomized physics (medians "
              "of 5 interleaved rounds):\n\n| worlds reset | on the host, ms | on the device, ms | host / device |"
              "\n|---:|---:|---:|---:|")
        for share in (0.1, 1.0):
            cost = warp_reset_cost(args.warp_batch, share, args.seed, args.warp_device)
            print(f"| {cost['resets']} | {cost['host_ms']:.1f} | {cost['device_ms']:.1f} | "
                  f"{cost['host_over_device']:.2f} |")
    if args.torch_step is not None:
        print(f"\nthe step kernel's evaluation, numba (1 thread) against torch_step on {args.torch_device} "
              "(medians of 5 interleaved rounds):\n")
        print("| envs | numba, ms | torch, ms | torch / numba | largest output gap | envs failed |")
        print("|---:|---:|---:|---:|---:|---:|")
        cost = torch_step_cost(args.torch_step or [8, 256, 1024], args.seed, args.torch_device)
        for row in cost:
            print(f"| {row['batch']} | {row['numba_ms']:.2f} | {row['torch_ms']:.1f} | {row['torch_over_numba']:.1f} | "
                  f"{row['max_gap']:.1e} | {row['terminated']} |")
        if not all(row["ok"] for row in cost):
            print(f"throughput: torch_step differs from the kernel by more than {TORCH_STEP_ATOL:g}", file=sys.stderr)
            raise SystemExit(1)
    if args.csv:
        with open(args.csv, "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=list(rows[-1]))
            writer.writeheader()
            writer.writerows(rows)


if __name__ == "__main__":
    main()
