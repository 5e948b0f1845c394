"""plan_wipe: bad requests are refused, a feasible wipe gives a plan that executes without collision,
no plan runs past its budget."""

import time

import numpy as np
import pybullet as p
import pytest

from wipe_sim.robot import HOME_ARM_Q, JOINT_NAMES
from wipe_sim.world import TABLE_POSE, TABLE_SIZE, Scene, World
from wipe_trajopt.ocp import unicycle_step
from wipe_trajopt.planner import CARRY_ARM_Q, CONTACT_TOL, VIOLATION_TOL, PlanBudget, default_planner, plan_wipe
from wipe_trajopt.reference import wipe_poses

CHAIRS = ((1.1, -0.85, np.pi / 2), (1.95, 0.1, np.pi))
STATE = np.r_[0.0, 0.0, 0.0, HOME_ARM_Q]
#: 9.6 m from the table, inside the workspace: without a budget 12 solver calls (~8 s), then refused.
FAR = np.r_[-9.0, 0.0, 0.0, HOME_ARM_Q]
WIPE = (0.5, 0.12, np.pi / 2, 0.3)


@pytest.fixture(scope="module")
def world():
    w = World(Scene(chairs=CHAIRS, n_particles=1))
    yield w
    w.close()


def obstacles(world):
    return [(c, s, yaw) for _, c, s, yaw in world.obstacle_boxes()]


@pytest.mark.parametrize(
    "wipe, obstacles_, reason",
    [
        ((np.nan, 0.5, 0.0, 0.2), [], "finite"),
        ((0.9, 0.5, 0.0, 0.3), [], "off the"),
        ((0.5, 0.5, 0.0, -0.1), [], "length"),
        ((0.5, 0.5, 0.0, 0.1), [((1.0, 1.0, 0.4), (0.4, -0.4, 0.9), 0.0)], "non-positive"),
        ((0.5, 0.5, 0.0, 0.1), [((1.0, 1.0), (0.4, 0.4, 0.9), 0.0)], "finite 3-D"),
    ],
)
def test_bad_requests_are_refused(wipe, obstacles_, reason):
    r = plan_wipe(STATE, wipe, obstacles_, TABLE_POSE)
    assert not r.success and reason in r.message and r.message.startswith("bad request")


def test_bad_state_is_refused():
    assert "state must be 10" in plan_wipe(STATE[:9], (0.5, 0.5, 0, 0.1), [], TABLE_POSE).message
    bad = STATE.copy()
    bad[4] = 3.0  # arm_joint_2 beyond its 2.09 rad limit
    assert "outside the URDF limits" in plan_wipe(bad, (0.5, 0.5, 0, 0.1), [], TABLE_POSE).message
    # A few mrad past a limit (a loaded stop pushed the joint over) is planned from the limit.
    from wipe_trajopt.planner import default_planner

    over = STATE.copy()
    over[4] = default_planner().chain.upper[4] + 0.01
    r = plan_wipe(over, (0.5, 0.5, 0, 0.1), [], TABLE_POSE)
    assert "bad request" not in r.message
    if r.success:
        assert r.states[0, 4] == pytest.approx(default_planner().chain.upper[4])


def colliding_pairs(world, x):
    """Robot links touching anything but the floor, other than the pad on the table."""
    c, robot = world.client, world.robot
    for j, q in zip(world._j, x):
        p.resetJointState(robot, j, q, physicsClientId=c)
    names = {v: k for k, v in world.link_index.items()}
    hits = set()
    for body in range(p.getNumBodies(physicsClientId=c)):
        bid = p.getBodyUniqueId(body, physicsClientId=c)
        if bid in (robot, world.floor) or p.getDynamicsInfo(bid, -1, physicsClientId=c)[0] > 0:
            continue  # the robot, the floor, dirt particles (the pad may touch dirt)
        for pt in p.getClosestPoints(robot, bid, 0.0, physicsClientId=c):
            link = names.get(pt[3], "base")
            if not (bid == world.table and link == "wiper"):
                hits.add((link, bid))
    return hits


