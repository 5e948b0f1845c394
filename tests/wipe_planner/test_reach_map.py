"""wipe_planner.reach_map: the pixels the pad can wipe, from a reachability test."""

from __future__ import annotations

import numpy as np

from wipe_planner.reach_map import out_of_reach, reach_map


def test_pixels_within_the_pad_half_width_of_a_reached_point_are_in_reach():
    tested = []

    def left_half(wipe):  # only pad centres with x < 0.5 m are reached
        tested.append(wipe)
        return wipe[0] < 0.5

    reach = reach_map(left_half, (1.0, 1.0), pad_half_width=0.15, cells=16)
    assert reach.shape == (64, 64) and len(tested) == 256 and all(w[3] == 0.0 for w in tested)
    # the last reached centres lie at x = 7.5/16 = 0.469 m; the pad reaches 0.15 m beyond them
    assert reach[:, :30].all()  # x <= 0.47 m: on a reached point's row, whatever y
    assert reach[29, 38] and reach[29, 39]  # x = 0.602, 0.617 m, the row of a centre (y = 0.469 m)
    assert not reach[:, 40:].any()  # x >= 0.633 m: more than 0.15 m from every reached centre


def test_rows_are_y_and_nothing_reached_is_nothing_in_reach():
    reach = reach_map(lambda w: w[1] > 0.8, (1.0, 1.0), pad_half_width=0.02, cells=4)  # centres at y = 0.875 m
    assert reach[55:57, 7:9].all() and not reach[:48].any() and not reach[:, 12:20].any()
    assert not reach_map(lambda w: False, (1.0, 1.0), 0.15).any()


def test_out_of_reach_is_the_dirt_outside_the_map():
    mask = np.zeros((64, 64), np.uint8)
    mask[0:2, 0:2] = mask[60:, 60:] = 255
    reach = np.zeros((64, 64), bool)
    reach[:32] = True
    assert np.count_nonzero(out_of_reach(mask, reach)) == 16
    assert not out_of_reach(mask, None).any()
