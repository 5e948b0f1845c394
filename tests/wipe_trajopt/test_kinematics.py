"""The PoE kinematics and the sphere cover agree with Pinocchio and PyBullet on the same URDF."""

import os

import numpy as np
import pybullet as p
import pybullet_data
import pytest

from wipe_sim.robot import urdf_path
from wipe_trajopt.kinematics import JOINT_NAMES, Chain, points_function, tool_pose_function
from wipe_trajopt.spheres import _surface_points, sphere_cover

KUKA = os.path.join(pybullet_data.getDataPath(), "kuka_iiwa", "model.urdf")
CASES = [
    (urdf_path(), JOINT_NAMES, "wiper"),
    (KUKA, tuple(f"lbr_iiwa_joint_{i}" for i in range(1, 8)), "lbr_iiwa_link_7"),
]


def random_states(chain, n, seed=0):
    lo = np.where(np.isfinite(chain.lower), chain.lower, -3.0).clip(-3, 3)
    hi = np.where(np.isfinite(chain.upper), chain.upper, 3.0).clip(-3, 3)
    return np.random.default_rng(seed).uniform(lo, hi, size=(n, len(lo)))


@pytest.mark.parametrize("urdf, joints, frame", CASES)
def test_poe_matches_pinocchio_and_pybullet(urdf, joints, frame):
    chain = Chain.from_urdf(urdf, joints)
    fk = tool_pose_function(chain, frame)
    client = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(urdf, useFixedBase=True, physicsClientId=client)
        info = [
            p.getJointInfo(body, j, physicsClientId=client) for j in range(p.getNumJoints(body, physicsClientId=client))
        ]
        jidx = {i[1].decode(): i[0] for i in info}
        link = {i[12].decode(): i[0] for i in info}[frame]
        for x in random_states(chain, 20):
            p_e, R_e = (np.array(v) for v in fk(x))
            T = chain.frame_pose_pin(frame, x)
            assert np.allclose(p_e.ravel(), T[:3, 3], atol=1e-6) and np.allclose(R_e, T[:3, :3], atol=1e-6)
            for name, q in zip(joints, x):
                p.resetJointState(body, jidx[name], q, physicsClientId=client)
            st = p.getLinkState(body, link, computeForwardKinematics=True, physicsClientId=client)
            R_pb = np.array(p.getMatrixFromQuaternion(st[5])).reshape(3, 3)
            assert np.allclose(p_e.ravel(), st[4], atol=1e-6) and np.allclose(R_e, R_pb, atol=1e-6)
    finally:
        p.disconnect(client)


def test_points_follow_their_link():
    chain = Chain.from_urdf(urdf_path())
    local = np.array([0.01, -0.02, 0.03])
    f = points_function(chain, [("arm_link_4", local)])
    for x in random_states(chain, 5, seed=1):
        T = chain.frame_pose_pin("arm_link_4", x)
        assert np.allclose(np.array(f(x)).ravel(), T[:3, :3] @ local + T[:3, 3], atol=1e-9)


def test_bad_joint_name_is_rejected():
    with pytest.raises(ValueError, match="not in"):
        Chain.from_urdf(urdf_path(), ("base_x", "no_such_joint"))


def test_sphere_cover_contains_the_collision_geometry():
    """Every vertex of each link's collision shapes lies inside one of that link's spheres."""
    import pinocchio as pin

    chain = Chain.from_urdf(urdf_path())
    cover = sphere_cover(chain)
    geom = pin.buildGeomFromUrdf(chain._model, urdf_path(), pin.COLLISION)
    x = random_states(chain, 1, seed=3)[0]
    model, data = chain._model, chain._model.createData()
    C = cover.centres_np(x[None])[0]
    gdata = geom.createData()
    pin.updateGeometryPlacements(model, data, geom, gdata, chain.pin_q(x))
    for k, obj in enumerate(geom.geometryObjects):
        link = model.frames[obj.parentFrame].name
        idx = cover.indices(link)
        M = gdata.oMg[k]
        pts = _surface_points(obj.geometry) @ M.rotation.T + M.translation
        if chain.frame_home(link)[1] <= 3:  # base: vertical cylinders, compare in xy
            d = np.linalg.norm(pts[:, None, :2] - C[None, idx, :2], axis=2)
        else:
            d = np.linalg.norm(pts[:, None] - C[None, idx], axis=2)
        assert np.all(np.min(d - cover.r[idx][None], axis=1) <= 1e-9), link
    links = np.array(cover.links)
    assert not np.any(links[cover.pairs[:, 0]] == links[cover.pairs[:, 1]])
