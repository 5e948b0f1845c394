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
- :func:`simulate_wipe_batch`: the fast one, many tables at once (the entry point of DESIGN.md).
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace

import numpy as np
from scipy.special import ndtri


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
# The fast batched simulator.
#
# Numba is not available and a per-step numpy loop over the moving particles costs ~1 ms per
# wipe, so the scheme above is sampled per particle, in distribution, with few random numbers:
#
# 1. Only particles in the strip the wiper sweeps can move: u ∈ [-a/2, (K-1) δ + a/2] along θ
#    from the start point and |w| <= b/2 across (a = wiper_along, b = wiper_across, δ = v h).
#    Such a particle is first inside at step k_e = ceil((u - a/2) / δ) and, while inside, moves
#    by δ plus noise each step: after j inside steps it sits at (u + j δ + X_j, w + Y_j), where
#    X, Y are independent Gaussian random walks of step σ = α v √h.
# 2. Relative to the wiper it only diffuses: r = u - (wiper centre) changes by the increments of
#    X. If r > a/2 (the particle wandered ahead of the wiper) it waits until the wiper catches up
#    (a "rebound": it skips a step, which is common for particles entering at the front edge); if
#    r < -a/2, |w| > b/2 or it left the table it stops for good; absorption ends its motion after
#    the J-th inside step, J ~ Geometric(1 - exp(-λ h)).
# 3. Back, side and table-edge exits are ruled out up to a step j_cert per particle (for most, the
#    whole wipe) by a union bound with the reflection principle: the probability of missing one
#    is below `eps`. Up to j_cert only the rebounds remain, the first crossings of the walk X over
#    the level m = a/2 - r (+ δ per rebound). They are sampled exactly on the Brownian motion that
#    the walk is a sampling of: draw X at the horizon; the bridge to it crosses the level with
#    probability exp(-2 d0 d1 / (σ² D)) (d0, d1: distances to the level at its ends, D steps);
#    if it does, the crossing time is D ρ / (1 + ρ) with ρ ~ InverseGaussian(d0 / |d1|,
#    d0² / (σ² D)) (the density of the first-passage time times that of the rest of the path, in
#    ρ = τ / (D - τ)), and the walk at the next grid point is a bridge sample from there. No step
#    is skipped and nothing is approximated: only the grid points where a rebound may happen are
#    ever drawn.
# 4. What is left (particles past j_cert, and the few still rebounding after some rounds of 3) is
#    stepped explicitly: its walk is drawn as one array (a bridge to the known point, a free walk
#    after it); the waits are a running maximum along it and every event is a column test, so
#    one argmax finds where the particle stops. A particle pushed over a table edge needs only
#    the few steps around the edge.
# The cost per table is a few numpy passes over its n particles plus ~3 random draws per swept
# particle (benchmarks/bench_sde.py measures it).
# --------------------------------------------------------------------------------------------

_TINY = 1e-12


class _Cand:
    """The candidates of one batched wipe: flat per-candidate arrays (``f`` the flat particle
    index, ``b`` the table), and per-table quantities gathered the first time they are used."""

    def __init__(self, b, tables, **arrays):
        self.b, self._tables = b, tables
        self.__dict__.update(arrays)

    def __getattr__(self, name):                          # not set yet: a per-table quantity
        tables = self.__dict__["_tables"]
        if name not in tables:
            raise AttributeError(name)
        value = tables[name][self.b]
        setattr(self, name, value)
        return value

    def take(self, idx):
        arrays = {k: v[idx] for k, v in self.__dict__.items() if k not in ("b", "_tables")}
        return _Cand(self.b[idx], self._tables, **arrays)


