"""Obstacle boxes from a LiDAR point cloud: the obstacles 𝒪 of paper §III step 1 and Fig. 5.

The trajectory optimizer (§V, eq. 9) needs every obstacle as a polytope {p : A(p − c) ≤ b}; we
give it oriented bounding boxes. From a cloud in the world frame: drop the floor and the points on
the robot, voxel-downsample, cluster by Euclidean connectivity, fit to each cluster the
minimum-area rectangle of its xy-footprint (an oriented box; obstacles stand upright) with the
z-extent of its points down to the floor, and name the box whose footprint matches the table
``table`` and the others ``chair_<i>`` (or ``obstacle_<i>`` when a box is neither table- nor
chair-sized). Pure numpy / scipy / OpenCV: no ROS here.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree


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
    """Two points closer than this (m) belong to the same obstacle."""
    min_points: int = 10
    """Clusters with fewer (downsampled) points are noise."""
    robot_radius: float = 0.45
    """Points within this horizontal distance (m) of the base centre are the robot itself."""
    robot_height: float = 2.0
    """…up to this height (m) above the floor."""
    table_size: tuple[float, float] = (1.0, 1.0)
    """Footprint (w̄, h̄) of the table (m), to recognise its box."""
    table_tolerance: float = 0.15
    """A box whose footprint edges match the table's within this (m) is the table."""
    chair_max_extent: float = 0.9
    """Boxes whose longer footprint edge is at most this (m) are chairs; larger ones are obstacles."""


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
    """Drop non-finite points, the floor (z ≤ floor_height) and a vertical cylinder around the base."""
    points = points[np.all(np.isfinite(points), axis=1)]
    d_xy = np.linalg.norm(points[:, :2] - T_world_base[:2, 3], axis=1)
    on_robot = (d_xy <= params.robot_radius) & (points[:, 2] <= params.robot_height)
    return points[(points[:, 2] > params.floor_height) & ~on_robot]


def cluster(points: np.ndarray, tolerance: float, min_points: int = 1) -> list[np.ndarray]:
    """Euclidean clusters: connected components of the graph linking points closer than ``tolerance``.

    The same clustering PCL's EuclideanClusterExtraction does, built from scipy's k-d tree and
    sparse-graph components (no scikit-learn in the environment). Largest cluster first.
    """
    if len(points) == 0:
        return []
    pairs = cKDTree(points).query_pairs(tolerance, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(points),) * 2)
    _, labels = connected_components(graph, directed=False)
    clusters = [points[labels == k] for k in np.unique(labels)]
    return sorted((c for c in clusters if len(c) >= min_points), key=len, reverse=True)


def fit_box(points: np.ndarray, floor_z: float = 0.0) -> tuple[np.ndarray, np.ndarray, float]:
    """Oriented box of a cluster: minimum-area xy rectangle (cv2.minAreaRect), z from floor to top.

    The yaw is brought into [-π/4, π/4) by swapping the edges, since a rectangle's yaw is only
    defined modulo π/2; ``size[0]`` is the edge along the box's own x axis.
    """
    (cx, cy), (sx, sy), angle = cv2.minAreaRect(points[:, :2].astype(np.float32))
    yaw = np.deg2rad(angle)
    turns = int(np.floor((yaw + np.pi / 4) / (np.pi / 2)))
    yaw -= turns * np.pi / 2
    if turns % 2:
        sx, sy = sy, sx
    z_lo, z_hi = min(floor_z, points[:, 2].min()), points[:, 2].max()
    return np.array([cx, cy, 0.5 * (z_lo + z_hi)]), np.array([sx, sy, z_hi - z_lo]), float(yaw)


def label_boxes(fits, params: ObstacleParams) -> list[Box]:
    """Name the fitted boxes: the one matching the table footprint best is ``table``, the rest chairs.

    ``fits`` is a list of ``(center, size, yaw)``. Chairs are numbered by distance from the table
    centre (or from the origin when no table was seen), so ids are stable while the scene is.
    """
    table_edges = np.sort(np.asarray(params.table_size, dtype=float))
    errors = [np.max(np.abs(np.sort(size[:2]) - table_edges)) for _, size, _ in fits]
    table_idx = int(np.argmin(errors)) if fits and min(errors) <= params.table_tolerance else None
    ref = fits[table_idx][0][:2] if table_idx is not None else np.zeros(2)
    boxes = [Box("table", *fits[table_idx])] if table_idx is not None else []
    others = sorted((f for i, f in enumerate(fits) if i != table_idx), key=lambda f: np.linalg.norm(f[0][:2] - ref))
    n_chair = n_other = 0
    for center, size, yaw in others:
        if max(size[:2]) <= params.chair_max_extent:
            boxes.append(Box(f"chair_{n_chair}", center, size, yaw))
            n_chair += 1
        else:
            boxes.append(Box(f"obstacle_{n_other}", center, size, yaw))
            n_other += 1
    return boxes


def detect_obstacles(points_world: np.ndarray, T_world_base: np.ndarray,
                     params: ObstacleParams = ObstacleParams(), floor_z: float = 0.0) -> list[Box]:
    """Oriented obstacle boxes (world frame) from a LiDAR cloud (N, 3) already in the world frame."""
    points = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
    points = voxel_downsample(remove_floor_and_robot(points, T_world_base, params), params.voxel)
    clusters = cluster(points, params.cluster_tolerance, params.min_points)
    return label_boxes([fit_box(c, floor_z) for c in clusters], params)


def yaw_difference(a: float, b: float, period: float = np.pi / 2) -> float:
    """|a − b| modulo a box's symmetry ``period`` (π/2 for a rectangle up to edge swap), in [0, period/2]."""
    d = (a - b) % period
    return float(min(d, period - d))
