"""The whole-body optimal control problem of paper eq. (10), discretized by Euler, solved by fatrop.

Decision variables, in stage order (the order fatrop's Riccati recursion needs):
w = (x_0, u_0, x_1, u_1, ..., x_K), x = (r_x, r_y, psi, q1..q7), u = (u_r, u_psi, u1..u7).

- Dynamics, eq. (6) by forward Euler: x_{k+1} = x_k + dt_k f(x_k, u_k).
- Cost, eq. (7) by the rectangle rule, with weights:
      sum_k dt_k ( u_k' W_u u_k + w_p,k |p_e(x_{k+1}) - p_ref,k|^2 + w_R |R_e(x_{k+1}) e_y - R_ref,k e_y|^2 ).
  The orientation term is the paper's |I - R_e^T R_ref| read as in §VI: roll and yaw penalized,
  pitch not. With the wiper frame's x along the wipe and z into the table, pitch is the rotation
  about the pad's y axis (its 30 cm side), so only the column e_y of I - R_e^T R_ref is kept:
  |(I - R_e^T R_ref) e_y|^2 = |R_e e_y - R_ref e_y|^2, exactly invariant to pitch and zero only
  for zero roll and yaw error. It is squared (the paper's plain norm is not differentiable at 0).
- Joint position and velocity limits (box constraints on x_k and u_k).
- Self-collision, eq. (8): |p_i - p_j|^2 >= (r_i + r_j)^2 for the pairs of ``spheres.SphereCover``.
- Obstacles, eq. (9): a_kib' p_i(x_k) >= e_kib for every sphere i and box b at every knot, where
  (a, e) are parameters: the outward normal A_j* of the facet j* and b_j* + r_i + A_j* c; a
  zero row switches a pair off. ``facet_parameters`` chooses them (the paper's j*).

All the problem's data are parameters, so the solver is built once per (K, number of boxes) and
reused: a solve is only fatrop's iterations. Fatrop (shipped with CasADi) exploits the stage
structure: its cost is linear in K and in the number of inequalities per stage, where IPOPT's
sparse LDL^T of the whole KKT system dominated (see the issue's measurements).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .kinematics import Chain
from .spheres import SphereCover

NX, NU = 10, 9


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
    tol: float = 1e-4
    max_iter: int = 150
    print_level: int = 0


def unicycle_euler(x, u, dt):
    """x_{k+1} of eq. (6) by forward Euler."""
    f = ca.vertcat(ca.cos(x[2]) * u[0], ca.sin(x[2]) * u[0], u[1:])
    return x + dt * f


@dataclass(eq=False)
class WipeOcp:
    """The NLP of eq. (10) with K Euler steps and n_boxes obstacle slots, built once."""

    chain: Chain
    cover: SphereCover
    tool_pose: ca.Function
    K: int
    n_boxes: int
    weights: OcpWeights = field(default_factory=OcpWeights)
    options: SolverOptions = field(default_factory=SolverOptions)

    def __post_init__(self):
        K, B, m = self.K, self.n_boxes, len(self.cover.r)
        P = ca.SX.sym("p", self.n_params)
        x0, dt, p_ref, y_ref, w_p, A, E = self.unpack(P)
        X = [ca.SX.sym(f"x{k}", NX) for k in range(K + 1)]
        U = [ca.SX.sym(f"u{k}", NU) for k in range(K)]
        W_u = ca.DM(self.weights.w_u)
        lo_x, hi_x = self.chain.lower, self.chain.upper
        lo_u, hi_u = self._control_bounds()
        pairs, r = self.cover.pairs, self.cover.r
        g, lbg, ubg, J, w = [], [], [], 0, []

        def path(k, x):  # joint limits, eq. (8), eq. (9) at knot k >= 1
            Pk = self.cover.function(x)
            d = Pk[:, pairs[:, 0]] - Pk[:, pairs[:, 1]]
            g.extend([x[3:], ca.sum1(d * d).T])
            lbg.extend([lo_x[3:], (r[pairs[:, 0]] + r[pairs[:, 1]]) ** 2])
            ubg.extend([hi_x[3:], np.full(len(pairs), np.inf)])
            for b in range(B):
                g.append(ca.sum1(A[k - 1][b] * Pk).T - E[k - 1][b])
                lbg.append(np.zeros(m))
                ubg.append(np.full(m, np.inf))

        for k in range(K):  # per stage: the gap x_{k+1} - F(x_k, u_k), then stage k's path constraints
            x, u = X[k], U[k]
            w += [x, u]
            g.append(X[k + 1] - unicycle_euler(x, u, dt[k]))  # eq. (6)
            lbg.append(np.zeros(NX))
            ubg.append(np.zeros(NX))
            g.append(u)
            lbg.append(lo_u)
            ubg.append(hi_u)
            if k == 0:
                g.append(x - x0)
                lbg.append(np.zeros(NX))
                ubg.append(np.zeros(NX))
            else:
                path(k, x)
            p_e, R_e = self.tool_pose(X[k + 1])
            J += dt[k] * (  # eq. (7)
                ca.sum1(W_u * u * u)
                + w_p[k] * ca.sumsqr(p_e - p_ref[:, k])
                + self.weights.w_R * ca.sumsqr(R_e[:, 1] - y_ref[:, k])
            )
        w.append(X[K])
        path(K, X[K])
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        nlp = {"x": ca.vertcat(*w), "f": J, "g": ca.vertcat(*g), "p": P}
        self.solver = ca.nlpsol(
            "wipe_ocp",
            "fatrop",
            nlp,
            {
                "structure_detection": "auto",
                "equality": list(self.lbg == self.ubg),
                "expand": True,
                "print_time": False,
                "fatrop": {"print_level": self.options.print_level, "tol": self.options.tol, "max_iter": self.options.max_iter},
            },
        )
        self.g_function = ca.Function("g", [nlp["x"], P], [nlp["g"]])

    # ----------------------------------------------------------------------------- parameters
    @property
    def n_params(self) -> int:
        K, B, m = self.K, self.n_boxes, len(self.cover.r)
        return NX + K + 3 * K + 3 * K + K + K * B * 3 * m + K * B * m

    def unpack(self, P):
        """Split the parameter vector into (x0, dt, p_ref, y_ref, w_p, A[k][b] (3, m), E[k][b] (m,))."""
        K, B, m = self.K, self.n_boxes, len(self.cover.r)
        i = 0

        def take(n):
            nonlocal i
            i += n
            return P[i - n : i]

        x0, dt = take(NX), take(K)
        p_ref, y_ref = ca.reshape(take(3 * K), 3, K), ca.reshape(take(3 * K), 3, K)
        w_p = take(K)
        A = [[ca.reshape(take(3 * m), 3, m) for _ in range(B)] for _ in range(K)]
        E = [[take(m) for _ in range(B)] for _ in range(K)]
        return x0, dt, p_ref, y_ref, w_p, A, E

    @staticmethod
    def pack(x0, dt, p_ref, y_ref, w_p, A, E) -> np.ndarray:
        """Inverse of :meth:`unpack`; A (K, B, 3, m), E (K, B, m), p_ref/y_ref (K, 3)."""
        A = np.asarray(A)
        return np.concatenate(
            [x0, dt, np.asarray(p_ref).ravel(), np.asarray(y_ref).ravel(), w_p, A.transpose(0, 1, 3, 2).ravel(), np.asarray(E).ravel()]
        )

    def _control_bounds(self):
        v = self.chain.velocity
        return np.r_[-v[0], -v[2], -v[3:]], np.r_[v[0], v[2], v[3:]]

    # ---------------------------------------------------------------------------------- solve
    def solve(self, params: np.ndarray, X0: np.ndarray, U0: np.ndarray, lam_g0=None):
        """Solve from the guess (X0 (K+1, 10), U0 (K, 9)); returns (X, U, lam_g, stats)."""
        w0 = self.stack(X0, U0)
        args = dict(x0=w0, p=params, lbg=self.lbg, ubg=self.ubg)
        if lam_g0 is not None:
            args["lam_g0"] = lam_g0
        sol = self.solver(**args)
        X, U = self.unstack(np.array(sol["x"]).ravel())
        return X, U, np.array(sol["lam_g"]).ravel(), self.solver.stats()

    def stack(self, X, U) -> np.ndarray:
        return np.concatenate([np.r_[X[k], U[k]] for k in range(self.K)] + [X[self.K]])

    def unstack(self, w):
        K = self.K
        Z = w[: K * (NX + NU)].reshape(K, NX + NU)
        return np.vstack([Z[:, :NX], w[K * (NX + NU) :]]), Z[:, NX:]

    def constraint_violation(self, params, X, U) -> float:
        """Largest violation of the NLP's constraints (dynamics, limits, eqs. 8-9) at (X, U)."""
        gv = np.array(self.g_function(self.stack(X, U), params)).ravel()
        return float(max(np.max(self.lbg - gv), np.max(gv - self.ubg), 0.0))