def _swept_candidates(s, z, actions, params, eps):
    """The particles of each table's swept strip that the wiper reaches, in wiper coordinates.

    Also flags ``cheap``: the particles whose back, side and table exits are ruled out for the
    whole wipe by cheap bounds, per table or, near a table edge, per particle (most of them;
    :func:`_horizons` handles the others).
    """
    B, n = z.shape
    px, py, theta, length = actions.T
    K = n_steps(length, params)
    h = wipe_duration(length, params) / np.maximum(K, 1)
    cos, sin = np.cos(theta), np.sin(theta)
    delta = params.v * h
    sig = params.alpha * params.v * np.sqrt(h)
    ha, hb = params.wiper_along / 2, params.wiper_across / 2
    half = (delta * np.maximum(K - 1, 0)) / 2 + ha       # strip u ∈ [-a/2, (K-1) δ + a/2] = |u - mid| <= half
    dx, dy = s[..., 0] - px[:, None], s[..., 1] - py[:, None]
    u = dx * cos[:, None] + dy * sin[:, None]
    w = dy * cos[:, None] - dx * sin[:, None]
    strip = (np.abs(w) <= hb) & (np.abs(u - (half - ha)[:, None]) <= np.where(K > 0, half, -1.0)[:, None]) & ~z
    # Per table: the particles' paths stay in u ∈ [-a/2, K δ + a/2], |w| <= b/2; if that box, grown
    # by the noise margin z σ √K, lies inside the table, no particle of it can leave the table.
    z1, zb = _z_scores(eps, int(K.max(initial=1)))
    margin = z1 * sig * np.sqrt(K)
    corners = [(ua, wb) for ua in (-ha, K * delta + ha) for wb in (-hb, hb)]
    cx = np.stack([px + ua * cos - wb * sin for ua, wb in corners])
    cy = np.stack([py + ua * sin + wb * cos for ua, wb in corners])
    inside = ((cx.min(0) >= margin) & (cx.max(0) <= params.table_w - margin)
              & (cy.min(0) >= margin) & (cy.max(0) <= params.table_h - margin))
    side_limit = hb - margin                              # |w0| below this: no side exit
    back_limit = np.where(2 * ha - delta > zb * sig * np.sqrt(K), zb * sig * np.sqrt(K) - ha, np.inf)
    f = np.flatnonzero(strip)
    b = f // n
    u0, w0 = u.ravel()[f], w.ravel()[f]
    delta_c = delta[b]
    k_e = np.maximum(np.ceil((u0 - ha) / delta_c), 0)    # first step inside: u0 - k δ <= a/2
    k_e += u0 - k_e * delta_c > ha                        # (guard against rounding in the division)
    r_e = u0 - k_e * delta_c                              # position relative to the wiper then
    k_e = k_e.astype(np.int64)
    ok = r_e >= -ha                                       # False only if δ > a (the wiper skips it)
    cheap = (np.abs(w0) < side_limit[b]) & (r_e > back_limit[b])
    # In the other tables, test each particle's own path: a segment from its start to at most
    # n_tot δ further along θ, both ends (and so all of it) the noise margin inside the table.
    unsafe = np.flatnonzero(~inside[b])
    if len(unsafe):
        fu, bu = f[unsafe], b[unsafe]
        flat = s.reshape(-1, 2)
        x0, y0 = flat[fu, 0], flat[fu, 1]
        reach = (K[bu] - k_e[unsafe]) * delta_c[unsafe]
        x1, y1 = x0 + reach * cos[bu], y0 + reach * sin[bu]
        mu = margin[bu]
        ok[unsafe] &= (x0 >= 0) & (x0 <= params.table_w) & (y0 >= 0) & (y0 <= params.table_h)
        cheap[unsafe] &= ((np.minimum(x0, x1) >= mu) & (np.maximum(x0, x1) <= params.table_w - mu)
                          & (np.minimum(y0, y1) >= mu) & (np.maximum(y0, y1) <= params.table_h - mu))
    if not ok.all():
        f, b, u0, w0, delta_c, k_e, r_e, cheap = (a[ok] for a in (f, b, u0, w0, delta_c, k_e, r_e, cheap))
    tables = dict(sig=sig, sig2=sig ** 2, cos=cos, sin=sin, px=px, py=py, h=h)
    return _Cand(b, tables, f=f, u0=u0, w0=w0, r_e=r_e, n_tot=K[b] - k_e, delta=delta_c), cheap


def _z_scores(eps, n_max):
    """z with 2 Φ(-z) = eps / 7 (one of seven one-sided bounds), and the same over n_max steps."""
    return -ndtri(eps / 14), -ndtri(eps / (14 * max(n_max, 1)))


