"""The discretization of eq. (6): the exact unicycle arc for held controls, and the dense
resampling of a plan that the controller receives."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from wipe_trajopt.ocp import NU, NX, unicycle_step
from wipe_trajopt.planner import PlanResult


def integrate_finely(x, u, dt, n=20000):
    """Eq. (6) by forward Euler with n tiny steps: the reference for the arc."""
    x = np.array(x, float)
    h = dt / n
    for _ in range(n):
        x = x + h * np.r_[np.cos(x[2]) * u[0], np.sin(x[2]) * u[0], u[1:]]
    return x


@pytest.mark.parametrize("u_psi", [0.0, 0.3, -1.0, 1.8])
def test_step_is_the_exact_arc_in_numpy_and_casadi(u_psi):
    rng = np.random.default_rng(3)
    x = np.r_[0.4, -0.2, 0.7, rng.uniform(-1, 1, 7)]
    u = np.r_[0.42, u_psi, rng.uniform(-0.5, 0.5, 7)]
    dt = 0.81
    exact = integrate_finely(x, u, dt)
    np.testing.assert_allclose(unicycle_step(x, u, dt), exact, atol=1e-4)
    X, U = ca.SX.sym("x", NX), ca.SX.sym("u", NU)
    f = ca.Function("f", [X, U], [unicycle_step(X, U, dt)])
    np.testing.assert_allclose(np.array(f(x, u)).ravel(), exact, atol=1e-4)
    if u_psi != 0.0:  # forward Euler's chord is off the arc by centimetres here
        euler = x[:2] + dt * u[0] * np.array([np.cos(x[2]), np.sin(x[2])])
        assert np.linalg.norm(euler - exact[:2]) > 0.02


def test_resampled_plan_follows_the_arcs_and_meets_every_knot():
    rng = np.random.default_rng(0)
    times = np.r_[0.0, np.cumsum(rng.uniform(0.2, 1.5, 6))]
    U = np.c_[rng.uniform(-0.4, 0.4, 6), rng.uniform(-1, 1, 6), rng.uniform(-0.3, 0.3, (6, 7))]
    X = [np.r_[0.0, 0.0, 0.3, np.zeros(7)]]
    for k in range(6):
        X.append(unicycle_step(X[-1], U[k], times[k + 1] - times[k]))
    plan = PlanResult(True, "ok", times, np.array(X), U)
    t, x, v = plan.resampled(dt_max=0.1)
    assert np.all(np.diff(t) > 0) and np.max(np.diff(t)) <= 0.1 + 1e-12
    assert t[0] == 0.0 and t[-1] == times[-1]
    for k, tk in enumerate(times):  # every knot is among the samples, with its state
        i = int(np.argmin(np.abs(t - tk)))
        assert t[i] == pytest.approx(tk) and x[i] == pytest.approx(X[k], abs=1e-9)
    # Between samples the motion is the unicycle's: position increments match the velocities.
    dpos = np.diff(x[:, :2], axis=0)
    pred = v[:-1, :2] * np.diff(t)[:, None]
    assert np.max(np.linalg.norm(dpos - pred, axis=1)) < 0.01
    heading = np.c_[np.cos(x[:, 2]), np.sin(x[:, 2])]
    lateral = np.abs(heading[:-1, 0] * v[:-1, 1] - heading[:-1, 1] * v[:-1, 0])  # the 2-D cross product
    assert np.max(lateral) < 1e-9  # never sideways
    assert np.all(v[-1] == 0)
