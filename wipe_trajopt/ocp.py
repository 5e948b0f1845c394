"""The whole-body optimal control problem of paper eq. (10), discretized by Euler, solved by fatrop.

Decision variables, in stage order (the order fatrop's Riccati recursion needs):
w = (x_0, b_0, u_0, x_1, b_1, u_1, ..., x_K, b_K), x = (r_x, r_y, psi, q1..q7), u = (u_r, u_psi, u1..u7),
b_k = (u_r, u_psi) of stage k - 1 (b_0 = 0: the base starts at rest).

- Dynamics, eq. (6), integrated exactly over each step for controls held constant (the base
  drives an arc, not the paper's Euler chord): see :func:`unicycle_step`. The arm is Euler's.
- Cost, eq. (7) by the rectangle rule, with weights:
      sum_k dt_k ( u_k' W_u u_k + w_p,k |p_e(x_{k+1}) - p_ref,k|^2 + w_R |R_e(x_{k+1}) e_y - R_ref,k e_y|^2 ).
  The orientation term is the paper's |I - R_e^T R_ref| read as in §VI: roll and yaw penalized,
  pitch not. With the wiper frame's x along the wipe and z into the table, pitch is the rotation
  about the pad's y axis (its 30 cm side), so only the column e_y of I - R_e^T R_ref is kept:
  |(I - R_e^T R_ref) e_y|^2 = |R_e e_y - R_ref e_y|^2, exactly invariant to pitch and zero only
  for zero roll and yaw error. It is squared (the paper's plain norm is not differentiable at 0).
- Joint position and velocity limits (box constraints on x_k and u_k), and a bound on the base's
  acceleration, |u_k - u_{k-1}| <= a min(dt_k, 0.3 s) for (u_r, u_psi) from rest
  (``WipeOcp.base_acceleration``, ``base_ramp_time``; not in the paper). Each stage state carries
  the previous base controls so that the bound stays stage-wise (``NB``).
- Near the table (descent, wipe, lift) a bound on the pad's tilt, z_e' n >= cos(beta_max): pitch is
  free in the cost, and this keeps the flange above the table when the pad touches it (the pad's
  own spheres may sink ``planner.CONTACT_SINK`` into the top; everything else keeps its radius).
- Self-collision, eq. (8), for every listed pair at every knot, as the half-plane
  n'(p_i - p_j) >= r_i + r_j with n the pair's unit direction at the previous iterate (a
  parameter): it implies |p_i - p_j| >= r_i + r_j, without the squared distance's negative
  curvature. Obstacles, eq. (9): A_j*'(p_i - c) >= b_j* + r_i, a fixed number of rows per sphere
  and knot (``Slots``) whose facet normal and offset are parameters: the planner fills them with
  the facets of the boxes near each sphere, re-linearizes both between its outer rounds and
  checks every sphere, pair and box afterwards (``planner``).
- Eqs. (8)-(9) also half-way between knots, at (x_k + x_{k+1}) / 2 (the knots are up to 1.5 s apart).

All the problem's data are parameters, so the solver is built once (a few seconds) and reused.
The solver is fatrop (shipped with CasADi), an interior-point method whose Newton steps are a
Riccati recursion over the stages, with the exact Hessian (why: docs/decisions.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .kinematics import Chain
from .spheres import SphereCover

NX, NU = 10, 9
#: The solver's stage state carries the previous stage's base controls (u_r, u_psi) after x, so
#: that the base's acceleration bound couples consecutive controls stage by stage (fatrop's
#: structure allows constraints on (x_k, u_k) only). Callers see x alone: stack/unstack add and
#: drop the two.
NB = 2


@dataclass(frozen=True)
class OcpWeights:
    """Weights of the cost (7): control effort, tool position and tool orientation."""

    w_u: tuple[float, ...] = (1.0, 1.0) + (1.0,) * 7
    """Per-control weights of |u|^2 (u_r, u_psi, u1..u7)."""
    w_p: float = 200.0
    """Tool position error weight outside the contact phase (1/m^2)."""
    w_p_contact: float = 2000.0
    """Tool position error weight during the contact (wiping) phase."""
    w_R: float = 20.0
    """Roll/yaw orientation error weight."""


@dataclass(frozen=True)
class SolverOptions:
    """The NLP solver and its termination."""

    solver: str = "fatrop"
    """``fatrop`` (structure-exploiting interior point) or ``ipopt`` (general sparse, for comparison)."""
    tol: float = 1e-2
    """Overall (mostly dual) tolerance: feasibility is checked by the planner to 1e-3 anyway."""
    max_iter: int = 150
    print_level: int = 0
    extra: dict = field(default_factory=dict)
    """Further options for the solver's own option dictionary."""
    warm: dict = field(default_factory=lambda: {"mu_init": 1e-3, "bound_push": 1e-4, "bound_frac": 1e-4})
    """Options of a second solver instance for starts from the solution of a nearby problem (a
    re-plan from the previous plan): a small initial barrier parameter and bound push, so the
    interior point does not first walk away from that solution (fatrop 1.1's CasADi interface
    takes no multipliers). Used for re-plans only, not for the planner's outer rounds."""


