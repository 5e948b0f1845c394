"""Obstacle boxes from LiDAR (and depth) point clouds: the obstacles 𝒪 of paper §III step 1 and Fig. 5.

The trajectory optimizer (§V, eq. 9) needs every obstacle as a polytope {p : A(p − c) ≤ b}; we
give it oriented bounding boxes (obstacles stand upright on the floor: a rectangle in the plane and
a z-extent from the floor to the highest point). From a cloud in the world frame:

1. drop non-finite points, the floor, the points above the robot's footprint and, given the joint
   state, those on the arm (a self-filter); voxel-downsample;
2. the points under the known table top (``table_pose``, which also defines the mask's frame) are
   the table: a base-mounted LiDAR sees it as four legs and a strip of its top's underside (the
   mast camera's depth, when fused, adds its top); points above the top are dropped;
3. drop sparse stray points (a radius outlier filter), cluster the rest by Euclidean connectivity
   in the plane, then merge the fragments a sparse
   LiDAR makes of one object (a chair's front legs and its backrest) while the merged footprint
   stays object-sized;
4. fit each obstacle's rectangle with the closeness criterion (faces, not hull area), and refit
   chair-sized ones with the known chair footprint, which places the side the LiDAR cannot see;
5. name them ``table``, ``chair_<i>`` (chair-sized) and ``obstacle_<i>`` (the bin, clutter); a
   chair whose backrest is seen is two boxes, ``chair_<i>`` its seat and ``chair_<i>_backrest``.

The cloud is a LiDAR sweep, by default with the mast camera's depth points stacked on it (paper
§III: "LiDAR pointclouds and camera depth"): a chair whose near side is hidden from the base
LiDAR (behind the bin and a table leg) shows it only its far edge, and the placement of its
unseen side is then a guess, which the camera's view from above settles. Evaluated against the
world's true boxes by benchmarks/bench_perception.py. Pure numpy / scipy / OpenCV / Pinocchio:
no ROS here.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import cv2
import numpy as np
import pinocchio as pin
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from wipe_perception.dirt_mask import backproject, transform_points
from wipe_sim import robot

# The arm's chain of link origins, base to pad: the robot self-filter's skeleton.
ARM_FRAMES = tuple(f"arm_link_{i}" for i in range(8)) + (robot.FLANGE_LINK, robot.WIPER_LINK)


@dataclass(frozen=True)
class Box:
    """An oriented box: centre (3,) and full edge lengths (3,) in metres, yaw about world z."""

    id: str
    center: np.ndarray
    size: np.ndarray
    yaw: float

    def as_tuple(self) -> tuple[np.ndarray, np.ndarray, float]:
        """The ``(center_xyz, size_xyz, yaw)`` form that ``wipe_trajopt.planner.plan_wipe`` takes."""
        return self.center, self.size, self.yaw


@dataclass(frozen=True)
class ObstacleParams:
    """Tunables of :func:`detect_obstacles` (the perception node exposes each as a parameter)."""

    floor_height: float = 0.03
    """Points at or below this height (m) are floor."""
    voxel: float = 0.02
    """Voxel edge (m) of the downsampling before clustering (0 = none)."""
    cluster_tolerance: float = 0.08
    """Two points closer than this (m) belong to the same fragment."""
    merge_distance: float = 0.5
    """Fragments closer than this (m, horizontally) merge into one obstacle (a sparse LiDAR sees a chair as its
    legs, seat edge and backrest, apart) ..."""
    merge_max_extent: float = 0.6
    """... as long as the merged footprint's longer edge stays within this (m)."""
    min_points: int = 5
    """Obstacles with fewer (downsampled) points are noise."""
    outlier_radius: float = 0.06
    """Remembered points (not returned by the latest sweep) with fewer than ``outlier_neighbours``
    others within this distance (m, 3-D) are left out of the fit (0: none): stray returns, which
    chained a chair to the next one."""
    outlier_neighbours: int = 3
    """See ``outlier_radius``."""
    robot_box: tuple[float, float, float, float] = (-0.35, 0.35, -0.3, 0.3)
    """(x_min, x_max, y_min, y_max) in ``base_link`` (m): points above this footprint are the robot."""
    robot_height: float = 2.0
    """…up to this height (m) above the floor."""
    self_filter_radius: float = 0.18
    """Points within this distance (m) of the arm's skeleton (:func:`arm_segments`) are the arm."""
    table_size: tuple[float, float] = field(default=(1.0, 1.0), metadata={"parameter": False})
    """Footprint (w̄, h̄) of the table (m)."""
    table_margin: float = 0.01
    """Points within the table's known footprint grown by this (m) belong to the table."""
    table_edge_band: float = 0.06
    """Points up to this far (m) beyond the table's footprint and no more than this below its top
    are the top's edge or dirt falling off it (smeared by the sensors' timing), not obstacles: kept,
    they grew the bin beside the table to the top's height and the pad could not push over it."""
    table_yaw_tolerance: float = 0.05
    """The table's fitted yaw is searched within this (rad) of its known yaw."""
    table_tolerance: float = 0.15
    """Without a known table pose: the box whose footprint matches table_size within this (m)."""
    chair_extent: tuple[float, float] = (0.38, 0.6)
    """Boxes whose longer footprint edge lies in this range (m) are chairs; others are obstacles."""
    bin_top: tuple[float, float] = (0.50, 0.66)
    """Boxes whose top lies in this band (m) are not chairs: the bin's rim is at 0.55 m, a chair
    shows its seat (0.46 m) or its backrest (0.73-0.91 m remembered in the graph's runs)."""
    chair_size: tuple[float, float] = (0.42, 0.42)
    """Known chair footprint (m): chair-sized obstacles are refitted with it (:func:`fit_known_rectangle`)."""
    min_depth: float = 0.30
    """Obstacles other than chairs and the table are at least this deep (m) behind the side the
    sensor saw (a LiDAR sees the near wall of a bin, 2 cm thick; what lies behind it is unknown)."""
    chair_height: float = 0.91
    """Known chair height (m, backrest top above the floor): a chair's box reaches at least this high.
    From some base poses the LiDAR's beams and the camera see only the seat; a box of that height
    let the optimizer swing the arm over the backrest (seen in the demo). 0: the points' height."""
    seat_top: float = 0.51
    """Top (m) of a chair's seat box where its backrest is seen (:func:`chair_parts`): the seat
    (0.46 m) and 5 cm, as the planner's margin grows a footprint."""
    backrest_depth: float = 0.06
    """Depth (m) of a chair's backrest box along the chair: the backrest (4 cm) and 2 cm of the fit."""


