"""Model-predictive selection: particles from the mask, candidates rolled out through eq. (1),
the best safe one taken."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from wipe_planner.policy import Policy, reached_dirt
from wipe_planner.sac import Actor, Encoder
from wipe_planner.selection import (
    SelectionParams,
    rollout_candidates,
    sample_particles,
    select,
    table_symmetries,
    transform_masks,
    untransform_wipes,
)
from wipe_sim.env import observe
from wipe_sim.sde import SDEParams

SPILLS, CRUMBS = SDEParams.spills(), SDEParams.crumbs()


def mask_of(points) -> np.ndarray:
    points = np.asarray(points, float)
    return observe(points, np.zeros(len(points), bool), SDEParams())


def test_particles_are_sampled_inside_the_dirty_pixels_only():
    rng = np.random.default_rng(0)
    mask = mask_of(rng.uniform(0.2, 0.4, (300, 2)))
    pos, absent, share = sample_particles(mask[None], 3, rng, SPILLS, per_pixel=2)
    assert pos.shape[:2] == (1, 3) and share[0] == 1.0
    assert np.array_equal(observe(pos[0], absent[0], SPILLS), np.repeat(mask[None], 3, 0))
    assert (~absent).sum(-1).tolist() == [[2 * np.count_nonzero(mask)] * 3]
    big = np.full((64, 64), 255, np.uint8)
    pos, absent, share = sample_particles(big[None], 2, rng, SPILLS, max_particles=500)
    assert (~absent).sum() == 1000 and share[0] == pytest.approx(500 / 4096)


def test_spills_takes_the_candidate_that_wipes_the_dirt():
    mask = mask_of(np.random.default_rng(1).normal((0.5, 0.5), 0.03, (400, 2)))
    candidates = np.array(
        [
            [
                [0.2, 0.9, 0.0, 0.5],  # over clean table
                [0.3, 0.5, 0.0, 0.4],  # through the spill
                [0.5, 0.3, math.pi / 2, 0.1],
            ]
        ]
    )  # short, touches its edge
    chosen = select("spills", mask[None], candidates, SPILLS, np.random.default_rng(0))
    np.testing.assert_array_equal(chosen[0], candidates[0, 1])


def test_crumbs_takes_the_candidate_that_gathers_toward_the_centre():
    mask = mask_of(np.random.default_rng(2).normal((0.2, 0.5), 0.03, (400, 2)))
    toward, away = [0.1, 0.5, 0.0, 0.3], [0.3, 0.5, math.pi, 0.15]
    chosen = select("crumbs", mask[None], np.array([[away, toward]]), CRUMBS, np.random.default_rng(0))
    np.testing.assert_array_equal(chosen[0], toward)


def test_a_candidate_that_may_push_dirt_off_is_never_taken():
    mask = mask_of(np.random.default_rng(3).normal((0.9, 0.5), 0.02, (300, 2)))
    over = [0.7, 0.5, 0.0, 0.5]  # pushes the spill over x = 1: no dirty pixel is left
    partial = [0.85, 0.2, math.pi / 2, 0.3]  # along the edge direction, over part of it
    candidates = np.array([[over, partial]])
    rng = np.random.default_rng(0)
    pos, absent, share = sample_particles(mask[None], 4, rng, SPILLS)
    score, off, _, _ = rollout_candidates("spills", pos, absent, candidates, SPILLS, rng, share)
    assert off[0, 0].all() and score[0, 0].mean() < score[0, 1].mean()  # the metric alone prefers it
    chosen = select("spills", mask[None], candidates, SPILLS, np.random.default_rng(0))
    np.testing.assert_array_equal(chosen[0], partial)
    only_unsafe = select("spills", mask[None], np.array([[over]]), SPILLS, np.random.default_rng(0))
    assert only_unsafe[0, 3] == 0.0 and np.array_equal(only_unsafe[0, :3], over[:3])


def test_the_policy_selects_among_its_own_shielded_draws_reproducibly():
    torch.manual_seed(0)
    low, high = [0.0, 0.0, 0.0, 0.0], [1.0, 1.0, 2 * math.pi, 1.0]
    meta = {"task": "spills", "low": low, "high": high}
    encoder, actor = Encoder(16, 8), Actor(16, 32, low, high, math.pi / 2)
    masks = np.stack([mask_of(np.random.default_rng(k).normal((0.4, 0.6), 0.05, (300, 2))) for k in range(3)])
    for lookahead in (False, True):
        policy = Policy(encoder, actor, meta, selection=SelectionParams(samples=6, rollouts=2, lookahead=lookahead))
        first = policy.act_batch(masks)
        policy.reset()
        np.testing.assert_array_equal(policy.act_batch(masks), first)
        policy.reset()
        candidates = policy.propose(masks)
        assert candidates.shape == (3, 16, 4)  # 8 images of each mask x (the mean + 1 draw)
        for b in range(3):  # the choice is one of the candidates drawn for that table
            assert np.any(np.all(np.isclose(candidates[b], first[b]), axis=1)) or first[b, 3] == 0.0
    with pytest.raises(ValueError, match="rollouts"):
        SelectionParams(rollouts=0)


def test_with_a_feasibility_test_the_best_feasible_candidate_is_taken():
    mask = mask_of(np.random.default_rng(1).normal((0.5, 0.5), 0.03, (400, 2)))
    through, short, clean = [0.3, 0.5, 0.0, 0.4], [0.5, 0.3, math.pi / 2, 0.2], [0.2, 0.9, 0.0, 0.5]
    candidates = np.array([[clean, through, short]])
    asked = []

    def feasible(wipe):
        asked.append(tuple(wipe))
        return wipe[1] != through[1]  # the best one is out of reach, and so is every piece of it

    chosen = select("spills", mask[None], candidates, SPILLS, np.random.default_rng(0), feasible=feasible)
    np.testing.assert_array_equal(chosen[0], short)
    # best first, then its pieces (first and last 70 %, 45 %; reversed whole, 70 %, 45 %), then on
    assert [w[3] for w in asked] == pytest.approx([0.4, 0.28, 0.28, 0.18, 0.18, 0.4, 0.28, 0.18, 0.2])
    none = select("spills", mask[None], candidates, SPILLS, np.random.default_rng(0), feasible=lambda w: False)
    np.testing.assert_array_equal(none[0], through)  # nothing reachable: the best, for the loop to handle


def test_with_the_lookahead_a_reachable_candidate_outside_its_width_is_still_taken():
    """The lookahead values only its best ``lookahead_width`` candidates; where none of those is
    reachable, the reachable one among the rest (by its one-wipe value) is taken, not the best
    unreachable one (the spills demo, seed 10: trajopt refused such a wipe three times in a row)."""
    mask = mask_of(np.random.default_rng(1).normal((0.5, 0.5), 0.03, (400, 2)))
    through, short, clean = [0.3, 0.5, 0.0, 0.4], [0.5, 0.3, math.pi / 2, 0.2], [0.2, 0.9, 0.0, 0.5]
    candidates = np.array([[clean, through, short]])
    params = SelectionParams(lookahead=True, lookahead_width=1)
    chosen = select(
        "spills",
        mask[None],
        candidates,
        SPILLS,
        np.random.default_rng(0),
        params,
        propose=lambda masks: np.zeros((len(masks), 1, 4)),
        feasible=lambda w: w[1] != through[1],
    )
    np.testing.assert_array_equal(chosen[0], short)


@pytest.mark.parametrize("g", table_symmetries((1.0, 1.0)))
def test_a_wipe_on_a_symmetric_image_maps_back_to_the_same_wipe_of_the_mask(g):
    """The symmetries the selection asks π about: a wipe on the image of a mask, mapped back,
    reaches the same dirt of the mask, and the SDE moves the same particles the same way."""
    rng = np.random.default_rng(0)
    points = rng.uniform(0.05, 0.6, (300, 2))
    mask = mask_of(points)
    image = transform_masks(g, mask)
    wipes = np.column_stack([rng.uniform(0, 1, (50, 2)), rng.uniform(0, 2 * np.pi, 50), rng.uniform(0, 0.8, 50)])
    back = untransform_wipes(g, wipes, (1.0, 1.0))
    assert np.array_equal(
        reached_dirt(wipes, np.repeat(image[None], 50, 0)), reached_dirt(back, np.repeat(mask[None], 50, 0))
    )
    assert len(table_symmetries((1.0, 1.0))) == 8 and len(table_symmetries((1.2, 0.8))) == 4


def test_a_better_wipe_out_of_reach_gives_a_reachable_segment_of_it():
    mask = mask_of(np.random.default_rng(1).normal((0.5, 0.5), 0.04, (400, 2)))
    long_through, clean = [0.25, 0.5, 0.0, 0.6], [0.2, 0.9, 0.0, 0.5]
    candidates = np.array([[clean, long_through]])

    def feasible(wipe):  # only wipes up to 0.45 m reach
        return wipe[3] <= 0.45

    chosen = select("spills", mask[None], candidates, SPILLS, np.random.default_rng(0), feasible=feasible)
    # a 70 % segment (its first or its last: both cross the spill), not the idle wipe
    assert any(np.allclose(chosen[0], [x, 0.5, 0.0, 0.7 * 0.6]) for x in (0.25, 0.25 + 0.3 * 0.6)), chosen[0]


def test_a_better_wipe_reached_only_from_its_far_end_gives_that_piece():
    """The spills demo, seed 74: dirt in a corner between two chairs, every wipe π proposed through
    it started out of reach, and the reachable one taken moved nothing for 8 wipes. A better wipe
    whose start is out of reach is tried from its end: spills the whole wipe reversed (the pad
    absorbs whichever way it slides), crumbs its last part (the same push)."""
    spill = mask_of(np.random.default_rng(1).normal((0.5, 0.5), 0.03, (400, 2)))
    candidates = np.array([[[0.3, 0.5, 0.0, 0.4], [0.2, 0.9, 0.0, 0.5]]])  # through the spill; idle
    chosen = select("spills", spill[None], candidates, SPILLS, np.random.default_rng(0), feasible=lambda w: w[0] >= 0.4)
    np.testing.assert_allclose(chosen[0], [0.7, 0.5, math.pi, 0.4], atol=1e-9)
    # crumbs left of the centre: the push toward it, from x = 0.1, starts out of reach (x < 0.2)
    crumbs = mask_of(np.random.default_rng(1).normal((0.3, 0.5), 0.03, (400, 2)))
    candidates = np.array([[[0.1, 0.5, 0.0, 0.4], [0.2, 0.9, 0.0, 0.5]]])
    chosen = select(
        "crumbs", crumbs[None], candidates, CRUMBS, np.random.default_rng(0), feasible=lambda w: w[0] >= 0.2
    )
    np.testing.assert_allclose(chosen[0], [0.1 + 0.3 * 0.4, 0.5, 0.0, 0.7 * 0.4], atol=1e-9)  # its last 70 %


def test_with_drive_times_the_wipe_that_cleans_fastest_is_taken():
    """Two spills: the wipe through the big one gains more, but a long drive away; per second of
    driving and wipe_overhead the near wipe through the small one is worth more, until the drives
    are alike. Without drive times the bigger gain is taken."""
    rng = np.random.default_rng(4)
    mask = mask_of(np.r_[rng.normal((0.5, 0.75), 0.03, (400, 2)), rng.normal((0.5, 0.25), 0.02, (150, 2))])
    big, small = [0.3, 0.75, 0.0, 0.4], [0.35, 0.25, 0.0, 0.3]
    candidates = np.array([[big, small]])

    def chosen(drive, share=0.0):
        return select(
            "spills",
            mask[None],
            candidates,
            SPILLS,
            np.random.default_rng(0),
            SelectionParams(wipe_overhead=20.0, rate_min_share=share),
            feasible=lambda w: True,
            drive=drive,
        )[0]

    far_big = lambda w: 60.0 if w[1] > 0.5 else 0.0  # noqa: E731
    np.testing.assert_array_equal(chosen(None), big)
    np.testing.assert_array_equal(chosen(far_big), small)
    np.testing.assert_array_equal(chosen(lambda w: 5.0), big)
    np.testing.assert_array_equal(chosen(lambda w: np.inf if w[1] < 0.5 else 5.0), big)  # no route: never
    # rate_min_share: a near wipe expected to gain less than that share of the best's is not taken
    np.testing.assert_array_equal(chosen(far_big, share=0.3), small)  # the small spill: ~150 of 550 particles
    np.testing.assert_array_equal(chosen(far_big, share=0.9), big)
