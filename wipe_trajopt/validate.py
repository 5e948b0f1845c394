"""The checks of /trajopt/plan's inputs, one function per input: each refusal is a ValueError that
names the field and the reason. Pure (numpy): the node calls them on its messages (read by their
attributes: wipe_msgs, sensor_msgs), the planner on the arrays of ``plan_wipe``."""

from __future__ import annotations

import numpy as np

from .kinematics import JOINT_NAMES

#: Start states up to this far (rad) past an arm joint limit are planned from the limit.
START_LIMIT_TOLERANCE = 0.05
#: Default largest distance (m) of a start state's base from the table frame's origin.
WORKSPACE_RADIUS = 10.0
#: Frames an ObstacleArray may be given in (the sim's odom is the world).
WORLD_FRAMES = ("", "world", "odom")


def finite(field: str, values) -> np.ndarray:
    """``values`` as a float array; ValueError naming ``field`` unless all are finite."""
    v = np.asarray(values, float)
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{field} must be finite, got {v.tolist()}")
    return v


def wipe(values, table_size, field: str = "wipe") -> np.ndarray:
    """(x, y, theta, length) in the table frame (m, rad): finite, a positive length, both ends on the table."""
    try:
        v = np.asarray(values, float).ravel()
    except (TypeError, ValueError):
        raise ValueError(f"{field} must be 4 numbers (x, y, theta, length), got {values!r}") from None
    if v.shape != (4,):
        raise ValueError(f"{field} must be 4 numbers (x, y, theta, length), got {v.tolist()}")
    finite(field, v)
    if v[3] <= 0.0:
        raise ValueError(f"{field}.length must be positive, got {v[3]}")
    w, h = table_size
    end = v[:2] + v[3] * np.array([np.cos(v[2]), np.sin(v[2])])
    for name, pt in (("start", v[:2]), ("end", end)):
        if not (-1e-6 <= pt[0] <= w + 1e-6 and -1e-6 <= pt[1] <= h + 1e-6):
            raise ValueError(f"{field} {name} ({pt[0]:.3f}, {pt[1]:.3f}) is off the {w} x {h} m table")
    return v


def wipe_msg(msg, table_size, field: str = "wipe") -> np.ndarray:
    """A wipe_msgs/WipeAction through :func:`wipe`."""
    return wipe((msg.x, msg.y, msg.theta, msg.length), table_size, field)


def start_state(
    values, lower, upper, table_pose, radius: float = WORKSPACE_RADIUS, field: str = "start_state"
) -> np.ndarray:
    """The 10-D state (base x, y (m), yaw, arm joints (rad)) with the arm clipped to [lower, upper]
    (URDF limits, 10-vectors); ValueError unless finite, the base within ``radius`` of the table
    frame's origin and each arm joint within START_LIMIT_TOLERANCE of its limits."""
    x = np.asarray(values, float).ravel()
    if x.shape != (len(JOINT_NAMES),):
        raise ValueError(f"{field} must be {len(JOINT_NAMES)} numbers {list(JOINT_NAMES)}, got {x.tolist()}")
    x = finite(field, x).copy()
    distance = float(np.hypot(x[0] - table_pose[0], x[1] - table_pose[1]))
    if distance > radius:
        raise ValueError(f"{field}'s base is {distance:.3g} m from the table, beyond workspace_radius {radius} m")
    lo, hi = np.asarray(lower, float)[3:], np.asarray(upper, float)[3:]
    out = np.maximum(lo - x[3:], x[3:] - hi)
    bad = np.flatnonzero(out > START_LIMIT_TOLERANCE)
    if len(bad):
        joints = "; ".join(f"{JOINT_NAMES[3 + j]} {x[3 + j]:.3f} not in [{lo[j]:.3f}, {hi[j]:.3f}]" for j in bad)
        raise ValueError(f"{field} is more than {START_LIMIT_TOLERANCE} rad outside the URDF limits: {joints}")
    x[3:] = np.clip(x[3:], lo, hi)
    return x


