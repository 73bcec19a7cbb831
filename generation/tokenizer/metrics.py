"""Reconstruction quality of a tokenizer on held-out motions.

For each motion, ``round_trip`` (encode, decode, trim) and compare through the neutral-skeleton SMPL
forward kinematics, in the Z-up world:

- ``mpjpe_mm``: mean per-joint position error over the 22 joints and every frame (global positions,
  so the root trajectory's error is in it);
- ``root_error_mm``: mean pelvis position error; ``root_end_error_mm`` the error at the last frame;
- ``foot_slide_mm``: on the frames where the *original* foot is planted (quality.foot_contacts), the
  mean horizontal step of the reconstructed foot's lowest point per frame; ``foot_slide_ref_mm`` the
  same for the original itself, its floor;
- ``code_share``: the share of the K codes that the motions' tokens use; ``perplexity``: exp of the
  entropy of their token histogram (K when every code is used equally).

Means are over frames of all motions (a long clip counts more), as MPJPE is usually reported.
"""

from __future__ import annotations

import numpy as np
import torch

from generation.data.quality import FOOT_JOINTS, foot_contacts, foot_heights
from generation.smpl.motion import SMPLMotion, forward_kinematics

METRICS = ("mpjpe_mm", "root_error_mm", "root_end_error_mm", "foot_slide_mm", "foot_slide_ref_mm", "code_share",
           "perplexity")


def foot_slide(positions: np.ndarray, contacts: np.ndarray) -> tuple[float, int]:
    """Sum of horizontal per-frame steps (m) of each foot's lowest point over ``contacts`` (T, 2), and their count.

    The step from t to t+1 follows the point that is lowest at t (ankle or toe), as
    quality.foot_skating does: a switch of the lowest point between the two is not a slide.
    """
    idx = np.array(FOOT_JOINTS)
    lowest = np.argmin(foot_heights(positions), axis=-1)[:-1]  # (T-1, 2)
    pts = positions[:, idx, :2]  # (T, 2 feet, 2 points, 2)
    pick = lowest[:, :, None, None]
    now = np.take_along_axis(pts[:-1], pick, axis=2)[:, :, 0]
    after = np.take_along_axis(pts[1:], pick, axis=2)[:, :, 0]
    steps = np.linalg.norm(after - now, axis=-1)  # (T-1, 2)
    planted = contacts[1:] & contacts[:-1]
    return float(steps[planted].sum()), int(planted.sum())


def reconstruction_metrics(model, motions: list[SMPLMotion]) -> dict[str, float]:
    """The metrics above for ``model`` (a MotionVQVAE) over ``motions`` (any lengths, at its fps)."""
    if not motions:
        raise ValueError("reconstruction_metrics needs at least one motion")
    was_training = model.training
    model.eval()
    joint_err = root_err = end_err = slide = slide_ref = 0.0
    frames = contact_frames = 0
    counts = np.zeros(model.config.codebook_size, np.int64)
    try:
        with torch.no_grad():
            for motion in motions:
                motion = motion.to_z_up()
                ids, _ = model.encode_with_length(motion)
                counts += np.bincount(ids, minlength=len(counts))
                recon = model.round_trip(motion)
                ref_pos = forward_kinematics(motion)[0]
                out_pos = forward_kinematics(recon)[0]
                err = np.linalg.norm(out_pos - ref_pos, axis=-1)  # (T, 22)
                joint_err += float(err.sum()) / err.shape[1]
                root_err += float(err[:, 0].sum())
                end_err += float(err[-1, 0])
                frames += len(err)
                contacts = foot_contacts(ref_pos, motion.fps)
                s, n = foot_slide(out_pos, contacts)
                s_ref, _ = foot_slide(ref_pos, contacts)
                slide += s
                slide_ref += s_ref
                contact_frames += n
    finally:
        model.train(was_training)
    probs = counts / max(counts.sum(), 1)
    nz = probs[probs > 0]
    return {
        "mpjpe_mm": 1000.0 * joint_err / frames,
        "root_error_mm": 1000.0 * root_err / frames,
        "root_end_error_mm": 1000.0 * end_err / len(motions),
        "foot_slide_mm": 1000.0 * slide / max(contact_frames, 1),
        "foot_slide_ref_mm": 1000.0 * slide_ref / max(contact_frames, 1),
        "code_share": float((counts > 0).mean()),
        "perplexity": float(np.exp(-(nz * np.log(nz)).sum())),
    }
