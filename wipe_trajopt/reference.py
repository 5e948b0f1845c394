"""From a WipeAction to the pose reference (p_ref_t, R_ref_t) of the OCP and a base plan (§VI).

The tool goes: current pose -> above the wipe start -> down onto the table -> along the wipe at
v = 0.15 m/s (paper §IV-B: w_t = p_i + t v (cos theta, sin theta)) -> up -> back. "Back" is the
tool's pose in the carry posture relative to the base (the planner's ``CARRY_ARM_Q``), with the
base where the wipe left it: driving the base back to where it came from is not part of a wipe.
On the table the pad lies flat (wiper z along -z_table) with its x axis turned to the wipe
direction theta.

The base must drive around the table to reach a wipe (a 0.8 m arm cannot reach across a 1 m
table), so the reference also needs a base plan: a placement beside the table from which the arm
reaches both ends of the wipe (``place_base``) and a collision-free route to it around the
table and chairs (``base_route``, shortest path on the visibility graph of the obstacles inflated
by the base's radius, networkx). While driving, the tool reference rides with the base, so the
OCP's pose cost (7) itself pulls the base along the route; the route is also the initial guess.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import networkx as nx
import numpy as np
from scipy.spatial.transform import Rotation, Slerp


@dataclass(frozen=True)
class ReferenceParams:
    v: float = 0.15
    """Wiping speed (m/s), paper §VI."""
    hover: float = 0.05
    """Height above the table of the approach and retreat poses (m)."""
    v_vertical: float = 0.03
    """Speed of the descent and lift (m/s): the pad lands at this speed; with ~0.1 s of sensing
    latency in the graph, 3 cm/s overshoots the 10 N by a few newtons (8 cm/s passed 25 N)."""
    t_transit: tuple[float, float] = (2.0, 1.0)
    """The transit lasts max(route, first) + second (s): the base's route to its goal, then time
    for the arm to reach above the wipe's start."""
    base_speed_fraction: float = 0.6
    """Planned base speeds as a fraction of the URDF's limits."""
    drive_speed_fraction: float = 0.9
    """... on a route driven before the OCP's plan (``planner.DRIVE_FIRST``)."""
    drive_backwards: bool = True
    """That route may be driven backwards where that is quicker (False: a base without rear sensing)."""
    clearance: float = 0.02
    """Gap kept between the base's spheres and an obstacle when placing and routing it (m)."""
    reach_fraction: float = 0.95
    """Largest shoulder-wrist distance used, as a fraction of the stretched arm."""
    table_clearance: float = 0.012
    """Least gap between the table and the arm's spheres at either wipe end, the arm as two links
    in the vertical plane through shoulder and wrist, elbow up (m; docs/decisions.md)."""
    reach_weight: float = 10.0
    """Seconds of driving worth a reach of the whole stretched arm, when choosing the base pose."""
    shift: float = 0.15
    """Sideways shift of the extra candidate base poses along a table side (m): candidates at
    +-shift, and +-2 shift where those fail (room beside a chair)."""
    arm_clearance: float = 0.08
    """The straight line from the shoulder to each wipe end, 5 cm above the pad's target, keeps
    this far from every box but the table (m): an arm that must swing around a chair's box to
    reach the wipe mostly fails the OCP."""
    n_routed: int = 6
    """Candidate base poses routed around the obstacles (best straight-line score first)."""
    t_retract: float = 2.5
    """Duration of the return to the starting tool posture (s)."""
    K: int = 28
    """Euler steps of the whole plan (the OCP's K), shared out in proportion to the phases' durations."""
    min_knots: tuple[int, int, int, int, int] = (5, 2, 3, 2, 3)
    """Fewest Euler steps of transit, descent, wipe, lift, retract."""
    pad_half_width: float = 0.15
    """Half the pad's width across the wipe (m; the URDF's wiper box is 0.30 m wide): the pad's
    path is moved sideways so that its width stays on the table (:func:`onto_table`)."""
    pad_half_length: float = 0.025
    """Half the pad's length along the wipe (m; the wiper box is 0.05 m long): the pad lands with
    its whole footprint on the table (:func:`onto_table`)."""
    pad_clearance: float = 0.005
    """Least gap between the pad's spheres along the wipe and every box but the table (m): the
    wipe is moved off a chair's box by that much (:func:`clear_of_boxes`)."""


