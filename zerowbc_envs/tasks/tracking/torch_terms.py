"""The declared reward and failure terms on a torch device, batch-first, from their one declaration.

:mod:`rewards` and :mod:`terminations` declare each term once, as a numba function of one
environment's :class:`TermInputs`. Here the same functions run over a batch with ``torch.vmap``
(:func:`zerowbc_envs.utils.torch_translate.torch_version`), on whatever device the inputs are on,
so a term added with one function and one config entry exists on both paths. The batched inputs
are a ``TermInputs`` of tensors with the batch first; ``soft_limits``, ``undesired`` and
``contact_threshold`` are shared by the batch (``SHARED``).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from zerowbc_envs.tasks.tracking import rewards as rew
from zerowbc_envs.tasks.tracking import terminations as term
from zerowbc_envs.tasks.tracking.term_inputs import TermInputs
from zerowbc_envs.utils.torch_translate import as_like, default_dtype, torch_version

SHARED = frozenset({"soft_limits", "undesired", "contact_threshold"})
IN_DIMS = TermInputs(*(None if name in SHARED else 0 for name in TermInputs._fields))


def reward_terms(x: TermInputs, enabled: Sequence[float], sigmas: Sequence[float]) -> torch.Tensor:
    """[B, len(KERNEL_TERMS)]: each enabled term's value (kernel terms through exp(-e / sigma^2)), 0 for the
    disabled ones, as :func:`rewards.evaluate_terms` computes them for one environment."""
    kernel = torch_version(rew.exp_kernel)
    plan = [(torch_version(spec.function), spec.kernel, float(sigma)) if on else None
            for spec, on, sigma in zip(rew.REWARD_TERMS, enabled, sigmas, strict=True)]

    def one(env: TermInputs) -> torch.Tensor:
        like = env.body_pos
        values = []
        for entry in plan:
            if entry is None:
                values.append(torch.zeros((), dtype=like.dtype, device=like.device))
                continue
            function, is_kernel, sigma = entry
            value = as_like(function(env), like)
            values.append(as_like(kernel(value, sigma), like) if is_kernel else value)
        return torch.stack(values)

    with default_dtype(x.body_pos.dtype):
        return torch.vmap(one, in_dims=(IN_DIMS,))(x)


def failures(x: TermInputs, thresholds: Sequence[float]) -> torch.Tensor:
    """[B, KERNEL_FAILURES] booleans: each declared failure's error above its threshold
    (:func:`terminations.evaluate_failures`); an episode fails when any is set."""
    functions = [torch_version(function) for function in term._FUNCTIONS]
    limits = [float(t) for t in thresholds]
    if len(limits) != len(functions):
        raise ValueError(f"{len(limits)} thresholds for {len(functions)} declared failures")

    def one(env: TermInputs) -> torch.Tensor:
        return torch.stack([as_like(f(env), env.body_pos) > limit for f, limit in zip(functions, limits)])

    with default_dtype(x.body_pos.dtype):
        return torch.vmap(one, in_dims=(IN_DIMS,))(x)
