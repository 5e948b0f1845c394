"""The action shield: wipes that would push dirt over a table edge are shortened until they push
none off in the SDE of eq. (1); wipes that push nothing off are left as they are."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from wipe_planner.policy import SHIELD_MARGIN, SHIELD_SIGMAS, Policy, cut_at_edge, reached_dirt, shield
from wipe_planner.sac import Actor, Encoder
from wipe_sim.env import observe
from wipe_sim.sde import SDEParams, off_table, simulate_wipe_batch

P = SDEParams.spills(lam=0.0)  # no absorption: every particle the wiper meets is pushed to the end
HA = P.wiper_along / 2


def spread(length: float) -> float:
    """How far inside an edge the shield stops carried dirt: the margin and 5 σ of eq. (1)'s noise."""
    return SHIELD_MARGIN + SHIELD_SIGMAS * P.alpha * math.sqrt(P.v * length)


def blob(centre, std, n=1000, seed=0) -> np.ndarray:
    return np.clip(np.random.default_rng(seed).normal(centre, std, (n, 2)), 0.0, 1.0)


def mask_of(particles: np.ndarray) -> np.ndarray:
    return observe(particles, np.zeros(len(particles), bool), P)


def pushed_off(particles: np.ndarray, wipe, seed: int = 0) -> int:
    """Particles on the table before the wipe and off it after (the SDE, numba kernel)."""
    s, z = simulate_wipe_batch(
        particles[None], np.zeros((1, len(particles)), bool), np.asarray(wipe)[None], P, np.random.default_rng(seed)
    )
    x, y = s[0, :, 0], s[0, :, 1]
    return int(np.sum(~z[0] & ((x < 0) | (x > 1) | (y < 0) | (y > 1))))


@pytest.mark.parametrize("use_mask", [False, True])
def test_a_wipe_toward_an_edge_is_shortened_to_stop_a_margin_short_and_pushes_nothing_off(use_mask):
    dirt = blob((0.8, 0.5), 0.04)
    wipe = (0.5, 0.5, 0.0, 0.6)  # ends at x = 1.1: the dirt goes over x = 1
    assert pushed_off(dirt, wipe) > 100
    safe = shield([wipe], mask_of(dirt)[None] if use_mask else None, P)[0]
    assert safe[:3] == pytest.approx(wipe[:3])
    assert safe[3] == pytest.approx(1.0 - spread(0.6) - HA - 0.5)  # front edge at x = 1 - margin - 5 σ
    assert pushed_off(dirt, safe) == 0
    s, _ = simulate_wipe_batch(dirt[None], np.zeros((1, 1000), bool), safe[None], P, np.random.default_rng(0))
    assert np.mean(s[0, :, 0] > 0.9) > 0.3  # the shortened wipe still gathers the dirt


@pytest.mark.parametrize("theta", [0.0, math.pi, 0.05, math.pi - 0.05, 2 * math.pi - 0.03])
def test_a_wipe_along_an_edge_does_not_diffuse_the_dirt_beside_it_off_the_table(theta):
    """The issue's case: 400 particles within 4 mm of the edge y = 0, a wipe parallel to it (or
    nearly), whose strip covers them: without the diffusion term about a third went over."""
    rng = np.random.default_rng(0)
    dirt = np.column_stack([rng.uniform(0.3, 0.7, 400), rng.uniform(0.0, 0.004, 400)])
    x0 = 0.1 if math.cos(theta) > 0 else 0.9
    wipe = (x0, 0.12, theta, 0.8)  # the strip y in [-0.03, 0.27] sweeps the dirt
    if theta in (0.0, math.pi):  # what was shipped: the noise was not bounded
        old = shield([wipe], mask_of(dirt)[None], P, sigmas=0.0)[0]
        assert old[3] > 0.5 and sum(pushed_off(dirt, old, seed) for seed in range(5)) > 100
    safe = shield([wipe], mask_of(dirt)[None], P)[0]
    assert all(pushed_off(dirt, safe, seed) == 0 for seed in range(20))
    assert reached_dirt([safe], mask_of(dirt)[None], P)[0] == 0  # it stops before that dirt


