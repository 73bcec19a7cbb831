"""Issue 10, defect 2: a run's curve counts each iteration's env steps with the batch it ran with,
not the final config's, when a resume changed the batch."""

from __future__ import annotations

from agents.torchrl.checkpoint_io import save_checkpoint
from agents.torchrl.curve import batch_size_at, chain_rows
from agents.torchrl.train import CHECKPOINT_FORMAT, CHECKPOINT_NAME


def test_batch_changes_on_resume_are_counted_per_iteration(tmp_path):
    run = tmp_path / "run"
    # 2 iterations at 4 envs x 16 steps, then a resume at 8 envs, then one at 8 envs x 32 steps.
    changes = [{"iteration": 2, "changes": {"num_envs": [4, 8]}},
               {"iteration": 3, "changes": {"steps_per_env": [16, 32]}}]
    history = [{"iteration": i, "reward": 0.1 * i} for i in range(1, 6)]
    save_checkpoint({"format": CHECKPOINT_FORMAT, "iteration": 5, "config": {"num_envs": 8, "steps_per_env": 32},
                     "history": history, "config_changes": changes}, run / CHECKPOINT_NAME)
    assert [batch_size_at(i, {"num_envs": 8, "steps_per_env": 32}, changes) for i in range(1, 6)] == \
        [64, 64, 128, 256, 256]
    rows = chain_rows([run])
    assert [r["env_steps"] for r in rows] == [64, 128, 256, 512, 768]
    assert rows[2]["changed_settings"] and rows[3]["changed_settings"]  # marked where each resume began