def test_feasible_wipe_executes_without_collision(world):
    wipe = (0.5, 0.12, np.pi / 2, 0.3)
    r = plan_wipe(STATE, wipe, obstacles(world), TABLE_POSE)
    assert r.success, r.message
    assert r.max_violation <= VIOLATION_TOL and r.contact_error <= CONTACT_TOL
    K = len(r.times) - 1
    assert r.states.shape == (K + 1, len(JOINT_NAMES)) and r.controls.shape == (K, 9)
    assert np.allclose(r.states[0], STATE)
    # Contact window = the wipe at v = 0.15 m/s, starting after the approach.
    t0, t1 = r.contact_window
    assert t1 - t0 == pytest.approx(0.3 / 0.15) and 0 < t0 < t1 < r.times[-1]
    # The pad is on the wipe during the contact window, flat, its x axis along the wipe.
    planner = default_planner()
    start, end, R = wipe_poses(wipe, TABLE_POSE)
    k0, k1 = (int(np.argmin(np.abs(r.times - t))) for t in (t0, t1))
    for k, target in ((k0, start), (k1, end)):
        p_e, R_e = (np.array(v) for v in planner.tool_pose(r.states[k]))
        assert np.linalg.norm(p_e.ravel() - target) < CONTACT_TOL
        assert R_e[:, 1] @ R[:, 1] > 0.98  # roll and yaw small (pitch is free)
    # Unicycle dynamics (eq. 6, the exact arc of the held controls) hold between the knots.
    dt = np.diff(r.times)
    x, u = r.states, r.controls
    pred = np.array([unicycle_step(xk, uk, h) for xk, uk, h in zip(x[:-1], u, dt)])
    assert np.abs(pred - x[1:]).max() < 1e-4  # the solver's equality tolerance; plans are checked to 1e-3
    # Along the motion the controller is given (every 20 ms), no sphere is in a chair or
    # the bin: the check covers the steps between the OCP's rows too (planner.BETWEEN).
    from wipe_trajopt.reference import Boxes

    _, X_fine, _ = r.resampled(0.02)
    boxes = Boxes.of(obstacles(world)[1:])  # chairs and bin (the table: the pad touches it)
    gap = boxes.signed_distance(planner.cover.centres_np(X_fine)) - planner.cover.r[None, :, None]
    assert gap.min() > -VIOLATION_TOL
    # Replayed kinematically in PyBullet (knots and midpoints): only the pad touches the table.
    for k in range(K):
        for s in (0.0, 0.5):
            assert not colliding_pairs(world, (1 - s) * r.states[k] + s * r.states[k + 1]), (k, s)

    # It ends with the tool raised toward where the carry posture holds it over the base (its
    # height; the pose cost is soft, so within 30 cm): the next plan starts there, not in whatever
    # posture this one started in (the stowed arm, turned back; before, the tool ended 0.45 m lower).
    def tool_in_base(x):
        p_e, _ = planner.tool_pose(x)
        c, s = np.cos(x[2]), np.sin(x[2])
        d = np.array(p_e).ravel()[:2] - x[:2]
        return np.r_[c * d[0] + s * d[1], -s * d[0] + c * d[1], float(np.array(p_e).ravel()[2])]

    carry = tool_in_base(np.r_[0.0, 0.0, 0.0, CARRY_ARM_Q])
    end = tool_in_base(r.states[-1])
    assert abs(end[2] - carry[2]) < 0.03 and np.linalg.norm(end - carry) < 0.3, (end, carry)
    assert np.linalg.norm(tool_in_base(STATE) - carry) > 0.3
    # Re-planning after a small drift, warm-started from this plan, succeeds too.
    drift = STATE + np.r_[0.02, -0.01, 0.01, np.zeros(7)]
    r2 = plan_wipe(drift, wipe, obstacles(world), TABLE_POSE, warm_start=r)
    assert r2.success, r2.message


def test_unreachable_wipe_is_infeasible():
    """A wipe across the table's middle, perpendicular to a side, is beyond a 0.82 m arm."""
    r = plan_wipe(STATE, (0.1, 0.5, 0.0, 0.8), [], TABLE_POSE)
    assert not r.success and "infeasible" in r.message


def test_parameter_vector_round_trip():
    """pack() writes each per-knot block where unpack() (the NLP's view) reads it."""
    import casadi as ca

    ocp = default_planner().ocp()
    K = ocp.K
    rng = np.random.default_rng(0)
    layout = ocp._layout()
    values = {name: rng.normal(size=(K, *shape)) for name, shape, _ in layout}
    x0 = rng.normal(size=10)
    P = ca.SX.sym("P", ocp.n_params)
    parts = ocp.unpack(P)
    f = ca.Function(
        "f",
        [P],
        list(parts[:1])
        + [
            ca.vec(parts[1 + b])
            if not as_list
            else ca.vertcat(*[ca.vec(M) for knot in parts[1 + b] for M in (knot if isinstance(knot, list) else [knot])])
            for b, (_, _, as_list) in enumerate(layout)
        ],
    )
    out = [np.array(v).ravel() for v in f(ocp.pack(x0, **values))]
    assert np.allclose(out[0], x0)
    for b, (name, shape, as_list) in enumerate(layout):
        v = values[name]
        if not as_list:  # one (n, K) matrix: column k is knot k
            expect = v.reshape(K, -1).T.ravel(order="F")
        elif len(shape) == 3:  # per knot, L matrices (3, m): v[k, :, :, l]
            expect = np.concatenate([v[k, :, :, i].ravel(order="F") for k in range(K) for i in range(shape[2])])
        else:  # per knot one matrix
            expect = np.concatenate([v[k].ravel(order="F") for k in range(K)])
        assert np.allclose(out[1 + b], expect), name


def test_obstacle_row_of_a_sphere_beside_the_table_edge_holds_there():
    """Eq. (9)'s facet for a sphere 3 cm clear of the table's side and less than its radius above
    the top: the side facet (the one it lies farthest outside of), so the row holds where the
    sphere is. The ray from the box centre (the paper's j*) crosses the top facet there, whose row
    p_z >= top + r the sphere violates although it clears the table."""
    from wipe_trajopt.planner import _table_box
    from wipe_trajopt.reference import Boxes

    planner = default_planner()
    centre, size, yaw = _table_box(TABLE_POSE, TABLE_SIZE)
    boxes = Boxes.of([(centre, size, yaw)])
    m, n_pairs = len(planner.cover.r), len(planner.cover.pairs)
    i = int(np.argmax(planner.cover.r))  # a large sphere (r ~ 0.19 m)
    side = boxes.rot(0)[:, 0]  # outward normal of the table's +x side
    C = np.tile(centre + 10.0 * side, (1, m, 1))  # every other sphere far away
    r = planner.cover.r[i]
    C[0, i] = centre + side * (0.5 * size[0] + r + 0.03) + np.r_[0, 0, 0.5 * size[2] + 0.95 * r]
    d = np.abs((C[0, i] - centre) @ boxes.rot(0)) / (0.5 * size)  # in the box frame
    assert d[2] > d[0]  # the paper's ray rule would pick the top facet here
    allow = (np.zeros((1, m, 1)), np.zeros((1, n_pairs)))
    rows = planner._rows(C, boxes, allow, np.zeros(1, bool))
    a, e = rows["a"][0, :, i, 0], rows["e"][0, i, 0]  # sphere i's row against its nearest box
    assert np.allclose(a, side)  # the side facet's outward normal, not the top's
    assert a @ C[0, i] - e >= 0.0  # the row holds where the sphere is


