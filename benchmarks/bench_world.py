"""Speed figures of the PyBullet world (wipe_sim.world), printed as a table.

    python benchmarks/bench_world.py [--seconds 10] [--repeats 20]

- camera frame: one RGB-D render (TinyRenderer) at the node's default 320x240 and at 160x120;
- LiDAR sweep: one rayTestBatch of the default 8 x 225 rays;
- physics step with the full dirt load (300 crumbs / 250 spill particles): resting, and while the
  pad sweeps through a dense patch (the particles awake);
- real-time factor reached by the sim node's loop (physics at 240 Hz, joint states / wrench at
  120 Hz, 160x120 camera and LiDAR at 5 Hz, dirt truth at 2 Hz) without ROS publishing;
- the pad's effective contact stiffness (normal force per millimetre pressed into the table);
- with ``--node``: the real sim process (``python -m wipe_sim.node``, all publishers on): the
  real-time factor it reaches when asked for as fast as possible, and at real_time_factor 1 the
  longest wall-clock gap between two /joint_states messages (the controller's watchdog allows 0.2 s).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from wipe_sim import robot
from wipe_sim.world import CameraParams, Scene, World

BASE_AT_TABLE = (0.15, 0.0, 0.0)
NODE_CAMERA = CameraParams(width=160, height=120)  # the sim node's default


def timed(fn, repeats: int) -> float:
    """Median wall time of ``fn()`` in milliseconds."""
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1e3 * float(np.median(times))


def node_loop_rtf(world: World, seconds: float) -> float:
    """Simulated seconds per wall second of the node's schedule (no ROS)."""
    rates = {"state": 120.0, "camera": 5.0, "lidar": 5.0, "truth": 2.0}
    outputs = {
        "state": lambda: (world.joint_state(), world.base_pose(), world.wrench()),
        "camera": world.camera,
        "lidar": world.lidar,
        "truth": world.dirt_mask,
    }
    due = dict.fromkeys(rates, 0.0)
    t0, wall = world.time, time.perf_counter()
    while world.time - t0 < seconds:
        world.step()
        for k, rate in rates.items():
            if world.time >= due[k]:
                due[k] += 1.0 / rate
                outputs[k]()
    return (world.time - t0) / (time.perf_counter() - wall)


