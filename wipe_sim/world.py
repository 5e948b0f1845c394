"""The PyBullet world of the wiping task (paper §VI, hardware setup): pure, no ROS.

A 1 x 1 m table (top at 0.75 m), two chairs beside it that limit where the robot can go, a bin
beside one table edge, the floor, dirt on the table (``wipe_sim.dirt``) and the mobile manipulator
of ``wipe_sim.robot``. :class:`World` builds a :class:`Scene` (random from a seed, or explicit),
steps the physics and gives the robot's sensors: joint states, base pose, the wrench at the F/T
joint, an RGB-D camera image with its intrinsics and pose, a LiDAR point cloud with its pose, and
the ground truth (dirt mask, obstacle boxes) for evaluation.

Conventions
- World frame = PyBullet origin, z up. ``table_pose`` = (x, y, z_top, yaw) of the ``table`` frame
  (origin at a table-top corner, x along the width w̄, y along the depth h̄, z up).
- Base: nonholonomic unicycle, paper eq. (6): ``r_x' = u^r cos psi``, ``r_y' = u^r sin psi``,
  ``psi' = u^psi``; each physics step turns (u^r, u^psi) into velocity targets of the joints
  ``base_x``, ``base_y``, ``base_yaw``, so the base never slides sideways.
- Arm: position control with the URDF's velocity limits (the setpoint moves towards the commanded
  target at most ``v_max dt`` per step). The robot collides with itself (the arm cannot pass
  through its base or mast), except between a link and its parent.
- Pad contact is compliant (``PhysicsParams.pad_stiffness``, ``pad_damping``), like a sponge, so a
  position-controlled arm can hold a 10 N normal force: a flat pad touches at 4 points, so the
  effective stiffness is 4 x 750 = 3000 N/m (measured by ``benchmarks/bench_world.py``: 3.0 N/mm),
  10 N at 3.3 mm into the table top. The table and the dirt stay rigid.
- Wrench: the reaction at ``wiper_ft_joint``, expressed in the ``wiper`` frame at its origin, the
  pad's own weight removed (a tared sensor), low-passed; it is the wrench the pad applies to the
  world, so force.z > 0 while the pad presses on the table.
- Camera: optical frame (z forward, x right, y down); depth is z-depth in metres (NaN = no return).
- LiDAR: points in ``lidar_link``; returns from the robot itself are dropped (a self-filter).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pybullet as p
from scipy.spatial.transform import Rotation

from wipe_sim import robot
from wipe_sim.dirt import Dirt, DirtParams, check_task, footprint_points, rasterize_mask, sample_positions

TABLE_POSE = (0.6, -0.5, 0.75, 0.0)
TABLE_SIZE = (1.0, 1.0)
TABLE_THICKNESS = 0.04
CHAIR_SIZE = (0.42, 0.42, 0.91)  # seat depth (x, facing the table), width (y), backrest top height
CHAIR_SEAT_HEIGHT = 0.46
BIN_SIZE = (0.30, 0.30, 0.55)
BIN_WALL = 0.01  # thickness of the bin's walls and bottom [m]
GRAVITY = 9.81


@dataclass(frozen=True)
class Scene:
    """Everything that defines one episode's world; fields left ``None`` are drawn from ``seed``."""

    task: str = "crumbs"
    """``crumbs`` | ``spills``."""
    seed: int = 0
    """Seed of the random parts (chair poses, dirt positions, particle yaws, absorption)."""
    table_pose: tuple[float, float, float, float] = TABLE_POSE
    """(x, y, z_top, yaw) of the table frame in the world."""
    table_size: tuple[float, float] = TABLE_SIZE
    """(w̄, h̄) [m]."""
    chairs: tuple[tuple[float, float, float], ...] | None = None
    """World (x, y, yaw) of each chair (yaw: direction the seat faces); None: two random chairs."""
    bin_xy: tuple[float, float] | None = None
    """World (x, y) of the bin's centre; None: beside the table's +y edge, near the robot's corner."""
    particles: np.ndarray | None = None
    """Dirt positions (n, 2) in the table frame; None: a random scene of ``wipe_sim.scenes``."""
    n_particles: int | None = None
    """Number of random particles; None: ``DirtParams.n_crumbs`` / ``n_spills``."""
    base_start: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Initial (x, y, yaw) of the base."""
    arm_start: tuple[float, ...] = tuple(robot.HOME_ARM_Q)
    """Initial arm joint angles (7)."""
    boxes: tuple[tuple[float, ...], ...] = ()
    """Extra box obstacles on the floor: (cx, cy, sx, sy, sz, yaw) each, world frame."""


@dataclass(frozen=True)
class CameraParams:
    """Pinhole RGB-D camera at ``camera_optical_frame`` (the sim node defaults to 160x120: cheaper)."""

    width: int = 320
    height: int = 240
    vfov_deg: float = 45.0
    """Vertical field of view [deg]; square pixels, so fx = fy."""
    near: float = 0.1
    far: float = 6.0


@dataclass(frozen=True)
class LidarParams:
    """Multi-beam LiDAR at ``lidar_link``: ``n_azimuth`` rays per beam over ``fov_deg``."""

    n_azimuth: int = 225
    fov_deg: float = 240.0
    elevations_deg: tuple[float, ...] = (-8.0, -4.0, 0.0, 4.0, 8.0, 12.0, 16.0, 20.0)
    range_min: float = 0.05
    range_max: float = 6.0


@dataclass(frozen=True)
class PhysicsParams:
    """Time step, contact and actuation constants."""

    hz: float = 240.0
    """Physics rate [Hz]."""
    solver_iterations: int = 15
    """Constraint solver iterations per step (Bullet's default 50 costs 2x with a pile of crumbs
    and changes neither the pushing nor the pad force measurably)."""
    contact_breaking_threshold: float = 0.005
    """Distance at which Bullet keeps/creates contact points [m]; its default 0.02 makes every
    1 cm crumb a candidate pair with ~20 neighbours, twice the step time at rest and pushing."""
    pad_stiffness: float = 750.0
    """Contact stiffness of the pad per contact point (Bullet; a flat pad on the table has 4) [N/m]."""
    pad_damping: float = 60.0
    """Contact damping of the pad [N s/m]."""
    pad_friction: float = 0.3
    """Lateral friction of the pad."""
    table_friction: float = 0.5
    position_gain: float = 0.3
    """Kp of PyBullet's POSITION_CONTROL of the arm joints."""
    velocity_gain: float = 1.0
    """Kd of PyBullet's POSITION_CONTROL of the arm joints."""
    command_horizon: float = 0.1
    """Arm commands carry velocities: the target moves on along them for at most this long after
    the last command [s], so commands arriving irregularly (a loaded machine, DDS) give a smooth
    motion instead of stop-and-go, whose accelerations a real F/T sensor would also feel."""
    base_acceleration: tuple[float, float] = (1.5, 3.0)
    """Largest base accelerations (linear [m/s²], angular [rad/s²]): the applied unicycle velocity
    ramps to the command, like a real drive; a velocity step in one physics step would shake the
    arm and show on the F/T sensor as tens of newtons of inertia."""
    stop_deceleration: tuple[float, float] = (4.0, 8.0)
    """Base deceleration to a zero twist or a :meth:`World.stop_base` (commands gone stale: linear
    [m/s²], angular [rad/s²]): from the top speeds (0.5 m/s, 1 rad/s) to rest in 0.125 s."""
    base_force: float = 5000.0
    """Force (N) / torque (N m) the base joint motors may use."""
    wrench_cutoff_hz: float = 30.0
    """Cut-off of the first-order low-pass on the F/T reading [Hz]."""
    settle_hz: float = 10.0
    """Rate [Hz] of the check for dirt fallen below the bin's rim, which is then laid where it lands
    (the bin's bottom or the floor) and taken out of the physics (0: never)."""


