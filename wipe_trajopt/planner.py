"""``plan_wipe``: one WipeAction -> a whole-body, collision-free trajectory (paper §V, eq. 10).

Steps: check the request; add the table as an obstacle box; place the base beside the table and
route it there (``reference``); build the pose reference; an initial guess (the base on its
route, the arm by small IK solves at the knots near the table, linearly in between), cheaper
and much better than zero controls; fill the OCP's rows of eqs. (8)-(9), at the knots and
half-way between them, with the facet j* of eq. (9) and the pair directions at the guess; solve
(fatrop); then check every constraint on the result, every sphere against every box and every
listed pair, at the knots and half-way between them (the boxes also at the BETWEEN points of
each step, along the motion the controller is given), and while any is violated, or the pad
misses the wipe, re-select facets and directions at the new iterate (the paper's outer rounds)
and solve again, warm-started. A plan that violates a constraint by more than 1e-3, or leaves
the pad off the wipe, is never a success; nor is one that runs past its PlanBudget (wall time,
solver iterations), checked before each solver call, IK solve and drive step."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np

from wipe_sim.robot import READY_ARM_Q

from .kinematics import JOINT_NAMES, TOOL_FRAME, Chain, tool_pose_function
from .ocp import NU, NX, OcpWeights, Slots, SolverOptions, WipeOcp, control_bounds, unicycle_step
from .reference import (
    BaseGeometry,
    BasePlan,
    Boxes,
    Reference,
    ReferenceParams,
    T_world_base,
    T_world_table,
    base_plans,
    base_route,
    build_reference,
    clear_of_boxes,
    pose_path,
    rotz,
)
from .spheres import SphereCover, sphere_cover
from .validate import WORKSPACE_RADIUS
from .validate import box as valid_box
from .validate import start_state as valid_start_state
from .validate import wipe as valid_wipe

VIOLATION_TOL = 1e-3
#: Solver rounds at most, each with the rows and facets re-selected at the previous solution.
OUTER_ROUNDS = 6
#: A feasible round that leaves the pad off the wipe is followed by another only while the pad's
#: distance from the wipe shrinks below this fraction of the previous feasible round's.
STALL_RATIO = 0.8
#: Rows of eqs. (8)-(9) whose gap at the current iterate exceeds this are left out of that round.
PRUNE_DISTANCE = np.inf
#: Extra padding of eq. (9)'s rows, for the motion between knots (the exact check uses r_i).
KNOT_MARGIN = 0.02
#: Speed at which sphere pairs that overlap in the start state must separate (m/s).
SEPARATION_SPEED = 0.1
#: Allowed sinking of the pad's spheres into the table top (the pad must touch it).
CONTACT_SINK = 0.005
#: Largest tilt of the pad from flat while it is near the table (rad).
MAX_TILT = np.deg2rad(15.0)
#: ... and while it wipes: pressed tilted, one edge of the pad digs into the top (pitch is free in
#: the cost, eq. 7 read as in §VI, and the optimizer used the full 15° to reach farther).
MAX_TILT_WIPING = np.deg2rad(8.0)
#: Points of each step (sixteenths), as fractions of it, at which the check also evaluates eq. (9) along the
#: motion the held controls produce (the base's arc, the arm linear): the OCP's rows sit at the
#: knots and half-way only, and between them a plan's pad once went 2.8 cm into a chair's
#: backrest (found executing the benchmark's plans in PyBullet). A violation found here pads the
#: nearest row (knot or half-way) in the next outer round. Eq. (8)'s pairs are checked at the
#: knots and half-way only: between them listed pairs came up to ~1 cm closer, inside the 1 cm
#: margin every sphere has over its link's surface, and checking them too cost a second outer
#: round in a quarter of the plans.
BETWEEN = np.array([f for f in np.arange(1, 16) / 16 if f != 0.5])
#: Base poses (best first, ``reference.base_plans``) the OCP is solved from until one plan succeeds.
BASE_TRIES = 2
#: Largest tool position error in the contact phase of a successful plan (m).
CONTACT_TOL = 0.03
#: Weight of the guess IK's penalty on arm spheres sunk into the table top (per m^2).
IK_TABLE_WEIGHT = 1e4
#: Boxes besides the table the guess IK keeps its arm spheres clear of (the nearest ones; perception
#: reports two to four).
IK_BOXES = 6
#: Wall seconds one guess IK solve may take (IPOPT's max_wall_time; a solve takes milliseconds).
IK_WALL_TIME = 1.0


#: A route that drives longer than this (s) is driven first, the arm carried in CARRY_ARM_Q, to
#: the route's staging pose; the OCP then plans the wipe from there (docs/decisions.md).
DRIVE_FIRST = 3.0
#: Accelerations of that drive's trapezoidal speed profiles (m/s^2, rad/s^2; the sim's base allows
#: 1.5 and 3.0) and its sampling step (s).
DRIVE_ACCELERATION = (1.0, 2.0)
DRIVE_STEP = 0.1
#: Radius of the arcs that round the route's corners on that drive (m): a 90 degree corner of a
#: route around the table then cuts 12 cm into the inflated corner (the turn in place, where the
#: arcs collide).
CORNER_RADIUS = 0.3
#: The arm raised over the base for that drive: beyond the base's 0.40 m radius every sphere of it
#: is above 1.3 m (chairs' backrests: 0.91 m), and no listed pair is nearer than 2.5 cm.
CARRY_ARM_Q = np.array([0.0, -0.4, 0.0, -1.1, 0.0, 1.2, 0.0])


def miss_where(errors) -> str:
    """Where along the wipe the pad's largest miss is, from the errors at its contact knots (start first)."""
    k = int(np.argmax(errors))
    return "at its start" if k == 0 else "at its end" if k == len(errors) - 1 else "along it"


@dataclass(frozen=True)
class PlanBudget:
    """What one plan may spend over all its base poses and outer rounds. Checked before each
    solver call, IK solve and drive step; one fatrop call runs on to its ``max_iter`` unless the
    node's ``kill_after`` ends it."""

    wall_time: float = 16.0
    """Wall-clock seconds."""
    iterations: int = 1500
    """Solver iterations, all calls together."""
    kill_after: float = 4.0
    """Seconds past ``wall_time`` after which the node kills the plan's solver process and answers
    out of budget (``wipe_trajopt.worker``: one fatrop call cannot be interrupted)."""


class OutOfBudget(Exception):
    """A plan ran past its PlanBudget; the message says which part and where."""


class _Meter:
    """One plan's clocks: CPU seconds charged to its steps in ``profile`` (:meth:`lap`), its wall
    time and solver iterations held to a PlanBudget (:meth:`check`)."""

    def __init__(self, budget: PlanBudget, profile: dict):
        self.budget, self.profile = budget, profile
        self.t0, self.cpu0 = time.perf_counter(), time.process_time()
        self.cpu, self.iterations = self.cpu0, 0

    def lap(self, step: str) -> None:
        now = time.process_time()
        self.profile[step] += now - self.cpu
        self.cpu = now

    def elapsed(self) -> tuple[float, float]:
        """(wall, CPU) seconds since the plan started."""
        return time.perf_counter() - self.t0, time.process_time() - self.cpu0

    def check(self, where: str) -> None:
        """OutOfBudget when the wall time or the iterations are spent."""
        wall = self.elapsed()[0]
        if wall > self.budget.wall_time:
            raise OutOfBudget(f"out of budget: {wall:.1f} s of wall time, over its {self.budget.wall_time} s ({where})")
        if self.iterations >= self.budget.iterations:
            raise OutOfBudget(
                f"out of budget: {self.iterations} solver iterations, over its {self.budget.iterations} ({where})"
            )


