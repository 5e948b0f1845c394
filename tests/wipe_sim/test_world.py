"""The PyBullet world: scenes, unicycle base, arm limits, F/T sensor, camera, LiDAR and dirt."""

from __future__ import annotations

import cv2
import numpy as np
import pybullet as p
import pytest
from scipy.ndimage import map_coordinates

from wipe_sim import robot
from wipe_sim.dirt import footprint_points, rasterize_mask, sample_positions
from wipe_sim.world import CameraParams, PhysicsParams, Scene, T_world_table, World

NO_DIRT = np.zeros((0, 2))
BASE_AT_TABLE = (0.15, 0.0, 0.0)  # base front 15 cm from the table's near edge (x = 0.6)


@pytest.fixture(scope="module")
def world():
    w = World(Scene(task="crumbs", seed=3))
    yield w
    w.close()


def overlap(box_a, box_b) -> bool:
    """Whether two oriented floor rectangles (centre, size, yaw) overlap (dense point test)."""

    def points(c, size, yaw):
        g = np.stack(np.meshgrid(*(np.linspace(-0.5, 0.5, 15) * s for s in size[:2])), -1).reshape(-1, 2)
        R = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
        return g @ R.T + np.asarray(c)[:2]

    def inside(pts, c, size, yaw):
        R = np.array([[np.cos(yaw), np.sin(yaw)], [-np.sin(yaw), np.cos(yaw)]])
        return np.any(np.all(np.abs((pts - np.asarray(c)[:2]) @ R.T) <= np.asarray(size)[:2] / 2, axis=1))

    return inside(points(*box_a), *box_b) or inside(points(*box_b), *box_a)


def patch(x0, x1, y0, y1, step):
    """Table-frame grid of particle positions."""
    return np.stack(np.meshgrid(np.arange(x0, x1, step), np.arange(y0, y1, step)), -1).reshape(-1, 2)


# ------------------------------------------------------------------------------------------- scene
def test_scenes_are_reproducible_from_a_seed_and_explicit_when_given():
    a, b, c = (World(Scene(task="spills", seed=s)) for s in (7, 7, 8))
    try:
        assert a.scene.chairs == b.scene.chairs and a.scene.chairs != c.scene.chairs
        np.testing.assert_array_equal(a.dirt_table_frame()[0], b.dirt_table_frame()[0])
        chairs = ((1.2, 0.8, -np.pi / 2), (1.9, 0.1, np.pi))
        a.reset(Scene(task="crumbs", chairs=chairs, bin_xy=(0.3, 0.9), particles=[[0.5, 0.5], [0.1, 0.9]]))
        names = {n: (ctr, yaw) for n, ctr, _, yaw in a.obstacle_boxes()}
        assert set(names) == {"table", "chair_0", "chair_1", "bin"}
        np.testing.assert_allclose(names["chair_1"][0][:2], (1.9, 0.1))
        np.testing.assert_allclose(names["bin"][0][:2], (0.3, 0.9))
        np.testing.assert_allclose(a.dirt_table_frame()[0][:, :2], [[0.5, 0.5], [0.1, 0.9]], atol=1e-9)
        with pytest.raises(ValueError, match="unknown task"):
            a.reset(Scene(task="soup"))
    finally:
        for w in (a, b, c):
            w.close()


def test_a_turned_table_carries_its_dirt_chairs_and_mask_along():
    pose, xy = (0.5, -0.3, 0.7, 0.4), np.array([[0.2, 0.7], [0.9, 0.1]])
    w = World(Scene(task="spills", table_pose=pose, particles=xy, seed=5))
    try:
        np.testing.assert_allclose(w.dirt_table_frame()[0], np.c_[xy, np.full(2, w.dirt.half[2])], atol=1e-9)
        corner = T_world_table(pose) @ np.array([0.9, 0.1, 0.0, 1.0])
        assert np.linalg.norm(w.dirt.poses()[0][:, :2] - corner[:2], axis=1).min() < 1e-9
        table = next(b for b in w.obstacle_boxes() if b[0] == "table")
        assert table[3] == pytest.approx(0.4) and table[1][2] == pytest.approx(0.35)
        mask = w.dirt_mask()
        assert mask[int(0.7 * 64), int(0.2 * 64)] == 255 and mask[int(0.1 * 64), int(0.9 * 64)] == 255
    finally:
        w.close()