def voxel_downsample(points: np.ndarray, voxel: float) -> np.ndarray:
    """One point (the mean) per occupied voxel of edge ``voxel``."""
    if voxel <= 0 or len(points) == 0:
        return points
    keys = np.floor(points / voxel).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, inverse.reshape(-1), points)
    return sums / counts[:, None]


def remove_floor_and_robot(points: np.ndarray, T_world_base: np.ndarray, params: ObstacleParams) -> np.ndarray:
    """Drop non-finite points, the floor (z ≤ floor_height) and the points above the robot's footprint."""
    points = points[np.all(np.isfinite(points), axis=1)]
    return points[(points[:, 2] > params.floor_height) & ~on_base(points, T_world_base, params)]


def on_base(points: np.ndarray, T_world_base: np.ndarray, params: ObstacleParams) -> np.ndarray:
    """Boolean (N,): which points (N, 3) lie above the robot's footprint (``robot_box``), up to ``robot_height``."""
    p_base = (points - T_world_base[:3, 3]) @ T_world_base[:3, :3]
    x_lo, x_hi, y_lo, y_hi = params.robot_box
    return (
        (p_base[:, 0] >= x_lo)
        & (p_base[:, 0] <= x_hi)
        & (p_base[:, 1] >= y_lo)
        & (p_base[:, 1] <= y_hi)
        & (points[:, 2] <= params.robot_height)
    )


