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
  the same scheme compiled with numba, run per particle, in the wiper's frame, and only over the
  steps at which the particle is inside W_t (it starts when the wiper first reaches the particle
  and ends when the particle is left behind or beside the wiper, leaves the table or is absorbed,
  the absorption drawn as one exponential clock per particle, and where nothing can happen for m
  steps those m steps taken as one), the tables split into chunks that threads simulate in parallel.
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
    drift = params.v * h * R[:, 0]  # b h = v h (cos θ, sin θ)
    p_absorb = 1.0 - math.exp(-params.lam * h)  # P(Poisson jump in [t_k, t_k + h])
    for k in range(K):
        centre = np.array([x, y]) + params.v * k * h * R[:, 0]  # w_{t_k}
        rel = (s - centre) @ R  # (along, across) in W
        inside = (
            (np.abs(rel[:, 0]) <= params.wiper_along / 2)
            & (np.abs(rel[:, 1]) <= params.wiper_across / 2)
            & on_table(s, params)
            & ~z
        )  # 1{s ∈ W_t ∩ T, s^z = 0}
        xi = rng.standard_normal((len(s), 2))
        step = drift + params.alpha * params.v * math.sqrt(h) * xi @ R.T  # eq. (1), EM step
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
# indicator, increments and absorption law as the reference loop: both sample the same
# distribution (they draw the random numbers in a different order, so not draw for draw).
#
# The particle is followed in the frame of the wiper: w across θ, and r = u - k δ along θ, where
# u is measured from the start point p and k δ (δ = v h) is where the wiper centre w_{t_k} is at
# step k. An Euler-Maruyama step of eq. (1), s += v h (cos θ, sin θ) + α v √h R(θ) ξ, moves the
# particle by δ + σ ξ_0 along and σ ξ_1 across (σ = α v √h) while the wiper advances by δ: in the
# wiper's frame a pushed particle only diffuses, (r, w) += σ (ξ_0, ξ_1). While it waits ahead, r
# drops by δ a step. It is inside W_{t_k} when |r| <= a/2 and |w| <= b/2 (a, b: the wiper's sides
# along and across θ).
#
# Two more shortcuts, both exact:
# - The table test of the indicator is needed only at the steps at which W_{t_k} pokes out of T:
#   where the rectangle lies in T, inside W_{t_k} implies inside T. As T is convex and the centre
#   moves on a line, those steps with W_{t_k} ⊂ T are one interval [k_lo, k_hi].
# - Absorption: the reference flips a coin of probability 1 - exp(-λ h) at every step a particle
#   spends inside, so the number G of inside steps up to the jump of the Poisson process is
#   geometric, P(G > m) = exp(-λ h m). That is the law of ceil(E / (λ h)) with E ~ Exp(1): one
#   exponential clock per particle (the Poisson process's first jump time E / λ, in steps of h),
#   counted down by one at each inside step; the particle is absorbed at the step it runs out.
#
# And one that is exact up to a probability below 1e-8 per particle and wipe:
# - Jumps. Inside W_t the particle only diffuses, so m steps in a row sum to σ √m ξ, one draw.
#   The m steps may be taken at once where nothing can happen in between: no table test is due
#   (the steps lie in [k_lo, k_hi]), the clock does not run out (m < clock), and the particle
#   stays inside, which holds unless its walk strays farther than d, its distance from the nearest
#   side of W_t (front, back or beside). m is chosen with JUMP_SIGMAS σ √m <= d; by the
#   reflection principle a walk of m Gaussian steps strays that far with probability at most
#   2 P(ξ > JUMP_SIGMAS) = 2e-9 per side. A pushed crumb rides the whole wipe ~1 cm inside the
#   front edge (4 σ √K for the longest wipe): it is stepped a few times instead of up to K = 67.
# --------------------------------------------------------------------------------------------

#: Jumps of m steps keep JUMP_SIGMAS σ √m inside the wiper (see above).
JUMP_SIGMAS = 6.0