@dataclass(frozen=True)
class Boxes:
    """Oriented floor boxes in the world: centres (n, 3), sizes (n, 3), yaws (n,)."""

    c: np.ndarray
    size: np.ndarray
    yaw: np.ndarray

    @classmethod
    def of(cls, boxes) -> "Boxes":
        boxes = list(boxes)
        if not boxes:
            return cls(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))
        return cls(*(np.array([np.asarray(b[i], float) for b in boxes]) for i in range(3)))

    def __len__(self) -> int:
        return len(self.yaw)

    def rot(self, i) -> np.ndarray:
        return rotz(self.yaw[i])

    def signed_distance(self, P: np.ndarray) -> np.ndarray:
        """Exact signed distance of points P (..., 3) to each box: (..., n)."""
        out = []
        for i in range(len(self)):
            q = np.abs((P - self.c[i]) @ self.rot(i)) - 0.5 * self.size[i]
            out.append(np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0))
        return np.stack(out, axis=-1) if out else np.zeros(P.shape[:-1] + (0,))


@dataclass(frozen=True)
class Reference:
    """Knot times t_k (K+1), tool reference at knots 1..K, phase weights, base guess (K+1, 3)."""

    times: np.ndarray
    p_ref: np.ndarray  # (K, 3)
    R_ref: np.ndarray  # (K, 3, 3)
    contact: np.ndarray  # (K,) bool: knot k+1 is in the contact phase
    contact_window: tuple[float, float]
    base: np.ndarray  # (K+1, 3) base guess (x, y, yaw)
    phase: np.ndarray  # (K+1,) phase index 0..4 of each knot (0 for the start)


def rotz(a) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def T_world_table(table_pose) -> np.ndarray:
    x, y, z, yaw = table_pose
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = rotz(yaw), (x, y, z)
    return T


def wipe_poses(wipe, table_pose):
    """World start/end points of the wipe and the pad orientation on the table (x along theta)."""
    x, y, theta, length = wipe
    T = T_world_table(table_pose)
    start = T @ np.array([x, y, 0.0, 1.0])
    end = T @ np.array([x + length * np.cos(theta), y + length * np.sin(theta), 0.0, 1.0])
    # Pad flat on the table: z_wiper = -z_table, x_wiper along the wipe, y = z × x.
    R = T[:3, :3] @ rotz(theta) @ np.diag([1.0, -1.0, -1.0])
    return start[:3], end[:3], R


def onto_table(wipe, table_size, half_width: float, half_length: float = 0.0):
    """The wipe translated by the least amount that puts the pad's width (``half_width`` to either
    side of its path, at both ends) and, where it lands, its length (``half_length`` behind the
    start) on the table (on an axis where none fits, centred), and shortened by what that moved its
    end farther along its direction (the shield's bound holds). A path along an edge had half the
    pad over it: pressed on a line, the force peaked at 40-56 N in-process."""
    x, y, theta, length = (float(v) for v in wipe)
    d = np.array([np.cos(theta), np.sin(theta)])
    n = half_width * np.array([-d[1], d[0]])
    start = np.array([x, y])
    ends = np.array([start - half_length * d, start + length * d])
    corners = np.vstack([ends + n, ends - n])  # (4, 2)
    lo, hi = -corners.min(axis=0), np.asarray(table_size, float) - corners.max(axis=0)
    shift = np.where(lo <= hi, np.clip(0.0, lo, hi), 0.5 * (lo + hi))
    ahead = float(shift @ d)  # the end never goes farther along
    return (x + shift[0], y + shift[1], theta, max(length - max(ahead, 0.0), 0.0))


