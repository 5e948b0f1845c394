"""The frames of /tf and /tf_static (wipe_sim.frames): one tree over every URDF link and the world
frames, placing each link where PyBullet and Pinocchio do."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pybullet as p
import pytest

from wipe_sim import frames, robot
from wipe_sim.world import TABLE_POSE, T_world_table

TREE = frames.FrameTree.from_file()


def random_states(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lo, hi = robot.Q_LOWER.copy(), robot.Q_UPPER.copy()
    lo[:3], hi[:3] = (-3.0, -3.0, -np.pi), (3.0, 3.0, np.pi)
    return rng.uniform(lo, hi, size=(n, 10))


def rotation_angle(R: np.ndarray) -> float:
    """The angle (rad) of a rotation matrix (robust near 0)."""
    return float(np.linalg.norm(pin.log3(R)))


@pytest.fixture(scope="module")
def bullet():
    cid = p.connect(p.DIRECT)
    body = p.loadURDF(robot.urdf_path(), useFixedBase=True, physicsClientId=cid)
    info = [p.getJointInfo(body, j, physicsClientId=cid) for j in range(p.getNumJoints(body, physicsClientId=cid))]
    yield cid, body, {i[1].decode(): i[0] for i in info}, {i[12].decode(): i[0] for i in info}
    p.disconnect(cid)


def test_the_tree_has_every_urdf_link_and_the_world_frames_each_with_one_parent():
    edges = TREE.edges(np.zeros(10), TABLE_POSE)
    children = [child for _, child, _, _ in edges]
    assert len(children) == len(set(children))  # one parent each: a tree
    assert set(children) == set(TREE.frames) - {"world"}
    assert {"world", "table", "odom", "base_link", "camera", "camera_optical_frame", "lidar_link", "wiper"} <= set(
        TREE.frames
    )
    parents = {child: parent for parent, child, _, _ in edges}
    assert parents["base_link"] == "odom" and parents["odom"] == "world" and parents["table"] == "world"
    for frame in TREE.frames:  # every frame reaches the world
        while frame != "world":
            frame = parents[frame]
    moving = {child for _, child in TREE.moving_edges}
    assert moving == {"base_x_link", "base_y_link", "base_link", *(f"arm_link_{i}" for i in range(1, 8))}


def test_every_link_is_where_pybullet_puts_it_for_random_joint_states(bullet):
    """< 1e-6 m and rad for every link of the URDF, 30 random states (base anywhere in ±3 m, any yaw)."""
    cid, body, joints, links = bullet
    worst_t = worst_r = 0.0
    for q in random_states(30, seed=1):
        for name, value in zip(robot.JOINT_NAMES, q):
            p.resetJointState(body, joints[name], value, physicsClientId=cid)
        edges = TREE.edges(q, TABLE_POSE)
        for link in TREE.urdf_links[1:]:
            s = p.getLinkState(body, links[link], computeForwardKinematics=True, physicsClientId=cid)
            T = frames.to_matrix(*frames.lookup(edges, "world", link))
            R_bullet = np.array(p.getMatrixFromQuaternion(s[5])).reshape(3, 3)
            worst_t = max(worst_t, float(np.linalg.norm(T[:3, 3] - s[4])))
            worst_r = max(worst_r, rotation_angle(R_bullet.T @ T[:3, :3]))
    assert worst_t < 1e-6 and worst_r < 1e-6, (worst_t, worst_r)


def test_every_link_is_where_pinocchio_puts_it_to_machine_precision():
    model = pin.buildModelFromUrdf(robot.urdf_path())
    data = model.createData()
    for q in random_states(30, seed=2):
        pin.framesForwardKinematics(model, data, q)
        edges = TREE.edges(q, TABLE_POSE)
        for link in TREE.urdf_links:
            T = frames.to_matrix(*frames.lookup(edges, "world", link))
            np.testing.assert_allclose(T, data.oMf[model.getFrameId(link)].homogeneous, atol=1e-12, err_msg=link)


def test_odom_to_base_link_is_the_base_pose_and_the_table_is_the_scenes():
    q = random_states(1, seed=3)[0]
    table_pose = (0.3, -0.2, 0.74, 0.4)
    edges = TREE.edges(q, table_pose)
    np.testing.assert_allclose(frames.to_matrix(*frames.lookup(edges, "odom", "base_link")), robot.T_world_base(*q[:3]))
    np.testing.assert_allclose(frames.to_matrix(*frames.lookup(edges, "world", "table")), T_world_table(table_pose))
    np.testing.assert_allclose(frames.to_matrix(*frames.lookup(edges, "world", "odom")), np.eye(4), atol=1e-15)
    T_base_optical = frames.to_matrix(*frames.lookup(edges, "base_link", "camera_optical_frame"))
    np.testing.assert_allclose(T_base_optical, robot.T_base_camera_optical, atol=1e-12)


def test_lookup_inverts_composes_and_refuses_unconnected_frames():
    q = random_states(1, seed=4)[0]
    edges = TREE.edges(q, TABLE_POSE)
    T_tw = frames.to_matrix(*frames.lookup(edges, "table", "wiper"))
    T_wt = frames.to_matrix(*frames.lookup(edges, "wiper", "table"))
    np.testing.assert_allclose(T_tw @ T_wt, np.eye(4), atol=1e-12)
    T_world_wiper = frames.to_matrix(*frames.lookup(edges, "world", "wiper"))
    np.testing.assert_allclose(T_world_table(TABLE_POSE) @ T_tw, T_world_wiper, atol=1e-12)
    np.testing.assert_allclose(frames.to_matrix(*frames.lookup(edges, "wiper", "wiper")), np.eye(4), atol=1e-12)
    with pytest.raises(LookupError, match="not connected"):
        frames.lookup(edges, "world", "moon")
    without_odom = [e for e in edges if e[1] != "odom"]
    with pytest.raises(LookupError, match="not connected"):
        frames.lookup(without_odom, "world", "wiper")


def test_quaternion_helpers_match_rotation_matrices():
    rng = np.random.default_rng(5)
    for _ in range(20):
        rpy = rng.uniform(-np.pi, np.pi, 3)
        q = frames.quat_from_rpy(*rpy)
        R = frames.to_matrix(np.zeros(3), q)[:3, :3]
        np.testing.assert_allclose(R, pin.rpy.rpyToMatrix(*rpy), atol=1e-12)
        v = rng.normal(size=3)
        np.testing.assert_allclose(frames.quat_rotate(q, v), R @ v, atol=1e-12)
        q2 = frames.quat_from_rpy(*rng.uniform(-np.pi, np.pi, 3))
        R2 = frames.to_matrix(np.zeros(3), q2)[:3, :3]
        np.testing.assert_allclose(
            frames.to_matrix(np.zeros(3), frames.quat_multiply(q, q2))[:3, :3], R @ R2, atol=1e-12
        )


@pytest.mark.parametrize(
    "urdf, message",
    [
        ('<robot name="r"><link name="a"/></robot>', "root link must be 'world'"),
        (
            '<robot name="r"><link name="world"/><link name="base_link"/><joint name="j" type="floating">'
            '<parent link="world"/><child link="base_link"/></joint></robot>',
            "not supported",
        ),
        (
            '<robot name="r"><link name="world"/><link name="base_link"/><joint name="j" type="fixed">'
            '<parent link="world"/><child link="base_link"/></joint></robot>',
            "below a moving joint",
        ),
        (
            '<robot name="r"><link name="world"/><link name="base_link"/><joint name="other" type="revolute">'
            '<parent link="world"/><child link="base_link"/></joint></robot>',
            "not among the joint names",
        ),
    ],
)
def test_a_urdf_the_tree_cannot_follow_is_refused_with_the_reason(urdf, message):
    with pytest.raises(ValueError, match=message):
        frames.FrameTree(urdf)
