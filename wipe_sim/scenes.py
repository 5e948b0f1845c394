"""Initial particle distributions μ_0 of the wiping tasks (paper §VI).

- ``gaussian``: one Gaussian blob per table, the training distribution of Fig. 6;
- ``mixture``: a mixture of 2-4 smaller Gaussians, the "multiple unclean table areas" of Fig. 8,
  used to test policies on scenes they were not trained on.

Positions are in the ``table`` frame (metres). Every particle starts on the table: samples that
fall outside T are redrawn from their own component (a truncated Gaussian), because a particle
that starts off the table would make the off-table penalty unavoidable.
The ranges of the scene parameters are fields of :class:`SceneParams`, as fractions of the
table's size so the same scenes scale to other tables.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wipe_sim.sde import SDEParams, on_table

SCENES = ("gaussian", "mixture")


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


def sample_scenes(
    kind: str,
    rng: np.random.Generator,
    num: int,
    n_particles: int = 1000,
    params: SDEParams = SDEParams(),
    scene: SceneParams = SceneParams(),
) -> np.ndarray:
    """``num`` independent initial states of ``kind`` (``gaussian`` | ``mixture``): (num, n, 2)."""
    if kind == "gaussian":
        C, mean_rng, std_rng = 1, scene.gaussian_mean, scene.gaussian_std
        n_comp = np.ones(num, dtype=int)
    elif kind == "mixture":
        C, mean_rng, std_rng = scene.mixture_components[1], scene.mixture_mean, scene.mixture_std
        n_comp = rng.integers(scene.mixture_components[0], scene.mixture_components[1] + 1, size=num)
    else:
        raise ValueError(f"unknown scene kind {kind!r}: expected one of {SCENES}")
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
    mu = np.take_along_axis(means, comp[..., None], axis=1)                     # (num, n, 2)
    A = np.take_along_axis(chol, comp[..., None, None], axis=1)                 # (num, n, 2, 2)
    positions = np.empty((num, n_particles, 2))
    todo = np.ones((num, n_particles), dtype=bool)
    while todo.any():                                                           # truncate to T
        xi = rng.standard_normal((int(todo.sum()), 2))
        positions[todo] = mu[todo] + np.einsum("kij,kj->ki", A[todo], xi)
        todo[todo] = ~on_table(positions[todo], params)
    return positions


def sample_scene(kind: str, rng: np.random.Generator, n_particles: int = 1000, params: SDEParams = SDEParams(),
                 scene: SceneParams = SceneParams()) -> np.ndarray:
    """One initial state (n, 2); see :func:`sample_scenes`."""
    return sample_scenes(kind, rng, 1, n_particles, params, scene)[0]
