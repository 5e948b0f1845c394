"""Speed of the particle model (paper eq. 1): batched wipes per second and the time of one wipe.

    python benchmarks/bench_sde.py [--tables 1000] [--particles 1000] [--workers 1 2]

Targets (issue 3): >= 50,000 wipes/s batched on 2 cores with 10^3 particles per table, and one
wipe <= 0.2 ms. Initial states are the training Gaussians (Fig. 6); three kinds of wipes:

- ``random``: uniform over the action space A (what SAC explores with; many wipes run off the
  table and touch few particles);
- ``centre``: the centre baseline's wipes (edge to centre through the dirt, eight directions);
- ``greedy``: the greedy heuristic's wipes, planned from each table's mask (they run through the
  dirt, so most of the 10^3 particles are in the swept strip: the hardest case).

The cost is proportional to the particle-steps spent inside the wiper (each draws two N(0, 1)
numbers, about half the kernel's time), so crumbs (pushed along for the rest of the wipe) cost more
than spills (absorbed after ~5 steps).

Wall time is what the targets mean, but on a shared machine it also counts other processes: each
line also gives the figure from this process's CPU time (``per CPU-s``: wipes per CPU-second,
which on idle cores is the wall rate of one thread), the rate it would reach on ``workers`` free
cores (``on N free cores``: the main thread's own CPU time, the part that does not run in
parallel, plus the rest of the CPU time shared out over the threads), and how many CPUs the other
processes kept busy meanwhile (from /proc/stat). The numba kernel is compiled on first use (or
loaded from __pycache__); that time is printed first.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from wipe_sim import sde
from wipe_sim.baselines import CenterBaseline, GreedyBaseline
from wipe_sim.env import action_bounds, observe
from wipe_sim.scenes import sample_scenes
from wipe_sim.sde import SDEParams, simulate_wipe_batch, simulate_wipe_reference


def workloads(positions: np.ndarray, params: SDEParams, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """(B, 4) actions of each kind for the given tables."""
    low, high = action_bounds(params)
    centre = CenterBaseline(params)
    centre_actions = []
    for _ in range(len(positions)):
        centre.i = int(rng.integers(8))
        centre_actions.append(centre.act(None))
    masks = observe(positions, np.zeros(positions.shape[:2], bool), params)
    greedy = GreedyBaseline(params)
    return {
        "random": rng.uniform(low, high, (len(positions), 4)),
        "centre": np.array(centre_actions),
        "greedy": np.array([greedy.act(m) for m in masks]),
    }


def busy_jiffies() -> tuple[int, int]:
    """(busy, total) CPU jiffies of the whole machine since boot (Linux /proc/stat)."""
    with open("/proc/stat") as f:
        values = [int(v) for v in f.readline().split()[1:]]
    idle = values[3] + values[4]  # idle + iowait
    return sum(values) - idle, sum(values)


def timed(fn, reps: int, workers: int = 1) -> tuple[float, float, float, float]:
    """Best of ``reps`` calls: wall seconds, CPU seconds (all threads), the seconds the call would
    take on ``workers`` free cores, and the CPUs other processes used meanwhile.

    With several workers the tables are simulated in pool threads, so the main thread's own CPU
    time is the serial part: on free cores a call takes that plus the rest divided by ``workers``
    (the threads share the chunks of tables evenly).
    """
    wall = cpu = free = np.inf
    b0, t0 = busy_jiffies()
    w_all = c_all = 0.0
    for _ in range(reps):
        w0, c0, m0 = time.perf_counter(), time.process_time(), time.thread_time()
        fn()
        w, c, m = time.perf_counter() - w0, time.process_time() - c0, time.thread_time() - m0
        serial = c if workers == 1 else m
        wall, cpu, free = min(wall, w), min(cpu, c), min(free, serial + (c - serial) / workers)
        w_all, c_all = w_all + w, c_all + c
    b1, t1 = busy_jiffies()
    machine = (b1 - b0) / max(t1 - t0, 1) * os.cpu_count()  # CPUs busy, on average
    return wall, cpu, free, max(machine - c_all / w_all, 0.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tables", type=int, default=1000, help="tables per batched call (B)")
    parser.add_argument("--particles", type=int, default=1000, help="particles per table (n)")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="threads to try")
    parser.add_argument("--reps", type=int, default=5)
    parser.add_argument("--single", type=int, default=300, help="one-table calls to time")
    args = parser.parse_args()

    rng = np.random.default_rng(0)
    print(
        f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs; B = {args.tables} tables, "
        f"n = {args.particles} particles each"
    )
    t0 = time.perf_counter()
    simulate_wipe_batch(np.zeros((1, 1, 2)), np.zeros((1, 1), bool), np.zeros((1, 4)), SDEParams(), rng)
    first = time.perf_counter() - t0
    import numba  # noqa: E402 (imported by the first call)

    t0 = time.perf_counter()
    numba.njit(nogil=True)(sde._wipe_tables).compile(sde._kernel().signatures[0])
    print(
        "first call (imports numba, "
        f"{'loads the kernel from __pycache__' if sde._kernel().stats.cache_hits else 'compiles'}): "
        f"{first:.2f} s; compiling the kernel from scratch: {time.perf_counter() - t0:.2f} s"
    )
    for task in ("crumbs", "spills"):
        params = SDEParams.for_task(task)
        pos = sample_scenes("gaussian", rng, args.tables, args.particles, params)
        ab = np.zeros(pos.shape[:2], bool)
        for kind, actions in workloads(pos, params, rng).items():
            for workers in args.workers:
                wall, cpu, free, others = timed(
                    lambda: simulate_wipe_batch(pos, ab, actions, params, rng, workers=workers), args.reps, workers
                )
                print(
                    f"{task:6s} {kind:6s} batched, {workers} thread(s): {args.tables / wall:8.0f} wipes/s "
                    f"({args.tables / cpu:8.0f} per CPU-s; on {workers} free core(s) {args.tables / free:8.0f}; "
                    f"others busy on {others:.1f} CPUs)"
                )
            k = min(args.single, args.tables)
            wall, cpu, _, others = timed(
                lambda: [
                    simulate_wipe_batch(pos[i : i + 1], ab[i : i + 1], actions[i : i + 1], params, rng)
                    for i in range(k)
                ],
                1,
            )
            print(
                f"{task:6s} {kind:6s} one wipe: {wall / k * 1e3:.3f} ms (CPU {cpu / k * 1e3:.3f} ms; "
                f"others busy on {others:.1f} CPUs)"
            )
        wall, _, _, _ = timed(
            lambda: [simulate_wipe_reference(pos[i], ab[i], actions[i], params, rng) for i in range(20)], 1
        )
        print(f"{task:6s} step-by-step reference (greedy wipes): {wall / 20 * 1e3:.2f} ms per wipe")


if __name__ == "__main__":
    main()