@pytest.mark.parametrize("seed", range(6))
def test_random_chairs_stand_beside_the_table_clear_of_bin_robot_and_each_other(seed):
    w = World(Scene(seed=seed))
    try:
        boxes = {n: (ctr, size, yaw) for n, ctr, size, yaw in w.obstacle_boxes()}
        (tx, ty, _), (tw, th, _), _ = boxes["table"]
        robot_start = (np.zeros(2), (0.6 + 0.2, 0.5 + 0.2), 0.0)  # base footprint plus a margin
        chairs = [boxes[f"chair_{i}"] for i in range(2)]
        for chair in chairs:
            gap = np.abs(chair[0][:2] - (tx, ty)) - (tw / 2, th / 2)
            assert 0.1 < gap.max() < 0.4  # outside the top, but close
            assert not overlap(chair, boxes["bin"]) and not overlap(chair, robot_start)
            assert overlap(chair, ((tx, ty), (tw + 0.3, th + 0.3), 0.0))  # within 15 cm of the table
        assert not overlap(*chairs)
        assert w.dirt_summary()["on_table"] == len(w.dirt) > 100
        pos, _ = w.dirt_table_frame()
        d = np.linalg.norm(pos[:, None, :2] - pos[None, :, :2], axis=-1) + np.eye(len(pos))
        assert d.min() >= 2 * w.dirt.half[0] - 1e-9  # crumbs never start inside each other
    finally:
        w.close()


def test_sample_positions_keeps_distance_and_table():
    rng = np.random.default_rng(0)
    xy = sample_positions("crumbs", rng, 300, (1.0, 0.8), min_distance=0.012)
    assert 200 <= len(xy) <= 300
    assert np.all((xy > 0) & (xy < (1.0, 0.8)))
    d = np.linalg.norm(xy[:, None] - xy[None], axis=-1) + np.eye(len(xy))
    assert d.min() >= 0.012


# -------------------------------------------------------------------------------------------- mask
def test_rasterize_mask_follows_the_design_convention():
    mask = rasterize_mask(np.array([[0.0, 0.0], [0.999, 0.5], [0.2, 0.9], [1.2, 0.5], [-0.01, 0.3]]), (1.0, 1.0))
    assert mask.shape == (64, 64) and mask.dtype == np.uint8
    assert set(zip(*np.nonzero(mask))) == {(0, 0), (32, 63), (57, 12)}  # (row = y, col = x); off-table ignored
    assert mask[0, 0] == 255
    pts = footprint_points(np.array([[0.5, 0.5]]), np.array([0.0]), np.array([0.02, 0.005]))
    assert np.ptp(pts[:, 0]) > 3 * np.ptp(pts[:, 1])  # spread along the particle's x


def test_true_mask_marks_the_cells_under_the_particles():
    w = World(Scene(task="spills", particles=[[0.5, 0.5], [0.105, 0.905]]))
    try:
        rows, cols = np.nonzero(w.dirt_mask())
        half = w.dirt.half[0] * np.sqrt(2)  # any yaw
        for x, y in ((0.5, 0.5), (0.105, 0.905)):
            near = (np.abs((cols + 0.5) / 64 - x) < half + 1 / 64) & (np.abs((rows + 0.5) / 64 - y) < half + 1 / 64)
            assert 1 <= near.sum() <= 9
        assert len(rows) <= 18
    finally:
        w.close()


# ---------------------------------------------------------------------------------------- commands
INSTANT_BASE = PhysicsParams(base_acceleration=(np.inf, np.inf))  # velocity steps, for exact arcs


