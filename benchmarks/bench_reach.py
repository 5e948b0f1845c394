"""Speed of the reachability test (``wipe_trajopt.reference.reachable``) that the planner, the
bin's cost-to-go and trajopt's base placement share, on the world's scenes with their true chairs
and bin grown by the planner's 5 cm margin.

    python benchmarks/bench_reach.py [--scenes 5] [--wipes 400] [--first-seed 10]

Per scene: milliseconds per test, the share of wipes reachable, the seconds of one bin cost-to-go
(``wipe_planner.bin_push.cost_to_go``) and the table's cells (10 x 10) whose centre no base pose
reaches; then a summary line.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from wipe_planner.bin_push import BinParams, cost_to_go
from wipe_sim.world import Scene, World
from wipe_trajopt.planner import default_planner, obstacle_boxes
from wipe_trajopt.reference import reachable

MARGIN = 0.05  # the planner's obstacle_margin (m)


def scene_boxes(seed: int, task: str = "crumbs"):
    """(table pose, table size, the world's true boxes grown by MARGIN as the planner takes them)."""
    world = World(Scene(task=task, seed=seed))
    scene = world.scene
    grown = [(c, s + 2 * MARGIN * np.array([1, 1, 0]), yaw) for n, c, s, yaw in world.obstacle_boxes() if n != "table"]
    world.close()
    return scene.table_pose, scene.table_size, obstacle_boxes(grown, scene.table_pose, scene.table_size)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenes", type=int, default=5)
    ap.add_argument("--wipes", type=int, default=400)
    ap.add_argument("--first-seed", type=int, default=10)
    args = ap.parse_args()
    geo = default_planner().geo
    per_test, fields, out_of_reach = [], [], []
    for seed in range(args.first_seed, args.first_seed + args.scenes):
        table_pose, table_size, boxes = scene_boxes(seed)
        rng = np.random.default_rng(seed)
        wipes = np.c_[
            rng.uniform(0, 1, (args.wipes, 2)),
            rng.uniform(-np.pi, np.pi, args.wipes),
            rng.uniform(0.05, 0.6, args.wipes),
        ]
        t0 = time.process_time()
        ok = [reachable(tuple(w), table_pose, table_size, boxes, geo) for w in wipes]
        ms = 1e3 * (time.process_time() - t0) / len(wipes)
        t0 = time.process_time()
        field = cost_to_go(table_size, BinParams(), lambda w: reachable(w, table_pose, table_size, boxes, geo))
        s = time.process_time() - t0
        per_test.append(ms)
        fields.append(s)
        n = 10
        centres = [((c + 0.5) / n * table_size[0], (r + 0.5) / n * table_size[1]) for r in range(n) for c in range(n)]
        dead = sum(not reachable((x, y, 0.0, 0.0), table_pose, table_size, boxes, geo) for x, y in centres)
        out_of_reach.append(dead)
        print(
            f"seed {seed}: {ms:.2f} ms per test, {np.mean(ok):.0%} reachable; "
            f"cost-to-go {s:.2f} s ({field.tests} pushes tested, "
            f"{np.isfinite(field.V).mean():.0%} of cells reach the bin); {dead} of {n * n} table cells out of reach",
            flush=True,
        )
    print(
        f"{args.scenes} scenes: median {np.median(per_test):.2f} ms per reach test (CPU), "
        f"bin cost-to-go median {np.median(fields):.2f} s; cells out of reach {out_of_reach} "
        f"({sum(d > 0 for d in out_of_reach)} of {len(out_of_reach)} scenes have some)"
    )


if __name__ == "__main__":
    main()