def _horizons(c, n_max, params, eps):
    """(j_cert, cap, side_only, j_side): no back, side or table exit up to inside step j_cert, and
    surely off the table from step cap on (each wrong with probability < eps; seven one-sided
    terms); ``side_only`` marks the particles for which only a side exit, after j_side, remains."""
    ha, hb = params.wiper_along / 2, params.wiper_across / 2
    n = np.maximum(n_max, 1)
    z1, zb = _z_scores(eps, int(n.max()))
    zs = z1 * np.maximum(c.sig, _TINY)
    with np.errstate(over="ignore"):
        # Back: after entry or a rebound r >= min(r_e, a/2 - δ); an exit needs the walk to fall by
        # more than that + a/2 from some step on. Side: |w0 + Y_j| > b/2. Both: d > z σ √j.
        j_back = (np.maximum(np.minimum(c.r_e, ha - c.delta) + ha, 0) / (zs * zb / z1)) ** 2
        j_side = (np.maximum(hb - np.abs(c.w0), 0) / zs) ** 2
        # Table edges x = 0, x = w̄, y = 0, y = h̄: distance f0 + β j along the deterministic path.
        x0 = c.px + c.u0 * c.cos - c.w0 * c.sin
        y0 = c.py + c.u0 * c.sin + c.w0 * c.cos
        f0 = np.maximum(np.stack([x0, params.table_w - x0, y0, params.table_h - y0]), 0)
        beta = c.delta * np.stack([c.cos, -c.cos, c.sin, -c.sin])
        # Moving away (β > 0): Brownian motion with drift β ever falls by f0 w.p. exp(-2 β f0 / σ²)
        # (the walk, sampled from it, no more often): then certified for good. Otherwise f0 + β j >
        # z σ √j up to √j = root, the positive root of |β| s² + z σ s - f0 = 0 (β = 0: (f0 / z σ)²).
        away = 2 * np.maximum(beta, 0) * f0 / np.maximum(c.sig, _TINY) ** 2 > np.log(7 / eps)
        toward = np.maximum(-beta, _TINY)
        root = 2 * f0 / (zs + np.sqrt(zs ** 2 + 4 * toward * f0))
        j_edge = np.where(away, np.inf, np.where(beta >= 0, (f0 / zs) ** 2, root ** 2))
        j_other = np.floor(np.minimum.reduce([j_back, *j_edge]) * (1 - 1e-12))
        j_side = np.floor(j_side * (1 - 1e-12))
        # From step (f0 + z σ √n) / |β| on an edge that is approached, the particle is off the table.
        off = np.where(beta < 0, np.ceil((f0 + zs * np.sqrt(n)) / toward), np.inf).min(axis=0)
    j_cert = np.minimum(np.minimum(j_other, j_side), n_max).astype(np.int64)
    side_only = (j_other >= n_max) & (j_side < n_max)
    return (j_cert, np.maximum(np.minimum(off, n_max), j_cert).astype(np.int64), side_only,
            np.minimum(j_side, n_max).astype(np.int64))


def _bridge(t0, x0, t1, x1, t, sig, rng):
    """The walk at time t given x0 at t0 and x1 at t1 (t0 <= t <= t1): a Brownian-bridge sample."""
    span = np.maximum(t1 - t0, _TINY)
    return x0 + (t - t0) / span * (x1 - x0) + sig * np.sqrt((t - t0) * (t1 - t) / span) * rng.standard_normal(len(t0))


