"""`zerowbc export` and the ONNX manifest reader on bad input: one line, exit status 2, nothing written."""

from __future__ import annotations

from pathlib import Path

import pytest

from agents import cli
from agents.export import read_metadata

SHIPPED = Path(__file__).resolve().parents[2] / "checkpoints" / "tracker_cpu" / "policy.pt"


def _export(capsys, *args: str) -> tuple[int, str]:
    try:
        code = cli.main(["--quiet", "export", *args])
    except SystemExit as exit_info:
        code = exit_info.code
    return code, capsys.readouterr().err.strip()


@pytest.mark.parametrize("make, words", [
    (lambda tmp: tmp / "missing.pt", "missing.pt"),
    (lambda tmp: (tmp / "notes.pt").write_text("not a checkpoint") and tmp / "notes.pt", "notes.pt"),
    (lambda tmp: (tmp / "empty.pt").write_bytes(b"") or tmp / "empty.pt", "empty.pt"),
])
def test_bad_policy_files_are_one_line(tmp_path, capsys, make, words):
    out = tmp_path / "out"
    code, err = _export(capsys, "--policy", str(make(tmp_path)), "--out", str(out))
    assert code == 2 and "\n" not in err and words in err and "Traceback" not in err
    assert not (out / "policy.onnx").exists()


def test_out_at_a_file_is_one_line(tmp_path, capsys):
    target = tmp_path / "taken"
    target.write_text("")
    code, err = _export(capsys, "--policy", str(SHIPPED), "--out", str(target))
    assert code == 2 and "\n" not in err and "taken" in err


def test_reading_the_manifest_of_a_file_that_is_not_onnx(tmp_path):
    with pytest.raises(FileNotFoundError, match="no ONNX file"):
        read_metadata(tmp_path / "missing.onnx")
    (tmp_path / "junk.onnx").write_bytes(b"\x00\xff not protobuf \xff" * 10)
    with pytest.raises(ValueError, match="not an ONNX model"):
        read_metadata(tmp_path / "junk.onnx")
