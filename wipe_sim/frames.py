"""The frames of /tf and /tf_static: the robot's URDF links, the table and odometry (pure: numpy, no ROS).

What robot_state_publisher computes from a URDF and joint positions, plus the world frames of
DESIGN.md ("Frames and units"). The tree:

    world ─┬─ table                        static: the scene's table pose (a top corner, z up)
           ├─ odom ── base_link ── ...     odom = world (the sim's odometry is its truth); the base pose
           └─ base_x_link ── base_y_link   the URDF's virtual planar-base links (moving)

Below base_link hangs every other link of the URDF, each in its parent link's frame through its
joint: fixed joints are static (/tf_static), the others move with the joint positions (/tf).
A TF frame has one parent, so base_link hangs from ``odom`` (REP 105) instead of the URDF's
``base_y_link``; its transform is the same product of the base joints.

A transform is ``(t, q)``: the child frame's origin ``t`` (3,) and orientation ``q`` (x, y, z, w)
in the parent frame, as in geometry_msgs/Transform. :func:`lookup` composes them like tf2's
``lookupTransform`` (there is no tf2 on PyPI).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from wipe_sim import robot

WORLD = "world"
ODOM = "odom"
TABLE = "table"

#: An edge of the tree: (parent frame, child frame, t (3,), q (4,) x, y, z, w).
Edge = tuple[str, str, np.ndarray, np.ndarray]

_MOVING_KINDS = ("revolute", "continuous", "prismatic")


# ---- quaternions (x, y, z, w) and transforms (t, q) --------------------------------------------------


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The Hamilton product a ⊗ b (rotation b, then a) of (..., 4) quaternions (x, y, z, w)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    ax, ay, az, aw = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bx, by, bz, bw = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The (..., 3) vectors ``v`` rotated by the unit quaternions ``q`` (..., 4):
    v + 2 w (u × v) + 2 u × (u × v), u the vector part (written out: np.cross is slow on small arrays)."""
    q, v = np.asarray(q, float), np.asarray(v, float)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    vx, vy, vz = v[..., 0], v[..., 1], v[..., 2]
    cx, cy, cz = y * vz - z * vy, z * vx - x * vz, x * vy - y * vx
    return np.stack(
        [
            vx + 2.0 * (w * cx + y * cz - z * cy),
            vy + 2.0 * (w * cy + z * cx - x * cz),
            vz + 2.0 * (w * cz + x * cy - y * cx),
        ],
        axis=-1,
    )


def quat_from_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """The quaternion of URDF's fixed-axis roll, pitch, yaw (R = Rz(yaw) Ry(pitch) Rx(roll))."""
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    return np.array(
        [
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        ]
    )


def compose(a, b) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """T_a ∘ T_b: frame C in frame A from (B in A) ``a`` and (C in B) ``b``, each (t (3), q (4)).

    On plain floats: for the short chains of single transforms here, numpy's per-call cost would
    be most of the time."""
    (tx, ty, tz), (x, y, z, w) = a
    (vx, vy, vz), (bx, by, bz, bw) = b
    cx, cy, cz = y * vz - z * vy, z * vx - x * vz, x * vy - y * vx  # t_a + q_a t_b q_a*, written out
    t = (
        tx + vx + 2.0 * (w * cx + y * cz - z * cy),
        ty + vy + 2.0 * (w * cy + z * cx - x * cz),
        tz + vz + 2.0 * (w * cz + x * cy - y * cx),
    )
    q = (
        w * bx + x * bw + y * bz - z * by,
        w * by - x * bz + y * bw + z * bx,
        w * bz + x * by - y * bx + z * bw,
        w * bw - x * bx - y * by - z * bz,
    )
    return t, q