def _front_bridge(c, horizon, params, rng, handoff):
    """Step 3: rebounds on the Brownian bridge, up to inside step ``horizon`` at most.

    Returns the final (T_f, X_f, level, waits) of every particle and the rows still rebounding
    when at most ``handoff`` are left, with their state (t, x, T_a, x_a).
    """
    m = len(c.u0)
    L = params.wiper_along / 2 - c.r_e                    # a rebound when X_t > L
    waits = np.zeros(m, dtype=np.int64)                   # steps spent waiting so far
    T_f = np.minimum(horizon, c.n_tot)                    # the last inside step, if nothing happens
    X_f = c.sig * np.sqrt(T_f) * rng.standard_normal(m)  # X there
    idx, t, x, Li, T_a, x_a = np.arange(m), 0, 0.0, L, T_f, X_f
    while True:
        sig2D = (c.sig2 if len(idx) == m else c.sig2[idx]) * (T_a - t)
        d0 = Li - x                                       # >= 0: inside at t
        # The bridge from (t, x) to (T_a, x_a) crosses L with probability exp(-2 d0 d1 / (σ² D)),
        # compared as an Exp(1) variate against the exponent (certain when x_a > L).
        hit = np.nonzero((rng.standard_exponential(len(idx)) * sig2D > 2 * d0 * (Li - x_a)) & (T_a - t > 1))[0]
        if len(hit) == 0:
            idx = hit
            break
        idx, t, x, Li, T_a, x_a, sig2D, d0 = (a if np.isscalar(a) else a[hit] for a in (idx, t, x, Li, T_a, x_a, sig2D, d0))
        sig, delta = c.sig[idx], c.delta[idx]
        D = T_a - t
        # Crossing time after t: D ρ / (1 + ρ), ρ ~ IG(d0 / |d1|, d0² / (σ² D)).
        rho = rng.wald(np.maximum(d0, _TINY) / np.maximum(np.abs(Li - x_a), _TINY), np.maximum(d0, _TINY) ** 2 / sig2D)
        tau = t + D * rho / (1 + rho)
        g = np.ceil(tau).astype(np.int64)                 # the first grid point after it
        X_g = _bridge(tau, Li, T_a, x_a, g.astype(float), sig, rng)
        X_g = np.where(g < T_a, X_g, x_a)                 # a crossing in the last step changes nothing
        g = np.minimum(g, T_a)
        s = np.where(X_g > Li, np.ceil((X_g - Li) / delta), 0).astype(np.int64)
        waits[idx] += s                                   # rebound: wait s steps, the level moves up s δ
        Li = Li + s * delta
        T_new = np.minimum(np.minimum(horizon[idx], c.n_tot[idx] - waits[idx]), T_a)
        T_f[idx], X_f[idx], L[idx] = g, X_g, Li
        go = np.nonzero((g < T_new) & (X_g >= Li - params.wiper_along))[0]   # not over, not behind
        idx, t, x, Li, T_a, x_a, T_new = (a[go] for a in (idx, g, X_g, Li, T_a, x_a, T_new))
        x_a = _bridge(t.astype(float), x, T_a, x_a, T_new.astype(float), c.sig[idx], rng)   # X at the new horizon
        T_a = T_new
        T_f[idx], X_f[idx] = T_a, x_a
        if len(idx) <= handoff:
            break
    if len(idx) == 0:
        idx, t, x, T_a, x_a = (np.zeros(0, dtype=a.dtype) for a in (T_f, T_f, X_f, T_f, X_f))
    return T_f, X_f, L, waits, (idx, t, x, T_a, x_a)


def _groups(width, min_rows=256):
    """Rows in groups of similar walk length (powers of two, small groups folded into the next
    one up), so that a few long walks do not pad all the others."""
    group = np.ceil(np.log2(width + 1)).astype(int)
    sizes = np.bincount(group)
    for g in range(len(sizes) - 1):
        if sizes[g] < min_rows:
            group[group == g] = g + 1
            sizes[g + 1] += sizes[g]
    return [np.flatnonzero(group == g) for g in np.unique(group)]


def _side_walk(c, j_side, end, params, rng):
    """The walk Y of particles that can only leave the wiper sideways, from inside step j_side
    (Y there drawn as N(0, σ² j_side): no exit before) to ``end``. Y is independent of X, so the
    first step with |w0 + Y| > b/2 is simply a horizon for the rebounds of X. Returns that step
    (``end`` if none) and a function giving Y at per-row inside steps j_side + k."""
    stop, walks = end.copy(), []
    for rows in _groups(end - j_side):
        m, width = len(rows), end[rows] - j_side[rows]
        sig = c.sig[rows]
        Y = np.zeros((m, int(width.max(initial=0)) + 1))
        Y[:, 0] = sig * np.sqrt(j_side[rows]) * rng.standard_normal(m)
        Y[:, 1:] = sig[:, None] * rng.standard_normal((m, Y.shape[1] - 1))
        np.cumsum(Y, axis=1, out=Y)
        out = (np.abs(c.w0[rows, None] + Y) > params.wiper_across / 2) & (np.arange(Y.shape[1]) <= width[:, None])
        first = np.argmax(out, axis=1)
        hit = out[np.arange(m), first]
        stop[rows[hit]] = j_side[rows[hit]] + first[hit]
        walks.append((rows, Y))

    def at(k):
        values = np.zeros(len(k))
        for rows, Y in walks:
            values[rows] = Y[np.arange(len(rows)), k[rows]]
        return values

    return stop, at