def test_a_wipe_leaving_an_edge_still_cleans_the_dirt_on_it():
    rng = np.random.default_rng(0)
    dirt = np.column_stack([rng.uniform(0.4, 0.6, 300), rng.uniform(0.0, 0.004, 300)])
    wipe = (0.5, 0.0, math.pi / 2, 0.4)  # straight away from y = 0
    safe = shield([wipe], mask_of(dirt)[None], P)[0]
    assert safe[3] == pytest.approx(0.4)
    assert all(pushed_off(dirt, safe, seed) == 0 for seed in range(20))


def test_a_wipe_well_inside_the_table_is_unchanged():
    dirt = blob((0.4, 0.4), 0.05)
    wipes = np.array([(0.2, 0.4, 0.0, 0.5), (0.5, 0.2, math.pi / 2, 0.6), (0.8, 0.8, 1.25 * math.pi, 0.5)])
    for masks in (None, np.repeat(mask_of(dirt)[None], 3, 0)):
        assert np.array_equal(shield(wipes, masks, P), wipes)


def test_with_the_mask_only_dirt_the_wipe_carries_bounds_its_length():
    wipe = (0.3, 0.5, math.pi / 2, 0.6)  # ends at y = 1.1 on the column x in [0.15, 0.45]
    clean_path = blob((0.8, 0.8), 0.03)  # dirt beside the strip: not pushed
    dirt_ahead = blob((0.3, 0.7), 0.03)
    assert pushed_off(clean_path, wipe) == 0 and pushed_off(dirt_ahead, wipe) > 100
    assert shield([wipe], mask_of(clean_path)[None], P)[0, 3] == pytest.approx(0.6)
    assert shield([wipe], None, P)[0, 3] == pytest.approx(1 - spread(0.6) - HA - 0.5)
    safe = shield([wipe], mask_of(dirt_ahead)[None], P)[0]
    assert safe[3] == pytest.approx(1 - spread(0.6) - HA - 0.5) and pushed_off(dirt_ahead, safe) == 0
    behind = (0.3, 0.9, -math.pi / 2, 0.6)  # away from the dirt's near edge: unchanged
    assert shield([behind], mask_of(dirt_ahead)[None], P)[0, 3] == pytest.approx(0.6)


def test_dirt_under_a_wiper_that_already_overhangs_the_edge_it_moves_to_gets_a_wipe_of_length_zero():
    dirt = blob((0.03, 0.5), 0.01)
    wipe = (0.03, 0.5, math.pi, 0.3)  # the wiper's front edge starts at x = 0.005
    assert pushed_off(dirt, wipe) > 0
    safe = shield([wipe], mask_of(dirt)[None], P)[0]
    assert safe[3] == 0.0 and pushed_off(dirt, safe) == 0


