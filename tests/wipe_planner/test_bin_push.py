"""The push of gathered crumbs into the bin (wipe_planner.bin_push), with fake reachability tests."""

from __future__ import annotations

import numpy as np
import pytest

from wipe_planner.bin_push import BinParams, NoPush, cost_to_go, edge_frame, in_bin, next_push, pushable
from wipe_planner.mission import pile_spread
from wipe_trajopt.reference import onto_table

SIZE = (1.0, 1.0)


def pile_at(x: float, y: float, half: int = 3) -> np.ndarray:
    mask = np.zeros((64, 64), np.uint8)
    c, r = int(x * 64), int(y * 64)
    mask[r - half : r + half, c - half : c + half] = 255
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


def test_the_bin_is_past_its_edge_within_half_span_of_the_opening():
    points = np.array([[0.22, 1.01], [0.31, 1.05], [0.34, 1.01], [0.22, 0.99], [0.22, -0.01]])
    assert in_bin(points, SIZE, BinParams()).tolist() == [True, True, False, False, False]


def test_cost_to_go_counts_pushes_back_from_the_bin():
    field = cost_to_go(SIZE, BinParams())
    assert np.all(np.isfinite(field.V))  # with everything reachable, every cell has a way
    assert field.V[9, 2] == 1  # in front of the opening: one push over the edge
    assert field.V[9, 9] == 3  # the far corner: across, on, then over the edge
    for wipe in field.pushes[(9, 2)]:  # each push from there ends past the edge
        assert end_of(wipe)[1] > 1.0 - BinParams.lead


def test_cost_to_go_tests_each_push_for_reach_and_leaves_unreachable_cells_out():
    reach = within(0.45)
    field = cost_to_go(SIZE, BinParams(), reach)
    assert np.all(np.isinf(field.V[:, 4:]))  # no push from there lies within 0.45 m of x = 0
    assert np.isfinite(field.V[5, 1]) and field.V[5, 1] >= cost_to_go(SIZE, BinParams()).V[5, 1]
    assert field.tests > 0 and all(reach(w) for pushes in field.pushes.values() for w in pushes)


def test_a_pile_in_front_of_the_opening_goes_over_the_edge():
    wipe, kind = next_push(pile_at(0.25, 0.75), SIZE)
    assert kind == "over the edge"
    assert np.sin(wipe[2]) > 0.9 and end_of(wipe)[1] > 0.95  # toward the bin's edge and up to it


@pytest.mark.parametrize(
    "x, y, half", [(0.25, 0.75, 3), (0.5, 0.5, 3), (0.1, 0.9, 3), (0.8, 0.85, 3), (0.6, 0.99, 1), (0.04, 0.5, 2)]
)
def test_each_push_is_the_wipe_the_optimizer_executes_with_the_pad_on_the_table(x, y, half):
    """The pad's width, and where it lands its length, on the table: crumbs along an edge got pushes
    from the edge itself, which wipe_trajopt moved 2.5 cm in, onto them."""
    wipe, _ = next_push(pile_at(x, y, half), SIZE)
    assert np.allclose(onto_table(wipe, SIZE, BinParams.pad_half_width, BinParams.pad_half_length), wipe)


def test_a_pile_at_the_centre_is_staged_by_a_reachable_push():
    reach = lambda wipe: wipe[3] <= 0.35  # noqa: E731 -- an arm without the base: no push across the table
    wipe, kind = next_push(pile_at(0.5, 0.5), SIZE, reach=reach)
    assert kind == "staging" and reach(wipe)


def test_a_pile_at_the_centre_goes_over_the_edge_at_once_where_that_push_is_reachable():
    wipe, kind = next_push(pile_at(0.5, 0.5), SIZE, reach=within(0.7))
    assert kind == "over the edge" and np.sin(wipe[2]) > 0.7


def test_the_corner_beside_the_bin_takes_a_push_along_the_edge_first():
    field = cost_to_go(SIZE, BinParams())
    # a push over the edge from (0.05, 0.95) toward the opening, kept on the table, leaves the
    # corner beside the pad: the corner's crumbs go along the edge to the opening, then over it
    assert field.V[9, 0] == 2
    assert any(abs(np.cos(w[2])) > 0.9 for w in field.pushes[(9, 0)])


def test_a_pile_spread_along_the_pad_front_is_pushed_on():
    mask = np.zeros((64, 64), np.uint8)
    mask[50:52, 10:40] = 255  # a line 0.47 m long, as a push leaves the crumbs
    wipe, _ = next_push(mask, SIZE, reach=within(0.8))
    assert within(0.8)(wipe)


