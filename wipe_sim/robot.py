"""The robot model shared by PyBullet, Pinocchio and the trajectory optimizer.

One URDF (``urdf/mobile_iiwa.urdf``) is the single source: a planar base (``base_x``, ``base_y``,
``base_yaw``) carrying a KUKA LBR iiwa 14 arm, a force/torque sensor (``wiper_ft_joint``) and a
30 x 5 cm wiping pad (frame ``wiper``), a camera on a mast and a LiDAR on the base. This module reads
the joint names, limits and the fixed sensor mounts out of that file (``xml.etree``; no ROS, no
physics engine), so nothing here is typed twice; :func:`solve_arm_ik` (Pinocchio, imported on
first use) places the pad for scripted motions.

The 10-D state is ``x = (r_x, r_y, psi, q_1 ... q_7)`` (paper §V) in the order of
:data:`JOINT_NAMES`.
"""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

BASE_JOINT_NAMES: tuple[str, ...] = ("base_x", "base_y", "base_yaw")
ARM_JOINT_NAMES: tuple[str, ...] = tuple(f"arm_joint_{i}" for i in range(1, 8))
JOINT_NAMES: tuple[str, ...] = BASE_JOINT_NAMES + ARM_JOINT_NAMES

BASE_LINK = "base_link"
FLANGE_LINK = "flange"
WIPER_LINK = "wiper"
FT_JOINT = "wiper_ft_joint"
CAMERA_LINK = "camera"
CAMERA_OPTICAL_FRAME = "camera_optical_frame"
LIDAR_LINK = "lidar_link"

# Stowed arm for driving and observing: turned back, forearm level at 1.13 m, the pad hanging face
# down behind the base's right side, clear of the mast and out of the camera's view of the table
# (checked in tests/wipe_sim/test_world.py).
HOME_ARM_Q = np.array([-2.67, 0.26, 0.0, -1.4, 0.0, 1.42, -1.1])
# Arm reaching forward in its plane, the pad face down 0.6 m ahead of the base centre and 0.85 m
# above the floor (10 cm over the table top), wiping direction along base x: the default initial
# guess of solve_arm_ik.
READY_ARM_Q = np.array([0.0, 0.16, 0.0, -1.78, 0.0, 1.20, 0.0])


def urdf_path() -> str:
    """Absolute path of the robot's URDF (primitive geometry only: no package:// meshes)."""
    return str(Path(__file__).resolve().parent / "urdf" / "mobile_iiwa.urdf")


def _load() -> ET.Element:
    return ET.parse(urdf_path()).getroot()


def _origin(elem: ET.Element | None) -> np.ndarray:
    """The 4x4 transform of a URDF ``<origin xyz rpy>`` (rpy = fixed-axis roll, pitch, yaw)."""
    T = np.eye(4)
    if elem is not None:
        T[:3, :3] = Rotation.from_euler("xyz", [float(v) for v in elem.get("rpy", "0 0 0").split()]).as_matrix()
        T[:3, 3] = [float(v) for v in elem.get("xyz", "0 0 0").split()]
    return T


def _joints_by_name(root: ET.Element) -> dict[str, ET.Element]:
    return {j.get("name"): j for j in root.iter("joint")}


def joint_limits() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(q_lower, q_upper, v_max)`` of the 10 joints of :data:`JOINT_NAMES`, from the URDF.

    For ``base_x``/``base_y`` ``v_max`` is the base's top forward speed (m/s), for ``base_yaw`` its
    top yaw rate (rad/s): the bounds of the unicycle inputs ``u^r``, ``u^psi`` of eq. (6).
    """
    joints = _joints_by_name(_load())
    limits = np.array(
        [[float(joints[n].find("limit").get(k)) for k in ("lower", "upper", "velocity")] for n in JOINT_NAMES]
    )
    return limits[:, 0].copy(), limits[:, 1].copy(), limits[:, 2].copy()


def fixed_transform(parent_link: str, child_link: str) -> np.ndarray:
    """4x4 transform ``T_parent_child`` through a chain of fixed joints of the URDF.

    Raises ``ValueError`` when ``child_link`` is not below ``parent_link`` or a joint on the way
    moves (then the transform depends on the configuration: use a kinematics library).
    """
    by_child = {j.find("child").get("link"): j for j in _load().iter("joint")}
    T = np.eye(4)
    link = child_link
    while link != parent_link:
        joint = by_child.get(link)
        if joint is None:
            raise ValueError(f"link {child_link!r} is not a descendant of {parent_link!r}")
        if joint.get("type") != "fixed":
            raise ValueError(f"joint {joint.get('name')!r} between {parent_link!r} and {child_link!r} is not fixed")
        T = _origin(joint.find("origin")) @ T
        link = joint.find("parent").get("link")
    return T


Q_LOWER, Q_UPPER, V_MAX = joint_limits()
T_base_camera_optical = fixed_transform(BASE_LINK, CAMERA_OPTICAL_FRAME)
T_base_lidar = fixed_transform(BASE_LINK, LIDAR_LINK)
T_flange_wiper = fixed_transform(FLANGE_LINK, WIPER_LINK)


def T_world_base(x: float, y: float, yaw: float) -> np.ndarray:
    """4x4 pose of ``base_link`` in the world for base joint values (x, y, yaw)."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("z", yaw).as_matrix()
    T[:3, 3] = (x, y, 0.0)
    return T


def wiper_down_pose(x: float, y: float, z: float, theta: float) -> np.ndarray:
    """4x4 world pose of a ``wiper`` frame face down (z = -world z) at (x, y, z), wiping along theta."""
    c, s = np.cos(theta), np.sin(theta)
    T = np.eye(4)
    T[:3, :3] = [[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]]  # columns: x along theta, z down
    T[:3, 3] = (x, y, z)
    return T


def solve_arm_ik(
    base: tuple[float, float, float], T_world_wiper: np.ndarray, q_arm0=None, iters: int = 200, tol: float = 1e-6
) -> tuple[np.ndarray, float]:
    """Arm angles (7) putting the ``wiper`` frame at ``T_world_wiper`` for a fixed base (x, y, yaw).

    Damped least squares on Pinocchio's frame Jacobian with joint-limit clipping; returns the angles
    and the final pose error (norm of the SE(3) log). A helper for tests, benchmarks and scripted
    motions; the whole-body planner is ``wipe_trajopt``.
    """
    import pinocchio as pin

    model = _pinocchio_model()
    data = model.createData()
    fid = model.getFrameId(WIPER_LINK)
    target = pin.SE3(np.asarray(T_world_wiper)[:3, :3], np.asarray(T_world_wiper)[:3, 3])
    q = np.r_[base, READY_ARM_Q if q_arm0 is None else q_arm0].astype(float)
    err = np.inf
    for _ in range(iters):
        pin.framesForwardKinematics(model, data, q)
        e = pin.log6(data.oMf[fid].actInv(target)).vector  # error in the wiper frame
        err = float(np.linalg.norm(e))
        if err < tol:
            break
        J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL)[:, 3:]
        dq = J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(6), e)
        q[3:] = np.clip(q[3:] + dq, Q_LOWER[3:], Q_UPPER[3:])
    return q[3:], err


@functools.lru_cache(maxsize=1)
def _pinocchio_model():
    import pinocchio as pin

    return pin.buildModelFromUrdf(urdf_path())
