"""The trajopt node in its own process: a good /trajopt/plan request, bad ones, stale or absent
inputs, its topic, SIGINT."""

from __future__ import annotations

import re
import signal
import time

import numpy as np
import pytest
from geometry_msgs.msg import Pose, Quaternion, Vector3
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from trajopt_client import GOOD, chair_boxes, running, start_state

from wipe_msgs.msg import ObstacleArray, ObstacleBox, WipeAction
from wipe_sim.robot import JOINT_NAMES


@pytest.fixture(scope="module")
def trajopt(start_node, client_node):
    with running(start_node, client_node) as t:
        yield t


def test_good_request_gives_a_whole_body_trajectory_and_publishes_it(trajopt):
    resp = trajopt.call(wipe=GOOD, obstacles=chair_boxes(), start_state=start_state())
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
    while not (trajopt.published and trajopt.paths) and time.monotonic() < end:
        trajopt.executor.spin_once(timeout_sec=0.05)
    assert trajopt.published and len(trajopt.published[-1].points) == len(traj.points)
    path = trajopt.paths[-1]  # the pad's poses: down on the table top (z 0.75 m) while wiping
    assert path.header.frame_id == "world" and len(path.poses) == len(traj.points)
    z = np.array([p.pose.position.z for p in path.poses])
    assert z.min() == pytest.approx(0.75, abs=0.01) and z.max() > 0.78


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
            "outside the URDF limits",
        ),
        (dict(wipe=GOOD, start_state=start_state(["", *JOINT_NAMES[1:]])), "start_state.name is empty at [0]"),
        (
            dict(wipe=GOOD, obstacles=ObstacleArray(header=Header(frame_id="base_link"), boxes=chair_boxes().boxes)),
            "obstacles.header.frame_id must be one of",
        ),
    ],
)
def test_bad_request_gets_a_clear_error_and_the_node_keeps_serving(trajopt, request_, words):
    request_.setdefault("start_state", start_state())
    resp = trajopt.call(**request_)
    assert not resp.success and words in resp.message, resp.message
    assert trajopt.proc.poll() is None


def test_empty_state_without_joint_states_is_refused(trajopt):
    resp = trajopt.call(wipe=GOOD, obstacles=chair_boxes())
    assert not resp.success and "no /joint_states has arrived" in resp.message, resp.message


def test_empty_obstacles_before_any_perceived_are_refused(trajopt):
    """Before, the plan went against the table alone."""
    resp = trajopt.call(wipe=GOOD, start_state=start_state())
    assert not resp.success and "no /perception/obstacles has arrived (require_obstacles)" in resp.message, resp.message


def test_after_a_bad_request_the_node_still_plans_a_good_one(trajopt):
    bad = start_state()
    bad.velocity = [0.0] * 3  # 10 names: before, the positions were read and the mismatch let pass
    resp = trajopt.call(wipe=GOOD, obstacles=chair_boxes(), start_state=bad)
    assert not resp.success and "start_state.velocity has 3 entries for 10 names" in resp.message, resp.message
    resp = trajopt.call(wipe=GOOD, obstacles=chair_boxes(), start_state=start_state())
    assert resp.success, resp.message


def test_stale_joint_states_are_refused_with_their_age_and_fresh_ones_are_used(trajopt):
    age = [5.0]
    pub = trajopt.node.create_publisher(JointState, "/joint_states", 10)

    def publish():
        msg = start_state()
        msg.header.stamp = trajopt.stamp(-age[0])
        pub.publish(msg)

    timer = trajopt.node.create_timer(0.05, publish)
    trajopt.spin(1.0)
    resp = trajopt.call(wipe=GOOD, obstacles=chair_boxes())
    stale = re.search(r"/joint_states \(max_state_age\) is stale: ([0-9.]+) s old", resp.message)
    # the age is the newest state's at the call: 5 s plus delivery lag (CI once: 5.35 s)
    assert not resp.success and stale and 5.0 <= float(stale.group(1)) < 7.0, resp.message
    age[0] = 0.0
    for _ in range(20):  # a loaded machine may deliver the fresh states late (CI once: > 2.5 s)
        trajopt.spin(0.5)
        resp = trajopt.call(wipe=GOOD, obstacles=chair_boxes())
        if "stale" not in resp.message:
            break
    assert resp.success, resp.message
    trajopt.node.destroy_timer(timer)
    trajopt.node.destroy_publisher(pub)


def test_stale_perceived_obstacles_are_refused_with_their_age_and_fresh_ones_are_used(trajopt):
    pub = trajopt.node.create_publisher(ObstacleArray, "/perception/obstacles", 10)
    for age in (10.0, 0.0):
        end = time.monotonic() + 1.0
        while time.monotonic() < end:  # until the node has it (discovery)
            msg = chair_boxes()
            msg.header = Header(stamp=trajopt.stamp(-age), frame_id="world")
            pub.publish(msg)
            trajopt.spin(0.1)
        resp = trajopt.call(wipe=GOOD, start_state=start_state())
        for _ in range(20 if not age else 0):  # a loaded machine may answer the fresh one late: again
            if "stale" not in resp.message:
                break
            msg.header.stamp = trajopt.stamp()
            pub.publish(msg)
            trajopt.spin(0.2)
            resp = trajopt.call(wipe=GOOD, start_state=start_state())
        if age:
            assert not resp.success and "/perception/obstacles (max_obstacle_age) is stale: 1" in resp.message
        else:
            assert resp.success, resp.message
    trajopt.node.destroy_publisher(pub)


def test_sigint_stops_the_node_without_a_traceback(trajopt):
    trajopt.proc.send_signal(signal.SIGINT)
    _, stderr = trajopt.proc.communicate(timeout=20)
    assert trajopt.proc.returncode == 0 and "Traceback" not in stderr, stderr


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
