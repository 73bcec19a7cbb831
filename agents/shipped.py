"""Where the tracker committed with the repository lies (checkpoints/tracker_cpu/README.md).

Kept free of heavy imports: the command line asks for it before it knows the command.
"""

from __future__ import annotations

from pathlib import Path

SHIPPED_POLICY = Path(__file__).resolve().parents[1] / "checkpoints" / "tracker_cpu" / "policy.pt"


def default_policy_spec() -> str:
    """The shipped small CPU-budget tracker when this checkout has it, else the feedforward baseline."""
    return str(SHIPPED_POLICY) if SHIPPED_POLICY.is_file() else "feedforward"