def test_base_follows_the_unicycle_and_never_slides_sideways():
    w = World(Scene(particles=NO_DIRT), physics=INSTANT_BASE)
    try:
        v, omega, T = -0.3, 0.5, 2.0  # backwards: away from the table
        w.set_base_velocity(v, omega)
        for _ in range(int(T * w.physics.hz / 8)):
            w.step(8)
            q, qd, _ = w.joint_state()
            assert abs(-np.sin(q[2]) * qd[0] + np.cos(q[2]) * qd[1]) < 1e-3  # eq. (6): no lateral velocity
        (x, y, yaw), (v_meas, om_meas) = w.base_pose()
        np.testing.assert_allclose(
            [x, y, yaw], [v / omega * np.sin(omega * T), v / omega * (1 - np.cos(omega * T)), omega * T], atol=0.01
        )
        np.testing.assert_allclose([v_meas, om_meas], [v, omega], atol=1e-3)
    finally:
        w.close()


def test_base_velocity_ramps_at_the_acceleration_limit():
    w = World(Scene(particles=NO_DIRT))
    try:
        a_lin, a_ang = w.physics.base_acceleration
        w.set_base_velocity(0.3, 0.6)
        w.step(int(round(0.05 * w.physics.hz)))  # 50 ms: still ramping
        _, (v, om) = w.base_pose()
        assert v == pytest.approx(0.05 * a_lin, abs=5e-3) and om == pytest.approx(0.05 * a_ang, abs=1e-2)
        w.step(int(round(0.5 * w.physics.hz)))
        _, (v, om) = w.base_pose()
        assert (v, om) == pytest.approx((0.3, 0.6), abs=1e-3)
    finally:
        w.close()


def test_a_stop_brakes_the_base_at_the_stop_deceleration_and_a_hold_keeps_the_arm_where_it_is():
    w = World(Scene(particles=NO_DIRT))
    try:
        a_lin, a_ang = w.physics.stop_deceleration
        w.set_base_velocity(-0.4, 0.8)
        w.step(int(round(0.5 * w.physics.hz)))
        q0 = w.joint_state()[0][3:]
        w.set_arm_targets(q0 + np.where(np.arange(7) == 0, 1.0, 0.0))  # joint 1 on its way, at its top speed
        w.step(int(round(0.2 * w.physics.hz)))
        assert w.stop_base() and w.hold_arm()
        held = w.arm_target
        assert held[0] - q0[0] == pytest.approx(0.2 * robot.V_MAX[3], abs=0.01)
        w.step(int(round(0.05 * w.physics.hz)))  # 50 ms: still braking
        _, (v, om) = w.base_pose()
        assert v == pytest.approx(-0.4 + 0.05 * a_lin, abs=5e-3) and om == pytest.approx(0.8 - 0.05 * a_ang, abs=1e-2)
        w.step(int(round(0.5 * w.physics.hz)))
        _, (v, om) = w.base_pose()
        assert (v, om) == pytest.approx((0.0, 0.0), abs=1e-3)
        np.testing.assert_allclose(w.joint_state()[0][3:], held, atol=2e-3)
        np.testing.assert_allclose(w.joint_state()[1][3:], 0.0, atol=1e-3)
        assert not w.stop_base() and not w.hold_arm()  # at rest already
    finally:
        w.close()


def test_a_zero_twist_brakes_at_the_stop_deceleration_and_a_slower_one_ramps():
    w = World(Scene(particles=NO_DIRT))
    try:
        a_lin = w.physics.base_acceleration[0]
        d_lin = w.physics.stop_deceleration[0]
        w.set_base_velocity(0.4, 0.0)
        w.step(int(round(0.5 * w.physics.hz)))
        w.set_base_velocity(0.2, 0.0)  # slower, not a stop: the acceleration limit
        w.step(int(round(0.04 * w.physics.hz)))
        assert w.base_pose()[1][0] == pytest.approx(0.4 - 0.04 * a_lin, abs=5e-3)
        w.set_base_velocity(0.0, 0.0)  # a stop: the braking deceleration
        v0 = w.base_pose()[1][0]
        w.step(int(round(0.04 * w.physics.hz)))
        assert w.base_pose()[1][0] == pytest.approx(v0 - 0.04 * d_lin, abs=0.01)  # 0.06 m/s less at a_lin
        w.step(int(round(0.1 * w.physics.hz)))
        assert w.base_pose()[1][0] == pytest.approx(0.0, abs=1e-3)
    finally:
        w.close()