def on_robot(points: np.ndarray, T_world_base: np.ndarray, params: ObstacleParams, q=None) -> np.ndarray:
    """Boolean (N,): which points the robot occupies, its base (:func:`on_base`) and, with the joint
    state ``q`` (10-D), its arm (within ``self_filter_radius`` of :func:`arm_segments`)."""
    mask = on_base(points, T_world_base, params)
    if q is not None and len(points):
        mask |= near_segments(points, arm_segments(q), params.self_filter_radius)
    return mask


@functools.cache
def _arm_model() -> tuple[pin.Model, list[int]]:
    model = pin.buildModelFromUrdf(robot.urdf_path())
    return model, [model.getFrameId(name) for name in ARM_FRAMES]


def arm_segments(q: np.ndarray) -> np.ndarray:
    """(K, 2, 3) world segments between the arm's consecutive link origins for the 10-D state ``q``
    (``robot.JOINT_NAMES`` order; the base joints are the base pose in the world), by Pinocchio
    from the shared URDF."""
    model, frames = _arm_model()
    data = model.createData()
    pin.framesForwardKinematics(model, data, np.asarray(q, dtype=float))
    origins = np.array([data.oMf[f].translation for f in frames])
    return np.stack((origins[:-1], origins[1:]), axis=1)


def remove_near_segments(points: np.ndarray, segments: np.ndarray, radius: float) -> np.ndarray:
    """Drop the points within ``radius`` of any segment: a self-filter for the robot's arm (which the
    mast camera sees when it reaches out; the base is :func:`remove_floor_and_robot`'s)."""
    return points[~near_segments(points, segments, radius)]


def near_segments(points: np.ndarray, segments: np.ndarray, radius: float) -> np.ndarray:
    """Boolean (N,): which points lie within ``radius`` (m) of any segment (K, 2, 3)."""
    if len(points) == 0 or len(segments) == 0 or radius <= 0:
        return np.zeros(len(points), bool)
    a, ab = segments[:, 0], segments[:, 1] - segments[:, 0]  # (K, 3)
    t = np.einsum("nkj,kj->nk", points[:, None, :] - a, ab) / np.maximum((ab**2).sum(1), 1e-12)
    closest = a + np.clip(t, 0.0, 1.0)[..., None] * ab  # (N, K, 3)
    return np.linalg.norm(points[:, None, :] - closest, axis=-1).min(1) <= radius


def split_table(points: np.ndarray, table_pose, params: ObstacleParams) -> tuple[np.ndarray, np.ndarray]:
    """(table points, the rest) of the points above the known table's footprint grown by the margin.

    Points up to the top (+ margin) are the table; points higher above it are dropped: they are
    dirt or the robot's own arm, not obstacles for the base; so are those in the band of
    ``table_edge_band`` just beyond the edge near the top's height. The table pose is known (it defines
    the mask's frame); using it keeps the table, which a base-mounted LiDAR sees only as four legs
    and a strip of the top's underside, in one piece.
    """
    x, y, z_top, yaw = (float(v) for v in table_pose)
    c, s = np.cos(yaw), np.sin(yaw)
    d = points[:, :2] - (x, y)
    u, v = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]  # table-frame x, y
    m, band = params.table_margin, params.table_margin + params.table_edge_band
    w, h = params.table_size
    over = (u >= -m) & (u <= w + m) & (v >= -m) & (v <= h + m)
    below_top = points[:, 2] <= z_top + m
    edge = (
        ~over
        & (u >= -band)
        & (u <= w + band)
        & (v >= -band)
        & (v <= h + band)
        & (points[:, 2] >= z_top - params.table_edge_band)
    )
    return points[over & below_top], points[~over & ~edge]


def drop_sparse(points: np.ndarray, radius: float, neighbours: int, among: np.ndarray | None = None) -> np.ndarray:
    """The points (N, 3) but those of ``among`` (N,; None: all) with fewer than ``neighbours``
    other points within ``radius`` (m) (a radius outlier filter, scipy's k-d tree; none: ``radius`` <= 0)."""
    among = np.ones(len(points), bool) if among is None else np.asarray(among, bool)
    if radius <= 0 or neighbours <= 0 or not among.any():
        return points
    sparse = cKDTree(points).query_ball_point(points, radius, return_length=True) - 1 < neighbours
    return points[~(sparse & among)]


