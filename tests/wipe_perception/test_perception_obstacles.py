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
    assert np.linalg.norm(boxes["chair_0"].center[:2] - table_xy) <= np.linalg.norm(boxes["chair_1"].center[:2] - table_xy)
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
    fits = [(np.array([0.0, 3.0, 0.5]), np.array([2.0, 0.3, 1.0]), 0.0),
            (np.array([1.1, 0.0, 0.4]), np.array([1.02, 0.98, 0.75]), 0.0)]
    assert [b.id for b in ob.label_boxes(fits, params)] == ["table", "obstacle_0"]


def test_yaw_difference_respects_box_symmetry():
    assert ob.yaw_difference(0.1, 0.1 + np.pi / 2) == pytest.approx(0.0)
    assert ob.yaw_difference(np.pi / 4 - 0.01, -np.pi / 4 + 0.01) == pytest.approx(0.02)
    assert ob.yaw_difference(0.0, 0.2) == pytest.approx(0.2)
