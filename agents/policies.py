"""Policies that evaluation and the demo can run: the reference-feedforward baseline and trained checkpoints."""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import numpy as np
import torch

from agents.torchrl.checkpoint_io import load_checkpoint
from agents.torchrl.models import Actor, ActorLayout, DeterministicActor, ModelConfig
from agents.torchrl.train import CHECKPOINT_FORMAT, saved_setting


class Policy(Protocol):
    name: str

    def __call__(self, env, observation: dict[str, np.ndarray]) -> np.ndarray: ...


class FeedforwardPolicy:
    """PD-track the next reference frame's joint angles (the baseline every tracker must beat)."""

    name = "feedforward"

    def __call__(self, env, observation):
        return env.unwrapped.reference_action()


class CheckpointPolicy:
    """The deterministic (mean) action of a trained actor, normalizer included."""

    def __init__(self, path: str | Path) -> None:
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"no policy checkpoint at {path}; train one with `zerowbc train` "
                                    f"or pass --policy feedforward")
        state = load_checkpoint(path, CHECKPOINT_FORMAT)
        self.structure = {group: {name: slice(*bounds) for name, bounds in slices.items()}
                          for group, slices in state["structure"].items()}
        config = state["config"]
        model = ModelConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in config["model"].items()})
        if config["variant"] == "wo_fc":
            model = ModelConfig(**{**model.__dict__, "use_future_encoder": False})
        action_dim = state["actor"]["log_std"].shape[0]
        actor = Actor(ActorLayout.from_structure(self.structure["policy"]), action_dim, model)
        actor.load_state_dict(state["actor"])
        self.module = DeterministicActor(actor).eval()
        self.variant = config["variant"]
        self.clip_negative_rewards = bool(saved_setting(config, "clip_negative_rewards"))
        self.iteration = state["iteration"]
        self.name = f"{path.parent.name or path.stem}@{self.iteration}"

    @torch.no_grad()
    def __call__(self, env, observation):
        obs = torch.as_tensor(observation["policy"], dtype=torch.float32)
        return self.module(obs).numpy()


def load_policy(spec: str) -> Policy:
    """'feedforward' or the path of a checkpoint."""
    return FeedforwardPolicy() if spec == "feedforward" else CheckpointPolicy(spec)
