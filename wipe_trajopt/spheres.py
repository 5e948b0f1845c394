"""Sphere cover of the robot and the self-collision pairs that can meet (paper eq. 8).

The cover is computed from the URDF's collision geometry (read through Pinocchio/coal, the same
file PyBullet loads): each link's collision surface is sampled and split
into the cells of a grid aligned with its principal axes, and each cell becomes one sphere
(p_i(x), r_i) fixed to the link, its radius the largest distance to the cell's points plus a
margin. A link gets the coarsest grid whose radii are all below ``r_max``. Nothing about the
robot's shape is typed here.

Self-collision pairs (eq. 8) are found as MoveIt's setup assistant does: sample configurations
within the joint limits, drop pairs of the same or adjacent links, pairs that overlap in most
samples (structurally in contact) and pairs that never come within ``margin`` of touching.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin

from .kinematics import Chain, points_function


@dataclass(frozen=True, eq=False)
class SphereCover:
    """m spheres: their link, centre in the link frame, radius r_i, and the self-collision pairs."""

    links: tuple[str, ...]
    centres: np.ndarray  # (m, 3) in the link frame
    r: np.ndarray  # (m,) radii r_i
    pairs: np.ndarray  # (P, 2) index pairs (i, j) constrained by eq. (8)
    function: ca.Function  # x -> (3, m) world centres p_i(x)

    def indices(self, link: str) -> np.ndarray:
        return np.array([i for i, name in enumerate(self.links) if name == link], dtype=int)

    def centres_np(self, X: np.ndarray) -> np.ndarray:
        """World centres for a batch of states X (K, n) -> (K, m, 3)."""
        F = self.function.map(X.shape[0])
        return np.array(F(X.T)).reshape(3, X.shape[0], -1).transpose(1, 2, 0)


def _surface_points(geometry, n: int = 12) -> np.ndarray:
    """Points on a coal collision shape's surface, in the shape's own frame."""
    if hasattr(geometry, "num_vertices"):  # mesh (BVH model)
        return np.array([geometry.vertex(i) for i in range(geometry.num_vertices)])
    if hasattr(geometry, "halfSide"):  # box: a grid on the six faces
        h = np.asarray(geometry.halfSide)
        g = np.linspace(-1.0, 1.0, n)
        a, b = np.meshgrid(g, g)
        pts = []
        for ax in range(3):
            u, v = [i for i in range(3) if i != ax]
            for s in (-1.0, 1.0):
                P = np.zeros((a.size, 3))
                P[:, ax], P[:, u], P[:, v] = s, a.ravel(), b.ravel()
                pts.append(P * h)
        return np.vstack(pts)
    if hasattr(geometry, "halfLength"):  # cylinder or capsule along z: rings, cap disks, poles
        rad, hl = geometry.radius, geometry.halfLength
        t = np.linspace(0, 2 * np.pi, 4 * n, endpoint=False)
        ring = np.c_[np.cos(t), np.sin(t)]
        disk = np.vstack([s * ring for s in np.linspace(0, rad, n)])
        pole = hl + (rad if type(geometry).__name__ == "Capsule" else 0.0)
        return np.vstack(
            [np.c_[np.tile(rad * ring, (n, 1)), np.repeat(np.linspace(-hl, hl, n), len(ring))]]
            + [np.c_[disk, np.full(len(disk), s * hl)] for s in (-1, 1)]
            + [[[0, 0, -pole], [0, 0, pole]]]
        )
    if hasattr(geometry, "radius"):  # sphere
        d = np.random.default_rng(0).normal(size=(200, 3))
        return geometry.radius * d / np.linalg.norm(d, axis=1, keepdims=True)
    raise ValueError(f"unsupported collision geometry {type(geometry).__name__}")


def _grid_spheres(points: np.ndarray, size: float, margin: float):
    """One sphere per cell of a grid of cell ``size`` aligned with the points' principal axes."""
    mu = points.mean(axis=0)
    V = np.linalg.svd(points - mu, full_matrices=False)[2]
    s = (points - mu) @ V.T
    lo, ext = s.min(axis=0), np.ptp(s, axis=0)
    n = np.maximum(1, np.ceil(ext / size - 1e-9)).astype(int)
    cell = np.minimum(((s - lo) / np.maximum(ext, 1e-12) * n).astype(int), n - 1)
    keys, lab = np.unique(cell, axis=0, return_inverse=True)
    c, r = [], []
    for k in range(len(keys)):
        q = s[lab.ravel() == k]
        ck = 0.5 * (q.min(axis=0) + q.max(axis=0))
        c.append(mu + ck @ V)
        r.append(np.linalg.norm(q - ck, axis=1).max() + margin)
    return np.array(c), np.array(r)


