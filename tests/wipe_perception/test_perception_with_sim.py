"""End to end with the simulator: wipe_sim.node and wipe_perception.node as processes, sim time.

The perceived mask on /perception/dirt_mask against /sim/dirt_truth (same 2 px inflation), and the
boxes on /perception/obstacles against the scene's table and chairs: the topic contract, the
sensor mounts and the clock work together, not only the pure functions.
"""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from sensor_msgs.msg import Image  # noqa: E402

from wipe_msgs.msg import ObstacleArray  # noqa: E402
from wipe_perception import dirt_mask as dm  # noqa: E402
from wipe_perception.node import image_to_array  # noqa: E402
from wipe_ros import rosenv  # noqa: E402
from wipe_sim.world import Scene, World  # noqa: E402

SEED, TASK = 1, "spills"  # (seed 3 is the occluded-chair case of benchmarks/bench_perception.py)


@pytest.fixture(scope="module")
def graph():
    procs = [
        subprocess.Popen(
            [sys.executable, "-m", module, "--ros-args", *args],
            env=rosenv.child_env(),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        for module, args in [
            ("wipe_sim.node", ["-p", f"task:={TASK}", "-p", f"seed:={SEED}"]),
            ("wipe_perception.node", []),
        ]
    ]
    rclpy.init()
    node = rclpy.create_node("perception_sim_test")
    got: dict[str, object] = {}
    for topic, kind in [
        ("/perception/dirt_mask", Image),
        ("/sim/dirt_truth", Image),
        ("/perception/obstacles", ObstacleArray),
    ]:
        node.create_subscription(kind, topic, lambda m, t=topic: got.__setitem__(t, m), 1)
    end = time.monotonic() + 60
    while len(got) < 3 and time.monotonic() < end and all(p.poll() is None for p in procs):
        rclpy.spin_once(node, timeout_sec=0.1)
    yield got, procs
    node.destroy_node()
    rclpy.shutdown()
    for p in procs:
        p.terminate()
    outs = [p.communicate(timeout=20)[0] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs


def test_mask_from_the_running_sim_matches_its_truth(graph):
    got, procs = graph
    assert "/perception/dirt_mask" in got and "/sim/dirt_truth" in got, "no mask or truth within 60 s"
    mask, truth = image_to_array(got["/perception/dirt_mask"]), image_to_array(got["/sim/dirt_truth"])
    assert truth.any() and got["/perception/dirt_mask"].header.frame_id == "table"
    assert dm.iou(mask, truth) >= 0.7  # the detected dirt (the node publishes it uninflated)
    assert dm.iou(dm.inflate(mask, 2), dm.inflate(truth, 2)) >= 0.9  # as the policy sees it


def test_obstacles_from_the_running_sim(graph):
    got, _ = graph
    msg = got.get("/perception/obstacles")
    assert msg is not None and msg.header.frame_id == "world"
    world = World(Scene(task=TASK, seed=SEED))  # the same scene, for its true boxes
    truth = world.obstacle_boxes()
    world.close()
    ids = [b.id for b in msg.boxes]
    chairs = [i for i in ids if i.startswith("chair") and not i.endswith("_backrest")]
    assert ids.count("table") == 1 and len(chairs) == 2
    for box in msg.boxes:  # a backrest seen: on the chair's back, 4 cm thick at its far edge
        if box.id.endswith("_backrest"):
            backs = [c[:2] - 0.19 * np.array([np.cos(y), np.sin(y)]) for n, c, _, y in truth if n.startswith("chair")]
            assert min(np.hypot(*(b - (box.pose.position.x, box.pose.position.y))) for b in backs) <= 0.05, box.id
    for name, center, _, _ in truth:
        if name == "table" or name.startswith("chair"):
            nearest = min(np.hypot(b.pose.position.x - center[0], b.pose.position.y - center[1]) for b in msg.boxes)
            assert nearest <= 0.05, name