def _scene_boxes(world):
    from wipe_trajopt.planner import _table_box
    from wipe_trajopt.reference import Boxes

    return Boxes.of([_table_box(TABLE_POSE, TABLE_SIZE)] + obstacles(world)[1:])


@pytest.mark.parametrize("wipe", [(0.05, 0.5, 0.0, 0.2), (0.05, 0.3, 0.0, 0.25), (0.1, 0.6, 0.2, 0.2)])
def test_base_guess_stays_out_of_the_table_when_the_wipe_points_into_it(world, wipe):
    """A wipe along the normal of the side the base faces: the base stays put during it (place_base
    checked the reach from there). The reference used to drive the base along its heading by the
    wipe's length, into the table."""
    from wipe_trajopt.reference import build_reference, place_base

    planner = default_planner()
    boxes = _scene_boxes(world)
    v, w = planner.chain.velocity[0], planner.chain.velocity[2]
    plan = place_base(wipe, TABLE_POSE, TABLE_SIZE, boxes, STATE[:3], planner.geo, v, w, planner.params)
    assert not isinstance(plan, dict), plan
    ref = build_reference(
        np.eye(4),
        STATE[:3],
        plan.goal,
        plan.wipe_end,
        plan.route_times,
        plan.route_poses,
        wipe,
        TABLE_POSE,
        planner.params,
    )
    base = np.array([planner.chain.frame_home(link)[1] <= 3 for link in planner.cover.links])
    X = np.c_[ref.base, np.tile(HOME_ARM_Q, (len(ref.base), 1))]
    gap = boxes.signed_distance(planner.cover.centres_np(X)[:, base]) - planner.cover.r[base][None, :, None]
    assert gap[1:, :, 0].min() > 0.0  # no base sphere in the table at any knot after the start


def test_ik_guess_keeps_the_arm_above_the_table_top(world):
    """The IK behind the initial guess penalizes arm spheres below the top over the table: a far
    reach to the pad flat on the table, whose unpenalized answer put the elbow into the table."""
    planner = default_planner()
    boxes = _scene_boxes(world)
    start, _, R = wipe_poses((0.458, 0.171, 2.533, 0.1), TABLE_POSE)
    base = np.array([0.23, -0.3, 0.0])  # without the penalty: the elbow 22 cm in the table, the pad on target
    q = planner.ik(base, start, R, HOME_ARM_Q, boxes)
    C = planner.cover.centres_np(np.r_[base, q][None])[0]
    arm = np.array([planner.chain.frame_home(link)[1] > 3 for link in planner.cover.links])
    gap = boxes.signed_distance(C)[:, 0] - planner.r_table
    assert gap[arm].min() > -0.01
    p_e, _ = planner.tool_pose(np.r_[base, q])
    assert np.linalg.norm(np.array(p_e).ravel() - start) < 0.1  # and the pad still near the wipe (5.6 cm)


def test_no_sphere_enters_a_chair_between_the_rows():
    """Two chained wipes from the trajopt benchmark's first scene: the second plan's pad swung
    2.8 cm into a chair's backrest between a half-way row and the next knot, which the check at
    the knots and half-way points did not see (nor the PyBullet replay there); executing it, the
    controller knocked the chair. The check now also samples the steps (planner.BETWEEN)."""
    from wipe_trajopt.reference import Boxes

    chairs = ((0.9066, -0.7541, 1.7337), (1.9413, 0.0427, 3.2609))
    w = World(Scene(chairs=chairs, n_particles=1))
    try:
        boxes = obstacles(w)
    finally:
        w.close()
    planner = default_planner()
    first = planner.plan(STATE, (0.5419, 0.9177, 5.1086, 0.1011), boxes, TABLE_POSE, TABLE_SIZE)
    assert first.success, first.message
    second = planner.plan(first.states[-1], (0.8431, 0.0522, 2.5854, 0.1703), boxes, TABLE_POSE, TABLE_SIZE)
    if second.success:
        _, X_fine, _ = second.resampled(0.01)
        gap = Boxes.of(boxes[1:]).signed_distance(planner.cover.centres_np(X_fine)) - planner.cover.r[None, :, None]
        assert gap.min() > -VIOLATION_TOL
    else:  # refusing it is right too, but say why
        assert "violation" in second.message or "misses" in second.message, second.message


