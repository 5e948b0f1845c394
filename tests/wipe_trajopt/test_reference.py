"""Reference pieces: pad pose on the table, box distances, base routes, knot shares, the OCP's layout."""

import numpy as np
import pytest

from wipe_trajopt.reference import (
    BaseGeometry,
    Boxes,
    ReferenceParams,
    _segment_hits_box,
    arm_gaps,
    base_route,
    clear_of_boxes,
    knot_counts,
    onto_table,
    rotz,
    wipe_poses,
)

TABLE = (0.6, -0.5, 0.75, 0.3)


def test_pad_lies_flat_on_the_table_turned_to_the_wipe():
    theta = 0.7
    start, end, R = wipe_poses((0.2, 0.3, theta, 0.4), TABLE)
    Rt = rotz(TABLE[3])
    assert np.allclose(start, [0.6, -0.5, 0.75] + Rt @ [0.2, 0.3, 0.0])
    assert np.allclose(end - start, 0.4 * Rt @ [np.cos(theta), np.sin(theta), 0.0])
    assert np.allclose(R[:, 0], Rt @ [np.cos(theta), np.sin(theta), 0.0])  # x along the wipe
    assert np.allclose(R[:, 2], [0, 0, -1])  # z into the table
    assert np.allclose(R.T @ R, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)


def test_signed_distance_to_an_oriented_box():
    boxes = Boxes.of([((1.0, 0.0, 0.5), (2.0, 1.0, 1.0), np.pi / 2)])  # 2 m along world y after the yaw
    P = np.array([[1.0, 0.0, 0.5], [1.0, 1.5, 0.5], [2.0, 0.0, 0.5], [1.0, 0.0, 2.0], [2.5, 1.0 + 1.0, 1.5]])
    d = boxes.signed_distance(P)[:, 0]
    assert np.allclose(d, [-0.5, 0.5, 0.5, 1.0, np.sqrt(1.0 + 1.0 + 0.25)])


def test_arm_gaps_of_the_two_link_arm_elbow_up():
    """Upper arm 0.42 m, forearm 0.40 m; a sphere (r 0.05) at the elbow, one half-way along the
    forearm; the table top 0.1 m below the shoulder, its near edge 0.1 m in front of it."""
    geo = BaseGeometry(
        np.zeros((1, 2)), np.zeros(1), np.zeros(3), 0.2, 0.82, 0.42, np.array([[0.42, 0.05], [0.62, 0.05]])
    )
    table = Boxes.of([((1.1, 0.0, -0.6), (2.0, 2.0, 1.0), 0.0), ((0.4, 0.0, 0.6), (0.2, 0.2, 0.2), 0.0)])
    # the table's top at z = -0.1 from x = 0.1; a box 0.5 above the shoulder, over the elbow
    shoulder = np.zeros((1, 3))
    stretched, above = arm_gaps(shoulder, np.array([0.82, 0.0, 0.0]), table, geo)[0]
    assert np.allclose([stretched, above], [0.1 - 0.05, 0.5 - 0.05])  # the arm level with the shoulder
    l1, l2, D = 0.42, 0.40, 0.6  # bent: the elbow rises by l1 sin(beta) above the shoulder-wrist line
    beta = np.arccos((l1**2 + D**2 - l2**2) / (2 * l1 * D))
    elbow_z, mid_z = l1 * np.sin(beta), 0.5 * l1 * np.sin(beta)
    bent, above_bent = arm_gaps(shoulder, np.array([D, 0.0, 0.0]), table, geo)[0]
    assert np.allclose(bent, min(elbow_z, mid_z) + 0.1 - 0.05)
    assert np.isclose(above_bent, 0.5 - elbow_z - 0.05)  # the raised elbow, nearer the box
    assert np.all(np.isneginf(arm_gaps(shoulder, np.array([0.83, 0.0, 0.0]), table, geo)))  # out of reach
    turned = arm_gaps(shoulder, np.array([0.0, D, 0.0]), table, geo)[0, 0]  # beside the table's edge, not over it
    assert turned > bent
    many = arm_gaps(np.zeros((2, 3)), np.array([[0.82, 0.0, 0.0], [D, 0.0, 0.0]]), table, geo)
    assert np.allclose(many, [[stretched, above], [bent, above_bent]])


