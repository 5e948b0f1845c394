"""Obstacles seen from a route around the table: one sweep's boxes against the map's (issue 14).

    python benchmarks/bench_obstacle_map.py [--scenes 10] [--seed 10] [--poses 12]

For each scene (seeds seed .. seed+scenes-1) the base is placed at the start pose and then at
``--poses`` poses on a ring 0.65 m outside the table's edges, facing the table (poses whose base
would touch a true obstacle are skipped), in order of angle. At each pose it senses as the
perception node does (LiDAR sweep + every 4th depth pixel of the mast camera) and scores, against
the world's true chairs and bin:

- missed: the share of the true obstacles' footprint (shrunk by 3 cm) that no perceived box
  covers (what a plan could drive into);
- phantom: the perceived footprint area farther than 5 cm from every true obstacle (m², space a
  plan must avoid for nothing);

for the latest sweep's boxes (what the planners took before) and for the boxes of the points
remembered by :class:`wipe_perception.obstacle_map.ObstacleMemory`. A summary line per method closes.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from wipe_perception import dirt_mask as dm
from wipe_perception import obstacle_map as om
from wipe_perception import obstacles as ob
from wipe_sim import robot
from wipe_sim.world import Scene, World


def _rot(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s], [s, c]])


def corners(center, size, yaw) -> np.ndarray:
    """The four footprint corners (4, 2) of a box, world xy."""
    half = np.asarray(size, float)[:2] / 2
    local = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * half
    return local @ _rot(yaw).T + np.asarray(center, float)[:2]


def footprints_overlap(a: tuple, b: tuple) -> bool:
    """Whether the footprints of boxes ``a`` and ``b`` (center, size, yaw) intersect (separating axes)."""
    ca, cb = corners(*a), corners(*b)
    for yaw in (a[2], b[2]):
        for axis in _rot(yaw).T:
            pa, pb = ca @ axis, cb @ axis
            if pa.max() < pb.min() or pb.max() < pa.min():
                return False
    return True


def inside_footprint(xy: np.ndarray, box: tuple) -> np.ndarray:
    """Boolean (N,): which points (N, 2) lie in the footprint of ``box`` (center, size, yaw)."""
    center, size, yaw = box
    return np.all(np.abs((xy - np.asarray(center)[:2]) @ _rot(yaw)) <= np.asarray(size)[:2] / 2, axis=1)


def base_box(T_world_base: np.ndarray, params: ob.ObstacleParams = ob.ObstacleParams()) -> tuple:
    """The robot's box (center, size, yaw), world frame: ``robot_box`` up to ``robot_height``."""
    x_lo, x_hi, y_lo, y_hi = params.robot_box
    center = T_world_base[:3, :3] @ np.array([(x_lo + x_hi) / 2, (y_lo + y_hi) / 2, 0.0]) + T_world_base[:3, 3]
    center[2] = params.robot_height / 2
    yaw = float(np.arctan2(T_world_base[1, 0], T_world_base[0, 0]))
    return center, np.array([x_hi - x_lo, y_hi - y_lo, params.robot_height]), yaw


GRID = 0.02
TRUTH_SHRINK = 0.03  # a fit within 3 cm is not a miss (the planners grow each box by 5 cm)


def grid_in(box, margin: float = 0.0) -> np.ndarray:
    """Footprint sample points (K, 2) of a box grown by ``margin``."""
    center, size, yaw = box
    half = np.asarray(size[:2]) / 2 + margin
    u, v = np.meshgrid(np.arange(-half[0], half[0] + 1e-9, GRID), np.arange(-half[1], half[1] + 1e-9, GRID))
    return np.c_[u.ravel(), v.ravel()] @ _rot(yaw).T + np.asarray(center)[:2]


def covered(xy: np.ndarray, boxes) -> np.ndarray:
    """Which footprint points (K, 2) any box covers."""
    hit = np.zeros(len(xy), bool)
    for box in boxes:
        hit |= inside_footprint(xy, box)
    return hit


def score(true_boxes, perceived) -> tuple[float, float]:
    """(missed share of the true footprint, phantom area m²)."""
    truth = np.vstack([grid_in(b, -TRUTH_SHRINK) for b in true_boxes])
    missed = 1.0 - covered(truth, perceived).mean()
    grown = [(c, s + np.r_[0.1, 0.1, 0.0], y) for c, s, y in true_boxes]
    phantom = sum(np.sum(~covered(grid_in(b), grown)) for b in perceived) * GRID**2
    return float(missed), float(phantom)


