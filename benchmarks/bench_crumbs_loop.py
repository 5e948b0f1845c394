"""A goal's planning without ROS, on the PyBullet world's rigid crumbs (or spill particles): the
executive's wipe loop (``wipe_planner.loop``) with the planner as deployed (the policy with the
selection, for crumbs the bin pushes, both restricted to wipes the reachability test accepts
against the scene's true chairs and bin grown by the planner's margin), each wipe swept by a free
pad (no robot, no trajectory optimization, no perception: the true mask), per scene seed.

    python benchmarks/bench_crumbs_loop.py --seeds 5 --first-seed 10 [--task spills] [--max-wipes 20]
        [--rate-selection] [--log]

Per seed: how the goal ended, wipes, crumbs in the bin / on the table / within 15 cm of the centre
/ elsewhere (world truth; spills: true dirty cells before and after), the robot's time as
modelled (each wipe: the base's drive to it from where the last one left it, turn-then-drive
around the boxes at wipe_trajopt's drive speeds, plus its length at the wiping speed, plus
``--wipe-overhead`` for descent, lift, retract, observing and planning), wall time; then a
summary line. ``--rate-selection``: the planner's ``rate_selection`` (the drive times from that
base pose). What it leaves out of the full graph (``bench_demo.py``): optimizer refusals, the
controller and its forces, the perceived mask.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np
import pybullet as p

from wipe_perception.obstacles import ObstacleParams, seat_and_backrest
from wipe_planner import loop, mission
from wipe_planner.bin_push import BinParams, NoPush, cost_to_go, next_push
from wipe_planner.policy import SCORED_AS_EXECUTED, cut_at_edge, load_deployed, wipe_test
from wipe_sim.baselines import GreedyBaseline
from wipe_sim.env import inflate
from wipe_sim.robot import HOME_ARM_Q, urdf_path
from wipe_sim.sde import SDEParams
from wipe_sim.world import Scene, T_world_table, World
from wipe_trajopt.planner import DRIVE_FIRST, obstacle_boxes
from wipe_trajopt.planner import Planner as TrajoptPlanner
from wipe_trajopt.reference import ReferenceParams, drive_time, onto_table, place_base, reachable

PAD = (0.05, 0.30, 0.025)  # along, across, thick (m): the URDF's wiper
MARGIN = 0.05  # the planner's obstacle_margin (m)


class Pad:
    """A pad held by a fixed constraint and moved along a wipe, 0.5 mm above the table top. On
    spills it absorbs what it touches at the world's λ times ``saturation[0] ** (absorbed /
    saturation[1])`` (a pad that saturates; None: λ throughout, as the world's own pad)."""

    def __init__(self, world: World, saturation: tuple[float, float] | None = None):
        self.world, c = world, world.client
        self.saturation = saturation
        shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=[s / 2 for s in PAD], physicsClientId=c)
        self.park = [0.0, 0.0, 3.0]
        self.body = p.createMultiBody(1.0, shape, -1, self.park, physicsClientId=c)
        self.cid = p.createConstraint(
            self.body, -1, -1, -1, p.JOINT_FIXED, [0, 0, 0], [0, 0, 0], self.park, physicsClientId=c
        )

    def _go(self, xyz, yaw: float, steps: int) -> None:
        q = p.getQuaternionFromEuler([0, 0, yaw])
        c = self.world.client
        p.changeConstraint(self.cid, list(map(float, xyz)), q, maxForce=500.0, physicsClientId=c)
        if self.world.dirt.task != "spills":
            self.world.step(steps)
            return
        dirt = self.world.dirt
        for _ in range(steps):  # spills: the pad absorbs what it touches, as the robot's pad does
            self.world.step()
            touching = {cp[2] for cp in p.getContactPoints(bodyA=self.body, physicsClientId=c)}
            factor = 1.0 if self.saturation is None else self.saturation[0] ** (dirt.absorbed / self.saturation[1])
            dirt.absorb(touching, self.world.dt * factor)  # rate λ·factor: P = 1 - exp(-λ factor dt)

    def sweep(self, wipe, speed: float = ReferenceParams.v, hz: float = 60.0) -> None:
        """Lower the pad at the wipe's start, slide it to its end at ``speed`` (m/s), lift, park:
        the wipe as wipe_trajopt executes it (:func:`onto_table`: the pad's width on the table, and
        where it lands its length)."""
        x, y, theta, length = onto_table(wipe, self.world.scene.table_size, PAD[1] / 2, PAD[0] / 2)
        T = T_world_table(self.world.scene.table_pose)
        yaw = theta + self.world.scene.table_pose[3]
        top = self.world.scene.table_pose[2] + PAD[2] / 2 + 0.0005
        steps = max(int(round(self.world.physics.hz / hz)), 1)

        def at(s: float, z: float):
            xy = np.array([x, y]) + s * np.array([np.cos(theta), np.sin(theta)])
            return (T @ np.array([*xy, 0.0, 1.0]))[:3] + [0, 0, z - self.world.scene.table_pose[2]]

        p.resetBasePositionAndOrientation(
            self.body, at(0.0, top + 0.03), p.getQuaternionFromEuler([0, 0, yaw]), physicsClientId=self.world.client
        )
        for k in range(int(0.3 * hz)):
            self._go(at(0.0, top + 0.03 * (1 - (k + 1) / (0.3 * hz))), yaw, steps)
        n = max(int(np.ceil(length / speed * hz)), 1)
        for k in range(n):
            self._go(at(length * (k + 1) / n, top), yaw, steps)
        for k in range(int(0.3 * hz)):
            self._go(at(length, top + 0.03 * (k + 1) / (0.3 * hz)), yaw, steps)
        p.resetBasePositionAndOrientation(self.body, self.park, [0, 0, 0, 1], physicsClientId=self.world.client)
        self.world.step(int(0.5 * self.world.physics.hz))  # let the crumbs settle


