"""The obstacle memory: points outlive their sweep, rays that pass through clear them, the base clears its own."""

from __future__ import annotations

import numpy as np
import pytest

from wipe_perception import dirt_mask as dm
from wipe_perception import obstacle_map as om
from wipe_perception import obstacles as ob
from wipe_sim import robot
from wipe_sim.world import Scene, World

ORIGIN = np.array([0.0, 0.0, 0.3])
PARAMS = ob.ObstacleParams()


def FAR_BASE(points):
    """The robot far from everything: it occupies none of the points."""
    return ob.on_robot(points, robot.T_world_base(-5.0, -5.0, 0.0), PARAMS)


def wall(x: float, n: int = 40) -> np.ndarray:
    """Points of a wall across the x axis at ``x`` (m), heights 0.1-0.5 m, y in ±0.2 m."""
    y, z = np.meshgrid(np.linspace(-0.2, 0.2, n), np.linspace(0.1, 0.5, 5))
    return np.c_[np.full(y.size, x), y.ravel(), z.ravel()]


def test_points_out_of_view_stay():
    memory = om.ObstacleMemory(0.02)
    memory.update(wall(1.0), [(ORIGIN, wall(1.0))], FAR_BASE)
    kept = memory.update(np.empty((0, 3)), [(ORIGIN, -wall(1.0))], FAR_BASE)  # rays the other way
    assert len(kept) > 0 and np.allclose(np.sort(kept[:, 0]), 1.0, atol=0.01)


def test_rays_through_a_remembered_obstacle_clear_it_and_rays_ending_on_it_do_not():
    memory = om.ObstacleMemory(0.02)
    n0 = len(memory.update(wall(1.0), [(ORIGIN, wall(1.0))], FAR_BASE))
    assert len(memory.update(np.empty((0, 3)), [(ORIGIN, wall(0.99))], FAR_BASE)) == n0  # ends at the wall
    beyond = ORIGIN + 2.0 * (wall(1.0) - ORIGIN)  # the same rays, returning from twice as far
    half = beyond[beyond[:, 1] > 0.01]
    assert len(memory.update(np.empty((0, 3)), [(ORIGIN, half)], FAR_BASE)) < 0.6 * n0  # half seen through
    assert len(memory.update(np.empty((0, 3)), [(ORIGIN, beyond)], FAR_BASE)) == 0
    # The same wall returned again in the sweep whose other rays pass it: the returns win.
    memory.update(wall(1.0), [(ORIGIN, wall(1.0))], FAR_BASE)
    assert len(memory.update(wall(1.0), [(ORIGIN, beyond), (ORIGIN, wall(1.0))], FAR_BASE)) == n0


def test_points_the_robot_occupies_now_are_the_robot():
    memory = om.ObstacleMemory(0.02)
    memory.update(wall(1.0), [(ORIGIN, wall(1.0))], FAR_BASE)
    assert (
        len(memory.update(np.empty((0, 3)), [], lambda p: ob.on_robot(p, robot.T_world_base(1.0, 0.0, 0.0), PARAMS)))
        == 0
    )
    # the arm alone (q's base joints put it over the wall's top; the base box is far away)
    memory.update(wall(1.0), [(ORIGIN, wall(1.0))], FAR_BASE)
    q = np.r_[0.7, 0.0, 0.0, robot.HOME_ARM_Q]
    near = ob.near_segments(memory.points, ob.arm_segments(q), PARAMS.self_filter_radius)
    assert near.any() and not near.all()
    left = memory.update(np.empty((0, 3)), [], lambda p: ob.on_robot(p, robot.T_world_base(-5.0, -5.0, 0.0), PARAMS, q))
    assert len(left) == len(near) - near.sum()


def _rot(yaw: float) -> np.ndarray:
    return np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])


@pytest.fixture(scope="module")
def world():
    w = World(Scene(task="crumbs", seed=10))
    yield w
    w.close()


def sense(world, scene, pose, memory=None):
    """The boxes of one sweep from ``pose`` (x, y, yaw), as the node fits them (with ``memory``: of its points)."""
    params = ob.ObstacleParams()
    world.place_base(*pose)
    T_base = robot.T_world_base(*pose)
    points, T_lidar = world.lidar()
    lidar = dm.transform_points(T_lidar, points.astype(float))
    _, depth, K, T_cam = world.camera()
    camera = ob.depth_points(depth, K, T_cam, 4)
    table_points, others = ob.obstacle_points(
        np.concatenate((lidar, camera)), T_base, params, scene.table_pose, world.joint_state()[0]
    )
    if memory is not None:
        others = memory.update(
            others,
            [(T_lidar[:3, 3], lidar), (T_cam[:3, 3], camera)],
            lambda p: ob.on_robot(p, T_base, params, world.joint_state()[0]),
        )
    return ob.boxes_from(table_points, others, T_base, params, scene.table_pose)


def test_the_bin_behind_the_table_is_remembered(world):
    # From (0.49, -1.06) the table hides the bin (benchmarks/bench_obstacle_map.py, seed 10).
    scene = Scene(task="crumbs", seed=10)
    world.reset(scene)
    ((_, bin_center, _, _),) = [b for b in world.obstacle_boxes() if b[0] == "bin"]
    far = (0.49, -1.06, 7.33)

    def covers_bin(boxes):
        return any(
            np.all(np.abs(_rot(-b.yaw) @ (bin_center[:2] - b.center[:2])) <= b.size[:2] / 2)
            for b in boxes
            if b.id != "table"
        )

    assert not covers_bin(sense(world, scene, far))
    memory = om.ObstacleMemory(0.02)
    assert covers_bin(sense(world, scene, tuple(scene.base_start), memory))
    remembered = sense(world, scene, far, memory)
    assert covers_bin(remembered)
    chairs = [b for b in remembered if b.id.startswith("chair")]
    for name, center, _, _ in world.obstacle_boxes():
        if name.startswith("chair"):
            assert min(np.linalg.norm(b.center[:2] - center[:2]) for b in chairs) <= 0.05


def test_the_points_the_latest_sweep_did_not_return_are_marked_remembered():
    memory = om.ObstacleMemory(0.02)
    first = memory.update(wall(1.0), [(ORIGIN, wall(1.0))], FAR_BASE)
    assert len(first) and not memory.remembered.any()
    side = wall(1.0) + [0.0, 1.0, 0.0]  # another wall beside it; rays toward it leave the first one
    points = memory.update(side, [(ORIGIN, side)], FAR_BASE)
    assert memory.remembered.shape == (len(points),)
    np.testing.assert_array_equal(memory.remembered, points[:, 1] < 0.5)  # the first wall's
    memory.clear()
    assert memory.remembered.shape == (0,)