def cluster(points: np.ndarray, tolerance: float, min_points: int = 1) -> list[np.ndarray]:
    """Euclidean clusters of the footprint: connected components of the graph linking points whose
    horizontal distance is below ``tolerance`` (obstacles stand on the floor, so a chair leg hit
    by several beams is one fragment).

    PCL's EuclideanClusterExtraction, in the plane, built from scipy's k-d tree and sparse-graph
    components (no scikit-learn in the environment). Largest cluster first.
    """
    if len(points) == 0:
        return []
    pairs = cKDTree(points[:, :2]).query_pairs(tolerance, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(points),) * 2)
    _, labels = connected_components(graph, directed=False)
    clusters = [points[labels == k] for k in np.unique(labels)]
    return sorted((c for c in clusters if len(c) >= min_points), key=len, reverse=True)


def merge_fragments(clusters: list[np.ndarray], params: ObstacleParams) -> list[np.ndarray]:
    """Single-linkage merging of fragments, closest first, while the merged footprint stays small.

    Agglomerative clustering with a size cap (hand-written: scipy's hierarchy has no such cap);
    the cap keeps a chair and a bin standing side by side apart. Gaps are horizontal distances;
    after a merge the gap to the union is the smaller of the two (single linkage).
    """
    clusters = list(clusters)
    n = len(clusters)
    if n < 2:
        return clusters
    # Gaps from each fragment's footprint on a 2 cm grid: far fewer pairs, gaps within 1.5 cm.
    prints = [footprint(c, 0.02) for c in clusters]
    xy = np.concatenate(prints)
    label = np.repeat(np.arange(n), [len(f) for f in prints])
    tree = cKDTree(xy)
    near = tree.sparse_distance_matrix(tree, params.merge_distance, output_type="ndarray")
    gap = np.full((n, n), np.inf)
    np.minimum.at(gap, (label[near["i"]], label[near["j"]]), near["v"])
    np.fill_diagonal(gap, np.inf)
    while True:
        for flat in np.argsort(gap, axis=None):
            i, j = divmod(int(flat), n)
            if not np.isfinite(gap[i, j]):
                return [c for c in clusters if c is not None]
            merged = np.concatenate((clusters[i], clusters[j]))
            if max(cv2.minAreaRect(merged[:, :2].astype(np.float32))[1]) <= params.merge_max_extent:
                break
        else:
            return [c for c in clusters if c is not None]
        clusters[i], clusters[j] = merged, None
        gap[i] = gap[:, i] = np.minimum(gap[i], gap[j])
        gap[j] = gap[:, j] = np.inf
        gap[i, i] = np.inf


def fit_rectangle(
    xy: np.ndarray, yaw_range=(-np.pi / 4, np.pi / 4), yaw_step_deg: float = 1.0, d0: float = 0.01
) -> tuple[np.ndarray, np.ndarray, float]:
    """Oriented rectangle ``(center_xy, size_xy, yaw)`` of points on an obstacle's visible faces.

    Search-based rectangle fitting with the closeness criterion of Zhang et al., "Efficient L-shape
    fitting for vehicle detection using laser scanners" (IV 2017): for each yaw on a grid over
    ``yaw_range`` (default a quarter turn: all rectangles), score Σ_i 1 / max(d_i, d0), d_i the
    distance of point i to the nearest edge of the points' bounding rectangle at that yaw; keep
    the best (refined, see :func:`_search_yaw`). Unlike the minimum-area rectangle it stays aligned
    with the faces when a LiDAR sees only one or two sides of an object.
    """

    def score(theta):
        c1, c2 = _project(xy, theta)
        d = np.minimum.reduce([c1 - c1.min(0), c1.max(0) - c1, c2 - c2.min(0), c2.max(0) - c2])
        return (1.0 / np.maximum(d, d0)).sum(0)

    yaw = _search_yaw(score, yaw_range, yaw_step_deg)
    c1, c2 = _project(xy, np.array([yaw]))
    lo, hi = np.array([c1.min(), c2.min()]), np.array([c1.max(), c2.max()])
    return _rot2(yaw) @ (0.5 * (lo + hi)), hi - lo, yaw