#: The URDF's pad as the sphere cover has it: two spheres of 8.4 cm, 1.3 cm above the top.
PAD = np.array([[0.0, 0.075, -0.013, 0.084], [0.0, -0.075, -0.013, 0.084]])


def _pad_gap(wipe, table_pose, boxes):
    start, end, R = wipe_poses(wipe, table_pose)
    P = np.vstack([c + PAD[:, :3] @ R.T for c in (start, end)])
    return float((boxes.signed_distance(P)[:, 1:] - np.tile(PAD[:, 3], 2)[:, None]).min())


def test_clear_of_boxes_moves_the_pad_off_a_chair_no_farther_than_needed():
    """A chair's box against the table's +x edge: a push from that edge towards -x is moved off it
    by what puts the pad's spheres 0.005 m off the box and shortened by as much (its end stays
    put); a push towards that edge is moved back as far, at its length. Both stay on the table."""
    table_pose, size = (0.6, -0.5, 0.75, 0.0), (1.0, 1.0)
    boxes = Boxes.of([((1.1, 0.0, 0.375), (1.0, 1.0, 0.75), 0.0), ((1.75, -0.3, 0.455), (0.3, 0.6, 0.91), 0.0)])
    geo = BaseGeometry(np.zeros((1, 2)), np.zeros(1), np.zeros(3), 0.2, 0.82, pad=PAD)
    params = ReferenceParams()
    for wipe in ((0.97, 0.4, np.pi, 0.3), (0.67, 0.4, 0.0, 0.3)):
        on = onto_table(wipe, size, params.pad_half_width)
        assert _pad_gap(on, table_pose, boxes) < -0.05
        moved, gap = clear_of_boxes(wipe, table_pose, size, boxes, geo, params)
        assert gap == pytest.approx(_pad_gap(moved, table_pose, boxes)) and gap >= params.pad_clearance - 1e-6
        back = on[0] - moved[0]
        assert back == pytest.approx(params.pad_clearance - _pad_gap(on, table_pose, boxes), abs=1e-3)
        assert moved[1:3] == pytest.approx(on[1:3])
        assert moved[3] == pytest.approx(on[3] - back if wipe[2] == np.pi else on[3])
        assert onto_table(moved, size, params.pad_half_width) == pytest.approx(moved)  # on the table


def test_clear_of_boxes_reports_a_pad_it_cannot_clear():
    """A table 0.3 m wide between two chairs' boxes: the pad's spheres (0.159 m to either side of
    its path) fit nowhere; the least gap left is negative."""
    geo = BaseGeometry(np.zeros((1, 2)), np.zeros(1), np.zeros(3), 0.2, 0.82, pad=PAD)
    table_pose, size = (0.6, -0.15, 0.75, 0.0), (1.0, 0.3)
    walls = Boxes.of(
        [
            ((1.1, 0.0, 0.375), (1.0, 0.3, 0.75), 0.0),
            ((1.1, -0.25, 0.455), (0.6, 0.2, 0.91), 0.0),
            ((1.1, 0.25, 0.455), (0.6, 0.2, 0.91), 0.0),
        ]
    )
    assert clear_of_boxes((0.3, 0.15, 0.0, 0.3), table_pose, size, walls, geo, ReferenceParams())[1] < 0.0


def test_segment_box_clipping():
    R = np.eye(2)
    assert _segment_hits_box(np.array([-2.0, 0.0]), np.array([2.0, 0.0]), np.zeros(3), R, np.array([1.0, 1.0]))
    assert not _segment_hits_box(np.array([-2.0, 1.5]), np.array([2.0, 1.5]), np.zeros(3), R, np.array([1.0, 1.0]))
    assert not _segment_hits_box(np.array([-2.0, 0.0]), np.array([-1.5, 0.0]), np.zeros(3), R, np.array([1.0, 1.0]))