@dataclass
class PlanResult:
    success: bool
    message: str
    times: np.ndarray = field(default_factory=lambda: np.zeros(0))
    states: np.ndarray = field(default_factory=lambda: np.zeros((0, NX)))
    controls: np.ndarray = field(default_factory=lambda: np.zeros((0, NU)))
    contact_window: tuple[float, float] = (0.0, 0.0)
    solve_time: float = 0.0
    """Wall-clock seconds of the whole plan_wipe call (base placement, guess, solver rounds, checks)."""
    cpu_time: float = 0.0
    """Process CPU seconds of the same (equals solve_time on an idle machine: all single-threaded)."""
    max_violation: float = float("inf")
    contact_error: float = float("inf")
    iterations: int = 0
    lam_g: np.ndarray | None = None
    profile: dict = field(default_factory=dict)
    """Where the time went: CPU seconds per step (place_base, reference, guess, rows, solve, check),
    solver iterations per outer round and the violation each round's check found, by kind."""

    @property
    def velocities(self) -> np.ndarray:
        """Joint velocities at each knot (K+1, 10): base x/y from the unicycle, the last knot 0."""
        v = np.zeros_like(self.states)
        if len(self.controls):
            u, psi = self.controls, self.states[:-1, 2]
            v[:-1] = np.c_[np.cos(psi) * u[:, 0], np.sin(psi) * u[:, 0], u[:, 1:]]
        return v

    def resampled(self, dt_max: float = 0.1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(times, states, velocities) at most ``dt_max`` apart along the motion the plan's held
        controls produce: the base on its eq. (6) arcs, the arm joints linear. The knots alone are
        up to 1.5 s apart; a controller interpolating them linearly would cut the base's arcs."""
        if len(self.controls) == 0:
            return self.times, self.states, self.velocities
        times, states, vels = [], [], []
        for k, u in enumerate(self.controls):
            t0, dt = self.times[k], self.times[k + 1] - self.times[k]
            for s in np.arange(int(np.ceil(dt / dt_max))) * dt / np.ceil(dt / dt_max):
                x = unicycle_step(self.states[k], u, s)
                times.append(t0 + s)
                states.append(x)
                vels.append(np.r_[np.cos(x[2]) * u[0], np.sin(x[2]) * u[0], u[1:]])
        times.append(self.times[-1])
        states.append(self.states[-1])
        vels.append(np.zeros(NX))
        return np.array(times), np.array(states), np.array(vels)


class Planner:
    """The robot model, sphere cover, IK and OCP solvers, built once from the URDF."""

    def __init__(
        self,
        urdf: str,
        params: ReferenceParams = ReferenceParams(),
        weights: OcpWeights = OcpWeights(),
        options: SolverOptions = SolverOptions(),
        slots: Slots = Slots(),
        budget: PlanBudget = PlanBudget(),
        workspace_radius: float = WORKSPACE_RADIUS,
    ):
        self.budget, self.workspace_radius = budget, workspace_radius
        self.chain = Chain.from_urdf(urdf, JOINT_NAMES)
        self.cover: SphereCover = sphere_cover(self.chain)
        self.tool_pose = tool_pose_function(self.chain, TOOL_FRAME)
        self.params, self.weights, self.options, self.slots = params, weights, options, slots
        self.K = params.K
        # The joint each sphere's link hangs from: the three base joints carry the base's spheres.
        joint = np.array([self.chain.frame_home(link)[1] for link in self.cover.links])
        self.on_base = joint <= 3
        self.geo = self._base_geometry()
        # Every plan ends in the carry posture: the next one then starts from a posture known to
        # clear the base's surroundings (a plan ending where it started drifted the arm's posture
        # over the wipes, and from one such end no later request planned).
        self._T_base_carry = self._tool_T(np.r_[0.0, 0.0, 0.0, CARRY_ARM_Q])
        self._ocp: WipeOcp | None = None
        # Against the table, the spheres of the pad's rigid body (pad, F/T flange, last link) may come
        # within their height above the pad's face of the top, less CONTACT_SINK: the pad must touch
        # it. Their radii over-cover thin discs; the tilt bound MAX_TILT keeps the real flange clear.
        M, _ = self.chain.frame_home(TOOL_FRAME)
        height = np.array([-(np.linalg.inv(M) @ np.r_[c, 1.0])[2] for c in self._home_centres()])
        tool = joint == len(JOINT_NAMES)
        self.r_table = np.where(tool, np.minimum(self.cover.r, height - CONTACT_SINK), self.cover.r)
        self._ik = self._build_ik()

    def _home_centres(self) -> np.ndarray:
        return self.cover.centres_np(np.zeros((1, NX)))[0]

    def _base_geometry(self) -> BaseGeometry:
        S = self.chain.S

        def meet(a, b):  # closest point between joint axes a and b (PoE screws): the joint centre
            pa, pb = np.cross(S[a, :3], S[a, 3:]), np.cross(S[b, :3], S[b, 3:])
            wa, wb = S[a, :3], S[b, :3]
            A = np.array([[wa @ wa, -wa @ wb], [wa @ wb, -wb @ wb]])
            s, t = np.linalg.lstsq(A, [wa @ (pb - pa), wb @ (pb - pa)], rcond=None)[0]
            return 0.5 * (pa + s * wa + pb + t * wb)

        shoulder, elbow, wrist = meet(3, 4), meet(5, 6), meet(8, 9)
        base = self.on_base
        C = self._home_centres()
        M, _ = self.chain.frame_home(TOOL_FRAME)
        reach = float(np.linalg.norm(wrist - shoulder))
        s = (C - shoulder) @ (wrist - shoulder) / reach  # along the stretched (home) arm
        between = ~base & (s > 0) & (s < reach)
        pad = self.cover.indices(TOOL_FRAME)  # the tool frame is the pad link's frame
        return BaseGeometry(
            C[base, :2],
            self.cover.r[base],
            shoulder,
            float(np.linalg.norm(M[:3, 3] - wrist)),
            reach,
            float(np.linalg.norm(elbow - shoulder)),
            np.c_[s[between], self.cover.r[between]],
            np.c_[self.cover.centres[pad], self.cover.r[pad]],
        )

    def _build_ik(self) -> ca.Function:
        """Arm IK for a fixed base: min |p_e - p|^2 + |y_e - y|^2 + reg + a penalty on every sphere
        that sinks into the table top while over its footprint, and on every sphere closer than
        its radius plus KNOT_MARGIN to one of IK_BOXES other boxes (IPOPT, 7 vars, joint limits).
        Without the table's penalty, a far reach put the elbow or the wrist up to 20 cm into the
        table in a third of the failed plans' guesses; without the boxes', the guess's wiping
        posture lay in a chair in a third of the refused plans (docs/decisions.md)."""
        n_par = 3 + 3 + 3 + 3 + 7 + 6 + 7 * IK_BOXES
        q, par = ca.SX.sym("q", 7), ca.SX.sym("par", n_par)
        b, p, y, z, q_reg, table, others = par[:3], par[3:6], par[6:9], par[9:12], par[12:19], par[19:25], par[25:]
        x = ca.vertcat(b, q)
        p_e, R_e = self.tool_pose(x)
        f = (
            1e3 * ca.sumsqr(p_e - p)
            + 1e2 * ca.sumsqr(R_e[:, 1] - y)
            + 1.0 * ca.sumsqr(R_e[:, 2] - z)
            + 1e-2 * ca.sumsqr(q - q_reg)
        )
        # table = (centre x, y, half width, half depth, yaw, top z); the arm's spheres only (not the base's)
        c, s_ = ca.cos(table[4]), ca.sin(table[4])
        P = self.cover.function(x)  # (3, m)
        dx, dy = P[0, :] - table[0], P[1, :] - table[1]
        u, v = c * dx + s_ * dy, -s_ * dx + c * dy
        r = ca.DM(self.r_table + np.where(self.r_table < self.cover.r, 0.0, KNOT_MARGIN)).T
        over = ca.fmin(table[2] - ca.fabs(u), table[3] - ca.fabs(v)) + r  # > 0: over the footprint
        sink = ca.fmax(table[5] + r - P[2, :], 0.0)
        arm = ca.DM((~self.on_base).astype(float)).T
        f += IK_TABLE_WEIGHT * ca.sum2(arm * sink**2 / (1 + ca.exp(-over / 0.01)))
        r_full = ca.DM(self.cover.r + KNOT_MARGIN).T
        for k in range(IK_BOXES):  # box k = (centre xyz, half sizes xyz, yaw): eq. (9)'s distance, penalized
            bc, bh, yaw = others[7 * k : 7 * k + 3], others[7 * k + 3 : 7 * k + 6], others[7 * k + 6]
            c, s_ = ca.cos(yaw), ca.sin(yaw)
            dx, dy, dz = P[0, :] - bc[0], P[1, :] - bc[1], P[2, :] - bc[2]
            qx, qy, qz = ca.fabs(c * dx + s_ * dy) - bh[0], ca.fabs(-s_ * dx + c * dy) - bh[1], ca.fabs(dz) - bh[2]
            outside = ca.sqrt(ca.fmax(qx, 0) ** 2 + ca.fmax(qy, 0) ** 2 + ca.fmax(qz, 0) ** 2 + 1e-8)
            sd = outside + ca.fmin(ca.fmax(qx, ca.fmax(qy, qz)), 0.0)
            f += IK_TABLE_WEIGHT * ca.sum2(arm * ca.fmax(r_full - sd, 0.0) ** 2)
        return ca.nlpsol(
            "ik",
            "ipopt",
            {"x": q, "p": par, "f": f},
            {
                "print_time": False,
                "ipopt": {"print_level": 0, "sb": "yes", "max_iter": 60, "tol": 1e-6, "max_wall_time": IK_WALL_TIME},
            },
        )

    def ik(self, base, p, R, q_reg, table: Boxes, seeds=()) -> np.ndarray:
        """Arm joints putting the tool at (p, R) from ``base``, near ``q_reg``, clear of the top of
        ``table``'s box 0 (a floor box) and of its next IK_BOXES boxes: the best of the solves
        started at ``q_reg`` and ``seeds``."""
        top = np.r_[table.c[0, :2], 0.5 * table.size[0, :2], table.yaw[0], table.c[0, 2] + 0.5 * table.size[0, 2]]
        others = np.tile(np.r_[1e3, 1e3, 1e3, 1e-3, 1e-3, 1e-3, 0.0], IK_BOXES)  # unused slots: far away
        for k in range(min(len(table) - 1, IK_BOXES)):
            others[7 * k : 7 * k + 7] = np.r_[table.c[k + 1], 0.5 * table.size[k + 1], table.yaw[k + 1]]
        best = None
        for q0 in [q_reg, *seeds]:
            sol = self._ik(
                x0=q0,
                p=np.r_[base, p, R[:, 1], R[:, 2], q_reg, top, others],
                lbx=self.chain.lower[3:],
                ubx=self.chain.upper[3:],
            )
            if best is None or float(sol["f"]) < float(best["f"]):
                best = sol
        return np.array(best["x"]).ravel()

    def _reaching(self, base, p) -> np.ndarray:
        """READY_ARM_Q turned at joint 1 towards the point p (world): an IK seed in front of the arm.
        From the stowed posture (turned back) the IK ended at joint limits, the pad 3-7 cm off."""
        d = np.linalg.inv(T_world_base(base))[:2] @ np.r_[p, 1.0] - self.geo.shoulder[:2]
        q = READY_ARM_Q.copy()
        q[0] = np.clip(np.arctan2(d[1], d[0]), self.chain.lower[3], self.chain.upper[3])
        return q

    def ocp(self) -> WipeOcp:
        """The solver, built on first use (a few seconds) and reused by every plan."""
        if self._ocp is None:
            self._ocp = WipeOcp(self.chain, self.cover, self.tool_pose, self.K, self.weights, self.options, self.slots)
        return self._ocp

    # ------------------------------------------------------------------------------ the plan
    def plan(
        self,
        state,
        wipe,
        obstacles,
        table_pose,
        table_size=(1.0, 1.0),
        warm_start: PlanResult | None = None,
        budget: PlanBudget | None = None,
    ) -> PlanResult:
        """The plan of ``wipe`` from ``state`` (see the module's docstring) within ``budget`` (None:
        the planner's). ``warm_start``: a plan of a nearby request; when the solve from it fails,
        the same base pose is solved again from the cold guess."""
        try:
            state, wipe, boxes = self._check(state, wipe, obstacles, table_pose, table_size)
        except ValueError as e:
            return PlanResult(False, f"bad request: {e}")
        profile = {
            "place_base": 0.0,
            "reference": 0.0,
            "guess": 0.0,
            "rows": 0.0,
            "solve": 0.0,
            "check": 0.0,
            "iterations": [],
            "violations": [],
        }
        self.ocp()  # built once, outside any plan's budget
        meter = _Meter(budget or self.budget, profile)
        try:
            result = self._plan(
                state, wipe, obstacle_boxes(boxes, table_pose, table_size), table_pose, table_size, warm_start, meter
            )
        except OutOfBudget as e:
            result = PlanResult(False, str(e), iterations=meter.iterations, profile=profile)
        result.solve_time, result.cpu_time = meter.elapsed()
        return result

    def _plan(self, state, wipe, boxes: Boxes, table_pose, table_size, warm_start, meter: _Meter) -> PlanResult:
        # the pad's path: its width on the table, its spheres off the chairs' boxes
        wipe = clear_of_boxes(wipe, table_pose, table_size, boxes, self.geo, self.params)[0]
        profile = meter.profile
        v_max, w_max = self.chain.velocity[0], self.chain.velocity[2]
        plans = base_plans(wipe, table_pose, table_size, boxes, state[:3], self.geo, v_max, w_max, self.params)
        meter.lap("place_base")
        if isinstance(plans, dict):
            why = ", ".join(f"{n} fail {k}" for k, n in plans.items() if n)
            return PlanResult(
                False,
                f"infeasible: no base pose beside the table reaches the whole wipe with a free route "
                f"to it (of the candidate poses, {why})",
                profile=profile,
            )
        for i, plan in enumerate(plans[:BASE_TRIES]):  # the next base pose where the OCP fails from one
            meter.check(f"before base pose {i + 1}")
            drive = self._drive(state, plan, boxes, meter) if plan.route_times[-1] > DRIVE_FIRST else None
            meter.lap("place_base")
            if drive is None:
                warm = warm_start if i == 0 else None
                result = self._solve(state, wipe, boxes, table_pose, plan, warm, meter)
                if warm is not None and not result.success:  # a warm start that failed is not trusted
                    profile["warm_failed"] = result.message
                    result = self._solve(state, wipe, boxes, table_pose, plan, None, meter)
            else:  # drive to the staging pose, then the OCP from there: the short route staging -> goal
                heading = float(drive[1][-1, 2])
                times, poses = pose_path(
                    [plan.staging, plan.goal[:2]],
                    heading,
                    float(plan.goal[2]),
                    v_max * self.params.base_speed_fraction,
                    w_max * self.params.base_speed_fraction,
                )
                turns = np.r_[0.0, 0.0, poses[-1, 2] - plan.goal[2]]  # the goal's yaw as this drive arrives at it
                local = BasePlan(plan.goal + turns, plan.wipe_end + turns, times, poses, plan.staging)
                result = _after_drive(drive, self._solve(drive[1][-1], wipe, boxes, table_pose, local, None, meter))
            profile["drive"] = 0.0 if drive is None else float(drive[0][-1])
            if result.success:
                break
        result.profile["base_tries"] = i + 1
        return result

    def _solve(self, state, wipe, boxes: Boxes, table_pose, plan: BasePlan, warm_start, meter: _Meter) -> PlanResult:
        """The OCP of eq. (10) from ``state`` with the base placed by ``plan``, in outer rounds."""
        T_base_tool0 = np.linalg.inv(T_world_base(state[:3])) @ self._tool_T(state)
        ref = build_reference(
            T_base_tool0,
            state[:3],
            plan.goal,
            plan.wipe_end,
            plan.route_times,
            plan.route_poses,
            wipe,
            table_pose,
            self.params,
            self._T_base_carry,
        )
        ocp = self.ocp()
        stage = self._stage_parameters(ref, table_pose)
        dt, near, near_mid = stage["dt"], stage["near"], stage["near_mid"]
        meter.lap("reference")
        warm = warm_start is not None and warm_start.states.shape == (self.K + 1, NX)
        if warm:
            X0, U0, lam = warm_start.states.copy(), warm_start.controls.copy(), warm_start.lam_g
            lam = lam if lam is not None and lam.shape == ocp.lbg.shape else None
            X0[0] = state
        else:
            (X0, U0), lam = self._guess(state, ref, boxes, meter), None
        X, U, stats, iters = X0, U0, {}, 0
        t = ref.times
        allow = self._allowance(state, t[1:], boxes)  # at the knots 1..K
        allow_mid = self._allowance(state, 0.5 * (t[:-1] + t[1:]), boxes)  # half-way between knots
        allow_sub = self._allowance(state, (t[:-1, None] + BETWEEN[None] * dt[:, None]).ravel(), boxes)
        extra = [np.zeros_like(a) for a in allow]  # padding added where a knot collided
        extra_mid = [np.zeros_like(a) for a in allow_mid]  # and where a half-way point did
        C, C_mid = self.cover.centres_np(X0)[1:], self.cover.centres_np(0.5 * (X0[:-1] + X0[1:]))
        meter.lap("guess")
        misses = []  # the pad's distance from the wipe after each feasible round
        profile = meter.profile
        for k_round in range(OUTER_ROUNDS):  # outer rounds: rows and facets j* (eq. 9) chosen at the current iterate
            meter.check(f"before solver round {k_round + 1}")
            rows = self._rows(C, boxes, [a - x for a, x in zip(allow, extra)], near)
            mid = self._rows(C_mid, boxes, [a - x for a, x in zip(allow_mid, extra_mid)], near_mid, pad_on_table=True)
            params = ocp.pack(
                state,
                dt=dt,
                p_ref=ref.p_ref,
                y_ref=ref.R_ref[:, :, 1],
                w_p=stage["w_p"],
                z_dir=stage["z_dir"],
                z_min=stage["z_min"],
                **rows,
                **{f"{k}_mid": v for k, v in mid.items()},
            )
            meter.lap("rows")
            X, U, lam, stats = ocp.solve(params, X, U, lam, warm=warm and not profile["iterations"])
            meter.lap("solve")
            iters += int(stats.get("iter_count", 0))
            meter.iterations += int(stats.get("iter_count", 0))
            profile["iterations"].append(int(stats.get("iter_count", 0)))
            C, C_mid = self.cover.centres_np(X)[1:], self.cover.centres_np(0.5 * (X[:-1] + X[1:]))
            at_knots, half_way, between = self._violations_along(
                X, U, C, C_mid, boxes, stage, (allow, allow_mid, allow_sub)
            )
            found = dict(
                zip(
                    ("nlp", "obstacle_knots", "self_knots", "obstacle_half_way", "self_half_way", "obstacle_between"),
                    (
                        ocp.constraint_violation(params, X, U),
                        *(float(v.max(initial=0.0)) for v in at_knots + half_way + between),
                    ),
                )
            )
            profile["violations"].append({k: float(f"{v:.1e}") for k, v in found.items() if v > VIOLATION_TOL})
            violation = max(found.values())
            contact_errors = self._contact_errors(X, ref)
            contact_error = float(np.max(contact_errors))
            meter.lap("check")
            if violation <= VIOLATION_TOL and contact_error <= CONTACT_TOL:
                break
            if violation <= VIOLATION_TOL:  # feasible, the pad off the wipe: rounds re-linearize
                misses.append(contact_error)  # eq. (8)'s half-planes; stop when that stalls
                if len(misses) >= 2 and misses[-1] > STALL_RATIO * misses[-2]:
                    break
            self._pad_violated(extra, extra_mid, at_knots, half_way, between)
        # Success is decided on the plan itself: every constraint within VIOLATION_TOL (checked
        # above on all spheres and boxes) and the pad on the wipe. A solver stopped at its
        # iteration limit short of its optimality tolerance can still return such a plan.
        return PlanResult(
            success=violation <= VIOLATION_TOL and contact_error <= CONTACT_TOL,
            message=_verdict(stats, violation, contact_error, contact_errors),
            times=ref.times,
            states=X,
            controls=U,
            contact_window=ref.contact_window,
            max_violation=violation,
            contact_error=contact_error,
            iterations=iters,
            lam_g=lam,
            profile=profile,
        )

    def _stage_parameters(self, ref: Reference, table_pose) -> dict:
        """Per-knot data of the OCP besides the rows: steps ``dt`` (K,), weights ``w_p``, where the
        pad may touch the top (``near`` at knots 1..K, ``near_mid`` half-way before them) and the
        tilt bounds (``z_dir``, ``z_min``) of eq. (10)'s orientation rows."""
        near_all = np.isin(ref.phase, [1, 2, 3])  # descent, wipe, lift: the pad may touch the top
        near, near_mid = near_all[1:], near_all[:-1] | near_all[1:]
        wiping = ref.phase[1:] == 2
        return {
            "dt": np.diff(ref.times),
            "w_p": np.where(ref.contact, self.weights.w_p_contact, self.weights.w_p),
            "near": near,
            "near_mid": near_mid,
            "z_dir": np.where(near[:, None], -T_world_table(table_pose)[:3, 2], 0.0),
            "z_min": np.where(wiping, np.cos(MAX_TILT_WIPING), np.where(near, np.cos(MAX_TILT), -1.0)),
        }

    def _violations_along(self, X, U, C, C_mid, boxes: Boxes, stage: dict, allowances) -> tuple[list, list, list]:
        """Violations of eqs. (8)-(9) at the knots, half-way between them and at the points
        BETWEEN them (obstacles only): the motion between knots is the straight line in joint
        space the controller interpolates. The pad on the table top is contact, not a violation."""
        allow, allow_mid, allow_sub = allowances
        near, near_mid = stage["near"], stage["near_mid"]
        near_sub = np.repeat(near_mid, len(BETWEEN))
        at_knots = self._gap_violations(C, boxes, allow, near)
        half_way = self._gap_violations(C_mid, boxes, allow_mid, near_mid)
        half_way[0][near_mid[:, None] & (self.r_table < self.cover.r)[None], 0] = 0.0
        C_sub = self.cover.centres_np(self._between(X, U, stage["dt"]))
        between = self._gap_violations(C_sub, boxes, allow_sub, near_sub)[:1]
        between[0][near_sub[:, None] & (self.r_table < self.cover.r)[None], 0] = 0.0
        return at_knots, half_way, between

    def _pad_violated(self, extra, extra_mid, at_knots, half_way, between) -> None:
        """Add padding, in place, to the rows that were violated and to the rows nearest a
        violation between knots, so the next round keeps clear of them."""
        for x, v in zip(extra + extra_mid, at_knots + half_way):
            x += np.where(v > 0, v + KNOT_MARGIN / 4, 0.0)
        for x, x_mid, v in zip(extra, extra_mid, between):
            pad = np.where(v > 0, v + KNOT_MARGIN / 4, 0.0).reshape(self.K, len(BETWEEN), *v.shape[1:])
            x_mid += pad[:, (BETWEEN >= 0.25) & (BETWEEN <= 0.75)].max(axis=1, initial=0.0)
            x[:] += pad[:, BETWEEN > 0.75].max(axis=1, initial=0.0)  # knot k + 1 is row k
            x[:-1] += pad[1:, BETWEEN < 0.25].max(axis=1, initial=0.0)  # knot k >= 1 is row k - 1
            x_mid[0] += pad[0, BETWEEN < 0.25].max(axis=0, initial=0.0)  # knot 0: its step's half-way row

    def _drive(self, state, plan: BasePlan, boxes: Boxes, meter: _Meter):
        """(times (n+1), states (n+1, 10), held controls (n, 9)) driving the base to the plan's
        staging pose, turned towards its goal: first straight back until it can turn in place
        (parked at a table or a chair, a turn swept its corners into it), then the shortest route
        (turn, then drive, trapezoidal speeds; forwards or backwards, whichever is quicker), the
        arm raised to CARRY_ARM_Q meanwhile and lowered to READY_ARM_Q as the base arrives
        (smoothsteps; after it arrived, or left raised, where lowering it sooner collides); None
        where a sphere comes nearer a box, or a listed pair nearer each other, than allowed (the
        OCP then plans the whole route)."""
        if plan.staging is None:
            return None
        geo, inflate = self.geo, self.geo.radius + self.params.clearance
        heading = np.array([np.cos(state[2]), np.sin(state[2])])

        def can_turn(xy):
            return bool(np.all(boxes.signed_distance(np.r_[xy, 0.2]) >= geo.radius + 0.5 * self.params.clearance))

        back = next((d for d in np.arange(0.0, 0.45, 0.05) if can_turn(state[:2] - d * heading)), None)
        if back is None:
            return None
        start = state[:2] - back * heading
        goal = np.asarray(plan.staging, float)
        path = base_route(start, goal, boxes, inflate)
        if path is None:
            return None
        to_goal = plan.goal[:2] - goal
        yaw_goal = float(np.arctan2(to_goal[1], to_goal[0])) if np.linalg.norm(to_goal) > 1e-6 else float(plan.goal[2])
        frac = self.params.drive_speed_fraction
        speeds = (frac * self.chain.velocity[0], frac * self.chain.velocity[2])

        def trapezoid_steps(kind, signed):  # per step: (dt, u_r, u_psi)
            meter.check("drive")
            dt, rate = _trapezoid(abs(signed), speeds[kind], DRIVE_ACCELERATION[kind])
            return [(dt, np.sign(signed) * r, 0.0) if kind == 0 else (dt, 0.0, np.sign(signed) * r) for r in rate]

        backing = trapezoid_steps(0, -back) if back > 0 else []
        rounded_routes, turned_routes = [], []  # forwards and backwards
        if len(path) > 2:  # the same arcs either way: backwards at the reversed speed
            arcs = _rounded_steps(path, speeds[0], speeds[1], DRIVE_ACCELERATION[0], CORNER_RADIUS)
        for sign in (1.0, -1.0) if self.params.drive_backwards else (1.0,):
            _, poses = pose_path(path, float(state[2]), yaw_goal, 1.0, 1.0, reverse=sign < 0)
            turned = list(backing)  # turn in place at every waypoint, drive straight between them
            for p, q in zip(poses[:-1], poses[1:]):
                d, turn = float(np.linalg.norm(q[:2] - p[:2])), float(q[2] - p[2])
                turned += trapezoid_steps(0, sign * d) if d > 1e-6 else trapezoid_steps(1, turn)
            turned_routes.append(turned)
            if len(path) > 2:  # the corners rounded: turn in place only at the route's ends
                first, last_heading = poses[1, 2], poses[-2, 2]
                rounded = backing + trapezoid_steps(1, first - poses[0, 2])
                rounded += [(dt, sign * u, w) for dt, u, w in arcs]
                rounded_routes.append(rounded + trapezoid_steps(1, poses[-1, 2] - last_heading))

        def quicker_first(found):
            return sorted(found, key=lambda steps: sum(step[0] for step in steps))

        # rounded before turn-then-drive; of each, the quicker direction first (backwards saves the
        # turns onto and off a route that starts behind the base)
        routes = quicker_first(rounded_routes) + quicker_first(turned_routes)
        for steps in routes:
            found = self._carry_arm(state, steps, boxes, meter)
            if found is not None:
                return found
        return None

    def _carry_arm(self, state, steps, boxes: Boxes, meter: _Meter):
        """The drive of ``steps`` ((dt, u_r, u_psi) each) with the arm raised to CARRY_ARM_Q and
        lowered to READY_ARM_Q as the base arrives (see :meth:`_drive`), or None where it collides."""

        def arm_time(dq):  # smoothstep at half the joints' speed limits at its peak
            return max(1.0, 1.5 * float(np.max(np.abs(dq) / self.chain.velocity[3:])) / 0.5)

        steps = list(steps)
        t_carry = arm_time(CARRY_ARM_Q - state[3:])
        t_base = sum(step[0] for step in steps)
        if t_base < t_carry:  # the base waits for the arm
            n_wait = int(np.ceil((t_carry - t_base) / DRIVE_STEP - 1e-9))
            steps += [(DRIVE_STEP, 0.0, 0.0)] * n_wait
            t_base += n_wait * DRIVE_STEP
        t_last = arm_time(READY_ARM_Q - CARRY_ARM_Q)
        # the arm lowered to READY_ARM_Q on the drive's last stretch, or after it at the staging
        # pose, or left carried: the first of these that keeps clear
        for t_lower in (max(t_carry, t_base - t_last), t_base, None):  # when the lowering starts
            keys = [(0.0, state[3:]), (t_carry, CARRY_ARM_Q)]
            steps_k = list(steps)
            if t_lower is not None:
                keys += [(t_lower, CARRY_ARM_Q), (t_lower + t_last, READY_ARM_Q)]
                if t_lower + t_last > t_base:  # the base waits at the staging pose for the arm
                    steps_k += [(DRIVE_STEP, 0.0, 0.0)] * int(np.ceil((t_lower + t_last - t_base) / DRIVE_STEP - 1e-9))
            dts = np.array([s[0] for s in steps_k])
            times = np.r_[0.0, np.cumsum(dts)]
            Q = np.empty((len(times), 7))
            for (ta, qa), (tb, qb) in zip(keys[:-1], keys[1:]):
                sig = np.clip((times - ta) / max(tb - ta, 1e-9), 0.0, 1.0)
                Q[times >= ta - 1e-9] = (qa + (3 * sig**2 - 2 * sig**3)[:, None] * (qb - qa))[times >= ta - 1e-9]
            U = np.c_[[s[1:] for s in steps_k], np.diff(Q, axis=0) / dts[:, None]]
            X = [np.r_[state[:3], Q[0]]]
            for k in range(len(dts)):
                meter.check("drive")
                X.append(unicycle_step(X[-1], U[k], dts[k]))
            X = np.array(X)
            X[:, 3:] = Q
            allow = self._allowance(state, times, boxes)
            bad = self._gap_violations(self.cover.centres_np(X), boxes, allow, None)
            if max(float(v.max(initial=0.0)) for v in bad) <= VIOLATION_TOL:
                return times, X, U
        return None

    def _between(self, X, U, dt) -> np.ndarray:
        """States at the BETWEEN fractions of every step (K * len(BETWEEN), 10), step-major, along
        the held controls' motion (eq. 6's arc for the base, the arm linear), as the controller
        is given it (:meth:`PlanResult.resampled`)."""
        return unicycle_step(X[:-1, None], U[:, None], dt[:, None] * BETWEEN[None]).reshape(-1, NX)

    def _contact_errors(self, X, ref: Reference) -> np.ndarray:
        """Distance of the pad from its reference at each knot of the contact phase (m)."""
        p_e = np.array(self.tool_pose.map(self.K)(X[1:].T)[0]).T
        return np.linalg.norm(p_e[ref.contact] - ref.p_ref[ref.contact], axis=1)

    def _tool_T(self, x) -> np.ndarray:
        p, R = self.tool_pose(x)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = np.array(R), np.array(p).ravel()
        return T

    def _guess(self, state, ref: Reference, boxes: Boxes, meter: _Meter):
        """States: the base on its route, the arm by IK at every knot near the table (descent, wipe,
        lift: the pose reference there, each IK started from the previous knot's answer) and
        linearly from the start posture to the first and from the last to CARRY_ARM_Q; controls by
        differences. The solver then starts with the pad on its reference where eq. (7) weighs
        most: with the arm interpolated between three IK postures it took ~40 % more iterations."""
        q0 = state[3:]
        near = np.flatnonzero(np.isin(ref.phase, [1, 2, 3]))  # knots k >= 1 near the table
        Q = np.empty((len(ref.times), 7))
        q = q0
        for i, k in enumerate(near):  # the first also from a forward-reaching seed
            meter.check("guess IK")
            seeds = [self._reaching(ref.base[k], ref.p_ref[k - 1])] if i == 0 else []
            q = Q[k] = self.ik(ref.base[k], ref.p_ref[k - 1], ref.R_ref[k - 1], q, boxes, seeds)
        keys = np.r_[0, near, len(ref.times) - 1]
        keys_q = np.vstack([q0, Q[near], CARRY_ARM_Q])  # the retract ends in the carry posture
        Q = np.stack([np.interp(ref.times, ref.times[keys], keys_q[:, j]) for j in range(7)], axis=1)
        X = np.c_[ref.base, Q]
        X[0] = state
        dt = np.diff(ref.times)[:, None]
        dX = np.diff(X, axis=0) / dt
        u_r = np.cos(X[:-1, 2]) * dX[:, 0] + np.sin(X[:-1, 2]) * dX[:, 1]
        return X, np.clip(np.c_[u_r, dX[:, 2:]], *control_bounds(self.chain))

    def _gaps(self, C: np.ndarray, boxes: Boxes, near=None):
        """Signed gaps of eq. (9) (K, m, B): dist(p_i, box) - r_i, and of eq. (8) (K, P); ``near``
        (K,): the knots where the pad may touch the table top (see :meth:`_r_box`)."""
        i, j = self.cover.pairs.T
        return (
            boxes.signed_distance(C) - self._r_box(len(boxes), near, len(C)),
            np.linalg.norm(C[:, i] - C[:, j], axis=-1) - (self.cover.r[i] + self.cover.r[j]),
        )

    def _allowance(self, state, times, boxes: Boxes):
        """How far below zero each gap may be at the given times: the sphere cover over-approximates
        the links, so the start state itself can overlap (the home posture does); such a pair must
        separate at SEPARATION_SPEED, every other pair must clear from the first knot on."""
        g0 = self._gaps(self.cover.centres_np(state[None]), boxes)
        t = np.asarray(times)[:, None]
        return tuple(
            np.maximum(np.maximum(-g[0], 0.0)[None] - SEPARATION_SPEED * t.reshape((-1,) + (1,) * (g.ndim - 1)), 0.0)
            for g in g0
        )

    def _rows(self, C: np.ndarray, boxes: Boxes, allow, near, pad_on_table: bool = False) -> dict:
        """Fill each knot's rows of eqs. (8)-(9) for the sphere centres C (K, m, 3).

        Eq. (9): each sphere's ``slots.facets`` nearest boxes closer than PRUNE_DISTANCE, each with
        a facet j*(p), as a'p >= e with a = A_j* and
        e = A_j* c + b_j* + r_i + margin, the margin up to KNOT_MARGIN where C leaves room (none for
        the pad on the table). A farther box is left out (a = 0, e = -1): its facet j* may still
        change. The facet: the paper's j*(p) is the one the ray from the box centre c to p crosses
        (the largest |d_j| / h_j in the box frame); here it is the one p lies farthest outside of,
        the largest |d_j| - h_j, which keeps the widest half-space of the box's facets at p. They
        agree on a cube; on the table (1 x 1 x 0.75 m) the ray rule gave a shoulder sphere 10 cm
        beside the edge, below top + r, the top facet: a row the arm cannot meet, the solver failed.
        For the table and the pad's spheres above its top, the top facet. Eq. (8): every listed
        pair, rho = r_i + r_j less the start state's allowance.
        ``pad_on_table``: the pad's spheres get no row against the table (half-way between knots on
        the table the pad is in contact; the check exempts it too).
        """
        K, m = C.shape[:2]
        L = self.slots.facets
        r_box = self._r_box(len(boxes), near, K)  # (K, m, B)
        gap = self._gaps(C, boxes, near)[0]  # (K, m, B)
        A, E = np.zeros((K, m, len(boxes), 3)), np.zeros((K, m, len(boxes)))
        for b in range(len(boxes)):  # facet j* of box b for every sphere and knot
            R, h = boxes.rot(b), 0.5 * boxes.size[b]
            d = (C - boxes.c[b]) @ R  # (K, m, 3) in the box frame
            jj = np.argmax(np.abs(d) - h, axis=-1)  # the facet p lies farthest outside of (see above)
            if b == 0:  # the pad's spheres above the table top: the top facet
                jj = np.where((r_box[..., 0] < self.cover.r) & (d[..., 2] > 0), 2, jj)
            d_j = np.take_along_axis(d, jj[..., None], -1)[..., 0]
            A[:, :, b] = R.T[jj] * np.sign(d_j)[..., None]  # outward normal A_j* (rows of R.T = columns of R)
            tight = r_box[..., b] < self.cover.r
            margin = np.where(tight, 0.0, np.clip(gap[..., b], 0.0, KNOT_MARGIN))
            E[:, :, b] = A[:, :, b] @ boxes.c[b] + h[jj] + r_box[..., b] + margin - allow[0][..., b]
        if pad_on_table:
            gap = gap.copy()
            gap[r_box[..., 0] < self.cover.r, 0] = np.inf
        order = np.argsort(gap, axis=-1)[..., :L]  # (K, m, L) nearest boxes first
        use = np.take_along_axis(gap, order, -1) < PRUNE_DISTANCE
        a = np.where(use[..., None], np.take_along_axis(A, order[..., None], 2), 0.0)  # (K, m, L, 3)
        e = np.where(use, np.take_along_axis(E, order, -1), -1.0)
        if order.shape[-1] < L:  # fewer boxes than rows: the rest unused
            a = np.concatenate([a, np.zeros((K, m, L - order.shape[-1], 3))], axis=2)
            e = np.concatenate([e, np.full((K, m, L - order.shape[-1]), -1.0)], axis=2)
        i, j = self.cover.pairs.T
        d = C[:, i] - C[:, j]  # (K, P, 3)
        dist = np.linalg.norm(d, axis=-1)
        near = dist - (self.cover.r[i] + self.cover.r[j]) < PRUNE_DISTANCE
        n = np.where(near[..., None], d / np.maximum(dist, 1e-9)[..., None], 0.0)
        rho = np.where(near, np.maximum(self.cover.r[i] + self.cover.r[j] - allow[1], 0.0), -1.0)
        return dict(a=a.transpose(0, 3, 1, 2), e=e, n=n.transpose(0, 2, 1), rho=rho)

    def _r_box(self, n_boxes: int, near=None, K: int = 1) -> np.ndarray:
        """Radii of the spheres against each box at K knots (K, m, B): box 0 is the table, against
        which the pad's spheres have their reduced radii ``r_table`` only at the ``near`` knots
        (descent, wipe, lift: the pad is flat within MAX_TILT and must touch). Elsewhere a tilted
        pad's corner could reach below a reduced sphere: full radii. ``near`` None: nowhere."""
        near = np.zeros(K, bool) if near is None else np.asarray(near, bool)
        table = np.where(near[:, None], self.r_table[None], self.cover.r[None])
        return np.concatenate(
            [
                table[..., None],
                np.broadcast_to(self.cover.r[None, :, None], (len(near), len(self.cover.r), n_boxes - 1)),
            ],
            axis=-1,
        )

    def _gap_violations(self, C: np.ndarray, boxes: Boxes, allow, near) -> tuple[np.ndarray, np.ndarray]:
        """Violations of eq. (9) (K, m, B) and eq. (8) (K, P) for every sphere, box and listed pair."""
        gap, self_gap = self._gaps(C, boxes, near)
        return -gap - allow[0], -self_gap - allow[1]

    def _check(self, state, wipe, obstacles, table_pose, table_size):
        """(state, wipe, boxes) of a request as :mod:`validate` accepts them (ValueError otherwise);
        an arm joint a little past its limit (a loaded stop pushes it over) is planned from the limit."""
        if len(table_pose) != 4 or not np.all(np.isfinite(table_pose)):
            raise ValueError("table_pose must be 4 finite numbers")
        state = valid_start_state(
            state, self.chain.lower, self.chain.upper, table_pose, self.workspace_radius, field="state"
        )
        wipe = valid_wipe(wipe, table_size)
        boxes = []
        for k, box in enumerate(obstacles):
            try:
                centre, size, yaw = box
            except (TypeError, ValueError) as e:
                raise ValueError(f"obstacles[{k}] is not (centre_xyz, size_xyz, yaw): {e}") from None
            boxes.append(valid_box(centre, size, yaw, f"obstacles[{k}]"))
        return state, wipe, boxes


def _trapezoid(length: float, v: float, acc: float) -> tuple[float, np.ndarray]:
    """The step (s) and the mean speed of each step of a rest-to-rest trapezoidal profile over
    ``length`` (top speed v, acceleration acc; a triangle when short), steps of at most DRIVE_STEP."""
    if length < 1e-6:
        return DRIVE_STEP, np.zeros(0)
    t_ramp = min(v / acc, np.sqrt(length / acc))
    v_peak, T = acc * t_ramp, t_ramp + length / (acc * t_ramp)
    n = int(np.ceil(T / DRIVE_STEP))
    t = np.linspace(0.0, T, n + 1)
    s_t = np.where(
        t < t_ramp,
        0.5 * acc * t**2,
        np.where(t <= T - t_ramp, v_peak * (t - 0.5 * t_ramp), length - 0.5 * acc * (T - t) ** 2),
    )
    return T / n, np.diff(s_t) / (T / n)


def _rounded_steps(points, v: float, omega: float, acc: float, radius: float) -> list:
    """Held unicycle controls (dt, u_r, u_psi) from rest to rest along the polyline ``points``
    (n, 2), its corners rounded by tangent arcs of ``radius`` (less where a side is short), at
    most ``v`` and ``omega`` and accelerating at ``acc``; the base starts facing the first side."""
    P = np.asarray(points, float)
    P = P[np.r_[True, np.linalg.norm(np.diff(P, axis=0), axis=1) > 1e-6]]
    side = np.diff(P, axis=0)
    L, heading = np.linalg.norm(side, axis=1), np.arctan2(side[:, 1], side[:, 0])
    phi = np.angle(np.exp(1j * np.diff(heading)))  # the turn at each corner
    tan_half = np.tan(np.abs(phi) / 2)
    R = np.where(tan_half > 1e-6, np.minimum(radius, 0.45 * np.minimum(L[:-1], L[1:]) / np.maximum(tan_half, 1e-9)), 0)
    d = R * tan_half  # the arc's tangent points' distance from its corner
    pieces = []  # (length, curvature)
    for i in range(len(L)):
        pieces.append((L[i] - (d[i - 1] if i > 0 else 0.0) - (d[i] if i < len(d) else 0.0), 0.0))
        if i < len(d) and d[i] > 0:
            pieces.append((R[i] * abs(phi[i]), np.sign(phi[i]) / R[i]))
    pieces = [(length, k, max(int(np.ceil(length / 0.005)), 1)) for length, k in pieces if length > 1e-9]
    kappa = np.concatenate([np.full(n, k) for _, k, n in pieces])  # on intervals of at most 5 mm
    step = np.concatenate([np.full(n, length / n) for length, _, n in pieces])
    v_top = np.minimum(v, omega / np.maximum(np.abs(kappa), 1e-9))  # on each interval
    v_node = np.minimum(np.r_[v_top, 0.0], np.r_[0.0, v_top])  # at the interval ends: both sides' limit
    speed = np.zeros(len(step) + 1)  # the fastest profile within v_node and acc
    for k in range(len(step)):
        speed[k + 1] = min(v_node[k + 1], np.sqrt(speed[k] ** 2 + 2 * acc * step[k]))
    for k in range(len(step) - 1, -1, -1):
        speed[k] = min(speed[k], np.sqrt(speed[k + 1] ** 2 + 2 * acc * step[k]))
    dt = 2 * step / np.maximum(speed[:-1] + speed[1:], 1e-9)
    t, s_, psi = np.r_[0.0, np.cumsum(dt)], np.r_[0.0, np.cumsum(step)], np.r_[0.0, np.cumsum(kappa * step)]
    n = int(np.ceil(t[-1] / DRIVE_STEP))
    ts = np.linspace(0.0, t[-1], n + 1)
    h = t[-1] / n
    return [(h, u, w) for u, w in zip(np.diff(np.interp(ts, t, s_)) / h, np.diff(np.interp(ts, t, psi)) / h)]


def _after_drive(drive, result: PlanResult) -> PlanResult:
    """The drive (times, states, controls) followed by the plan from its last state."""
    times, X, U = drive
    if not len(result.states):
        return result
    T = float(times[-1])
    result.times = np.r_[times, T + result.times[1:]]
    result.states = np.vstack([X, result.states[1:]])
    result.controls = np.vstack([U, result.controls])
    result.contact_window = (T + result.contact_window[0], T + result.contact_window[1])
    result.lam_g = None
    return result


def _table_box(table_pose, table_size):
    """The table as one floor box (top at z_top): an obstacle for all but the pad on its top."""
    x, y, z, yaw = table_pose
    w, h = table_size
    centre = np.array([x, y]) + np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]) @ np.array(
        [w / 2, h / 2]
    )
    return np.r_[centre, z / 2], np.array([w, h, z]), float(yaw)