def test_base_controls_change_no_faster_than_the_base_can_accelerate(world):
    """Consecutive (u_r, u_psi), the first from rest, differ by at most WipeOcp.base_acceleration x
    min(dt, base_ramp_time): a real base ramps (the sim's at 1.5 m/s², 3 rad/s²). From this start
    the OCP without the bound changed u_r at 1.6 m/s² per step; elsewhere it reversed the base
    from +0.6 to -0.14 m/s at one knot, the base lagged 9 cm and the pad dropped onto the table in
    transit; with the bound over whole steps of 1.4 s the yaw rate still reversed from -0.8 to
    +0.8 rad/s at a knot."""
    planner = default_planner()
    start = np.r_[0.0, 0.0, -np.pi / 2, HOME_ARM_Q]
    r = plan_wipe(start, (0.5, 0.12, np.pi / 2, 0.3), obstacles(world), TABLE_POSE)
    assert r.success, r.message
    ocp = planner.ocp()
    change = np.abs(np.diff(np.vstack([np.zeros(2), r.controls[:, :2]]), axis=0))
    bound = np.asarray(ocp.base_acceleration) * np.minimum(np.diff(r.times), ocp.base_ramp_time)[:, None]
    assert np.all(change <= bound + 1e-3 * ocp.base_ramp_time), (change / bound).max(axis=0)


def test_the_reachability_test_agrees_with_the_base_placement(world):
    """reachable() is place_base's reach and collision test: over random wipes in the scene with
    its chairs, a wipe is reachable exactly where place_base finds a pose or fails only its route;
    and the wipe across the middle is not."""
    from wipe_trajopt.reference import place_base, reachable

    planner = default_planner()
    boxes = _scene_boxes(world)
    v, w = planner.chain.velocity[0], planner.chain.velocity[2]
    rng = np.random.default_rng(4)
    verdicts = []
    for _ in range(40):
        wipe = (*rng.uniform(0, 1, 2), rng.uniform(0, 2 * np.pi), rng.uniform(0.05, 0.6))
        plan = place_base(wipe, TABLE_POSE, TABLE_SIZE, boxes, STATE[:3], planner.geo, v, w, planner.params)
        placed = not isinstance(plan, dict) or plan["route"] > 0
        assert reachable(wipe, TABLE_POSE, TABLE_SIZE, boxes, planner.geo, planner.params) == placed
        verdicts.append(placed)
    assert 0 < sum(verdicts) < len(verdicts)
    assert not reachable((0.1, 0.5, 0.0, 0.8), TABLE_POSE, TABLE_SIZE, boxes, planner.geo)


# Two wipes of `benchmarks/bench_trajopt.py`-like scenes (chairs and the bin as boxes) that pass
# the reachability test and that trajopt used to refuse ("tool misses the wipe by 0.26 / 0.40 m").
BIN = ((0.835, 0.6, 0.275), (0.3, 0.3, 0.55), 0.0)
TABLE = ((1.1, 0.0, 0.375), (1.0, 1.0, 0.75), 0.0)


def _chairs(*poses):
    return [TABLE, *(((x, y, 0.455), (0.42, 0.42, 0.91), yaw) for x, y, yaw in poses), BIN]


def test_base_goal_yaw_continues_the_route(world):
    """The base pose the plan drives to has the yaw its route arrives at, not that yaw wrapped to
    (-pi, pi]: a goal 2 pi away from the route's end made the OCP spin the base a whole turn and
    the pad missed the wipe (0.40 m, the second regression case below)."""
    from wipe_trajopt.reference import place_base

    planner = default_planner()
    boxes = _scene_boxes(world)
    v, w = planner.chain.velocity[0], planner.chain.velocity[2]
    rng = np.random.default_rng(7)
    for yaw0 in (-2 * np.pi, -np.pi, 3.0, np.pi, 5.0):
        for _ in range(5):
            wipe = (*rng.uniform(0.1, 0.9, 2), rng.uniform(0, 2 * np.pi), 0.1)
            plan = place_base(
                wipe, TABLE_POSE, TABLE_SIZE, boxes, np.r_[0.0, 0.0, yaw0], planner.geo, v, w, planner.params
            )
            if isinstance(plan, dict):
                continue
            assert plan.goal[2] == pytest.approx(plan.route_poses[-1, 2])
            assert plan.wipe_end[2] == pytest.approx(plan.goal[2])


@pytest.mark.parametrize(
    "start, wipe, chairs",
    [
        ((0.0, 0.0, 0.0), (0.2382, 0.9377, 5.0016, 0.3019), ((1.8632, 0.0502, 2.9244), (1.1624, -0.7775, 1.3184))),
        ((0.0, 0.0, 0.0), (0.7457, 0.2597, 2.4242, 0.1039), ((1.3662, 0.8484, -1.4997), (1.1045, -0.7824, 1.5423))),
    ],
)
def test_reachable_wipes_that_used_to_be_refused_are_planned(start, wipe, chairs):
    from wipe_trajopt.planner import obstacle_boxes
    from wipe_trajopt.reference import reachable

    planner = default_planner()
    boxes = _chairs(*chairs)
    assert reachable(wipe, TABLE_POSE, TABLE_SIZE, obstacle_boxes(boxes, TABLE_POSE, TABLE_SIZE), planner.geo)
    r = planner.plan(np.r_[start, HOME_ARM_Q], wipe, boxes, TABLE_POSE, TABLE_SIZE)
    assert r.success, r.message