def _wipe_tables(s0, z0, s, z, actions, table_w, table_h, ha, hb, v, dt, alpha, lam, rng, jump_sigmas):
    """Eq. (1) by Euler-Maruyama on the tables ``s0`` (B, n, 2), ``z0`` (B, n); the result goes to
    ``s``, ``z`` (same shapes; the inputs are only read).

    ``ha``, ``hb``: half the wiper's sides along and across θ. Compiled by :func:`_kernel`.
    """
    for b in range(s0.shape[0]):
        px, py, theta, length = actions[b, 0], actions[b, 1], actions[b, 2], actions[b, 3]
        T = length / v  # T_i = ℓ_i / v
        K = max(math.ceil(T / dt - 1e-9), 0)  # as n_steps()
        h = T / K if K > 0 else 0.0
        cos, sin = math.cos(theta), math.sin(theta)
        delta = v * h  # the wiper's advance per step
        sig = alpha * v * math.sqrt(h)  # the noise's step, α v √h
        inv_delta = 1.0 / delta if K > 0 else 0.0
        # Steps k with W_{t_k} ⊂ T: the centre (px, py) + k δ (cos θ, sin θ) stays at least the
        # rectangle's half extent (ex, ey) from the edges (plus 1e-9 against rounding).
        ex = ha * abs(cos) + hb * abs(sin) + 1e-9
        ey = ha * abs(sin) + hb * abs(cos) + 1e-9
        lo, hi = 0.0, K - 1.0
        for c0, dc, c_min, c_max in ((px, delta * cos, ex, table_w - ex), (py, delta * sin, ey, table_h - ey)):
            if dc > 0.0:
                lo, hi = max(lo, (c_min - c0) / dc), min(hi, (c_max - c0) / dc)
            elif dc < 0.0:
                lo, hi = max(lo, (c_max - c0) / dc), min(hi, (c_min - c0) / dc)
            elif not c_min <= c0 <= c_max:
                hi = -1.0
        k_lo, k_hi = (math.ceil(lo), math.floor(hi)) if lo <= hi else (K, -1)

        for i in range(s0.shape[1]):
            x, y = s0[b, i, 0], s0[b, i, 1]
            s[b, i, 0], s[b, i, 1], z[b, i] = x, y, z0[b, i]  # stays put unless stepped below
            if K == 0 or z0[b, i] or not (0.0 <= x <= table_w and 0.0 <= y <= table_h):
                continue
            u = (x - px) * cos + (y - py) * sin
            w = (y - py) * cos - (x - px) * sin
            if abs(w) > hb or u < -ha or u - (K - 1) * delta > ha:  # beside, behind or past the wipe
                continue
            clock = rng.standard_exponential() / (lam * h) if lam > 0.0 else math.inf
            k = max(int((u - ha) * inv_delta), 0)  # at or just before the first reach
            r = u - k * delta  # along, from the wiper centre w_{t_k}
            moved = False
            while k < K:
                if r > ha:  # ahead: wait for the wiper
                    m = max(int((r - ha) * inv_delta), 1)  # (never past its first reach)
                    k, r = k + m, r - m * delta
                    continue
                if r < -ha or abs(w) > hb:
                    break  # behind or beside: done
                if k < k_lo or k > k_hi:  # W_{t_k} pokes out of T
                    u = r + k * delta
                    x, y = px + u * cos - w * sin, py + u * sin + w * cos
                    if not (0.0 <= x <= table_w and 0.0 <= y <= table_h):
                        break  # off the table: done
                else:  # a jump of m steps (see above)
                    d = min(ha - r, r + ha, hb - abs(w))
                    m = min(K - k, k_hi + 1 - k)
                    if sig > 0.0 and d < jump_sigmas * sig * math.sqrt(m):
                        m = int((d / (jump_sigmas * sig)) ** 2)
                    if clock < math.inf:
                        m = min(m, math.ceil(clock) - 1)
                    if m >= 2:
                        step = sig * math.sqrt(m)
                        r += step * rng.standard_normal()
                        w += step * rng.standard_normal()
                        k += m
                        moved = True
                        clock -= m
                        continue
                r += sig * rng.standard_normal()  # eq. (1), one EM step, in the
                w += sig * rng.standard_normal()  # wiper's frame
                k += 1
                moved = True
                clock -= 1.0
                if clock <= 0.0:  # s^z jumps to 1
                    z[b, i] = True
                    break
            if moved:
                u = r + k * delta
                s[b, i, 0], s[b, i, 1] = px + u * cos - w * sin, py + u * sin + w * cos


@functools.cache
def _kernel():
    """:func:`_wipe_tables` compiled on first use (numba is imported only then, so importing this
    module stays cheap; ``cache=True`` keeps the machine code in __pycache__ across processes;
    ``nogil`` lets threads run it in parallel)."""
    import numba

    return numba.njit(cache=True, nogil=True)(_wipe_tables)


def simulate_wipe_batch(
    positions, absorbed, actions, params: SDEParams, rng: np.random.Generator, workers: int = 1, chunk: int = 64
):
    """One wipe on each of B tables at once: the scheme of :func:`simulate_wipe_reference`.

    ``positions`` (B, n, 2), ``absorbed`` (B, n) bool, ``actions`` (B, 4) rows (x, y, theta, length)
    in the table frame. Returns new arrays ``(positions, absorbed)``; the inputs are not modified.
    The tables are simulated ``chunk`` at a time by ``workers`` threads. With more than one chunk
    each chunk draws from its own generator spawned from ``rng`` (``rng.spawn``), so the result
    depends on ``rng`` and ``chunk`` but not on ``workers``; a single chunk draws from ``rng``.
    """
    s0 = np.ascontiguousarray(positions, dtype=float)
    z0 = np.ascontiguousarray(absorbed, dtype=bool)
    actions = np.ascontiguousarray(actions, dtype=float)
    if s0.ndim != 3 or s0.shape[-1] != 2 or z0.shape != s0.shape[:2] or actions.shape != (len(s0), 4):
        raise ValueError(
            f"expected positions (B, n, 2), absorbed (B, n), actions (B, 4); "
            f"got {s0.shape}, {z0.shape}, {actions.shape}"
        )
    if not np.all(np.isfinite(actions)):
        raise ValueError("actions contain NaN or inf")
    kernel = _kernel()
    p = params
    consts = (p.table_w, p.table_h, p.wiper_along / 2, p.wiper_across / 2, p.v, p.dt, p.alpha, p.lam)
    s, z = np.empty_like(s0), np.empty_like(z0)  # the kernel writes every entry
    starts = range(0, len(s0), chunk)
    streams = [rng] if len(starts) == 1 else rng.spawn(len(starts))

    def run(i):
        sl = slice(starts[i], starts[i] + chunk)
        kernel(s0[sl], z0[sl], s[sl], z[sl], actions[sl], *consts, streams[i], JUMP_SIGMAS)

    if workers > 1 and len(starts) > 1:
        with ThreadPoolExecutor(min(workers, len(starts))) as pool:
            list(pool.map(run, range(len(starts))))
    else:
        for i in range(len(starts)):
            run(i)
    return s, z
