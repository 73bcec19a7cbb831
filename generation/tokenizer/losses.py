"""The paper's VQ-VAE loss, term by term, on normalized features.

    L = l_r |m - m^|_1 + l_c commit + l_v |dm - dm^|_1 + l_rr |m_0:3 - m^_0:3|_1 + l_p |p - p^|_1

with dm the finite difference along time (m[t+1] - m[t]) and every |.|_1 a *mean* absolute error
over its elements, so the weights do not depend on batch size, clip length or channel count.
All terms use the normalized features, the scale the network predicts; the root rotation and
translation terms thus weigh those channels again in the same units as the rest.

Root position p. The translation channels hold the horizontal step per frame and the height
(features.py), so the root-position term compares positions: the height channel as it is, and
the horizontal path as the running sum over the window of the normalized steps (the sum of
normalized steps differs from the sum of metric steps by a per-channel scale and offset that
cancel in the difference). A bias of e per frame thus costs about e * T / 2, and the term
penalises drift, which the per-frame L1 would leave almost free.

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
from generation.tokenizer.features import HEIGHT, ROOT_ROT, VEL_XY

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
        "root_pos": _root_position_l1(m, m_hat),
    }
    terms["total"] = sum(getattr(weights, name) * terms[name] for name in TERMS)
    return terms


def _velocity_l1(m: torch.Tensor, m_hat: torch.Tensor) -> torch.Tensor:
    if m.shape[1] < 2:  # no finite difference in a one-frame clip
        return m.new_zeros(())
    return ((m[:, 1:] - m[:, :-1]) - (m_hat[:, 1:] - m_hat[:, :-1])).abs().mean()


def _root_position_l1(m: torch.Tensor, m_hat: torch.Tensor) -> torch.Tensor:
    """Mean L1 of the window's root positions: running sums of the horizontal steps, and the height."""
    path = torch.cumsum(m[..., VEL_XY] - m_hat[..., VEL_XY], dim=1).abs()  # (B, T, 2)
    height = (m[..., HEIGHT] - m_hat[..., HEIGHT]).abs()  # (B, T, 1)
    return torch.cat([path, height], dim=-1).mean()
