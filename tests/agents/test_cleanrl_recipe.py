"""The README's CleanRL recipe: ActorObservationVector over the native env, NEXT_STEP autoreset.

The loop below is the recipe's (ppo_continuous_action.py's structure, cut to what the env changes):
with next-step autoreset, the step after an episode ends only resets that sub-env (its action is
ignored, its reward 0), so those samples are masked out of the update, and the observation
returned at the end is the episode's last, so a time-out bootstraps from V(last observation).
``VectorObservationWrapper`` (the base of ActorObservationVector) refuses SAME_STEP envs.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import pytest
import torch
from support.tracking import standing_clip, turning_clip
from torch import nn
from torch.distributions import Normal

from zerowbc_envs import TRAINING_ENV_ID
from zerowbc_envs.tasks.tracking.config import TrackingEnvConfig
from zerowbc_envs.wrappers import ActorObservationVector


@dataclass(frozen=True)
class Args:
    num_envs: int = 2
    num_steps: int = 16  # rollout length per update
    updates: int = 3
    epochs: int = 2
    minibatches: int = 2
    learning_rate: float = 3e-4
    gamma: float = 0.99
    lam: float = 0.95
    clip: float = 0.2
    entropy: float = 0.005
    hidden: int = 32


class Agent(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int, hidden: int) -> None:
        super().__init__()
        self.critic = nn.Sequential(nn.Linear(obs_dim, hidden), nn.ELU(), nn.Linear(hidden, 1))
        self.actor_mean = nn.Sequential(nn.Linear(obs_dim, hidden), nn.ELU(), nn.Linear(hidden, act_dim))
        self.actor_logstd = nn.Parameter(torch.zeros(1, act_dim))

    def get_value(self, x: torch.Tensor) -> torch.Tensor:
        return self.critic(x).squeeze(-1)

    def get_action_and_value(self, x: torch.Tensor, action: torch.Tensor | None = None):
        dist = Normal(self.actor_mean(x), self.actor_logstd.expand(x.shape[0], -1).exp())
        action = dist.sample() if action is None else action
        return action, dist.log_prob(action).sum(-1), dist.entropy().sum(-1), self.get_value(x)


def make_envs(args: Args, **kwargs) -> gym.vector.VectorEnv:
    # The native batched env; its default autoreset is NEXT_STEP. The statistics wrapper knows NEXT_STEP too.
    envs = gym.make_vec(TRAINING_ENV_ID, num_envs=args.num_envs, vectorization_mode="vector_entry_point", **kwargs)
    return gym.wrappers.vector.RecordEpisodeStatistics(ActorObservationVector(envs))


def run(args: Args, envs: gym.vector.VectorEnv, seed: int = 0) -> dict:
    """The recipe's loop; returns what the test checks."""
    torch.manual_seed(seed)
    n, steps = args.num_envs, args.num_steps
    agent = Agent(envs.single_observation_space.shape[0], envs.single_action_space.shape[0], args.hidden)
    optimizer = torch.optim.Adam(agent.parameters(), lr=args.learning_rate, eps=1e-5)
    obs = torch.zeros((steps, n, envs.single_observation_space.shape[0]))
    actions = torch.zeros((steps, n, envs.single_action_space.shape[0]))
    logprobs, rewards, values = (torch.zeros((steps, n)) for _ in range(3))
    terminated, dones, valid = (torch.zeros((steps, n), dtype=torch.bool) for _ in range(3))
    seen: dict = {"episodes": [], "motion_episodes": [], "invalid": 0, "losses": [],
                  "initial": [p.detach().clone() for p in agent.parameters()]}

    next_obs = torch.from_numpy(envs.reset(seed=seed)[0])
    autoreset = np.zeros(n, dtype=bool)  # NEXT_STEP: these sub-envs' next step is only their reset
    for _ in range(args.updates):
        for step in range(steps):
            obs[step], valid[step] = next_obs, torch.from_numpy(~autoreset)
            with torch.no_grad():
                action, logprob, _, value = agent.get_action_and_value(next_obs)
            next_obs_np, reward, term, trunc, info = envs.step(action.numpy())
            actions[step], logprobs[step], values[step] = action, logprob, value
            rewards[step] = torch.from_numpy(np.asarray(reward, dtype=np.float32))
            terminated[step], dones[step] = torch.from_numpy(term), torch.from_numpy(term | trunc)
            autoreset = term | trunc
            # Episode statistics arrive in the info of the step where the episode ended (not the reset step).
            if "_episode" in info:
                seen["episodes"] += [(float(info["episode"]["r"][i]), int(info["episode"]["l"][i]))
                                     for i in np.flatnonzero(info["_episode"])]
            ended = info["_motion_episode"]  # the env's own summary: clip, success, MPJPE ... MPIVE
            seen["motion_episodes"] += [int(length) for length in info["motion_episode"]["length"][ended]]
            next_obs = torch.from_numpy(next_obs_np)
        seen["invalid"] += int((~valid).sum())

        # GAE. values[t + 1] after a done step t is V(the episode's last observation): truncations bootstrap
        # from it, failures do not, and the recursion stops at every episode end.
        with torch.no_grad():
            next_value = agent.get_value(next_obs)
        advantages = torch.zeros_like(rewards)
        last = torch.zeros(n)
        for t in reversed(range(steps)):
            following = next_value if t == steps - 1 else values[t + 1]
            delta = rewards[t] + args.gamma * following * (~terminated[t]) - values[t]
            advantages[t] = last = delta + args.gamma * args.lam * (~dones[t]) * last
        returns = advantages + values

        # Update on the valid samples only: a reset step's action did nothing.
        keep = valid.reshape(-1)
        b_obs, b_actions = obs.reshape(-1, obs.shape[-1])[keep], actions.reshape(-1, actions.shape[-1])[keep]
        b_logprobs, b_advantages = logprobs.reshape(-1)[keep], advantages.reshape(-1)[keep]
        b_returns = returns.reshape(-1)[keep]
        size = len(b_obs) // args.minibatches
        for _ in range(args.epochs):
            order = torch.randperm(len(b_obs))
            for start in range(0, size * args.minibatches, size):
                mb = order[start:start + size]
                _, newlogprob, entropy, newvalue = agent.get_action_and_value(b_obs[mb], b_actions[mb])
                ratio = (newlogprob - b_logprobs[mb]).exp()
                adv = (b_advantages[mb] - b_advantages[mb].mean()) / (b_advantages[mb].std() + 1e-8)
                pg_loss = torch.max(-adv * ratio, -adv * ratio.clamp(1 - args.clip, 1 + args.clip)).mean()
                v_loss = 0.5 * ((newvalue - b_returns[mb]) ** 2).mean()
                loss = pg_loss - args.entropy * entropy.mean() + v_loss
                optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), 0.5)
                optimizer.step()
                seen["losses"].append(loss.item())
    seen.update(agent=agent, advantages=advantages, rewards=rewards, values=values, terminated=terminated,
                dones=dones, next_value=next_value, obs=obs, valid=valid)
    return seen


