"""The model against the world (issue 17, part 5; paper Fig. 10, measured): before each wipe of the
executive's loop in the PyBullet world, predict the mask after it with eq. (1) and the naive
predictors; after it, score them against the perceived and the true mask (``wipe_sim.model_check``).

    python benchmarks/bench_model.py [--tune-seeds 400 401] [--seeds 300 301 302 303 304] [--max-wipes 8]

In process, no ROS (as ``bench_crumbs_loop.py``): the deployed planner (policy with the selection,
bin pushes for crumbs, reachability against the true chairs and bin), each wipe swept by a free pad
(spills: absorbing what it touches at the world's λ), the wipe as wipe_trajopt executes it (moved
onto the table). The perceived mask: the robot's camera (the sim node's 160x120) from the scene's
start pose, the robot put there for each observation and out of the way for each sweep, through
wipe_perception's colour filter (uninflated, as the perception node publishes it); the true mask:
``World.dirt_mask``.

Per task: the scenes of ``--tune-seeds`` identify (α, λ) once from all their wipes (pooled: row
``sde_tuned``) and are reported on nothing else; on the ``--seeds`` the online identification
uses each scene's own earlier wipes. The table: mean EMD [m] and IoU over the wipes after the
third (``--first 4``), and over all wipes, against the perceived and the true masks.
"""

from __future__ import annotations

import argparse
import pickle
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_crumbs_loop import PAD, Pad, planner  # noqa: E402

from wipe_perception import dirt_mask as dm  # noqa: E402
from wipe_perception.node import CRUMBS_HSV, SPILLS_HSV  # noqa: E402
from wipe_planner import loop  # noqa: E402
from wipe_sim import model_check as mc  # noqa: E402
from wipe_sim.baselines import GreedyBaseline  # noqa: E402
from wipe_sim.robot import urdf_path  # noqa: E402
from wipe_sim.sde import SDEParams  # noqa: E402
from wipe_sim.world import CameraParams, Scene, World  # noqa: E402
from wipe_trajopt.planner import Planner as TrajoptPlanner  # noqa: E402
from wipe_trajopt.reference import onto_table  # noqa: E402

HSV = {"crumbs": CRUMBS_HSV, "spills": SPILLS_HSV}
AWAY = (-4.0, -4.0, 0.0)  # the robot's base while the pad wipes


def run_scene(task: str, seed: int, geometry, max_wipes: int, camera: tuple[int, int], saturation=None) -> dict:
    """One goal in the world: its perceived and true masks at every observation, and the executed
    wipes as (observation before, wipe); ``saturation`` (d, particles): the pad's (``Pad``)."""
    world = World(Scene(task=task, seed=seed), camera=CameraParams(width=camera[0], height=camera[1]))
    scene = world.scene
    pad = Pad(world, saturation)
    plan, optimize = planner(world, task, geometry)
    perceived, truths, executed = [], [], []

    def observe() -> np.ndarray:
        world.place_base(*scene.base_start)
        rgb, depth, K, T = world.camera()
        world.place_base(*AWAY)
        mask = dm.dirt_mask(rgb, depth, K, T, scene.table_pose, scene.table_size, HSV[task], inflate_px=0)
        perceived.append(mask)
        truths.append(world.dirt_mask())
        return mask

    def execute(wipe) -> None:
        executed.append((len(perceived) - 1, onto_table(wipe, scene.table_size, PAD[1] / 2)))
        pad.sweep(wipe)

    world.place_base(*AWAY)
    stages = loop.Stages(
        observe=observe,
        plan=plan,
        optimize=optimize,
        execute=execute,
        fallback=lambda mask, t: GreedyBaseline(SDEParams.for_task(t)).act(mask),
    )
    t0 = time.monotonic()
    out = loop.WipeLoop(loop.Rules(task=task, max_wipes=max_wipes, table_size=scene.table_size), stages).run()
    world.close()
    return {
        "seed": seed,
        "status": out.status,
        "perceived": perceived,
        "truths": truths,
        "executed": executed,
        "table_size": scene.table_size,
        "wall": time.monotonic() - t0,
    }


MEASURES = (
    ("emd_perceived", "EMD perc m/px", ".4f"),
    ("work_perceived", "EMD perc px m", ".2f"),
    ("emd_true", "EMD true m/px", ".4f"),
    ("work_true", "EMD true px m", ".2f"),
    ("iou_perceived", "IoU perc", ".3f"),
    ("iou_true", "IoU true", ".3f"),
)