def pose_xyz_yaw(x: float, y: float, z: float, yaw: float) -> np.ndarray:
    """4x4 transform: a rotation by ``yaw`` about z, then the translation (x, y, z)."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("z", yaw).as_matrix()
    T[:3, 3] = (x, y, z)
    return T


def T_world_table(table_pose) -> np.ndarray:
    """4x4 pose of the table frame (origin at a top corner, z up) in the world."""
    return pose_xyz_yaw(*table_pose)


def pose_matrix(pos, quat) -> np.ndarray:
    """4x4 transform from a PyBullet position and (x, y, z, w) quaternion."""
    T = np.eye(4)
    T[:3, :3] = np.array(p.getMatrixFromQuaternion(quat)).reshape(3, 3)
    T[:3, 3] = pos
    return T


def random_chairs(
    rng: np.random.Generator, table_pose, table_size, bin_side_free_from: float = 0.72
) -> tuple[tuple[float, float, float], ...]:
    """Two chairs on two different sides of the table (+y, -y, far +x), facing it within ±15°.

    The chair on the bin's side (+y) stays in the far part of that edge (``bin_side_free_from``).
    """
    w, h = table_size
    T = T_world_table(table_pose)
    sides = rng.choice(3, size=2, replace=False)
    chairs = []
    for side in sides:
        d = rng.uniform(0.25, 0.35)  # chair centre to table edge [m]: clear of the legs
        if side == 0:  # +y edge: u along x
            u = rng.uniform(bin_side_free_from * w, 0.85 * w)
            xy, yaw = (u, h + d), -np.pi / 2
        elif side == 1:  # -y edge
            xy, yaw = (rng.uniform(0.3, 0.7) * w, -d), np.pi / 2
        else:  # far +x edge
            xy, yaw = (w + d, rng.uniform(0.3, 0.7) * h), np.pi
        world = T @ np.array([*xy, 0.0, 1.0])
        chairs.append((float(world[0]), float(world[1]), float(yaw + table_pose[3] + rng.uniform(-0.26, 0.26))))
    return tuple(chairs)


def default_bin_xy(table_pose, table_size) -> tuple[float, float]:
    """The bin beside the +y edge, near the robot's end, its near wall 5 cm under the table top
    (the bin is lower than the top): crumbs pushed over that edge fall in, not onto the wall."""
    xy_table = (0.235 * table_size[0], table_size[1] + 0.5 * BIN_SIZE[1] - 0.05)  # clear of the table leg
    world = T_world_table(table_pose) @ np.array([*xy_table, 0, 1])
    return float(world[0]), float(world[1])


class World:
    """One PyBullet client holding the scene, the robot and the dirt; see the module docstring."""

    def __init__(
        self,
        scene: Scene = Scene(),
        gui: bool = False,
        camera: CameraParams = CameraParams(),
        lidar: LidarParams = LidarParams(),
        physics: PhysicsParams = PhysicsParams(),
        dirt: DirtParams = DirtParams(),
    ):
        self.camera_params, self.lidar_params, self.physics, self.dirt_params = camera, lidar, physics, dirt
        self.client = p.connect(p.GUI if gui else p.DIRECT)
        if self.client < 0:
            raise RuntimeError("cannot start PyBullet" + (" with a GUI (is there a display?)" if gui else ""))
        self.dt = 1.0 / physics.hz
        self._lidar_dirs = self._lidar_directions(lidar)
        try:
            self.reset(scene)
        except Exception:
            p.disconnect(self.client)
            raise

    # ----------------------------------------------------------------------------------- building
    def reset(self, scene: Scene | None = None) -> None:
        """Rebuild the world from ``scene`` (default: the current one again, same seed)."""
        scene = self.scene if scene is None else scene
        check_task(scene.task)  # validate everything before tearing the old world down
        arm_start = np.asarray(scene.arm_start, dtype=float)
        self._check_arm(arm_start)
        if scene.particles is not None and not np.all(np.isfinite(np.asarray(scene.particles, dtype=float))):
            raise ValueError("scene particles contain NaN or inf")
        if not np.all(np.isfinite(np.r_[scene.base_start, scene.table_pose, scene.table_size])):
            raise ValueError("scene base_start, table_pose and table_size must be finite")
        rng = np.random.default_rng(scene.seed)
        if scene.chairs is None:
            scene = replace(scene, chairs=random_chairs(rng, scene.table_pose, scene.table_size))
        if scene.bin_xy is None:
            scene = replace(scene, bin_xy=default_bin_xy(scene.table_pose, scene.table_size))
        self.scene, self.rng, self.time = scene, rng, 0.0
        c = self.client
        p.resetSimulation(physicsClientId=c)
        p.setGravity(0, 0, -GRAVITY, physicsClientId=c)
        p.setPhysicsEngineParameter(
            fixedTimeStep=self.dt,
            numSolverIterations=self.physics.solver_iterations,
            contactBreakingThreshold=self.physics.contact_breaking_threshold,
            deterministicOverlappingPairs=1,
            physicsClientId=c,
        )
        p.configureDebugVisualizer(p.COV_ENABLE_RENDERING, 0, physicsClientId=c)
        self._obstacles: list[tuple[str, np.ndarray, np.ndarray, float]] = []
        self.bodies: dict[str, int] = {}  # static body ids by name: floor, table, chair_<i>, bin, box_<i>
        self.floor = self._static_boxes(
            "floor", [((0, 0, -0.05), (20.0, 20.0, 0.1))], (0, 0, 0), (0.62, 0.62, 0.6, 1), record=False
        )
        self._build_table(scene)
        for i, (x, y, yaw) in enumerate(scene.chairs):
            self._build_chair(f"chair_{i}", x, y, yaw)
        self._build_bin(*scene.bin_xy)
        for i, (cx, cy, sx, sy, sz, yaw) in enumerate(scene.boxes):
            self._static_boxes(f"box_{i}", [((0, 0, sz / 2), (sx, sy, sz))], (cx, cy, yaw), (0.45, 0.3, 0.2, 1))
        self._build_robot(scene, arm_start)
        self.dirt = Dirt(c, scene.task, self._dirt_start(scene, rng), self.dirt_params, rng)
        self.n_dirt_start = len(self.dirt)
        self._steps = 0
        self._settle_every = int(round(self.physics.hz / self.physics.settle_hz)) if self.physics.settle_hz > 0 else 0
        p.configureDebugVisualizer(p.COV_ENABLE_RENDERING, 1, physicsClientId=c)

    def _static_boxes(self, name, boxes, pose_xyyaw, rgba, record=True) -> int:
        """A static body made of boxes ((centre), (size)) in a frame at world (x, y, yaw) on the floor."""
        x, y, yaw = pose_xyyaw
        centres = [list(map(float, b[0])) for b in boxes]
        halves = [[0.5 * float(s) for s in b[1]] for b in boxes]
        c = self.client
        col = p.createCollisionShapeArray(
            [p.GEOM_BOX] * len(boxes), halfExtents=halves, collisionFramePositions=centres, physicsClientId=c
        )
        vis = p.createVisualShapeArray(
            [p.GEOM_BOX] * len(boxes),
            halfExtents=halves,
            visualFramePositions=centres,
            rgbaColors=[rgba] * len(boxes),
            physicsClientId=c,
        )
        body = p.createMultiBody(
            0.0,
            col,
            vis,
            basePosition=(x, y, 0.0),
            baseOrientation=p.getQuaternionFromEuler((0, 0, yaw)),
            physicsClientId=c,
        )
        self.bodies[name] = body
        if record:
            lo = np.min([np.subtract(ctr, h) for ctr, h in zip(centres, halves)], axis=0)
            hi = np.max([np.add(ctr, h) for ctr, h in zip(centres, halves)], axis=0)
            centre = pose_xyz_yaw(x, y, 0.0, yaw) @ np.r_[(lo + hi) / 2, 1.0]
            self._obstacles.append((name, centre[:3], hi - lo, float(yaw)))
        return body

    def _build_table(self, scene: Scene) -> None:
        (w, h), z_top = scene.table_size, scene.table_pose[2]
        leg, inset = 0.05, 0.03
        legs = [
            (
                (sx * (w / 2 - inset - leg / 2), sy * (h / 2 - inset - leg / 2), (z_top - TABLE_THICKNESS) / 2),
                (leg, leg, z_top - TABLE_THICKNESS),
            )
            for sx in (-1, 1)
            for sy in (-1, 1)
        ]
        top = ((0.0, 0.0, z_top - TABLE_THICKNESS / 2), (w, h, TABLE_THICKNESS))
        centre = T_world_table(scene.table_pose) @ np.array([w / 2, h / 2, 0, 1])
        self.table = self._static_boxes(
            "table", [top, *legs], (centre[0], centre[1], scene.table_pose[3]), (0.93, 0.93, 0.9, 1)
        )
        p.changeDynamics(self.table, -1, lateralFriction=self.physics.table_friction, physicsClientId=self.client)

    def _build_chair(self, name: str, x: float, y: float, yaw: float) -> None:
        d, w, top = CHAIR_SIZE
        seat_t, leg, back_t = 0.04, 0.035, 0.04
        legs = [
            (
                (sx * (d / 2 - leg / 2), sy * (w / 2 - leg / 2), (CHAIR_SEAT_HEIGHT - seat_t) / 2),
                (leg, leg, CHAIR_SEAT_HEIGHT - seat_t),
            )
            for sx in (-1, 1)
            for sy in (-1, 1)
        ]
        seat = ((0.0, 0.0, CHAIR_SEAT_HEIGHT - seat_t / 2), (d, w, seat_t))
        back = ((-d / 2 + back_t / 2, 0.0, (CHAIR_SEAT_HEIGHT + top) / 2), (back_t, w, top - CHAIR_SEAT_HEIGHT))
        self._static_boxes(name, [seat, back, *legs], (x, y, yaw), (0.3, 0.22, 0.16, 1))

    def _build_bin(self, x: float, y: float) -> None:
        sx, sy, sz = BIN_SIZE
        t = BIN_WALL
        walls = [
            ((0, 0, t / 2), (sx, sy, t)),
            ((sx / 2 - t / 2, 0, sz / 2), (t, sy, sz)),
            ((-sx / 2 + t / 2, 0, sz / 2), (t, sy, sz)),
            ((0, sy / 2 - t / 2, sz / 2), (sx, t, sz)),
            ((0, -sy / 2 + t / 2, sz / 2), (sx, t, sz)),
        ]
        self.bin = self._static_boxes("bin", walls, (x, y, 0.0), (0.15, 0.4, 0.25, 1))

    def _build_robot(self, scene: Scene, arm_start: np.ndarray) -> None:
        c = self.client
        # Self-collision on (the arm cannot pass through the base or the mast), except between a
        # link and its parent, whose primitives touch at the joint.
        flags = p.URDF_USE_INERTIA_FROM_FILE | p.URDF_USE_SELF_COLLISION | p.URDF_USE_SELF_COLLISION_EXCLUDE_PARENT
        self.robot = p.loadURDF(robot.urdf_path(), useFixedBase=True, flags=flags, physicsClientId=c)
        n_joints = p.getNumJoints(self.robot, physicsClientId=c)
        info = [p.getJointInfo(self.robot, j, physicsClientId=c) for j in range(n_joints)]
        self.joint_index = {i[1].decode(): i[0] for i in info}
        self.link_index = {i[12].decode(): i[0] for i in info}
        self._j = [self.joint_index[n] for n in robot.JOINT_NAMES]
        self._effort = np.array([i[10] for i in info])[self._j]
        # (joint, force limit, speed limit) of each arm motor, as setJointMotorControl2 takes them
        self._arm_motors = list(zip(self._j[3:], self._effort[3:].tolist(), robot.V_MAX[3:].tolist()))
        q0 = np.r_[scene.base_start, arm_start]
        for j, q in zip(self._j, q0):
            p.resetJointState(self.robot, j, q, 0.0, physicsClientId=c)
        self.wiper = self.link_index[robot.WIPER_LINK]
        self.ft_joint = self.joint_index[robot.FT_JOINT]
        p.enableJointForceTorqueSensor(self.robot, self.ft_joint, True, physicsClientId=c)
        p.changeDynamics(
            self.robot,
            self.wiper,
            contactStiffness=self.physics.pad_stiffness,
            contactDamping=self.physics.pad_damping,
            lateralFriction=self.physics.pad_friction,
            physicsClientId=c,
        )
        # The base rides on the floor (wheels): no friction fight between base box and floor.
        p.setCollisionFilterPair(self.robot, self.floor, self.link_index[robot.BASE_LINK], -1, 0, physicsClientId=c)
        dyn = p.getDynamicsInfo(self.robot, self.wiper, physicsClientId=c)
        self._pad_mass, self._pad_com = dyn[0], np.array(dyn[3])  # com in the wiper (link) frame
        self._cmd_base = np.zeros(2)
        self._base_velocity = np.zeros(2)  # applied (u^r, u^psi), ramping to _cmd_base
        self._braking = False  # ramping down at stop_deceleration (a stop) instead of base_acceleration
        self._arm_target = arm_start.copy()
        self._arm_target_velocity = np.zeros(7)
        self._arm_target_time = 0.0
        self._arm_setpoint = arm_start.copy()
        self._wrench = np.zeros(6)

    def _dirt_start(self, scene: Scene, rng: np.random.Generator) -> np.ndarray:
        half = self.dirt_params.half_extents(scene.task)
        if scene.particles is not None:
            xy = np.asarray(scene.particles, dtype=float).reshape(-1, 2)
        else:
            n = scene.n_particles or (
                self.dirt_params.n_crumbs if scene.task == "crumbs" else self.dirt_params.n_spills
            )
            min_d = 2.2 * half[0] if scene.task == "crumbs" else 0.0
            xy = sample_positions(scene.task, rng, n, scene.table_size, min_distance=min_d)
        # Particles start resting on the top (they start asleep: nothing to settle).
        z = np.full(len(xy), half[2])
        pts = np.c_[xy, z, np.ones(len(xy))]
        return (T_world_table(scene.table_pose) @ pts.T).T[:, :3]

    # ------------------------------------------------------------------------------------ commands
    def set_base_velocity(self, v: float, omega: float) -> None:
        """Unicycle command (u^r [m/s], u^psi [rad/s]) of eq. (6); ValueError if NaN or over the limits."""
        u = np.array([v, omega], dtype=float)
        limit = robot.V_MAX[[0, 2]]
        if not np.all(np.isfinite(u)):
            raise ValueError(f"base command is not finite: {u}")
        if np.any(np.abs(u) > limit + 1e-9):
            raise ValueError(f"base command (v, omega) = {u} exceeds the limits ±{limit}")
        self._cmd_base, self._braking = u, not np.any(u)  # a zero twist is a stop, like a drive's

    def stop_base(self) -> bool:
        """Brake the base to rest at ``PhysicsParams.stop_deceleration`` (until the next command);
        whether it was commanded to move."""
        moving = bool(np.any(self._cmd_base != 0))
        self.set_base_velocity(0.0, 0.0)  # a zero twist is a stop
        return moving

    def place_base(self, x: float, y: float, yaw: float) -> None:
        """Put the base at world (x [m], y [m], yaw [rad]) at rest, arm as it is (a teleport: for
        sensing from chosen poses, not a motion)."""
        for j, value in zip(self._j[:3], (x, y, yaw)):
            p.resetJointState(self.robot, j, float(value), 0.0, physicsClientId=self.client)
        self._cmd_base = np.zeros(2)
        self._base_velocity = np.zeros(2)

    def _check_arm(self, q: np.ndarray) -> None:
        if q.shape != (7,):
            raise ValueError(f"arm command needs 7 joint positions, got shape {q.shape}")
        if not np.all(np.isfinite(q)):
            raise ValueError(f"arm command is not finite: {q}")
        lo, hi = robot.Q_LOWER[3:], robot.Q_UPPER[3:]
        bad = (q < lo) | (q > hi)
        if bad.any():
            names = [n for n, b in zip(robot.ARM_JOINT_NAMES, bad) if b]
            raise ValueError(f"arm command outside the joint limits for {names}")

    def set_arm_targets(self, q, qd=None, stamp: float | None = None) -> list[str]:
        """Arm joint position targets (7, in ARM_JOINT_NAMES order) and optionally their velocities;
        ValueError if wrong length, NaN or outside the limits. The joints move there at most at
        their velocity limits; with velocities (clamped to those limits) the target moves on along
        them for at most ``PhysicsParams.command_horizon`` until the next command. Returns the
        names of the joints whose velocity was clamped.

        ``stamp``: the (world) time the command is meant for, e.g. its header stamp. The target
        moves on from then, not from when the command arrived, so a command delayed in transit
        continues the previous one instead of pulling the arm back by delay × velocity (a jerk the
        F/T sensor reads as force). Clamped to the last ``command_horizon``; None: now."""
        q = np.asarray(q, dtype=float).reshape(-1)
        self._check_arm(q)
        qd = np.zeros(7) if qd is None else np.asarray(qd, dtype=float).reshape(-1)
        if qd.shape != (7,) or not np.all(np.isfinite(qd)):
            raise ValueError(f"arm velocities must be 7 finite values, got {qd}")
        v_max = robot.V_MAX[3:]
        clamped = [n for n, v, limit in zip(robot.ARM_JOINT_NAMES, qd, v_max) if abs(v) > limit * (1 + 1e-9)]
        qd = np.clip(qd, -v_max, v_max)
        t0 = (
            self.time
            if stamp is None or not np.isfinite(stamp)
            else float(np.clip(stamp, self.time - self.physics.command_horizon, self.time))
        )
        self._arm_target, self._arm_target_velocity, self._arm_target_time = q.copy(), qd, t0
        return clamped

    def hold_arm(self) -> bool:
        """Hold the arm where its setpoint is now (no velocity carried on); whether that changed the target."""
        held = self._arm_setpoint.copy()
        moving = bool(np.any(self._arm_target_velocity != 0) or np.any(np.abs(self._arm_target - held) > 1e-9))
        self._arm_target, self._arm_target_velocity, self._arm_target_time = held, np.zeros(7), self.time
        return moving

    @property
    def arm_target(self) -> np.ndarray:
        """The arm's current joint position targets (7)."""
        return self._arm_target.copy()

    @property
    def base_command(self) -> np.ndarray:
        """The unicycle command (u^r, u^psi) being applied."""
        return self._cmd_base.copy()

    # -------------------------------------------------------------------------------------- stepping
    def step(self, n: int = 1) -> None:
        """Advance the physics by ``n`` steps of ``dt``."""
        c, ph = self.client, self.physics
        vmax_arm = robot.V_MAX[3:] * self.dt
        for _ in range(n):
            psi = p.getJointState(self.robot, self._j[2], physicsClientId=c)[0]
            dv = np.asarray(ph.stop_deceleration if self._braking else ph.base_acceleration) * self.dt
            self._base_velocity += np.clip(self._cmd_base - self._base_velocity, -dv, dv)
            v, omega = self._base_velocity
            # eq. (6): r_x' = u^r cos(psi), r_y' = u^r sin(psi), psi' = u^psi
            p.setJointMotorControlArray(
                self.robot,
                self._j[:3],
                p.VELOCITY_CONTROL,
                targetVelocities=[v * np.cos(psi), v * np.sin(psi), omega],
                forces=[ph.base_force] * 3,
                physicsClientId=c,
            )
            previous = self._arm_setpoint
            ahead = min(self.time - self._arm_target_time, ph.command_horizon)
            target = np.clip(self._arm_target + ahead * self._arm_target_velocity, robot.Q_LOWER[3:], robot.Q_UPPER[3:])
            self._arm_setpoint = previous + np.clip(target - previous, -vmax_arm, vmax_arm)
            # One call per joint: only setJointMotorControl2 takes maxVelocity, the drive's speed limit.
            rates = ((self._arm_setpoint - previous) / self.dt).tolist()
            for (j, force, v_max), q, qd in zip(self._arm_motors, self._arm_setpoint.tolist(), rates):
                p.setJointMotorControl2(
                    self.robot,
                    j,
                    p.POSITION_CONTROL,
                    targetPosition=q,
                    targetVelocity=qd,
                    positionGain=ph.position_gain,
                    velocityGain=ph.velocity_gain,
                    force=force,
                    maxVelocity=v_max,
                    physicsClientId=c,
                )
            p.stepSimulation(physicsClientId=c)
            self.time += self.dt
            self._steps += 1
            self._filter_wrench()
            if self._settle_every and self._steps % self._settle_every == 0:
                self._settle_fallen()
            if self.dirt.task == "spills":
                touching = {
                    cp[2] for cp in p.getContactPoints(bodyA=self.robot, linkIndexA=self.wiper, physicsClientId=c)
                }
                self.dirt.absorb(touching, self.dt)

    def _settle_fallen(self) -> None:
        # Dirt below the bin's rim can no longer reach the table: a crumb inside the bin's walls
        # stays in the bin, one outside them is on its way to the floor. Laid where it would come to
        # rest and out of the physics, a pile falling into the bin costs no solver time.
        pos = self.dirt.live_positions()
        if len(pos) == 0:
            return
        fallen = np.flatnonzero(pos[:, 2] < BIN_SIZE[2] - 0.02)
        if len(fallen) == 0:
            return
        bx, by = self.scene.bin_xy
        walls = 0.5 * np.asarray(BIN_SIZE[:2]) - BIN_WALL  # the walls' inner faces, from the bin's centre
        inner = walls - self.dirt.half[0]  # where a particle's centre can lie between them
        xy = pos[fallen, :2]
        in_bin = (np.abs(xy[:, 0] - bx) < walls[0]) & (np.abs(xy[:, 1] - by) < walls[1])
        xy[in_bin] = np.clip(xy[in_bin], (bx - inner[0], by - inner[1]), (bx + inner[0], by + inner[1]))
        z = np.where(in_bin, BIN_WALL, 0.0) + self.dirt.half[2]  # on the bin's bottom, or the floor
        self.dirt.settle(fallen, np.c_[xy, z])

    def _filter_wrench(self) -> None:
        # PyBullet reports the wrench (F_p, tau_p) the flange applies to the pad, in the pad's
        # inertial frame (axes = wiper axes, origin = pad centre of mass r_c). With the pad's
        # weight f_g (in wiper axes) and no acceleration, the wrench the pad applies to the world
        # is (F_p + f_g) at r_c, i.e. tau = tau_p + r_c x (F_p + f_g) about the wiper origin.
        raw = np.array(p.getJointState(self.robot, self.ft_joint, physicsClientId=self.client)[2])
        R = self.link_pose(robot.WIPER_LINK)[:3, :3]
        f = raw[:3] + R.T @ np.array([0.0, 0.0, -self._pad_mass * GRAVITY])
        r = self._pad_com
        r_x_f = (
            r[1] * f[2] - r[2] * f[1],
            r[2] * f[0] - r[0] * f[2],
            r[0] * f[1] - r[1] * f[0],
        )  # np.cross: 10x slower
        measured = np.r_[f, raw[3:] + r_x_f]
        a = 1.0 - np.exp(-2 * np.pi * self.physics.wrench_cutoff_hz * self.dt)  # first-order low-pass
        self._wrench += a * (measured - self._wrench)

    # ----------------------------------------------------------------------------------- state out
    def joint_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(positions, velocities, applied efforts) of the 10 joints of ``robot.JOINT_NAMES``."""
        states = p.getJointStates(self.robot, self._j, physicsClientId=self.client)
        return tuple(np.array([s[k] for s in states]) for k in (0, 1, 3))

    def base_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """((x, y, yaw), (v_forward, omega)) of the base: its pose and unicycle velocity."""
        q, qd, _ = self.joint_state()
        v = qd[0] * np.cos(q[2]) + qd[1] * np.sin(q[2])
        return q[:3].copy(), np.array([v, qd[2]])

    def link_pose(self, link: str) -> np.ndarray:
        """4x4 world pose of a URDF link frame of the robot."""
        s = p.getLinkState(
            self.robot, self.link_index[link], computeForwardKinematics=True, physicsClientId=self.client
        )
        return pose_matrix(s[4], s[5])

    def pad_velocity(self) -> np.ndarray:
        """The pad link's linear velocity (3, world frame, m/s)."""
        s = p.getLinkState(self.robot, self.wiper, computeLinkVelocity=True, physicsClientId=self.client)
        return np.asarray(s[6], float)

    def wrench(self) -> np.ndarray:
        """(fx, fy, fz, tx, ty, tz) the pad applies to the world, in the wiper frame; fz > 0 = pressing."""
        return self._wrench.copy()

    def contact_normal_force(self) -> float:
        """Sum of the normal forces between the pad and everything (ground truth for the F/T sensor)."""
        return sum(self.pad_normal_forces())

    def pad_normal_forces(self) -> tuple[float, float]:
        """(pad on the table, pad on everything else: crumbs, spill particles, ...) summed normal
        forces (N) of this physics step's contact points."""
        table, other = 0.0, 0.0
        for cp in p.getContactPoints(bodyA=self.robot, linkIndexA=self.wiper, physicsClientId=self.client):
            if cp[2] == self.table:
                table += cp[9]
            else:
                other += cp[9]
        return float(table), float(other)

    def camera_intrinsics(self) -> np.ndarray:
        """3x3 K of the rendered images, for pixel (u, v) = (column, row) as in ROS CameraInfo.

        f from the field of view; the principal point (W/2, H/2 - 1) is where PyBullet's
        TinyRenderer puts the optical axis (it rasterises at pixel corners and flips rows); it was
        measured against rendered depth to < 1e-5 m and is checked in tests/wipe_sim/test_world.py.
        """
        cp = self.camera_params
        f = 0.5 * cp.height / np.tan(np.radians(cp.vfov_deg) / 2)
        return np.array([[f, 0, cp.width / 2], [0, f, cp.height / 2 - 1], [0, 0, 1.0]])

    def camera(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(rgb (H, W, 3) uint8, depth (H, W) float32 z-depth [m], K 3x3, T_world_camera_optical)."""
        cp = self.camera_params
        T_wc = self.link_pose(robot.CAMERA_OPTICAL_FRAME)
        T_gl = T_wc @ np.diag([1.0, -1.0, -1.0, 1.0])  # OpenGL camera: y up, looking along -z
        view = np.linalg.inv(T_gl).T.reshape(-1).tolist()  # column-major
        proj = p.computeProjectionMatrixFOV(cp.vfov_deg, cp.width / cp.height, cp.near, cp.far)
        _, _, rgba, zbuf, _ = p.getCameraImage(
            cp.width,
            cp.height,
            view,
            proj,
            shadow=0,
            renderer=p.ER_TINY_RENDERER,
            flags=p.ER_NO_SEGMENTATION_MASK,
            physicsClientId=self.client,
        )
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(cp.height, cp.width, 4)[..., :3].copy()
        zbuf = np.asarray(zbuf, dtype=np.float64).reshape(cp.height, cp.width)
        depth = cp.far * cp.near / (cp.far - (cp.far - cp.near) * zbuf)  # OpenGL z-buffer -> metres
        depth[zbuf >= 1.0] = np.nan
        return rgb, depth.astype(np.float32), self.camera_intrinsics(), T_wc

    @staticmethod
    def _lidar_directions(lp: LidarParams) -> np.ndarray:
        az = np.radians(np.linspace(-lp.fov_deg / 2, lp.fov_deg / 2, lp.n_azimuth))
        el = np.radians(np.asarray(lp.elevations_deg))
        A, E = np.meshgrid(az, el)
        return np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], -1).reshape(-1, 3)

    def lidar(self) -> tuple[np.ndarray, np.ndarray]:
        """(points (N, 3) float32 in lidar_link, T_world_lidar): one sweep, robot returns dropped."""
        lp = self.lidar_params
        T = self.link_pose(robot.LIDAR_LINK)
        dirs = self._lidar_dirs @ T[:3, :3].T
        start = T[:3, 3] + lp.range_min * dirs
        end = T[:3, 3] + lp.range_max * dirs
        hits = p.rayTestBatch(start.tolist(), end.tolist(), physicsClientId=self.client)
        pts = np.array([h[3] for h in hits if h[0] >= 0 and h[0] != self.robot]).reshape(-1, 3)
        local = (pts - T[:3, 3]) @ T[:3, :3]
        return local.astype(np.float32), T

    # --------------------------------------------------------------------------------- ground truth
    def dirt_table_frame(self) -> tuple[np.ndarray, np.ndarray]:
        """(positions (m, 3), yaws (m,)) of the remaining dirt in the table frame."""
        pos, yaw = self.dirt.poses()
        T_tw = np.linalg.inv(T_world_table(self.scene.table_pose))
        return (np.c_[pos, np.ones(len(pos))] @ T_tw.T)[:, :3], yaw - self.scene.table_pose[3]

    def dirt_on_table(self) -> np.ndarray:
        """Boolean (m,): which remaining particles lie on the table top."""
        pos, _ = self.dirt_table_frame()
        w, h = self.scene.table_size
        return (
            (pos[:, 0] >= 0)
            & (pos[:, 0] <= w)
            & (pos[:, 1] >= 0)
            & (pos[:, 1] <= h)
            & (pos[:, 2] > -0.005)
            & (pos[:, 2] < 0.05)
        )

    def dirt_mask(self) -> np.ndarray:
        """The true 64x64 mono8 dirt mask (DESIGN.md convention, not inflated): cells under a particle."""
        pos, yaw = self.dirt_table_frame()
        on = self.dirt_on_table()
        pts = footprint_points(pos[on, :2], yaw[on], self.dirt.half[:2])
        return rasterize_mask(pts, self.scene.table_size)

    def dirt_summary(self, radius: float = 0.15) -> dict[str, int]:
        """Counts: ``start``, ``on_table``, ``in_bin``, ``absorbed``, ``elsewhere`` (floor, ...) and
        ``near_centre``: on the table within ``radius`` (m) of its centre (paper §VI: 15 cm)."""
        pos, _ = self.dirt.poses()
        on = self.dirt_on_table()
        xy = self.dirt_table_frame()[0][:, :2] - np.asarray(self.scene.table_size, float) / 2
        near = on & (np.hypot(xy[:, 0], xy[:, 1]) <= radius)
        bx, by = self.scene.bin_xy
        in_bin = (
            (np.abs(pos[:, 0] - bx) < BIN_SIZE[0] / 2)
            & (np.abs(pos[:, 1] - by) < BIN_SIZE[1] / 2)
            & (pos[:, 2] < BIN_SIZE[2])
        )
        return {
            "start": self.n_dirt_start,
            "on_table": int(on.sum()),
            "in_bin": int(in_bin.sum()),
            "absorbed": self.dirt.absorbed,
            "elsewhere": int((~on & ~in_bin).sum()),
            "near_centre": int(near.sum()),
        }

    def robot_contacts(
        self, prefixes: tuple[str, ...] = ("table", "chair_", "bin", "box_")
    ) -> list[tuple[str, str, float]]:
        """(robot link, body, normal force N) of every contact point between a robot link other than
        the pad and a static body whose name starts with one of ``prefixes`` (the collisions eq. (9)
        keeps a plan clear of)."""
        names = {body: name for name, body in self.bodies.items() if name.startswith(prefixes)}
        return [
            (self._link_name(cp[3]), names[cp[2]], float(cp[9]))
            for cp in p.getContactPoints(bodyA=self.robot, physicsClientId=self.client)
            if cp[2] in names and cp[3] != self.wiper
        ]

    def _link_name(self, index: int) -> str:
        if index < 0:
            return p.getBodyInfo(self.robot, physicsClientId=self.client)[0].decode()
        return p.getJointInfo(self.robot, index, physicsClientId=self.client)[12].decode()

    def obstacle_boxes(self) -> list[tuple[str, np.ndarray, np.ndarray, float]]:
        """True obstacle boxes (id, centre_xyz, size_xyz, yaw) in the world: table, chairs, bin, boxes."""
        return [(n, c.copy(), s.copy(), y) for n, c, s, y in self._obstacles]

    def sweep_pad(
        self, start_xy, end_xy, depth: float = 0.003, speed: float = 0.1, hover: float = 0.03, command_hz: float = 60.0
    ) -> float:
        """Scripted wipe for tests and benchmarks: lower the pad face down at ``start_xy`` (world)
        until it is ``depth`` into the table top, slide it to ``end_xy`` at ``speed``, lift it.

        Open-loop position commands from :func:`robot.solve_arm_ik` (the base stays put), so the
        normal force is about the contact stiffness times ``depth``. Returns the largest IK error.
        """
        start, end = np.asarray(start_xy, float), np.asarray(end_xy, float)
        theta = float(np.arctan2(*(end - start)[::-1]))
        z_top = self.scene.table_pose[2]
        base = tuple(self.joint_state()[0][:3])
        q, worst = robot.solve_arm_ik(base, robot.wiper_down_pose(*start, z_top + hover, theta))
        self.set_arm_targets(q)  # travel to the hover pose at the joints' top speed
        self.step(int((np.max(np.abs(q - self._arm_setpoint) / robot.V_MAX[3:]) + 0.5) * self.physics.hz))
        length = float(np.linalg.norm(end - start))
        n_move = max(int(np.ceil(length / speed * command_hz)), 1)
        waypoints = (
            [(start, z_top - depth)] * int(command_hz // 2)
            + [(start + (end - start) * (k + 1) / n_move, z_top - depth) for k in range(n_move)]
            + [(end, z_top + hover)] * int(command_hz // 2)
        )
        steps = max(int(round(self.physics.hz / command_hz)), 1)
        for xy, z in waypoints:
            q, err = robot.solve_arm_ik(base, robot.wiper_down_pose(xy[0], xy[1], z, theta), q)
            worst = max(worst, err)
            self.set_arm_targets(q)
            self.step(steps)
        return worst

    def close(self) -> None:
        if self.client is not None and p.isConnected(self.client):
            p.disconnect(self.client)
        self.client = None


class TruthTally:
    """What the physics did over a scene, fed after every step (for evaluation only): the largest
    normal force (N) between the pad and anything and between the pad and the table alone, the
    physics steps and longest run (s) of the pad's force above ``force_limit`` (N), each onset of
    such a run (the first ``max_onsets``: its time, force, seconds since the pad met the table and
    the pad's vertical velocity the step before), and per (robot link, body) pair of
    ``World.robot_contacts`` its contact onsets, seconds in contact and largest normal force (N)."""

    def __init__(self, force_limit: float = 25.0, max_onsets: int = 50) -> None:
        self.force_limit, self.max_onsets = force_limit, max_onsets
        self.peak_pad_force = 0.0
        self.peak_pad_force_t: float | None = None  # sim time (s) of the largest
        self.peak_pad_table_force = 0.0
        self.over_limit = {"steps": 0, "onsets": 0, "longest_s": 0.0}
        self.onsets: list[dict] = []
        self._over_run = 0.0
        self._on_table_since: float | None = None  # sim time the pad's contact with the table began
        self._vz = 0.0  # the pad's vertical velocity (m/s) at the last step
        self.contacts: dict[str, dict[str, float]] = {}
        self._touching: set[str] = set()

    def update(self, world: World, t: float | None = None) -> None:
        """Tally this physics step; ``t`` (s) is its time on the caller's clock (None: the world's)."""
        t = world.time if t is None else t
        table, other = world.pad_normal_forces()
        total = table + other
        if table <= 0.0:
            self._on_table_since = None
        elif self._on_table_since is None:
            self._on_table_since = t
        if total > self.peak_pad_force:
            self.peak_pad_force, self.peak_pad_force_t = total, t
        self.peak_pad_table_force = max(self.peak_pad_table_force, table)
        if total > self.force_limit:
            if self._over_run == 0.0 and len(self.onsets) < self.max_onsets:
                since = None if self._on_table_since is None else t - self._on_table_since
                self.onsets.append({"t": t, "force": total, "on_table_s": since, "vz": self._vz})
            self.over_limit["onsets"] += self._over_run == 0.0
            self.over_limit["steps"] += 1
            self._over_run += world.dt
            self.over_limit["longest_s"] = max(self.over_limit["longest_s"], self._over_run)
        else:
            self._over_run = 0.0
        self._vz = float(world.pad_velocity()[2])
        forces: dict[str, float] = {}
        for link, body, force in world.robot_contacts():
            key = f"{link}>{body}"
            forces[key] = forces.get(key, 0.0) + force
        for key, force in forces.items():
            c = self.contacts.setdefault(key, {"onsets": 0, "seconds": 0.0, "peak_force": 0.0})
            c["onsets"] += key not in self._touching
            c["seconds"] += world.dt
            c["peak_force"] = max(c["peak_force"], force)
        self._touching = set(forces)

    def as_dict(self) -> dict:
        return {
            "peak_pad_force": self.peak_pad_force,
            "peak_pad_force_t": self.peak_pad_force_t,
            "peak_pad_table_force": self.peak_pad_table_force,
            "force_limit": self.force_limit,
            "over_limit": dict(self.over_limit),
            "over_limit_onsets": list(self.onsets),
            "contacts": self.contacts,
        }
