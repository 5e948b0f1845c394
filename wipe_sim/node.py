"""The simulation node: steps the PyBullet world (``wipe_sim.world``) and is the graph's clock.

    python -m wipe_sim.node [--ros-args -p task:=spills -p seed:=3 -p real_time_factor:=2.0 ...]

Publishes /clock (``clock_rate``, 120 Hz: with the state stream), /joint_states (all 10 joints,
``robot.JOINT_NAMES``) and /wiper/wrench (frame ``wiper``; force.z > 0 = the pad pressing on the
table) at ``state_rate``, /odom (frame ``odom`` = world, child ``base_link``; the true base pose)
at ``odom_rate``, /camera/color/image_raw (rgb8),
/camera/depth/image_raw (32FC1, z-depth in metres, NaN = no return), /camera/camera_info (frame
``camera_optical_frame``), /lidar/points (PointCloud2 x, y, z float32 in ``lidar_link``), the
frames of ``wipe_sim.frames`` (every URDF link, ``world -> table``, ``world -> odom``, ``odom ->
base_link``; tf2_msgs/TFMessage) on /tf (the moving ones, with each /odom message and its
stamp, while /tf has a subscriber) and /tf_static (latched; again after each /sim/reset: the table
may have moved), /robot_description (std_msgs/String, latched: the URDF), and
/sim/dirt_truth (mono8 64x64 true dirt mask, frame ``table``), /sim/obstacles_truth
(wipe_msgs/ObstacleArray, frame ``world``, latched: table, chairs, bin) and /sim/truth_summary
(std_msgs/String, JSON at ``dirt_truth_rate``: sim time ``t`` (s), ``dirt`` (``World.dirt_summary``
counts), ``dirty_cells`` of the true mask, and since the scene's start ``peak_pad_force`` (N) and
``contacts`` of robot links other than the pad with the table, a chair, the bin or a box,
``wipe_sim.world.TruthTally``),
all for evaluation only.

The camera, LiDAR and truth outputs are rendered only while someone subscribes to them; the
summary's contact tally runs every physics step while /sim/truth_summary has a subscriber.

Takes /cmd_vel (geometry_msgs/Twist: linear.x and angular.z of the unicycle, eq. (6); any other
non-zero component, NaN or a value over the limits is rejected) and /arm/joint_commands
(sensor_msgs/JointState naming the arm joints it moves; unknown or repeated names, mismatched
lengths, NaN or positions outside the limits are rejected; velocities, a feed-forward between
positions, are clamped to the URDF's limits). Every rejection (and clamp) is logged with its reason;
nothing of a rejected command is applied, the last good one stays. Like a robot's drivers, it
expects streamed commands: when none came on /cmd_vel (resp. /arm/joint_commands) for
``command_timeout`` seconds, the base brakes to rest (the arm holds where it is) until the next one;
a zero twist brakes the same way.

Service /sim/reset (std_srvs/Trigger) rebuilds the scene from the current parameters (``seed``,
``task``, ``chairs``, ``bin_xy``, ``n_particles``, ``base_start``, ...): set them with
``ros2 param set /wipe_sim seed 4`` and call the service. The clock keeps running across resets.

/diagnostics (:mod:`wipe_ros.diagnostics`): the command topics' rates and ages (optional: an idle
robot gets none), the last rejected command, the real-time factor achieved over the last 5 s.

This node is the clock source, so it never uses sim time itself.
"""

from __future__ import annotations

import json
import math
import os
import re
import sys
import threading
import time
from dataclasses import dataclass

import numpy as np
import rclpy
from builtin_interfaces.msg import Time as TimeMsg
from geometry_msgs.msg import Point, Pose, Twist, Vector3, WrenchStamped
from nav_msgs.msg import Odometry
from rclpy._rclpy_pybind11 import RCLError
from rclpy.executors import Executor, ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, qos_profile_sensor_data
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, JointState, PointCloud2
from std_msgs.msg import ColorRGBA, Header, String
from std_srvs.srv import Trigger
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