def clear_of_boxes(wipe, table_pose, table_size, boxes: Boxes, geo: BaseGeometry, params: ReferenceParams):
    """The wipe on the table (:func:`onto_table`), translated by steps along the gradient of the
    worst gap until the pad's spheres at five points of its path keep ``params.pad_clearance`` off
    every box but the table, the pad's width kept on the table, and shortened so that its end goes
    no farther along; and the least gap left (m; inf without such boxes)."""
    x0, y0, theta, length0 = (float(v) for v in wipe)
    wipe = onto_table(wipe, table_size, params.pad_half_width, params.pad_half_length)
    if len(boxes) < 2 or not len(geo.pad):
        return wipe, np.inf
    others = Boxes(boxes.c[1:], boxes.size[1:], boxes.yaw[1:])
    R_table = T_world_table(table_pose)[:2, :2]
    along = np.linspace(0.0, 1.0, 5)[:, None, None]

    def gaps(w):
        start, end, R = wipe_poses(w, table_pose)
        P = (start + along * (end - start) + geo.pad[:, :3] @ R.T).reshape(-1, 3)
        return P, others.signed_distance(P) - np.tile(geo.pad[:, 3], len(along))[:, None]

    xy, e = np.array(wipe[:2]), 1e-4 * np.eye(3)[:2]  # e: the central differences' steps in x and y
    P, g = gaps(wipe)
    if g.min() >= params.pad_clearance:  # clear as it is: most wipes
        return wipe, float(g.min())
    for _ in range(8):
        i, j = np.unravel_index(np.argmin(g), g.shape)
        need = params.pad_clearance - g[i, j]
        if need <= 0.0:
            break
        grad = np.array([others.signed_distance(P[i] + d)[j] - others.signed_distance(P[i] - d)[j] for d in e]) / 2e-4
        xy = xy + R_table.T @ (need * grad / max(grad @ grad, 1e-9))
        xy = np.array(onto_table((*xy, theta, length0), table_size, params.pad_half_width, params.pad_half_length)[:2])
        P, g = gaps((*xy, theta, wipe[3]))
    ahead = float((xy - (x0, y0)) @ (np.cos(theta), np.sin(theta)))  # the end never goes farther along
    wipe = (float(xy[0]), float(xy[1]), theta, max(length0 - max(ahead, 0.0), 0.0))
    return wipe, float(gaps(wipe)[1].min())


def _segment_hits_box(a, b, c, R, h) -> bool:
    """Does the segment a-b cross the open rectangle (centre c, 2x2 rotation R, half sizes h) in xy?

    Liang-Barsky clipping in the box frame (hand-written: no geometry library in the environment).
    """
    pa, pb = R.T @ (a - c[:2]), R.T @ (b - c[:2])
    d, t0, t1 = pb - pa, 0.0, 1.0
    for i in range(2):
        for p, q in ((-d[i], pa[i] + h[i]), (d[i], h[i] - pa[i])):
            if abs(p) < 1e-12:
                if q <= 0:
                    return False
            else:
                t = q / p
                t0, t1 = (max(t0, t), t1) if p < 0 else (t0, min(t1, t))
    return t0 < t1 - 1e-9


def base_route(start_xy, goal_xy, boxes: Boxes, inflate: float) -> list[np.ndarray] | None:
    """Shortest polyline from start to goal around the boxes inflated by ``inflate`` (or None).

    A start or goal closer to a box than ``inflate`` (the base parked beside the table) may leave
    or reach it, but no edge at that end goes deeper into the box than the end point itself.
    """
    rots = [boxes.rot(i)[:2, :2] for i in range(len(boxes))]
    half = 0.5 * boxes.size[:, :2]
    nodes = [np.asarray(start_xy, float), np.asarray(goal_xy, float)]

    def depth(p):  # per box: how far p is outside it (L-infinity, negative inside)
        return np.array([np.max(np.abs(rots[i].T @ (p - boxes.c[i, :2])) - half[i]) for i in range(len(boxes))])

    grow = [np.minimum(inflate, depth(q) - 1e-3) for q in nodes]  # the allowed inflation at each end
    for i in range(len(boxes)):
        for sx in (-1, 1):
            for sy in (-1, 1):
                corner = boxes.c[i, :2] + rots[i] @ (np.array([sx, sy]) * (half[i] + inflate + 1e-3))
                if np.all(depth(corner) > inflate):
                    nodes.append(corner)
    G = nx.Graph()
    for i in range(len(nodes)):
        for j in range(i + 1, len(nodes)):
            g = np.min([grow[e] for e in (0, 1) if e in (i, j)] + [np.full(len(boxes), inflate)], axis=0)
            if not any(
                _segment_hits_box(nodes[i], nodes[j], boxes.c[b], rots[b], half[b] + g[b] - 1e-3)
                for b in range(len(boxes))
            ):
                G.add_edge(i, j, weight=float(np.linalg.norm(nodes[i] - nodes[j])))
    try:
        path = nx.shortest_path(G, 0, 1, weight="weight")
    except (nx.NetworkXNoPath, nx.NodeNotFound):
        return None
    return [nodes[i] for i in path]


