"""Initial particle distributions μ_0 of the wiping tasks: the paper's (§VI) and the shapes of
real tables.

Families (positions in the ``table`` frame, metres; sizes are fractions of the table so the same
scenes scale to other tables):

- ``gaussian``: one Gaussian blob, the training distribution of Fig. 6;
- ``mixture``: 2-4 smaller Gaussians, the "multiple unclean table areas" of Fig. 8;
- ``scatter``: uniform over the whole table or over a rotated rectangle of it;
- ``streak``: 1-3 straight streaks of any width;
- ``edge``: 1-3 clusters against an edge or in a corner;
- ``ring``: an arc or a full ring;
- ``clusters``: 2-5 tight clusters far apart;
- ``sparse``: a few particles (3-30), scattered or in small clumps.

:data:`TRAIN_SCENES` are trained on; :data:`HELD_OUT_SCENES` never are (they test generalization).
Every particle starts on the table: a sample that falls outside T is redrawn from its own scene.

Particle counts: :func:`sample_scenes` gives ``n_particles`` per scene; :func:`sample_mix` draws
a count per scene in ``count_range`` and pads the rows to the largest count with NaN, which
:mod:`wipe_sim.env` reads as absent particles.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from wipe_sim.sde import SDEParams, on_table

SCENES = ("gaussian", "mixture", "scatter", "streak", "edge", "ring", "clusters", "sparse")
TRAIN_SCENES = ("gaussian", "mixture", "scatter", "streak", "edge")
HELD_OUT_SCENES = ("ring", "clusters", "sparse")
MIXES = {"train": TRAIN_SCENES, "held_out": HELD_OUT_SCENES, "all": SCENES}
"""names of scene mixes: each scene of a mix is drawn from one of its families, chosen uniformly"""
SPARSE_COUNT = (3, 30)
"""particles of a ``sparse`` scene (inclusive range), whatever the requested count"""


@dataclass(frozen=True)
class SceneParams:
    """Ranges of the random scene parameters, as fractions of the table size (uniform draws)."""

    gaussian_mean: tuple[float, float] = (0.25, 0.75)
    """Range of each coordinate of the blob centre (fraction of w̄, h̄)."""
    gaussian_std: tuple[float, float] = (0.05, 0.15)
    """Range of each principal standard deviation of the blob (fraction of min(w̄, h̄))."""
    mixture_components: tuple[int, int] = (2, 4)
    """Smallest and largest number of blobs of a mixture (inclusive)."""
    mixture_mean: tuple[float, float] = (0.15, 0.85)
    """Range of each coordinate of a mixture blob's centre (fraction of w̄, h̄)."""
    mixture_std: tuple[float, float] = (0.02, 0.07)
    """Range of each principal standard deviation of a mixture blob (fraction of min(w̄, h̄))."""
    streak_length: tuple[float, float] = (0.2, 0.8)
    """Length of a streak (fraction of min(w̄, h̄))."""
    streak_width: tuple[float, float] = (0.003, 0.06)
    """Standard deviation across a streak (fraction of min(w̄, h̄))."""
    edge_offset: tuple[float, float] = (0.0, 0.08)
    """Distance of an edge cluster's centre from its edge(s) (fraction of min(w̄, h̄))."""
    ring_radius: tuple[float, float] = (0.1, 0.35)
    """Radius of a ring (fraction of min(w̄, h̄))."""
    ring_width: tuple[float, float] = (0.005, 0.03)
    """Radial standard deviation of a ring (fraction of min(w̄, h̄))."""
    cluster_std: tuple[float, float] = (0.01, 0.04)
    """Standard deviation of a far-apart cluster (fraction of min(w̄, h̄))."""
    cluster_separation: float = 0.35
    """Smallest distance between far-apart clusters (fraction of min(w̄, h̄))."""


