"""Asymmetric PPO for the interactive tracker, assembled from TorchRL's parts.

One readable loop (CleanRL style) over TorchRL components: the project's native vector env
as a TorchRL env (:class:`~agents.torchrl.tracking_env.TrackingTorchEnv`: TorchRL resets finished envs), a
``Collector``, ``GAE`` and ``ClipPPOLoss`` whose critic reads the privileged ``critic`` key while
the actor reads ``policy``. Truncations bootstrap (GAE stops only at ``terminated``). The
learning rate adapts to the measured KL; the curriculum sampler is fed the finished episodes
and pushed back to the env every iteration; everything is checkpointed atomically.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import logging
import os
import time
from pathlib import Path

import numpy as np
import torch
from tensordict.nn import TensorDictModule
from torchrl.collectors import Collector
from torchrl.envs import ExplorationType
from torchrl.modules import IndependentNormal, ProbabilisticActor, ValueOperator
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from agents.torchrl import distributed
from agents.torchrl.allocator import keep_freed_memory
from agents.torchrl.checkpoint_io import load_checkpoint, save_checkpoint
from agents.torchrl.models import Actor, ActorLayout, Critic, ModelConfig, PreNormalized
from agents.torchrl.tracking_env import TrackingTorchEnv
from agents.torchrl.train_config import (  # noqa: F401  (re-exported: the trainer's settings live there)
    PRE_FIELD_VALUES,
    SITTING_FIELDS,
    TrainConfig,
    config_changes,
    curriculum_config,
    saved_setting,
)
from zerowbc_envs.curriculum.sampler import CurriculumSampler
from zerowbc_envs.utils.atomic import atomic_write_text
from zerowbc_envs.utils.run_dir import DeferredInterrupt

logger = logging.getLogger(__name__)
CHECKPOINT_NAME = "checkpoint.pt"
POLICY_NAME = "policy.pt"  # the actor alone (no optimizer, critic or history): what evaluation and demos load
POLICY_KEYS = ("format", "iteration", "actor", "config", "structure")
CHECKPOINT_FORMAT = "zerowbc.tracker"
HISTORY_NAME = "history.json"
# What the PPO loss and the KL read of a minibatch.
LOSS_KEYS = ("policy", "critic", "action", "action_log_prob", "loc", "scale", "advantage", "value_target")


class TrainingInterrupted(Exception):
    """Ctrl-C during training: a checkpoint of the last finished iteration was written."""

    def __init__(self, iteration: int, path: Path) -> None:
        super().__init__(f"interrupted at iteration {iteration}; checkpoint written to {path}; continue with --resume")
        self.iteration = iteration
        self.path = path


def probabilistic_actor(module: torch.nn.Module) -> ProbabilisticActor:
    """TorchRL's Gaussian policy over ``module``'s (loc, scale) from the ``policy`` key."""
    return ProbabilisticActor(TensorDictModule(module, in_keys=["policy"], out_keys=["loc", "scale"]),
                              in_keys=["loc", "scale"], distribution_class=IndependentNormal, return_log_prob=True)


def build_modules(structure: dict, action_dim: int, critic_dim: int, config: ModelConfig,
                  device: torch.device | str = "cpu"):
    """TorchRL actor (Gaussian over actions from ``policy``) and critic (value from ``critic``), on ``device``."""
    actor_net = Actor(ActorLayout.from_structure(structure["policy"]), action_dim, config).to(device)
    critic_net = Critic(critic_dim, config).to(device)
    return probabilistic_actor(actor_net), ValueOperator(critic_net, in_keys=["critic"]), actor_net, critic_net


def policy_state(checkpoint: dict) -> dict:
    """The part of a training checkpoint that acting needs (a tenth of its size)."""
    return {k: checkpoint[k] for k in POLICY_KEYS}


def warm_start_state(checkpoint: dict) -> dict:
    """What ``--init-from`` needs to continue from a checkpoint: the models, without optimizer or history."""
    return {k: checkpoint[k] for k in (*POLICY_KEYS, "critic", "learning_rate")}


def gaussian_kl(loc_old: torch.Tensor, scale_old: torch.Tensor, loc: torch.Tensor, scale: torch.Tensor) -> float:
    """Mean KL(old || new) of diagonal Gaussians over a batch (summed over action dimensions)."""
    kl = (torch.log(scale / scale_old) + (scale_old**2 + (loc_old - loc) ** 2) / (2.0 * scale**2) - 0.5).sum(-1)
    return float(kl.mean())


def adapt_learning_rate(lr: float, kl: float, target: float, bounds: tuple[float, float]) -> float:
    """rsl_rl's KL-adaptive schedule."""
    if kl > 2.0 * target:
        lr /= 1.5
    elif kl < 0.5 * target:
        lr *= 1.5
    return float(min(max(lr, bounds[0]), bounds[1]))


