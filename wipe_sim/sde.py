"""The particle model of the table's cleanliness state: the SDE of paper eq. (1), §IV-A.

Each dirt particle has a position ``(s^x, s^y)`` in the ``table`` frame (metres, origin at a
table-top corner, table area T = [0, w̄] x [0, h̄]) and a flag ``s^z`` (here ``absorbed``: False =
on the table, True = picked up by the wiper). During a wipe a = (p^x, p^y, θ, ℓ) the wiper, a
rectangle W_t of ``wiper_along`` (5 cm, along θ) by ``wiper_across`` (30 cm) centred at
w_t = p + v t (cos θ, sin θ), moves at speed v for the wipe duration T_i = ℓ / v. A particle that
is on the table, inside T and inside W_t moves with the drift v (cos θ, sin θ), diffuses with
α v R(θ) dB_t and is absorbed by a Poisson process of rate λ; every other particle stays put.
The number of particles never changes (mass conservation).

Discretisation (Euler-Maruyama, §VI): a wipe takes K = ceil(T_i / Δt) equal steps of
h = T_i / K <= Δt (so the wiper ends exactly at p + ℓ (cos θ, sin θ)); at step k the wiper is at
w_{t_k}, t_k = k h, the indicator of eq. (1) is evaluated at the particle's position at t_k, an
inside particle moves by v h (cos θ, sin θ) + α v √h R(θ) ξ, ξ ~ N(0, I_2), and is absorbed with
probability 1 - exp(-λ h) (the Poisson process jumps at least once in the step).
The rectangle and the table are closed sets.

Two implementations of that one scheme:

- :func:`simulate_wipe_reference`: the plain step-by-step loop over all particles of one table,
  written to be obviously correct. Tests compare the fast one against it.
- :func:`simulate_wipe_batch`: the fast one, many tables at once (the entry point of DESIGN.md):
  the same loop compiled with numba, run per particle and only over the steps at which the
  particle is inside W_t (it starts when the wiper first reaches the particle and ends when the
  particle is left behind or beside the wiper, leaves the table or is absorbed), the tables split
  into chunks that threads simulate in parallel.
"""

from __future__ import annotations

import functools
import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace

import numpy as np


@dataclass(frozen=True)
class SDEParams:
    """Parameters of eq. (1) and of its discretisation (SI units, table frame)."""

    table_w: float = 1.0
    """w̄: table width along the table frame's x axis [m]."""
    table_h: float = 1.0
    """h̄: table depth along the table frame's y axis [m]."""
    wiper_along: float = 0.05
    """Wiper side along the wiping direction θ [m]."""
    wiper_across: float = 0.30
    """Wiper side across the wiping direction [m]."""
    v: float = 0.15
    """Wiper speed [m/s]."""
    dt: float = 0.1
    """Largest Euler-Maruyama step Δt [s]."""
    alpha: float = 0.01
    """α: diffusion coefficient of eq. (1) (dimensionless; the noise is α v R(θ) dB_t)."""
    lam: float = 0.0
    """λ: absorption rate of the Poisson process [1/s]."""

    @classmethod
    def crumbs(cls, **overrides) -> "SDEParams":
        """The paper's crumbs setting (α, λ) = (10⁻², 0)."""
        return replace(cls(alpha=0.01, lam=0.0), **overrides)

    @classmethod
    def spills(cls, **overrides) -> "SDEParams":
        """The paper's spills setting (α, λ) = (10⁻², 2)."""
        return replace(cls(alpha=0.01, lam=2.0), **overrides)

    @classmethod
    def for_task(cls, task: str, **overrides) -> "SDEParams":
        """``crumbs`` or ``spills``; anything else is a ValueError."""
        if task not in ("crumbs", "spills"):
            raise ValueError(f"unknown task {task!r}: expected 'crumbs' or 'spills'")
        return getattr(cls, task)(**overrides)

    @property
    def L(self) -> float:
        """Largest wipe length L = min(w̄, h̄) of the action space (§IV-B)."""
        return min(self.table_w, self.table_h)


def wipe_duration(length, params: SDEParams):
    """T_i = ℓ_i / v (§IV-B)."""
    return np.asarray(length, dtype=float) / params.v