def _gaussian_family(
    kind: str, rng: np.random.Generator, num: int, n_particles: int, params: SDEParams, scene: SceneParams
) -> np.ndarray:
    """``gaussian`` and ``mixture`` scenes (num, n, 2), vectorized over the scenes."""
    if kind == "gaussian":
        C, mean_rng, std_rng = 1, scene.gaussian_mean, scene.gaussian_std
        n_comp = np.ones(num, dtype=int)
    else:
        C, mean_rng, std_rng = scene.mixture_components[1], scene.mixture_mean, scene.mixture_std
        n_comp = rng.integers(scene.mixture_components[0], scene.mixture_components[1] + 1, size=num)
    size = np.array([params.table_w, params.table_h])
    means = rng.uniform(*mean_rng, size=(num, C, 2)) * size
    # Each blob: principal standard deviations and a random orientation, chol = R(φ) diag(σ).
    stds = rng.uniform(*std_rng, size=(num, C, 2)) * params.L
    phi = rng.uniform(0.0, np.pi, size=(num, C))
    rot = np.stack([np.cos(phi), -np.sin(phi), np.sin(phi), np.cos(phi)], -1).reshape(num, C, 2, 2)
    chol = rot * stds[..., None, :]
    weights = rng.dirichlet(np.ones(C), size=num) * (np.arange(C) < n_comp[:, None])
    cum = np.cumsum(weights / weights.sum(1, keepdims=True), axis=1)
    comp = np.minimum((rng.random((num, n_particles, 1)) > cum[:, None, :]).sum(-1), n_comp[:, None] - 1)
    mu = np.take_along_axis(means, comp[..., None], axis=1)  # (num, n, 2)
    A = np.take_along_axis(chol, comp[..., None, None], axis=1)  # (num, n, 2, 2)
    positions = np.empty((num, n_particles, 2))
    todo = np.ones((num, n_particles), dtype=bool)
    while todo.any():  # truncate to T
        xi = rng.standard_normal((int(todo.sum()), 2))
        positions[todo] = mu[todo] + np.einsum("kij,kj->ki", A[todo], xi)
        todo[todo] = ~on_table(positions[todo], params)
    return positions


def _unit(phi) -> np.ndarray:
    return np.stack([np.cos(phi), np.sin(phi)], -1)


def _blobs(rng: np.random.Generator, centres: np.ndarray, stds: np.ndarray) -> Callable[[int], np.ndarray]:
    """Points from isotropic blobs (C, 2) of std (C,), each point from a uniformly chosen blob."""

    def draw(k: int) -> np.ndarray:
        c = rng.integers(len(centres), size=k)
        return centres[c] + stds[c, None] * rng.standard_normal((k, 2))

    return draw


def _scatter(rng, size, L, s: SceneParams):
    if rng.random() < 0.3:  # the whole table
        return lambda k: rng.uniform(0.0, 1.0, (k, 2)) * size
    centre = rng.uniform(0.2, 0.8, 2) * size
    half = rng.uniform(0.1, 0.4, 2) * L
    phi = rng.uniform(0, np.pi)
    u, v = _unit(phi), _unit(phi + np.pi / 2)
    return lambda k: centre + rng.uniform(-1, 1, (k, 1)) * half[0] * u + rng.uniform(-1, 1, (k, 1)) * half[1] * v


def _streak(rng, size, L, s: SceneParams):
    C = rng.integers(1, 4)
    centres = rng.uniform(0.15, 0.85, (C, 2)) * size
    dirs = _unit(rng.uniform(0, np.pi, C))
    lengths = rng.uniform(*s.streak_length, C) * L
    widths = rng.uniform(*s.streak_width, C) * L

    def draw(k: int) -> np.ndarray:
        c = rng.integers(C, size=k)
        along = rng.uniform(-0.5, 0.5, k) * lengths[c]
        across = rng.standard_normal(k) * widths[c]
        return centres[c] + along[:, None] * dirs[c] + across[:, None] * dirs[c][:, ::-1] * [-1, 1]

    return draw


def _edge(rng, size, L, s: SceneParams):
    C = rng.integers(1, 4)
    centres = rng.uniform(0.1, 0.9, (C, 2)) * size
    for c in range(C):
        offsets = rng.uniform(*s.edge_offset, 2) * L
        far = rng.integers(2, size=2)  # the near or the far edge, per axis
        corner = rng.random() < 0.5
        for k in (0, 1) if corner else (rng.integers(2),):
            centres[c, k] = size[k] - offsets[k] if far[k] else offsets[k]
    return _blobs(rng, centres, rng.uniform(*s.mixture_std, C) * L)


def _ring(rng, size, L, s: SceneParams):
    radius = rng.uniform(*s.ring_radius) * L
    centre = rng.uniform(0.5 - 0.2, 0.5 + 0.2, 2) * size
    start, span = rng.uniform(0, 2 * np.pi), rng.uniform(np.pi / 3, 2 * np.pi)
    width = rng.uniform(*s.ring_width) * L
    return lambda k: centre + (radius + width * rng.standard_normal((k, 1))) * _unit(start + span * rng.random(k))


