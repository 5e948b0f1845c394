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


def test_a_rounded_route_follows_its_polyline_within_the_arcs_and_beats_turning_in_place():
    """The drive's rounded corners (planner._rounded_steps): from rest to rest around a square
    corner and a short zig, the held controls (eq. 6) end at the route's end facing its last side,
    within the speed limits, never farther from the polyline than the arcs cut, and sooner than
    stopping to turn at each corner."""
    from wipe_trajopt.planner import DRIVE_ACCELERATION, DRIVE_STEP, _rounded_steps, _trapezoid

    v, omega, acc, radius = 0.45, 0.9, DRIVE_ACCELERATION[0], 0.3
    points = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.2], [0.4, 1.5]])
    steps = _rounded_steps(points, v, omega, acc, radius)
    x = np.r_[0.0, 0.0, 0.0, np.zeros(7)]
    path = [x[:2]]
    for dt, u_r, u_psi in steps:
        assert 0.0 <= u_r <= v + 1e-9 and abs(u_psi) <= omega + 1e-9
        for h in np.linspace(dt / 4, dt, 4):  # along the arc of each held control too
            path.append(unicycle_step(x, np.r_[u_r, u_psi, np.zeros(7)], h)[:2])
        x = unicycle_step(x, np.r_[u_r, u_psi, np.zeros(7)], dt)
    assert np.linalg.norm(x[:2] - points[-1]) < 0.01
    last = points[-1] - points[-2]
    assert np.angle(np.exp(1j * (x[2] - np.arctan2(last[1], last[0])))) == pytest.approx(0.0, abs=1e-6)
    assert max(steps[0][1], steps[-1][1]) <= 1.01 * acc * DRIVE_STEP / 2  # from rest, to rest

    def to_polyline(p):
        a, b = points[:-1], points[1:]
        t = np.clip(np.einsum("ij,ij->i", p - a, b - a) / np.einsum("ij,ij->i", b - a, b - a), 0, 1)
        return np.min(np.linalg.norm(a + t[:, None] * (b - a) - p, axis=1))

    assert max(to_polyline(p) for p in path) <= radius * (np.sqrt(2) - 1) + 0.01  # the 90 deg corner's cut
    sides = np.linalg.norm(np.diff(points, axis=0), axis=1)
    turns = np.abs(np.angle(np.exp(1j * np.diff(np.arctan2(*np.diff(points, axis=0).T[::-1])))))
    in_place = sum(_trapezoid(d, v, acc)[0] * len(_trapezoid(d, v, acc)[1]) for d in sides) + sum(
        _trapezoid(t, omega, DRIVE_ACCELERATION[1])[0] * len(_trapezoid(t, omega, DRIVE_ACCELERATION[1])[1])
        for t in turns
    )
    assert sum(s[0] for s in steps) < in_place - 1.5
    # a hairpin on short sides: tight arcs, slow on them, never turning faster than omega
    hairpin = _rounded_steps(np.array([[0.0, 0.0], [0.5, 0.0], [0.5, 0.05], [0.0, 0.1]]), v, omega, acc, radius)
    assert max(abs(w) for _, _, w in hairpin) <= omega * 1.01