def _explicit(c, end, params, rng, t0, x0, y0, L, waits, T_a, x_a, side):
    """Step 4: walk each particle from inside step t0 (X = x0, Y = y0) explicitly, X pinned to x_a
    at T_a, until an exit, absorption or inside step ``end`` (minus the steps spent waiting); a
    side exit counts where ``side`` (elsewhere :func:`_side_walk` has decided it). Returns
    (T_f, X_f, Y_f), walking rows of similar lengths together."""
    args = (end, t0, x0, y0, L, waits, T_a, x_a, side)
    out = [np.zeros(len(t0), dtype=np.int64), np.zeros(len(t0)), np.zeros(len(t0))]
    for rows in _groups(np.maximum(end - t0, 0)):
        res = _walk(c.take(rows), params, rng, *(a[rows] for a in args))
        for o, r in zip(out, res):
            o[rows] = r
    return tuple(out)


def _walk(c, params, rng, end, t0, x0, y0, L, waits, T_a, x_a, side):
    """:func:`_explicit` for one group of rows: the whole walk as one (rows, steps) array."""
    m = len(t0)
    ha, hb = params.wiper_along / 2, params.wiper_across / 2
    W = np.maximum(end - t0, 0)                           # columns needed per row
    col = np.arange(int(W.max(initial=0)) + 1)
    F = np.zeros((2, m, len(col)))
    np.cumsum(c.sig[:, None] * rng.standard_normal((2, m, len(col) - 1)), axis=2, out=F[:, :, 1:])
    D = T_a - t0
    F_D = F[0, np.arange(m), D]
    X = x0[:, None] + F[0] - np.minimum(col / np.maximum(D, 1)[:, None], 1) * (F_D - (x_a - x0))[:, None]
    Y = y0[:, None] + F[1]
    u = c.u0[:, None] + (t0[:, None] + col) * c.delta[:, None] + X
    w = c.w0[:, None] + Y
    px = c.px[:, None] + u * c.cos[:, None] - w * c.sin[:, None]
    py = c.py[:, None] + u * c.sin[:, None] + w * c.cos[:, None]
    blocked = ((np.abs(w) > hb) & side[:, None]) | (px < 0) | (px > params.table_w) | (py < 0) | (py > params.table_h)
    # Rebounds: at column j the level rises to L + δ ceil((X_j - L) / δ) when X_j > L, so the waits
    # so far are a running maximum, and every event is a column test (no sequential loop).
    waits_j = np.maximum.accumulate(np.maximum(np.ceil((X - L[:, None]) / c.delta[:, None]), 0), axis=1)
    level = L[:, None] + waits_j * c.delta[:, None]
    stop = (blocked | (X < level - 2 * ha)                 # off the table, past the side, fell behind
            | (t0[:, None] + col + waits[:, None] + waits_j >= c.n_tot[:, None])   # the wipe is over
            | (col >= W[:, None]))                         # absorbed / the horizon
    final = np.argmax(stop, axis=1)
    k = np.arange(m)
    return t0 + final, X[k, final], Y[k, final]


def simulate_wipe_batch(positions, absorbed, actions, params: SDEParams, rng: np.random.Generator,
                        eps: float = 1e-9, handoff: int = 64, workers: int = 1, chunk: int = 128):
    """One wipe on each of B tables at once: the scheme of :func:`simulate_wipe_reference`.

    ``positions`` (B, n, 2), ``absorbed`` (B, n) bool, ``actions`` (B, 4) rows (x, y, theta, length)
    in the table frame. Returns new arrays ``(positions, absorbed)``; the inputs are not modified.
    Sampled per particle as described above; ``eps`` bounds the probability, per particle and wipe,
    that a back, side or table-edge exit is missed; below ``handoff`` rebounding particles (plus
    two per table) they are stepped explicitly rather than on the bridge (fewer numpy calls for
    small batches, fewer long walks for large ones). The tables are
    simulated ``chunk`` at a time (arrays that stay in cache), by ``workers`` threads (numpy
    releases the GIL; each thread draws from its own stream spawned from ``rng``, so the result
    is reproducible for a given ``rng`` state and ``workers``).
    """
    s = np.array(positions, dtype=float)
    z = np.array(absorbed, dtype=bool)
    actions = np.asarray(actions, dtype=float)
    if s.ndim != 3 or s.shape[-1] != 2 or z.shape != s.shape[:2] or actions.shape != (len(s), 4):
        raise ValueError(
            f"expected positions (B, n, 2), absorbed (B, n), actions (B, 4); got {s.shape}, {z.shape}, {actions.shape}"
        )
    starts = range(0, len(s), chunk)
    if workers > 1 and len(starts) > 1:
        streams = rng.spawn(workers)
        parts = np.array_split(np.arange(len(starts)), workers)

        def run(k):
            for i in parts[k]:
                sl = slice(starts[i], starts[i] + chunk)
                _wipe_chunk(s[sl], z[sl], actions[sl], params, streams[k], eps, handoff)

        with ThreadPoolExecutor(workers) as pool:
            list(pool.map(run, range(workers)))
    else:
        for i in starts:
            sl = slice(i, i + chunk)
            _wipe_chunk(s[sl], z[sl], actions[sl], params, rng, eps, handoff)
    return s, z


