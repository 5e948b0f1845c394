"""The push of gathered crumbs into the bin (wipe_planner.bin_push), with a fake reachability test."""

from __future__ import annotations

import numpy as np
import pytest

from wipe_planner.bin_push import BinParams, NoPush, edge_frame, next_push, over_edge
from wipe_planner.mission import dirty_pixel_centres, pile_spread

SIZE = (1.0, 1.0)


def pile_at(x: float, y: float, half: int = 3) -> np.ndarray:
    mask = np.zeros((64, 64), np.uint8)
    c, r = int(x * 64), int(y * 64)
    mask[r - half: r + half, c - half: c + half] = 255
    return mask


def end_of(wipe) -> np.ndarray:
    x, y, theta, length = wipe
    return np.array([x, y]) + length * np.array([np.cos(theta), np.sin(theta)])


def within(depth: float):
    """A reachability test: both ends of the wipe within ``depth`` (m) of the table's -x side."""
    return lambda wipe: wipe[0] <= depth and end_of(wipe)[0] <= depth


def test_the_edge_is_the_one_nearest_the_target():
    n, t = edge_frame((0.22, 1.0), SIZE)
    assert n == pytest.approx([0, 1]) and t == pytest.approx([-1, 0])
    assert edge_frame((1.0, 0.4), SIZE)[0] == pytest.approx([1, 0])


def test_a_pile_in_front_of_the_opening_goes_straight_over_the_edge():
    mask = pile_at(0.25, 0.6)
    wipe, kind = next_push(mask, SIZE)
    assert kind == "over the edge"
    assert wipe[2] == pytest.approx(np.pi / 2)                  # normal to the bin's edge
    assert end_of(wipe)[1] == pytest.approx(1.0)                # the pad ends on the edge
    rear = dirty_pixel_centres(mask, SIZE)[:, 1].min()
    assert wipe[1] == pytest.approx(rear - BinParams.run_up)   # the run-up behind the pile
    assert wipe[0] == pytest.approx(0.22)                      # the pad centred on the opening


def test_a_pile_off_the_opening_has_no_push_over_the_edge_and_a_wide_one_is_swept_in_front_of_it():
    assert over_edge(dirty_pixel_centres(pile_at(0.40, 0.6), SIZE), SIZE, BinParams()) is None
    wide = dirty_pixel_centres(pile_at(0.25, 0.6, half=12), SIZE)   # 0.38 m wide: more than the pad
    x, y, theta, length = over_edge(wide, SIZE, BinParams())
    assert x == pytest.approx(0.22)                                 # the pad centred on the opening
    swept = wide[np.abs(wide[:, 0] - 0.22) <= BinParams.pad_half_width]
    assert y == pytest.approx(swept[:, 1].min() - BinParams.run_up) and y + length == pytest.approx(1.0)


def test_a_pile_at_the_centre_is_staged_and_each_push_is_reachable():
    mask = pile_at(0.5, 0.5)
    reach = within(0.7)
    assert over_edge(dirty_pixel_centres(mask, SIZE), SIZE, BinParams()) is None  # not in front of the bin
    wipe, kind = next_push(mask, SIZE, feasible=reach)
    assert kind == "staging" and reach(wipe)
    assert np.cos(wipe[2]) < -0.9      # along -x, in front of the opening in one push
    with pytest.raises(NoPush):        # from 0.45 m the push behind the pile (at 0.65 m) is out of reach
        next_push(mask, SIZE, feasible=within(0.45))


def test_staging_searches_past_a_push_that_gains_nothing_alone():
    # The opening is at x = 0.22 but only pushes with both ends at y >= 0.7 are reachable: the
    # pile at (0.6, 0.5) must first go up (+y, which brings it no closer), then across, then over.
    def reach(wipe):
        return min(wipe[1], end_of(wipe)[1]) >= 0.7 or (wipe[0] >= 0.5 and abs(np.cos(wipe[2])) < 0.1)
    wipe, kind = next_push(pile_at(0.6, 0.5), SIZE, feasible=reach)
    assert kind == "staging" and np.sin(wipe[2]) > 0.9 and reach(wipe)


def test_no_reachable_push_says_why():
    with pytest.raises(NoPush, match="no reachable push over the edge"):
        next_push(pile_at(0.5, 0.5), SIZE, feasible=lambda wipe: False)
    with pytest.raises(NoPush, match="no dirty pixel"):
        next_push(np.zeros((64, 64), np.uint8), SIZE)


def test_pile_spread_is_eq2_about_the_pile():
    assert pile_spread(pile_at(0.2, 0.8), SIZE) == pytest.approx(pile_spread(pile_at(0.5, 0.5), SIZE))
    two = pile_at(0.2, 0.2) | pile_at(0.8, 0.8)
    assert pile_spread(two, SIZE) == pytest.approx(0.3 ** 2 * 2, rel=0.05)
    assert pile_spread(np.zeros((64, 64), np.uint8), SIZE) == 0.0
