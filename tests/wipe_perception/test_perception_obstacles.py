"""Obstacle boxes from a synthetic world-frame cloud: floor, robot, a table and two turned chairs."""

from __future__ import annotations

import numpy as np
import pytest
from perception_synthetic import box_surface

from wipe_perception import obstacles as ob
from wipe_perception.dirt_mask import pose_to_matrix

TABLE = ((1.1, 0.0, 0.375), (1.0, 1.0, 0.75), 0.0)
CHAIRS = [((1.1, 1.0, 0.45), (0.45, 0.5, 0.9), 0.35), ((2.15, -0.3, 0.45), (0.45, 0.5, 0.9), -1.2)]
T_BASE = pose_to_matrix((0.0, 0.0, 0.0), 0.3)
ROBOT_SIZE = (0.6, 0.5, 1.4)  # the base's footprint, inside ObstacleParams.robot_box


def scene_cloud(rng, noise=0.005):
    floor = np.column_stack((rng.uniform(-1, 3, (4000, 2)), rng.normal(0, 0.003, 4000)))
    robot = box_surface((0.0, 0.0, 0.7), ROBOT_SIZE, 0.3, 1500, rng)  # the base pose's yaw
    parts = [floor, robot, box_surface(*TABLE, 4000, rng)] + [box_surface(*c, 1500, rng) for c in CHAIRS]
    cloud = np.concatenate(parts)
    return cloud + rng.normal(0, noise, cloud.shape)


def test_table_and_chairs_are_found_and_named():
    rng = np.random.default_rng(0)
    boxes = {b.id: b for b in ob.detect_obstacles(scene_cloud(rng), T_BASE)}
    assert set(boxes) == {"table", "chair_0", "chair_1"}
    # Chairs are numbered by distance from the table centre.
    table_xy = boxes["table"].center[:2]
    assert np.linalg.norm(boxes["chair_0"].center[:2] - table_xy) <= np.linalg.norm(
        boxes["chair_1"].center[:2] - table_xy
    )
    for center, size, yaw in [TABLE, *CHAIRS]:
        box = min(boxes.values(), key=lambda b: np.linalg.norm(b.center[:2] - center[:2]))
        assert np.linalg.norm(box.center[:2] - center[:2]) < 0.02
        assert box.center[2] == pytest.approx(center[2], abs=0.02)
        assert ob.yaw_difference(box.yaw, yaw) < np.deg2rad(2.0)
        # Edge lengths match once both are expressed along the same box axes.
        turns = round((yaw - box.yaw) / (np.pi / 2))
        expected = np.array([size[1], size[0], size[2]]) if turns % 2 else np.asarray(size)
        assert np.allclose(box.size, expected, atol=0.05)  # the hull grows by the noise
        assert -np.pi / 4 <= box.yaw < np.pi / 4


def test_boxes_are_consumable_by_the_planner():
    boxes = ob.detect_obstacles(scene_cloud(np.random.default_rng(1)), T_BASE)
    center, size, yaw = boxes[0].as_tuple()
    assert center.shape == (3,) and size.shape == (3,) and isinstance(yaw, float)


def test_empty_nan_and_floor_only_clouds_give_no_boxes():
    rng = np.random.default_rng(2)
    assert ob.detect_obstacles(np.empty((0, 3)), T_BASE) == []
    assert ob.detect_obstacles(np.full((10, 3), np.nan), T_BASE) == []
    floor = np.column_stack((rng.uniform(-1, 1, (500, 2)), np.zeros(500)))
    assert ob.detect_obstacles(floor, T_BASE) == []


def test_robot_points_are_removed_wherever_the_base_is():
    rng = np.random.default_rng(3)
    T = pose_to_matrix((2.5, 1.0, 0.0), 1.0)
    robot = box_surface((2.5, 1.0, 0.7), ROBOT_SIZE, 1.0, 3000, rng)
    assert ob.detect_obstacles(robot, T) == []
    # With the base elsewhere, the same points are one obstacle.
    assert len(ob.detect_obstacles(robot, T_BASE)) == 1


def test_cluster_splits_at_the_tolerance_and_drops_small_clusters():
    a = np.zeros((20, 3)) + [0, 0, 0.5]
    a[:, 0] = np.linspace(0, 0.19, 20)  # a chain with 1 cm spacing
    b = a + [0.3, 0, 0]  # 11 cm gap after a's last point
    c = np.array([[5.0, 5.0, 0.5]])  # a lone point
    clusters = ob.cluster(np.concatenate((a, b, c)), tolerance=0.05, min_points=2)
    assert [len(k) for k in clusters] == [20, 20]
    assert len(ob.cluster(np.concatenate((a, b)), tolerance=0.12)) == 1


