"""Readers (and our own writer) for the human-motion datasets of the paper, into :class:`SMPLMotion`
or :class:`JointMotion`, and frame-rate conversion.

==================  =============================================================================
format              layout
==================  =============================================================================
ZeroWBC SMPL        ``.npz``: ``format`` = "zerowbc-smpl", ``format_version``, ``fps``, ``pose (T,66)``,
                    ``trans (T,3)``, optional ``betas (K,)``, ``text``, ``texts (M,)``, ``up_axis``,
                    ``name``, ``source``, ``gender``
AMASS SMPL+H        ``.npz``: ``poses (N,156)``, ``trans (N,3)``, ``betas``, ``gender``,
                    ``mocap_framerate``
AMASS SMPL-X        ``.npz``: ``root_orient (N,3)``, ``pose_body (N,63)``, ``trans``, ``betas``,
                    ``gender``, ``mocap_frame_rate``; some releases also (or only) ``poses (N,165)``
NymeriaPlus SMPL    ``.npz``: ``betas (N,10)``, ``body_pose (N,69)``, ``global_orient (N,3)``,
                    ``transl (N,3)``, ``timestamps (N,)`` in µs; narrations in ``.csv`` files with
                    ``start_time``, ``end_time`` and text columns ("Describe my atomic actions", ...)
HumanML3D           ``new_joints/<id>.npy (T,22,3)`` at 20 fps; ``texts/<id>.txt`` lines
                    ``caption#word/POS word/POS ...#start#end``; ``train.txt`` / ``test.txt`` id lists
==================  =============================================================================

Pose layouts. Every SMPL family (SMPL 24 joints, SMPL+H 52, SMPL-X 55) starts with the global
orientation and the same 21 body joints, so the first 66 pose numbers are the 22-joint pose this
project uses (hands, jaw and eyes are dropped). Nymeria's ``body_pose`` has no global orientation
(23 joints), so its first 63 numbers are joints 1-21.

Worlds. AMASS is Z-up (``up_axis='z'``). Nymeria's world is *assumed* Z-up (gravity along -z, as in
Project Aria's gravity-aligned world frame); a file may say otherwise with an ``up_axis`` key ('y' or
'z'), and the ``up_axis`` argument of :func:`load_nymeria` overrides both. HumanML3D joints are
converted into the Z-up world, see :func:`humanml3d_to_world`.

Errors are :class:`SMPLFormatError` naming the file, the field (or CSV row and column, or text
line) and the expected layout; a missing file raises :class:`FileNotFoundError`. Arrays are read
without unpickling. Writes go through a temporary file and ``os.replace``.

Modules: one per format (:mod:`.zerowbc`, :mod:`.amass`, :mod:`.nymeria`, :mod:`.humanml3d`),
:mod:`.common` and :mod:`.fields` (checks and io), :mod:`.dispatch` (:func:`load_smpl`) and
:mod:`.resample` (frame rate).
"""

from __future__ import annotations

from generation.smpl.formats.amass import AMASS_POSE_WIDTHS, AMASS_RATE_KEYS, load_amass
from generation.smpl.formats.dispatch import load_smpl
from generation.smpl.formats.fields import GENDERS
from generation.smpl.formats.humanml3d import (
    HUMANML3D_FPS,
    Caption,
    humanml3d_caption_clip,
    humanml3d_to_world,
    iter_humanml3d,
    load_humanml3d,
    load_humanml3d_captions,
    world_to_humanml3d,
)
from generation.smpl.formats.nymeria import (
    FRAME_RATE_REL_TOL,
    MAX_GAP_FRAMES,
    NYMERIA_BODY_POSE_WIDTHS,
    NYMERIA_TEXT_COLUMN,
    STANDARD_FRAME_RATES,
    UNIFORM_TOL_FRAMES,
    US_PER_S,
    TextSegment,
    frame_rate_from_timestamps,
    load_nymeria,
    load_nymeria_narrations,
    nymeria_segments,
)
from generation.smpl.formats.resample import resample_joints, resample_smpl
from generation.smpl.formats.zerowbc import SMPL_FORMAT, SMPL_FORMAT_VERSION, load_smpl_motion, save_smpl_motion

__all__ = [
    "AMASS_POSE_WIDTHS", "AMASS_RATE_KEYS", "Caption", "FRAME_RATE_REL_TOL", "GENDERS", "HUMANML3D_FPS",
    "MAX_GAP_FRAMES", "NYMERIA_BODY_POSE_WIDTHS", "NYMERIA_TEXT_COLUMN", "SMPL_FORMAT", "SMPL_FORMAT_VERSION",
    "STANDARD_FRAME_RATES", "TextSegment", "UNIFORM_TOL_FRAMES", "US_PER_S", "frame_rate_from_timestamps",
    "humanml3d_caption_clip", "humanml3d_to_world", "iter_humanml3d", "load_amass", "load_humanml3d",
    "load_humanml3d_captions", "load_nymeria", "load_nymeria_narrations", "load_smpl", "load_smpl_motion",
    "nymeria_segments", "resample_joints", "resample_smpl", "save_smpl_motion", "world_to_humanml3d",
]
