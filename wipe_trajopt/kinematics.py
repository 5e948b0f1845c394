"""Forward kinematics by the product of exponentials (paper §V), in CasADi, built from the URDF.

The state is x = (r_x, r_y, psi, q1..q7) (paper eq. 6); the URDF models the planar base as the
joints ``base_x``, ``base_y`` (prismatic) and ``base_yaw`` (revolute), so the whole robot is one
serial chain and one formula covers base and arm:

    T_f(x) = exp([S_1] x_1) ... exp([S_k] x_k) M_f                  (PoE, Lynch & Park eq. 4.14)

with S_i the space-frame screw axis of joint i and M_f the pose of frame f, both at x = 0, and k
the number of chain joints that carry f. S_i and M_f are read from the URDF through Pinocchio (the
columns of the world-frame joint Jacobian at x = 0 are exactly the S_i); nothing is re-typed.
Pinocchio has no CasADi bindings in this environment, hence this module.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache

import casadi as ca
import numpy as np
import pinocchio as pin

from wipe_sim.robot import JOINT_NAMES  # noqa: F401 (the 10-D state's joints, in order: the robot's description)

#: The frame at the centre of the pad's contact surface.
TOOL_FRAME = "wiper"


def _skew(w) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def screw_exp(S: np.ndarray, theta):
    """exp([S] theta) for a unit screw S = (omega, v) (Lynch & Park eq. 3.88); numeric S, symbolic theta.

    Returns (R, p) as CasADi expressions (or numpy arrays for a numeric theta).
    """
    w, v = np.asarray(S[:3], float), np.asarray(S[3:], float)
    if np.linalg.norm(w) < 1e-12:  # prismatic: pure translation along v
        return np.eye(3), v * theta
    W = _skew(w)
    s, c = ca.sin(theta), ca.cos(theta)
    R = np.eye(3) + s * W + (1 - c) * (W @ W)
    p = (np.eye(3) * theta + (1 - c) * W + (theta - s) * (W @ W)) @ v
    return R, p


@dataclass(frozen=True, eq=False)
class Chain:
    """The robot as PoE data: screw axes, home poses of frames, joint limits (all from the URDF)."""

    urdf: str
    joint_names: tuple[str, ...]
    S: np.ndarray  # (n, 6) space-frame screw axes (omega, v) at x = 0
    lower: np.ndarray  # (n,) position limits
    upper: np.ndarray
    velocity: np.ndarray  # (n,) velocity limits
    _model: pin.Model

    @classmethod
    def from_urdf(cls, urdf: str, joint_names=JOINT_NAMES) -> "Chain":
        model = pin.buildModelFromUrdf(str(urdf))
        data = model.createData()
        jids = []
        for name in joint_names:
            if not model.existJointName(name):
                raise ValueError(f"joint {name!r} is not in {urdf}")
            jids.append(model.getJointId(name))
        for a, b in zip(jids, jids[1:]):
            if a not in model.supports[b]:
                raise ValueError(f"joints {joint_names} are not one serial chain in {urdf}")
        q0 = cls._pin_q(model, jids, np.zeros(len(jids)))
        pin.computeJointJacobians(model, data, q0)
        # Pinocchio's WORLD Jacobian column = spatial twist (v, omega) of the joint at q0: the PoE
        # screw axis; reorder to (omega, v).
        S = np.array([np.r_[data.J[3:, model.joints[j].idx_v], data.J[:3, model.joints[j].idx_v]] for j in jids])
        S[np.abs(S) < 1e-10] = 0.0  # round-off of the URDF's rpy; exact zeros keep the SX graph sparse
        lower = np.array([cls._limit(model, j, model.lowerPositionLimit, -np.inf) for j in jids])
        upper = np.array([cls._limit(model, j, model.upperPositionLimit, np.inf) for j in jids])
        vel = np.array([model.velocityLimit[model.joints[j].idx_v] for j in jids])
        return cls(str(urdf), tuple(joint_names), S, lower, upper, vel, model)

    @staticmethod
    def _pin_q(model: pin.Model, jids, x) -> np.ndarray:
        """Pinocchio configuration of the chain values x (continuous joints are (cos, sin) pairs)."""
        q = pin.neutral(model)
        for j, xi in zip(jids, x):
            jm = model.joints[j]
            if jm.nq == 2:
                q[jm.idx_q : jm.idx_q + 2] = np.cos(xi), np.sin(xi)
            else:
                q[jm.idx_q] = xi
        return q

    @staticmethod
    def _limit(model, j, lim, default) -> float:
        jm = model.joints[j]
        return float(lim[jm.idx_q]) if jm.nq == 1 else default

    @cached_property
    def _jids(self) -> list[int]:
        return [self._model.getJointId(n) for n in self.joint_names]

    def pin_q(self, x) -> np.ndarray:
        return self._pin_q(self._model, self._jids, x)

    @lru_cache(maxsize=None)
    def frame_home(self, frame: str) -> tuple[np.ndarray, int]:
        """(M_f, k): the frame's pose at x = 0 and the number of chain joints that move it."""
        model = self._model
        if not model.existFrame(frame):
            raise ValueError(f"frame {frame!r} is not in {self.urdf}")
        fid = model.getFrameId(frame)
        data = model.createData()
        pin.framesForwardKinematics(model, data, self.pin_q(np.zeros(len(self._jids))))
        support = set(model.supports[model.frames[fid].parentJoint])
        carried = [j in support for j in self._jids]
        k = sum(carried)
        if carried != [True] * k + [False] * (len(carried) - k):
            raise ValueError(f"frame {frame!r} is not carried by a prefix of the chain")
        return data.oMf[fid].homogeneous.copy(), k

    def frame_pose_pin(self, frame: str, x) -> np.ndarray:
        """The frame's 4x4 world pose at x by Pinocchio (the reference the PoE is tested against)."""
        data = self._model.createData()
        pin.framesForwardKinematics(self._model, data, self.pin_q(x))
        return data.oMf[self._model.getFrameId(frame)].homogeneous.copy()

    def poe_prefix(self, x) -> list:
        """[T_0, ..., T_n] with T_k = exp([S_1] x_1) ... exp([S_k] x_k) as (R, p); x a CasADi vector."""
        R, p = ca.SX.eye(3), ca.SX.zeros(3)
        out = [(R, p)]
        for i in range(len(self.joint_names)):
            Ri, pi = screw_exp(self.S[i], x[i])
            R, p = R @ Ri, R @ pi + p
            out.append((R, p))
        return out

    def points(self, x, frames_points) -> list:
        """World positions of points given as (frame, local xyz) pairs, by the PoE (CasADi x)."""
        prefix = self.poe_prefix(x)
        out = []
        for frame, local in frames_points:
            M, k = self.frame_home(frame)
            R, p = prefix[k]
            out.append(R @ (M[:3, :3] @ np.asarray(local, float) + M[:3, 3]) + p)
        return out

    def frame_pose(self, x, frame: str):
        """(p_f, R_f) of a frame by the PoE (CasADi x)."""
        M, k = self.frame_home(frame)
        R, p = self.poe_prefix(x)[k]
        return R @ M[:3, 3] + p, R @ M[:3, :3]


def tool_pose_function(chain: Chain, frame: str = TOOL_FRAME) -> ca.Function:
    """CasADi Function x -> (p_e, R_e): the tool frame's world pose (paper §V)."""
    x = ca.SX.sym("x", len(chain.joint_names))
    p, R = chain.frame_pose(x, frame)
    return ca.Function("tool_pose", [x], [p, R], ["x"], ["p_e", "R_e"])


def points_function(chain: Chain, frames_points, name: str = "points") -> ca.Function:
    """CasADi Function x -> P (3, m): world positions of m points fixed to links (sphere centres)."""
    x = ca.SX.sym("x", len(chain.joint_names))
    return ca.Function(name, [x], [ca.horzcat(*chain.points(x, frames_points))], ["x"], ["P"])