def fit_known_rectangle(xy: np.ndarray, size_xy, yaw_step_deg: float = 1.0, n_offsets: int = 22, d0: float = 0.01):
    """The rectangle of known edge lengths that best explains the points, or None if none holds them.

    For an object of known footprint (a chair) seen from one side: over a grid of yaws (and both
    pairings of the edges) and of placements that keep every point inside, maximise the closeness
    Σ_i 1/max(d1_i, d0) + 1/max(d2_i, d0), d1_i and d2_i the distances of point i to the nearer
    edge along each axis (a separable form of the criterion of :func:`fit_rectangle`, so each
    axis's placement is a 1-D search). The unseen side then lies where no point contradicts it.
    """
    best = None
    for edges in {tuple(size_xy), tuple(size_xy[::-1])}:

        def placed(theta, edges=edges):
            c1, c2 = _project(xy, theta)
            return _place(c1, edges[0], n_offsets, d0), _place(c2, edges[1], n_offsets, d0)

        def score(theta):
            (_, _, s1), (_, _, s2) = placed(theta)
            return s1 + s2

        yaw = _search_yaw(score, (-np.pi / 4, np.pi / 4), yaw_step_deg)
        (a1, l1, s1), (a2, l2, s2) = placed(np.array([yaw]))
        total = float(s1[0] + s2[0])
        if np.isfinite(total) and (best is None or total > best[0]):
            size = np.array([l1[0], l2[0]])
            best = (total, _rot2(yaw) @ (np.array([a1[0], a2[0]]) + size / 2), size, yaw)
    return None if best is None else best[1:]


def _search_yaw(score, yaw_range, step_deg: float) -> float:
    """The yaw maximising ``score`` (a vectorised function of an array of yaws): a grid search of
    ``step_deg``, refined ten times finer around the best; within a plateau of equal best scores
    (every point closer than d0 to an edge), its middle."""
    step = np.deg2rad(step_deg)
    coarse = np.arange(yaw_range[0], yaw_range[1], step)
    k = int(np.argmax(score(coarse)))
    fine = coarse[k] + np.linspace(-step, step, 21)
    s = score(fine)
    top = s >= s.max() - 1e-9 * abs(s.max())
    j = int(np.argmax(s))
    lo, hi = j, j
    while lo > 0 and top[lo - 1]:
        lo -= 1
    while hi < len(s) - 1 and top[hi + 1]:
        hi += 1
    return float(0.5 * (fine[lo] + fine[hi]))


def _place(c: np.ndarray, edge: float, n: int, d0: float, slack: float = 0.03):
    """Per yaw (columns of ``c``), the best start of an interval of length ``edge`` covering all
    points: (start (A,), length (A,), score (A,), -inf where the points span more than edge + slack)."""
    lo, hi = c.min(0), c.max(0)
    length = np.maximum(edge, hi - lo)
    a = (hi - length)[:, None] + np.linspace(0.0, 1.0, n) * (lo - hi + length)[:, None]  # (A, n)
    d = np.minimum(np.abs(c[:, :, None] - a), np.abs(a + length[:, None] - c[:, :, None]))  # (N, A, n)
    score = (1.0 / np.maximum(d, d0)).sum(0)
    g = score.argmax(1)
    cols = np.arange(len(lo))
    best = np.where(hi - lo > edge + slack, -np.inf, score[cols, g])
    return a[cols, g], length, best


