"""The robot URDF: PyBullet and Pinocchio agree on its kinematics; limits and mounts are read from it."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pybullet as p
import pytest

from wipe_sim import robot

FRAMES = (robot.WIPER_LINK, robot.FLANGE_LINK, robot.CAMERA_OPTICAL_FRAME, robot.LIDAR_LINK, "arm_link_4")


@pytest.fixture(scope="module")
def bullet():
    cid = p.connect(p.DIRECT)
    body = p.loadURDF(robot.urdf_path(), useFixedBase=True, physicsClientId=cid)
    info = [p.getJointInfo(body, j, physicsClientId=cid) for j in range(p.getNumJoints(body, physicsClientId=cid))]
    joints = {i[1].decode(): i[0] for i in info}
    links = {i[12].decode(): i[0] for i in info}
    yield cid, body, joints, links
    p.disconnect(cid)


@pytest.fixture(scope="module")
def pinocchio_model():
    model = pin.buildModelFromUrdf(robot.urdf_path())
    return model, model.createData()


def random_configurations(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lo, hi = robot.Q_LOWER.copy(), robot.Q_UPPER.copy()
    lo[:3], hi[:3] = (-3.0, -3.0, -np.pi), (3.0, 3.0, np.pi)
    return rng.uniform(lo, hi, size=(n, 10))


def test_joint_order_is_the_shared_state(bullet, pinocchio_model):
    _, _, joints, links = bullet
    model, _ = pinocchio_model
    movable = [name for name, _ in sorted(joints.items(), key=lambda kv: kv[1]) if name in robot.JOINT_NAMES]
    assert tuple(movable) == robot.JOINT_NAMES
    assert tuple(model.names[1:]) == robot.JOINT_NAMES and model.nq == 10
    for link in ("base_link", "flange", "wiper", "camera", "camera_optical_frame", "lidar_link"):
        assert link in links
    assert "wiper_ft_joint" in joints


def test_pybullet_and_pinocchio_frame_poses_agree(bullet, pinocchio_model):
    cid, body, joints, links = bullet
    model, data = pinocchio_model
    for q in random_configurations(40):
        for name, value in zip(robot.JOINT_NAMES, q):
            p.resetJointState(body, joints[name], value, physicsClientId=cid)
        pin.framesForwardKinematics(model, data, q)
        for frame in FRAMES:
            state = p.getLinkState(body, links[frame], computeForwardKinematics=True, physicsClientId=cid)
            oMf = data.oMf[model.getFrameId(frame)]
            R_bullet = np.array(p.getMatrixFromQuaternion(state[5])).reshape(3, 3)
            np.testing.assert_allclose(state[4], oMf.translation, atol=1e-6, err_msg=frame)
            np.testing.assert_allclose(R_bullet, oMf.rotation, atol=1e-6, err_msg=frame)


def test_mount_transforms_match_pinocchio(pinocchio_model):
    model, data = pinocchio_model
    q = random_configurations(1, seed=3)[0]
    pin.framesForwardKinematics(model, data, q)
    pose = lambda f: data.oMf[model.getFrameId(f)].homogeneous  # noqa: E731
    np.testing.assert_allclose(pose(robot.BASE_LINK), robot.T_world_base(*q[:3]), atol=1e-9)
    for parent, child, T in (
        (robot.BASE_LINK, robot.CAMERA_OPTICAL_FRAME, robot.T_base_camera_optical),
        (robot.BASE_LINK, robot.LIDAR_LINK, robot.T_base_lidar),
        (robot.FLANGE_LINK, robot.WIPER_LINK, robot.T_flange_wiper),
    ):
        np.testing.assert_allclose(np.linalg.inv(pose(parent)) @ pose(child), T, atol=1e-9)
    with pytest.raises(ValueError):
        robot.fixed_transform(robot.BASE_LINK, robot.WIPER_LINK)  # through moving joints


def test_limits_are_the_iiwa14_and_pinocchio_reads_the_same(pinocchio_model):
    model, _ = pinocchio_model
    np.testing.assert_allclose(model.lowerPositionLimit, robot.Q_LOWER)
    np.testing.assert_allclose(model.upperPositionLimit, robot.Q_UPPER)
    np.testing.assert_allclose(model.velocityLimit, robot.V_MAX)
    np.testing.assert_allclose(np.degrees(robot.Q_UPPER[3:]), [170, 120, 170, 120, 170, 120, 175], atol=1e-6)
    np.testing.assert_allclose(np.degrees(robot.V_MAX[3:]), [85, 85, 100, 75, 130, 135, 135], atol=0.01)
    assert np.all(robot.Q_LOWER[3:] < robot.HOME_ARM_Q) and np.all(robot.HOME_ARM_Q < robot.Q_UPPER[3:])


def test_camera_looks_down_and_ahead_and_the_pad_faces_out():
    z_optical = robot.T_base_camera_optical[:3, 2]
    assert z_optical[0] > 0.5 and z_optical[2] < -0.3
    assert robot.T_base_camera_optical[2, 3] > 1.2
    assert 0.2 < robot.T_base_lidar[2, 3] < 0.45  # below the chairs' seats, above the floor
    np.testing.assert_allclose(robot.T_flange_wiper[:3, 2], [0, 0, 1], atol=1e-12)  # wiper z = flange z (outward)
    assert robot.T_flange_wiper[2, 3] > 0


def test_urdf_has_only_primitive_geometry():
    root = ET.parse(robot.urdf_path()).getroot()
    assert not list(root.iter("mesh"))
    pad = root.find("./link[@name='wiper']/collision/geometry/box")
    assert sorted(float(v) for v in pad.get("size").split())[1:] == [0.05, 0.30]


def test_ik_puts_the_pad_face_down_where_asked(pinocchio_model):
    model, data = pinocchio_model
    base = (0.15, -0.1, 0.2)
    rng = np.random.default_rng(4)
    for _ in range(5):
        x, y, theta = rng.uniform(0.75, 0.95), rng.uniform(-0.25, 0.15), rng.uniform(-0.6, 0.6)
        T = robot.wiper_down_pose(x, y, 0.76, theta)
        np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
        assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)
        q_arm, err = robot.solve_arm_ik(base, T)
        assert err < 1e-6
        assert np.all((q_arm >= robot.Q_LOWER[3:]) & (q_arm <= robot.Q_UPPER[3:]))
        pin.framesForwardKinematics(model, data, np.r_[base, q_arm])
        np.testing.assert_allclose(data.oMf[model.getFrameId("wiper")].homogeneous, T, atol=1e-5)