def test_bad_commands_are_rejected_and_the_last_good_one_stays():
    w = World(Scene(particles=NO_DIRT), physics=INSTANT_BASE)
    try:
        w.set_base_velocity(0.2, 0.0)
        target = robot.HOME_ARM_Q + 0.1
        w.set_arm_targets(target)
        for bad in ((np.nan, 0.0), (0.0, np.inf), (robot.V_MAX[0] * 1.5, 0.0), (0.0, -robot.V_MAX[2] * 2)):
            with pytest.raises(ValueError):
                w.set_base_velocity(*bad)
        over = robot.HOME_ARM_Q.copy()
        over[3] = robot.Q_UPPER[6] + 0.1
        nan = np.where(np.arange(7) == 2, np.nan, target)
        for bad, why in (
            (np.r_[target, 0.0], "7 joint"),
            (target[:6], "7 joint"),
            (nan, "finite"),
            (over, "arm_joint_4"),
        ):
            with pytest.raises(ValueError, match=why):
                w.set_arm_targets(bad)
        w.step(240)
        q, _, _ = w.joint_state()
        assert q[0] == pytest.approx(0.2, abs=0.01)
        np.testing.assert_allclose(q[3:], target, atol=2e-3)
    finally:
        w.close()


def test_arm_moves_at_most_at_its_velocity_limit_then_holds_the_target():
    w = World(Scene(particles=NO_DIRT, base_start=(-1.0, 0.0, 0.0), arm_start=tuple(robot.READY_ARM_Q)))
    try:
        q0 = w.joint_state()[0][3:]
        target = q0 + np.array([1.0, 0.3, 0.0, 0.3, 0.0, 0.5, 1.0])
        w.set_arm_targets(target)
        w.step(int(0.3 * w.physics.hz))
        moved = w.joint_state()[0][3:] - q0
        assert np.all(np.abs(moved) <= robot.V_MAX[3:] * 0.3 * 1.05)
        assert moved[0] == pytest.approx(robot.V_MAX[3] * 0.3, rel=0.1)  # joint 1 was limited by its top speed
        w.step(int(1.0 * w.physics.hz))
        np.testing.assert_allclose(w.joint_state()[0][3:], target, atol=2e-3)
    finally:
        w.close()


def test_the_arm_joints_keep_near_their_velocity_limits_on_any_move_within_the_joint_limits():
    """Moves from home to random targets: the drives' speed limit holds (before, with only the
    setpoint limited, the joints peaked at a median 2.2 times their limit, once 22 times)."""
    rng = np.random.default_rng(0)
    w = World(Scene(particles=NO_DIRT))
    try:
        peaks = []
        for _ in range(10):
            w.set_arm_targets(robot.HOME_ARM_Q)
            w.step(int(2.0 * w.physics.hz))
            w.set_arm_targets(rng.uniform(robot.Q_LOWER[3:], robot.Q_UPPER[3:]))
            peak = 0.0
            for _ in range(int(2.0 * w.physics.hz)):
                w.step()
                peak = max(peak, float(np.max(np.abs(w.joint_state()[1][3:]) / robot.V_MAX[3:])))
            peaks.append(peak)
        assert np.median(peaks) <= 1.5 and max(peaks) <= 2.0, np.round(peaks, 2)
    finally:
        w.close()


