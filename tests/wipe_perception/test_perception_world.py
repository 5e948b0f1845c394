"""Perception on scenes rendered by the PyBullet world, from the robot's own camera and LiDAR.

A few scenes here (the benchmark, benchmarks/bench_perception.py, runs 20 per task): the perceived
mask against the world's true mask under the same 2 px inflation, and the chair boxes against the
true chairs, to the targets of issue 4 (IoU ≥ 0.8; 5 cm, 10°).
"""

from __future__ import annotations

import numpy as np
import pytest

from wipe_perception import dirt_mask as dm
from wipe_perception import obstacles as ob
from wipe_perception.node import CRUMBS_HSV, SPILLS_HSV
from wipe_sim import robot
from wipe_sim.world import Scene, World

HSV = {"crumbs": CRUMBS_HSV, "spills": SPILLS_HSV}


@pytest.fixture(scope="module")
def world():
    w = World(Scene(task="crumbs", seed=0))
    yield w
    w.close()


@pytest.mark.parametrize("task,seed", [("crumbs", 1), ("spills", 2), ("crumbs", 7)])
def test_mask_and_chairs_from_the_robots_sensors(world, task, seed):
    scene = Scene(task=task, seed=seed)
    world.reset(scene)
    rgb, depth, K, T_world_cam = world.camera()
    mask = dm.dirt_mask(rgb, depth, K, T_world_cam, scene.table_pose, scene.table_size, HSV[task])
    truth = world.dirt_mask()
    assert truth.any()
    assert dm.iou(mask, dm.inflate(truth, 2)) >= 0.8
    # The other task's colours see nothing: the filter is specific.
    other = "spills" if task == "crumbs" else "crumbs"
    assert not dm.dirt_mask(rgb, depth, K, T_world_cam, scene.table_pose, scene.table_size, HSV[other]).any()

    points, T_world_lidar = world.lidar()
    q, _ = world.base_pose()
    cloud = dm.transform_points(T_world_lidar, points.astype(float))
    # LiDAR only, and with the camera's depth as the node fuses it by default.
    for cloud in (cloud, np.concatenate((cloud, ob.depth_points(depth, K, T_world_cam, 4)))):
        check_boxes(world, ob.detect_obstacles(cloud, robot.T_world_base(*q), ob.ObstacleParams(), scene.table_pose))


def test_camera_depth_places_the_chair_hidden_from_the_lidar(world):
    # Seed 3: a chair behind the bin shows the base LiDAR only its far edge (its box lands 30 cm
    # off from the LiDAR alone); the mast camera sees it from above.
    scene = Scene(task="crumbs", seed=3)
    world.reset(scene)
    _, depth, K, T_world_cam = world.camera()
    points, T_world_lidar = world.lidar()
    q, _ = world.base_pose()
    cloud = np.concatenate(
        (dm.transform_points(T_world_lidar, points.astype(float)), ob.depth_points(depth, K, T_world_cam, 4))
    )
    check_boxes(world, ob.detect_obstacles(cloud, robot.T_world_base(*q), ob.ObstacleParams(), scene.table_pose))


def test_arm_reaching_beside_the_table_is_not_an_obstacle(world):
    # The arm swung out over the bin's corner: the mast camera sees it; the self-filter drops it.
    scene = Scene(task="crumbs", seed=1, arm_start=(0.9, 0.9, 0.0, -0.6, 0.0, 0.6, 0.0))
    world.reset(scene)
    _, depth, K, T_world_cam = world.camera()
    points, T_world_lidar = world.lidar()
    q = world.joint_state()[0]
    cloud = np.concatenate(
        (dm.transform_points(T_world_lidar, points.astype(float)), ob.depth_points(depth, K, T_world_cam, 4))
    )
    unfiltered = ob.detect_obstacles(cloud, robot.T_world_base(*q[:3]), ob.ObstacleParams(), scene.table_pose)
    boxes = ob.detect_obstacles(cloud, robot.T_world_base(*q[:3]), ob.ObstacleParams(), scene.table_pose, q=q)
    assert len(unfiltered) == len(boxes) + 1
    objects = [b for b in boxes if not b.id.endswith("_backrest")]
    assert len(objects) == len(world.obstacle_boxes())  # table, two chairs, bin
    check_boxes(world, boxes)


def check_boxes(world, boxes):
    """One table; every true chair matched by a chair box within 5 cm and 10°, and a backrest box
    (where one is seen) within 5 cm of the true backrest, at the chair's far edge."""
    assert sum(b.id == "table" for b in boxes) == 1
    backs = []
    for name, center, _, yaw in world.obstacle_boxes():
        if not name.startswith("chair"):
            continue
        box = min(boxes, key=lambda b: np.linalg.norm(b.center[:2] - center[:2]))
        assert box.id.startswith("chair") and not box.id.endswith("_backrest")
        assert np.linalg.norm(box.center[:2] - center[:2]) <= 0.05
        assert ob.yaw_difference(box.yaw, yaw) <= np.deg2rad(10)
        backs.append(center[:2] - 0.19 * np.array([np.cos(yaw), np.sin(yaw)]))
    for box in boxes:
        if box.id.endswith("_backrest"):
            assert min(np.linalg.norm(box.center[:2] - b) for b in backs) <= 0.05, box.id


def test_the_bin_seen_from_the_start_is_as_deep_as_the_bin():
    """From the robot's start the LiDAR sees the bin's near wall only (2 cm thick); its box covers
    the bin's depth behind it (``min_depth``)."""
    scene = Scene(task="crumbs", seed=14)
    w = World(scene)
    try:
        points, T_world_lidar = w.lidar()
        truth = {name: (c, s) for name, c, s, _ in w.obstacle_boxes()}
    finally:
        w.close()
    T_world_base = T_world_lidar @ np.linalg.inv(robot.T_base_lidar)
    boxes = ob.detect_obstacles(dm.transform_points(T_world_lidar, points), T_world_base, table_pose=scene.table_pose)
    (bin_box,) = [b for b in boxes if b.id.startswith("obstacle")]
    c, s = truth["bin"]
    x = footprint_corners(bin_box)[:, 0]
    assert x.min() == pytest.approx(c[0] - s[0] / 2, abs=0.03)  # the wall seen
    assert x.max() >= c[0] + s[0] / 2 - 0.03  # and the bin's far side behind it


def footprint_corners(box) -> np.ndarray:
    u = np.array([[np.cos(box.yaw), -np.sin(box.yaw)], [np.sin(box.yaw), np.cos(box.yaw)]])
    half = box.size[:2] / 2
    return box.center[:2] + np.array([[sx, sy] for sx in (-1, 1) for sy in (-1, 1)]) * half @ u.T