class BaseTrack:
    """Where the base is between wipes (world x, y, yaw) and the modelled seconds of the wipes so
    far: the drive to each (the base placed as wipe_trajopt places it) plus its length at the
    wiping speed plus ``overhead``."""

    def __init__(self, boxes, table_pose, table_size, trajopt: TrajoptPlanner, overhead: float):
        self.base, self.seconds, self.drives = np.zeros(3), 0.0, []
        self.boxes, self.table_pose, self.table_size, self.geometry = boxes, table_pose, table_size, trajopt.geo
        self.overhead, self.params = overhead, ReferenceParams()
        self.v, self.omega = float(trajopt.chain.velocity[0]), float(trajopt.chain.velocity[2])  # the URDF's limits

    def drive(self, wipe) -> float:
        """Seconds the base drives from where it is to a pose that executes ``wipe`` (inf: none)."""
        wipe = onto_table(cut_at_edge(wipe, self.table_size), self.table_size, PAD[1] / 2, PAD[0] / 2)
        args = (self.table_pose, self.table_size, self.boxes, self.geometry, self.base, self.v, self.omega)
        return drive_time(wipe, *args, self.params)

    def executed(self, wipe) -> None:
        wipe = onto_table(np.asarray(wipe, float), self.table_size, PAD[1] / 2, PAD[0] / 2)
        args = (self.table_pose, self.table_size, self.boxes, self.base, self.geometry, self.v, self.omega)
        plan = place_base(wipe, *args, self.params)
        if isinstance(plan, dict):  # no pose found now (the test passed): the drive unknown, the base stays
            self.seconds += self.overhead + wipe[3] / self.params.v
            return
        t = drive_time(wipe, *args[:3], self.geometry, self.base, self.v, self.omega, self.params)
        self.drives.append(float(t) if np.isfinite(t) else 0.0)
        self.seconds += self.drives[-1] + self.overhead + wipe[3] / self.params.v
        self.base = np.asarray(plan.wipe_end, float)