def joint_state(msg, field: str = "start_state") -> np.ndarray:
    """The 10-D state from a sensor_msgs/JointState naming each of JOINT_NAMES once (any order,
    others ignored), with as many positions (and velocities, efforts: none or as many) as names."""
    names, n = list(msg.name), len(msg.name)
    if len(msg.position) != n:
        raise ValueError(f"{field} has {n} names but {len(msg.position)} positions")
    for part in ("velocity", "effort"):
        if len(getattr(msg, part)) not in (0, n):
            raise ValueError(f"{field}.{part} has {len(getattr(msg, part))} entries for {n} names (0 or {n})")
    empty = [i for i, name in enumerate(names) if not name]
    if empty:
        raise ValueError(f"{field}.name is empty at {empty}")
    twice = sorted({name for name in names if names.count(name) > 1})
    if twice:
        raise ValueError(f"{field}.name names {twice} more than once")
    missing = [name for name in JOINT_NAMES if name not in names]
    if missing:
        raise ValueError(f"{field} lacks joints {missing} (needs {list(JOINT_NAMES)})")
    return finite(f"{field}.position", [msg.position[names.index(name)] for name in JOINT_NAMES])


def box(centre, size, yaw, field: str) -> tuple[np.ndarray, np.ndarray, float]:
    """An obstacle (centre_xyz, size_xyz (m), yaw (rad)) in the world frame: finite, sizes positive."""
    try:
        c, s, yaw = np.asarray(centre, float), np.asarray(size, float), float(yaw)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{field} is not (centre_xyz, size_xyz, yaw): {e}") from None
    if c.shape != (3,) or s.shape != (3,):
        raise ValueError(f"{field} must have a finite 3-D centre and size, got {c.tolist()}, {s.tolist()}")
    finite(f"{field} centre", c)
    finite(f"{field} size", s)
    finite(f"{field} yaw", yaw)
    if np.any(s <= 0.0):
        raise ValueError(f"{field} has a non-positive size {s.tolist()}")
    return c, s, yaw


def obstacle_box(msg, field: str) -> tuple[np.ndarray, np.ndarray, float]:
    """A wipe_msgs/ObstacleBox as (centre, size, yaw): a finite centre, a finite positive size (as
    given, before any margin), a finite orientation of non-zero norm (its yaw kept: boxes stand on the floor)."""
    p, q, s = msg.pose.position, msg.pose.orientation, msg.size
    c = finite(f"{field}.pose.position", (p.x, p.y, p.z))
    x, y, z, w = finite(f"{field}.pose.orientation", (q.x, q.y, q.z, q.w))
    scale = float(np.max(np.abs((x, y, z, w))))  # divided out first: the squares of 1e200 overflow
    if scale < 1e-6:
        raise ValueError(f"{field}.pose.orientation is not a rotation (norm ~0)")
    x, y, z, w = x / scale, y / scale, z / scale, w / scale
    size = finite(f"{field}.size", (s.x, s.y, s.z))
    if np.any(size <= 0.0):
        raise ValueError(f"{field}.size is non-positive on an axis (before any margin): {size.tolist()}")
    yaw = float(np.arctan2(2.0 * (w * z + x * y), w * w + x * x - y * y - z * z))  # of q normalized
    return c, size, yaw


def obstacle_array(msg, margin: float = 0.0, field: str = "obstacles") -> list:
    """A wipe_msgs/ObstacleArray as (centre, size, yaw) boxes, each through :func:`obstacle_box`
    then grown by ``margin`` (m) on each side of its footprint. The box with id ``table`` is left
    out: the table is the known one of ``table_pose`` (a LiDAR fit of it, its legs hidden by the bin
    or a chair, can lie decimetres off and block the robot's own side)."""
    if msg.header.frame_id not in WORLD_FRAMES:
        raise ValueError(f"{field}.header.frame_id must be one of {list(WORLD_FRAMES)}, got {msg.header.frame_id!r}")
    boxes = [(b.id, *obstacle_box(b, f"{field}.boxes[{i}]")) for i, b in enumerate(msg.boxes)]
    grow = np.array([2.0 * margin, 2.0 * margin, 0.0])
    return [(c, s + grow, yaw) for name, c, s, yaw in boxes if name != "table"]


def age(field: str, stamp: float, now: float, max_age: float) -> float:
    """Seconds from ``stamp`` to ``now`` (both s); ValueError when the data is unstamped, older than
    ``max_age`` or stamped more than ``max_age`` ahead of ``now`` (before a clock reset)."""
    if stamp == 0.0:
        raise ValueError(f"{field} is unstamped: its age is unknown")
    a = now - stamp
    if a > max_age:
        raise ValueError(f"{field} is stale: {a:.2f} s old (at most {max_age} s)")
    if a < -max_age:
        raise ValueError(f"{field} is stamped {-a:.2f} s ahead of the clock (at most {max_age} s): before a reset")
    return a