def test_oversized_boxes_are_not_chairs():
    params = ob.ObstacleParams()
    fits = [
        (np.array([0.0, 3.0, 0.5]), np.array([2.0, 0.3, 1.0]), 0.0),
        (np.array([1.1, 0.0, 0.4]), np.array([1.02, 0.98, 0.75]), 0.0),
    ]
    assert [b.id for b in ob.label_boxes(fits, params)] == ["table", "obstacle_0"]


def test_yaw_difference_respects_box_symmetry():
    assert ob.yaw_difference(0.1, 0.1 + np.pi / 2) == pytest.approx(0.0)
    assert ob.yaw_difference(np.pi / 4 - 0.01, -np.pi / 4 + 0.01) == pytest.approx(0.02)
    assert ob.yaw_difference(0.0, 0.2) == pytest.approx(0.2)


def line(p0, p1, n=30):
    """``n`` points on a segment at mid-height (a face seen by one LiDAR beam)."""
    t = np.linspace(0, 1, n)[:, None]
    return np.column_stack(((1 - t) * np.asarray(p0) + t * np.asarray(p1), np.full(n, 0.3)))


def rotate(points, yaw, shift):
    return points @ pose_to_matrix((0, 0, 0), yaw)[:3, :3].T + shift


def test_rectangle_fit_follows_the_faces_of_an_l_shaped_view():
    # Two faces of a 0.42 m square seen from one corner, turned by 0.3 rad: the faces fix the yaw.
    pts = rotate(
        np.concatenate((line((-0.21, -0.21), (0.21, -0.21)), line((0.21, -0.21), (0.21, 0.21)))), 0.3, (1.0, 2.0, 0.0)
    )
    center, size, yaw = ob.fit_rectangle(pts[:, :2])
    assert yaw == pytest.approx(0.3, abs=np.deg2rad(1))
    assert np.allclose(size, 0.42, atol=0.01) and np.allclose(center, (1.0, 2.0), atol=0.01)


def test_known_rectangle_completes_a_partly_seen_chair():
    # The front face and half a side face: the bounding rectangle is 0.42 x 0.21, the chair 0.42 x 0.42.
    pts = rotate(
        np.concatenate((line((-0.21, -0.21), (0.21, -0.21)), line((0.21, -0.21), (0.21, 0.0), 15))),
        -0.4,
        (0.5, -1.0, 0.0),
    )
    free_center, free_size, _ = ob.fit_rectangle(pts[:, :2])
    assert min(free_size) < 0.25
    center, size, yaw = ob.fit_known_rectangle(pts[:, :2], (0.42, 0.42))
    assert np.allclose(size, 0.42, atol=1e-3) and ob.yaw_difference(yaw, -0.4) < np.deg2rad(1.5)
    assert np.linalg.norm(center - (0.5, -1.0)) < 0.015 < np.linalg.norm(free_center - (0.5, -1.0))
    # Points spread wider than the known footprint: no fit.
    assert ob.fit_known_rectangle(line((0, 0), (1.0, 0))[:, :2], (0.42, 0.42)) is None


def test_fragments_merge_into_a_chair_but_not_with_the_bin_beside_it():
    params = ob.ObstacleParams()
    front, back = line((0.0, 0.0), (0.42, 0.0), 10), line((0.0, 0.4), (0.42, 0.4), 10)
    bin_wall = np.concatenate((line((0.6, 0.0), (0.9, 0.0), 5), line((0.6, 0.0), (0.6, 0.3), 5)))  # 18 cm beside
    merged = ob.merge_fragments([front, back, bin_wall], params)
    assert sorted(len(m) for m in merged) == [10, 20]
    # Without the size cap the bin would join.
    loose = ob.ObstacleParams(merge_max_extent=2.0)
    assert len(ob.merge_fragments([front, back, bin_wall], loose)) == 1