def n_steps(length, params: SDEParams):
    """Number K of Euler-Maruyama steps of a wipe: ceil(T_i / Δt) (0 for ℓ = 0)."""
    T = wipe_duration(length, params)
    # The 1e-9 keeps a wipe of exactly K·v·Δt from getting a spurious extra step.
    return np.ceil(T / params.dt - 1e-9).clip(min=0).astype(np.int64)


def wiper_rect(x: float, y: float, theta: float, params: SDEParams) -> np.ndarray:
    """Corners (4, 2) of the wiper rectangle W centred at (x, y) with direction theta."""
    d = np.array([math.cos(theta), math.sin(theta)])
    nrm = np.array([-d[1], d[0]])
    ha, hb = params.wiper_along / 2, params.wiper_across / 2
    return np.array([(x, y) + sa * ha * d + sb * hb * nrm for sa, sb in ((1, 1), (-1, 1), (-1, -1), (1, -1))])


def on_table(positions: np.ndarray, params: SDEParams) -> np.ndarray:
    """Whether each position (..., 2) lies in T = [0, w̄] x [0, h̄]."""
    x, y = positions[..., 0], positions[..., 1]
    return (x >= 0) & (x <= params.table_w) & (y >= 0) & (y <= params.table_h)


def off_table(positions: np.ndarray, absorbed: np.ndarray, params: SDEParams) -> np.ndarray:
    """Per table (...): whether any particle still on the table surface (s^z = 0) lies outside T."""
    return np.any(~absorbed & ~on_table(positions, params), axis=-1)


def simulate_wipe_reference(positions, absorbed, action, params: SDEParams, rng: np.random.Generator):
    """One wipe on one table, step by step: eq. (1) with Euler-Maruyama, all particles each step.

    ``positions`` (n, 2), ``absorbed`` (n,) bool, ``action`` (x, y, theta, length).
    Returns new arrays ``(positions, absorbed)``; the inputs are not modified.
    """
    s = np.array(positions, dtype=float)
    z = np.array(absorbed, dtype=bool)
    x, y, theta, length = (float(a) for a in action)
    K = int(n_steps(length, params))
    if K == 0:
        return s, z
    h = float(wipe_duration(length, params)) / K
    R = np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
    drift = params.v * h * R[:, 0]                      # b h = v h (cos θ, sin θ)
    p_absorb = 1.0 - math.exp(-params.lam * h)          # P(Poisson jump in [t_k, t_k + h])
    for k in range(K):
        centre = np.array([x, y]) + params.v * k * h * R[:, 0]        # w_{t_k}
        rel = (s - centre) @ R                                        # (along, across) in W
        inside = (
            (np.abs(rel[:, 0]) <= params.wiper_along / 2)
            & (np.abs(rel[:, 1]) <= params.wiper_across / 2)
            & on_table(s, params)
            & ~z
        )                                                             # 1{s ∈ W_t ∩ T, s^z = 0}
        xi = rng.standard_normal((len(s), 2))
        step = drift + params.alpha * params.v * math.sqrt(h) * xi @ R.T   # eq. (1), EM step
        jump = rng.random(len(s)) < p_absorb
        s[inside] += step[inside]
        z |= inside & jump
    return s, z


# --------------------------------------------------------------------------------------------
# The fast batched simulator: the scheme above, compiled with numba, particle by particle.
#
# A particle that is not inside W_t does not move, so it can only start moving at the first step
# at which the wiper reaches it and, once it is no longer inside, it stays put unless it was left
# *ahead* of the wiper (the noise carried it past the front edge): then it waits until the wiper
# catches up. Behind the wiper, beside it, off the table or absorbed, it is done for the rest of
# the wipe. So each particle is stepped only at the steps it spends inside W_t, with the same
# indicator, increments and absorption probability as the reference loop: both sample the same
# distribution (they draw the random numbers in a different order, so not draw for draw).
#
# The particle is followed in the frame of the wipe: u along θ from the start point p, w across.
# The wiper centre is at u = k δ at step k (δ = v h), and an Euler-Maruyama step of eq. (1),
# s += v h (cos θ, sin θ) + α v √h R(θ) ξ, is (u, w) += (δ + σ ξ_0, σ ξ_1) with σ = α v √h.
# --------------------------------------------------------------------------------------------