# ------------------------------------------------------------------------------------------- F/T
def test_commanded_velocities_carry_the_target_on_for_the_command_horizon():
    w = World(Scene(particles=NO_DIRT))
    try:
        q0 = w.joint_state()[0][3:].copy()
        qd = np.zeros(7)
        qd[0] = 0.2  # rad/s on joint 1, no further command
        w.set_arm_targets(q0, qd)
        with pytest.raises(ValueError, match="velocities"):
            w.set_arm_targets(q0, np.r_[qd[:6], np.nan])
        w.step(int(round(1.0 * w.physics.hz)))  # 1 s: the target moved on for the horizon only
        moved = w.joint_state()[0][3] - q0[0]
        assert moved == pytest.approx(0.2 * w.physics.command_horizon, abs=2e-3)
        # A finite velocity far over the URDF's limit moves it on as far as the limit would.
        q1 = w.joint_state()[0][3:].copy()
        assert w.set_arm_targets(q1, np.where(np.arange(7) == 2, -1e300, 0.0)) == ["arm_joint_3"]
        w.step(int(round(1.0 * w.physics.hz)))
        moved = w.joint_state()[0][3:] - q1
        assert moved[2] == pytest.approx(-robot.V_MAX[5] * w.physics.command_horizon, abs=2e-3)
        np.testing.assert_allclose(np.delete(moved, 2), 0.0, atol=2e-3)
        assert w.set_arm_targets(q1, robot.V_MAX[3:]) == []  # at the limits: nothing clamped
        w.set_arm_targets(q1)
        w.step(int(round(0.5 * w.physics.hz)))
        # A command stamped 40 ms ago (delayed in transit) has already moved on for those 40 ms;
        # stamps older than the horizon count from the horizon's start, future ones from now.
        n = 7  # physics steps after the command
        for age, expected in ((0.04, 0.04), (5.0, w.physics.command_horizon), (-5.0, 0.0), (None, 0.0)):
            w.set_arm_targets(q1, qd, stamp=None if age is None else w.time - age)
            w.step(n)
            ahead = w._arm_setpoint[0] - q1[0]
            assert ahead == pytest.approx(0.2 * min(expected + n * w.dt, w.physics.command_horizon), abs=1e-3), age
            w.set_arm_targets(q1)
            w.step(int(round(0.5 * w.physics.hz)))
    finally:
        w.close()