def pose_path(waypoints_xy, yaw0, yaw_goal, v, omega, reverse: bool = False):
    """Times and (x, y, yaw) poses of a turn-then-drive unicycle path through the waypoints
    (``reverse``: driven backwards, the base facing away from each side)."""
    poses = [np.r_[waypoints_xy[0], yaw0]]
    for a, b in zip(waypoints_xy, waypoints_xy[1:]):
        if np.linalg.norm(b - a) < 1e-6:
            continue
        heading = np.arctan2(*(b - a)[::-1]) + (np.pi if reverse else 0.0)
        yaw = poses[-1][2] + np.angle(np.exp(1j * (heading - poses[-1][2])))
        poses += [np.r_[a, yaw], np.r_[b, yaw]]
    poses.append(np.r_[waypoints_xy[-1], poses[-1][2] + np.angle(np.exp(1j * (yaw_goal - poses[-1][2])))])
    poses = np.array(poses)
    dt = np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1) / v + np.abs(np.diff(poses[:, 2])) / omega
    return np.r_[0.0, np.cumsum(dt)], poses


def drive_seconds(waypoints_xy, yaw0, yaw_goal, v, omega, params: ReferenceParams, forwards: float | None = None):
    """Seconds of the turn-then-drive path through the waypoints: forwards (``forwards`` when
    already known), or backwards where that is quicker (``params.drive_backwards``)."""
    if forwards is None:
        forwards = float(pose_path(waypoints_xy, yaw0, yaw_goal, v, omega)[0][-1])
    if not params.drive_backwards:
        return forwards
    return min(forwards, float(pose_path(waypoints_xy, yaw0, yaw_goal, v, omega, reverse=True)[0][-1]))


def interp_poses(t, times, poses) -> np.ndarray:
    return np.stack([np.interp(t, times, poses[:, i]) for i in range(3)], axis=-1)


def T_world_base(b) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = rotz(b[2]), (b[0], b[1], 0.0)
    return T


def knot_counts(durations, K: int, minimum) -> np.ndarray:
    """K steps shared out in proportion to the phase durations, at least ``minimum`` each."""
    n = np.array(minimum, int)
    for _ in range(K - n.sum()):  # give the next step to the phase with the longest step now
        n[np.argmax(np.asarray(durations) / n)] += 1
    return n


def build_reference(
    T_base_tool0: np.ndarray,
    base0: np.ndarray,
    base_goal: np.ndarray,
    base_wipe_end: np.ndarray,
    route_times: np.ndarray,
    route_poses: np.ndarray,
    wipe,
    table_pose,
    params: ReferenceParams,
    T_base_tool_end: np.ndarray | None = None,
) -> Reference:
    """The tool reference and base guess over the five phases (see the module docstring); the
    retract ends at ``T_base_tool_end`` relative to the base (None: ``T_base_tool0``)."""
    T_base_tool_end = T_base_tool0 if T_base_tool_end is None else T_base_tool_end
    start, end, R_wipe = wipe_poses(wipe, table_pose)
    up = T_world_table(table_pose)[:3, 2] * params.hover
    length = float(wipe[3])
    t_wipe = max(length / params.v, 0.3)
    durations = [
        max(route_times[-1], params.t_transit[0]) + params.t_transit[1],
        params.hover / params.v_vertical,
        t_wipe,
        params.hover / params.v_vertical,
        params.t_retract,
    ]
    n = knot_counts(durations, params.K, params.min_knots)
    dts = np.concatenate([np.full(k, d / k) for k, d in zip(n, durations)])
    times = np.r_[0.0, np.cumsum(dts)]
    phase = np.r_[0, np.repeat(np.arange(5), n)]
    t_end = np.cumsum(durations)
    P, Rm, base = [], [], [np.asarray(base0, float)]
    b_wipe_end = np.asarray(base_wipe_end, float)
    for k in range(1, len(times)):
        t, ph = times[k], phase[k]
        t0 = t_end[ph - 1] if ph > 0 else 0.0
        s = (t - t0) / durations[ph]
        if ph == 0:  # transit: ride with the base, blend to above the start in the last part
            b = interp_poses(t * route_times[-1] / durations[0], route_times, route_poses)
            Tc = T_world_base(b) @ T_base_tool0
            sigma = np.clip((s - 0.35) / 0.65, 0.0, 1.0)
            sigma = sigma * sigma * (3 - 2 * sigma)
            p = (1 - sigma) * Tc[:3, 3] + sigma * (start + up)
            R = Slerp([0, 1], Rotation.from_matrix([Tc[:3, :3], R_wipe]))(sigma).as_matrix()
        elif ph == 1:
            b, p, R = base_goal, start + (1 - s) * up, R_wipe
        elif ph == 2:
            b = base_goal + (b_wipe_end - base_goal) * s
            p, R = start + s * (end - start), R_wipe
        elif ph == 3:
            b, p, R = b_wipe_end, end + s * up, R_wipe
        else:
            b = b_wipe_end
            Tb = T_world_base(b) @ T_base_tool_end
            sigma = s * s * (3 - 2 * s)
            p = (1 - sigma) * (end + up) + sigma * Tb[:3, 3]
            R = Slerp([0, 1], Rotation.from_matrix([R_wipe, Tb[:3, :3]]))(sigma).as_matrix()
        base.append(np.asarray(b, float))
        P.append(p)
        Rm.append(R)
    contact = np.isin(phase[1:], [2]) | ((phase[1:] == 1) & np.isclose(times[1:], t_end[1]))
    return Reference(
        times, np.array(P), np.array(Rm), contact, (float(t_end[1]), float(t_end[2])), np.array(base), phase
    )


