"""When the KL-adaptive learning rate adapts: after every minibatch (rsl_rl) or once per iteration."""

from __future__ import annotations

import pytest

from agents.torchrl.train import TrainConfig, Trainer, adapt_learning_rate

SMALL = dict(num_envs=4, steps_per_env=8, epochs=2, minibatches=2, tensorboard=False, checkpoint_every=100)


def test_update_mode_adapts_once_on_the_iterations_mean_kl(tmp_path):
    # A KL target far below what one update reaches: the rate must fall, by exactly one factor per iteration.
    config = TrainConfig(**SMALL, out_dir=str(tmp_path), kl_adapt="update", kl_target=1e-7, learning_rate=1e-3)
    trainer = Trainer(config)
    trainer.train(2, progress=False)
    trainer.close()
    lr = config.learning_rate
    for stats in trainer.history:
        lr = adapt_learning_rate(lr, stats["kl"], config.kl_target, config.lr_bounds)
        assert stats["learning_rate"] == pytest.approx(lr, rel=1e-12)
    assert trainer.learning_rate == pytest.approx(1e-3 / 1.5**2)


def test_minibatch_mode_adapts_after_every_minibatch(tmp_path):
    config = TrainConfig(**SMALL, out_dir=str(tmp_path), kl_target=1e-7, learning_rate=1e-3)
    trainer = Trainer(config)
    trainer.train(1, progress=False)
    trainer.close()
    # The first minibatch's KL is 0 (the policy has not moved): the rate rises once, then falls 3 times.
    assert trainer.learning_rate == pytest.approx(1e-3 * 1.5 / 1.5**3)


def test_an_unknown_mode_is_refused():
    with pytest.raises(ValueError, match="kl_adapt must be 'minibatch' or 'update'"):
        TrainConfig(kl_adapt="epoch")