def _wipe_tables(s, z, actions, table_w, table_h, ha, hb, v, dt, alpha, lam, rng):
    """Eq. (1) by Euler-Maruyama on the tables ``s`` (B, n, 2), ``z`` (B, n), in place.

    ``ha``, ``hb``: half the wiper's sides along and across θ. Compiled by :func:`_kernel`.
    """
    for b in range(s.shape[0]):
        px, py, theta, length = actions[b, 0], actions[b, 1], actions[b, 2], actions[b, 3]
        T = length / v                                            # T_i = ℓ_i / v
        K = max(math.ceil(T / dt - 1e-9), 0)                      # as n_steps()
        if K == 0:
            continue
        h = T / K
        cos, sin = math.cos(theta), math.sin(theta)
        delta = v * h
        sig = alpha * v * math.sqrt(h)
        p_absorb = 1.0 - math.exp(-lam * h)                       # P(Poisson jump in a step)
        for i in range(s.shape[1]):
            x, y = s[b, i, 0], s[b, i, 1]
            if z[b, i] or not (0.0 <= x <= table_w and 0.0 <= y <= table_h):
                continue
            u = (x - px) * cos + (y - py) * sin
            w = (y - py) * cos - (x - px) * sin
            if abs(w) > hb or u < -ha:                            # never in the swept strip
                continue
            k = max(int((u - ha) / delta), 0)                     # at or just before the first reach
            while k < K:
                r = u - k * delta                                 # along, from the wiper centre w_{t_k}
                if r > ha:                                        # ahead: wait for the wiper
                    k += max(int((r - ha) / delta), 1)            # (never past its first reach)
                    continue
                if r < -ha or abs(w) > hb or not (0.0 <= x <= table_w and 0.0 <= y <= table_h):
                    break                                         # behind, beside or off: done
                u += delta + sig * rng.standard_normal()          # eq. (1), one EM step
                w += sig * rng.standard_normal()
                x, y = px + u * cos - w * sin, py + u * sin + w * cos
                k += 1
                if lam > 0.0 and rng.random() < p_absorb:         # s^z jumps to 1
                    z[b, i] = True
                    break
            s[b, i, 0], s[b, i, 1] = x, y


@functools.cache
def _kernel():
    """:func:`_wipe_tables` compiled on first use (numba is imported only then, so importing this
    module stays cheap; ``cache=True`` keeps the machine code in __pycache__ across processes;
    ``nogil`` lets threads run it in parallel)."""
    import numba

    return numba.njit(cache=True, nogil=True)(_wipe_tables)


def simulate_wipe_batch(positions, absorbed, actions, params: SDEParams, rng: np.random.Generator,
                        workers: int = 1, chunk: int = 64):
    """One wipe on each of B tables at once: the scheme of :func:`simulate_wipe_reference`.

    ``positions`` (B, n, 2), ``absorbed`` (B, n) bool, ``actions`` (B, 4) rows (x, y, theta, length)
    in the table frame. Returns new arrays ``(positions, absorbed)``; the inputs are not modified.
    The tables are simulated ``chunk`` at a time by ``workers`` threads. With more than one chunk
    each chunk draws from its own generator spawned from ``rng`` (``rng.spawn``), so the result
    depends on ``rng`` and ``chunk`` but not on ``workers``; a single chunk draws from ``rng``.
    """
    s = np.array(positions, dtype=float, order="C")
    z = np.array(absorbed, dtype=bool, order="C")
    actions = np.ascontiguousarray(actions, dtype=float)
    if s.ndim != 3 or s.shape[-1] != 2 or z.shape != s.shape[:2] or actions.shape != (len(s), 4):
        raise ValueError(
            f"expected positions (B, n, 2), absorbed (B, n), actions (B, 4); got {s.shape}, {z.shape}, {actions.shape}"
        )
    if not np.all(np.isfinite(actions)):
        raise ValueError("actions contain NaN or inf")
    kernel = _kernel()
    p = params
    consts = (p.table_w, p.table_h, p.wiper_along / 2, p.wiper_across / 2, p.v, p.dt, p.alpha, p.lam)
    starts = range(0, len(s), chunk)
    streams = [rng] if len(starts) == 1 else rng.spawn(len(starts))

    def run(i):
        sl = slice(starts[i], starts[i] + chunk)
        kernel(s[sl], z[sl], actions[sl], *consts, streams[i])

    if workers > 1 and len(starts) > 1:
        with ThreadPoolExecutor(min(workers, len(starts))) as pool:
            list(pool.map(run, range(len(starts))))
    else:
        for i in range(len(starts)):
            run(i)
    return s, z