@dataclass(frozen=True)
class BaseGeometry:
    """What placing the base needs, from the URDF (see ``planner.base_geometry``)."""

    centres: np.ndarray  # (n, 2) xy of the base-carried spheres in base_link
    r: np.ndarray  # (n,)
    shoulder: np.ndarray  # (3,) arm shoulder (joint 1/2 axes) in base_link
    wrist_offset: float  # wrist centre to wiper frame (m)
    reach: float  # shoulder to wrist, arm stretched (m)
    elbow: float = 0.0  # shoulder to elbow (m): the upper arm of the two-link arm
    arm_spheres: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    """(n, 2) the spheres between shoulder and wrist: distance from the shoulder along the
    stretched arm (m) and radius (m)."""
    pad: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    """(n, 4) the pad's spheres: centre in the tool frame (m) and radius (m)."""

    @property
    def front(self) -> float:
        return float(np.max(self.centres[:, 0] + self.r))

    @property
    def side(self) -> float:
        return float(np.max(np.abs(self.centres[:, 1]) + self.r))

    @property
    def radius(self) -> float:
        return float(np.max(np.linalg.norm(self.centres, axis=1) + self.r))


@dataclass(frozen=True)
class BasePlan:
    goal: np.ndarray  # (x, y, yaw) base pose for the wipe
    wipe_end: np.ndarray  # (x, y, yaw) where the base is at the wipe's end (goal, or driven along a side)
    route_times: np.ndarray
    route_poses: np.ndarray  # (n, 3) turn-then-drive poses from the start to the goal
    staging: np.ndarray | None = None  # (x, y) the route's last waypoint, clear of the table, before the goal


def _base_poses(wipe, table_pose, table_size, boxes: Boxes, geo: BaseGeometry, params: ReferenceParams, rejected: dict):
    """The candidate base poses of ``place_base`` that reach both ends of the wipe and clear every
    box, lazily: (far shift, reach ratio, pose at the start, pose at the end, outward side normal);
    ``rejected`` counts those that fail the reach and the collision test."""
    c = _candidates(wipe, table_pose, table_size, boxes, geo, params)
    for k, why in enumerate(c.failed):
        if why:
            rejected[why] += 1
            continue
        yield c.far[k], c.ratio[k], c.b[k], c.b_end[k], c.n[k], c.ext[k]


#: The tests of a candidate base pose, in the order ``_candidates`` applies them.
CANDIDATE_TESTS = ("pad clearance", "reach", "table clearance", "collision", "arm clearance")


@dataclass(frozen=True)
class _Candidates:
    """The candidate base poses of one wipe, tested at once (arrays over the candidates)."""

    far: np.ndarray  # (m,) bool: shifted by 2 ``shift``
    b: np.ndarray  # (m, 3) pose at the wipe's start
    b_end: np.ndarray  # (m, 3) pose at its end
    n: np.ndarray  # (m, 2) outward normal of the side
    ext: np.ndarray  # (m,) base extent towards the side (m)
    ratio: np.ndarray  # (m,) shoulder-wrist distance / stretched arm, the larger of both ends
    failed: list  # (m,) the first of CANDIDATE_TESTS failed, or ""