def _wipe_chunk(s, z, actions, params, rng, eps, handoff):
    """:func:`simulate_wipe_batch` on some tables, in place on ``s`` and ``z``."""
    c, cheap = _swept_candidates(s, z, actions, params, eps)
    m = len(c.u0)
    if m == 0:
        return
    # J: the inside step at whose end the particle is absorbed (a Poisson jump in that step):
    # P(J > j) = exp(-λ h j), so J = floor(E / (λ h)) + 1 with E ~ Exp(1).
    if params.lam > 0:
        J = np.minimum(rng.standard_exponential(m) / (params.lam * c.h), 2.0 ** 62).astype(np.int64) + 1
        n_max = np.minimum(c.n_tot, J)
    else:
        J, n_max = None, c.n_tot
    j_cert = end = n_max                                   # end: the last inside step possible
    rest = np.flatnonzero(~cheap)
    side = rest[:0]
    if len(rest):
        j_cert, end = n_max.copy(), n_max.copy()
        j_cert[rest], cap, side_only, j_side = _horizons(c.take(rest), n_max[rest], params, eps)
        end[rest] = np.minimum(n_max[rest], cap)
        side, j_side = rest[side_only], j_side[side_only]
        if len(side):                                      # a side exit ends the walk: a horizon
            j_cert[side], side_y = _side_walk(c.take(side), j_side, n_max[side], params, rng)
            end[side] = j_cert[side]
    T_f, X_f, L, waits, (pend, t, x, T_a, x_a) = _front_bridge(c, j_cert, params, rng, handoff + 2 * len(s))
    Y_f = c.sig * np.sqrt(T_f) * rng.standard_normal(m)  # no side exit before j_cert
    # Explicit: the rows still rebounding, and those that reached j_cert before the wipe ended.
    past = rest[(T_f[rest] == j_cert[rest]) & (j_cert[rest] < np.minimum(end[rest], c.n_tot[rest] - waits[rest]))]
    past = np.setdiff1d(past, pend, assume_unique=True)
    ex = np.concatenate([pend, past])
    if len(ex):
        t0 = np.concatenate([t, T_f[past]])
        e = c.take(ex)
        T_f[ex], X_f[ex], Y_f[ex] = _explicit(
            e, end[ex], params, rng, t0, np.concatenate([x, X_f[past]]),
            e.sig * np.sqrt(t0) * rng.standard_normal(len(ex)), L[ex], waits[ex],
            np.concatenate([T_a, T_f[past]]), np.concatenate([x_a, X_f[past]]), ~np.isin(ex, side))
    if len(side):                                          # their Y is the side walk's
        k = T_f[side] - j_side
        Y_f[side] = side_y(np.maximum(k, 0))
        e = np.flatnonzero(k < 0)                          # stopped before j_side: bridge to it
        if len(e):
            Y_f[side[e]] = _bridge(np.zeros(len(e)), 0.0, j_side[e].astype(float), Y_f[side[e]],
                                   T_f[side[e]].astype(float), c.sig[side[e]], rng)
    du = T_f * c.delta + X_f                              # displacement along and across the wipe
    flat = s.reshape(-1, 2)
    flat[c.f, 0] += du * c.cos - Y_f * c.sin
    flat[c.f, 1] += du * c.sin + Y_f * c.cos
    if J is not None:
        z.reshape(-1)[c.f] = T_f == J                      # took its J-th inside step: absorbed