def test_guess_ik_from_the_stowed_arm_reaches_the_pose_above_the_wipe():
    """From the stowed posture (turned back) the guess IK ended at joint limits with the pad 3-7 cm
    off its target; started also from the forward-reaching seed it lands on it."""
    planner = default_planner()
    boxes = obstacle_boxes_of(_chairs((1.8632, 0.0502, 2.9244), (1.1624, -0.7775, 1.3184)))
    start, _, R = wipe_poses((0.2382, 0.9377, 5.0016, 0.3019), TABLE_POSE)
    target = start + np.r_[0.0, 0.0, planner.params.hover]
    base = np.array([0.23, 0.0, 0.0])
    q = planner.ik(base, target, R, HOME_ARM_Q, boxes, seeds=[planner._reaching(base, target)])
    p_e, _ = planner.tool_pose(np.r_[base, q])
    assert np.linalg.norm(np.array(p_e).ravel() - target) < 0.01
    assert np.all(np.abs(q - planner.chain.lower[3:]) > 1e-3) and np.all(np.abs(q - planner.chain.upper[3:]) > 1e-3)


def obstacle_boxes_of(boxes):
    from wipe_trajopt.planner import obstacle_boxes

    return obstacle_boxes(boxes, TABLE_POSE, TABLE_SIZE)


def test_base_poses_whose_arm_must_reach_past_a_chair_are_not_candidates():
    """A wipe beside a chair at the table's east side (crumbs seed 10: refused in the graph from
    every pose tried): without the arm's clearance some candidate base poses have the straight
    line from the shoulder to a wipe end pass within 8 cm of the chair's box, and the wipe passes
    the reachability test; with it, it does not. A wipe the arm reaches clear of the chairs keeps
    its poses."""
    from dataclasses import replace

    from wipe_trajopt.planner import obstacle_boxes
    from wipe_trajopt.reference import (
        CANDIDATE_TESTS,
        _arm_lines,
        _base_poses,
        onto_table,
        reachable,
        rotz,
        wipe_poses,
    )

    planner = default_planner()
    chairs = ((1.93, -0.14, np.pi), (1.18, -0.76, np.radians(100)))
    boxes = obstacle_boxes(
        [(c, (s[0] + 0.1, s[1] + 0.1, s[2]), y) for c, s, y in _chairs(*chairs)[1:]], TABLE_POSE, TABLE_SIZE
    )  # grown by the planner's 5 cm margin, the table from its pose
    lenient = replace(planner.params, arm_clearance=-np.inf)

    def clearances(wipe, params):
        start, end, _ = wipe_poses(onto_table(wipe, TABLE_SIZE, planner.params.pad_half_width), TABLE_POSE)
        found = _base_poses(wipe, TABLE_POSE, TABLE_SIZE, boxes, planner.geo, params, dict.fromkeys(CANDIDATE_TESTS, 0))
        return [
            boxes.signed_distance(
                _arm_lines(b[None], b_end[None], (rotz(b[2])[:2, :2] @ planner.geo.shoulder[:2])[None], start, end)
            )[0, :, 1:].min()
            for _, _, b, b_end, _, _ in found
        ]

    beside_chair = (0.91, 0.19, 2.84, 0.28)
    assert min(clearances(beside_chair, lenient)) < planner.params.arm_clearance
    assert reachable(beside_chair, TABLE_POSE, TABLE_SIZE, boxes, planner.geo, lenient)
    assert not reachable(beside_chair, TABLE_POSE, TABLE_SIZE, boxes, planner.geo, planner.params)
    clear = (0.4, 0.6, np.pi / 2, 0.3)
    kept = clearances(clear, planner.params)
    assert kept and min(kept) >= planner.params.arm_clearance


#: Crumbs seed 82's chairs and bin grown by the planner's 5 cm margin: only the table's -x side is free.
SEED_82_BOXES = [
    ((1.292, -0.772, 0.455), (0.52, 0.52, 0.91), 1.523),
    ((1.944, -0.11, 0.455), (0.52, 0.52, 0.91), 3.04),
    ((0.835, 0.6, 0.275), (0.4, 0.4, 0.55), 0.0),
]


def test_a_wipe_the_arm_reaches_only_low_over_the_tables_edge_fails_the_reach_test():
    """Seed 82's push 0.54 m in from the free side: the shoulder-wrist distance passes (<= 0.95 of
    the stretched arm), but the two-link arm comes within 1 cm of the table's edge, and the
    optimizer stops the pad 4 cm short; the table clearance rejects it. A push 10 cm nearer the
    side keeps its base poses and is planned."""
    from dataclasses import replace

    from wipe_trajopt.planner import obstacle_boxes
    from wipe_trajopt.reference import reachable

    planner = default_planner()
    boxes = obstacle_boxes(SEED_82_BOXES, TABLE_POSE, TABLE_SIZE)
    lenient = replace(planner.params, table_clearance=-np.inf)
    far, near = (0.54, 0.3, np.pi / 2, 0.105), (0.44, 0.3, np.pi / 2, 0.105)
    assert reachable(far, TABLE_POSE, TABLE_SIZE, boxes, planner.geo, lenient)
    assert not reachable(far, TABLE_POSE, TABLE_SIZE, boxes, planner.geo, planner.params)
    assert reachable(near, TABLE_POSE, TABLE_SIZE, boxes, planner.geo, planner.params)
    state = np.r_[0.23, -0.11, 0.0, CARRY_ARM_Q]  # beside the free side
    strict = planner.params
    try:
        planner.params = lenient
        missed = plan_wipe(state, far, SEED_82_BOXES, TABLE_POSE, table_size=TABLE_SIZE)
    finally:
        planner.params = strict
    assert not missed.success and "misses the wipe" in missed.message
    refused = plan_wipe(state, far, SEED_82_BOXES, TABLE_POSE, table_size=TABLE_SIZE)
    assert not refused.success and "table clearance" in refused.message
    planned = plan_wipe(state, near, SEED_82_BOXES, TABLE_POSE, table_size=TABLE_SIZE)
    assert planned.success, planned.message


