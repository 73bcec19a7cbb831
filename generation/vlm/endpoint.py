"""An end-point loss through the frozen VQ-VAE decoder (beyond the paper).

The motion codes are relative steps (generation/tokenizer/features.py: the root's horizontal change
per frame), so the token loss never ties their sum to a place: a sequence that is right token for
token but one that turns the wrong way costs the same as any other wrong token. This loss decodes
what the model predicts and compares where the pelvis ends with where the true codes end it.

Per training row, at each teacher-forced motion position the model's distribution over the K codes
(softmax of the motion-code logits) gives the expected code vector, ``p @ codebook``; the VQ-VAE
decoder turns that sequence into features, and the sum of their horizontal steps (frames 1..T-1, as
``features_to_motion`` integrates them) is the predicted end displacement. The true codes go through
the same decoder: a prediction that puts all its mass on them has zero loss. The loss is the squared
distance (m^2) between the two, averaged over rows. The VQ-VAE is frozen; only the LM gets gradient.
"""

from __future__ import annotations

import torch

from generation.tokenizer.features import VEL_XY
from generation.tokenizer.model import MotionVQVAE
from generation.vlm.vocab import MotionVocab


def end_displacement(vqvae: MotionVQVAE, code_vectors: torch.Tensor) -> torch.Tensor:
    """Root end displacement (2,) in metres of one sequence of code vectors (N, D), through the decoder."""
    features = vqvae.denormalize(vqvae.decoder(code_vectors.T[None]).permute(0, 2, 1))[0]  # (4N, 69)
    return features[1:, VEL_XY].sum(0)


def endpoint_loss(logits: torch.Tensor, labels: torch.Tensor, vocab: MotionVocab,
                  vqvae: MotionVQVAE) -> torch.Tensor:
    """Mean over rows of the squared end-point error (m^2) of the teacher-forced soft codes.

    ``logits`` (B, L, V) and ``labels`` (B, L) are a causal LM's: position p's logits predict label p+1.
    Rows without motion codes among their labels are left out; with none at all the loss is 0 (with a graph).
    """
    predicted = logits[:, :-1]
    target = labels[:, 1:]
    is_code = (target >= vocab.first_code_id) & (target < vocab.stop_id)
    codebook = vqvae.quantizer.codebook.float()  # FP32 whatever the LM's autocast dtype
    errors = []
    for row in range(len(target)):
        at = is_code[row].nonzero().squeeze(1)
        if not len(at):
            continue
        probs = torch.softmax(predicted[row, at, vocab.first_code_id:vocab.stop_id].float(), dim=-1)
        soft_end = end_displacement(vqvae, probs @ codebook)
        with torch.no_grad():
            true_end = end_displacement(vqvae, codebook[target[row, at] - vocab.first_code_id])
        errors.append(((soft_end - true_end) ** 2).sum())
    if not errors:
        return logits.sum() * 0.0
    return torch.stack(errors).mean()
