"""EMA vector quantizer with dead-code reset and the straight-through estimator.

The codebook (K, D) is not trained by gradients: each training-mode forward moves code k to the
exponential moving average (decay ``ema_decay``) of the encoder outputs assigned to it,
``c_k = S_k / N_k`` with ``N_k <- d N_k + (1 - d) n_k`` and ``S_k <- d S_k + (1 - d) sum z_e``.
Dead codes are re-drawn from random encoder outputs of the current batch, so the whole codebook
stays in use. Which codes are dead is one of two rules:

- ``dead_after_steps = 0``: EMA usage ``N_k`` (assignments per batch) below ``reset_threshold``
  (1.0, T2M-GPT's rule). T2M-GPT has 8 latents per code per batch; with 1,024 latents over 2,048
  codes (the CPU preset at batch 64) the mean usage is 0.5, so about 1,200 live codes were re-drawn
  at *every* step and the codebook never settled. (A threshold relative to the mean usage, 1/8 of
  it, collapsed the codebook to 3-4 codes for the first 200 steps instead.)
- ``dead_after_steps = n > 0``: codes that no latent was assigned to in the last ``n`` steps. A code
  in use keeps its place however rarely it is picked within the window; what is re-drawn is
  only what the encoder has stopped producing.
The first training forward initializes the codebook from the batch's encoder outputs, so the codes
start at the encoder's scale.
"""

from __future__ import annotations

import torch
from torch import nn


class EMAQuantizer(nn.Module):
    """Nearest-code quantizer of (B, D, N) latents with a (K, D) EMA codebook."""

    def __init__(self, codebook_size: int, code_dim: int, decay: float = 0.99, reset_threshold: float = 1.0,
                 dead_after_steps: int = 0) -> None:
        super().__init__()
        self.codebook_size = codebook_size
        self.code_dim = code_dim
        self.decay = decay
        self.reset_threshold = reset_threshold
        self.dead_after_steps = dead_after_steps
        self.register_buffer("codebook", torch.randn(codebook_size, code_dim))
        self.register_buffer("ema_count", torch.ones(codebook_size))
        self.register_buffer("ema_sum", self.codebook.clone())
        self.register_buffer("initialized", torch.zeros((), dtype=torch.bool))
        if dead_after_steps:  # only this rule has the counter, so tokenizers of the EMA rule keep their tensors
            self.register_buffer("unused_steps", torch.zeros(codebook_size, dtype=torch.long))

    def nearest(self, flat: torch.Tensor) -> torch.Tensor:
        """Ids (M,) of the nearest codes (squared Euclidean) to ``flat`` (M, D)."""
        codebook = self.codebook.to(flat.dtype)
        dist = flat.pow(2).sum(1, keepdim=True) - 2.0 * flat @ codebook.T + codebook.pow(2).sum(1)[None]
        return dist.argmin(dim=1)

    def lookup(self, ids: torch.Tensor) -> torch.Tensor:
        """Code vectors (B, D, N) of ids (B, N)."""
        return self.codebook[ids].permute(0, 2, 1)

    def forward(self, z_e: torch.Tensor) -> dict[str, torch.Tensor]:
        """Quantize z_e (B, D, N).

        Returns ``z_q`` (B, D, N, the codes, no gradient to the codebook), ``z_st`` (B, D, N,
        z_e + sg[z_q - z_e]: the straight-through value the decoder gets, whose gradient flows to
        the encoder unchanged), ``ids`` (B, N) and ``perplexity`` (exp of the code-usage entropy).
        In training mode the codebook is updated *after* the lookup, so ``z_q`` is the code the
        batch was quantized with.
        """
        b, d, n = z_e.shape
        flat = z_e.detach().permute(0, 2, 1).reshape(-1, d).float()
        if self.training and not bool(self.initialized):
            self._init_from(flat)
        ids_flat = self.nearest(flat)
        ids = ids_flat.view(b, n)
        z_q = self.lookup(ids).to(z_e.dtype)
        counts = torch.bincount(ids_flat, minlength=self.codebook_size).float()
        resets = torch.zeros((), dtype=torch.long)
        if self.training:
            self._ema_update(flat, ids_flat, counts)
            resets = torch.as_tensor(len(self._reset_dead(flat, counts)))
        probs = counts / counts.sum().clamp_min(1.0)
        perplexity = torch.exp(-(probs * torch.log(probs.clamp_min(1e-10))).sum())
        z_st = z_e + (z_q - z_e).detach()
        return {"z_q": z_q, "z_st": z_st, "ids": ids, "perplexity": perplexity, "resets": resets}

    @torch.no_grad()
    def _init_from(self, flat: torch.Tensor) -> None:
        picks = flat[torch.randint(len(flat), (self.codebook_size,), device=flat.device)]
        # Small noise keeps codes drawn from the same vector apart, so they can specialize.
        picks = picks + 1e-3 * picks.std().clamp_min(1e-6) * torch.randn_like(picks)
        self.codebook.copy_(picks)
        self.ema_sum.copy_(picks)
        self.ema_count.fill_(1.0)
        self.initialized.fill_(True)

    @torch.no_grad()
    def _ema_update(self, flat: torch.Tensor, ids: torch.Tensor, counts: torch.Tensor) -> None:
        sums = torch.zeros_like(self.ema_sum).index_add_(0, ids, flat)
        self.ema_count.mul_(self.decay).add_(counts, alpha=1.0 - self.decay)
        self.ema_sum.mul_(self.decay).add_(sums, alpha=1.0 - self.decay)
        # Laplace smoothing keeps the division finite for codes that were never used.
        total = self.ema_count.sum()
        eps = 1e-5
        smoothed = (self.ema_count + eps) / (total + self.codebook_size * eps) * total
        self.codebook.copy_(self.ema_sum / smoothed[:, None])

    @torch.no_grad()
    def _reset_dead(self, flat: torch.Tensor, counts: torch.Tensor) -> torch.Tensor:
        """Re-draw the dead codes (module docstring) from random rows of ``flat``; returns their ids."""
        if self.dead_after_steps:
            self.unused_steps.add_(1).masked_fill_(counts > 0, 0)
            dead = torch.nonzero(self.unused_steps >= self.dead_after_steps).flatten()
        else:
            dead = torch.nonzero(self.ema_count < self.reset_threshold).flatten()
        if len(dead):
            picks = flat[torch.randint(len(flat), (len(dead),), device=flat.device)]
            self.codebook[dead] = picks
            self.ema_sum[dead] = picks
            self.ema_count[dead] = 1.0
            if self.dead_after_steps:
                self.unused_steps[dead] = 0
        return dead
