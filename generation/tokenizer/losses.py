"""The paper's VQ-VAE loss, term by term, on normalized features.

    L = l_r |m - m^|_1 + l_c commit + l_v |dm - dm^|_1 + l_rr |m_0:3 - m^_0:3|_1 + l_p |m_66:69 - m^_66:69|_1

with dm the finite difference along time (m[t+1] - m[t]) and every |.|_1 a *mean* absolute error
over its elements, so the weights do not depend on batch size, clip length or channel count.
All terms use the normalized features, the scale the network predicts; the root rotation and
translation terms thus weigh those channels again in the same units as the rest.

Commitment. The paper prints ``l_c ||sg[z_e] - z_q||^2``. With a stop-gradient on z_e that term
only has a gradient through z_q, i.e. it is the codebook loss of a gradient-trained VQ-VAE; with
an EMA codebook z_q is a buffer and the term would train nothing. We therefore implement the
standard commitment loss of EMA VQ-VAEs (van den Oord et al. 2017; T2M-GPT),
``||z_e - sg[z_q]||^2`` (mean squared error over elements), which pulls the encoder towards its
codes; the codebook side is the EMA update. Its value equals the printed expression's.
"""

from __future__ import annotations

import torch

from generation.tokenizer.config import LossWeights
from generation.tokenizer.features import ROOT_ROT, TRANS

TERMS = ("recon", "commit", "vel", "root_rot", "root_pos")


def vq_loss(
    m: torch.Tensor, m_hat: torch.Tensor, z_e: torch.Tensor, z_q: torch.Tensor, weights: LossWeights
) -> dict[str, torch.Tensor]:
    """Each weighted-sum term (unweighted) and ``total``.

    m, m_hat: (B, T, 69) normalized features; z_e, z_q: (B, D, N) encoder output and its codes.
    """
    terms = {
        "recon": (m - m_hat).abs().mean(),
        "commit": (z_e - z_q.detach()).pow(2).mean(),
        "vel": _velocity_l1(m, m_hat),
        "root_rot": (m[..., ROOT_ROT] - m_hat[..., ROOT_ROT]).abs().mean(),
        "root_pos": (m[..., TRANS] - m_hat[..., TRANS]).abs().mean(),
    }
    terms["total"] = sum(getattr(weights, name) * terms[name] for name in TERMS)
    return terms


def _velocity_l1(m: torch.Tensor, m_hat: torch.Tensor) -> torch.Tensor:
    if m.shape[1] < 2:  # no finite difference in a one-frame clip
        return m.new_zeros(())
    return ((m[:, 1:] - m[:, :-1]) - (m_hat[:, 1:] - m_hat[:, :-1])).abs().mean()