def _project(xy: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Coordinates (N, A) of the points along the x and y axes of boxes at each yaw of ``theta``."""
    return xy @ np.stack((np.cos(theta), np.sin(theta))), xy @ np.stack((-np.sin(theta), np.cos(theta)))


def _rot2(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s], [s, c]])


def footprint(points: np.ndarray, cell: float = 0.01) -> np.ndarray:
    """The distinct xy positions of the points on a grid of ``cell``: what a rectangle fit needs
    (points stacked vertically, a leg hit by several beams, count once)."""
    return np.unique(np.round(points[:, :2] / cell), axis=0) * cell


def fit_box(points: np.ndarray, floor_z: float = 0.0, yaw_range=(-np.pi / 4, np.pi / 4)):
    """Oriented box ``(center, size, yaw)`` of a cluster: :func:`fit_rectangle` in xy, z from the
    floor to the highest point.

    The yaw lies in ``yaw_range``, by default [-π/4, π/4) (a rectangle's yaw is defined modulo π/2
    once its edges may swap); ``size[0]`` is the edge along the box's own x axis.
    """
    center_xy, size_xy, yaw = fit_rectangle(footprint(points), yaw_range)
    z_lo, z_hi = min(floor_z, points[:, 2].min()), points[:, 2].max()
    return np.r_[center_xy, 0.5 * (z_lo + z_hi)], np.r_[size_xy, z_hi - z_lo], yaw


def label_boxes(fits, params: ObstacleParams, table_fit=None, backrests=None) -> list[Box]:
    """Name the fitted boxes ``(center, size, yaw)``: ``table``, ``chair_<i>``, ``obstacle_<i>``;
    ``backrests`` (per fit: a box or None) follow their seat as ``chair_<i>_backrest``.

    ``table_fit`` is the table's box when it was found from the known table pose; otherwise the box
    whose footprint matches ``table_size`` best (within ``table_tolerance``) is the table. Boxes
    whose longer footprint edge lies in ``chair_extent`` and whose top is outside ``bin_top`` are
    chairs, the rest obstacles (the bin, unknown clutter). Both are numbered by distance from the
    table centre (from the origin when no
    table was seen), so ids are stable while the scene is.
    """
    fits = list(fits)
    backrests = list(backrests) if backrests is not None else [None] * len(fits)
    if table_fit is None and fits:
        table_edges = np.sort(np.asarray(params.table_size, dtype=float))
        errors = [np.max(np.abs(np.sort(size[:2]) - table_edges)) for _, size, _ in fits]
        if min(errors) <= params.table_tolerance:
            k = int(np.argmin(errors))
            table_fit = fits.pop(k)
            del backrests[k]
    boxes = [Box("table", *table_fit)] if table_fit is not None else []
    ref = table_fit[0][:2] if table_fit is not None else np.zeros(2)
    counts = {"chair": 0, "obstacle": 0}
    for (center, size, yaw), back in sorted(zip(fits, backrests), key=lambda f: np.linalg.norm(f[0][0][:2] - ref)):
        kind = "chair" if back is not None or is_chair(center, size, params) else "obstacle"
        boxes.append(Box(f"{kind}_{counts[kind]}", center, size, yaw))
        if back is not None:
            boxes.append(Box(f"{kind}_{counts[kind]}_backrest", *back))
        counts[kind] += 1
    return boxes


def fit_table(points: np.ndarray, table_pose, params: ObstacleParams, floor_z: float = 0.0):
    """The table's box from its points, grown to the known top (size and height).

    A base-mounted LiDAR sees the legs, inset from the top's edge, and little of the top itself, so
    the fitted footprint is short of the table's by a few centimetres: each footprint edge is grown
    to ``table_size`` (about the fitted centre, along the fitted axes), and the top to ``z_top``.
    """
    yaw0, tol = float(table_pose[3]), params.table_yaw_tolerance
    center, size, yaw = fit_box(points, floor_z, yaw_range=(yaw0 - tol, yaw0 + tol))
    size[:2] = np.maximum(size[:2], params.table_size)
    z_hi = max(center[2] + size[2] / 2, float(table_pose[2]))
    z_lo = center[2] - size[2] / 2
    center[2], size[2] = 0.5 * (z_lo + z_hi), z_hi - z_lo
    return center, size, yaw


def depth_points(depth: np.ndarray, K: np.ndarray, T_world_cam: np.ndarray, stride: int = 4) -> np.ndarray:
    """World points (N, 3) of every ``stride``-th pixel of a z-depth image (pinhole ``K``, pose ``T_world_cam``).

    The mast camera sees the obstacles from above, where the base LiDAR is blocked (a chair behind
    the bin); subsampling keeps the cloud near the LiDAR's density. Pixel (u', v') of the
    subsampled image is pixel (stride·u', stride·v'), so its intrinsics are K's first two rows / stride.
    """
    K_sub = np.array(K, dtype=float)
    K_sub[:2] /= stride
    return transform_points(T_world_cam, backproject(np.asarray(depth)[::stride, ::stride], K_sub))


def is_chair(center, size, params: ObstacleParams) -> bool:
    """Whether a box is chair-like: its longer footprint edge within ``chair_extent`` and its top
    outside the bin's band ``bin_top``."""
    top = float(center[2] + size[2] / 2)
    return bool(
        params.chair_extent[0] <= max(size[:2]) <= params.chair_extent[1]
        and not params.bin_top[0] <= top <= params.bin_top[1]
    )


def canonical(center: np.ndarray, size: np.ndarray, yaw: float) -> tuple[np.ndarray, np.ndarray, float]:
    """The same box with its yaw in [-π/4, π/4): a quarter turn swaps the footprint edges."""
    turns = int(np.floor((yaw + np.pi / 4) / (np.pi / 2)))
    size = size.copy()
    if turns % 2:
        size[:2] = size[1::-1]
    return center, size, float(yaw - turns * np.pi / 2)


def deepen(center: np.ndarray, size: np.ndarray, yaw: float, viewpoint, depth: float):
    """The box (center, size, yaw) with its shorter footprint edge grown to ``depth`` (m), away
    from ``viewpoint`` (xy): the side seen stays, the unseen one moves back."""
    axis = int(np.argmin(size[:2]))
    if size[axis] >= depth:
        return center, size, yaw
    u = np.array([np.cos(yaw), np.sin(yaw)]) if axis == 0 else np.array([-np.sin(yaw), np.cos(yaw)])
    away = np.sign(u @ (center[:2] - np.asarray(viewpoint, float)[:2])) or 1.0
    center, size = center.copy(), size.copy()
    center[:2] += away * u * (depth - size[axis]) / 2
    size[axis] = depth
    return center, size, yaw


def obstacle_points(
    points_world: np.ndarray,
    T_world_base: np.ndarray,
    params: ObstacleParams = ObstacleParams(),
    table_pose=None,
    q=None,
) -> tuple[np.ndarray, np.ndarray]:
    """(table points, the other obstacle points), world frame, of a cloud (N, 3): floor and robot
    dropped, voxel-downsampled; with the joint state ``q`` (10-D) the points on the arm dropped too.
    Without ``table_pose`` (x, y, z_top, yaw) no point is the table's."""
    points = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
    points = voxel_downsample(remove_floor_and_robot(points, T_world_base, params), params.voxel)
    if q is not None:
        points = remove_near_segments(points, arm_segments(q), params.self_filter_radius)
    if table_pose is None:
        return np.empty((0, 3)), points
    return split_table(points, table_pose, params)


def detect_obstacles(
    points_world: np.ndarray,
    T_world_base: np.ndarray,
    params: ObstacleParams = ObstacleParams(),
    table_pose=None,
    floor_z: float = 0.0,
    q=None,
) -> list[Box]:
    """Oriented obstacle boxes (world frame) from a cloud (N, 3) in the world frame: a LiDAR sweep,
    optionally with the camera's depth points (:func:`depth_points`) stacked on it
    (:func:`obstacle_points`, then :func:`boxes_from`)."""
    table_points, points = obstacle_points(points_world, T_world_base, params, table_pose, q)
    return boxes_from(table_points, points, T_world_base, params, table_pose, floor_z)


def boxes_from(
    table_points: np.ndarray,
    points: np.ndarray,
    T_world_base: np.ndarray,
    params: ObstacleParams = ObstacleParams(),
    table_pose=None,
    floor_z: float = 0.0,
    remembered: np.ndarray | None = None,
) -> list[Box]:
    """The boxes of :func:`obstacle_points`' output; ``remembered`` (N,) marks the points the latest
    sweep did not return, which ``outlier_radius`` filters (None: none).

    With ``table_pose`` the table's points form the table; without it the table is recognised by
    its size among the clusters. Chair-sized obstacles are refitted with the known chair footprint
    (:func:`fit_known_rectangle`); the others are at least ``min_depth`` deep behind the side seen
    from the base (:func:`deepen`).
    """
    table_fit = None
    if table_pose is not None and len(table_points) >= params.min_points:
        table_fit = fit_table(table_points, table_pose, params, floor_z)
    if remembered is not None:
        points = drop_sparse(points, params.outlier_radius, params.outlier_neighbours, remembered)
    fragments = cluster(points, params.cluster_tolerance)
    fits, backrests = [], []
    for c in merge_fragments(fragments, params):
        if len(c) < params.min_points:
            continue
        center, size, yaw = fit_box(c, floor_z)
        size[:2] = np.maximum(size[:2], params.voxel)  # a downsampled point stands for its voxel
        chair = is_chair(center, size, params)
        known = fit_known_rectangle(footprint(c, 0.02), params.chair_size, yaw_step_deg=2.0) if chair else None
        if known is not None:
            center[:2], size[:2], yaw = known
            z_lo = center[2] - size[2] / 2
            size[2] = max(size[2], floor_z + params.chair_height - z_lo)
            center[2] = z_lo + size[2] / 2
        elif not chair:
            center, size, yaw = deepen(center, size, yaw, T_world_base[:2, 3], params.min_depth)
        fit = canonical(center, size, yaw)
        seat, *back = chair_parts(*fit, c, params) if known is not None else (fit,)
        fits.append(seat)
        backrests.append(back[0] if back else None)
    return label_boxes(fits, params, table_fit, backrests)


def chair_parts(center, size, yaw, points, params: ObstacleParams) -> tuple:
    """A chair's box as its seat (up to ``seat_top``) and its backrest (``backrest_depth`` deep, the
    box's height) along the edge that its points above the seat lie next to; the box alone where
    fewer than ``min_points`` lie above the seat or they are not next to one edge (a backrest
    unseen, or something on the seat). The arm may reach over a seat, not over a backrest."""
    high = points[points[:, 2] > params.seat_top]
    if len(high) < params.min_points:
        return ((center, size, yaw),)
    h = 0.5 * np.asarray(size[:2], float)
    mean = ((high[:, :2] - center[:2]) @ _rot2(yaw)).mean(axis=0)  # in the box's frame
    axis = int(np.argmax(np.abs(mean) / h))
    if abs(mean[axis]) < h[axis] - 2 * params.backrest_depth:
        return ((center, size, yaw),)
    return seat_and_backrest(center, size, yaw, axis, float(np.sign(mean[axis])), params)


def seat_and_backrest(center, size, yaw, axis: int, sign: float, params: ObstacleParams) -> tuple:
    """A chair's box (center, size, yaw) as its seat box up to ``seat_top`` and its backrest box,
    ``backrest_depth`` deep and the box's height, at the edge ``sign`` (+-1) along its ``axis``."""
    z_lo = center[2] - size[2] / 2
    seat = (np.r_[center[:2], z_lo + (params.seat_top - z_lo) / 2], np.r_[size[:2], params.seat_top - z_lo], yaw)
    offset = np.zeros(2)
    offset[axis] = sign * (0.5 * size[axis] - params.backrest_depth / 2)
    back_size = np.array(size, float)
    back_size[axis] = params.backrest_depth
    return seat, (np.r_[center[:2] + _rot2(yaw) @ offset, center[2]], back_size, yaw)


def yaw_difference(a: float, b: float, period: float = np.pi / 2) -> float:
    """|a − b| modulo a box's symmetry ``period`` (π/2 for a rectangle up to edge swap), in [0, period/2]."""
    d = (a - b) % period
    return float(min(d, period - d))