#: Crumbs seed 87's chairs and bin grown by the planner's 5 cm margin: a chair against the +x side.
SEED_87_BOXES = [
    ((1.867, -0.008, 0.455), (0.52, 0.52, 0.91), 3.104),
    ((1.116, -0.769, 0.455), (0.52, 0.52, 0.91), 1.572),
    ((0.835, 0.6, 0.275), (0.4, 0.4, 0.55), 0.0),
]


def test_a_push_from_beside_a_chair_is_moved_off_its_box_and_planned():
    """Seed 87's push from the table's +x edge, 4 cm from the chair's box: the pad's spheres lie in
    the box at its start, and the optimizer stopped the pad 3.3 cm short there; moved off the box
    (``clear_of_boxes``), it is planned, and the pad wipes the moved path."""
    from wipe_trajopt.planner import obstacle_boxes
    from wipe_trajopt.reference import clear_of_boxes, onto_table

    planner = default_planner()
    boxes = obstacle_boxes(SEED_87_BOXES, TABLE_POSE, TABLE_SIZE)
    push = (0.962, 0.809, 3.557, 0.327)
    on = onto_table(push, TABLE_SIZE, planner.params.pad_half_width)
    start, _, R = wipe_poses(on, TABLE_POSE)
    pad = start + planner.geo.pad[:, :3] @ R.T
    assert np.min(boxes.signed_distance(pad)[:, 1:] - planner.geo.pad[:, 3:]) < -0.03
    moved, gap = clear_of_boxes(push, TABLE_POSE, TABLE_SIZE, boxes, planner.geo, planner.params)
    assert gap >= planner.params.pad_clearance - 1e-6 and 0.02 < np.hypot(moved[0] - on[0], moved[1] - on[1]) < 0.06
    result = plan_wipe(np.r_[0.0, 0.0, 0.0, CARRY_ARM_Q], push, SEED_87_BOXES, TABLE_POSE, table_size=TABLE_SIZE)
    assert result.success, result.message
    t0, t1 = result.contact_window
    wiping = result.states[(result.times >= t0 - 1e-6) & (result.times <= t1 + 1e-6)]
    tool = np.array([np.asarray(planner.tool_pose(x)[0]).ravel()[:2] for x in wiping])
    start, end, _ = wipe_poses(moved, TABLE_POSE)
    u = (end - start)[:2] / np.linalg.norm((end - start)[:2])
    s = np.clip((tool - start[:2]) @ u, 0.0, moved[3])
    assert np.max(np.linalg.norm(tool - (start[:2] + s[:, None] * u), axis=1)) < CONTACT_TOL  # on the moved path


def test_obstacle_boxes_are_cut_at_the_table_footprint():
    """A perceived chair box reaching over the table's edge loses what is over the footprint (and
    no more, when it is square to the edge); a box beside the table is kept as it is."""
    from wipe_trajopt.planner import obstacle_boxes

    x0, y0, _, _ = TABLE_POSE
    w, h = TABLE_SIZE
    straddling = ((x0 + 0.3, y0 + h + 0.1, 0.45), (0.55, 0.5, 0.9), 0.0)  # 15 cm over the +y edge
    yawed = ((x0 - 0.12, y0 + 0.5, 0.45), (0.5, 0.55, 0.9), 0.2)  # over the -x edge, turned
    beside = ((x0 + w + 0.4, y0 + 0.5, 0.45), (0.5, 0.5, 0.9), 0.1)
    boxes = obstacle_boxes([straddling, yawed, beside], TABLE_POSE, TABLE_SIZE)
    u, v = np.meshgrid(np.linspace(0, w, 41), np.linspace(0, h, 41))
    top = np.c_[x0 + u.ravel(), y0 + v.ravel(), np.full(u.size, 0.5)]
    assert boxes.signed_distance(top)[:, 1:].min() >= -1e-9  # nothing of them over the footprint
    np.testing.assert_allclose(boxes.size[1], (0.55, 0.35, 0.9))  # cut by the 15 cm only
    np.testing.assert_allclose(boxes.c[1], (x0 + 0.3, y0 + h + 0.175, 0.45))
    assert boxes.size[2, 0] < 0.5 and boxes.size[2, 1] == pytest.approx(0.55)  # the yawed one, along its x
    np.testing.assert_allclose(boxes.c[3], beside[0])
    np.testing.assert_allclose(boxes.size[3], beside[1])