def _candidates(wipe, table_pose, table_size, boxes: Boxes, geo: BaseGeometry, params: ReferenceParams):
    """Beside each side (its outward normal n, tangent t): the base facing the table with its
    shoulder abreast of the wipe's start, middle or end, or parallel to the side (driving along
    the wipe), each shifted along the side by k ``shift``, k = -2..2 (far: |k| = 2), for the wipe
    moved off the boxes (:func:`clear_of_boxes`); then CANDIDATE_TESTS of every candidate, vectorized."""
    wipe, pad_gap = clear_of_boxes(wipe, table_pose, table_size, boxes, geo, params)
    start, end, _ = wipe_poses(wipe, table_pose)
    T = T_world_table(table_pose)
    w, h = table_size
    sides = np.array([(0.5 * w, 0.0, 0, -1), (w, 0.5 * h, 1, 0), (0.5 * w, h, 0, 1), (0.0, 0.5 * h, -1, 0)], float)
    n = sides[:, 2:] @ T[:2, :2].T  # (4, 2) outward normals (world)
    tan = np.c_[-n[:, 1], n[:, 0]]
    edge_pt = sides[:, :2] @ T[:2, :2].T + T[:2, 3]
    # modes: facing the table abreast of the start, middle, end; parallel to the side both ways
    yaw_dir = np.stack([-n, -n, -n, tan, -tan], axis=1)  # (4, 5, 2)
    ext = np.array([geo.front] * 3 + [geo.side] * 2)
    at = np.array([0.0, 0.5, 1.0, 0.0, 0.0])
    shift = params.shift * np.arange(-2, 3)
    S, M, K = len(sides), len(at), len(shift)
    yaw = np.arctan2(yaw_dir[..., 1], yaw_dir[..., 0])  # (4, 5)
    cy, sy = np.cos(yaw), np.sin(yaw)
    sh = np.stack([cy * geo.shoulder[0] - sy * geo.shoulder[1], sy * geo.shoulder[0] + cy * geo.shoulder[1]], -1)
    anchor = start[:2] + at[:, None] * (end - start)[:2]  # (5, 2) the shoulder abreast of this point of the wipe
    lateral = (
        np.einsum("sd,smd->sm", tan, anchor[None, :, :] - edge_pt[:, None, :])[..., None]
        - np.einsum("sd,smd->sm", tan, sh)[..., None]
        + shift
    )  # (4, 5, 5)
    b_xy = (edge_pt + n * params.clearance)[:, None, None, :] + (n[:, None, :] * ext[None, :, None])[:, :, None, :]
    b_xy = b_xy + tan[:, None, None, :] * lateral[..., None]
    along = np.einsum("smd,smd->sm", yaw_dir, n[:, None, :]) > -0.5  # parallel to the side: drive along
    drive = yaw_dir * (yaw_dir @ (end - start)[:2])[..., None] * along[..., None]
    b_end_xy = b_xy + drive[:, :, None, :]
    yaw3 = np.broadcast_to(yaw[..., None], (S, M, K))
    b = np.concatenate([b_xy, yaw3[..., None]], -1).reshape(-1, 3)
    b_end = np.concatenate([b_end_xy, yaw3[..., None]], -1).reshape(-1, 3)
    sh_all = np.broadcast_to(sh[:, :, None, :], (S, M, K, 2)).reshape(-1, 2)
    up = T[:3, 2] * geo.wrist_offset
    ends = [  # (shoulder (m, 3) at the pose, wrist above the pad's target) at the wipe's start and end
        (np.c_[bb[:, :2] + sh_all, np.full(len(bb), geo.shoulder[2])], target + up)
        for bb, target in ((b, start), (b_end, end))
    ]
    ratio = np.maximum(*(np.linalg.norm(wrist - shoulder, axis=1) for shoulder, wrist in ends)) / geo.reach
    failed = np.where(ratio > params.reach_fraction, "reach", "").astype(object)
    if pad_gap < 0.0:  # the pad in a chair's box wherever it is moved to
        failed[:] = "pad clearance"
    k = np.flatnonzero(failed == "")  # within reach: the arm over the table's edge
    table = Boxes(boxes.c[:1], boxes.size[:1], boxes.yaw[:1])  # box 0: the table
    gap = np.minimum(*(arm_gaps(shoulder[k], wrist, table, geo)[:, 0] for shoulder, wrist in ends))
    failed[k[gap < params.table_clearance]] = "table clearance"
    k = np.flatnonzero(failed == "")  # the collision test
    c, s = np.cos(b[k, 2]), np.sin(b[k, 2])
    Rc = np.stack(
        [
            np.outer(c, geo.centres[:, 0]) - np.outer(s, geo.centres[:, 1]),
            np.outer(s, geo.centres[:, 0]) + np.outer(c, geo.centres[:, 1]),
        ],
        -1,
    )  # (k, n_sph, 2)
    C = np.concatenate([b[k, None, :2] + Rc, b_end[k, None, :2] + Rc], 1)
    C = np.concatenate([C, np.full(C.shape[:2] + (1,), 0.2)], -1)
    r2 = np.r_[geo.r, geo.r]
    failed[k[np.any(boxes.signed_distance(C) < r2[None, :, None] + 0.5 * params.clearance, axis=(1, 2))]] = "collision"
    k = np.flatnonzero(failed == "")  # clear of the boxes: the arm's clearance
    under = np.array(
        [
            np.all(np.abs(boxes.rot(i)[:2, :2].T @ (start[:2] - boxes.c[i, :2])) <= boxes.size[i, :2] / 2)
            for i in range(len(boxes))
        ],
        bool,
    )  # the table: the arm reaches over it
    lines = _arm_lines(b[k], b_end[k], sh_all[k], start, end)  # (k, 2 n_line, 3)
    failed[k[np.any(boxes.signed_distance(lines)[..., ~under] < params.arm_clearance, axis=(1, 2))]] = "arm clearance"
    n_all = np.broadcast_to(n[:, None, None, :], (S, M, K, 2)).reshape(-1, 2)
    ext_all = np.broadcast_to(ext[None, :, None], (S, M, K)).reshape(-1)
    far = np.broadcast_to(np.abs(shift) > 1.5 * params.shift, (S, M, K)).reshape(-1)
    return _Candidates(far, b, b_end, n_all, ext_all, ratio, list(failed))