def route(world: World, scene: Scene, n: int) -> list[tuple[float, float, float]]:
    """The start pose, then ``n`` free poses on a ring around the table facing its centre."""
    x0, y0, _, yaw0 = scene.table_pose
    w, h = scene.table_size
    centre = np.array([x0, y0]) + np.array([[np.cos(yaw0), -np.sin(yaw0)], [np.sin(yaw0), np.cos(yaw0)]]) @ (
        w / 2,
        h / 2,
    )
    params = ob.ObstacleParams()
    obstacles = [(c, s + np.r_[0.1, 0.1, 0.0], y) for name, c, s, y in world.obstacle_boxes() if name != "table"]
    poses = [tuple(scene.base_start)]
    for a in np.linspace(-np.pi, np.pi, n, endpoint=False) + np.pi:
        d = np.array([np.cos(a), np.sin(a)])
        r = 0.65 + 0.5 * max(w, h) / max(abs(d[0]), abs(d[1]))  # 0.65 m outside the square table
        xy = centre + r * d
        pose = (float(xy[0]), float(xy[1]), float(a + np.pi))
        base = base_box(robot.T_world_base(*pose), params)
        if not any(footprints_overlap(base, o) for o in obstacles):
            poses.append(pose)
    return poses


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=10, help="first scene seed")
    parser.add_argument("--poses", type=int, default=12, help="poses on the ring around the table")
    args = parser.parse_args()
    params = ob.ObstacleParams()
    world = None
    totals = {"sweep": [], "map": []}
    t_map = []
    for seed in range(args.seed, args.seed + args.scenes):
        scene = Scene(task="crumbs", seed=seed)
        if world is None:
            world = World(scene)
        else:
            world.reset(scene)
        true_boxes = [(c, s, y) for name, c, s, y in world.obstacle_boxes() if name != "table"]
        memory = om.ObstacleMemory(params.voxel)
        rows = []
        for pose in route(world, scene, args.poses):
            world.place_base(*pose)
            q = world.joint_state()[0]
            T_base = robot.T_world_base(*pose)
            points, T_lidar = world.lidar()
            lidar_world = dm.transform_points(T_lidar, points.astype(float))
            _, depth, K, T_cam = world.camera()
            depth_world = ob.depth_points(depth, K, T_cam, 4)
            cloud = np.concatenate((lidar_world, depth_world))
            table_points, rest = ob.obstacle_points(cloud, T_base, params, scene.table_pose, q)
            sweep = ob.boxes_from(table_points, rest, T_base, params, scene.table_pose)
            t0 = time.perf_counter()
            remembered = memory.update(
                rest,
                [(T_lidar[:3, 3], lidar_world), (T_cam[:3, 3], depth_world)],
                lambda pts: ob.on_robot(pts, T_base, params, q),
            )
            mapped = ob.boxes_from(table_points, remembered, T_base, params, scene.table_pose)
            t_map.append(time.perf_counter() - t0)
            for name, boxes in (("sweep", sweep), ("map", mapped)):
                s = score(true_boxes, [b.as_tuple() for b in boxes if b.id != "table"])
                totals[name].append(s)
                rows.append((name, s))
        sweep_rows = np.array([s for n, s in rows if n == "sweep"])
        map_rows = np.array([s for n, s in rows if n == "map"])
        print(
            f"seed {seed:3d}: {len(sweep_rows)} poses; missed sweep {100 * sweep_rows[:, 0].mean():5.1f} % "
            f"(worst {100 * sweep_rows[:, 0].max():5.1f}), map {100 * map_rows[:, 0].mean():5.1f} % "
            f"(worst {100 * map_rows[:, 0].max():5.1f}); phantom sweep {sweep_rows[:, 1].mean():.3f} m², "
            f"map {map_rows[:, 1].mean():.3f} m² (worst {map_rows[:, 1].max():.3f})",
            flush=True,
        )
    for name, rows in totals.items():
        rows = np.array(rows)
        print(
            f"== {name}: missed footprint mean {100 * rows[:, 0].mean():.1f} %, worst pose "
            f"{100 * rows[:, 0].max():.1f} %, "
            f"poses missing > 20 %: {np.sum(rows[:, 0] > 0.2)}/{len(rows)}; phantom area mean "
            f"{rows[:, 1].mean():.3f} m², "
            f"worst {rows[:, 1].max():.3f} m²"
        )
    print(f"== memory update + boxes: {1e3 * np.mean(t_map):.1f} ms per sweep (mean)")
    world.close()


if __name__ == "__main__":
    main()
