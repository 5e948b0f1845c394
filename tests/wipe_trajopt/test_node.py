"""The trajopt node in its own process: a good /trajopt/plan request, bad ones, its topic, SIGINT."""

from __future__ import annotations

import signal
import time

import numpy as np
import pytest
from geometry_msgs.msg import Pose, Quaternion, Vector3
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from wipe_msgs.msg import ObstacleArray, ObstacleBox, WipeAction
from wipe_msgs.srv import PlanTrajectory
from wipe_sim.robot import HOME_ARM_Q, JOINT_NAMES

CHAIRS = ((1.1, -0.85, np.pi / 2), (1.95, 0.1, np.pi))
GOOD = WipeAction(x=0.5, y=0.12, theta=np.pi / 2, length=0.3)


def chair_boxes() -> ObstacleArray:
    boxes = []
    for i, (x, y, yaw) in enumerate(CHAIRS):
        pose = Pose()
        pose.position.x, pose.position.y, pose.position.z = x, y, 0.455
        pose.orientation.z, pose.orientation.w = np.sin(yaw / 2), np.cos(yaw / 2)
        boxes.append(ObstacleBox(id=f"chair_{i}", pose=pose, size=Vector3(x=0.42, y=0.42, z=0.91)))
    return ObstacleArray(boxes=boxes)


def start_state(names=JOINT_NAMES) -> JointState:
    return JointState(name=list(names), position=[0.0, 0.0, 0.0, *map(float, HOME_ARM_Q)])


@pytest.fixture(scope="module")
def trajopt(start_node, client_node):
    proc = start_node("wipe_trajopt.node")
    with client_node("test_trajopt_client") as (node, executor):
        published: list[JointTrajectory] = []
        node.create_subscription(JointTrajectory, "/trajopt/trajectory", published.append, 10)
        client = node.create_client(PlanTrajectory, "/trajopt/plan")

        def call(**request) -> PlanTrajectory.Response:
            future = client.call_async(PlanTrajectory.Request(**request))
            executor.spin_until_future_complete(future, timeout_sec=60.0)
            assert future.done(), "no answer from /trajopt/plan"
            return future.result()

        deadline = time.monotonic() + 90.0
        while not client.wait_for_service(timeout_sec=0.5):
            assert proc.poll() is None, f"trajopt node died: {proc.communicate()[1]}"
            assert time.monotonic() < deadline, "trajopt node did not offer /trajopt/plan within 90 s"
        yield call, executor, published, proc
    if proc.poll() is None:
        proc.kill()
        proc.communicate()


def test_good_request_gives_a_whole_body_trajectory_and_publishes_it(trajopt):
    call, executor, published, _ = trajopt
    resp = call(wipe=GOOD, obstacles=chair_boxes(), start_state=start_state())
    assert resp.success, resp.message
    traj = resp.trajectory
    assert traj.joint_names == list(JOINT_NAMES)
    assert all(len(p.positions) == 10 and len(p.velocities) == 10 for p in traj.points)
    assert np.allclose(traj.points[0].positions, start_state().position)
    t = [p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in traj.points]
    assert np.all(np.diff(t) > 0) and 0 < resp.contact_start < resp.contact_end < t[-1]
    assert resp.contact_end - resp.contact_start == pytest.approx(GOOD.length / 0.15, abs=1e-6)
    assert resp.max_violation <= 1e-3 and resp.solve_time > 0
    end = time.monotonic() + 2.0
    while not published and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    assert published and len(published[-1].points) == len(traj.points)


@pytest.mark.parametrize(
    "request_, words",
    [
        (dict(wipe=WipeAction(x=float("nan"), y=0.5, theta=0.0, length=0.2)), "finite"),
        (dict(wipe=WipeAction(x=0.9, y=0.5, theta=0.0, length=0.5)), "off the"),
        (dict(wipe=GOOD, start_state=start_state([*JOINT_NAMES[:9], "elbow"])), "lacks joints"),
        (
            dict(wipe=GOOD, obstacles=ObstacleArray(boxes=[ObstacleBox(size=Vector3(x=0.4, y=-1.0, z=0.9))])),
            "non-positive",
        ),
        (
            dict(wipe=GOOD, obstacles=ObstacleArray(boxes=[ObstacleBox(size=Vector3(x=0.4, y=0.0, z=0.9))])),
            "boxes[0].size is non-positive",
        ),  # a zero size is refused before the 5 cm margin is added
        (
            dict(
                wipe=GOOD,
                obstacles=ObstacleArray(
                    boxes=[
                        ObstacleBox(
                            size=Vector3(x=0.4, y=0.4, z=0.9), pose=Pose(orientation=Quaternion(z=float("inf")))
                        )
                    ]
                ),
            ),
            "boxes[0].pose.orientation must be finite",
        ),
        (dict(wipe=GOOD, start_state=JointState(position=[0.0] * 10)), "0 names but 10 positions"),
        (
            dict(wipe=GOOD, start_state=JointState(name=list(JOINT_NAMES), position=[1e6] + [0.0] * 9)),
            "workspace_radius",
        ),
        (
            dict(wipe=GOOD, start_state=JointState(name=list(JOINT_NAMES), position=[0.0] * 4 + [3.0] + [0.0] * 5)),
            "outside the joint limits",
        ),
    ],
)
def test_bad_request_gets_a_clear_error_and_the_node_keeps_serving(trajopt, request_, words):
    call, _, _, proc = trajopt
    request_.setdefault("start_state", start_state())
    resp = call(**request_)
    assert not resp.success and words in resp.message, resp.message
    assert proc.poll() is None


def test_empty_state_without_joint_states_is_refused(trajopt):
    call, _, _, _ = trajopt
    resp = call(wipe=GOOD)
    assert not resp.success and "/joint_states" in resp.message


def test_sigint_stops_the_node_without_a_traceback(trajopt):
    _, _, _, proc = trajopt
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=20)
    assert proc.returncode == 0 and "Traceback" not in stderr, stderr


def test_perceived_obstacles_grow_by_the_margin_and_the_perceived_table_is_left_out():
    from wipe_trajopt.node import boxes_of

    msg = ObstacleArray(
        boxes=[
            ObstacleBox(id="table", size=Vector3(x=1.0, y=1.0, z=0.75)),
            ObstacleBox(id="chair_0", size=Vector3(x=0.42, y=0.42, z=0.91)),
        ]
    )
    msg.boxes[0].pose.orientation.w = msg.boxes[1].pose.orientation.w = 1.0
    msg.boxes[0].pose.position.y = 0.26  # a LiDAR fit of the table, off by 26 cm
    ((_, chair, _),) = boxes_of(msg, 0.05)  # the planner uses the known table_pose instead
    assert chair == pytest.approx((0.52, 0.52, 0.91))