def arm_gaps(shoulder, wrist, boxes: Boxes, geo: BaseGeometry) -> np.ndarray:
    """Least distance (m, n_boxes; m) between each box and the arm's spheres, the arm as two
    links (``geo.elbow``, ``geo.reach - geo.elbow``) from ``shoulder`` to ``wrist`` ((m, 3) or
    (3,)), the elbow up in their vertical plane; -inf where the wrist is out of reach."""
    l1, l2 = geo.elbow, geo.reach - geo.elbow
    shoulder = np.atleast_2d(shoulder)
    wrist = np.broadcast_to(wrist, shoulder.shape)
    d_xy = wrist[:, :2] - shoulder[:, :2]
    d = np.maximum(np.linalg.norm(d_xy, axis=1), 1e-9)
    u = d_xy / d[:, None]
    h = wrist[:, 2] - shoulder[:, 2]
    D = np.hypot(d, h)
    cos_beta = (l1**2 + D**2 - l2**2) / (2 * l1 * D)
    a1 = np.arctan2(h, d) + np.arccos(np.clip(cos_beta, -1.0, 1.0))  # the upper arm's elevation
    upper = np.c_[np.cos(a1)[:, None] * u, np.sin(a1)]
    elbow = shoulder + l1 * upper
    fore = (wrist - elbow) / l2
    s, r = geo.arm_spheres[:, 0], geo.arm_spheres[:, 1]
    P = np.where(
        (s <= l1)[None, :, None],
        shoulder[:, None] + s[None, :, None] * upper[:, None],
        elbow[:, None] + (s - l1)[None, :, None] * fore[:, None],
    )  # (m, n, 3)
    gap = (boxes.signed_distance(P) - r[None, :, None]).min(axis=1, initial=np.inf)
    return np.where((D > l1 + l2)[:, None], -np.inf, gap)


def _arm_lines(b, b_end, shoulder_offset, start, end, n: int = 12) -> np.ndarray:
    """Points (m, 2n, 3) on the straight lines from the shoulder (base poses b, b_end (m, 3); its
    world xy offset (m, 2)) to the wipe's start and end, 5 cm above them."""
    a = np.linspace(0.0, 1.0, n)[None, :, None]
    lines = [
        (bb[:, None, :2] + shoulder_offset[:, None, :]) * (1 - a) + target[:2] * a
        for bb, target in ((b, start), (b_end, end))
    ]
    z = np.r_[np.full(n, start[2]), np.full(n, end[2])] + 0.05
    xy = np.concatenate(lines, 1)
    return np.concatenate([xy, np.broadcast_to(z[None, :, None], xy.shape[:2] + (1,))], -1)


def _staging(b, n, ext, geo: BaseGeometry) -> np.ndarray:
    """The route's last waypoint before the base pose b beside a side (outward normal n): backed
    off the side until the base's circle clears it, so that the base can turn there."""
    return b[:2] + n * max(geo.radius - ext + 0.05, 0.0)