def beside_a_chair(wipe) -> bool:
    """Reach near the -x side, and from beside a chair only long pushes toward -x (0.4 m or more
    from x <= 0.8 m): none of the cost-to-go's 0.15 and 0.30 m steps from the cells past x = 0.6 m."""
    long_to_minus_x = wipe[3] >= 0.4 and np.cos(wipe[2]) < -0.9 and wipe[0] <= 0.8
    return within(0.45)(wipe) or long_to_minus_x


def test_dirt_where_the_cost_to_go_has_no_level_is_pushed_out_by_any_reachable_push():
    field = cost_to_go(SIZE, BinParams(), beside_a_chair)
    assert np.all(np.isinf(field.V[4:6, 6:8]))  # no push of the search from there is reachable
    with pytest.raises(NoPush):
        next_push(pile_at(0.7, 0.5), SIZE, BinParams(escape_steps=()), reach=beside_a_chair)
    wipe, kind = next_push(pile_at(0.7, 0.5), SIZE, reach=beside_a_chair)
    assert kind == "staging" and beside_a_chair(wipe)
    assert np.cos(wipe[2]) < -0.9 and end_of(wipe)[0] < 0.45  # into the reachable part
    assert field.escapes == {} and next_push(pile_at(0.7, 0.5), SIZE, reach=beside_a_chair, field=field)
    assert set(field.escapes) == {(r, c) for r in (4, 5) for c in (6, 7)}  # tested once per dirty cell


def test_pushable_cells_are_those_with_a_level_or_an_escape():
    arm_only = cost_to_go(SIZE, BinParams(), within(0.45))
    ok = pushable(arm_only, SIZE, BinParams(), within(0.45))
    assert np.all(ok[np.isfinite(arm_only.V)]) and not ok[:, 6:].any()
    assert ok[:, 4:6].all() and np.isinf(arm_only.V[:, 4:6]).all()  # pushes along y, the cell at the pad's side
    chair = cost_to_go(SIZE, BinParams(), beside_a_chair)
    ok = pushable(chair, SIZE, BinParams(), beside_a_chair)
    assert ok[4:6, 6:8].all() and not ok[:, 9].any()  # long pushes leave x 0.6-0.8; none start past 0.8


def test_avoided_pushes_are_passed_over():
    best, _ = next_push(pile_at(0.5, 0.5), SIZE)
    other, _ = next_push(pile_at(0.5, 0.5), SIZE, avoid=lambda w: not np.allclose(w, best))
    assert not np.allclose(other, best)


def test_no_reachable_push_says_why():
    with pytest.raises(NoPush, match="no reachable push toward the bin"):
        next_push(pile_at(0.5, 0.5), SIZE, reach=lambda wipe: False)
    with pytest.raises(NoPush, match="no reachable push toward the bin"):
        next_push(pile_at(0.5, 0.5), SIZE, avoid=lambda wipe: False)
    with pytest.raises(NoPush, match="no dirty pixel"):
        next_push(np.zeros((64, 64), np.uint8), SIZE)


def test_pile_spread_is_eq2_about_the_pile():
    assert pile_spread(pile_at(0.2, 0.8), SIZE) == pytest.approx(pile_spread(pile_at(0.5, 0.5), SIZE))
    two = pile_at(0.2, 0.2) | pile_at(0.8, 0.8)
    assert pile_spread(two, SIZE) == pytest.approx(0.3**2 * 2, rel=0.05)
    assert pile_spread(np.zeros((64, 64), np.uint8), SIZE) == 0.0


def test_the_push_sent_is_reachable_now_whatever_the_cached_field_found():
    """The field is cached while the perceived boxes stay within 5 cm, but a push beside a chair
    flips with their 1-2 cm jitter (graph, crumbs seed 102): the push sent is tested again now."""
    field = cost_to_go(SIZE, BinParams())  # every push reachable when the field was built
    now = lambda wipe: np.sin(wipe[2]) < 0.7  # noqa: E731 -- now no push toward the bin's edge
    for x, y in [(0.5, 0.2), (0.8, 0.3)]:
        wipe, kind = next_push(pile_at(x, y), SIZE, reach=now, field=field)
        assert now(wipe) and kind == "staging"
    with pytest.raises(NoPush, match="out of reach now"):
        next_push(pile_at(0.25, 0.75), SIZE, reach=now, field=field)  # its one gaining push, refused
