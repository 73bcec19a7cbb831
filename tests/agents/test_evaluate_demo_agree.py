"""`zerowbc evaluate` and `zerowbc demo`: the same default policy, and the same success and termination fields."""

from __future__ import annotations

import json

import pytest

from agents import shipped
from agents.cli import build_parser, main

END_FIELDS = ("success", "end_reason", "termination_cause")


def test_evaluate_defaults_to_the_demos_policy(tmp_path, monkeypatch):
    monkeypatch.setattr(shipped, "SHIPPED_POLICY", tmp_path / "absent.pt")
    parser = build_parser()
    assert parser.parse_args(["evaluate"]).policy == parser.parse_args(["demo"]).policy == "feedforward"
    (tmp_path / "policy.pt").write_bytes(b"")
    monkeypatch.setattr(shipped, "SHIPPED_POLICY", tmp_path / "policy.pt")
    parser = build_parser()
    assert parser.parse_args(["evaluate"]).policy == parser.parse_args(["demo"]).policy == str(tmp_path / "policy.pt")


# With the shipped tracker: it stays up through `stand` and falls in `arm_raise` (checkpoints/tracker_cpu/README.md).
SHIPPED_ENDS = {"stand": (True, "clip_end", None), "arm_raise": (False, "terminated", "end_effector_height")}


@pytest.mark.parametrize("clip", list(SHIPPED_ENDS))
def test_demo_and_evaluate_report_the_same_end(tmp_path, clip):
    # Both with their default policy, the same deterministic episode from the clip's first frame.
    assert main(["-q", "demo", "--clip", clip, "--size", "32x48", "--no-inset", "--out", str(tmp_path / "demo")]) == 0
    assert main(["-q", "evaluate", "--clip", clip, "--out", str(tmp_path / "eval")]) == 0
    report = json.loads((tmp_path / "demo" / f"{clip}_metrics.json").read_text())
    row = json.loads((tmp_path / "eval" / "evaluation.json").read_text())["per_clip"][clip]
    assert {k: report[k] for k in END_FIELDS} == {k: row[k] for k in END_FIELDS}
    assert report["episode_length"] == row["steps"]
    if shipped.SHIPPED_POLICY.is_file():
        assert report["policy"] == str(shipped.SHIPPED_POLICY)
        assert tuple(row[k] for k in END_FIELDS) == SHIPPED_ENDS[clip]
