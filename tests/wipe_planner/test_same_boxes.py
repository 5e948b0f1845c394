"""wipe_planner.node.same_boxes: when the planner's cached reach map and bin cost-to-go are reused."""

from __future__ import annotations

import numpy as np

from wipe_planner.node import same_boxes


def box(x, y, yaw=0.0, size=0.42):
    return np.array([x, y, 0.45]), np.array([size, size, 0.9]), yaw


def test_boxes_pair_up_in_any_order_within_the_tolerance():
    a = [box(1.3, -0.8), box(1.9, -0.2), box(0.8, 0.7, 0.3)]
    b = [box(0.81, 0.69, 0.31), box(1.3, -0.8), box(1.92, -0.21)]  # a match after the first: this raised
    assert same_boxes(a, b) and same_boxes(b, a)


def test_a_moved_grown_added_or_turned_box_is_not_the_same():
    a = [box(1.3, -0.8), box(1.9, -0.2)]
    assert not same_boxes(a, [box(1.3, -0.8), box(1.9, -0.1)])
    assert not same_boxes(a, [box(1.3, -0.8), box(1.9, -0.2, size=0.5)])
    assert not same_boxes(a, a + [box(0.8, 0.7)])
    assert not same_boxes(a, [box(1.3, -0.8), box(1.9, -0.2, yaw=0.3)])
    assert same_boxes(a, [box(1.3, -0.8), box(1.9, -0.2, yaw=np.pi)])  # a box turned half way is the same box