def test_points_under_the_known_table_top_are_the_table():
    params = ob.ObstacleParams()
    pose = (0.6, -0.5, 0.75, 0.0)
    pts = np.array(
        [
            [0.65, -0.45, 0.3],  # a leg
            [1.5, 0.4, 0.72],  # under the top
            [1.62, 0.0, 0.3],  # 2 cm beside the edge: a chair
            [1.0, 0.0, 0.9],
        ]
    )  # above the top (the robot's arm, a bottle)
    table, rest = ob.split_table(pts, pose, params)
    assert len(table) == 2 and len(rest) == 1 and rest[0, 0] == 1.62  # what stands on the table is dropped
    # Just beyond the edge near the top's height: the edge smeared, or a crumb falling off it.
    edge = np.array([[1.0, 0.53, 0.75], [1.64, 0.0, 0.71], [1.0, 0.53, 0.6], [1.0, 0.6, 0.75]])
    _, rest = ob.split_table(edge, pose, params)
    assert rest.tolist() == [[1.0, 0.53, 0.6], [1.0, 0.6, 0.75]]  # lower, or farther out: obstacles
    # A table seen as its legs is grown to the known top.
    legs = np.concatenate(
        [
            box_surface(c, (0.05, 0.05, 0.71), 0.0, 50, np.random.default_rng(0))
            for c in [(0.655, -0.445, 0.355), (1.545, -0.445, 0.355), (0.655, 0.445, 0.355), (1.545, 0.445, 0.355)]
        ]
    )
    center, size, yaw = ob.fit_table(legs, pose, params)
    assert np.allclose(center[:2], (1.1, 0.0), atol=0.01) and np.allclose(size, (1.0, 1.0, 0.75), atol=0.01)
    assert abs(yaw) < 0.02


def test_canonical_box_is_the_same_box():
    center, size, yaw = ob.canonical(np.zeros(3), np.array([0.2, 0.5, 1.0]), 1.2)
    assert -np.pi / 4 <= yaw < np.pi / 4 and yaw == pytest.approx(1.2 - np.pi / 2)
    assert size.tolist() == [0.5, 0.2, 1.0]


def test_arm_self_filter_drops_points_on_the_arm_only():
    from wipe_sim import robot

    q = np.r_[1.0, -0.5, 0.7, robot.HOME_ARM_Q]
    segments = ob.arm_segments(q)
    assert segments.shape == (len(ob.ARM_FRAMES) - 1, 2, 3)
    # The chain starts on the base (moved and turned by the base joints) and is connected.
    assert np.allclose(segments[1:, 0], segments[:-1, 1])
    base_xy = segments[0, 0, :2] - (1.0, -0.5)
    assert np.linalg.norm(base_xy) < 0.4
    on_arm = segments[:, 0] + [0.05, 0.0, 0.0]  # 5 cm beside each link origin
    away = segments[:, 0] + [0.0, 0.0, 2.0]  # 2 m above them
    kept = ob.remove_near_segments(np.concatenate((on_arm, away)), segments, 0.18)
    assert np.array_equal(kept, away)


def test_a_chair_seen_only_up_to_its_seat_gets_the_known_height():
    rng = np.random.default_rng(3)
    seat = box_surface((1.1, 1.0, 0.23), (0.42, 0.42, 0.46), 0.35, 1500, rng)  # the backrest unseen
    (box,) = ob.detect_obstacles(seat, T_BASE)
    assert box.id == "chair_0"
    assert box.center[2] + box.size[2] / 2 == pytest.approx(0.91, abs=1e-6)
    assert box.center[2] - box.size[2] / 2 == pytest.approx(0.0, abs=0.01)  # still from the floor
    (as_seen,) = ob.detect_obstacles(seat, T_BASE, ob.ObstacleParams(chair_height=0.0))
    assert as_seen.center[2] + as_seen.size[2] / 2 == pytest.approx(0.46, abs=0.02)


def test_a_chair_whose_backrest_is_seen_is_its_seat_and_its_backrest():
    """The arm may reach over a seat (0.46 m), not over a backrest (0.91 m): one box of the
    backrest's height over the whole chair forbade it. Something on the seat keeps the one box."""
    rng = np.random.default_rng(4)
    yaw, centre = 0.35, np.array([1.1, 1.0])
    back_xy = centre - 0.19 * np.array([np.cos(yaw), np.sin(yaw)])  # the seat faces +x
    seat = box_surface((*centre, 0.23), (0.42, 0.42, 0.46), yaw, 1500, rng)
    back = box_surface((*back_xy, 0.685), (0.04, 0.42, 0.45), yaw, 600, rng)
    params = ob.ObstacleParams()
    boxes = {b.id: b for b in ob.detect_obstacles(np.concatenate([seat, back]), T_BASE, params)}
    assert set(boxes) == {"chair_0", "chair_0_backrest"}
    s, b = boxes["chair_0"], boxes["chair_0_backrest"]
    assert s.center[2] + s.size[2] / 2 == pytest.approx(params.seat_top)
    assert np.linalg.norm(s.center[:2] - centre) < 0.02
    assert b.center[2] + b.size[2] / 2 == pytest.approx(0.91, abs=0.01) and b.center[2] - b.size[2] / 2 < 0.01
    assert np.linalg.norm(b.center[:2] - back_xy) < 0.03 and sorted(b.size[:2]) == pytest.approx([0.06, 0.42], abs=0.03)
    on_seat = box_surface((*centre, 0.6), (0.1, 0.1, 0.3), 0.0, 300, rng)  # a bag in the seat's middle
    (whole,) = ob.detect_obstacles(np.concatenate([seat, on_seat]), T_BASE, params)
    assert whole.id == "chair_0" and whole.center[2] + whole.size[2] / 2 == pytest.approx(0.91, abs=0.01)