def test_shielded_random_wipes_push_no_particle_off_and_are_never_longer():
    rng = np.random.default_rng(1)
    n = 200
    tables = np.stack([blob(rng.uniform(0.05, 0.95, 2), rng.uniform(0.01, 0.08), 300, seed=k) for k in range(n)])
    tables[: n // 4, :, 1] = rng.uniform(0.0, 0.005, (n // 4, 300))  # dirt hugging the edge y = 0
    wipes = np.column_stack([rng.uniform(0, 1, (n, 2)), rng.uniform(0, 2 * np.pi, n), rng.uniform(0, 1, n)])
    masks = observe(tables, np.zeros(tables.shape[:2], bool), P)
    no = np.zeros(tables.shape[:2], bool)
    raw, _ = simulate_wipe_batch(tables, no, wipes, P, np.random.default_rng(2))
    assert off_table(raw, no, P).sum() > 20  # the raw wipes do push dirt off
    for masks_or_none in (masks, None):
        safe = shield(wipes, masks_or_none, P)
        assert np.all(safe[:, 3] <= wipes[:, 3]) and np.array_equal(safe[:, :3], wipes[:, :3])
        assert np.array_equal(shield(safe, masks_or_none, P), safe)  # idempotent
        for seed in range(3):
            s, z = simulate_wipe_batch(tables, no, safe, P, np.random.default_rng(seed))
            assert not off_table(s, z, P).any()
    assert np.all(shield(wipes, masks, P)[:, 3] >= shield(wipes, None, P)[:, 3])  # the mask only relaxes it


def test_the_policy_acts_through_the_shield_unless_its_margin_is_none():
    torch.manual_seed(0)
    low, high = [0.0, 0.0, 0.0, 0.0], [1.0, 1.0, 2 * math.pi, 1.0]
    meta = {"task": "spills", "low": low, "high": high}
    encoder, actor = Encoder(16, 8), Actor(16, 32, low, high, math.pi / 2)
    with torch.no_grad():
        actor.net[-1].bias[3] = 5.0  # wipes of (nearly) full length L
    masks = (np.random.default_rng(0).random((16, 64, 64)) < 0.05).astype(np.uint8) * 255
    raw = Policy(encoder, actor, meta, shield_margin=None).act_batch(masks)
    shielded = Policy(encoder, actor, meta).act_batch(masks)
    assert np.array_equal(shielded, shield(raw, masks, SDEParams()))
    assert np.any(shielded[:, 3] < raw[:, 3] - 0.1)
    assert Policy(encoder, actor, meta).act(masks[0]) == tuple(shielded[0])


def test_the_stall_rule_samples_only_where_the_mask_did_not_change_and_is_reproducible():
    torch.manual_seed(1)
    low, high = [0.0, 0.0, 0.0, 0.0], [1.0, 1.0, 2 * math.pi, 1.0]
    meta = {"task": "crumbs", "low": low, "high": high}
    encoder, actor = Encoder(16, 8), Actor(16, 32, low, high, math.pi / 2)
    masks = (np.random.default_rng(0).random((4, 64, 64)) < 0.05).astype(np.uint8) * 255
    mean = Policy(encoder, actor, meta, None, explore_on_stall=False)
    policy = Policy(encoder, actor, meta, None)
    first = policy.act_batch(masks)
    assert np.array_equal(first, mean.act_batch(masks)) and np.array_equal(mean.act_batch(masks), first)
    changed = masks.copy()
    changed[1, 0, 0] ^= 255  # table 1's wipe changed its mask
    second = policy.act_batch(changed)
    assert np.array_equal(second[1], mean.act_batch(changed)[1])
    assert not np.any(np.isclose(second[[0, 2, 3]], first[[0, 2, 3]]).all(axis=1))  # stalled: sampled
    policy.reset()
    assert np.array_equal(policy.act_batch(masks), first)  # reset forgets the previous masks
    assert np.array_equal(policy.act_batch(changed), second)  # and restarts the same draws


def test_the_stall_tolerance_counts_a_flickering_mask_as_unchanged():
    """Perceived masks differ by a few pixels between frames: with a tolerance of 5 % of the dirty
    pixels a 1-pixel flicker is a stall (sampled), a wipe that cleaned a fifth of them is not."""
    torch.manual_seed(2)
    low, high = [0.0, 0.0, 0.0, 0.0], [1.0, 1.0, 2 * math.pi, 1.0]
    meta = {"task": "spills", "low": low, "high": high}
    encoder, actor = Encoder(16, 8), Actor(16, 32, low, high, math.pi / 2)
    mask = np.zeros((1, 64, 64), np.uint8)
    mask[0, 10:30, 10:30] = 255  # 400 dirty pixels
    flicker, cleaned = mask.copy(), mask.copy()
    flicker[0, 40, 40] = 255
    cleaned[0, 10:14, 10:30] = 0  # 80 pixels wiped
    mean = Policy(encoder, actor, meta, None, explore_on_stall=False)
    for tolerance, expect_sampled in ((0.0, False), (0.05, True)):
        policy = Policy(encoder, actor, meta, None, stall_tolerance=tolerance)
        policy.act_batch(mask)
        sampled = not np.allclose(policy.act_batch(flicker), mean.act_batch(flicker))
        assert sampled == expect_sampled, tolerance
        assert np.allclose(policy.act_batch(cleaned), mean.act_batch(cleaned))  # progress: the mean wipe


def test_a_wipe_that_reaches_no_dirty_pixel_moves_no_particle_in_the_sde():
    """reached_dirt = 0 must mean that eq. (1) moves nothing (every particle lies in a dirty pixel),
    and a wipe through the dirt must reach it."""
    rng = np.random.default_rng(3)
    particles = np.concatenate([blob((0.3, 0.3), 0.03, 300, seed=1), blob((0.7, 0.6), 0.05, 300, seed=2)])
    mask = mask_of(particles)
    wipes = np.column_stack([rng.uniform(0, 1, (400, 2)), rng.uniform(0, 2 * math.pi, 400), rng.uniform(0, 0.6, 400)])
    reached = reached_dirt(wipes, np.repeat(mask[None], len(wipes), 0), P)
    s, _ = simulate_wipe_batch(
        np.repeat(particles[None], len(wipes), 0),
        np.zeros((len(wipes), len(particles)), bool),
        wipes,
        P,
        np.random.default_rng(0),
    )
    moved = np.any(np.abs(s - particles[None]) > 0, axis=(1, 2))
    assert np.all(reached[~moved] >= 0) and not np.any(moved & (reached == 0))  # nothing reached: nothing moved
    assert np.sum(reached == 0) > 50 and np.sum(moved) > 50  # both kinds are tested
    through = reached_dirt([(0.1, 0.3, 0.0, 0.4)], mask[None], P)[0]
    assert through > 0.5 * np.count_nonzero(mask[16:24, 16:24])  # the wipe through blob 1


def test_the_idle_wipe_rule_redraws_only_wipes_that_reach_no_dirt_and_is_reproducible():
    torch.manual_seed(4)
    low, high = [0.0, 0.0, 0.0, 0.0], [1.0, 1.0, 2 * math.pi, 1.0]
    meta = {"task": "spills", "low": low, "high": high}
    encoder, actor = Encoder(16, 8), Actor(16, 32, low, high, math.pi / 2)
    with torch.no_grad():  # the mean wipe: short, from the table's corner (0.05, 0.05)
        actor.net[-1].weight.mul_(0.01)
        actor.net[-1].bias[:4] = torch.tensor([-1.47, -1.47, 0.0, -2.5])
        actor.net[-1].bias[4:] = 0.6  # a broad π(a | o): std 1.5 before the tanh
    far, near = np.zeros((64, 64), np.uint8), np.zeros((64, 64), np.uint8)
    far[24:, 24:] = 255  # dirt the mean wipe does not reach
    near[2:6, 2:6] = 255  # dirt under the mean wipe's start
    masks = np.stack([far, near])
    mean = Policy(encoder, actor, meta, explore_on_stall=False).act_batch(masks)
    assert reached_dirt(mean, masks, P).tolist()[0] == 0 and reached_dirt(mean, masks, P)[1] > 0
    policy = Policy(encoder, actor, meta, explore_on_stall=False, idle_draws=16)
    wipes = policy.act_batch(masks)
    assert reached_dirt(wipes, masks, P)[0] > 0 and not np.allclose(wipes[0], mean[0])  # redrawn
    assert np.array_equal(wipes[1], mean[1])  # kept: it reaches dirt
    assert np.array_equal(wipes, shield(wipes, masks, P))  # still shielded
    policy.reset()
    assert np.array_equal(policy.act_batch(masks), wipes)
    empty = np.zeros((1, 64, 64), np.uint8)  # nothing to reach
    plain = Policy(encoder, actor, meta, explore_on_stall=False)
    assert np.array_equal(policy.act_batch(empty), plain.act_batch(empty))


def test_the_shield_counts_the_dirt_its_shortened_wipes_reach():
    rng = np.random.default_rng(5)
    masks = (rng.random((64, 64, 64)) < 0.03).astype(np.uint8) * 255
    wipes = np.column_stack([rng.uniform(0, 1, (64, 2)), rng.uniform(0, 2 * math.pi, 64), rng.uniform(0, 1, 64)])
    shielded, reached = shield(wipes, masks, P, return_reached=True)
    assert np.array_equal(shielded, shield(wipes, masks, P))
    assert np.array_equal(reached, reached_dirt(shielded, masks, P))
    assert np.any(shielded[:, 3] < wipes[:, 3] - 0.1) and np.any(reached < reached_dirt(wipes, masks, P))


def test_a_wipe_is_cut_where_its_end_would_leave_the_table():
    assert cut_at_edge((0.99, 0.01, 0.3, 0.2), (1.0, 1.0))[3] == pytest.approx(0.01 / np.cos(0.3))
    assert cut_at_edge((0.5, 0.5, np.pi, 0.8), (1.0, 1.0))[3] == pytest.approx(0.5)
    assert cut_at_edge((0.5, 0.5, np.pi / 2, 0.3), (1.0, 1.0))[3] == pytest.approx(0.3)  # on the table: kept
    x, y, theta, length = cut_at_edge((0.2, 0.9, 1.2, 0.5), (1.0, 1.0))
    assert 0.0 <= x + length * np.cos(theta) <= 1.0 and y + length * np.sin(theta) == pytest.approx(1.0)