def drive_time(
    wipe,
    table_pose,
    table_size,
    boxes: Boxes,
    geo: BaseGeometry,
    base0,
    v_max,
    omega_max,
    params: ReferenceParams = ReferenceParams(),
    nearest: int = 3,
) -> float:
    """Seconds of driving (turn-then-drive at the planned speeds, around the boxes, forwards or
    backwards) from ``base0`` to the quickest of the ``nearest`` (straight-line) base poses that
    execute the wipe; inf where no pose reaches it or none has a route."""
    rejected = dict.fromkeys(CANDIDATE_TESTS, 0)
    poses = [
        (b, n, ext) for _, _, b, _, n, ext in _base_poses(wipe, table_pose, table_size, boxes, geo, params, rejected)
    ]
    poses.sort(key=lambda p: float(np.linalg.norm(p[0][:2] - np.asarray(base0[:2], float))))
    v, omega = params.drive_speed_fraction * v_max, params.drive_speed_fraction * omega_max
    best = np.inf
    for b, n, ext in poses[:nearest]:
        path = base_route(np.asarray(base0[:2], float), _staging(b, n, ext, geo), boxes, geo.radius + params.clearance)
        if path is not None:
            best = min(best, drive_seconds(path + [b[:2]], float(base0[2]), float(b[2]), v, omega, params))
    return best


def reachable(
    wipe, table_pose, table_size, boxes: Boxes, geo: BaseGeometry, params: ReferenceParams = ReferenceParams()
) -> bool:
    """Whether some base pose beside the table, clear of every box, reaches both ends of the wipe:
    ``place_base``'s reach and collision tests without its routing."""
    return not all(_candidates(wipe, table_pose, table_size, boxes, geo, params).failed)


def place_base(
    wipe, table_pose, table_size, boxes: Boxes, base0, geo: BaseGeometry, v_max, omega_max, params: ReferenceParams
) -> BasePlan | dict:
    """The best base pose beside the table to execute the wipe and the route to it, or, when there
    is none, how many candidate poses failed the reach, collision and route tests
    (:func:`base_plans`' first)."""
    plans = base_plans(wipe, table_pose, table_size, boxes, base0, geo, v_max, omega_max, params)
    return plans[0] if isinstance(plans, list) else plans


def base_plans(
    wipe, table_pose, table_size, boxes: Boxes, base0, geo: BaseGeometry, v_max, omega_max, params: ReferenceParams
) -> list[BasePlan] | dict:
    """The base poses beside the table that execute the wipe, with their routes, best first, or,
    when there is none, how many candidate poses failed the reach, collision and route tests.

    Candidates, on each table side: the base facing the table with its shoulder abreast of the
    start, middle or end of the wipe, or parallel to the side (then it drives along the wipe),
    each also shifted by +-``shift`` along the side (and, only where none of these works, by
    +-2 ``shift``: room beside a chair, at a longer reach). The arm must reach both wipe ends
    (shoulder-wrist distance <= reach_fraction of the stretched arm, the wrist above the pad) and
    the base must clear every box; of those, the few with the best straight-line score are
    routed, and they are ranked by the shortest drive plus ``reach_weight`` x reach ratio.
    """
    inflate = geo.radius + params.clearance
    rejected = dict.fromkeys(CANDIDATE_TESTS + ("route",), 0)
    v, omega = params.base_speed_fraction * v_max, params.base_speed_fraction * omega_max
    feasible = []
    for far, ratio, b, b_end, n, ext in _base_poses(wipe, table_pose, table_size, boxes, geo, params, rejected):
        staging = _staging(b, n, ext, geo)
        guess = np.linalg.norm(staging - base0[:2]) / v + params.reach_weight * ratio
        feasible.append((far, guess, ratio, b, b_end, staging))
    ranked = []
    for far, _, ratio, b, b_end, staging in sorted(feasible, key=lambda c: c[:2])[: params.n_routed]:
        path = base_route(np.asarray(base0[:2], float), staging, boxes, inflate)
        if path is None:
            rejected["route"] += 1
            continue
        times, poses = pose_path(path + [b[:2]], float(base0[2]), float(b[2]), v, omega)
        turns = poses[-1, 2] - b[2]  # the yaw the route arrives at, not its wrap to (-pi, pi]
        drive = drive_seconds(path + [b[:2]], float(base0[2]), float(b[2]), v, omega, params, float(times[-1]))
        score = (far, drive + params.reach_weight * ratio)  # a short drive, then a comfortable reach
        ranked.append((score, BasePlan(b + np.r_[0, 0, turns], b_end + np.r_[0, 0, turns], times, poses, staging)))
    ranked.sort(key=lambda sp: sp[0])
    return [p for _, p in ranked] if ranked else rejected