def _is_table(box, table_pose, table_size) -> bool:
    """An obstacle that is the table itself (perception reports it too): same footprint and top."""
    c, s, _ = _table_box(table_pose, table_size)
    return bool(
        np.linalg.norm(np.asarray(box[0])[:2] - c[:2]) < 0.15
        and abs(box[0][2] + box[1][2] / 2 - table_pose[2]) < 0.08
        and abs(max(box[1][:2]) - max(s[:2])) < 0.2
    )


def cut_at_table(box, table_pose, table_size):
    """The box without what it has over the table's footprint, (centre, size, yaw): the box's
    face towards the table moved back, along the box axis nearest the side's normal, until no
    corner is over the footprint. Nothing but dirt is above the top, and the table itself blocks
    the base below it; a perceived chair box reached 5-25 cm over the top in nearly every graph
    request (an inflated fit of a chair beside the edge), over the dirt the pad had to wipe.
    A box more than half over the footprint, or beside none of its sides, is kept whole."""
    c, size, yaw = np.asarray(box[0], float), np.asarray(box[1], float), float(box[2])
    T = T_world_table(table_pose)
    w, h = table_size
    Rb = rotz(yaw - table_pose[3])[:2, :2]  # the box's axes in the table frame
    ct = (np.linalg.inv(T) @ np.r_[c, 1.0])[:2]
    corners = ct + (np.array([[sx, sy] for sx in (-1, 1) for sy in (-1, 1)]) * size[:2] / 2) @ Rb.T
    # the side the box lies beyond: its centre's largest distance outside the footprint
    outside = np.array([-ct[1], ct[0] - w, ct[1] - h, -ct[0]])  # beyond side -y, +x, +y, -x
    side = int(np.argmax(outside))
    if outside[side] <= 0:
        return c, size, yaw
    normal = np.array([(0, -1), (1, 0), (0, 1), (-1, 0)][side], float)
    edge = np.array([0.0, w, h, 0.0])[side] * (1 if side in (1, 2) else -1)
    depth = float(np.max(edge - corners @ normal))  # how far the deepest corner is over the side
    table = np.array([[0.0, 0.0], [w, 0.0], [0.0, h], [w, h]])
    apart = (
        (corners.max(axis=0) <= 0).any()
        or (corners.min(axis=0) >= (w, h)).any()
        or any(  # separating axes
            (table @ Rb[:, i]).max() <= (corners @ Rb[:, i]).min()
            or (table @ Rb[:, i]).min() >= (corners @ Rb[:, i]).max()
            for i in range(2)
        )
    )
    if depth <= 0 or apart:
        return c, size, yaw
    axis = int(np.argmax(np.abs(Rb.T @ normal)))  # the box axis nearest the normal
    cos = abs(Rb[:, axis] @ normal)
    cut = depth / cos
    if cut >= size[axis]:
        return c, size, yaw
    new_size = size.copy()
    new_size[axis] -= cut
    shift = 0.5 * cut * np.sign(Rb[:, axis] @ normal) * Rb[:, axis]  # away from the table
    new_c = c.copy()
    new_c[:2] += T[:2, :2] @ shift
    return new_c, new_size, yaw


