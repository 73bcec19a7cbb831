"""Retargeting human motion (SMPL rotations or joint positions) to the Unitree G1.

- :mod:`generation.retarget.mapping`: the SMPL <-> G1 correspondence, scale factors, task weights,
  frame offsets and :class:`~generation.retarget.mapping.RetargetConfig`;
- :mod:`generation.retarget.ik`: :class:`~generation.retarget.ik.Retargeter` (mink differential IK
  with ground-contact correction) producing :class:`~zerowbc_envs.motion.clip.MotionClip` s;
- :mod:`generation.retarget.report`: quality metrics and their markdown / JSON report;
- :mod:`generation.retarget.cli`: ``python -m generation.retarget.cli INPUT_DIR OUTPUT_DIR``.
"""