def invert(a) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The inverse transform: frame A in frame B from (B in A) ``a`` = (t (3), q (4))."""
    t, (x, y, z, w) = a
    q_inv = (-x, -y, -z, w)
    t_inv, _ = compose(((0.0, 0.0, 0.0), q_inv), ([-float(v) for v in t], (0.0, 0.0, 0.0, 1.0)))
    return t_inv, q_inv


def to_matrix(t: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The 4x4 homogeneous matrix of a transform (``q`` unit)."""
    x, y, z, w = q
    T = np.eye(4)
    T[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    T[:3, 3] = t
    return T


# ---- the URDF's joints ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Joint:
    """A URDF joint: the child link's frame in the parent's is origin · motion(q) about/along ``axis``."""

    name: str
    kind: str
    """fixed | revolute | continuous | prismatic."""
    parent: str
    child: str
    t: np.ndarray
    """Origin translation (m), (3,)."""
    q: np.ndarray
    """Origin orientation (x, y, z, w), (4,)."""
    axis: np.ndarray
    """Unit axis in the child frame (the joint frame), (3,)."""


def parse_joints(urdf: str) -> list[Joint]:
    """The joints of a URDF document (its text), in file order; ValueError on kinds TF cannot map."""
    joints = []
    for elem in ET.fromstring(urdf).iter("joint"):
        kind = elem.get("type")
        if kind != "fixed" and kind not in _MOVING_KINDS:
            raise ValueError(f"joint {elem.get('name')!r}: type {kind!r} is not supported (fixed, revolute, prismatic)")
        if elem.find("mimic") is not None:
            raise ValueError(f"joint {elem.get('name')!r}: mimic joints are not supported")
        origin, axis = elem.find("origin"), elem.find("axis")
        xyz = [float(v) for v in (origin.get("xyz", "0 0 0") if origin is not None else "0 0 0").split()]
        rpy = [float(v) for v in (origin.get("rpy", "0 0 0") if origin is not None else "0 0 0").split()]
        a = np.array([float(v) for v in (axis.get("xyz") if axis is not None else "1 0 0").split()])
        joints.append(
            Joint(
                name=elem.get("name"),
                kind=kind,
                parent=elem.find("parent").get("link"),
                child=elem.find("child").get("link"),
                t=np.array(xyz),
                q=quat_from_rpy(*rpy),
                axis=a / np.linalg.norm(a),
            )
        )
    return joints


# ---- the tree -----------------------------------------------------------------------------------------


class FrameTree:
    """The /tf and /tf_static edges of the robot (from its URDF) and the world.

    ``moving_edges`` lists (parent, child) of the moving transforms in the order
    :meth:`moving_transforms` returns them; ``static_edges`` gives the rest.
    """

    def __init__(self, urdf: str, joint_names: Sequence[str] = robot.JOINT_NAMES, base_link: str = robot.BASE_LINK):
        joints = parse_joints(urdf)
        by_child = {j.child: j for j in joints}
        roots = {j.parent for j in joints} - set(by_child)
        if roots != {WORLD}:
            raise ValueError(f"the URDF's root link must be {WORLD!r}, got {sorted(roots)}")
        if base_link not in by_child or by_child[base_link].kind == "fixed":
            raise ValueError(f"link {base_link!r} must be in the URDF, below a moving joint (the base's)")
        names = list(joint_names)
        moving = [j for j in joints if j.kind != "fixed"]
        missing = [j.name for j in moving if j.name not in names]
        if missing:
            raise ValueError(f"moving joints {missing} are not among the joint names {names}")
        self.urdf_links = (WORLD, *by_child)
        self._fixed = [j for j in joints if j.kind == "fixed"]
        # Every moving joint's transform at once, linear in (sin θ/2, cos θ/2) and θ: revolute
        # q = q_origin ⊗ (axis sin θ/2, cos θ/2) = B_s sin θ/2 + B_c cos θ/2, t = t_origin; prismatic
        # q = q_origin, t = t_origin + (R_origin axis) θ. Each joint is the edge parent -> child,
        # except base_link's own: its row holds odom -> base_link, the product of the URDF chain
        # world -> base_link.
        revolute = np.array([j.kind != "prismatic" for j in moving], dtype=bool)
        self._index = np.array([names.index(j.name) for j in moving], dtype=int)
        self._half = 0.5 * revolute
        self._t = np.array([j.t for j in moving]).reshape(-1, 3)
        self._d = np.array([np.zeros(3) if r else quat_rotate(j.q, j.axis) for j, r in zip(moving, revolute)])
        self._Bs = np.array([quat_multiply(j.q, np.r_[j.axis, 0.0]) * r for j, r in zip(moving, revolute)])
        self._Bc = np.array([j.q for j in moving]).reshape(-1, 4)
        self._base_row = next(i for i, j in enumerate(moving) if j.child == base_link)
        chain, link = [], base_link  # (row of a moving joint, or a fixed joint's (t, q)), root first
        while link != WORLD:
            joint = by_child[link]
            chain.insert(0, moving.index(joint) if joint.kind != "fixed" else (joint.t.tolist(), joint.q.tolist()))
            link = joint.parent
        self._chain = chain
        self.moving_edges: tuple[tuple[str, str], ...] = tuple(
            (ODOM, base_link) if j.child == base_link else (j.parent, j.child) for j in moving
        )

    @classmethod
    def from_file(cls, path: str | None = None) -> FrameTree:
        """The tree of the robot's URDF (``robot.urdf_path()`` unless given)."""
        with open(path or robot.urdf_path()) as f:
            return cls(f.read())

    @property
    def frames(self) -> tuple[str, ...]:
        """Every frame of the tree: the URDF's links, ``odom`` and ``table``."""
        return (*self.urdf_links, ODOM, TABLE)

    def static_edges(self, table_pose: Sequence[float]) -> list[Edge]:
        """The static transforms: ``world -> table`` (``table_pose`` = x, y, z_top, yaw), ``world ->
        odom`` (identity) and every fixed joint of the URDF."""
        x, y, z, yaw = (float(v) for v in table_pose)
        return [
            (WORLD, TABLE, np.array([x, y, z]), np.array([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)])),
            (WORLD, ODOM, np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0])),
            *((j.parent, j.child, j.t.copy(), j.q.copy()) for j in self._fixed),
        ]

    def moving_transforms(self, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(t (n, 3), q (n, 4))`` of ``moving_edges`` for the joint ``positions`` (in the order of
        the joint names given at construction)."""
        theta = np.asarray(positions, float)[self._index]
        half = theta * self._half  # θ/2 of revolute joints, 0 for prismatic ones
        q = self._Bs * np.sin(half)[:, None] + self._Bc * np.cos(half)[:, None]
        t = self._t + self._d * theta[:, None]
        T = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)
        for link in self._chain:
            T = compose(T, (t[link].tolist(), q[link].tolist()) if isinstance(link, int) else link)
        t[self._base_row], q[self._base_row] = T
        return t, q

    def edges(self, positions: np.ndarray, table_pose: Sequence[float]) -> list[Edge]:
        """Every edge of the tree, static and moving, for the joint ``positions``."""
        t, q = self.moving_transforms(positions)
        moving = [(parent, child, t[i], q[i]) for i, (parent, child) in enumerate(self.moving_edges)]
        return self.static_edges(table_pose) + moving


def lookup(edges: Sequence[Edge] | Mapping[str, tuple[str, np.ndarray, np.ndarray]], target: str, source: str):
    """``(t, q)`` of frame ``source`` in frame ``target`` (tf2's ``lookupTransform(target, source)``),
    composed through the tree ``edges`` (a list of :data:`Edge`, or {child: (parent, t, q)});
    LookupError when the two are not connected."""
    by_child = edges if isinstance(edges, Mapping) else {child: (parent, t, q) for parent, child, t, q in edges}

    def to_root(frame: str):
        T, seen = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)), {frame}
        while frame in by_child:
            parent, t, q = by_child[frame]
            T, frame = compose((_floats(t), _floats(q)), T), parent
            if frame in seen:
                raise LookupError(f"the frames form a loop through {frame!r}")
            seen.add(frame)
        return frame, T

    root_target, T_root_target = to_root(target)
    root_source, T_root_source = to_root(source)
    if root_target != root_source:
        raise LookupError(
            f"{target!r} (tree of {root_target!r}) and {source!r} (tree of {root_source!r}) are not connected"
        )
    t, q = compose(invert(T_root_target), T_root_source)
    return np.array(t), np.array(q)


def _floats(v) -> list[float]:
    return v.tolist() if isinstance(v, np.ndarray) else [float(x) for x in v]