def test_a_thin_box_is_deepened_away_from_the_viewpoint():
    center, size = np.array([1.0, 0.0, 0.3]), np.array([0.02, 0.2, 0.6])
    c, s, _ = ob.deepen(center, size, 0.0, viewpoint=(0.0, 0.0), depth=0.3)
    assert s[:2] == pytest.approx([0.3, 0.2]) and c[0] == pytest.approx(1.0 + 0.14)  # the near face stays at 0.99
    c, _, _ = ob.deepen(center, size, 0.0, viewpoint=(2.0, 0.0), depth=0.3)
    assert c[0] == pytest.approx(1.0 - 0.14)
    c, s, _ = ob.deepen(center, np.array([0.4, 0.35, 0.6]), 0.0, viewpoint=(0.0, 0.0), depth=0.3)
    assert np.allclose(c, center) and s[:2] == pytest.approx([0.4, 0.35])


def test_a_bin_seen_too_wide_keeps_its_height():
    # The remembered bin (0.30 m square, 0.55 m tall) creeps to 0.34-0.42 m over many views; as a
    # chair it would become 0.91 m tall, over the table top, and block every push into it.
    rng = np.random.default_rng(4)
    for width in (0.30, 0.36, 0.45):  # and as wide as a chair: its top at the rim's 0.55 m says bin
        walls = box_surface((1.1, 1.0, 0.275), (width, 0.30, 0.55), 0.0, 1500, rng)
        (box,) = ob.detect_obstacles(walls, T_BASE)
        assert box.id == "obstacle_0"
        assert box.center[2] + box.size[2] / 2 == pytest.approx(0.55, abs=0.02)


def test_a_cluster_of_one_voxel_gets_a_box_with_a_footprint():
    """Points remembered at one spot fit a box of zero width; deepened on one axis only it stayed
    zero on the other, and the planner refused every request that carried it (spills seed 11)."""
    params = ob.ObstacleParams()
    points = (
        np.tile([[0.59, 0.43, 0.3]], (params.min_points, 1))
        + np.c_[np.zeros((params.min_points, 2)), np.linspace(0.0, 0.35, params.min_points)]
    )
    (box,) = ob.boxes_from(np.empty((0, 3)), points, np.eye(4), params)
    assert np.all(box.size > 0) and min(box.size[:2]) >= params.voxel


def test_stray_points_between_two_chairs_do_not_chain_them_into_one_box():
    """Remembered stray returns (a few per sweep, 7-10 cm apart) chained two chairs 0.4 m apart
    into one 1.5 x 1.0 m box over the table's corner in the graph (spills seed 50); the latest
    sweep's own points are not filtered (a single far sweep sees a chair as sparse rings)."""
    rng = np.random.default_rng(3)
    chairs = [((1.3, -0.8, 0.45), (0.42, 0.42, 0.9), 0.0), ((1.3 + 0.82, -0.8, 0.45), (0.42, 0.42, 0.9), 0.0)]
    cloud = np.concatenate([box_surface(*c, 1500, rng) for c in chairs])
    chain = np.c_[np.linspace(1.51, 1.93, 7), np.full(7, -0.8), rng.uniform(0.3, 0.7, 7)]  # 7 cm apart
    stray = np.concatenate([cloud, chain])
    remembered = np.ones(len(stray), bool)
    boxes = ob.boxes_from(np.empty((0, 3)), stray, T_BASE, remembered=remembered)
    assert sorted(b.id for b in boxes) == ["chair_0", "chair_1"]
    assert all(np.all(b.size[:2] < 0.5) for b in boxes)
    unfiltered = ob.boxes_from(np.empty((0, 3)), stray, T_BASE)  # the latest sweep's: not filtered
    assert any(np.max(b.size[:2]) > 0.5 for b in unfiltered)  # what the filter prevents