def _clusters(rng, size, L, s: SceneParams):
    C = rng.integers(2, 6)
    centres = [rng.uniform(0.1, 0.9, 2) * size]
    while len(centres) < C:
        for _ in range(100):
            c = rng.uniform(0.1, 0.9, 2) * size
            if min(np.linalg.norm(c - p) for p in centres) >= s.cluster_separation * L:
                centres.append(c)
                break
        else:
            break  # no room for another one
    return _blobs(rng, np.array(centres), rng.uniform(*s.cluster_std, len(centres)) * L)


def _sparse(rng, size, L, s: SceneParams):
    if rng.random() < 0.5:
        return lambda k: rng.uniform(0.0, 1.0, (k, 2)) * size
    C = rng.integers(1, 5)
    return _blobs(rng, rng.uniform(0.1, 0.9, (C, 2)) * size, rng.uniform(0.005, 0.03, C) * L)


_FAMILIES = {
    "scatter": _scatter,
    "streak": _streak,
    "edge": _edge,
    "ring": _ring,
    "clusters": _clusters,
    "sparse": _sparse,
}


def _on_table_draws(draw: Callable[[int], np.ndarray], n: int, params: SDEParams) -> np.ndarray:
    """n points of ``draw``, those off the table redrawn (a truncated distribution)."""
    points = draw(n)
    todo = ~on_table(points, params)
    while todo.any():
        points[todo] = draw(int(todo.sum()))
        todo[todo] = ~on_table(points[todo], params)
    return points


def check_kind(kind: str) -> str:
    if kind not in SCENES and kind not in MIXES:
        raise ValueError(f"unknown scene kind {kind!r}: expected one of {SCENES} or a mix {tuple(MIXES)}")
    return kind


def sample_scenes(
    kind: str,
    rng: np.random.Generator,
    num: int,
    n_particles: int = 1000,
    params: SDEParams = SDEParams(),
    scene: SceneParams = SceneParams(),
) -> np.ndarray:
    """``num`` independent initial states of family ``kind`` with ``n_particles`` each: (num, n, 2).
    (``sparse`` too: use :func:`sample_mix` for its few particles.)"""
    if check_kind(kind) in MIXES:
        raise ValueError(f"{kind!r} is a mix of families: use sample_mix")
    if kind in ("gaussian", "mixture"):
        return _gaussian_family(kind, rng, num, n_particles, params, scene)
    size = np.array([params.table_w, params.table_h])
    return (
        np.stack(
            [_on_table_draws(_FAMILIES[kind](rng, size, params.L, scene), n_particles, params) for _ in range(num)]
        )
        if num
        else np.empty((0, n_particles, 2))
    )


def sample_mix(
    kind: str,
    rng: np.random.Generator,
    num: int,
    count_range: tuple[int, int] = (50, 2000),
    params: SDEParams = SDEParams(),
    scene: SceneParams = SceneParams(),
) -> np.ndarray:
    """``num`` initial states of a family or a mix (:data:`MIXES`), each with a particle count
    drawn log-uniformly in ``count_range`` (``sparse``: :data:`SPARSE_COUNT`); rows past a scene's
    count are NaN: (num, count_range[1], 2)."""
    families = MIXES.get(check_kind(kind), (kind,))
    n_max = count_range[1]
    out = np.full((num, n_max, 2), np.nan)
    lo, hi = np.log(count_range[0]), np.log(count_range[1] + 1)
    for i in range(num):
        family = families[rng.integers(len(families))]
        n = (
            int(rng.integers(*SPARSE_COUNT, endpoint=True))
            if family == "sparse"
            else min(int(np.exp(rng.uniform(lo, hi))), n_max)
        )
        out[i, :n] = sample_scenes(family, rng, 1, n, params, scene)[0]
    return out


def sample_scene(
    kind: str,
    rng: np.random.Generator,
    n_particles: int = 1000,
    params: SDEParams = SDEParams(),
    scene: SceneParams = SceneParams(),
) -> np.ndarray:
    """One initial state (n, 2); see :func:`sample_scenes`."""
    return sample_scenes(kind, rng, 1, n_particles, params, scene)[0]
