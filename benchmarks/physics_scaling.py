"""Two-core over one-core speed-up of the G1's raw physics, the env's stepper beside its peers and this
machine's own ceiling (``benchmarks/throughput.py`` prints it; split out as one concept).

    python benchmarks/physics_scaling.py [--num-envs 64] [--steps 100] [--seed 0]
"""

from __future__ import annotations

import dataclasses
import functools
import time

import gymnasium as gym
import mujoco
import numpy as np

import zerowbc_envs  # noqa: F401  (registers the environment)
from zerowbc_envs import TRACKING_ENV_ID


def _ceiling_worker(connection, model, states: np.ndarray, ctrl: np.ndarray, decimation: int) -> None:
    """One process of the ceiling row: its own MjData per robot; steps on request, answers the seconds."""
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    datas = []
    for state, control in zip(states, ctrl):
        data = mujoco.MjData(model)
        mujoco.mj_setState(model, data, state, spec)
        data.ctrl[:] = control
        datas.append(data)
    while (control_steps := connection.recv()) is not None:
        start = time.perf_counter()
        for _ in range(control_steps):
            for data in datas:
                mujoco.mj_step(model, data, decimation)
        connection.send(time.perf_counter() - start)


CEILING_WAYS = {"separate processes": 1, "separate processes, one barrier a round": None}