def test_ik_guess_keeps_the_arm_out_of_a_box(world):
    """The guess IK also keeps the arm's spheres out of the other boxes: a box put where the
    answer without it has its highest sphere moves the arm out, the pad still within CONTACT_TOL."""
    from wipe_trajopt.reference import Boxes

    planner = default_planner()
    table = _scene_boxes(world)
    table = Boxes(table.c[:1], table.size[:1], table.yaw[:1])
    start, _, R = wipe_poses((0.3, 0.6, 0.0, 0.1), TABLE_POSE)
    base = np.array([TABLE_POSE[0] - 0.37, TABLE_POSE[1] + 0.5, 0.0])
    free = planner.ik(base, start, R, HOME_ARM_Q, table)
    C = planner.cover.centres_np(np.r_[base, free][None])[0]
    arm = np.array([planner.chain.frame_home(link)[1] > 3 for link in planner.cover.links])
    elbow = int(np.flatnonzero(arm)[np.argmax(C[arm, 2])])  # the highest arm sphere
    box = (C[elbow], np.full(3, 0.06), 0.0)
    boxes = Boxes.of([(table.c[0], table.size[0], table.yaw[0]), box])
    assert boxes.signed_distance(C)[elbow, 1] < 0  # the free answer is in the box
    q = planner.ik(base, start, R, HOME_ARM_Q, boxes)
    C = planner.cover.centres_np(np.r_[base, q][None])[0]
    assert (boxes.signed_distance(C)[arm, 1] - planner.cover.r[arm]).min() > -0.01
    p_e, _ = planner.tool_pose(np.r_[base, q])
    assert np.linalg.norm(np.array(p_e).ravel() - start) < CONTACT_TOL


def test_a_long_route_is_driven_first_then_planned_from_the_staging_pose(world):
    """From the table's far side, the base drives around it with the arm raised (trapezoidal
    speeds, eq. 6 exact for the held controls), lowers the arm as it reaches the staging pose, and the OCP
    plans the wipe from there: one trajectory, clear of the chairs, the pad on the wipe."""
    from wipe_trajopt.planner import DRIVE_FIRST, READY_ARM_Q
    from wipe_trajopt.reference import Boxes

    start = np.r_[TABLE_POSE[0] + 0.5, TABLE_POSE[1] + TABLE_SIZE[1] + 0.8, -np.pi / 2, READY_ARM_Q]
    wipe = (0.25, 0.3, -np.pi / 2, 0.2)
    r = plan_wipe(start, wipe, obstacles(world), TABLE_POSE)
    assert r.success, r.message
    assert r.profile["drive"] > DRIVE_FIRST
    assert r.contact_window[0] > r.profile["drive"]
    dt = np.diff(r.times)
    pred = np.array([unicycle_step(xk, uk, h) for xk, uk, h in zip(r.states[:-1], r.controls, dt)])
    assert np.abs(pred - r.states[1:]).max() < 1e-4
    planner = default_planner()
    v = planner.chain.velocity  # the URDF's limits: base_x's is the forward speed
    assert np.all(np.abs(r.controls[:, 0]) <= v[0] + 1e-6) and np.all(np.abs(r.controls[:, 1:]) <= v[2:] + 1e-6)
    drive = r.times <= r.profile["drive"]
    np.testing.assert_allclose(r.states[drive][-1, 3:], READY_ARM_Q, atol=1e-6)
    moving = np.flatnonzero(np.abs(r.controls[drive[:-1]][:, :2]).max(1) > 1e-9)
    assert r.profile["drive"] - r.times[moving[-1] + 1] < 0.15  # the arm lowered as the base arrives, not after
    _, X_fine, _ = r.resampled(0.02)
    boxes = Boxes.of(obstacles(world)[1:])
    gap = boxes.signed_distance(planner.cover.centres_np(X_fine)) - planner.cover.r[None, :, None]
    assert gap.min() > -VIOLATION_TOL
    for x in r.states[drive][::5]:
        assert not colliding_pairs(world, x)
    k0 = int(np.argmin(np.abs(r.times - r.contact_window[0])))
    p_e, _ = planner.tool_pose(r.states[k0])
    assert np.linalg.norm(np.array(p_e).ravel() - wipe_poses(wipe, TABLE_POSE)[0]) < CONTACT_TOL


def test_a_route_behind_the_base_is_driven_backwards_where_that_is_quicker(world):
    """The base beyond the table's +y side facing +x, its route around the -x end behind it: it
    backs along the route instead of turning round first, and reaches the staging pose sooner
    than the same drive forwards (``drive_backwards`` off), as collision-free."""
    from dataclasses import replace

    from wipe_trajopt.planner import READY_ARM_Q
    from wipe_trajopt.reference import Boxes

    start = np.r_[TABLE_POSE[0] + 0.5, TABLE_POSE[1] + TABLE_SIZE[1] + 0.8, 0.0, READY_ARM_Q]
    wipe = (0.25, 0.3, -np.pi / 2, 0.2)
    planner = default_planner()
    saved = planner.params
    try:
        planner.params = replace(saved, drive_backwards=False)
        forwards = planner.plan(start, wipe, obstacles(world), TABLE_POSE, TABLE_SIZE)
        planner.params = replace(saved, drive_backwards=True)
        r = planner.plan(start, wipe, obstacles(world), TABLE_POSE, TABLE_SIZE)
    finally:
        planner.params = saved
    assert r.success and forwards.success, (r.message, forwards.message)
    drive = r.times[:-1] < r.profile["drive"] - 1e-9
    assert r.controls[drive, 0].min() < -0.3  # backing at speed along the route
    assert r.profile["drive"] < forwards.profile["drive"] - 1.0
    _, X_fine, _ = r.resampled(0.02)
    boxes = Boxes.of(obstacles(world)[1:])
    gap = boxes.signed_distance(planner.cover.centres_np(X_fine)) - planner.cover.r[None, :, None]
    assert gap.min() > -VIOLATION_TOL


