"""Dirt in the PyBullet world: crumbs the pad pushes, spill particles it pushes and absorbs.

Deliberately not the planner's SDE (``wipe_sim.sde``): here the dirt is physical, so the planner
is tested against a world it was not trained on.

- crumbs: small rigid bodies (one colour, drawn as cubes, colliding as their inscribed spheres)
  that collide with the table, the pad and each other;
- spills: flat square particles (another colour) that collide with the table and the pad but not
  with each other (a liquid film); a particle touching the pad is absorbed (removed from the
  world) by a Poisson process of rate ``lam`` per second, the same law as the λ of eq. (1).

Particles at rest fall asleep (Bullet deactivation), so only the dirt near the pad costs solver
time. The true dirt mask (:func:`rasterize_mask`) marks the 64x64 cells of DESIGN.md's mask
convention that a particle's footprint covers; it is not inflated.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet as p

from wipe_sim.scenes import sample_scene
from wipe_sim.sde import SDEParams

TASKS = ("crumbs", "spills")
MASK_RES = 64


@dataclass(frozen=True)
class DirtParams:
    """Sizes, colours and physics of the dirt particles."""

    n_crumbs: int = 300
    """Number of crumbs of a random scene."""
    n_spills: int = 250
    """Number of spill particles of a random scene."""
    crumb_size: float = 0.01
    """Edge of a crumb cube [m]."""
    crumb_mass: float = 0.002
    """Mass of a crumb [kg]."""
    spill_size: tuple[float, float, float] = (0.02, 0.02, 0.003)
    """Spill particle box (x, y, z) [m]: flat."""
    spill_mass: float = 0.001
    """Mass of a spill particle [kg]."""
    crumb_rgba: tuple[float, float, float, float] = (0.95, 0.75, 0.05, 1.0)
    """Crumb colour: saturated yellow (HSV hue ~ 48 deg)."""
    spill_rgba: tuple[float, float, float, float] = (0.55, 0.05, 0.65, 1.0)
    """Spill colour: saturated purple (HSV hue ~ 292 deg)."""
    lam: float = 2.0
    """λ: absorption rate of a spill particle touching the pad [1/s] (paper: λ = 2 for spills)."""
    friction: float = 0.6
    """Lateral friction coefficient of the particles."""
    rolling_friction: float = 0.01
    """Rolling and spinning friction of the particles (stops crumbs rolling)."""

    def half_extents(self, task: str) -> np.ndarray:
        """Half sizes (x, y, z) of a particle of ``task`` [m]."""
        size = (self.crumb_size,) * 3 if task == "crumbs" else self.spill_size
        return 0.5 * np.asarray(size, dtype=float)


def check_task(task: str) -> str:
    """``task`` if it is one of :data:`TASKS`, else a ValueError naming the choices."""
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}: expected one of {TASKS}")
    return task


def sample_positions(
    task: str,
    rng: np.random.Generator,
    n: int,
    table_size: tuple[float, float],
    min_distance: float = 0.0,
    kind: str = "mixture",
) -> np.ndarray:
    """Random dirt positions (m, 2) in the table frame, m <= n: the scenes of ``wipe_sim.scenes``.

    Candidates closer than ``min_distance`` to an accepted one are dropped (crumbs must not start
    inside each other), so a very dense scene may come back with fewer than ``n`` particles.
    """
    params = SDEParams(table_w=float(table_size[0]), table_h=float(table_size[1]))
    margin = 0.5 * max(min_distance, 0.01)
    candidates = sample_scene(kind, rng, 10 * n if min_distance > 0 else n, params)
    candidates = candidates[np.all((candidates > margin) & (candidates < np.asarray(table_size) - margin), axis=1)]
    if min_distance <= 0:
        return candidates[:n]
    # Greedy thinning on a hash grid of cell = min_distance (hand-written: scipy's KD-tree has no
    # incremental insert, and n is a few hundred).
    cells: dict[tuple[int, int], list[np.ndarray]] = {}
    kept: list[np.ndarray] = []
    for pt in candidates:
        cx, cy = (pt // min_distance).astype(int)
        near = [q for i in (-1, 0, 1) for j in (-1, 0, 1) for q in cells.get((cx + i, cy + j), ())]
        if all(np.hypot(*(pt - q)) >= min_distance for q in near):
            kept.append(pt)
            cells.setdefault((cx, cy), []).append(pt)
            if len(kept) == n:
                break
    return np.asarray(kept).reshape(-1, 2)


def footprint_points(xy: np.ndarray, yaw: np.ndarray, half_xy: np.ndarray, k: int = 4) -> np.ndarray:
    """(m k², 2) points spread over the rectangular footprints of m particles (centres ``xy``)."""
    s = (np.arange(k) + 0.5) / k * 2.0 - 1.0
    offsets = np.stack(np.meshgrid(s * half_xy[0], s * half_xy[1]), -1).reshape(-1, 2)  # (k², 2)
    c, sn = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    return np.stack(
        [
            xy[:, None, 0] + c * offsets[:, 0] - sn * offsets[:, 1],
            xy[:, None, 1] + sn * offsets[:, 0] + c * offsets[:, 1],
        ],
        -1,
    ).reshape(-1, 2)


def rasterize_mask(points: np.ndarray, table_size: tuple[float, float], res: int = MASK_RES) -> np.ndarray:
    """The (res, res) mono8 mask of DESIGN.md: cell (r, c) covers x ∈ [c w̄/res, (c+1) w̄/res),
    y ∈ [r h̄/res, (r+1) h̄/res); 255 where any of the table-frame ``points`` (m, 2) falls."""
    mask = np.zeros((res, res), dtype=np.uint8)
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    cols = np.floor(points[:, 0] / table_size[0] * res).astype(int)
    rows = np.floor(points[:, 1] / table_size[1] * res).astype(int)
    inside = (cols >= 0) & (cols < res) & (rows >= 0) & (rows < res)
    mask[rows[inside], cols[inside]] = 255
    return mask


class Dirt:
    """The dirt bodies of one task in a PyBullet client."""

    # Spill particles get a collision group of their own, left out of their own mask: they ignore
    # each other (a film) and still collide with everything else (Bullet's default groups are
    # 1 = dynamic, 2 = static, with masks that include this bit).
    GROUP_SPILL = 1 << 5
    MASK_SPILL = 0xFFFF & ~GROUP_SPILL

    def __init__(
        self, client: int, task: str, positions_world: np.ndarray, params: DirtParams, rng: np.random.Generator
    ):
        self.client, self.task, self.params, self.rng = client, check_task(task), params, rng
        self.half = params.half_extents(task)
        positions_world = np.asarray(positions_world, dtype=float).reshape(-1, 3)
        self.ids: list[int] = []
        self.live: list[int] = []
        self.absorbed = 0
        if len(positions_world) == 0:
            return
        crumbs = task == "crumbs"
        rgba = params.crumb_rgba if crumbs else params.spill_rgba
        # A crumb collides as a sphere inscribed in its cube: one contact point per touch instead of
        # up to four, which makes pushing a pile of crumbs ~4x cheaper; rolling friction keeps it
        # from rolling away. It is drawn as the cube (12 triangles: cheap to render).
        if crumbs:
            shape = p.createCollisionShape(p.GEOM_SPHERE, radius=float(self.half[0]), physicsClientId=client)
        else:
            shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=self.half.tolist(), physicsClientId=client)
        visual = p.createVisualShape(p.GEOM_BOX, halfExtents=self.half.tolist(), rgbaColor=rgba, physicsClientId=client)
        yaws = rng.uniform(0, np.pi / 2, len(positions_world))
        ids = p.createMultiBody(
            baseMass=params.crumb_mass if crumbs else params.spill_mass,
            baseCollisionShapeIndex=shape,
            baseVisualShapeIndex=visual,
            batchPositions=positions_world.tolist(),
            useMaximalCoordinates=True,
            physicsClientId=client,
        )
        self.ids = [ids] if isinstance(ids, int) else list(ids)
        for body, yaw in zip(self.ids, yaws):
            pos, _ = p.getBasePositionAndOrientation(body, physicsClientId=client)
            p.resetBasePositionAndOrientation(body, pos, p.getQuaternionFromEuler((0, 0, yaw)), physicsClientId=client)
            p.changeDynamics(
                body,
                -1,
                lateralFriction=params.friction,
                rollingFriction=params.rolling_friction,
                spinningFriction=params.rolling_friction,
                activationState=p.ACTIVATION_STATE_ENABLE_SLEEPING,
                physicsClientId=client,
            )
            # Start asleep, resting on the table: a touch by the pad (or a neighbour) wakes it.
            p.changeDynamics(body, -1, activationState=p.ACTIVATION_STATE_SLEEP, physicsClientId=client)
            if not crumbs:
                p.setCollisionFilterGroupMask(body, -1, self.GROUP_SPILL, self.MASK_SPILL, physicsClientId=client)

        self.live = list(self.ids)  # the bodies still simulated (the rest lie settled off the table)

    def __len__(self) -> int:
        return len(self.ids)

    def _states(self, bodies: list[int]) -> list:
        return [p.getBasePositionAndOrientation(b, physicsClientId=self.client) for b in bodies]

    def live_positions(self) -> np.ndarray:
        """World positions (k, 3) of the particles still simulated, in the order of ``live``."""
        return np.array([s[0] for s in self._states(self.live)]).reshape(-1, 3)

    def settle(self, indices: np.ndarray, positions_world: np.ndarray) -> None:
        """Lay the live particles ``indices`` (into ``live``) at ``positions_world`` (k, 3), flat, and
        take them out of the physics: no collisions, asleep. They stay in the world (poses, counts)."""
        c = self.client
        for i, xyz in zip(indices, np.asarray(positions_world, float)):
            body = self.live[i]
            _, q = p.getBasePositionAndOrientation(body, physicsClientId=c)
            yaw = p.getEulerFromQuaternion(q)[2]
            p.setCollisionFilterGroupMask(body, -1, 0, 0, physicsClientId=c)
            p.resetBasePositionAndOrientation(
                body, xyz.tolist(), p.getQuaternionFromEuler((0, 0, yaw)), physicsClientId=c
            )
            p.resetBaseVelocity(body, (0, 0, 0), (0, 0, 0), physicsClientId=c)
            p.changeDynamics(body, -1, activationState=p.ACTIVATION_STATE_SLEEP, physicsClientId=c)
        gone = {self.live[i] for i in indices}
        self.live = [b for b in self.live if b not in gone]

    def poses(self) -> tuple[np.ndarray, np.ndarray]:
        """World positions (m, 3) and yaws (m,) of the particles still in the world."""
        if not self.ids:
            return np.zeros((0, 3)), np.zeros(0)
        states = self._states(self.ids)
        pos = np.array([s[0] for s in states])
        yaw = np.array([p.getEulerFromQuaternion(s[1])[2] for s in states])
        return pos, yaw

    def absorb(self, touching: set[int], dt: float) -> int:
        """Remove each spill particle of ``touching`` with probability 1 - exp(-λ dt); how many went."""
        if self.task != "spills" or not touching:
            return 0
        candidates = [b for b in self.ids if b in touching]
        gone = [b for b, u in zip(candidates, self.rng.random(len(candidates))) if u < -np.expm1(-self.params.lam * dt)]
        for body in gone:
            p.removeBody(body, physicsClientId=self.client)
        if gone:
            gone_set = set(gone)
            self.ids = [b for b in self.ids if b not in gone_set]
            self.live = [b for b in self.live if b not in gone_set]
            self.absorbed += len(gone)
        return len(gone)