def test_route_goes_around_the_table_and_clears_every_inflated_box():
    boxes = Boxes.of([((1.1, 0.0, 0.375), (1.0, 1.0, 0.75), 0.0), ((1.95, 0.1, 0.45), (0.42, 0.42, 0.9), np.pi)])
    inflate = 0.45
    path = base_route(np.array([0.0, 0.0]), np.array([1.1, 1.1]), boxes, inflate)
    assert path is not None and np.allclose(path[0], [0, 0]) and np.allclose(path[-1], [1.1, 1.1])
    for a, b in zip(path, path[1:]):
        for s in np.linspace(0, 1, 50):
            q = (1 - s) * a + s * b
            assert np.all(boxes.signed_distance(np.r_[q, 0.3][None])[0] > -1e-6)  # outside every box
            assert np.all(
                np.abs(q - boxes.c[:, :2]).max(axis=1) >= 0.5 * boxes.size[:, :2].max(axis=1) + inflate - 1e-2
            )
    # the straight line would cross the table; the route is longer, but not absurdly
    length = sum(np.linalg.norm(b - a) for a, b in zip(path, path[1:]))
    assert np.linalg.norm([1.1, 1.1]) < length < 3.5


def test_route_from_a_start_beside_the_table_leaves_it_without_crossing_it():
    boxes = Boxes.of([((1.1, 0.0, 0.375), (1.0, 1.0, 0.75), 0.0)])
    path = base_route(np.array([1.1, 0.85]), np.array([1.1, -0.85]), boxes, 0.45)
    assert path is not None and len(path) > 2  # around, not through
    for a, b in zip(path, path[1:]):
        assert not _segment_hits_box(a, b, boxes.c[0], np.eye(2), np.array([0.5, 0.5]))


def test_knots_follow_the_phase_durations():
    n = knot_counts([10.0, 1.0, 4.0, 1.0, 2.5], 28, (5, 2, 3, 2, 3))
    assert n.sum() == 28 and np.all(n >= (5, 2, 3, 2, 3))
    assert n[0] > n[2] > n[1]
    assert np.all(knot_counts([1, 1, 1, 1, 1], 12, (2, 2, 2, 2, 2)) >= 2)


@pytest.mark.parametrize(
    "wipe",
    [
        (0.994, 0.999, 3.44, 0.4),
        (0.5, 0.02, 0.0, 0.3),
        (0.02, 0.02, np.pi / 4, 0.9),
        (0.98, 0.5, np.pi / 2, 0.45),
        (0.3, 0.4, 2.0, 0.2),
        (0.995, 0.14, 2.61, 0.22),  # from the +x edge inward: it landed 2 cm over the edge (89 N in the graph)
    ],
)
def test_the_pad_path_keeps_the_pads_width_and_where_it_lands_on_the_table_and_its_end_no_farther(wipe):
    from wipe_trajopt.reference import onto_table

    x, y, theta, length = onto_table(wipe, (1.0, 1.0), 0.15, 0.025)
    d, n = np.array([np.cos(theta), np.sin(theta)]), 0.15 * np.array([-np.sin(theta), np.cos(theta)])
    ends = np.array([[x, y], [x, y] + length * d])
    landing = np.array([x, y]) - 0.025 * d  # the pad's rear edge where it lands
    corners = np.vstack([ends + n, ends - n, landing + n, landing - n])
    assert np.all(corners >= -1e-9) and np.all(corners <= 1.0 + 1e-9)
    assert theta == wipe[2] and length <= wipe[3]
    old_end = np.array(wipe[:2]) + wipe[3] * d
    assert ends[1] @ d <= old_end @ d + 1e-9  # not farther along its direction
    if np.all(np.abs(np.array(wipe[:2]) - 0.5) < 0.2):  # a wipe in the middle is left alone
        assert (x, y, length) == pytest.approx(wipe[:2] + (wipe[3],))
