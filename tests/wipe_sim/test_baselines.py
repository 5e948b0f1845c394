"""The hand-written policies: their geometry, and how they do in the environment."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wipe_sim.baselines import CenterBaseline, CovarianceBaseline, GreedyBaseline, dirty_points
from wipe_sim.env import EnvConfig, WipeVectorEnv, action_bounds
from wipe_sim.sde import SDEParams

P = SDEParams()
CENTRE = np.array([0.5, 0.5])


def _end(action):
    x, y, th, ell = action
    return np.array([x + ell * math.cos(th), y + ell * math.sin(th)])


def _mask(*pixels):
    m = np.zeros((64, 64), np.uint8)
    for r, c in pixels:
        m[r, c] = 255
    return m


def test_dirty_points_are_pixel_centres_in_the_table_frame():
    np.testing.assert_allclose(dirty_points(_mask((0, 63)), P), [[63.5 / 64, 0.5 / 64]])
    assert dirty_points(np.zeros((1, 64, 64), np.uint8), P).shape == (0, 2)


def test_center_baseline_wipes_to_the_centre_rotating_by_a_quarter_pi():
    pol = CenterBaseline()
    actions = [pol.act(np.zeros((64, 64), np.uint8)) for _ in range(9)]
    thetas = [a[2] for a in actions]
    np.testing.assert_allclose(np.diff(np.unwrap(thetas)), math.pi / 4, atol=1e-12)
    for a in actions:
        np.testing.assert_allclose(_end(a), CENTRE, atol=1e-9)
        assert min(a[0], a[1]) >= 0.01 - 1e-9 and max(a[0], a[1]) <= 0.99 + 1e-9  # starts at the edge
    assert actions[0][3] == pytest.approx(0.49)
    pol.reset()
    assert pol.act(None) == actions[0]


def test_covariance_baseline_wipes_along_the_principal_axis_toward_the_centre():
    line = _mask(*[(40, c) for c in range(5, 25)])  # along x, left of the centre
    x, y, th, ell = CovarianceBaseline().act(line)
    assert math.cos(th) == pytest.approx(1.0, abs=1e-9)  # +x: toward the centre
    pts = dirty_points(line, P)
    assert x < pts[:, 0].min() and _end((x, y, th, ell))[0] > pts[:, 0].max() - 0.05


def test_greedy_starts_behind_the_farthest_dirt_and_ends_at_the_centre():
    mask = _mask((32, 40), (5, 60), (30, 30))  # (5, 60) is the farthest
    x, y, th, ell = GreedyBaseline().act(mask)
    far = dirty_points(_mask((5, 60)), P)[0]
    d = np.array([math.cos(th), math.sin(th)])
    np.testing.assert_allclose(d, (CENTRE - far) / np.linalg.norm(CENTRE - far), atol=1e-9)
    np.testing.assert_allclose(_end((x, y, th, ell)), CENTRE, atol=1e-9)
    assert np.dot(far - (x, y), d) >= -P.wiper_along / 2  # the farthest dirt is not behind the wiper
    # Once the dirt is gathered within 20 cm of the centre, the wipe runs 20 cm past it.
    near = _mask((32, 40), (38, 38))  # (38, 38) is the farther, 14 cm out
    x, y, th, ell = GreedyBaseline().act(near)
    far = dirty_points(_mask((38, 38)), P)[0]
    assert ell == pytest.approx(np.linalg.norm(CENTRE - far) + P.wiper_along / 2 + 0.2)
    with pytest.raises(ValueError, match="dirt mask"):
        GreedyBaseline().act(np.zeros((64, 64, 3), np.uint8))


@pytest.mark.parametrize("policy", [CenterBaseline, CovarianceBaseline, GreedyBaseline])
def test_actions_are_in_the_action_space_and_empty_masks_are_no_ops(policy):
    low, high = action_bounds(P)
    rng = np.random.default_rng(0)
    pol = policy()
    for _ in range(50):
        mask = np.where(rng.random((64, 64)) < rng.uniform(0.001, 0.2), 255, 0).astype(np.uint8)
        a = np.array(pol.act(mask))
        assert np.all(a >= low - 1e-9) and np.all(a <= high + 1e-6), a
    if not isinstance(pol, CenterBaseline):
        assert pol.act(np.zeros((64, 64), np.uint8))[3] == 0.0


def _rollouts(task, make, episodes=40, seed=0):
    """Wipes to termination (21 = not within N) and whether any particle left the table, per episode."""
    env = WipeVectorEnv(task, episodes, seed=seed, config=EnvConfig(task=task))
    obs, _ = env.reset()
    policies = [make() for _ in range(episodes)]
    wipes = np.full(episodes, 21)
    off = np.zeros(episodes, bool)
    for i in range(env.config.max_wipes):
        obs, _, term, trunc, info = env.step(np.array([p.act(o) for p, o in zip(policies, obs)]))
        active = wipes == 21
        off |= active & info.get("final_off_table", info["off_table"])
        wipes[active & term] = i + 1
        if (term | trunc).all():
            break
    return wipes, off


@pytest.mark.parametrize("task", ["crumbs", "spills"])
def test_greedy_beats_the_centre_baseline_and_nothing_leaves_the_table(task):
    centre, centre_off = _rollouts(task, CenterBaseline)
    greedy, greedy_off = _rollouts(task, GreedyBaseline)
    assert not centre_off.any() and not greedy_off.any()
    assert np.median(greedy) < np.median(centre)
    assert (greedy <= 20).mean() >= 0.95  # the heuristic finishes within N