def obstacle_boxes(obstacles, table_pose, table_size) -> Boxes:
    """The boxes the robot must clear: the table as given by its pose and size, and every other
    (centre, size, yaw) obstacle (a perceived box of the table itself is replaced), cut at the
    table's footprint (:func:`cut_at_table`)."""
    return Boxes.of(
        [_table_box(table_pose, table_size)]
        + [cut_at_table(b, table_pose, table_size) for b in obstacles if not _is_table(b, table_pose, table_size)]
    )


@lru_cache(maxsize=None)
def default_planner() -> Planner:
    from wipe_sim.robot import urdf_path

    return Planner(urdf_path())


def _verdict(stats: dict, violation: float, contact_error: float, contact_errors) -> str:
    """A plan's message: "ok", or each reason it falls short, in the order a user acts on them."""
    reasons = (
        (f"solver stopped before optimality (status {stats.get('return_status', '?')})", not stats.get("success")),
        (f"constraint violation {violation:.2e} > {VIOLATION_TOL}", violation > VIOLATION_TOL),
        (f"tool misses the wipe by {contact_error:.3f} m {miss_where(contact_errors)}", contact_error > CONTACT_TOL),
    )
    return "; ".join(text for text, bad in reasons if bad) or "ok"


def plan_wipe(state, wipe, obstacles, table_pose, warm_start=None, table_size=(1.0, 1.0), budget=None) -> PlanResult:
    """DESIGN.md's entry point: see :meth:`Planner.plan` (the planner is built on the first call)."""
    return default_planner().plan(state, wipe, obstacles, table_pose, table_size, warm_start, budget)
