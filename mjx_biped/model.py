"""The biped's MJCF model and the one joint / actuator index map of the project.

Joint order (the authors' order; used for actions, torques, observations ``q`` and ``qdot``):
    0 torso pitch, 1 right hip, 2 right knee, 3 right ankle, 4 left hip, 5 left knee, 6 left ankle.
Sign conventions: see ``mjx_biped.gait.conventions`` (all hinges about -y; hip flexion +, knee flexion -,
ankle dorsiflexion +, torso pitch + = leaning back). The six leg joints, indices 1..6, are the gait order
``GAIT_JOINTS`` of ``mjx_biped.gait.conventions``.
"""

from __future__ import annotations

JOINT_NAMES = ("torso", "right_hip", "right_knee", "right_ankle", "left_hip", "left_knee", "left_ankle")
LEG_JOINTS = slice(1, 7)  # the six gait joints inside a 7-vector
MAX_TORQUE_NM = (500.0, 500.0, 300.0, 150.0, 500.0, 300.0, 150.0)