def node_figures(seconds: float) -> list[tuple[str, float, str]]:
    """Run the sim node twice (as fast as possible, then real time) and watch /clock and /joint_states."""
    import subprocess
    import sys

    import rclpy
    from rclpy.qos import qos_profile_sensor_data
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import CameraInfo, Image, JointState, PointCloud2

    from wipe_ros import rosenv

    rosenv.configure(rosenv.pick_domain_id())
    rows = []
    for rtf in (0.0, 1.0):
        proc = subprocess.Popen(
            [sys.executable, "-m", "wipe_sim.node", "--ros-args", "-p", f"real_time_factor:={rtf}"],
            env=rosenv.child_env(),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        rclpy.init()
        node = rclpy.create_node("bench_world_probe")
        clock, arrivals = [], []
        node.create_subscription(
            Clock, "/clock", lambda m: clock.append((time.perf_counter(), m.clock.sec + 1e-9 * m.clock.nanosec)), 10
        )
        node.create_subscription(JointState, "/joint_states", lambda m: arrivals.append(time.perf_counter()), 10)
        frames = []  # subscribe to every render: the node skips unwatched ones
        for topic, kind in (
            ("/camera/color/image_raw", Image),
            ("/camera/depth/image_raw", Image),
            ("/camera/camera_info", CameraInfo),
            ("/lidar/points", PointCloud2),
            ("/sim/dirt_truth", Image),
        ):
            node.create_subscription(kind, topic, lambda m: frames.append(m), qos_profile_sensor_data)
        while not clock:
            rclpy.spin_once(node, timeout_sec=0.1)
        end = time.perf_counter() + seconds
        while time.perf_counter() < end:
            rclpy.spin_once(node, timeout_sec=0.1)
            frames.clear()
        proc.terminate()
        proc.wait(timeout=10)
        node.destroy_node()
        rclpy.shutdown()
        (w0, s0), (w1, s1) = clock[0], clock[-1]
        label = "as fast as possible" if rtf <= 0 else "asked for 1.0"
        rows.append((f"sim node real-time factor ({label})", (s1 - s0) / (w1 - w0), "x"))
        if rtf > 0:
            rows.append(("sim node longest /joint_states gap (wall)", 1e3 * float(np.max(np.diff(arrivals))), "ms"))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated seconds for the real-time factor")
    ap.add_argument("--repeats", type=int, default=20, help="repetitions of each timed call")
    ap.add_argument("--node", action="store_true", help="also run the sim node process and measure it")
    args = ap.parse_args()
    rows = []
    for width, height in ((320, 240), (160, 120)):
        w = World(Scene(task="crumbs", seed=0), camera=CameraParams(width=width, height=height))
        rows.append((f"camera frame {width}x{height} (RGB + depth)", timed(w.camera, args.repeats), "ms"))
        if width == 320:
            rays = len(w._lidar_dirs)
            rows.append((f"LiDAR sweep ({rays} rays, {len(w.lidar()[0])} hits)", timed(w.lidar, args.repeats), "ms"))
        w.close()
    for task in ("crumbs", "spills"):
        w = World(Scene(task=task, seed=0, base_start=BASE_AT_TABLE), camera=NODE_CAMERA)
        n = len(w.dirt)
        rows.append((f"physics step, {n} {task} resting", timed(w.step, 10 * args.repeats), "ms"))
        # A dense patch right in the pad's path (table frame x 0.20-0.30, a 30 cm swath).
        g = np.stack(np.meshgrid(np.arange(0.22, 0.32, 0.012), np.arange(0.36, 0.64, 0.012)), -1).reshape(-1, 2)
        w.reset(
            Scene(
                task=task,
                seed=0,
                base_start=BASE_AT_TABLE,
                particles=np.r_[g, w.dirt_table_frame()[0][: n - len(g), :2]],
            )
        )
        w.sweep_pad((0.75, 0.0), (0.76, 0.0))  # reach the start first (not timed)
        steps0, wall = w.time, time.perf_counter()
        w.sweep_pad((0.78, 0.0), (1.08, 0.0), depth=0.003)
        per_step = (time.perf_counter() - wall) / ((w.time - steps0) * w.physics.hz)
        rows.append((f"physics step, {len(w.dirt)} {task}, pad sweeping {len(g)} of them", 1e3 * per_step, "ms"))
        w.reset(Scene(task=task, seed=0))
        rows.append(
            (
                f"real-time factor, node schedule (camera 160x120), {len(w.dirt)} {task}",
                node_loop_rtf(w, args.seconds),
                "x",
            )
        )
        w.close()
    w = World(Scene(particles=np.zeros((0, 2)), base_start=BASE_AT_TABLE))
    forces = []
    for depth in (0.002, 0.004):
        q, _ = robot.solve_arm_ik(BASE_AT_TABLE, robot.wiper_down_pose(0.85, 0.0, w.scene.table_pose[2] - depth, 0.0))
        w.set_arm_targets(q)
        w.step(480)
        forces.append(w.wrench()[2])
    rows.append(("pad contact stiffness (F/T force.z per depth)", (forces[1] - forces[0]) / 2.0, "N/mm"))
    rows.append(("pad force at 3.3 mm (interpolated)", float(np.interp(3.3, (2, 4), forces)), "N"))
    w.close()
    if args.node:
        rows += node_figures(args.seconds)
    width = max(len(r[0]) for r in rows)
    for name, value, unit in rows:
        print(f"{name:<{width}}  {value:9.3f} {unit}")


if __name__ == "__main__":
    main()