class Trainer:
    """Owns the env, the models, the optimizer and the curriculum; ``train()`` runs the iterations."""

    def __init__(self, config: TrainConfig, resume: bool = False) -> None:
        self.config = config
        self.out_dir = Path(config.out_dir)
        keep_freed_memory()  # process-wide: the update's temporaries reuse pages instead of faulting them in
        if config.torch_threads:
            torch.set_num_threads(config.torch_threads)
        self.device = torch.device(config.device)
        if self.device.type == "cuda" and not torch.cuda.is_available():
            raise ValueError(f"device {config.device!r} asked for, but torch sees no GPU")
        self.group = distributed.from_environment(self.device) if config.distributed else distributed.Group()
        env_config = config.env_config()
        if self.group.active:
            # The ranks of one machine share its cores, for physics and for torch alike.
            cores = max(1, (os.cpu_count() or 1) // self.group.local_world_size)
            env_config = dataclasses.replace(env_config, num_threads=cores)
            if not config.torch_threads:
                torch.set_num_threads(cores)
            if self.device.type == "cuda":
                self.device = torch.device("cuda", self.group.local_rank)
        if config.physics == "warp":  # the worlds live where the networks do
            env_config = dataclasses.replace(env_config, backend="warp",
                                             warp_device=str(self.device) if self.device.type == "cuda" else "cpu")
        torch.manual_seed(config.seed)
        self.env = TrackingTorchEnv(config.num_envs, env_config, device=self.device)
        self.native = self.env.native
        # Sub-env i of rank r is seeded seed + r * num_envs + i: the ranks together step the envs of
        # one process with world size x num_envs envs.
        self.env.set_seed(config.seed + self.group.rank * config.num_envs)
        action_dim = self.native.single_action_space.shape[0]
        critic_dim = self.native.single_observation_space["critic"].shape[0]
        self.actor, self.critic, self.actor_net, self.critic_net = build_modules(
            self.native.observation_structure, action_dim, critic_dim, config.model_config(), self.device)
        # The loss reads inputs that _update() has normalized once; same parameters, in the same order.
        # Advantages are standardized per minibatch by the trainer, over all ranks (TorchRL's formula).
        # functional=False: the loss calls the modules as they are (no parameter swap per call; same values).
        loss_actor = PreNormalized(self.actor_net)
        loss_critic = ValueOperator(PreNormalized(self.critic_net), in_keys=["critic"])
        self.loss = ClipPPOLoss(probabilistic_actor(loss_actor), loss_critic, clip_epsilon=config.clip,
                                entropy_coeff=config.entropy, critic_coeff=config.value_coef, loss_critic_type="l2",
                                normalize_advantage=False, functional=False, log_explained_variance=False)
        # No value network: _values() writes the values GAE reads (one critic pass instead of two).
        self.gae = GAE(gamma=config.gamma, lmbda=config.lam, value_network=None, average_gae=False)
        # Fused: one kernel for all 1.26 M parameters, 2.6 ms a step against 7.4 for the default on this CPU.
        self.optimizer = torch.optim.Adam(self.loss.parameters(), lr=config.learning_rate, fused=True)
        self._actor_outputs: list[tuple[torch.Tensor, torch.Tensor]] = []
        loss_actor.register_forward_hook(self._keep_actor_outputs)
        self.learning_rate = config.learning_rate
        # How collection picks actions: sampled (training); DETERMINISTIC takes the mean (tests compare runs).
        self.exploration = ExplorationType.RANDOM
        curriculum = curriculum_config(config.start_level, config.level_iterations, adaptive=config.variant != "wo_as")
        self.sampler = CurriculumSampler.from_clips(self.native.core.clips, curriculum)
        self.iteration = 0
        self.history: list[dict] = []
        self.config_changes: list[dict] = []  # settings changed on resume, with the iteration
        self._writer = None
        if resume:
            self.load(self.out_dir / CHECKPOINT_NAME)
            self.reconcile_companions()
        elif config.init_from:
            self.warm_start(Path(config.init_from))
        for module in (self.actor_net, self.critic_net):
            self.group.broadcast_module(module)
        self.sampler.push_to(self.native)

    @property
    def frames_per_iteration(self) -> int:
        return self.config.num_envs * self.config.steps_per_env

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict:
        return {
            "format": CHECKPOINT_FORMAT, "iteration": self.iteration, "learning_rate": self.learning_rate,
            "actor": self.actor_net.state_dict(), "critic": self.critic_net.state_dict(),
            "optimizer": self.optimizer.state_dict(), "curriculum": self.sampler.state_dict(),
            "config": dataclasses.asdict(self.config), "history": self.history,
            "config_changes": self.config_changes,
            "torch_rng": torch.get_rng_state(),
            "structure": self._structure_bounds(),
        }

    def _structure_bounds(self) -> dict:
        return {k: {n: (s.start, s.stop) for n, s in v.items()} for k, v in self.native.observation_structure.items()}

    def save(self) -> Path:
        """checkpoint.pt, then policy.pt and history.json of the same iteration.

        The checkpoint is the authority and goes first: a kill before the companions are written
        leaves them one checkpoint behind, never ahead (a history ahead of its checkpoint would
        list an iteration that the resume recomputes), and :meth:`reconcile_companions` rewrites
        them from the checkpoint at the next start.
        """
        path = self.out_dir / CHECKPOINT_NAME
        if not self.group.is_main:  # the ranks hold the same state; one writes it
            return path
        state = self.state_dict()
        save_checkpoint(state, path)
        save_checkpoint(policy_state(state), self.out_dir / POLICY_NAME)
        self._write_history()
        return path

    def reconcile_companions(self) -> None:
        """After a resume: make policy.pt and history.json those of the loaded checkpoint."""
        if not self.group.is_main:
            return
        policy = self.out_dir / POLICY_NAME
        try:
            stale = load_checkpoint(policy, CHECKPOINT_FORMAT).get("iteration") != self.iteration
        except (FileNotFoundError, ValueError):
            stale = True
        if stale:
            logger.warning("%s did not match checkpoint iteration %d; rewritten from the checkpoint", policy,
                           self.iteration)
            save_checkpoint(policy_state(self.state_dict()), policy)
        self._write_history()

    def _read_checkpoint(self, path: Path, hint: str) -> dict:
        if not path.is_file():
            raise FileNotFoundError(f"no checkpoint at {path}; {hint}")
        return load_checkpoint(path, CHECKPOINT_FORMAT)

    def _restore_model(self, state: dict) -> None:
        self.actor_net.load_state_dict(state["actor"])
        self.critic_net.load_state_dict(state["critic"])
        if "optimizer" in state:  # a warm-start file may leave it out (Adam then starts afresh)
            self.optimizer.load_state_dict(state["optimizer"])
        self._set_learning_rate(state["learning_rate"])

    def warm_start(self, path: Path) -> None:
        """Model, optimizer and learning rate from ``path``; iteration, history and curriculum start anew.

        ``path`` is a run's ``checkpoint.pt`` or a :func:`warm_start_state` file (no optimizer).
        """
        state = self._read_checkpoint(path, "--init-from must name a checkpoint.pt of an earlier run")
        if "critic" not in state:
            raise ValueError(f"{path} holds no critic (a policy.pt?); warm-start from a checkpoint.pt or a "
                             "warm_start.pt")
        if state["structure"] != self._structure_bounds() or state["config"]["variant"] != self.config.variant:
            raise ValueError(f"{path} was trained on variant {state['config']['variant']!r} with another "
                             f"observation layout; warm-start only from the same variant ({self.config.variant!r})")
        self._restore_model(state)
        for norm in (self.actor_net.norm, self.critic_net.norm):
            norm.reweigh(self.config.init_norm_samples)

    def load(self, path: Path) -> None:
        state = self._read_checkpoint(path, "start without --resume or point --out-dir at a run")
        if "optimizer" not in state or "curriculum" not in state:
            raise ValueError(f"{path} is not a full training checkpoint (no optimizer or curriculum); "
                             "--resume needs a run's checkpoint.pt, --init-from also takes this file")
        self._restore_model(state)
        try:
            self.sampler.load_state_dict(state["curriculum"])
        except ValueError as error:
            raise ValueError(f"{path}: its curriculum does not fit this run's motions ({error}); resume with the "
                             f"run's own --motions, or start a new run from it with --init-from") from None
        self.iteration = state["iteration"]
        self.history = state["history"]
        self.config_changes = state.get("config_changes", [])
        changed = config_changes(state["config"], self.config)
        if changed:
            logger.warning("resuming %s at iteration %d with changed settings %s", path, self.iteration, changed)
            self.config_changes.append({"iteration": self.iteration, "changes": changed})
        torch.set_rng_state(state["torch_rng"])

    # ------------------------------------------------------------------ training
    def train(self, iterations: int | None = None, progress: bool = True) -> list[dict]:
        cfg = self.config
        target = cfg.iterations if iterations is None else self.iteration + iterations
        frames = cfg.num_envs * cfg.steps_per_env
        collector = Collector(self.env, self.actor, frames_per_batch=frames,
                              total_frames=frames * max(target - self.iteration, 0),
                              auto_register_policy_transforms=False, use_buffers=True,
                              exploration_type=self.exploration)
        frames *= self.group.world_size
        bar = None
        interrupt = DeferredInterrupt()
        if progress and self.group.is_main:
            from tqdm import tqdm

            bar = tqdm(total=target, initial=self.iteration, unit="it")
        batches = iter(collector)
        try:
            start = time.perf_counter()
            while True:
                with self.collection_threads():
                    batch = next(batches, None)
                if batch is None:
                    break
                stats = self._update(batch)
                stats.update(self._feed_curriculum())
                self.iteration += 1
                elapsed = time.perf_counter() - start
                stats.update(iteration=self.iteration, env_steps_per_s=frames / elapsed,
                             learning_rate=self.learning_rate)
                start = time.perf_counter()
                self.history.append(stats)
                self._log_scalars(stats)
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(sps=f"{stats['env_steps_per_s']:.0f}", reward=f"{stats['reward']:.3f}",
                                    mpjpe=f"{stats.get('mpjpe', float('nan')):.3f}")
                if self.iteration % cfg.checkpoint_every == 0 or self.iteration >= target:
                    self.save()
                if self.iteration >= target:
                    break
                if self.group.mean(float(interrupt.requested)) > 0:  # any rank interrupted: all stop together
                    raise TrainingInterrupted(self.iteration, self.save())
        finally:
            interrupt.restore()
            collector.shutdown()
            if bar is not None:
                bar.close()
        return self.history

    @contextlib.contextmanager
    def collection_threads(self):
        """torch at ``config.collection_threads`` threads inside, at the update's count again after."""
        update = torch.get_num_threads()
        torch.set_num_threads(self.config.collection_threads or update)
        try:
            yield
        finally:
            torch.set_num_threads(update)

    def _keep_actor_outputs(self, module, inputs, outputs) -> None:
        self._actor_outputs[:] = [tuple(t.detach() for t in outputs)]

    def _values(self, batch) -> None:
        """``state_value`` and ``("next", "state_value")`` of a (envs, time) batch, for GAE.

        Where an episode goes on, the next observation is the following step's observation (same
        tensor, noise included), so its value is that step's: the critic runs on the batch once, plus
        the next observations of the last step and of the steps after which an env was reset.
        """
        values = self.critic(batch.select("critic"))["state_value"]
        next_values = torch.empty_like(values)
        next_values[:, :-1] = values[:, 1:]
        fresh = batch["next", "done"].clone()
        fresh[:, -1] = True
        where = fresh.squeeze(-1).nonzero(as_tuple=True)
        next_values[where] = self.critic_net(batch["next", "critic"][where])
        batch["state_value"] = values
        batch["next", "state_value"] = next_values

    def _update(self, batch) -> dict:
        cfg = self.config
        with torch.no_grad():
            self._values(batch)
            self.gae(batch)
            # GAE has read the next observations; the minibatches copy only what the loss and the KL read,
            # with the observations normalized once.
            flat = batch.reshape(-1).select(*LOSS_KEYS)
            flat["policy"] = self.actor_net.norm(flat["policy"])
            flat["critic"] = self.critic_net.norm(flat["critic"])
        size = flat.shape[0] // cfg.minibatches
        kls, losses = [], []
        for _ in range(cfg.epochs):
            # One gather per epoch; the minibatches are slices of it (a gather per minibatch cost 2 %).
            # index_select, not advanced indexing: 0.15 against 0.5-1.3 ms for the critic's 1536 x 1149.
            shuffled = flat.apply(functools.partial(torch.index_select, dim=0, index=torch.randperm(flat.shape[0])))
            for i in range(cfg.minibatches):
                minibatch = shuffled[i * size:(i + 1) * size]
                minibatch["advantage"] = self.group.standardize(minibatch["advantage"])
                out = self.loss(minibatch)
                # rsl_rl's analytic KL between the behaviour Gaussians and those of the loss's own forward
                # (before this step): read from that forward, not a second one (a seventh of the update).
                kl = self.group.mean(gaussian_kl(minibatch["loc"], minibatch["scale"], *self._actor_outputs.pop()))
                loss = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
                self.optimizer.zero_grad()
                loss.backward()
                self.group.average_gradients(self.loss.parameters())
                torch.nn.utils.clip_grad_norm_(self.loss.parameters(), cfg.max_grad_norm)
                self.optimizer.step()
                kls.append(kl)
                losses.append((out["loss_objective"].item(), out["loss_critic"].item()))
                if cfg.kl_adapt == "minibatch":  # rsl_rl: after every minibatch, on the KL measured before its step
                    self._set_learning_rate(adapt_learning_rate(self.learning_rate, kl, cfg.kl_target, cfg.lr_bounds))
        if cfg.kl_adapt == "update":
            self._set_learning_rate(adapt_learning_rate(self.learning_rate, float(np.mean(kls)), cfg.kl_target,
                                                        cfg.lr_bounds))
        # Normalizers change after the update, so that collection and update of one iteration agree.
        self.actor_net.norm.update_moments(*self.group.moments(batch["policy"]))
        self.critic_net.norm.update_moments(*self.group.moments(batch["critic"]))
        policy_loss, value_loss = np.mean(losses, axis=0)
        return {"reward": float(batch["next", "reward"].mean()), "kl": float(np.mean(kls)),
                "policy_loss": float(policy_loss), "value_loss": float(value_loss),
                "action_std": float(self.actor_net.log_std.detach().exp().mean())}

    def _set_learning_rate(self, lr: float) -> None:
        self.learning_rate = lr
        for group in self.optimizer.param_groups:
            group["lr"] = lr

    def _feed_curriculum(self) -> dict:
        episodes = self.group.gather_episodes(self.native.drain_episodes())
        stats: dict = {}
        if episodes:
            metrics = {k: episodes[k] for k in ("mpjpe", "mpjae", "mpjve", "mpipe", "mpive")}
            self.sampler.update(episodes["clip"], episodes["success"], episodes["start_bin"], **metrics)
            stats.update({k: float(np.mean(v)) for k, v in metrics.items()})
            stats["success_rate"] = float(np.mean(episodes["success"]))
            stats["episode_length"] = float(np.mean(episodes["length"]))
        self.sampler.step()
        self.sampler.push_to(self.native)
        stats.update({k: float(v) for k, v in self.sampler.log_stats().items()
                      if isinstance(v, (int, float, np.number)) and not isinstance(v, bool)})
        stats.update({f"reward_terms/{k}": v for k, v in self.native.drain_reward_terms().items()})
        return stats

    def _log_scalars(self, stats: dict) -> None:
        if self._writer is None and self.config.tensorboard and self.group.is_main:
            from torch.utils.tensorboard import SummaryWriter

            self._writer = SummaryWriter(str(self.out_dir / "tensorboard"), purge_step=self.iteration)
        if self._writer is not None:
            for key, value in stats.items():
                self._writer.add_scalar(key if "/" in key else f"train/{key}", value, self.iteration)

    def _write_history(self) -> None:
        atomic_write_text(self.out_dir / HISTORY_NAME, json.dumps(self.history))

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
        self.env.close()
        self.group.close()
