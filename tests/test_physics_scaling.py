"""benchmarks/physics_scaling.py's separate-processes ceiling: every round is timed, and a dead worker is an error."""

from __future__ import annotations

import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
MODEL = mujoco.MjModel.from_xml_string(
    "<mujoco><worldbody><body><freejoint/><geom size='0.1'/></body></worldbody></mujoco>")


@pytest.fixture
def scaling(load_benchmark, monkeypatch):
    monkeypatch.syspath_prepend(str(BENCHMARKS))  # spawned workers import the module by its name
    return load_benchmark("physics_scaling")


def _states(count: int) -> np.ndarray:
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    data = mujoco.MjData(MODEL)
    state = np.empty(mujoco.mj_stateSize(MODEL, spec))
    mujoco.mj_getState(MODEL, data, state, spec)
    return np.tile(state, (count, 1))


def test_every_round_of_both_process_counts_is_timed(scaling):
    times = {}

    def timed(name, processes, run, *args):
        run(*args)
        times.setdefault((name, processes), []).append(1.0)

    scaling._process_ceiling(MODEL, _states(4), np.zeros((4, 0)), 2, 2, per_round=3, rounds=2, timed=timed)
    assert times == {(name, processes): [1.0] * 3 for name in scaling.CEILING_WAYS for processes in (1, 2)}


def test_a_worker_that_dies_is_an_error_not_a_hang(scaling):
    bad = np.zeros((4, 3))  # not a state of MODEL: mj_setState fails in every worker, which exits
    with pytest.raises(RuntimeError, match="ceiling worker exited"):
        scaling._process_ceiling(MODEL, bad, np.zeros((4, 0)), 2, 2, per_round=1, rounds=1,
                                    timed=lambda name, processes, run, *args: run(*args))
    assert sys.modules["physics_scaling"] is scaling