from wipe_msgs.msg import ObstacleArray, ObstacleBox
from wipe_ros import diagnostics, executors, params, shutdown
from wipe_ros.convert import TFPacker, box_markers, tf_message, xyz_to_cloud, yaw_to_quaternion
from wipe_sim import robot
from wipe_sim.dirt import DirtParams, check_task
from wipe_sim.frames import FrameTree
from wipe_sim.world import TABLE_POSE, TABLE_SIZE, CameraParams, LidarParams, PhysicsParams, Scene, TruthTally, World


@dataclass(frozen=True)
class SimSettings:
    """The sim node's parameters. Rates and the real-time factor apply at once, the scene's from
    the next /sim/reset; the world's sensors and physics are built at start (STATIC)."""

    real_time_factor: float = 1.0
    """Simulated seconds per wall second; <= 0: as fast as the machine allows."""
    physics_rate: float = PhysicsParams.hz
    """Physics steps per simulated second (Hz)."""
    state_rate: float = 120.0
    """Rate of /joint_states and /wiper/wrench (Hz, sim time): the controller's inputs."""
    odom_rate: float = 30.0
    """Rate of /odom and /tf (Hz, sim time; 0: with every /joint_states): the base pose for the
    nodes that place camera frames or plan drives (the controller reads the base joints of
    /joint_states); every message costs each subscriber its callback."""
    clock_rate: float = 120.0
    """Rate of /clock (Hz, sim time; 0: every physics step): every node on sim time deserializes each one."""
    camera_rate: float = 5.0
    """Rate of the RGB-D images and camera_info (Hz, sim time; 0: off)."""
    lidar_rate: float = 5.0
    """Rate of /lidar/points (Hz, sim time; 0: off)."""
    dirt_truth_rate: float = 2.0
    """Rate of /sim/dirt_truth (Hz, sim time; 0: off)."""
    gui: bool = False
    """Open the PyBullet GUI (needs a display)."""
    task: str = "crumbs"
    """Dirt of the scene: crumbs | spills."""
    seed: int = 0
    """Seed of the random scene parts (chair poses, dirt, absorption)."""
    table_pose: tuple[float, float, float, float] = TABLE_POSE
    """Table frame in the world: x, y, z of the top (m), yaw (rad)."""
    table_size: tuple[float, float] = TABLE_SIZE
    """Table width and depth (m)."""
    chairs: tuple[float, ...] = (0.0,)
    """Chair poses x, y, yaw (world; 3 numbers per chair); [0.0] or []: two random chairs."""
    bin_xy: tuple[float, ...] = (0.0,)
    """Bin centre x, y (world); [0.0] or []: beside the table's +y edge."""
    n_particles: int = 0
    """Number of dirt particles; 0: the task's default (300 crumbs, 250 spill particles)."""
    boxes: tuple[float, ...] = (0.0,)
    """Extra box obstacles on the floor, 6 numbers each: cx, cy, sx, sy, sz, yaw (world); [0.0]: none."""
    base_start: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Initial base pose x, y, yaw (world)."""
    camera_width: int = 160
    """Image width (px); 160x120 renders in ~15 ms, 320x240 in ~60 ms (benchmarks/bench_world.py)."""
    camera_height: int = 120
    """Image height (px)."""
    camera_vfov: float = CameraParams.vfov_deg
    """Vertical field of view (deg)."""
    lidar_azimuth_rays: int = LidarParams.n_azimuth
    """LiDAR rays per beam."""
    lidar_fov: float = LidarParams.fov_deg
    """LiDAR horizontal field of view (deg)."""
    lidar_elevations: tuple[float, ...] = LidarParams.elevations_deg
    """LiDAR beam elevations (deg)."""
    pad_stiffness: float = PhysicsParams.pad_stiffness
    """Pad contact stiffness per contact point (N/m; a flat pad has 4: ~3000 N/m in all)."""
    pad_damping: float = PhysicsParams.pad_damping
    """Pad contact damping per contact point (N s/m)."""
    spill_absorption_rate: float = DirtParams.lam
    """λ: absorption rate of a spill particle touching the pad (1/s)."""
    command_timeout: float = 0.05
    """Brake the base (hold the arm) when no /cmd_vel (/arm/joint_commands) came for this long
    (s of both sim and wall time; 0: never)."""

    def __post_init__(self):
        check_task(self.task)


#: The node's parameters (``python -m wipe_ros.params wipe_sim.node``).
CONFIGS = (SimSettings(),)
STATIC = (
    "physics_rate",
    "gui",
    "camera_width",
    "camera_height",
    "camera_vfov",
    "lidar_azimuth_rays",
    "lidar_fov",
    "lidar_elevations",
    "pad_stiffness",
    "pad_damping",
    "spill_absorption_rate",
)

COMMAND_TOPICS = ("/cmd_vel", "/arm/joint_commands")


# ---- message conversions (no cv_bridge / sensor_msgs_py on PyPI) -------------------------------------


def to_stamp(t: float) -> TimeMsg:
    sec = math.floor(t)
    return TimeMsg(sec=int(sec), nanosec=min(int(round((t - sec) * 1e9)), 999_999_999))


def array_to_image(arr: np.ndarray, encoding: str, header: Header) -> Image:
    """(H, W[, C]) uint8 or float32 array as an Image (row-major, little-endian)."""
    arr = np.ascontiguousarray(arr)
    h, w = arr.shape[:2]
    return Image(
        header=header, height=h, width=w, encoding=encoding, is_bigendian=0, step=arr.strides[0], data=arr.tobytes()
    )


def camera_info(K: np.ndarray, width: int, height: int, header: Header) -> CameraInfo:
    """CameraInfo of an ideal pinhole (no distortion): K, R = I, P = [K | 0]."""
    P = np.c_[K, np.zeros(3)]
    return CameraInfo(
        header=header,
        width=width,
        height=height,
        distortion_model="plumb_bob",
        d=[0.0] * 5,
        k=K.reshape(-1).tolist(),
        r=np.eye(3).reshape(-1).tolist(),
        p=P.reshape(-1).tolist(),
    )


def twist_to_unicycle(msg: Twist) -> tuple[float, float]:
    """(u^r, u^psi) of a Twist; ValueError when it asks for motion a unicycle cannot make."""
    other = {"linear.y": msg.linear.y, "linear.z": msg.linear.z, "angular.x": msg.angular.x, "angular.y": msg.angular.y}
    bad = [k for k, v in other.items() if v != 0.0]
    if bad:
        raise ValueError(f"a unicycle base takes linear.x and angular.z only; got non-zero {bad}")
    return msg.linear.x, msg.angular.z


def arm_targets(msg: JointState, current: np.ndarray) -> np.ndarray:
    """The 7 arm targets: ``current`` with the joints named in ``msg`` replaced; ValueError on a mismatch.
    (Velocities, when given, are read by :func:`arm_velocities`.)"""
    names = list(msg.name)
    unknown = [n for n in names if n not in robot.ARM_JOINT_NAMES]
    if not names or unknown or len(set(names)) != len(names):
        raise ValueError(f"joint names must be distinct arm joints {list(robot.ARM_JOINT_NAMES)}; got {names}")
    if len(msg.position) != len(names):
        raise ValueError(f"{len(names)} names but {len(msg.position)} positions")
    if len(msg.velocity) not in (0, len(names)) or not np.all(np.isfinite(msg.velocity)):
        raise ValueError("velocities must be empty or one finite value per named joint")
    q = np.array(current, dtype=float)
    for name, value in zip(names, msg.position):
        q[robot.ARM_JOINT_NAMES.index(name)] = value
    return q


def arm_velocities(msg: JointState) -> np.ndarray | None:
    """The 7 commanded arm velocities (0 for joints not named), or None when the command has none;
    call after :func:`arm_targets` has validated the message."""
    if not len(msg.velocity):
        return None
    qd = np.zeros(len(robot.ARM_JOINT_NAMES))
    for name, value in zip(msg.name, msg.velocity):
        qd[robot.ARM_JOINT_NAMES.index(name)] = value
    return qd


def _optional_tuple(values, size: int, what: str):
    """A parameter array of ``size``-tuples, or None for the sentinels [] / [0.0]."""
    values = list(values)
    if values in ([], [0.0]):
        return None
    if len(values) % size:
        raise ValueError(f"{what} needs {size} numbers per entry, got {len(values)}")
    return tuple(tuple(float(v) for v in values[i : i + size]) for i in range(0, len(values), size))


# ---- the node ----------------------------------------------------------------------------------------


class SimNode(Node):
    def __init__(self) -> None:
        super().__init__("wipe_sim")
        params.declare(self, *CONFIGS)
        self._read_parameters()
        params.watch(self, CONFIGS, self._read_parameters, static=STATIC)
        if self.get_parameter("use_sim_time").value:
            self.get_logger().warning("use_sim_time ignored: this node publishes /clock and runs on wall time")
            self.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, False)])
        self.world = self._build_world()
        self.lock = threading.Lock()  # the world is stepped by run() and changed by callbacks
        self.t_offset = 0.0  # sim time of the current scene's start: the clock never runs back
        self._last_command = {topic: (0.0, time.monotonic()) for topic in COMMAND_TOPICS}  # (sim, wall) s
        self._stale: set[str] = set()  # command topics timed out, their stop applied
        self._last_warning: dict[str, float] = {}
        self._due = self._first_due(0.0)
        self.clock_pub = self.create_publisher(Clock, "/clock", 10)
        self.joint_pub = self.create_publisher(JointState, "/joint_states", 10)
        self.odom_pub = self.create_publisher(Odometry, "/odom", 10)
        self.wrench_pub = self.create_publisher(WrenchStamped, "/wiper/wrench", 10)
        self.rgb_pub = self.create_publisher(Image, "/camera/color/image_raw", qos_profile_sensor_data)
        self.depth_pub = self.create_publisher(Image, "/camera/depth/image_raw", qos_profile_sensor_data)
        self.info_pub = self.create_publisher(CameraInfo, "/camera/camera_info", qos_profile_sensor_data)
        self.lidar_pub = self.create_publisher(PointCloud2, "/lidar/points", qos_profile_sensor_data)
        self.truth_pub = self.create_publisher(Image, "/sim/dirt_truth", 1)
        self.summary_pub = self.create_publisher(String, "/sim/truth_summary", 1)
        self.tally, self._tallying = TruthTally(), False
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.obstacles_pub = self.create_publisher(ObstacleArray, "/sim/obstacles_truth", latched)
        self.world_markers_pub = self.create_publisher(MarkerArray, "/sim/markers", latched)
        self._n_boxes_shown = 0
        # The robot's frames, as robot_state_publisher would give them from the same joint states:
        # published here, by the robot's driver, instead of in a process of their own (tf2_ros's QoS).
        with open(robot.urdf_path()) as f:
            self.urdf = f.read()
        self.frames = FrameTree(self.urdf)
        self.tf_pub = self.create_publisher(TFMessage, "/tf", 100)
        self.tf_static_pub = self.create_publisher(TFMessage, "/tf_static", latched)
        self.description_pub = self.create_publisher(String, "/robot_description", latched)
        self._tf_packer = TFPacker(self.frames.moving_edges)
        self.create_subscription(Twist, "/cmd_vel", self._on_cmd_vel, 10)
        self.create_subscription(JointState, "/arm/joint_commands", self._on_arm, 10)
        self.create_service(Trigger, "/sim/reset", self._on_reset)
        self.health = diagnostics.publish(self)
        for topic in COMMAND_TOPICS:
            self.health.watch(topic)
        self.health.gauge("real-time factor", self.now_sim, per_second=True)
        self.health.gauge("real-time factor setting", lambda: self.settings.real_time_factor)
        self.publish_obstacles()
        self.description_pub.publish(String(data=self.urdf))
        self.publish_static_frames()
        self.get_logger().info(
            f"wipe_sim ready: task {self.settings.task}, seed {self.settings.seed}, "
            f"{len(self.world.dirt)} particles, real-time factor {self.settings.real_time_factor}"
        )

    def _read_parameters(self) -> None:
        self.settings = params.read(self, CONFIGS[0])

    def _first_due(self, t: float) -> dict[str, float]:
        """First publication times: LiDAR and truth half a camera period after the camera, so
        the slow outputs never fall into one physics step (the state stream stays regular)."""
        offset = 0.5 / self.settings.camera_rate if self.settings.camera_rate > 0 else 0.0
        return {"state": t, "odom": t, "camera": t, "lidar": t + offset, "truth": t + 0.5 * offset, "clock": t}

    def now_sim(self) -> float:
        return self.t_offset + self.world.time

    def _scene(self) -> Scene:
        n = int(self.settings.n_particles)
        if n < 0:
            raise ValueError(f"n_particles must be >= 0, got {n}")
        bin_xy = _optional_tuple(self.settings.bin_xy, 2, "bin_xy")
        return Scene(
            task=self.settings.task,
            seed=int(self.settings.seed),
            table_pose=tuple(self.settings.table_pose),
            table_size=tuple(self.settings.table_size),
            chairs=_optional_tuple(self.settings.chairs, 3, "chairs"),
            bin_xy=None if bin_xy is None else bin_xy[0],
            n_particles=n or None,
            boxes=_optional_tuple(self.settings.boxes, 6, "boxes") or (),
            base_start=tuple(self.settings.base_start),
        )

    def _build_world(self) -> World:
        camera = CameraParams(
            width=int(self.settings.camera_width),
            height=int(self.settings.camera_height),
            vfov_deg=float(self.settings.camera_vfov),
        )
        lidar = LidarParams(
            n_azimuth=int(self.settings.lidar_azimuth_rays),
            fov_deg=float(self.settings.lidar_fov),
            elevations_deg=tuple(self.settings.lidar_elevations),
        )
        physics = PhysicsParams(
            hz=float(self.settings.physics_rate),
            pad_stiffness=float(self.settings.pad_stiffness),
            pad_damping=float(self.settings.pad_damping),
        )
        dirt = DirtParams(lam=float(self.settings.spill_absorption_rate))
        gui = bool(self.settings.gui)
        if gui and not os.environ.get("DISPLAY"):
            self.get_logger().warning("gui requested but DISPLAY is not set: running headless")
            gui = False
        return World(self._scene(), gui=gui, camera=camera, lidar=lidar, physics=physics, dirt=dirt)

    # ---- inputs -------------------------------------------------------------------------------------

    def _reject(self, what: str, err: Exception) -> None:
        self.health.warn(f"rejected {what}: {err}")
        self._warn(f"rejected {what}: {err}")

    def _warn(self, text: str) -> None:
        """Log a warning about a command; each kind (numbers aside) at most once a second."""
        key = re.sub(r"[-+]?(\d+\.?\d*(e[-+]?\d+)?|nan|inf)", "#", text)
        now = time.monotonic()
        if now - self._last_warning.get(key, -math.inf) >= 1.0:
            self._last_warning[key] = now
            self.get_logger().warning(text)

    def _on_cmd_vel(self, msg: Twist) -> None:
        self.health.heard("/cmd_vel")
        try:
            with self.lock:
                self.world.set_base_velocity(*twist_to_unicycle(msg))
                self._heard("/cmd_vel")
        except ValueError as err:
            self._reject("/cmd_vel", err)

    def _on_arm(self, msg: JointState) -> None:
        self.health.heard("/arm/joint_commands")
        try:
            with self.lock:
                stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
                # A stamped command continues from its stamp (sim time); unstamped ones from now.
                clamped = self.world.set_arm_targets(
                    arm_targets(msg, self.world.arm_target),
                    arm_velocities(msg),
                    stamp - self.t_offset if stamp > 0 else None,
                )
                self._heard("/arm/joint_commands")
            if clamped:
                limits = dict(zip(robot.ARM_JOINT_NAMES, robot.V_MAX[3:]))
                asked = ", ".join(
                    f"{n} {v:.4g} to ±{limits[n]:.4g}" for n, v in zip(msg.name, msg.velocity) if n in clamped
                )
                self._warn(f"/arm/joint_commands velocities clamped to the URDF limits (rad/s): {asked}")
        except ValueError as err:
            self._reject("/arm/joint_commands", err)

    def _heard(self, topic: str) -> None:
        """A good command on ``topic`` was applied: its timeout starts again."""
        self._last_command[topic] = (self.now_sim(), time.monotonic())
        self._stale.discard(topic)

    def _stop_stale(self) -> None:
        """Brake the base (hold the arm) once its commands are ``command_timeout`` old in sim and wall time."""
        timeout = self.settings.command_timeout
        if timeout <= 0:
            return
        t, wall = self.now_sim(), time.monotonic()
        for topic, (t_last, wall_last) in self._last_command.items():
            if topic in self._stale or t - t_last <= timeout or wall - wall_last <= timeout:
                continue
            self._stale.add(topic)
            if self.world.stop_base() if topic == "/cmd_vel" else self.world.hold_arm():
                what = "base braking to rest" if topic == "/cmd_vel" else "arm held where it is"
                self.get_logger().warning(f"no {topic} for {timeout:g} s: {what}")

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        try:
            scene = self._scene()
            with self.lock:
                t = self.now_sim()
                self.world.reset(scene)
                self.tally = TruthTally()
                self.t_offset = t  # the new scene starts where the clock is
                for topic in COMMAND_TOPICS:
                    self._heard(topic)
                self._due = self._first_due(t)
                self.publish_obstacles()
                self.publish_static_frames()
        except ValueError as err:
            response.success, response.message = False, f"reset refused: {err}"
            self.get_logger().error(response.message)
            return response
        response.success = True
        response.message = (
            f"scene reset: task {scene.task}, seed {scene.seed}, {len(self.world.dirt)} particles, "
            f"chairs {[tuple(round(v, 3) for v in c) for c in self.world.scene.chairs]}"
        )
        self.get_logger().info(response.message)
        return response

    # ---- stepping and outputs -----------------------------------------------------------------------

    def step(self) -> None:
        """One physics step, then every output that is due."""
        self._stop_stale()
        self.world.step()
        if self._tallying:
            self.tally.update(self.world, self.now_sim())
        t = self.now_sim()
        stamp = to_stamp(t)
        rate = self.settings.clock_rate
        if rate <= 0 or t + 1e-9 >= self._due["clock"]:
            self._due["clock"] = max(self._due["clock"] + 1.0 / rate, t) if rate > 0 else t
            self.clock_pub.publish(Clock(clock=stamp))
        due = []
        for key, rate_param in (
            ("state", "state_rate"),
            ("odom", "odom_rate" if self.settings.odom_rate > 0 else "state_rate"),
            ("camera", "camera_rate"),
            ("lidar", "lidar_rate"),
            ("truth", "dirt_truth_rate"),
        ):
            rate = getattr(self.settings, rate_param)
            if rate > 0 and t + 1e-9 >= self._due[key]:
                self._due[key] = max(self._due[key] + 1.0 / rate, t)
                due.append(key)
        renders = [k for k in due if k not in ("state", "odom") and self._wanted(k)]
        if "state" in due or renders:
            self.publish_state(stamp)  # right before a render too: the state stream never waits on one
        if "odom" in due or renders:
            self.publish_odom(stamp)  # and the camera's and LiDAR's frames at their stamp
        for key in renders:
            {"camera": self.publish_camera, "lidar": self.publish_lidar, "truth": self.publish_truth}[key](stamp)

    def _wanted(self, key: str) -> bool:
        """Whether anyone listens to an expensive output (renders are skipped when nobody does)."""
        pubs = {
            "camera": (self.rgb_pub, self.depth_pub, self.info_pub),
            "lidar": (self.lidar_pub,),
            "truth": (self.truth_pub, self.summary_pub),
        }[key]
        return any(pub.get_subscription_count() > 0 for pub in pubs)

    def publish_state(self, stamp: TimeMsg) -> None:
        q, qd, tau = self.world.joint_state()
        self.joint_pub.publish(
            JointState(
                header=Header(stamp=stamp),
                name=list(robot.JOINT_NAMES),
                position=q.tolist(),
                velocity=qd.tolist(),
                effort=tau.tolist(),
            )
        )
        f = self.world.wrench()
        msg = WrenchStamped(header=Header(stamp=stamp, frame_id=robot.WIPER_LINK))
        (
            msg.wrench.force.x,
            msg.wrench.force.y,
            msg.wrench.force.z,
            msg.wrench.torque.x,
            msg.wrench.torque.y,
            msg.wrench.torque.z,
        ) = (float(c) for c in f)
        self.wrench_pub.publish(msg)

    def publish_odom(self, stamp: TimeMsg) -> None:
        """/odom and, while someone listens, the moving frames on /tf."""
        (x, y, yaw), (v, omega) = self.world.base_pose()
        odom = Odometry(header=Header(stamp=stamp, frame_id="odom"), child_frame_id=robot.BASE_LINK)
        odom.pose.pose.position.x, odom.pose.pose.position.y = float(x), float(y)
        odom.pose.pose.orientation = yaw_to_quaternion(float(yaw))
        odom.twist.twist.linear.x, odom.twist.twist.angular.z = float(v), float(omega)
        self.odom_pub.publish(odom)
        if self.tf_pub.get_subscription_count() > 0:  # the moving frames of the same joint positions
            q, _, _ = self.world.joint_state()
            self.tf_pub.publish(self._tf_packer.pack(stamp, *self.frames.moving_transforms(q)))

    def publish_static_frames(self) -> None:
        """/tf_static: the table in the world (this scene's), odom = world and the URDF's fixed joints."""
        edges = self.frames.static_edges(self.world.scene.table_pose)
        self.tf_static_pub.publish(tf_message(edges, to_stamp(self.now_sim())))

    def publish_camera(self, stamp: TimeMsg) -> None:
        rgb, depth, K, _ = self.world.camera()
        header = Header(stamp=stamp, frame_id=robot.CAMERA_OPTICAL_FRAME)
        self.rgb_pub.publish(array_to_image(rgb, "rgb8", header))
        self.depth_pub.publish(array_to_image(depth, "32FC1", header))
        self.info_pub.publish(camera_info(K, rgb.shape[1], rgb.shape[0], header))

    def publish_lidar(self, stamp: TimeMsg) -> None:
        points, _ = self.world.lidar()
        self.lidar_pub.publish(xyz_to_cloud(points, Header(stamp=stamp, frame_id=robot.LIDAR_LINK)))

    def publish_obstacles(self) -> None:
        """The true obstacle boxes (table, chairs, bin, boxes), latched: for evaluation only."""
        boxes = [
            ObstacleBox(
                id=name,
                pose=Pose(
                    position=Point(x=float(c[0]), y=float(c[1]), z=float(c[2])), orientation=yaw_to_quaternion(yaw)
                ),
                size=Vector3(x=float(s[0]), y=float(s[1]), z=float(s[2])),
            )
            for name, c, s, yaw in self.world.obstacle_boxes()
        ]
        header = Header(stamp=to_stamp(self.now_sim()), frame_id="world")
        self.obstacles_pub.publish(ObstacleArray(header=header, boxes=boxes))
        grey = ColorRGBA(r=0.55, g=0.5, b=0.45, a=0.6)  # the world as it is, for the view: table, chairs, bin
        markers = box_markers(header, boxes, "world", grey, self._n_boxes_shown)
        self._n_boxes_shown = len(boxes)
        self.world_markers_pub.publish(MarkerArray(markers=markers))

    def publish_truth(self, stamp: TimeMsg) -> None:
        mask = self.world.dirt_mask()
        self.truth_pub.publish(array_to_image(mask, "mono8", Header(stamp=stamp, frame_id="table")))
        self._tallying = self.summary_pub.get_subscription_count() > 0
        if self._tallying:
            summary = {
                "t": self.now_sim(),
                "dirt": self.world.dirt_summary(),
                "dirty_cells": int(np.count_nonzero(mask)),
                **self.tally.as_dict(),
            }
            self.summary_pub.publish(String(data=json.dumps(summary)))


#: Longest lag (wall s) the physics thread makes up by stepping back to back. It was 0.25 s: on the
#: loaded 2-core demo machine the sim then stepped up to 83 ms of sim time in one burst, the
#: controller's commands ran open loop meanwhile, and the pad's force read 59-118 N mid-wipe.
MAX_CATCH_UP = 0.03


def run(node: SimNode, executor: Executor, stop_spinning: threading.Event) -> None:
    """Serve callbacks in this (the main) thread while a physics thread steps the world.

    The physics thread steps at ``real_time_factor`` x wall time (in bursts between naps of at
    least 10 ms); callbacks and steps share the world under ``node.lock``. When a step (with its
    renders) runs late, the schedule catches up for at most ``MAX_CATCH_UP`` of wall time, then
    slips: a slow machine gives a lower real-time factor instead of bursts of physics that no
    controller can answer. On shutdown (Ctrl-C, SIGTERM) the physics thread finishes its step and stops before
    the world and the node are torn down.
    """
    stop = threading.Event()
    failure: list[BaseException] = []
    stepper = threading.Thread(target=_step_loop, args=(node, stop, failure), name="wipe_sim_physics")
    stepper.start()
    try:
        shutdown.spin(executor, stop_spinning)
    finally:
        stop.set()
        stepper.join()
    if failure:
        raise failure[0]


def _step_loop(node: SimNode, stop: threading.Event, failure: list) -> None:
    next_wall = time.monotonic()
    try:
        while not stop.is_set():
            with node.lock:
                node.step()
            # Let a callback waiting for the lock (a command) in: Python's lock is not fair, and in a
            # burst of steps this thread would take it straight back, so commands queued up and were
            # applied in bunches (the controller's loop then runs open for tens of ms).
            time.sleep(0)
            rtf = node.settings.real_time_factor
            if rtf <= 0:
                continue
            next_wall += node.world.dt / rtf
            now = time.monotonic()
            if now - next_wall > MAX_CATCH_UP:
                next_wall = now
            elif next_wall - now > 0.01:  # sleep in >= 10 ms naps: a loaded machine oversleeps short ones
                stop.wait(next_wall - now)
    except RCLError:
        if node.context.ok():  # a publish failing because the context went down is shutdown
            failure.append(sys.exc_info()[1])
            node.context.try_shutdown()
    except Exception as err:  # a real error: stop the node, report it from the main thread
        failure.append(err)
        node.context.try_shutdown()


def main(args=None) -> None:
    stop = shutdown.init(args)
    try:
        node = SimNode()
    except ValueError as err:  # parameters that cannot build a scene: say why, no traceback
        rclpy.logging.get_logger("wipe_sim").error(f"cannot build the scene: {err}")
        rclpy.try_shutdown()
        sys.exit(2)
    try:
        executor = executors.single_threaded()
        executor.add_node(node)
        run(node, executor, stop)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.world.close()
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
