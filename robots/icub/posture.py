"""Nominal standing posture of the iCub (world x forward, z up, y to the robot's left).

This is the ONE place where the world-frame convention is fixed: the iCub root link's x axis
points backward, so the nominal free-flyer orientation is a yaw of pi (quaternion ~(0, 0, 1, 0),
x y z w). Everything else (sole frames, hand, CoM) is expressed in that world frame.

The joint values were computed offline by a weighted least-norm IK on the sanitised model
(robots/icub/urdf.py) with the equality targets of docs/formulation.md section 9:
right/left sole frames flat at (0, -+0.068, 0) m, CoM at (0.040, 0.003, 0.470) m, right-hand
frame ``r_hand`` at (0.207, -0.086, 0.578) m; torso held near upright, knees bent (~0.57 rad),
arms seeded at shoulder (0, 0.35, 0.5) rad, elbow 0.8 rad. At this posture the fixed-base hand
operational-space mass has eigenvalues 0.309, 0.319, 1.440 kg (docs/formulation.md: 0.31, 0.32, 1.44).
"""

from __future__ import annotations

import numpy as np

#: Free-flyer pose [x, y, z (m), qx, qy, qz, qw] of the URDF root (base_link) at the nominal
#: posture: a yaw of pi (world x forward) plus the small tilt the IK found.
NOMINAL_BASE_POSE = np.array(
    [
        1.50145701e-02,
        1.15695419e-03,
        5.79855330e-01,
        -1.83836340e-03,
        1.40861096e-03,
        9.99996952e-01,
        8.55329740e-04,
    ]
)

#: Nominal joint angles (rad) by joint name.
NOMINAL_JOINTS_RAD: dict[str, float] = {
    "l_hip_pitch": 0.282505472,
    "l_hip_roll": 0.001086318,
    "l_hip_yaw": 0.001474346,
    "l_knee": -0.573644295,
    "l_ankle_pitch": -0.287470524,
    "l_ankle_roll": 0.002197146,
    "r_hip_pitch": 0.279993054,
    "r_hip_roll": -0.001537109,
    "r_hip_yaw": -0.001339191,
    "r_knee": -0.567381876,
    "r_ankle_pitch": -0.283697840,
    "r_ankle_roll": -0.001714977,
    "torso_pitch": -0.004656287,
    "torso_roll": 0.002832191,
    "torso_yaw": 0.001755087,
    "l_shoulder_pitch": -0.033446808,
    "l_shoulder_roll": 0.352813670,
    "l_shoulder_yaw": 0.496802879,
    "l_elbow": 0.806206882,
    "l_wrist_prosup": -0.000035831,
    "l_wrist_pitch": -0.000739005,
    "l_wrist_yaw": -0.000502001,
    "neck_pitch": -0.020889424,
    "neck_roll": 0.001642659,
    "neck_yaw": 0.000276007,
    "r_shoulder_pitch": -0.242902732,
    "r_shoulder_roll": 0.266698575,
    "r_shoulder_yaw": 0.513934634,
    "r_elbow": 1.198041632,
    "r_wrist_prosup": 0.000094562,
    "r_wrist_pitch": -0.000969362,
    "r_wrist_yaw": 0.000822859,
}