def table(task: str, results: list[mc.StepResult], first: int) -> str:
    """The prediction-error table of one task: per predictor, the mean of each measure over the
    wipes from ``first`` on (over all wipes in brackets); then the target's comparisons."""
    late, every = mc.summarize(results, first), mc.summarize(results, 1)
    lines = [
        f"{task}: mean over {late['nothing_moves']['n']} wipes >= {first} (all {every['nothing_moves']['n']} wipes)",
        f"  {'predictor':15s}" + "".join(f"{title:>22s}" for _, title, _ in MEASURES),
    ]
    for name in late:
        cells = [
            f"{format(late[name].get(m, np.nan), f)} ({format(every[name].get(m, np.nan), f)})" for m, _, f in MEASURES
        ]
        lines.append(f"  {name:15s}" + "".join(f"{c:>22s}" for c in cells))
    for measure in ("emd_perceived", "work_perceived"):
        ident = late["sde_identified"][measure]
        gains = [f"{100 * (1.0 - ident / late[ref][measure]):+.0f} %" for ref in ("nothing_moves", "sde_default")]
        lines.append(
            f"  {measure}: identified lower than nothing_moves by {gains[0]}, than sde_default by {gains[1]} "
            f"(target >= 30 % each)"
        )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", nargs="+", default=["crumbs", "spills"], choices=["crumbs", "spills"])
    ap.add_argument("--tune-seeds", nargs="*", type=int, default=[400, 401])
    ap.add_argument("--seeds", nargs="+", type=int, default=[300, 301, 302, 303, 304])
    ap.add_argument("--max-wipes", type=int, default=8)
    ap.add_argument("--first", type=int, default=4, help="the table averages the wipes from this one on")
    ap.add_argument("--camera", default="160x120", help="image size WxH (wipe_sim.node's default)")
    ap.add_argument("--samples", type=int, default=mc.CheckParams.samples, help="M: rollouts per prediction")
    ap.add_argument(
        "--pad-saturation",
        nargs=2,
        type=float,
        metavar=("D", "PARTICLES"),
        help="spills: the pad's λ falls by the factor D per PARTICLES absorbed (default: it never saturates)",
    )
    ap.add_argument("--criterion", choices=mc.CRITERIA, default=mc.CheckParams.criterion, help="of the identification")
    ap.add_argument("--save", type=Path, help="pickle the world's runs (masks, wipes) to this file")
    ap.add_argument("--load", type=Path, help="score the runs of a --save file instead of running the world")
    ap.add_argument(
        "--score",
        choices=["eval", "tune"],
        default="eval",
        help="score the evaluation seeds (default) or the tuning seeds (to choose a criterion: no sde_tuned row)",
    )
    ap.add_argument("--log", action="store_true", help="print every wipe's errors")
    args = ap.parse_args()
    check = mc.CheckParams(samples=args.samples, criterion=args.criterion)
    t_start = time.monotonic()
    if args.load:
        runs = pickle.loads(args.load.read_bytes())
    else:
        runs = world_runs(args)
        if args.save:
            args.save.write_bytes(pickle.dumps(runs))
    for task, by_role in runs.items():
        tune_steps = [s for run in by_role["tune"] for s in mc.steps_from_log(run["perceived"], run["executed"])]
        fixed = {}
        if tune_steps and args.score == "eval":
            tuned, _ = mc.identify(tune_steps, mc.sde_params(task), check)
            fixed["sde_tuned"] = tuned
            print(f"{task}: identified on the tuning seeds (alpha, lambda) = ({tuned.alpha}, {tuned.lam})")
        results = []
        for run in by_role[args.score]:
            t0 = time.monotonic()
            steps = mc.steps_from_log(run["perceived"], run["executed"], run["truths"])
            rows = mc.evaluate_sequence(task, steps, run["table_size"], check, fixed)
            results += rows
            last = rows[-1].identified if rows else {"alpha": "-", "lam": "-"}
            print(
                f"{task} seed {run['seed']}: {len(steps)} wipes, model check {time.monotonic() - t0:.0f} s; "
                f"identified for the last wipe: alpha {last['alpha']}, lambda {last['lam']}, "
                f"saturation lambda0 {last.get('lam0', '-')}, d {last.get('decay', '-')}",
                flush=True,
            )
            if args.log:
                for r in rows:
                    errs = ", ".join(f"{k} {v['emd_perceived']:.3f}" for k, v in r.errors.items())
                    print(f"  wipe {r.index}: {r.identified} | EMD perceived: {errs}")
        print(table(task, results, args.first), flush=True)
    print(f"total {time.monotonic() - t_start:.0f} s")


def world_runs(args) -> dict:
    """{task: {"tune": [run, ...], "eval": [run, ...]}} of :func:`run_scene` on the seeds of ``args``."""
    camera = tuple(int(v) for v in args.camera.split("x"))
    geometry = TrajoptPlanner(urdf_path()).geo
    runs = {}
    for task in args.tasks:
        runs[task] = {"tune": [], "eval": []}
        for role, seeds in (("tune", args.tune_seeds), ("eval", args.seeds)):
            for seed in seeds:
                run = run_scene(task, seed, geometry, args.max_wipes, camera, args.pad_saturation)
                runs[task][role].append(run)
                print(
                    f"{task} {role} seed {seed}: {run['status']}, {len(run['executed'])} wipes, "
                    f"{np.count_nonzero(run['perceived'][0])} -> {np.count_nonzero(run['perceived'][-1])} "
                    f"perceived dirty px, world {run['wall']:.0f} s",
                    flush=True,
                )
    return runs


if __name__ == "__main__":
    main()
