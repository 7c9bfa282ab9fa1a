"""Joint-angle conventions: the one place where clinical angles become robot joint angles.

Robot convention (used everywhere outside this module, radians)
--------------------------------------------------------------
The biped walks towards +x with z up; every hinge turns about the -y axis, so a positive angle is a
counter-clockwise rotation when the robot is seen from its right side (walking to the right of the picture):

* hip   > 0: flexion (thigh swings forward), measured between torso and thigh;
* knee  < 0: flexion (the knee only bends backwards: limits [-1.57, 0.1] rad);
* ankle > 0: dorsiflexion (toes up), 0 = foot at right angles to the shank;
* torso pitch (root hinge) > 0: the torso leans backwards.

With the torso upright the robot's hip angle is the thigh's angle in the lab frame, which is what the
paper's marker pipeline measures (arctan2 of greater trochanter -> femoral epicondyle).

Gait arrays are ``[..., 6]`` in the order of ``GAIT_JOINTS``.

Clinical convention (Vicon Plug-in-Gait, Schwartz 2008 curves; degrees)
----------------------------------------------------------------------
Hip, knee flexion positive, ankle dorsiflexion positive; HipAngles are relative to the pelvis, which sits
about 11 deg anterior, so the thigh's lab-frame angle is HipAngles - PelvisAngles (sagittal components).
"""

from __future__ import annotations

import numpy as np

GAIT_JOINTS = ("right_hip", "right_knee", "right_ankle", "left_hip", "left_knee", "left_ankle")
HIP, KNEE, ANKLE = 0, 1, 2  # index within one leg's triple
RIGHT = slice(0, 3)
LEFT = slice(3, 6)

# robot = sign * clinical, per joint kind (hip, knee, ankle)
CLINICAL_TO_ROBOT_SIGN = np.array([1.0, -1.0, 1.0])


def clinical_to_robot_rad(hip_deg, knee_deg, ankle_deg, pelvis_tilt_deg=0.0) -> np.ndarray:
    """Convert one leg's clinical sagittal angles (degrees) to robot joint angles (radians).

    ``hip_deg`` is relative to the pelvis; ``pelvis_tilt_deg`` (anterior tilt positive, Plug-in-Gait
    PelvisAngles X) is subtracted so that the result is the thigh angle in the lab frame. Pass 0 when the
    hip angle is already measured in the lab frame (the paper's marker-segment pipeline).
    Returns ``[..., 3]`` = (hip, knee, ankle) in radians.
    """
    hip = np.asarray(hip_deg, dtype=np.float64) - np.asarray(pelvis_tilt_deg, dtype=np.float64)
    stacked = np.stack(np.broadcast_arrays(hip, np.asarray(knee_deg, float), np.asarray(ankle_deg, float)), axis=-1)
    return np.deg2rad(stacked) * CLINICAL_TO_ROBOT_SIGN


def robot_to_clinical_deg(q_leg_rad) -> np.ndarray:
    """Inverse of :func:`clinical_to_robot_rad` for lab-frame hip angles: ``[..., 3]`` radians -> degrees."""
    return np.rad2deg(np.asarray(q_leg_rad, dtype=np.float64) * CLINICAL_TO_ROBOT_SIGN)