def grown_boxes(world: World) -> list:
    """The scene's true chairs (each its seat and its backrest, as perception gives a chair whose
    backrest it sees) and bin as (centre, size, yaw), grown by the planner's margin."""
    boxes = []
    for name, c, s, yaw in world.obstacle_boxes():
        if name.startswith("chair"):  # the seat faces the chair's +x: the backrest at its -x edge
            boxes += seat_and_backrest(c, s, yaw, 0, -1.0, ObstacleParams())
        elif name != "table":
            boxes.append((c, s, yaw))
    return [(c, s + 2 * MARGIN * np.array([1, 1, 0]), yaw) for c, s, yaw in boxes]


def true_boxes(world: World):
    """The table and :func:`grown_boxes`, as wipe_trajopt takes them."""
    return obstacle_boxes(grown_boxes(world), world.scene.table_pose, world.scene.table_size)


def planner(
    world: World,
    task: str,
    geometry,
    bin_overrides: dict | None = None,
    log: list | None = None,
    track: BaseTrack | None = None,
    trajopt: TrajoptPlanner | None = None,
    base=None,
    refusals: list | None = None,
    scored_as_executed: tuple[str, ...] = SCORED_AS_EXECUTED,
):
    """The planner node's ``plan`` and the optimizer's reachability as loop stages, for ``task`` in
    ``world``: the deployed policy with the selection (and for crumbs the bin pushes), restricted to
    wipes a base pose reaches against the scene's true chairs and bin grown by the planner's margin
    (``optimize`` refuses the others). ``log`` collects the kind of every planned wipe; with
    ``track``, the policy's choice uses its drive times (the planner's ``rate_selection``); with
    ``trajopt``, ``optimize`` also plans each wipe with it from where its last plan left the robot
    (first: the base at ``base()``, the arm at home), and refuses it as the node would (messages in ``refusals``)."""
    table_pose, table_size = world.scene.table_pose, world.scene.table_size
    boxes = true_boxes(world)

    def reaches(wipe) -> bool:
        return reachable(wipe, table_pose, table_size, boxes, geometry, ReferenceParams())

    policy = load_deployed(task, scored_as_executed=scored_as_executed, pad_half_width=PAD[1] / 2)
    pad = dict(lead=PAD[0] / 2, pad_half_width=PAD[1] / 2, pad_half_length=PAD[0] / 2)
    bin_params = BinParams(**pad, **(bin_overrides or {}))
    field = cost_to_go(table_size, bin_params, reaches) if task == "crumbs" else None
    log = [] if log is None else log

    def plan(mask, task, avoid=()):
        if task == "bin":
            try:
                wipe, kind = next_push(
                    mask, table_size, bin_params, reach=reaches, field=field, avoid=wipe_test(None, avoid)
                )
            except NoPush as err:
                raise loop.NoWipe(str(err)) from None
        else:
            feasible = wipe_test(reaches, avoid, table_size, min_length=0.05)  # the planner node's min_length
            drive = None if track is None else track.drive
            wipe = policy.act(inflate(mask, 2), evidence=mask, feasible=feasible, drive=drive)
            wipe, kind = cut_at_edge(wipe, table_size), task
        log.append(kind)
        return loop.Wipe(*map(float, wipe))

    robot = {}  # the robot's state after the last plan (trajopt only)
    perceived = grown_boxes(world)

    def optimize(wipe):
        if not reaches(tuple(wipe)):
            raise loop.Refused("no base pose reaches the wipe")
        if trajopt is not None:
            state = robot.get("state", np.r_[base(), HOME_ARM_Q])
            result = trajopt.plan(state, tuple(map(float, wipe)), perceived, table_pose, table_size)
            if not result.success:
                refusals.append(result.message)
                raise loop.Refused(result.message)
            refusals.append("")
            robot["state"] = result.states[-1]  # where the plan leaves the robot: the next one starts there
        return wipe

    return plan, optimize


