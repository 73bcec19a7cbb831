"""What every reward and failure term reads: one environment's state, its reference row and the step's constants.

The step kernel builds one ``TermInputs`` per environment and hands it to the declared terms
(:mod:`rewards`, :mod:`terminations`), which are compiled numba functions of it. ``*_b`` fields are
anchor-relative and flattened.
"""

from __future__ import annotations

import warnings
from collections import namedtuple

from numba.core.errors import NumbaExperimentalFeatureWarning

TermInputs = namedtuple("TermInputs", (
    "body_pos", "body_quat", "body_vel", "body_ang_vel", "root_ang_vel_w", "joint_pos", "joint_vel", "ref",
    "body_pos_b", "body_ori_b", "ref_pos_b", "ref_ori_b", "action", "prev_action", "soft_limits",
    "contact_force", "undesired", "contact_threshold", "scratch",
))

# The registries call their terms by unrolling a tuple of compiled functions, which types them as
# first-class functions, a numba feature it calls experimental; the unrolled calls are direct calls.
warnings.filterwarnings("ignore", "First-class function type feature is experimental", NumbaExperimentalFeatureWarning)
