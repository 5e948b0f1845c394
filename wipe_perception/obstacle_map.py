"""Obstacle points that outlive one sweep: a voxel stays occupied until a later ray passes through it.

One sweep sees what its view allows: the bin vanishes behind the table when the base is on the
far side, and a chair seen edge-on is fitted off its place. The planners take the latest
/perception/obstacles, so the node keeps the obstacle points of every sweep in voxels
(:class:`ObstacleMemory`) and fits the boxes to all of them:

- each sweep marks the voxels of its returns (floor, robot and arm dropped) occupied;
- a voxel that a ray of the sweep crosses before its return is seen free and is cleared, unless
  the same sweep also returned from it (the obstacle layer of a costmap clears by ray tracing the same way);
- the voxels the robot occupies now (its base, its arm) are free.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from scipy.spatial import cKDTree


class ObstacleMemory:
    """Occupied voxels (edge ``voxel``, m) of obstacle returns, world frame, one point (the latest) each."""

    def __init__(self, voxel: float = 0.02, max_range: float = 6.0):
        if voxel <= 0:
            raise ValueError(f"voxel must be > 0 m, got {voxel}")
        self.voxel, self.max_range = float(voxel), float(max_range)
        self.keys = np.empty(0, np.int64)  # sorted
        self.points = np.empty((0, 3))
        self.remembered = np.empty(0, bool)  # per point: not returned by the latest sweep

    def clear(self) -> None:
        self.keys, self.points, self.remembered = np.empty(0, np.int64), np.empty((0, 3)), np.empty(0, bool)

    def _key(self, points: np.ndarray) -> np.ndarray:
        ijk = np.floor(points / self.voxel).astype(np.int64) + (1 << 20)  # ±20 km at 2 cm
        return (ijk[:, 0] << 42) | (ijk[:, 1] << 21) | ijk[:, 2]

    def update(
        self, returns: np.ndarray, rays: list[tuple[np.ndarray, np.ndarray]], robot: Callable[[np.ndarray], np.ndarray]
    ) -> np.ndarray:
        """Fuse one sweep; return the remembered points (K, 3) (``remembered`` marks those the sweep
        did not return).

        ``returns``: the sweep's obstacle points (N, 3) (floor, robot and arm dropped); ``rays``:
        (origin (3,), ends (M, 3)) per sensor, every return of the sweep, to clear along;
        ``robot``: which of some points (N, 3) the robot occupies now (boolean (N,)): they are cleared
        (:func:`wipe_perception.obstacles.on_robot`).
        """
        returns = np.asarray(returns, float).reshape(-1, 3)
        new_keys = self._key(returns)
        free = np.concatenate(
            [self._crossed(np.asarray(o, float), np.asarray(e, float).reshape(-1, 3)) for o, e in rays]
            or [np.empty(0, np.int64)]
        )
        keep = ~np.isin(self.keys, free) & ~np.isin(self.keys, new_keys)
        keep &= ~np.asarray(robot(self.points), bool)
        keys = np.concatenate((self.keys[keep], new_keys))
        points = np.concatenate((self.points[keep], returns))
        keys, first = np.unique(keys[::-1], return_index=True)  # one point per voxel, the newest
        self.keys, self.points = keys, points[::-1][first]
        self.remembered = ~np.isin(keys, new_keys)
        return self.points

    def _crossed(self, origin: np.ndarray, ends: np.ndarray) -> np.ndarray:
        """Keys of the remembered voxels that a ray origin → end passes (within one voxel of the
        voxel's point) and ends more than 1.5 voxels beyond: seen free."""
        if len(self.keys) == 0 or len(ends) == 0:
            return np.empty(0, np.int64)
        ray = ends - origin
        r_ray = np.linalg.norm(ray, axis=1)
        ok = (r_ray > 1e-6) & (r_ray <= self.max_range)
        ray, r_ray = ray[ok] / r_ray[ok, None], r_ray[ok]
        rel = self.points - origin
        r_vox = np.linalg.norm(rel, axis=1)
        near = (r_vox > 1e-6) & (r_vox <= self.max_range)
        if not near.any() or len(ray) == 0:
            return np.empty(0, np.int64)
        idx = np.flatnonzero(near)
        # nearest ray by direction; the chord between unit vectors ≈ the angle (rad)
        angle, j = cKDTree(ray).query(rel[idx] / r_vox[idx, None], distance_upper_bound=np.inf)
        passed = (angle * r_vox[idx] < self.voxel) & (r_ray[j] > r_vox[idx] + 1.5 * self.voxel)
        return self.keys[idx[passed]]