def run_seed(seed: int, args, trajopt: TrajoptPlanner) -> dict:
    world = World(Scene(task=args.task, seed=seed))
    world.place_base(-4.0, -4.0, 0.0)  # the robot out of the way: the pad does the wiping
    pad = Pad(world)
    scene = world.scene
    table_size = scene.table_size
    log = []
    bin_keys = ("half_span", "over_edge_cos", "plow", "lost")
    overrides = {k: getattr(args, k) for k in bin_keys if getattr(args, k) is not None}
    track = BaseTrack(true_boxes(world), scene.table_pose, table_size, trajopt, args.wipe_overhead)
    refusals = []
    plan, optimize = planner(
        world,
        args.task,
        trajopt.geo,
        overrides,
        log,
        track if args.rate_selection else None,
        trajopt if args.trajopt else None,
        lambda: track.base,
        refusals,
        tuple(t for t in args.scored_as_executed.split(",") if t),
    )
    dirty0 = int(np.count_nonzero(world.dirt_mask()))

    def execute(wipe) -> None:
        pad.sweep(wipe)
        track.executed(wipe)

    def info(text: str) -> None:
        if args.log:
            print(f"  [{seed}] {text}", flush=True)

    def progress(stage, index, mask, wipe):
        if args.log and stage == "observe" and mask is not None:
            truth = world.dirt_summary()
            print(
                f"  [{seed}] wipe {index:2d}: {log[-1] if log else '-':13s} eq. (2) "
                f"{mission.crumbs_error(mask, table_size):.3f}, spread {mission.pile_spread(mask, table_size):.3f} "
                f"m², in the bin {truth['in_bin']}, elsewhere {truth['elsewhere']}",
                flush=True,
            )

    stages = loop.Stages(
        observe=world.dirt_mask,
        plan=plan,
        optimize=optimize,
        execute=execute,
        fallback=lambda mask, task: GreedyBaseline(SDEParams.for_task(task)).act(mask),
        progress=progress,
        info=info,
        warn=info,
    )
    t0 = time.monotonic()
    rules = loop.Rules(task=args.task, max_wipes=args.max_wipes, table_size=table_size)
    rules = replace(
        rules,
        **{
            k: v
            for k, v in (
                ("pile_spread", args.pile_spread),
                ("gather_spread", args.gather_spread),
                ("gather_stall", args.gather_stall),
                ("gather_gain", args.gather_gain),
                ("gather_share", args.gather_share),
                ("bin_progress", args.bin_progress),
            )
            if v is not None
        },
    )
    out = loop.WipeLoop(rules, stages).run()
    truth, dirty1 = world.dirt_summary(), int(np.count_nonzero(world.dirt_mask()))
    world.close()
    return {
        "seed": seed,
        "status": out.status,
        "message": out.message,
        "wipes": out.wipes_used,
        "pushes": log.count("staging") + log.count("over the edge"),
        "dirty": (dirty0, dirty1),
        "robot_s": track.seconds,
        "drives": sum(t > DRIVE_FIRST for t in track.drives),
        **truth,
        "wall": time.monotonic() - t0,
        "refusals": refusals,
    }