def test_the_arm_collides_with_its_own_mast():
    w = World(Scene(particles=NO_DIRT, base_start=(-1.0, 0.0, 0.0), arm_start=tuple(robot.READY_ARM_Q)))
    try:
        back = np.array([np.pi - 0.2, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # swing round, upper arm tilted into the mast
        w.set_arm_targets(back)
        w.step(960)
        q = w.joint_state()[0][3:]
        assert abs(q[0] - back[0]) > 0.01  # blocked on the way round (free: < 2e-3)
        contacts = p.getContactPoints(w.robot, w.robot, physicsClientId=w.client)
        assert any(w.link_index["mast_link"] in (c[3], c[4]) for c in contacts)
    finally:
        w.close()


def test_wrench_is_tared_in_free_space_and_equals_the_contact_force_when_pressing():
    w = World(Scene(particles=NO_DIRT, base_start=(-0.6, 0.0, 0.0), arm_start=tuple(robot.READY_ARM_Q)))
    try:
        rng = np.random.default_rng(1)
        for _ in range(3):  # any orientation: the pad's weight is removed
            w.set_arm_targets(
                np.clip(robot.READY_ARM_Q + rng.uniform(-0.6, 0.6, 7), robot.Q_LOWER[3:], robot.Q_UPPER[3:])
            )
            w.step(360)
            assert w.contact_normal_force() == 0.0
            assert np.all(np.abs(w.wrench()) < 0.05)
        w.reset(Scene(particles=NO_DIRT, base_start=BASE_AT_TABLE, arm_start=tuple(robot.READY_ARM_Q)))
        z_top = w.scene.table_pose[2]
        forces = []
        for depth in (0.002, 0.004):
            q, err = robot.solve_arm_ik(BASE_AT_TABLE[:3], robot.wiper_down_pose(0.85, 0.0, z_top - depth, 0.0))
            assert err < 1e-6
            w.set_arm_targets(q)
            w.step(480)
            fz = w.wrench()[2]
            assert fz == pytest.approx(w.contact_normal_force(), rel=0.02)  # force.z > 0 = pad pressing on the table
            forces.append(fz)
        k = (forces[1] - forces[0]) / 0.002
        assert 1500 < k < 6000  # compliant enough for a 10 N loop (~3 mm)
        assert 4 < forces[0] < 10
    finally:
        w.close()


# ----------------------------------------------------------------------------------------- sensors
def test_camera_depth_backprojects_onto_the_table_and_sees_it_whole(world):
    rgb, depth, K, T_wc = world.camera()
    cp = world.camera_params
    assert rgb.shape == (cp.height, cp.width, 3) and rgb.dtype == np.uint8
    assert depth.shape == (cp.height, cp.width) and depth.dtype == np.float32
    np.testing.assert_allclose(T_wc, robot.T_world_base(*world.base_pose()[0]) @ robot.T_base_camera_optical, atol=1e-6)
    # Project a grid of table-top points: every one is in view and unoccluded (depth agrees).
    T_wt = T_world_table(world.scene.table_pose)
    g = patch(0.02, 1.0, 0.02, 1.0, 0.08)
    pw = np.c_[g, np.zeros(len(g)), np.ones(len(g))] @ T_wt.T
    pc = (pw @ np.linalg.inv(T_wc).T)[:, :3]
    uv = (pc @ K.T)[:, :2] / pc[:, 2:]
    px = np.round(uv).astype(int)
    assert np.all((px[:, 0] >= 0) & (px[:, 0] < cp.width) & (px[:, 1] >= 0) & (px[:, 1] < cp.height))
    hit = depth[px[:, 1], px[:, 0]]
    crumbs = world.dirt_table_frame()[0][:, :2]
    free = np.min(np.linalg.norm(g[:, None] - crumbs[None], axis=-1), axis=1) > 0.02  # not under a crumb
    assert free.sum() > 100
    assert np.all(np.abs(hit - pc[:, 2])[free] < 0.01)
    # Back-project every pixel: those landing inside the table rectangle lie on the top plane.
    v, u = np.mgrid[0 : cp.height, 0 : cp.width]
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u, float)], -1)
    pts = (rays * depth[..., None]).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(1)] @ T_wc[:3, :3].T + T_wc[:3, 3]
    pt = (np.c_[pts, np.ones(len(pts))] @ np.linalg.inv(T_wt).T)[:, :3]
    # (the table legs, inset 3-8 cm, show under the near edge: keep 10 cm from the edges)
    inner = np.all((pt[:, :2] > 0.1) & (pt[:, :2] < 0.9), axis=1) & (pt[:, 2] > -0.2)
    assert inner.sum() > 0.15 * cp.width * cp.height
    assert np.percentile(np.abs(pt[inner, 2]), 95) < 0.011  # top plane (crumbs stand 1 cm proud)


@pytest.mark.parametrize("size", [(320, 240), (160, 120)])
def test_camera_intrinsics_match_the_rendering_to_sub_millimetre(size):
    """Points on two vertical faces of a box turned 45° (depth varies along both image axes)."""
    yaw, half = np.pi / 4, 0.3
    w = World(
        Scene(particles=NO_DIRT, boxes=((1.2, 0.0, 2 * half, 2 * half, 2.0, yaw),)),
        camera=CameraParams(width=size[0], height=size[1]),
    )
    try:
        _, depth, K, T_wc = w.camera()
        s = np.linspace(-0.8, 0.8, 9) * half
        face = [(-half, t, z) for t in s for z in np.linspace(0.85, 1.2, 8)] + [
            (t, half, z) for t in s for z in np.linspace(0.85, 1.2, 8)
        ]
        R = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
        pw = np.array([[*(R @ (a, b) + (1.2, 0.0)), z, 1.0] for a, b, z in face])
        pc = (pw @ np.linalg.inv(T_wc).T)[:, :3]
        uv = (pc @ K.T)[:, :2] / pc[:, 2:]
        seen = np.all((uv > 1) & (uv < np.array(size) - 2), axis=1)
        assert seen.sum() > 60
        d = map_coordinates(depth.astype(float), [uv[seen, 1], uv[seen, 0]], order=1)
        err = np.abs(d - pc[seen, 2])
        assert np.median(err) < 1e-4 and np.percentile(err, 90) < 1e-3
    finally:
        w.close()