def control_bounds(chain: Chain) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of u = (u_r, u_psi, u1..u7) from the URDF's velocity limits (base_x's is the forward speed)."""
    v = chain.velocity
    return -np.r_[v[0], v[2:]], np.r_[v[0], v[2:]]


def sinc_half(a):
    """sin(a/2) / (a/2) by its Taylor series to a^6 (error < 3e-6 for |a| <= 2): smooth at a = 0."""
    h2 = (a / 2) ** 2
    return 1 - h2 / 6 + h2 * h2 / 120 - h2 * h2 * h2 / 5040


def unicycle_step(x, u, dt):
    """x_{k+1} of eq. (6) for controls held over the step: the exact unicycle arc.

    Forward Euler moves the base along its initial heading; with the knots 0.2-1.5 s apart that
    chord leaves the arc the real base drives by up to ~14 cm (turning at 1 rad/s), which no
    controller can follow. The arc: heading change a = u_psi dt, displacement u_r dt sinc(a/2)
    along the mean heading psi + a/2; it tends to forward Euler as dt -> 0."""
    if isinstance(x, np.ndarray):  # numpy: states, controls and steps broadcast over leading axes
        u, dt = np.asarray(u, float), np.asarray(dt, float)[..., None]
        lead = np.broadcast_shapes(x.shape[:-1], u.shape[:-1], dt.shape[:-1])
        x = np.broadcast_to(x, lead + x.shape[-1:])
        a = u[..., 1:2] * dt
        chord, mid = u[..., :1] * dt * sinc_half(a), x[..., 2:3] + a / 2
        return np.concatenate(
            [x[..., :1] + chord * np.cos(mid), x[..., 1:2] + chord * np.sin(mid), x[..., 2:] + dt * u[..., 1:]], axis=-1
        )
    a = u[1] * dt
    chord = u[0] * dt * sinc_half(a)
    mid = x[2] + a / 2
    return ca.vertcat(x[0] + chord * ca.cos(mid), x[1] + chord * ca.sin(mid), x[2:] + dt * u[1:])


@dataclass(frozen=True)
class Slots:
    """Rows of eq. (9) per knot: each sphere has ``facets`` rows, filled by the planner."""

    facets: int = 2
    """Rows a'p_i(x) >= e per sphere and knot: one for each of the sphere's nearest boxes (its
    facet j* of eq. 9). Eq. (8) has one row per listed pair and knot, always present."""


@dataclass(eq=False)
class WipeOcp:
    """The NLP of eq. (10) with K Euler steps and fixed constraint rows, built once.

    Eq. (9): each sphere i has ``slots.facets`` rows a'p_i(x) >= e per knot whose facet normal a
    (the A_j* of the box the sphere is nearest to) and offset e are parameters, so the planner can
    re-select the facet j* (and leave a far box out: a = 0, e = -1) without rebuilding the solver.
    Eq. (8): one half-plane row n'(p_i - p_j) >= rho per listed pair and knot, the direction n and
    rho = r_i + r_j parameters (the start state's overlap may shrink rho).
    """

    chain: Chain
    cover: SphereCover
    tool_pose: ca.Function
    K: int
    weights: OcpWeights = field(default_factory=OcpWeights)
    options: SolverOptions = field(default_factory=SolverOptions)
    slots: Slots = field(default_factory=Slots)
    base_acceleration: tuple[float, float] = (1.0, 2.0)
    """Largest change of (u_r, u_psi) per second between consecutive stages (m/s², rad/s²). The
    paper's cost (7) and eq. (6) let the base reverse from -0.25 to +0.5 m/s at a knot; a real
    base (the sim's ramps at 1.5 m/s², 3 rad/s²) lagged 3 cm there, the arm making up for it
    lagged in turn, and the pad dropped 3.7 cm onto the crumbs on the table (25 N in transit)."""
    base_ramp_time: float = 0.3
    """The bound applies to a stage's change of (u_r, u_psi) as if it happened over
    min(dt_k, base_ramp_time): |u_k - u_{k-1}| <= a min(dt_k, base_ramp_time), and |u_0| from rest.
    Over a whole step of 1.4 s the bound let the yaw rate reverse from -0.8 to +0.8 rad/s at a
    knot; the controller ramps each change over ``base_smoothing`` (0.4 s) centred on the knot,
    and its base then strayed 2 cm and 5 deg from the plan, enough for an arm link to touch a
    chair the plan cleared."""

    def __post_init__(self):
        K = self.K
        P = ca.SX.sym("p", self.n_params)
        x0, dt, p_ref, y_ref, w_p, z_dir, z_min, a, e, n, rho, a_mid, e_mid, n_mid, rho_mid = self.unpack(P)
        X = [ca.SX.sym(f"x{k}", NX + NB) for k in range(K + 1)]  # x, then the previous stage's (u_r, u_psi)
        U = [ca.SX.sym(f"u{k}", NU) for k in range(K)]
        W_u = ca.DM(self.weights.w_u)
        lo_x, hi_x = self.chain.lower[3:], self.chain.upper[3:]
        lo_u, hi_u = control_bounds(self.chain)
        m, L = len(self.cover.r), self.slots.facets
        i, j = self.cover.pairs.T
        g, lbg, ubg, res, w = [], [], [], [], []

        def spheres(x, a_k, e_k, n_k, rho_k):  # eq. (9) rows, then eq. (8) rows, at the state x
            P_x = self.cover.function(x)  # (3, m) sphere centres p_i(x)
            obstacle = [ca.sum1(a_k[ob] * P_x).T - e_k[:, ob] for ob in range(L)]  # A_j*'p_i - (A_j*'c + b_j* + r_i)
            d = P_x[:, i] - P_x[:, j]
            g.extend([*obstacle, ca.sum1(n_k * d).T - rho_k])  # n'(p_i - p_j) - (r_i + r_j), implies eq. (8)
            lbg.extend([np.zeros(m * L), np.zeros(len(i))])
            ubg.extend([np.full(m * L, np.inf), np.full(len(i), np.inf)])

        def path(k, x):  # joint limits, pad tilt, eqs. (8)-(9) at knot k >= 1
            R_e = self.tool_pose(x)[1]
            g.extend([x[3:], R_e[:, 2].T @ z_dir[:, k - 1] - z_min[k - 1]])
            lbg.extend([lo_x, [0.0]])
            ubg.extend([hi_x, [np.inf]])
            spheres(x, a[k - 1], e[k - 1], n[k - 1], rho[:, k - 1])

        acc = np.asarray(self.base_acceleration, float)
        for k in range(K):  # per stage: the gap x_{k+1} - F(x_k, u_k), then stage k's path constraints
            x_aug, u = X[k], U[k]
            x, u_prev = x_aug[:NX], x_aug[NX:]
            w += [x_aug, u]
            x_next = unicycle_step(x, u, dt[k])
            g.append(X[k + 1] - ca.vertcat(x_next, u[:NB]))  # eq. (6), exact for held controls; carry (u_r, u_psi)
            lbg.append(np.zeros(NX + NB))
            ubg.append(np.zeros(NX + NB))
            g.append(u)
            lbg.append(lo_u)
            ubg.append(hi_u)
            if k == 0:  # the start: x given, the base at rest
                g.append(ca.vertcat(x - x0, u_prev))
                lbg.append(np.zeros(NX + NB))
                ubg.append(np.zeros(NX + NB))
            # The base's acceleration bound, the step's change taken over at most base_ramp_time.
            g.append((u[:NB] - u_prev) / ca.fmin(dt[k], self.base_ramp_time))
            lbg.append(-acc)
            ubg.append(acc)
            if k > 0:
                path(k, x)
            # Eqs. (8)-(9) half-way to the next knot too, at (x_k + x_{k+1}) / 2, a function of
            # (x_k, u_k) by eq. (6): the knots are up to 1.5 s apart, and between them the arm
            # sweeps through what no knot sees.
            spheres(0.5 * (x + x_next), a_mid[k], e_mid[k], n_mid[k], rho_mid[:, k])
            p_e, R_e = self.tool_pose(X[k + 1][:NX])
            # eq. (7), rectangle rule: dt_k |r_k|^2
            res.append(
                ca.sqrt(dt[k])
                * ca.vertcat(
                    ca.sqrt(W_u) * u,
                    ca.sqrt(w_p[k]) * (p_e - p_ref[:, k]),
                    np.sqrt(self.weights.w_R) * (R_e[:, 1] - y_ref[:, k]),
                )
            )
        w.append(X[K])
        path(K, X[K][:NX])
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        nlp = {"x": ca.vertcat(*w), "f": ca.sumsqr(ca.vertcat(*res)), "g": ca.vertcat(*g), "p": P}
        o = self.options
        if o.solver == "fatrop":
            opts = {
                "structure_detection": "auto",
                "equality": list(self.lbg == self.ubg),
                "fatrop": {"print_level": o.print_level, "tol": o.tol, "max_iter": o.max_iter, **o.extra},
            }
        else:
            opts = {
                "ipopt": {"print_level": o.print_level, "tol": o.tol, "max_iter": o.max_iter, "sb": "yes", **o.extra}
            }
        self.solver = ca.nlpsol("wipe_ocp", o.solver, nlp, {"print_time": False, "expand": True, **opts})
        self.warm_solver = self.solver
        if o.solver == "fatrop" and o.warm:
            opts["fatrop"] = {**opts["fatrop"], **o.warm}
            self.warm_solver = ca.nlpsol("wipe_ocp_warm", o.solver, nlp, {"print_time": False, "expand": True, **opts})
        self.g_function = ca.Function("g", [nlp["x"], P], [nlp["g"]])

    # ----------------------------------------------------------------------------- parameters
    def _layout(self):
        """(name, per-knot shape, as_list): the parameter vector holds x0, then K of each block,
        knot-major; as_list blocks become one list of CasADi matrices per knot (split along the
        last axis), the others one (n, K) matrix."""
        m, L, n_pairs = len(self.cover.r), self.slots.facets, len(self.cover.pairs)
        return [
            ("dt", (1,), False),
            ("p_ref", (3,), False),
            ("y_ref", (3,), False),
            ("w_p", (1,), False),
            ("z_dir", (3,), False),
            ("z_min", (1,), False),
            ("a", (3, m, L), True),
            ("e", (m, L), True),
            ("n", (3, n_pairs), True),
            ("rho", (n_pairs,), False),
            ("a_mid", (3, m, L), True),
            ("e_mid", (m, L), True),
            ("n_mid", (3, n_pairs), True),
            ("rho_mid", (n_pairs,), False),
        ]

    @property
    def n_params(self) -> int:
        return NX + self.K * sum(int(np.prod(shape)) for _, shape, _ in self._layout())

    def unpack(self, P):
        """(x0, dt, p_ref (3, K), y_ref (3, K), w_p, z_dir (3, K), z_min, a[k][l] (3, m), e[k] (m, L), n[k] (3, P),
        rho (P, K), and a, e, n, rho again for the points half-way between knots k and k+1)."""
        out, i = [P[:NX]], NX
        for _, shape, as_list in self._layout():
            n = int(np.prod(shape))
            block = P[i : i + self.K * n]
            i += self.K * n
            if as_list:  # knot k's array, stored column-major (pack), read back as matrices
                knots = [block[k * n : (k + 1) * n] for k in range(self.K)]
                if len(shape) == 3:  # (3, m, L): L matrices (3, m)
                    step = shape[0] * shape[1]
                    out.append(
                        [
                            [ca.reshape(b[m * step : (m + 1) * step], shape[0], shape[1]) for m in range(shape[2])]
                            for b in knots
                        ]
                    )
                else:
                    out.append([ca.reshape(b, *shape) for b in knots])
            else:
                out.append(ca.reshape(block, n, self.K) if n > 1 else block)
        return tuple(out)

    def pack(self, x0, **values) -> np.ndarray:
        """Inverse of :meth:`unpack`: per-knot arrays of shape (K, *shape), numpy row-major."""
        rows = [np.asarray(x0, float).ravel()]
        for name, shape, _ in self._layout():
            v = np.asarray(values[name], float).reshape(self.K, *shape)
            if v.ndim > 2:  # knot k's array column-major, as CasADi reshapes
                v = v.transpose(0, *range(v.ndim - 1, 0, -1))
            rows.append(v.ravel())
        return np.concatenate(rows)

    # ---------------------------------------------------------------------------------- solve
    def solve(self, params: np.ndarray, X0: np.ndarray, U0: np.ndarray, lam_g0=None, warm: bool = False):
        """Solve from the guess (X0 (K+1, 10), U0 (K, 9)); returns (X, U, lam_g, stats).

        ``warm``: the guess is the solution of a nearby problem (a re-plan): the warm-start solver."""
        w0 = self.stack(X0, U0)
        args = dict(x0=w0, p=params, lbg=self.lbg, ubg=self.ubg)
        solver = self.warm_solver if warm else self.solver
        if lam_g0 is not None:
            args["lam_g0"] = lam_g0
        sol = solver(**args)
        X, U = self.unstack(np.array(sol["x"]).ravel())
        return X, U, np.array(sol["lam_g"]).ravel(), solver.stats()

    def stack(self, X, U) -> np.ndarray:
        """w from X (K+1, 10) and U (K, 9): each stage state followed by the previous stage's base
        controls (zero before the first: the base starts at rest)."""
        prev = np.vstack([np.zeros((1, NB)), U[:, :NB]])
        return np.concatenate([np.r_[X[k], prev[k], U[k]] for k in range(self.K)] + [np.r_[X[self.K], prev[self.K]]])

    def unstack(self, w):
        K = self.K
        Z = w[: K * (NX + NB + NU)].reshape(K, NX + NB + NU)
        return np.vstack([Z[:, :NX], w[K * (NX + NB + NU) : K * (NX + NB + NU) + NX]]), Z[:, NX + NB :]

    def constraint_violation(self, params, X, U) -> float:
        """Largest violation of the NLP's constraints (dynamics, limits, eqs. 8-9) at (X, U)."""
        gv = np.array(self.g_function(self.stack(X, U), params)).ravel()
        return float(max(np.max(self.lbg - gv), np.max(gv - self.ubg), 0.0))