def trajopt_line(rows) -> str:
    """Wipes trajopt planned of those the loop asked for (every one passed the reachability
    test), and its refusals by kind (numbers replaced by #)."""
    import re
    from collections import Counter

    asked = [m for r in rows for m in r["refusals"]]
    kinds = Counter(re.sub(r"[-+]?\d[\d.e+-]*", "#", m.split(" (")[0]) for m in asked if m)
    why = "; ".join(f"{n}x {k}" for k, n in kinds.most_common())
    planned = sum(not m for m in asked)
    return f"planned {planned}/{len(asked)} ({100 * planned / max(len(asked), 1):.0f} %) of the wipes asked" + (
        f"; refused: {why}" if why else ""
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--first-seed", type=int, default=10)
    ap.add_argument("--max-wipes", type=int, default=20, help="paper: N = 20")
    ap.add_argument("--log", action="store_true", help="print every wipe")
    ap.add_argument("--pile-spread", type=float, help="the loop's pile_spread (m²; default: the executive's)")
    ap.add_argument("--gather-spread", type=float, help="the loop's gather_spread (m²)")
    ap.add_argument("--gather-stall", type=int, help="the loop's gather_stall (observations)")
    ap.add_argument(
        "--scored-as-executed",
        default=",".join(SCORED_AS_EXECUTED),
        help="comma-separated tasks whose candidates the selection scores as executed (the node's default)",
    )
    ap.add_argument("--gather-share", type=float, help="the loop's gather_share (share of the dirt in one pile)")
    ap.add_argument("--gather-gain", type=float, help="the loop's gather_gain (share of eq. (2)'s best error)")
    ap.add_argument("--bin-progress", type=float, help="the loop's bin_progress (fraction of the dirty pixels)")
    ap.add_argument("--half-span", type=float, help="the bin's half_span (m; default: the planner's)")
    ap.add_argument("--over-edge-cos", type=float, help="the bin's over_edge_cos (default: the planner's)")
    ap.add_argument("--plow", type=float, help="the bin's plow (m; default: the planner's)")
    ap.add_argument("--lost", type=float, help="the bin's cost (pushes) of a crumb lost off the table")
    ap.add_argument("--task", choices=("crumbs", "spills"), default="crumbs")
    ap.add_argument("--rate-selection", action="store_true", help="the planner's rate_selection (gain per second)")
    ap.add_argument(
        "--trajopt", action="store_true", help="plan every wipe with wipe_trajopt too; its refusals are the loop's"
    )
    ap.add_argument(
        "--wipe-overhead",
        type=float,
        default=13.0,
        help="modelled seconds of a wipe besides its drive and its length at the wiping speed (descent, lift, "
        "retract, observing, planning)",
    )
    args = ap.parse_args()
    trajopt = TrajoptPlanner(urdf_path())
    rows = []
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        r = run_seed(seed, args, trajopt)
        rows.append(r)
        if args.task == "crumbs":
            dirt = (
                f"in the bin {r['in_bin']}/{r['start']}, on the table {r['on_table']} ({r['near_centre']} within "
                f"15 cm of the centre), elsewhere {r['elsewhere']}"
            )
        else:
            dirt = f"true dirty cells {r['dirty'][0]} -> {r['dirty'][1]}, absorbed {r['absorbed']}/{r['start']}"
        print(
            f"seed {seed}: {r['status']} after {r['wipes']} wipes ({r['pushes']} toward the bin, {r['drives']} "
            f"with a drive) | {dirt} | robot time {r['robot_s']:.0f} s (modelled) | {r['wall']:.0f} s | "
            f"{r['message']}",
            flush=True,
        )
        if args.trajopt:
            print(f"  trajopt: {trajopt_line([r])}", flush=True)
    robot = f"robot time median {np.median([r['robot_s'] for r in rows]):.0f} s (modelled), " + (
        f"{sum(r['drives'] for r in rows)} wipes with a drive"
    )
    if args.trajopt:
        print(f"trajopt, all seeds: {trajopt_line(rows)}")
    if args.task == "crumbs":
        share = [r["in_bin"] / r["start"] for r in rows]
        print(
            f"all: {sum(r['in_bin'] for r in rows)} of {sum(r['start'] for r in rows)} crumbs in the bin, "
            f"{sum(s >= 0.95 for s in share)}/{len(rows)} seeds with >= 95 %, median "
            f"{np.median([r['wipes'] for r in rows]):.0f} "
            f"wipes, {sum(r['elsewhere'] for r in rows)} elsewhere; {robot}"
        )
    else:
        left = [r["dirty"][1] / max(r["dirty"][0], 1) for r in rows]
        print(
            f"all: true dirty cells {sum(r['dirty'][0] for r in rows)} -> {sum(r['dirty'][1] for r in rows)}, "
            f"{sum(x <= 0.01 for x in left)}/{len(rows)} seeds with <= 1 % left, median "
            f"{np.median([r['wipes'] for r in rows]):.0f} wipes; {robot}"
        )


if __name__ == "__main__":
    main()