def test_camera_sees_crumbs_in_their_colour_where_they_are(world):
    rgb, depth, K, T_wc = world.camera()
    pos, _ = world.dirt.poses()
    top = np.c_[pos[:, :2], pos[:, 2] + world.dirt.half[2], np.ones(len(pos))]
    pc = (top @ np.linalg.inv(T_wc).T)[:, :3]
    px = np.round((pc @ K.T)[:, :2] / pc[:, 2:]).astype(int)
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)[px[:, 1], px[:, 0]]
    yellow = (np.abs(hsv[:, 0].astype(int) - 24) < 8) & (hsv[:, 1] > 150)
    assert yellow.mean() > 0.8
    assert (cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)[..., 1] > 150).mean() < 0.2  # most of the view is not dirt-coloured


def test_lidar_sees_chairs_and_table_legs_not_the_robot(world):
    pts, T_wl = world.lidar()
    assert pts.dtype == np.float32 and pts.ndim == 2 and pts.shape[1] == 3 and len(pts) > 300
    pw = pts @ T_wl[:3, :3].T + T_wl[:3, 3]
    r = np.linalg.norm(pts, axis=1)
    assert np.all((r > 0.04) & (r < world.lidar_params.range_max + 1e-3))
    base = robot.T_world_base(*world.base_pose()[0])
    local = (np.c_[pw, np.ones(len(pw))] @ np.linalg.inv(base).T)[:, :3]
    assert not np.any((np.abs(local[:, 0]) < 0.3) & (np.abs(local[:, 1]) < 0.25) & (local[:, 2] < 1.8))
    for name, c, size, yaw in world.obstacle_boxes():
        if name.startswith("chair") or name == "table":
            d = pw[:, :2] - c[:2]
            R = np.array([[np.cos(yaw), np.sin(yaw)], [-np.sin(yaw), np.cos(yaw)]])
            inside = np.all(np.abs(d @ R.T) <= size[:2] / 2 + 0.01, axis=1) & (pw[:, 2] > 0.02)
            assert inside.sum() >= 10, name


# -------------------------------------------------------------------------------------------- dirt
def test_crumbs_are_pushed_along_by_the_pad_and_none_falls_through():
    w = World(Scene(task="crumbs", particles=patch(0.30, 0.39, 0.42, 0.58, 0.02), base_start=BASE_AT_TABLE))
    try:
        p0, _ = w.dirt_table_frame()
        err = w.sweep_pad((0.80, 0.0), (1.05, 0.0), depth=0.003)  # table frame x: 0.20 -> 0.45
        assert err < 1e-3
        p1, _ = w.dirt_table_frame()
        d = p1 - p0
        assert np.mean(d[:, 0] > 0.03) > 0.8  # moved along the wipe
        assert np.median(d[:, 0]) > 0.05 and abs(np.median(d[:, 1])) < 0.02
        assert np.all(p1[:, 0] > 0.40)  # in front of the pad's end pose, not under it
        assert w.dirt_summary()["on_table"] == len(p0)
        assert np.all(p1[:, 2] > 0.0)  # nothing sank into or through the top
        assert w.dirt_mask()[:, : int(0.38 * 64)].max() == 0  # the swept start area is clean
    finally:
        w.close()


