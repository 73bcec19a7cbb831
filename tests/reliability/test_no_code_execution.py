"""No file handed to a command runs code: checkpoints, policies, warm starts and motion files
carrying a pickle payload are refused, and the payload's marker file never appears."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest
import torch

from agents import cli
from agents.policies import CheckpointPolicy
from agents.torchrl.checkpoint_io import CheckpointError, load_checkpoint
from agents.torchrl.curve import read_run
from agents.torchrl.train import CHECKPOINT_FORMAT, CHECKPOINT_NAME, POLICY_NAME
from zerowbc_envs.motion.clip import MotionFormatError
from zerowbc_envs.motion.formats import load_motion


class Payload:
    """Unpickling this calls ``Path(marker).touch()``: the marker proves that code ran."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return Path.touch, (self.marker,)


def _evil_checkpoint(path: Path, marker: Path, *, zipfile: bool = True) -> Path:
    state = {"format": CHECKPOINT_FORMAT, "iteration": 0, "actor": {}, "config": {}, "structure": {},
             "payload": Payload(marker)}
    torch.save(state, path, _use_new_zipfile_serialization=zipfile)
    return path


@pytest.fixture
def marker(tmp_path: Path) -> Path:
    return tmp_path / "PWNED"


def test_the_payload_really_runs_under_a_plain_load(tmp_path, marker):
    # The control: without the weights-only loader this file does execute code.
    path = _evil_checkpoint(tmp_path / "evil.pt", marker)
    torch.load(path, weights_only=False)
    assert marker.exists()


@pytest.mark.parametrize("zipfile", [True, False], ids=["zip", "legacy"])
def test_load_checkpoint_refuses_payloads(tmp_path, marker, zipfile):
    path = _evil_checkpoint(tmp_path / "evil.pt", marker, zipfile=zipfile)
    with pytest.raises(CheckpointError, match="refused to load.*pickle payload never runs"):
        load_checkpoint(path)
    with pytest.raises(CheckpointError):
        CheckpointPolicy(path)
    assert not marker.exists()


def test_a_raw_pickle_named_pt_is_refused(tmp_path, marker):
    path = tmp_path / "policy.pt"
    path.write_bytes(pickle.dumps({"format": CHECKPOINT_FORMAT, "x": Payload(marker)}))
    with pytest.raises(CheckpointError):
        load_checkpoint(path)
    assert not marker.exists()


def test_shipped_policy_still_loads():
    shipped = Path(__file__).resolve().parents[2] / "checkpoints" / "tracker_cpu" / POLICY_NAME
    state = load_checkpoint(shipped, CHECKPOINT_FORMAT)
    assert state["iteration"] > 0 and "log_std" in state["actor"]


def test_training_checkpoint_with_numpy_curriculum_round_trips(tmp_path):
    from agents.torchrl.checkpoint_io import save_checkpoint

    state = {"format": CHECKPOINT_FORMAT, "curriculum": {"ema": np.arange(5.0), "ok": np.array([True, False]),
                                                        "count": np.int64(3)}, "rng": torch.get_rng_state()}
    save_checkpoint(state, tmp_path / "c.pt")
    back = load_checkpoint(tmp_path / "c.pt", CHECKPOINT_FORMAT)
    np.testing.assert_array_equal(back["curriculum"]["ema"], state["curriculum"]["ema"])
    assert back["curriculum"]["count"] == 3 and back["curriculum"]["ok"].dtype == bool
    assert not list(tmp_path.glob(".*tmp*")), "no temporary file is left behind"


def test_curve_refuses_payload(tmp_path, marker):
    _evil_checkpoint(tmp_path / CHECKPOINT_NAME, marker)
    with pytest.raises(CheckpointError):
        read_run(tmp_path)
    assert not marker.exists()


@pytest.mark.parametrize("argv", [
    ["demo", "--policy", "{evil}", "--out", "{out}", "--seconds", "0.1"],
    ["evaluate", "--policy", "{evil}", "--out", "{out}", "--clip", "stand"],
    ["export", "--policy", "{evil}", "--out", "{out}"],
    ["train", "--out-dir", "{run}", "--iterations", "1", "--num-envs", "1", "--init-from", "{evil}"],
    ["train", "--out-dir", "{run}", "--iterations", "1", "--num-envs", "1", "--resume"],
], ids=["demo", "evaluate", "export", "init-from", "resume"])
def test_no_command_runs_a_payload(tmp_path, marker, argv, capsys):
    run = tmp_path / "run"
    run.mkdir()
    evil = _evil_checkpoint(tmp_path / "evil.pt", marker)
    _evil_checkpoint(run / CHECKPOINT_NAME, marker)
    args = [a.format(evil=evil, out=tmp_path / "out", run=run) for a in argv]
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["--quiet", *args])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "refused to load" in err and "Traceback" not in err
    assert not marker.exists()


def test_motion_files_never_unpickle(tmp_path, marker):
    npz = tmp_path / "clip.npz"
    np.savez(npz, fps=np.array([50.0]), joint_pos=np.array([Payload(marker)], dtype=object),
             body_pos_w=np.zeros((2, 1, 3)), body_quat_w=np.tile([1.0, 0, 0, 0], (2, 1, 1)))
    gmr = tmp_path / "clip.pkl"
    gmr.write_bytes(pickle.dumps({"fps": 30.0, "root_pos": Payload(marker)}))
    for path in (npz, gmr):
        with pytest.raises(MotionFormatError):
            load_motion(path)
    assert not marker.exists()
