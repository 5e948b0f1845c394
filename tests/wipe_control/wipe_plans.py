"""A whole-body wipe plan from inverse kinematics, for the tests (wipe_trajopt's planner has its own).

The base drives forward at V_BASE for the whole plan; the arm puts the pad 5 cm above the wipe
start, down onto the table top, dwells while the force ramps up, wipes 30 cm along world x at the
paper's 0.15 m/s, dwells and lifts. CONTACT is the window the pad is planned on the table.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from wipe_sim.world import TABLE_POSE

Z_TOP = TABLE_POSE[2]
SEED_ARM = np.array([0.0, 0.6, 0.0, -1.4, 0.0, 1.1, 0.0])  # elbow up, pad in front of the base
R_WIPE = np.diag([1.0, -1.0, -1.0])  # pad z down into the table, pad x along +x: wiping forward along world x
V_BASE = 0.06  # base forward speed during the whole plan (m/s)
WIPE_START = np.array([0.8, 0.0, Z_TOP])
WIPE = np.array([0.3, 0.0, 0.0])
# Pad waypoints (time s, position): 5 cm above the start, down onto the table, dwell while the force
# ramps up, wipe at 0.15 m/s, dwell, lift. Contact window: on the table.
WAYPOINTS = [
    (0.0, [0, 0, 0.05]),
    (1.0, [0, 0, 0]),
    (1.5, [0, 0, 0]),
    (3.5, WIPE),
    (4.0, WIPE),
    (5.0, WIPE + [0, 0, 0.05]),
]
CONTACT = (1.0, 4.0)
WIPE_PHASE = (1.5, 3.5)


def ik_arm(kin, x: np.ndarray, p_target: np.ndarray, iterations: int) -> np.ndarray:
    """Arm joints putting the pad at p_target with orientation R_WIPE, base fixed at x[:3];
    Gauss-Newton with the spare degree of freedom pulled towards SEED_ARM."""
    x = x.copy()
    for _ in range(iterations):
        p, R, J = kin.pose_and_jacobian(x)
        e = np.r_[p_target - p, pin.log3(R_WIPE @ R.T)]
        J_arm = J[:, 3:]
        J_pinv = np.linalg.pinv(J_arm)
        x[3:] += J_pinv @ e + (np.eye(7) - J_pinv @ J_arm) @ (0.05 * (SEED_ARM - x[3:]))
    assert np.linalg.norm(e) < 1e-6, f"IK did not converge: error {np.linalg.norm(e)}"
    return x


def ik_wipe_plan(kin, dt: float = 0.05):
    """(times, states (K, 10)) of the wipe above, the base at x = V_BASE t."""
    t_wp = np.array([w[0] for w in WAYPOINTS])
    p_wp = WIPE_START + np.array([w[1] for w in WAYPOINTS], dtype=float)
    times = np.arange(0.0, t_wp[-1] + 1e-9, dt)
    x = np.r_[0.0, 0.0, 0.0, SEED_ARM]
    states = []
    for k, t in enumerate(times):
        x[0] = V_BASE * t
        x = ik_arm(kin, x, np.array([np.interp(t, t_wp, p_wp[:, i]) for i in range(3)]), 300 if k == 0 else 30)
        states.append(x.copy())
    return times, np.array(states)