def test_drive_time_is_short_beside_the_wipe_and_long_from_the_far_side(world):
    """The drive-time estimate of the selection: a wipe by the side the base stands at takes no
    long drive; the same wipe from the opposite side drives around the table; off reach: inf."""
    from wipe_trajopt.reference import drive_time

    planner = default_planner()
    boxes = _scene_boxes(world)
    v, w = planner.chain.velocity[0], planner.chain.velocity[2]
    x0, y0, _, _ = TABLE_POSE
    wipe = (0.2, 0.5, np.pi / 2, 0.2)  # by the table's -x side
    near = np.array([x0 - 0.45, y0 + 0.5, 0.0])
    far = np.array([x0 + TABLE_SIZE[0] + 0.6, y0 + 0.5, np.pi])
    t_near = drive_time(wipe, TABLE_POSE, TABLE_SIZE, boxes, planner.geo, near, v, w, planner.params)
    t_far = drive_time(wipe, TABLE_POSE, TABLE_SIZE, boxes, planner.geo, far, v, w, planner.params)
    assert t_near < 0.5 * t_far
    assert t_far > (TABLE_SIZE[0] + 1.0) / v  # around the table, not through it
    assert (
        drive_time((0.1, 0.5, 0.0, 0.8), TABLE_POSE, TABLE_SIZE, boxes, planner.geo, near, v, w, planner.params)
        == np.inf
    )


def test_miss_where_names_the_part_of_the_wipe_the_pad_misses():
    from wipe_trajopt.planner import miss_where

    assert miss_where([0.09, 0.05, 0.004]) == "at its start"
    assert miss_where([0.004, 0.005, 0.057]) == "at its end"
    assert miss_where([0.004, 0.04, 0.005]) == "along it"


def test_a_wipe_from_beside_a_chair_plans_whole_and_without_its_start():
    """A request of the spills demo (seed 20) that the optimizer refused at every length with the
    start kept ("misses the wipe at its start"): a wipe from the +y edge beside a chair, reached
    from the -x side. Moved off the chair's box (``clear_of_boxes``) it plans whole; so does its
    last 60 % (the loop's first retry, wipe_planner.loop)."""
    state = np.array([2.32447, -0.00236, -3.11116, -0.09479, 0.90283, -0.18942, -0.67558, 0.20777, 1.17819, -0.17265])
    boxes = [
        (np.array([0.835, 0.66, 0.275]), np.array([0.41, 0.4, 0.55]), 0.0),
        (np.array([0.9411, -0.7567, 0.455]), np.array([0.5415, 0.5319, 0.91]), 0.2478),
        (np.array([1.38, 0.76, 0.455]), np.array([0.54, 0.54, 0.91]), 0.0),
    ]
    x, y, theta, length = 0.42244, 0.9988, 4.64498, 0.53796
    planner = default_planner()
    r = planner.plan(state, (x, y, theta, length), boxes, TABLE_POSE, TABLE_SIZE)
    assert r.success, r.message
    skip = 0.4 * length
    tail = (x + skip * np.cos(theta), y + skip * np.sin(theta), theta, 0.6 * length)
    r = planner.plan(state, tail, boxes, TABLE_POSE, TABLE_SIZE)
    assert r.success, r.message


@pytest.mark.timeout(60)
def test_a_start_beyond_the_workspace_is_refused_before_any_work():
    """Before, a base 1e6 m off drove a 2e7-step route to the table for minutes."""
    t = time.perf_counter()
    r = plan_wipe(np.r_[1e6, 0.0, 0.0, HOME_ARM_Q], WIPE, [], TABLE_POSE)
    assert not r.success and "beyond workspace_radius 10.0 m" in r.message and r.message.startswith("bad request")
    assert time.perf_counter() - t < 1.0


def test_a_plan_past_its_wall_time_budget_returns_unsuccessful_soon_after_it():
    default_planner().ocp()  # built once, before any plan
    t = time.perf_counter()
    r = plan_wipe(FAR, WIPE, [], TABLE_POSE, budget=PlanBudget(wall_time=1.0))
    elapsed = time.perf_counter() - t
    assert not r.success and r.message.startswith("out of budget") and "over its 1.0 s" in r.message, r.message
    assert elapsed < 1.0 + 4.0  # the budget and at most one more solver call (150 iterations of ~10-20 ms)
    assert r.solve_time == pytest.approx(elapsed, abs=0.1)


def test_a_plan_past_its_iteration_budget_returns_unsuccessful():
    r = plan_wipe(FAR, WIPE, [], TABLE_POSE, budget=PlanBudget(iterations=60))
    assert not r.success and "solver iterations, over its 60" in r.message, r.message
    assert 60 <= sum(r.profile["iterations"]) < 60 + 150  # one solver call may run to its max_iter


def test_a_warm_start_that_fails_is_dropped_and_the_same_base_pose_solved_cold(world):
    planner = default_planner()
    other = planner.plan(STATE, (0.2, 0.7, 0.0, 0.5), obstacles(world), TABLE_POSE, TABLE_SIZE)
    assert other.success, other.message
    r = planner.plan(STATE, WIPE, obstacles(world), TABLE_POSE, TABLE_SIZE, warm_start=other)
    assert "warm_failed" in r.profile  # from another wipe's plan the solve failed,
    assert r.success and r.profile["base_tries"] == 1, r.message  # from the cold guess it did not
