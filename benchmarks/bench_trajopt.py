"""Trajectory optimization benchmark: solve time (cold, warm), success, violation, PyBullet check.

    python benchmarks/bench_trajopt.py [--scenes 10] [--wipes 5] [--seed 0] [--execute [--delay 0.03 --hold 2]]

Each scene draws two chairs with ``wipe_sim.world.random_chairs`` (the world's own generator) and
a sequence of wipes like the trained policies' (paper §VI: they point towards the table centre):
a start anywhere on the table, a direction towards the centre within ±45°, a length of
0.1-0.5 m cut to stay on the table. The robot starts at the world origin in its home posture
and each wipe starts where the previous successful plan ended (as the executive chains them).

- cold: ``plan_wipe`` with every constraint and no warm start (the base route and IK guess
  included, the one-time solver build excluded and printed separately), over the wipes that
  reach the solver (a wipe no base pose can reach is refused in milliseconds, counted apart);
  wall-clock and process CPU time (the same on an idle machine; CPU time is the fair figure on
  a shared one);
- warm: the same wipe re-planned from a state drifted by 2 cm / 0.02 rad, warm-started from
  the cold plan (the executive's re-plan case);
- success rate, largest constraint violation over the successful plans, and the fraction of
  successful plans that replay collision-free in PyBullet (states set kinematically at every
  knot and half-way between knots; only the pad may touch the table, and only from the descent's
  start to the lift's end);
- with ``--execute``, every successful plan also executed by the admittance controller
  (``wipe_control.tracking.WipeController``, in-process at the physics rate, base and arm
  driven, no dirt on the table): the largest end-effector tracking error, the F/T reading away
  from the contact window (the pad in the air: inertia, or a knock), any contact but the
  floor's and the pad's with the table from the descent to the lift, and the normal-force error
  at 10 N over the contact phase; ``--delay 0.03 --hold 2`` has the controller see its
  measurements 30 ms late and command every second physics step, as in the ROS graph.
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from pathlib import Path

import numpy as np
import pybullet as p

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from wipe_sim.robot import HOME_ARM_Q  # noqa: E402
from wipe_sim.world import TABLE_POSE, TABLE_SIZE, Scene, World, random_chairs  # noqa: E402
from wipe_trajopt.planner import default_planner, obstacle_boxes  # noqa: E402
from wipe_trajopt.reference import reachable  # noqa: E402


def policy_like_wipe(rng: np.random.Generator, size=TABLE_SIZE) -> tuple[float, float, float, float]:
    w, h = size
    start = rng.uniform([0.02, 0.02], [w - 0.02, h - 0.02])
    to_centre = np.arctan2(h / 2 - start[1], w / 2 - start[0])
    theta = to_centre + rng.uniform(-np.pi / 4, np.pi / 4)
    d = np.array([np.cos(theta), np.sin(theta)])
    # longest length that stays on the table along d
    with np.errstate(divide="ignore"):
        t = np.min(np.where(d > 0, (np.array([w, h]) - start) / d, np.where(d < 0, -start / d, np.inf)))
    return float(start[0]), float(start[1]), float(theta % (2 * np.pi)), float(min(rng.uniform(0.1, 0.5), 0.98 * t))


def collides(world: World, x: np.ndarray, pad_may_touch: bool = True) -> bool:
    """Whether the robot at x touches anything but the floor and dirt; the pad may touch the table
    only where ``pad_may_touch`` (descent, wipe, lift): elsewhere the pad is in transit."""
    c, robot = world.client, world.robot
    for j, q in zip(world._j, x):
        p.resetJointState(robot, j, q, physicsClientId=c)
    wiper = world.link_index["wiper"]
    for body in range(p.getNumBodies(physicsClientId=c)):
        bid = p.getBodyUniqueId(body, physicsClientId=c)
        if bid in (robot, world.floor) or p.getDynamicsInfo(bid, -1, physicsClientId=c)[0] > 0:
            continue  # the robot, the floor, dirt particles (the pad may touch dirt)
        for pt in p.getClosestPoints(robot, bid, 0.0, physicsClientId=c):
            if not (pad_may_touch and bid == world.table and pt[3] == wiper):
                return True
    return False


def execute(plan, scene: Scene, hover_time: float, kin, delay: float = 0.0, hold: int = 1):
    """Run ``plan`` through the admittance controller (kinematics ``kin``) in a world of ``scene``
    (starting at the plan's first state), the controller seeing joint states and wrench ``delay``
    s late and commanding every ``hold`` physics steps (the graph's transport and scheduling):
    (largest tracking error (m), largest |F/T| normal reading more than 1 s away from the contact
    window (N), the unwanted contacts as (body kind, robot link) pairs, the RMS normal-force error
    over the contact phase once the setpoint has ramped up (the node's figure, N), the same from
    0.5 s into the contact phase (N), the largest contact force around it (N)). Unlike
    tests/wipe_control/test_pybullet_wipe.py's run_plan, the whole plan with its velocities and the
    slowing trajectory clock, as the node runs it."""
    from wipe_control.safety import STATE_JOINTS, SafetyLimits, validate_goal
    from wipe_control.tracking import ControllerConfig, ExecutionStats, WipeController

    times, states, vels = plan.resampled()
    goal = validate_goal(
        list(STATE_JOINTS),
        times,
        states,
        vels,
        plan.contact_window,
        10.0,
        25.0,
        kin.position_limits,
        kin.velocity_limits,
    )
    # Limits off: the figures say how far execution strays, the node's limits would stop it first.
    ctrl = WipeController(
        kin, goal, ControllerConfig(safety=SafetyLimits(force_limit=1e9, tracking_error_bound=1e9)), ("s",)
    )
    (c0, c1), world = plan.contact_window, World(scene)
    worst, f_away, hits, clock, out = 0.0, 0.0, set(), 0.0, None
    stats, landed, peak, lag, measured = ExecutionStats(), [], 0.0, int(round(delay / world.dt)), []
    try:
        for k in range(int(2 * times[-1] / world.dt)):  # the clock slows while the tool lags
            t = k * world.dt
            measured = measured[-lag:] if lag else []
            measured.append((t, world.joint_state()[0], world.wrench()[2]))
            t_meas, q, f = measured[0]
            ctrl.safety.watchdog.feed("s", t)
            if k % hold == 0:
                rate = 1.0 if out is None else ctrl.clock_rate(out.tracking_error)
                out = ctrl.step(clock, world.dt * hold, q, f, t, t_meas=clock - rate * (t - t_meas), rate=rate)
                stats.add(out, goal.force_setpoint)
                world.set_base_velocity(out.u_r, out.u_psi)
                world.set_arm_targets(out.q_arm, out.qd_arm, t)
            clock += world.dt * ctrl.clock_rate(out.tracking_error)
            world.step()
            if c0 - 1.0 <= clock <= c1 + 0.5:
                peak = max(peak, world.contact_normal_force())
            if c0 + 0.5 <= clock <= c1:
                landed.append(world.wrench()[2])
            worst = max(worst, out.tracking_error)
            if not c0 - 1.0 < clock < c1 + 1.0:
                f_away = max(f_away, abs(f))
            pad_may_touch = c0 - hover_time <= clock <= c1 + hover_time
            for cp in p.getContactPoints(bodyA=world.robot, physicsClientId=world.client):
                if cp[2] != world.floor and not (cp[2] == world.table and cp[3] == world.wiper and pad_may_touch):
                    hits.add(("table" if cp[2] == world.table else "obstacle", cp[3]))
            if clock >= times[-1]:
                break
    finally:
        world.close()
    landed_rms = float(np.sqrt(np.mean((np.array(landed) - goal.force_setpoint) ** 2))) if landed else float("nan")
    return worst, f_away, hits, stats.rms_force_error, landed_rms, peak


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", type=int, default=10)
    ap.add_argument("--wipes", type=int, default=5, help="wipes per scene")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--execute", action="store_true", help="also execute every plan with the controller in PyBullet")
    ap.add_argument("--delay", type=float, default=0.0, help="with --execute: measurements this late (s)")
    ap.add_argument("--hold", type=int, default=1, help="with --execute: a command every this many physics steps")
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)

    t0 = time.perf_counter()
    planner = default_planner()
    planner.ocp()
    print(
        f"one-time build (URDF, sphere cover, IK, OCP solver): {time.perf_counter() - t0:.1f} s; "
        f"K = {planner.K} knots, {len(planner.cover.r)} spheres, {len(planner.cover.pairs)} self-collision pairs"
    )

    world = World(Scene(n_particles=1))
    cold, warm, cold_cpu, warm_cpu, iters, violations, contact, free, n_ok, n = [], [], [], [], [], [], [], [], 0, 0
    profiles, warm_iters, executed = [], [], []
    if args.execute:
        from wipe_control.tracking import WholeBodyKinematics
        from wipe_sim.robot import urdf_path

        kin = WholeBodyKinematics(urdf_path())
    failures: dict[str, int] = {}
    passed, passed_ok = 0, 0  # wipes that pass the planner's reachability test, and of those planned
    for s in range(args.scenes):
        chairs = random_chairs(rng, TABLE_POSE, TABLE_SIZE)
        world.reset(Scene(chairs=chairs, n_particles=1, seed=args.seed + s))
        boxes = [(c, size, yaw) for _, c, size, yaw in world.obstacle_boxes()]
        scene_boxes = obstacle_boxes(
            boxes, TABLE_POSE, TABLE_SIZE
        )  # the table and the obstacles, as the planner sees them
        state = np.r_[0.0, 0.0, 0.0, HOME_ARM_Q]
        for _ in range(args.wipes):
            wipe = policy_like_wipe(rng)
            n += 1
            r = planner.plan(state, wipe, boxes, TABLE_POSE, TABLE_SIZE)
            if reachable(wipe, TABLE_POSE, TABLE_SIZE, scene_boxes, planner.geo, planner.params):
                passed += 1
                passed_ok += r.success
            if r.iterations:  # the solver ran (not refused as out of reach)
                cold.append(r.solve_time)
                cold_cpu.append(r.cpu_time)
                iters.append(r.iterations)
                profiles.append(r.profile)
            if not r.success:
                key = re.sub(
                    r"[-+]?\d[\d.e+-]*",
                    "#",
                    r.message.split(" (")[0] if r.message.startswith("infeasible") else r.message,
                )
                failures[key] = failures.get(key, 0) + 1
                continue
            n_ok += 1
            violations.append(r.max_violation)
            contact.append(r.contact_error)
            drift = state + np.r_[0.02, -0.02, 0.02, np.zeros(7)]
            rw = planner.plan(drift, wipe, boxes, TABLE_POSE, TABLE_SIZE, warm_start=r)
            warm.append(rw.solve_time)
            warm_cpu.append(rw.cpu_time)
            warm_iters.append(rw.iterations)
            X = r.states
            mids = 0.5 * (X[:-1] + X[1:])
            # The pad may touch the table from the descent's start to the lift's end: the contact
            # window grown by the time to descend (and lift) the hover height.
            t0, t1 = r.contact_window
            reach = planner.params.hover / planner.params.v_vertical + 0.5
            times = np.r_[r.times, 0.5 * (r.times[:-1] + r.times[1:])]
            near = (times >= t0 - reach) & (times <= t1 + reach)
            free.append(not any(collides(world, x, n) for x, n in zip(np.vstack([X, mids]), near)))
            if args.execute:
                scene = Scene(
                    chairs=chairs,
                    particles=np.zeros((0, 2)),
                    seed=args.seed + s,
                    base_start=tuple(state[:3]),
                    arm_start=tuple(state[3:]),
                )
                executed.append(execute(r, scene, reach, kin, args.delay, args.hold))
            state = X[-1]
    world.close()

    def stats(v):
        return (
            f"median {1e3 * np.median(v):.0f} ms, p90 {1e3 * np.percentile(v, 90):.0f} ms (n = {len(v)})"
            if v
            else "n = 0"
        )

    print(
        f"cold solve (every constraint, no warm start): wall {stats(cold)}; CPU {stats(cold_cpu)}; "
        f"iterations median {np.median(iters) if iters else 0:.0f}"
    )
    print(
        f"warm re-plan (2 cm / 0.02 rad drift):        wall {stats(warm)}; CPU {stats(warm_cpu)}; "
        f"iterations median {np.median(warm_iters) if warm_iters else 0:.0f}"
    )
    if profiles:  # where the cold solves' CPU time went
        steps = ("place_base", "reference", "guess", "rows", "solve", "check")
        print(
            "cold breakdown, median CPU ms per plan: "
            + ", ".join(f"{k} {1e3 * np.median([q[k] for q in profiles]):.1f}" for k in steps)
        )
        rounds = [len(q["iterations"]) for q in profiles]
        per_iter = [q["solve"] / max(sum(q["iterations"]), 1) for q in profiles]
        print(
            f"  outer rounds: median {np.median(rounds):.0f}, max {max(rounds)}, one round in "
            f"{np.mean(np.array(rounds) == 1):.0%}; "
            f"iterations per solver call median {np.median([i for q in profiles for i in q['iterations']]):.0f}; "
            f"CPU per iteration median {1e3 * np.median(per_iter):.1f} ms"
        )
    print(f"success: {n_ok}/{n} = {100 * n_ok / max(n, 1):.0f} %; failures by reason: {failures}")
    print(
        f"planned among the wipes that pass the reachability test (wipe_trajopt.reference.reachable, the "
        f"planner's filter): {passed_ok}/{passed} = {100 * passed_ok / max(passed, 1):.0f} %"
    )
    if violations:
        print(f"largest constraint violation over successes: {max(violations):.2e} (tolerance 1e-3)")
        print(f"largest pad position error in the contact phase: {100 * max(contact):.2f} cm")
        print(f"collision-free in PyBullet replay: {sum(free)}/{len(free)}")
    if executed:
        track, f_away, hits = (
            np.array([e[0] for e in executed]),
            np.array([e[1] for e in executed]),
            [e[2] for e in executed],
        )
        print(
            f"executed by the controller in PyBullet: {len(executed)} plans; largest tracking error median "
            f"{100 * np.median(track):.1f} cm, max {100 * track.max():.1f} cm, over 2 cm in {np.sum(track > 0.02)}; "
            f"F/T reading away from contact max {f_away.max():.1f} N (over 25 N in {np.sum(f_away > 25)}); "
            f"without unwanted contact {sum(not h for h in hits)}/{len(hits)} {[sorted(h) for h in hits if h]}"
        )
        rms, landed, peak = (np.array([e[i] for e in executed]) for i in (3, 4, 5))
        print(
            f"  normal force at 10 N (measurements {1e3 * args.delay:.0f} ms late, a command every {args.hold} "
            f"physics steps): RMS error over the contact phase once ramped up median {np.median(rms):.2f} N, "
            f"max {rms.max():.2f} N, within 1.5 N in {np.sum(rms <= 1.5)}/{len(rms)}; from 0.5 s in median "
            f"{np.nanmedian(landed):.2f} N; contact force peak max {peak.max():.1f} N"
        )


if __name__ == "__main__":
    main()
