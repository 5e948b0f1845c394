"""The planner node in its own process: good and bad /planner/plan_wipe requests, its topics,
and a clean exit on SIGINT."""

from __future__ import annotations

import math
import signal
import time

import numpy as np
import pytest
import torch
from geometry_msgs.msg import Pose, Quaternion, Vector3
from sensor_msgs.msg import Image
from visualization_msgs.msg import MarkerArray

from wipe_msgs.msg import ObstacleArray, ObstacleBox, WipeAction
from wipe_msgs.srv import PlanWipe
from wipe_planner.bin_push import BinParams, next_push
from wipe_planner.policy import cut_at_edge, read_policy, save_policy, swept_outline
from wipe_planner.sac import Actor, Encoder
from wipe_planner.selection import SelectionParams
from wipe_sim.env import inflate
from wipe_sim.robot import urdf_path
from wipe_trajopt.planner import Planner as TrajoptPlanner
from wipe_trajopt.planner import obstacle_boxes
from wipe_trajopt.reference import reachable

LOW, HIGH = [0.0, 0.0, 0.0, 0.0], [1.0, 1.0, 2 * math.pi, 1.0]


def random_policy(path, seed: int):
    """An untrained (but deterministic) policy of the shipped format."""
    torch.manual_seed(seed)
    meta = {
        "task": path.stem,
        "low": LOW,
        "high": HIGH,
        "latent_dim": 16,
        "encoder_channels": 8,
        "hidden_dim": 32,
        "theta_margin": math.pi / 2,
    }
    save_policy(path, Encoder(16, 8), Actor(16, 32, LOW, HIGH, math.pi / 2), meta)


def image(data: bytes, height=64, width=64, encoding="mono8") -> Image:
    return Image(height=height, width=width, encoding=encoding, step=width, data=data)


def blob_mask() -> np.ndarray:
    mask = np.zeros((64, 64), np.uint8)
    mask[10:14, 40:47] = 255
    return mask


@pytest.fixture(scope="module")
def planner(tmp_path_factory, start_node, client_node):
    """(call, topics, process, policy_dir): the node running on two random policies."""
    policy_dir = tmp_path_factory.mktemp("policies")
    for seed, task in enumerate(("crumbs", "spills")):
        random_policy(policy_dir / task, seed)
    proc = start_node("wipe_planner.node", policy_dir=policy_dir)
    with client_node("test_planner_client") as (node, executor):
        topics = {"wipe": [], "markers": []}
        node.create_subscription(WipeAction, "/planner/wipe", topics["wipe"].append, 10)
        node.create_subscription(MarkerArray, "/planner/markers", topics["markers"].append, 10)
        client = node.create_client(PlanWipe, "/planner/plan_wipe")

        def call(mask_msg: Image, task: str, avoid=()) -> PlanWipe.Response:
            future = client.call_async(PlanWipe.Request(mask=mask_msg, task=task, avoid=list(avoid)))
            executor.spin_until_future_complete(future, timeout_sec=20.0)
            assert future.done(), "no answer from /planner/plan_wipe"
            return future.result()

        def spin_for(seconds: float) -> None:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=0.05)

        deadline = time.monotonic() + 60.0
        while not client.wait_for_service(timeout_sec=0.5):
            assert proc.poll() is None, f"planner node died: {proc.communicate()[1]}"
            assert time.monotonic() < deadline, "planner node did not offer /planner/plan_wipe within 60 s"
        spin_for(0.5)  # let the topic subscriptions match
        yield call, spin_for, topics, proc, policy_dir
    if proc.poll() is None:
        proc.kill()
        proc.communicate()


def test_good_request_is_the_selection_on_the_inflated_mask_and_is_published(planner):
    call, spin_for, topics, _, policy_dir = planner
    mask = blob_mask()
    resp = call(image(mask.tobytes()), "crumbs")
    assert resp.success, resp.message
    deployed = read_policy(policy_dir / "crumbs", selection=SelectionParams())  # the node's defaults
    table_pose, table_size = (0.6, -0.5, 0.75, 0.0), (1.0, 1.0)
    geometry = TrajoptPlanner(urdf_path()).geo

    def reaches(wipe):  # cut at the edge, 5 cm at least; no obstacles perceived: the table alone
        wipe = cut_at_edge(wipe, table_size)
        return wipe[3] >= 0.05 and reachable(
            wipe, table_pose, table_size, obstacle_boxes([], table_pose, table_size), geometry
        )

    expected = cut_at_edge(deployed.act(inflate(mask, 2), evidence=mask, feasible=reaches), (1.0, 1.0))
    got = (resp.wipe.x, resp.wipe.y, resp.wipe.theta, resp.wipe.length)
    assert np.allclose(got, expected, atol=1e-5) and reaches(got)
    assert not np.allclose(got, read_policy(policy_dir / "crumbs").act(mask), atol=1e-5)  # inflation matters
    spills = call(image(mask.tobytes()), "spills")
    assert spills.success and not np.isclose(spills.wipe.x, resp.wipe.x)  # one policy per task
    spin_for(1.0)
    assert any(np.isclose(w.x, resp.wipe.x) and np.isclose(w.length, resp.wipe.length) for w in topics["wipe"])
    markers = topics["markers"][-1].markers
    assert {m.header.frame_id for m in markers} == {"table"} and len(markers) == 2
    start, end = markers[0].points
    assert np.isclose(start.x, spills.wipe.x) and np.isclose(start.y, spills.wipe.y)
    assert np.isclose(math.hypot(end.x - start.x, end.y - start.y), spills.wipe.length, atol=1e-6)


