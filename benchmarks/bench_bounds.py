"""What the RL targets of issue 3 can be held to: the fewest wipes any policy needs, and the centre
baseline's median without the 20-wipe cap.

    python benchmarks/bench_bounds.py [--scenes 1000] [--search-scenes 100] [--seed 0]

- ``one-wipe search`` (crumbs): for each scene, the best single wipe from the initial state that a search
  finds: every wipe of a grid over the action space A (starts on a 13 x 13 grid over the table,
  16 directions, 8 lengths 0.1-1.0 m: 21,632 wipes), then 10 rounds of the cross-entropy method
  from the grid's 64 best (1,024 wipes a round), each wipe simulated once with the paper's
  particle model; the share of scenes it terminates (crumbs: e(s) < 0.02 m²; spills: no dirty
  pixel left). Where that share is under one half, a policy's median of one wipe on those scenes
  would need wipes this search misses (the grid alone found one-wipe solutions for only 30 % of
  the crumbs Gaussians, where the policy finishes 99.9 % in one: the search matters).
- ``centre, uncapped``: the centre baseline (§VI) run for up to 200 wipes instead of N = 20. The
  evaluation's medians are capped at 21 (not done in 20), which makes "0.3x the centre baseline"
  a bound of 6.3 wipes where the baseline does not finish in 20; this gives its real median.

The scenes are those of ``python -m wipe_planner.evaluate --rollouts 1000`` (seed 0: Gaussians with
``default_rng([0, 0])``, mixtures with ``default_rng([0, 1])``), the first ``--scenes`` and
``--search-scenes`` of them.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from wipe_planner.evaluate import batched, rollout
from wipe_sim import baselines
from wipe_sim.env import EnvConfig, action_bounds, crumbs_error, dirty_pixels, observe
from wipe_sim.scenes import sample_scenes
from wipe_sim.sde import SDEParams, simulate_wipe_batch


def wipe_grid(params: SDEParams, n_xy: int = 13, n_theta: int = 16, lengths=np.linspace(0.1, 1.0, 8)) -> np.ndarray:
    """(M, 4) wipes (x, y, theta, length) on a grid over A."""
    xs = np.linspace(0.04, params.table_w - 0.04, n_xy)
    ys = np.linspace(0.04, params.table_h - 0.04, n_xy)
    thetas = np.arange(n_theta) * 2 * np.pi / n_theta
    grid = np.stack(np.meshgrid(xs, ys, thetas, np.minimum(lengths, params.L), indexing="ij"), -1)
    return grid.reshape(-1, 4)


def wipe_metric(task: str, scene: np.ndarray, wipes: np.ndarray, cfg: EnvConfig, rng) -> np.ndarray:
    """The metric after each of ``wipes`` (M, 4) from the initial state ``scene`` (n, 2)."""
    s = np.broadcast_to(scene, (len(wipes), *scene.shape))
    pos, absorbed = simulate_wipe_batch(s, np.zeros(s.shape[:2], bool), wipes, cfg.sde, rng)
    if task == "crumbs":
        return crumbs_error(pos, absorbed, cfg.sde)
    return dirty_pixels(observe(pos, absorbed, cfg.sde)).astype(float)


def best_one_wipe(
    task: str,
    scene: np.ndarray,
    cfg: EnvConfig,
    grid: np.ndarray,
    rng: np.random.Generator,
    rounds: int = 10,
    population: int = 1024,
    elite: int = 64,
) -> float:
    """The lowest metric one wipe reaches: the ``grid`` of wipes, then ``rounds`` of the
    cross-entropy method (a Gaussian over A refitted to the ``elite`` best wipes so far)."""
    low, high = (b.astype(float) for b in action_bounds(cfg.sde))
    wipes = grid
    metric = wipe_metric(task, scene, wipes, cfg, rng)
    for _ in range(rounds):
        best = wipes[np.argsort(metric)[:elite]]
        mean, std = best.mean(0), best.std(0) + 0.01 * (high - low)
        trial = rng.normal(mean, std, (population, 4))
        trial[:, 2] %= 2 * np.pi
        trial = np.clip(trial, low, high)
        wipes, metric = (
            np.vstack([best, trial]),
            np.r_[np.sort(metric)[:elite], wipe_metric(task, scene, trial, cfg, rng)],
        )
    return float(metric.min())


def one_wipe_share(task: str, particles: np.ndarray, rng: np.random.Generator) -> tuple[float, float]:
    """(share of scenes one wipe found by :func:`best_one_wipe` terminates, share it leaves within
    2x the goal: 2x the crumbs error, at most 2 dirty pixels)."""
    cfg = EnvConfig(task=task)
    grid = wipe_grid(cfg.sde)
    best = np.array([best_one_wipe(task, scene, cfg, grid, rng) for scene in particles])
    if task == "crumbs":
        return float(np.mean(best < cfg.crumbs_done_error)), float(np.mean(best < 2 * cfg.crumbs_done_error))
    return float(np.mean(best == 0)), float(np.mean(best <= 2))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", type=int, default=1000, help="scenes of the uncapped centre baseline")
    ap.add_argument("--search-scenes", type=int, default=100, help="scenes of the one-wipe search (crumbs)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-wipes", type=int, default=200, help="cap of the uncapped centre baseline")
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    for task in ("crumbs", "spills"):
        for k, kind in enumerate(("gaussian", "mixture")):
            scenes = sample_scenes(kind, np.random.default_rng([args.seed, k]), max(args.scenes, args.search_scenes))
            t0 = time.perf_counter()
            cfg = EnvConfig(task=task, max_wipes=args.max_wipes)
            r = rollout(
                batched([baselines.CenterBaseline() for _ in range(args.scenes)]),
                task,
                scenes[: args.scenes],
                seed=args.seed,
                config=cfg,
            )
            median = np.median(r.wipes)
            print(
                f"{task:6s} {kind:8s}  centre, uncapped: median {'> ' if median > args.max_wipes else ''}"
                f"{min(median, args.max_wipes):.0f} wipes, {100 * np.mean(r.wipes <= args.max_wipes):.0f} % done in "
                f"{args.max_wipes}, {100 * np.mean(r.wipes <= 20):.0f} % in 20 (0.3x median: "
                f"{'> ' if median > args.max_wipes else ''}{0.3 * min(median, args.max_wipes):.1f});  "
                f"[{time.perf_counter() - t0:.0f} s]",
                flush=True,
            )
            if task == "crumbs":  # a spill is never absorbed in one wipe (eq. 1: rate lambda = 2 /s under the wiper)
                t0 = time.perf_counter()
                share, near = one_wipe_share(task, scenes[: args.search_scenes], rng)
                print(
                    f"{task:6s} {kind:8s}  one-wipe search over {args.search_scenes} scenes: one wipe terminates "
                    f"{100 * share:.0f} % (leaves under 2x the goal: {100 * near:.0f} %)  "
                    f"[{time.perf_counter() - t0:.0f} s]",
                    flush=True,
                )


if __name__ == "__main__":
    main()