@pytest.mark.parametrize("task", ["crumbs", "spills"])
def test_the_pad_landing_on_dirt_presses_none_of_it_through_the_table(task):
    w = World(Scene(task=task, particles=patch(0.30, 0.39, 0.42, 0.58, 0.02), base_start=BASE_AT_TABLE))
    try:
        w.sweep_pad((0.94, 0.0), (1.10, 0.0), depth=0.004)  # lands on the patch (table x 0.34)
        w.step(240)
        s = w.dirt_summary()
        assert s["elsewhere"] == 0 and s["on_table"] + s["absorbed"] == s["start"]
        assert np.all(w.dirt_table_frame()[0][:, 2] > 0.0)
    finally:
        w.close()


def test_crumbs_pushed_over_the_edge_by_the_bin_fall_into_it():
    w = World(Scene(task="crumbs", particles=patch(0.14, 0.32, 0.86, 0.94, 0.02), base_start=(0.25, 0.35, 0.0)))
    try:
        bx, _ = w.scene.bin_xy  # beside the table's +y edge
        w.sweep_pad((bx, 0.25), (bx, 0.56), depth=0.003)  # along +y, over the edge (y = 0.5)
        w.step(240)
        s = w.dirt_summary()
        assert s["in_bin"] >= 0.9 * s["start"] and s["elsewhere"] <= 0.05 * s["start"]
    finally:
        w.close()


def test_dirt_fallen_below_the_bins_rim_is_laid_in_the_bin_or_on_the_floor_and_leaves_the_physics():
    w = World(Scene(task="crumbs", particles=patch(0.2, 0.4, 0.2, 0.4, 0.02)))
    try:
        n = len(w.dirt)
        bx, by = w.scene.bin_xy
        drops = [(bx + 0.05, by - 0.05, 0.9), (bx - 0.1, by + 0.12, 0.9), (bx + 0.5, by, 0.9), (bx, by + 0.4, 0.9)]
        for body, xyz in zip(w.dirt.ids, drops):  # two into the bin (one beside its wall), two beside it
            p.resetBasePositionAndOrientation(body, xyz, (0, 0, 0, 1), physicsClientId=w.client)
            p.changeDynamics(body, -1, activationState=p.ACTIVATION_STATE_WAKE_UP, physicsClientId=w.client)
        w.step(int(w.physics.hz))
        s = w.dirt_summary()
        assert (s["in_bin"], s["elsewhere"], s["on_table"]) == (2, 2, n - 4)
        assert len(w.dirt.live) == n - 4 and len(w.dirt) == n
        pos, _ = w.dirt.poses()
        assert np.all(pos[:2, 2] < 0.02) and np.all(pos[2:4, 2] < 0.01)  # on the bin's bottom, the floor
        p.resetBaseVelocity(w.dirt.ids[0], (1, 0, 0), (0, 0, 0), physicsClientId=w.client)
        w.step(24)
        assert np.allclose(w.dirt.poses()[0][0], pos[0])  # out of the physics: nothing moves it
    finally:
        w.close()


def test_spill_particles_vanish_under_the_pad_only():
    under = patch(0.30, 0.39, 0.42, 0.58, 0.02)
    aside = patch(0.30, 0.39, 0.80, 0.90, 0.02)  # outside the 30 cm swath
    w = World(Scene(task="spills", seed=2, particles=np.r_[under, aside], base_start=BASE_AT_TABLE))
    try:
        w.sweep_pad((0.80, 0.0), (1.05, 0.0), depth=0.003, speed=0.05)
        s = w.dirt_summary()
        assert s["absorbed"] >= 0.5 * len(under) and s["absorbed"] <= len(under)
        assert s["on_table"] + s["absorbed"] == s["start"] and s["elsewhere"] == 0
        pos, _ = w.dirt_table_frame()
        assert np.sum(pos[:, 1] > 0.75) == len(aside)
        assert np.all(pos[:, 2] > 0.0)
    finally:
        w.close()