def _cover(points: np.ndarray, r_max: float, n_max: int, margin: float):
    """Fewest grid spheres with radius <= r_max (at most n_max) covering ``points``.

    Cells of a grid aligned with the principal axes shrink until every sphere's radius is below
    r_max: long links get a row of spheres, flat bodies a layer.
    """
    best = None
    for size in np.ptp(points, axis=0).max() / np.arange(1, 4 * n_max):
        c, r = _grid_spheres(points, size, margin)
        if len(r) > n_max:
            break
        best = (c, r)
        if r.max() <= r_max:
            break
    return best


def sphere_cover(
    chain: Chain,
    urdf: str | None = None,
    r_max: float = 0.16,
    n_max: int = 8,
    margin: float = 0.01,
    n_samples: int = 2000,
    pair_margin: float = 0.02,
    seed: int = 0,
) -> SphereCover:
    """The robot's sphere cover and self-collision pairs, computed from its URDF."""
    urdf = urdf or chain.urdf
    model = chain._model
    geom = pin.buildGeomFromUrdf(model, urdf, pin.COLLISION, package_dirs=[str(Path(urdf).parent)])
    data = model.createData()
    pin.framesForwardKinematics(model, data, chain.pin_q(np.zeros(len(chain.joint_names))))
    per_link: dict[str, list[np.ndarray]] = {}
    for obj in geom.geometryObjects:
        link = model.frames[obj.parentFrame].name
        fMg = data.oMf[obj.parentFrame].inverse() * data.oMi[obj.parentJoint] * obj.placement
        pts = _surface_points(obj.geometry)  # coal meshes are loaded with the URDF scale applied
        per_link.setdefault(link, []).append(pts @ fMg.rotation.T + fMg.translation)  # link frame
    links, centres, radii = [], [], []
    for link, pts in per_link.items():
        pts = np.vstack(pts)
        c, r = _cover(pts, r_max, n_max, margin)
        if chain.frame_home(link)[1] <= 3:  # carried by the planar base only: z and tilt never change
            c2, r2 = _cover(pts[:, :2], r_max, n_max, margin)
            z_lo, z_hi = pts[:, 2].min(), pts[:, 2].max()
            if z_hi - z_lo <= 3 * r2.max():  # a flat body (the base): vertical cylinders of radius r2,
                # as spheres touching its top; against floor-standing boxes only their xy radius acts
                c, r = np.c_[c2, np.full(len(r2), max(z_hi - r2.max(), 0.5 * (z_lo + z_hi)))], r2
        links += [link] * len(r)
        centres.append(c)
        radii.append(r)
    centres, radii = np.vstack(centres), np.concatenate(radii)
    function = points_function(chain, list(zip(links, centres)), "sphere_centres")
    pairs = _self_collision_pairs(chain, model, links, radii, function, n_samples, pair_margin, seed)
    return SphereCover(tuple(links), centres, radii, pairs, function)


def _adjacent(model: pin.Model, a: str, b: str) -> bool:
    """Same link, or links joined by one joint (possibly through fixed joints)."""
    ja, jb = model.frames[model.getFrameId(a)].parentJoint, model.frames[model.getFrameId(b)].parentJoint
    return ja == jb or model.parents[ja] == jb or model.parents[jb] == ja


def _self_collision_pairs(chain, model, links, r, function, n_samples, pair_margin, seed) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(chain.lower), chain.lower, -np.pi)
    hi = np.where(np.isfinite(chain.upper), chain.upper, np.pi)
    X = rng.uniform(lo, hi, size=(n_samples, len(lo)))
    P = np.array(function.map(n_samples)(X.T)).reshape(3, n_samples, -1).transpose(1, 2, 0)
    i, j = np.triu_indices(len(links), k=1)
    gap = np.linalg.norm(P[:, i] - P[:, j], axis=2) - (r[i] + r[j])  # eq. (8) slack per sample
    keep = [
        k
        for k in range(len(i))
        if not _adjacent(model, links[i[k]], links[j[k]])
        and gap[:, k].min() < pair_margin  # can meet
        and np.mean(gap[:, k] < 0) < 0.5  # not structurally overlapping
    ]
    return np.c_[i[keep], j[keep]].astype(int)