def test_a_wipe_to_avoid_is_not_proposed_again(planner):
    call, _, _, _, _ = planner
    mask = blob_mask()
    first = call(image(mask.tobytes()), "spills").wipe
    resp = call(image(mask.tobytes()), "spills", avoid=[first])
    assert resp.success, resp.message
    w = resp.wipe
    turn = abs((w.theta - first.theta + math.pi) % (2 * math.pi) - math.pi)
    assert math.hypot(w.x - first.x, w.y - first.y) > 0.05 or turn > math.radians(15)


def test_a_bad_wipe_to_avoid_is_refused_naming_it(planner):
    call, _, _, proc, _ = planner
    bad = [WipeAction(x=0.5, y=0.5, theta=0.0, length=0.3), WipeAction(x=float("nan"), y=0.5, theta=0.0, length=0.3)]
    resp = call(image(blob_mask().tobytes()), "spills", avoid=bad)
    assert not resp.success and "avoid[1] must be finite" in resp.message, resp.message
    resp = call(image(blob_mask().tobytes()), "spills", avoid=bad[:1] * 1001)
    assert not resp.success and "at most 1000" in resp.message, resp.message
    assert proc.poll() is None and call(image(blob_mask().tobytes()), "spills", avoid=bad[:1]).success


def test_dirt_on_the_edge_gets_a_wipe_longer_than_min_length(planner):
    call, _, _, _, _ = planner
    for rows, cols in ((slice(0, 3), slice(30, 36)), (slice(60, 64), slice(60, 64))):  # an edge strip, a corner
        mask = np.zeros((64, 64), np.uint8)
        mask[rows, cols] = 255
        resp = call(image(mask.tobytes()), "spills")
        assert resp.success, resp.message
        assert resp.wipe.length >= 0.05


def test_task_bin_is_the_next_reachable_push_of_the_pile(planner):
    call, _, _, _, _ = planner
    mask = np.zeros((64, 64), np.uint8)
    mask[29:35, 29:35] = 255  # gathered at the centre, not in front of the bin's opening
    table_pose, table_size = (0.6, -0.5, 0.75, 0.0), (1.0, 1.0)
    geometry = TrajoptPlanner(urdf_path()).geo

    def reaches(wipe):  # no obstacles perceived: the table alone
        return reachable(wipe, table_pose, table_size, obstacle_boxes([], table_pose, table_size), geometry)

    resp = call(image(mask.tobytes()), "bin")
    expected, kind = next_push(mask, table_size, BinParams(lead=0.025), reach=reaches)
    assert resp.success and resp.message.startswith(f"bin ({kind})"), resp.message
    got = (resp.wipe.x, resp.wipe.y, resp.wipe.theta, resp.wipe.length)
    assert np.allclose(got, expected, atol=1e-5) and reaches(got)


@pytest.mark.parametrize(
    "mask_msg, task, words",
    [
        (image(blob_mask().tobytes(), encoding="rgb8"), "crumbs", "mono8"),
        (image(bytes(32 * 32), height=32, width=32), "crumbs", "64x64"),
        (image(b""), "spills", "4096 bytes"),
        (
            Image(height=64, width=64, encoding="mono8", step=65, data=blob_mask().tobytes()),
            "crumbs",
            "step must be 64",
        ),
        (Image(height=64, width=64, encoding="mono8", step=0, data=blob_mask().tobytes()), "crumbs", "step must be 64"),
        (image(blob_mask().tobytes()[:4000]), "spills", "4096 bytes"),
        (image(blob_mask().tobytes()), "mop", "unknown task"),
        (image(blob_mask().tobytes()), "", "unknown task"),
        (image(bytes(4096)), "spills", "no dirty pixel"),
    ],
)
def test_bad_request_gets_a_clear_error_and_the_node_keeps_serving(planner, mask_msg, task, words):
    call, _, _, proc, _ = planner
    resp = call(mask_msg, task)
    assert not resp.success and words in resp.message, resp.message
    assert proc.poll() is None
    assert call(image(blob_mask().tobytes()), "crumbs").success


def test_swept_outline_covers_the_wipe():
    outline = swept_outline((0.2, 0.3, math.pi / 2, 0.4), along=0.05, across=0.30)
    assert outline.shape == (5, 2) and np.allclose(outline[0], outline[-1])
    assert np.allclose(outline[:, 0].min(), 0.05) and np.allclose(outline[:, 0].max(), 0.35)
    assert np.allclose(outline[:, 1].min(), 0.275) and np.allclose(outline[:, 1].max(), 0.725)


def test_a_bad_obstacle_message_is_dropped_and_the_planner_still_plans(planner, client_node):
    """A perceived box of zero width (as perception once sent) must not fail every later request."""
    call, spin_for, _, proc, _ = planner
    bad = ObstacleArray(
        boxes=[ObstacleBox(id="obstacle_0", pose=Pose(orientation=Quaternion(w=1.0)), size=Vector3(x=0.3, z=0.6))]
    )
    with client_node("test_bad_obstacles") as (node, executor):
        pub = node.create_publisher(ObstacleArray, "/perception/obstacles", 10)
        end = time.monotonic() + 1.5
        while time.monotonic() < end:
            pub.publish(bad)
            executor.spin_once(timeout_sec=0.05)
    spin_for(0.3)
    resp = call(image(blob_mask().tobytes()), "spills")
    assert resp.success, resp.message
    assert proc.poll() is None


def test_sigint_stops_the_node_without_a_traceback(planner):
    _, _, _, proc, _ = planner
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=20)
    assert proc.returncode == 0 and "Traceback" not in stderr, stderr