def _process_ceiling(model, states: np.ndarray, ctrl: np.ndarray, decimation: int, cores: int, per_round: int,
                     rounds: int, timed) -> None:
    """The machine's own two-core figure: the batch split over ``cores`` processes that share nothing,
    against one process with all of it, rounds interleaved. Two ways (:data:`CEILING_WAYS`): the
    processes wait for each other after every control step, as an env's stepper must, or only at the
    end of each round of ``per_round`` control steps."""
    import multiprocessing
    from multiprocessing.connection import wait

    context = multiprocessing.get_context("spawn")
    groups = {1: [np.arange(len(states))], cores: np.array_split(np.arange(len(states)), cores)}
    pools: dict[int, list] = {}

    def dead(worker) -> RuntimeError:
        worker.join(timeout=10)
        return RuntimeError(f"a ceiling worker exited with status {worker.exitcode}")

    def advance(pool, control_steps: int) -> None:
        for parent, worker in pool:
            try:
                parent.send(control_steps)
            except OSError as error:
                raise dead(worker) from error
        for parent, worker in pool:
            # A worker that dies would leave recv() waiting for good: wait on its exit as well.
            if parent not in wait([parent, worker.sentinel]):
                raise dead(worker)
            try:
                parent.recv()
            except (EOFError, OSError) as error:
                raise dead(worker) from error

    def run_round(pool, barrier_every: int | None) -> None:
        if barrier_every is None:
            advance(pool, per_round)
        else:
            for _ in range(per_round // barrier_every):
                advance(pool, barrier_every)

    try:
        for processes, parts in groups.items():
            pools[processes] = []
            for part in parts:
                parent, child = context.Pipe()
                worker = context.Process(target=_ceiling_worker, daemon=True,
                                         args=(child, model, states[part], ctrl[part], decimation))
                worker.start()
                child.close()  # the worker's end lives in the worker only, so its death closes the pipe
                pools[processes].append((parent, worker))
        for name, barrier_every in CEILING_WAYS.items():
            for _ in range(rounds + 1):
                for processes, pool in pools.items():
                    timed(name, processes, run_round, pool, barrier_every)
    finally:
        for pool in pools.values():
            for parent, worker in pool:
                try:
                    parent.send(None)
                except OSError:
                    pass
                worker.join(timeout=10)
                if worker.is_alive():
                    worker.terminate()


def physics_thread_scaling(num_envs: int, steps: int, seed: int, rounds: int = 20) -> dict[str, float]:
    """All-core over one-core speed-up of raw physics on the same batch, five ways, interleaved.

    The env's stepper (one GIL-free compiled call per chunk), the Python loop it replaced, and two
    peers from the same states and controls: ``mujoco.rollout`` (C++ threads, one reused MjData per
    thread, every round from the start states) and ``mujoco.batch.Batch(persistent=True)`` (MuJoCo >=
    4.2; one MjData per simulation, as the env keeps, stepped with ``stage=mjSTAGE_VEL`` as the env
    steps). Each way has one batch per thread count, stepped in turns, so that both see the same
    states at every round: a fallen robot costs more than a standing one, and one batch stepped at
    both thread counts would time them on different states. Each takes ``rounds`` turns of
    ``steps // rounds`` control steps per thread count; the speed-up is the ratio of the medians of
    the per-round times. The last two are the machine's ceiling for any stepper: the batch split over one
    process per core, each with its own MjData, against one process with the whole batch, waiting for
    each other after every control step (as the env's stepper does) or once a round (on a shared virtual
    machine the cores' own speed-up can fall well short of 2).
    """
    from mujoco import rollout

    from zerowbc_envs.tasks.tracking.config import TrackingEnvConfig
    from zerowbc_envs.tasks.tracking.physics import BatchedPhysics

    env = gym.make_vec(TRACKING_ENV_ID, num_envs=num_envs, vectorization_mode="vector_entry_point",
                       config=TrackingEnvConfig(terminations=dataclasses.replace(TrackingEnvConfig().terminations,
                                                                                 enabled=False)))
    base = env.unwrapped
    base.reset(seed=seed)
    source = base.core.physics
    model, decimation, cores = source.base_model, source.decimation, source.num_threads
    ctrl = base.core.ctrl.copy()
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    states = np.empty((num_envs, mujoco.mj_stateSize(model, spec)))
    for i, data in enumerate(source.datas):
        mujoco.mj_getState(model, data, states[i], spec)
    steppers = {(name, threads): BatchedPhysics(model, num_envs, decimation, threads, native=native)
                for name, native in (("env stepper", True), ("python loop", False)) for threads in {1, cores}}
    for physics in steppers.values():
        for i, data in enumerate(source.datas):
            physics.set_state(i, data.qpos, data.qvel, ctrl[i])
    per_round = max(steps // rounds, 1)
    times: dict[tuple[str, int], list[float]] = {}

    def timed(name: str, threads: int, run, *args) -> None:
        start = time.perf_counter()
        run(*args)
        times.setdefault((name, threads), []).append(time.perf_counter() - start)

    def step_rounds(physics) -> None:
        for _ in range(per_round):
            physics.step(ctrl)

    # One way at a time, each phase interleaving its own thread counts. Run in turns, a way slowed the
    # next: the env's stepper measured 1.84x alone, 1.31x in turns with the Python loop, and 1.06-1.15x
    # with mujoco.batch's workers alive as well (its C++ threads keep spinning after a call).
    for way in ("env stepper", "python loop"):
        for _ in range(rounds + 1):  # the first round warms up (compilation, caches)
            for (name, threads), physics in steppers.items():
                if name == way:
                    timed(name, threads, step_rounds, physics)
    for physics in steppers.values():
        physics.close()

    controls = np.repeat(ctrl[:, None, :], decimation * per_round, axis=1)
    runners = {threads: rollout.Rollout(nthread=threads) for threads in {1, cores}}
    scratch = {threads: [mujoco.MjData(model) for _ in range(threads)] for threads in runners}
    for _ in range(rounds + 1):
        for threads, runner in runners.items():
            timed("mujoco.rollout", threads, functools.partial(runner.rollout, nstep=decimation * per_round),
                  [model] * num_envs, scratch[threads], states, controls)
    for runner in runners.values():
        runner.close()
    try:
        from mujoco import batch as mj_batch
    except ImportError:  # MuJoCo before 4.2
        mj_batch = None
    if mj_batch is not None:
        batches = {}
        for threads in {1, cores}:
            b = mj_batch.Batch(model, num_envs, nthread=threads, persistent=True)
            b.qpos[:] = [d.qpos for d in source.datas]
            b.qvel[:] = [d.qvel for d in source.datas]
            b.ctrl[:] = ctrl
            b.forward(stage=mujoco.mjtStage.mjSTAGE_VEL.value)
            batches[threads] = b

        def batch_rounds(b) -> None:
            for _ in range(per_round):
                b.ctrl = ctrl
                b.step(nstep=decimation, stage=mujoco.mjtStage.mjSTAGE_VEL.value)

        for _ in range(rounds + 1):
            for threads, b in batches.items():
                timed("mujoco.batch", threads, batch_rounds, b)
        del batches
    if cores > 1:
        _process_ceiling(model, states, ctrl, decimation, cores, per_round, rounds, timed)
    env.close()
    speedup = {name: float(np.median(times[(name, 1)][1:]) / np.median(times[(name, cores)][1:]))
               for name in ("env stepper", "python loop", "mujoco.rollout", "mujoco.batch", *CEILING_WAYS)
               if (name, 1) in times and (name, cores) in times}
    speedup["cores"] = cores
    return speedup


def main(argv: list[str] | None = None) -> int:
    import argparse

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--num-envs", type=int, default=64)
    parser.add_argument("--steps", type=int, default=100, help="control steps per way and thread count")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.num_envs < 2 or args.steps < 1:
        parser.error("--num-envs must be >= 2 and --steps >= 1")
    scaling = physics_thread_scaling(args.num_envs, args.steps, args.seed)
    print(f"raw physics alone, {args.num_envs} robots, {scaling.pop('cores')} cores over 1 (medians of interleaved "
          "rounds): " + ", ".join(f"{name} {value:.2f}x" for name, value in scaling.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
