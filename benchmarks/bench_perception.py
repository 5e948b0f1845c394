"""Perception quality and speed on rendered scenes of the PyBullet world (issue 4, item 5 targets).

    python benchmarks/bench_perception.py [--scenes 20] [--seed 0]

For each random scene (crumbs and spills, seeds seed .. seed+scenes-1, robot at the scene's start
pose, arm at home) it renders the robot's own camera (``--camera``, default the sim node's
160x120) and LiDAR and prints:

- dirt mask: IoU of the perceived mask against the true one (``World.dirt_mask()``), both inflated
  by the same 2 px (the perceived mask is inflated by design, paper §VI), and the IoU of the raw
  (uninflated) masks; the fraction of table cells in view (compared on the whole table);
- obstacles (LiDAR sweep + every 4th depth pixel, as the node; ``--depth-stride 0``: LiDAR only):
  for each true chair the nearest detected box's centre error (xy) and yaw error (modulo the box's
  π/2 symmetry), and whether it got a ``chair_*`` id; the table's errors;
- time per call of the perception pipelines (dirt mask from one RGB-D frame, boxes from one sweep).

Targets: IoU ≥ 0.8 on every scene; chairs within 5 cm and 10°. Crumbs and spills scenes of one
seed share their chair layout, so each chair layout is counted twice.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from wipe_perception import dirt_mask as dm
from wipe_perception import obstacles as ob
from wipe_perception.node import CRUMBS_HSV, SPILLS_HSV
from wipe_sim import robot
from wipe_sim.world import CameraParams, Scene, World

HSV = {"crumbs": CRUMBS_HSV, "spills": SPILLS_HSV}


def evaluate(world: World, scene: Scene, params: ob.ObstacleParams, depth_stride: int) -> dict:
    """Perceive one scene and compare with the world's ground truth."""
    rgb, depth, K, T_world_cam = world.camera()
    t0 = time.perf_counter()
    perceived = dm.dirt_mask(rgb, depth, K, T_world_cam, scene.table_pose, scene.table_size, HSV[scene.task])
    t_mask = time.perf_counter() - t0
    raw = dm.dirt_mask(rgb, depth, K, T_world_cam, scene.table_pose, scene.table_size, HSV[scene.task], inflate_px=0)
    truth = world.dirt_mask()
    visible = dm.visible_cells(depth, K, T_world_cam, scene.table_pose, scene.table_size)

    points, T_world_lidar = world.lidar()
    q, _ = world.base_pose()
    t0 = time.perf_counter()
    cloud = dm.transform_points(T_world_lidar, points.astype(float))
    if depth_stride > 0:
        cloud = np.concatenate((cloud, ob.depth_points(depth, K, T_world_cam, depth_stride)))
    boxes = ob.detect_obstacles(cloud, robot.T_world_base(*q), params, scene.table_pose, q=world.joint_state()[0])
    t_boxes = time.perf_counter() - t0
    errors = {}
    for name, center, _, yaw in world.obstacle_boxes():
        box = min(boxes, key=lambda b: np.linalg.norm(b.center[:2] - center[:2]))
        errors[name] = (float(np.linalg.norm(box.center[:2] - center[:2])), ob.yaw_difference(box.yaw, yaw), box.id)
    return {
        "iou": dm.iou(perceived, dm.inflate(truth, 2)),
        "iou_raw": dm.iou(raw, truth),
        "visible": visible.mean(),
        "errors": errors,
        "t_mask": t_mask,
        "t_boxes": t_boxes,
        "n_boxes": len(boxes),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenes", type=int, default=20, help="random scenes per task")
    parser.add_argument("--seed", type=int, default=0, help="first scene seed")
    parser.add_argument("--camera", default="160x120", help="image size WxH (wipe_sim.node's default: 160x120)")
    parser.add_argument(
        "--depth-stride",
        type=int,
        default=4,
        help="obstacles also from every n-th depth pixel, as the node does (0: LiDAR only)",
    )
    args = parser.parse_args()
    params = ob.ObstacleParams()
    world = None
    chair_err, table_err, t_mask, t_boxes = [], [], [], []
    for task in ("crumbs", "spills"):
        ious, raws = [], []
        for seed in range(args.seed, args.seed + args.scenes):
            scene = Scene(task=task, seed=seed)
            if world is None:
                width, height = (int(v) for v in args.camera.split("x"))
                world = World(scene, camera=CameraParams(width=width, height=height))
            else:
                world.reset(scene)
            r = evaluate(world, scene, params, args.depth_stride)
            ious.append(r["iou"])
            raws.append(r["iou_raw"])
            t_mask.append(r["t_mask"])
            t_boxes.append(r["t_boxes"])
            for name, (d, dyaw, found_id) in r["errors"].items():
                if name.startswith("chair"):
                    chair_err.append((d, dyaw, found_id.startswith("chair")))
                elif name == "table":
                    table_err.append((d, dyaw))
            print(
                f"{task:6s} seed {seed:3d}: IoU {r['iou']:.3f} (raw {r['iou_raw']:.3f}), table in view "
                f"{100 * r['visible']:.1f} %, {r['n_boxes']} boxes, "
                + ", ".join(f"{n} {100 * d:.1f} cm {np.degrees(a):.1f} deg" for n, (d, a, _) in r["errors"].items())
            )
        ious = np.array(ious)
        print(
            f"== {task}: IoU (both inflated 2 px) mean {ious.mean():.3f} min {ious.min():.3f}, "
            f"{np.sum(ious >= 0.8)}/{len(ious)} scenes >= 0.8; raw IoU mean {np.mean(raws):.3f}"
        )
    chair_err = np.array(chair_err, dtype=float)
    ok = (chair_err[:, 0] <= 0.05) & (chair_err[:, 1] <= np.radians(10))
    print(
        f"== chairs ({len(chair_err)}): centre error mean {100 * chair_err[:, 0].mean():.1f} cm "
        f"max {100 * chair_err[:, 0].max():.1f} cm; yaw error mean {np.degrees(chair_err[:, 1].mean()):.1f} deg "
        f"max {np.degrees(chair_err[:, 1].max()):.1f} deg; within 5 cm and 10 deg: {int(ok.sum())}/{len(ok)}; "
        f"named chair_*: {int(chair_err[:, 2].sum())}/{len(ok)}"
    )
    table_err = np.array(table_err)
    print(
        f"== table: centre error max {100 * table_err[:, 0].max():.1f} cm, yaw error max "
        f"{np.degrees(table_err[:, 1].max()):.1f} deg"
    )
    print(
        f"== time per call: dirt mask {1e3 * np.mean(t_mask):.1f} ms (camera "
        f"{world.camera_params.width}x{world.camera_params.height}), obstacle boxes {1e3 * np.mean(t_boxes):.1f} ms "
        f"(depth stride {args.depth_stride})"
    )
    world.close()


if __name__ == "__main__":
    main()
