"""The SMPL kinematic tree and its neutral mean-shape rest offsets (Y-up body frame, metres).

Facts from the public SMPL description (REFERENCES.md): the joints, their parents, and the
rest offsets (child - parent) of the neutral model with zero betas. Row 0 is the pelvis
position in the model frame; the global rotation acts about it. SMPL has 24 joints; the
66-d pose covers the global orientation and joints 1-21, and the two hand joints (22, 23)
are not posed, so this skeleton keeps the 22 posed joints (HumanML3D's joint set too).
"""

from __future__ import annotations

import numpy as np

JOINT_NAMES: tuple[str, ...] = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2", "left_ankle",
    "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar", "right_collar", "head",
    "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
)
PARENTS = np.array([-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19])
NUM_POSED_JOINTS = 22  # pelvis (global orientation) + 21 body joints
POSE_DIM = 3 * NUM_POSED_JOINTS  # 66

REST_OFFSETS = np.array([
    [-0.0018, -0.2233, 0.0282], [0.0695, -0.0914, -0.0068], [-0.0677, -0.0905, -0.0043],
    [-0.0025, 0.1090, -0.0267], [0.0343, -0.3752, -0.0045], [-0.0383, -0.3826, -0.0089],
    [0.0055, 0.1352, 0.0011], [-0.0136, -0.3980, -0.0437], [0.0158, -0.3984, -0.0423],
    [0.0015, 0.0529, 0.0254], [0.0264, -0.0558, 0.1193], [-0.0254, -0.0481, 0.1233],
    [-0.0028, 0.2139, -0.0429], [0.0788, 0.1217, -0.0341], [-0.0818, 0.1188, -0.0386],
    [0.0052, 0.0650, 0.0513], [0.0910, 0.0305, -0.0089], [-0.0960, 0.0326, -0.0091],
    [0.2596, -0.0128, -0.0275], [-0.2537, -0.0133, -0.0214], [0.2492, 0.0090, -0.0012],
    [-0.2553, 0.0078, -0.0056],
])


def rest_joint_positions() -> np.ndarray:
    """(22, 3) joint positions of the neutral rest pose in the model frame (Y-up)."""
    positions = np.zeros((len(PARENTS), 3))
    positions[0] = REST_OFFSETS[0]
    for joint in range(1, len(PARENTS)):
        positions[joint] = positions[PARENTS[joint]] + REST_OFFSETS[joint]
    return positions


def index(name: str) -> int:
    return JOINT_NAMES.index(name)