@pytest.fixture(scope="module")
def clips():
    return [turning_clip(), standing_clip()]


def test_recipe_trains_and_reports_episodes(clips):
    args = Args()
    envs = make_envs(args, config=TrackingEnvConfig.for_training(episode_length_s=0.1), motions=clips)
    assert envs.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    seen = run(args, envs)
    envs.close()
    assert all(np.isfinite(seen["losses"])) and len(seen["losses"]) == args.updates * args.epochs * args.minibatches
    assert all(not torch.equal(a, b) for a, b in zip(seen["initial"], seen["agent"].parameters()))
    # 5-step episodes: every episode is 5 real steps, and every end costs one masked reset step.
    assert len(seen["episodes"]) >= 6 and {length for _, length in seen["episodes"]} == {5}
    assert seen["motion_episodes"] == [length for _, length in seen["episodes"]]
    assert seen["invalid"] == len(seen["episodes"]) - int(seen["dones"][-1].sum())


def test_recipe_bootstraps_time_outs_from_the_last_observation(clips):
    args = Args(updates=1)
    envs = make_envs(args, config=TrackingEnvConfig.for_training(episode_length_s=0.1), motions=clips)
    seen = run(args, envs)
    envs.close()
    dones, terminated, values, rewards = seen["dones"], seen["terminated"], seen["values"], seen["rewards"]
    t, i = (int(v) for v in torch.nonzero(dones[:-1] & ~terminated[:-1])[0])  # a time-out inside the rollout
    # The sample after it holds the episode's last observation (NEXT_STEP) and is masked out of the update;
    # its recorded value is the bootstrap, and the advantage stops at the episode end.
    assert seen["valid"][t, i] and not seen["valid"][t + 1, i]
    torch.testing.assert_close(seen["advantages"][t, i], rewards[t, i] + args.gamma * values[t + 1, i] - values[t, i])
