"""The perception node (paper §III step 1, Fig. 2): camera + LiDAR in, dirt mask and obstacles out.

    python -m wipe_perception.node [--ros-args -p task:=spills ...]

Subscribes /camera/color/image_raw (rgb8), /camera/depth/image_raw (32FC1, metres),
/camera/camera_info, /lidar/points (PointCloud2 in ``lidar_link``), /odom (the base pose in the
world) and /joint_states (for the arm self-filter of the obstacle clouds). Sensor poses are the
base pose at the sensor's stamp composed with the URDF's fixed mounts
(``wipe_sim.robot``). Obstacles come from the LiDAR sweep together with the last depth image's
points (the mast camera sees over what blocks the base LiDAR; ``camera_depth_stride`` 0: LiDAR
only). Publishes /perception/dirt_mask (mono8 64×64, frame ``table``, stamped with
its camera frame), /perception/obstacles (wipe_msgs/ObstacleArray, frame ``world``: boxes fitted to
the obstacle points of every sweep until a later ray passes through them,
:mod:`wipe_perception.obstacle_map`; the points themselves on /perception/obstacle_points) and
/perception/markers (the boxes and the mask's dirty cells). The science is in
:mod:`wipe_perception.dirt_mask` and :mod:`wipe_perception.obstacles`; this file converts messages.

/diagnostics (:mod:`wipe_ros.diagnostics`): each input's rate and age (STALE when a sensor is
silent for ``max_sensor_age``), the last skipped input, the mask and obstacle compute times.

Bad input (wrong encoding, mismatched or NaN images, empty clouds, missing camera_info or odometry)
is logged, throttled, and skipped: the node keeps running.
"""

from __future__ import annotations

import re
import time
from collections import deque
from dataclasses import dataclass, replace

import numpy as np
from builtin_interfaces.msg import Time as TimeMsg
from geometry_msgs.msg import Point, Pose, Quaternion, Vector3
from nav_msgs.msg import OccupancyGrid, Odometry
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import CameraInfo, Image, JointState, PointCloud2
from std_msgs.msg import ColorRGBA, Header
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker, MarkerArray

from wipe_msgs.msg import ObstacleArray, ObstacleBox
from wipe_perception import dirt_mask as dm
from wipe_perception import obstacle_map as om
from wipe_perception import obstacles as ob
from wipe_ros import diagnostics, params, shutdown
from wipe_ros.convert import box_markers, cloud_to_xyz, mask_to_grid, mask_to_image, xyz_to_cloud
from wipe_sim import robot

# Dirt colours of the simulated world (wipe_sim.dirt.DirtParams), OpenCV 8-bit HSV: crumbs are
# yellow (rendered H = 23, S ≈ 242, V 145-227), spills purple (H = 145, S ≈ 237, V 99-155). The
# saturation floor keeps out the brown chairs (H ≈ 13, S ≈ 120) and the near-white table.
CRUMBS_HSV = (15.0, 150.0, 60.0, 32.0, 255.0, 255.0)
SPILLS_HSV = (135.0, 150.0, 50.0, 160.0, 255.0, 255.0)
TASKS = ("all", "crumbs", "spills")


@dataclass(frozen=True)
class PerceptionSettings:
    """The perception node's parameters; the obstacle pipeline's are ``obstacles.*`` (:class:`ob.ObstacleParams`)."""

    task: str = "all"
    """Which dirt the mask shows: all | crumbs | spills."""
    crumbs_hsv: tuple[float, ...] = CRUMBS_HSV
    """HSV ranges of crumbs, 6 numbers per range: h_lo s_lo v_lo h_hi s_hi v_hi (OpenCV: H 0-179,
    S and V 0-255; h_lo > h_hi wraps through red)."""
    spills_hsv: tuple[float, ...] = SPILLS_HSV
    """HSV ranges of spills, same layout as crumbs_hsv."""
    inflate_px: int = 0
    """Dilate the detected dirt by this many mask pixels (0: the detected dirt; the planner inflates it by 2 px)."""
    max_dirt_height: float = 0.03
    """Dirty points up to this height (m) above the table top count as on the table."""
    min_table_in_view: float = 0.9
    """Warn when a smaller fraction of the table's cells is in the camera's view."""
    memory: bool = True
    """Cells out of view keep their last observation (dirt_mask.DirtMap); false: each mask is one
    frame's. /perception/clear_map forgets."""
    obstacle_memory: bool = True
    """Obstacle points outlive their sweep until a later ray passes through them (obstacle_map.ObstacleMemory)."""
    obstacle_rate: float = 2.0
    """Boxes are fitted and published at most this often (Hz, sim time; every sweep updates the memory)."""
    table_pose: tuple[float, float, float, float] = (0.6, -0.5, 0.75, 0.0)
    """Table frame in the world: x, y, z of the top (m), yaw (rad)."""
    table_size: tuple[float, float] = (1.0, 1.0)
    """Table width and depth (m): the mask's extent."""
    sync_tolerance: float = 0.05
    """Colour and depth frames pair when their stamps differ by at most this (s)."""
    odom_tolerance: float = 0.2
    """A sensor frame needs odometry stamped within this (s) of it."""
    log_throttle: float = 5.0
    """Each kind of skipped-input warning is logged at most once per this many (wall) seconds."""
    camera_depth_stride: int = 4
    """Obstacles also from every n-th depth pixel of the mast camera (0: LiDAR only)."""
    camera_depth_max_age: float = 1.0
    """... from a depth image at most this (s) older or newer than the LiDAR sweep."""
    max_sensor_age: float = 2.0
    """/diagnostics reads STALE when a sensor (camera, camera_info, LiDAR, /odom) is silent this long (wall s)."""
    obstacles: ob.ObstacleParams = ob.ObstacleParams()

    def __post_init__(self):
        if self.task not in ("all", "crumbs", "spills"):
            raise ValueError(f"task must be all, crumbs or spills, got {self.task!r}")


#: The node's parameters (``python -m wipe_ros.params wipe_perception.node``), read at every use
#: but ``obstacles.voxel`` (the obstacle memory's grid, built at start).
CONFIGS = (PerceptionSettings(),)
STATIC = ("obstacles.voxel",)


# ---- message conversions (no sensor_msgs_py / cv_bridge on PyPI) ------------------------------------


def image_to_array(msg: Image) -> np.ndarray:
    """An ``rgb8``/``bgr8`` image as (H, W, 3) uint8 RGB, ``32FC1``/``16UC1`` depth as (H, W) metres."""
    channels = {
        "rgb8": (np.uint8, 3),
        "bgr8": (np.uint8, 3),
        "mono8": (np.uint8, 1),
        "32FC1": (np.float32, 1),
        "16UC1": (np.uint16, 1),
    }
    if msg.encoding not in channels:
        raise ValueError(f"unsupported image encoding {msg.encoding!r}")
    dtype, n = channels[msg.encoding]
    dtype = np.dtype(dtype).newbyteorder(">" if msg.is_bigendian else "<")
    row_bytes = msg.width * n * dtype.itemsize
    if msg.step < row_bytes or len(msg.data) < msg.step * msg.height:
        raise ValueError(
            f"{msg.encoding} image {msg.width}x{msg.height}: step {msg.step} and {len(msg.data)} bytes are too short"
        )
    rows = np.frombuffer(bytes(msg.data), np.uint8)[: msg.step * msg.height].reshape(msg.height, msg.step)
    arr = rows[:, :row_bytes].copy().view(dtype).reshape(msg.height, msg.width, n)
    if msg.encoding == "bgr8":
        return arr[..., ::-1].copy()
    if msg.encoding == "16UC1":  # REP 118: millimetres, 0 = no return
        return arr[..., 0].astype(np.float32) / 1000.0
    return arr if n == 3 else arr[..., 0].astype(np.float32 if msg.encoding == "32FC1" else np.uint8)


#: Points farther than this from the sensor (m) are no obstacle of this robot's (a broken sensor).
MAX_POINT_RANGE = 100.0
#: A pose farther than this from the world's origin (m) is a broken odometry, not a place.
MAX_POSE_DISTANCE = 1e4


def pose_to_matrix(pose: Pose) -> np.ndarray:
    """4×4 transform of a geometry_msgs/Pose; ValueError for a position that is not finite or
    beyond MAX_POSE_DISTANCE, or a quaternion that is not finite and normalizable."""
    q = pose.orientation
    quat = np.array([q.x, q.y, q.z, q.w], float)
    xyz = np.array([pose.position.x, pose.position.y, pose.position.z], float)
    norm = np.linalg.norm(quat) if np.all(np.isfinite(quat)) else np.nan
    if not (np.all(np.abs(xyz) <= MAX_POSE_DISTANCE) and np.isfinite(norm) and norm > 1e-6):
        raise ValueError(
            f"pose must be finite, within {MAX_POSE_DISTANCE:.0e} m, with a normalizable quaternion, "
            f"got position {xyz}, quaternion {quat}"
        )
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(quat / norm).as_matrix()
    T[:3, 3] = xyz
    return T


def box_to_msg(box: ob.Box) -> ObstacleBox:
    """A :class:`wipe_perception.obstacles.Box` (yaw about z) as a wipe_msgs/ObstacleBox."""
    x, y, z, w = Rotation.from_euler("z", box.yaw).as_quat()
    pose = Pose(
        position=Point(x=float(box.center[0]), y=float(box.center[1]), z=float(box.center[2])),
        orientation=Quaternion(x=x, y=y, z=z, w=w),
    )
    return ObstacleBox(
        id=box.id, pose=pose, size=Vector3(x=float(box.size[0]), y=float(box.size[1]), z=float(box.size[2]))
    )


def stamp_seconds(stamp: TimeMsg) -> float:
    """A builtin_interfaces/Time in seconds."""
    return stamp.sec + 1e-9 * stamp.nanosec


# ---- the node ----------------------------------------------------------------------------------------


class PerceptionNode(Node):
    def __init__(self) -> None:
        super().__init__("wipe_perception")
        # rclpy declares use_sim_time itself with default False; ours is True (the sim publishes
        # /clock) unless the command line or a parameter file sets it.
        if "use_sim_time" not in self._parameter_overrides:
            self.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])
        params.declare(self, *CONFIGS)
        self._read_parameters()
        params.watch(self, CONFIGS, self._read_parameters, static=STATIC)
        self._frames: dict[str, deque[Image]] = {"color": deque(maxlen=5), "depth": deque(maxlen=5)}
        self._info: CameraInfo | None = None
        # (stamp, world points, those the robot did not occupy, camera origin) of the last depth image
        self._depth_cloud: tuple[float, np.ndarray, np.ndarray, np.ndarray] | None = None
        self._depth_fused = False  # whether the obstacle memory has taken the last depth image in
        self._joints: deque[tuple[float, np.ndarray]] = deque(maxlen=200)  # (stamp, q in robot.JOINT_NAMES order)
        self._last_log: dict[str, float] = {}
        self._n_boxes_shown = 0
        self._odom: deque[tuple[float, np.ndarray]] = deque(maxlen=200)
        self.map = dm.DirtMap()
        voxel = self.settings.obstacles.voxel
        self.obstacle_memory = om.ObstacleMemory(voxel if voxel > 0 else ob.ObstacleParams.voxel)
        self._boxes_at = -np.inf  # sim time of the last published boxes
        self.create_service(Trigger, "/perception/clear_map", self._clear_map)
        self.mask_pub = self.create_publisher(Image, "/perception/dirt_mask", 1)
        self.grid_pub = self.create_publisher(OccupancyGrid, "/perception/dirt_grid", 1)
        self.obstacles_pub = self.create_publisher(ObstacleArray, "/perception/obstacles", 1)
        self.markers_pub = self.create_publisher(MarkerArray, "/perception/markers", 1)
        self.obstacle_points_pub = self.create_publisher(PointCloud2, "/perception/obstacle_points", 1)
        self.health = diagnostics.publish(self)
        inputs = [
            (Image, "/camera/color/image_raw", lambda m: self._on_frame("color", m), qos_profile_sensor_data),
            (Image, "/camera/depth/image_raw", lambda m: self._on_frame("depth", m), qos_profile_sensor_data),
            (CameraInfo, "/camera/camera_info", self._on_info, qos_profile_sensor_data),
            (PointCloud2, "/lidar/points", self._on_cloud, qos_profile_sensor_data),
            (Odometry, "/odom", self._on_odom, 10),
            (JointState, "/joint_states", self._on_joints, 10),  # optional: the arm self-filter
        ]
        for msg_type, topic, callback, qos in inputs:
            self.health.watch(topic, lambda: self.settings.max_sensor_age, required=topic != "/joint_states")
            self.create_subscription(msg_type, topic, self.health.wrap(topic, callback), qos)
        self.get_logger().info("perception ready: /perception/dirt_mask, /perception/obstacles, /perception/markers")

    def _read_parameters(self) -> None:
        self.settings = params.read(self, CONFIGS[0])

    def _skip(self, what: str, err: Exception) -> None:
        """Log a skipped input (throttled, see :meth:`_warn`); the last error of /diagnostics."""
        text = f"skipping {what}: {err}" if isinstance(err, ValueError) else f"skipping {what}: {err!r}"
        self.health.warn(text)
        self._warn(text)

    def _warn(self, text: str) -> None:
        """Log a warning, each kind of message at most once per ``log_throttle`` seconds."""
        key = re.sub(r"[-+.\d]+", "#", text)  # one throttle per reason, whatever its numbers
        now = time.monotonic()
        if now - self._last_log.get(key, -np.inf) >= self.settings.log_throttle:
            self._last_log[key] = now
            self.get_logger().warning(text)

    # ---- inputs -----------------------------------------------------------------------------------

    def _on_info(self, msg: CameraInfo) -> None:
        self._info = msg

    def _on_joints(self, msg: JointState) -> None:
        position = dict(zip(msg.name, msg.position))
        q = np.array([position.get(name, np.nan) for name in robot.JOINT_NAMES])
        if np.all(np.isfinite(q)):
            self._joints.append((stamp_seconds(msg.header.stamp), q))
        else:
            self._warn(
                f"/joint_states lacks {[n for n, v in zip(robot.JOINT_NAMES, q) if not np.isfinite(v)]}: "
                "the arm self-filter uses the complete states"
            )

    def _on_odom(self, msg: Odometry) -> None:
        try:
            self._odom.append((stamp_seconds(msg.header.stamp), pose_to_matrix(msg.pose.pose)))
        except ValueError as err:
            self._skip("/odom", err)

    def _on_frame(self, kind: str, msg: Image) -> None:
        """Approximate time sync: pair a frame with the other stream's frame nearest in stamp."""
        other = self._frames["depth" if kind == "color" else "color"]
        t = stamp_seconds(msg.header.stamp)
        match = min(other, key=lambda m: abs(stamp_seconds(m.header.stamp) - t), default=None)
        if match is None or abs(stamp_seconds(match.header.stamp) - t) > self.settings.sync_tolerance:
            self._frames[kind].append(msg)
            return
        while other and other[0] is not match:  # frames older than the pair will never pair
            other.popleft()
        other.popleft()
        color, depth = (msg, match) if kind == "color" else (match, msg)
        try:
            with self.health.timed("mask compute"):
                mask = self.compute_mask(color, depth, t)
        except Exception as err:  # bad input (ValueError) or a failure inside: log, keep serving
            self._skip("camera frame", err)
            return
        table = Header(stamp=color.header.stamp, frame_id="table")
        self.mask_pub.publish(mask_to_image(mask, table))
        self.grid_pub.publish(mask_to_grid(mask, table, tuple(self.settings.table_size)))
        self.markers_pub.publish(MarkerArray(markers=[self._mask_marker(mask, color.header.stamp)]))

    def _base_pose_at(self, t: float) -> np.ndarray:
        """T_world_base from the odometry nearest to time ``t`` (raises when none is close)."""
        if not self._odom:
            raise ValueError("no /odom received yet")
        stamp, T = min(self._odom, key=lambda s: abs(s[0] - t))
        if abs(stamp - t) > self.settings.odom_tolerance:
            raise ValueError(f"nearest /odom is {abs(stamp - t):.2f} s from the sensor frame")
        return T

    def _q_at(self, t: float) -> np.ndarray | None:
        """The joint state nearest to time ``t`` (None when none is within ``odom_tolerance``: no arm filter)."""
        if not self._joints:
            return None
        stamp, q = min(self._joints, key=lambda s: abs(s[0] - t))
        return q if abs(stamp - t) <= self.settings.odom_tolerance else None

    def _robot_at(self, t: float, params: ob.ObstacleParams, T_world_base: np.ndarray | None = None):
        """points (N, 3, world) -> which of them the robot occupied at time ``t`` (its base and arm then)."""
        T_world_base = self._base_pose_at(t) if T_world_base is None else T_world_base
        q = self._q_at(t)
        return lambda points: ob.on_robot(points, T_world_base, params, q)

    # ---- dirt mask --------------------------------------------------------------------------------

    def hsv_ranges(self) -> np.ndarray:
        """The (k, 6) HSV ranges of the dirt the ``task`` parameter selects."""
        task = self.settings.task
        if task not in TASKS:
            raise ValueError(f"unknown task {task!r}; expected one of {TASKS}")
        chosen = ("crumbs", "spills") if task == "all" else (task,)
        return np.concatenate([dm.hsv_ranges_from_flat(getattr(self.settings, f"{t}_hsv")) for t in chosen])

    def compute_mask(self, color: Image, depth: Image, t: float) -> np.ndarray:
        """The inflated 64×64 dirt mask of one colour/depth pair taken at time ``t`` (ValueError on bad input)."""
        if color.encoding not in ("rgb8", "bgr8"):
            raise ValueError(f"colour image encoding {color.encoding!r}; expected rgb8")
        if depth.encoding not in ("32FC1", "16UC1"):
            raise ValueError(f"depth image encoding {depth.encoding!r}; expected 32FC1")
        if self._info is None:
            raise ValueError("no /camera/camera_info received yet")
        K = np.asarray(self._info.k, dtype=float).reshape(3, 3)
        if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise ValueError(f"camera_info has an invalid K {list(self._info.k)}")
        rgb, z = image_to_array(color), image_to_array(depth)
        if (self._info.width, self._info.height) != (rgb.shape[1], rgb.shape[0]):
            raise ValueError(
                f"camera_info is {self._info.width}x{self._info.height}, image {rgb.shape[1]}x{rgb.shape[0]}"
            )
        T_world_cam = self._base_pose_at(t) @ robot.T_base_camera_optical
        raw = dm.dirt_mask(
            rgb,
            z,
            K,
            T_world_cam,
            self.settings.table_pose,
            self.settings.table_size,
            self.hsv_ranges(),
            0,
            self.settings.max_dirt_height,
        )
        stride = int(self.settings.camera_depth_stride)
        if stride > 0:  # the robot filtered out at the image's own time: it moves before the next sweep
            cloud = ob.depth_points(z, K, T_world_cam, stride)
            robot_then = self._robot_at(t, self.obstacle_params())
            self._depth_cloud = (t, cloud, cloud[~robot_then(cloud)], T_world_cam[:3, 3])
            self._depth_fused = False
        else:
            self._depth_cloud = None
        in_view = dm.visible_cells(z, K, T_world_cam, self.settings.table_pose, self.settings.table_size)
        if not self.settings.memory:
            self.map.clear()  # this frame alone: the cells out of its view read clean
        self.map.update(raw, in_view)
        if in_view.mean() < self.settings.min_table_in_view:
            rest = "keep their last observation" if self.settings.memory else "read clean"
            self._warn(
                f"only {100 * in_view.mean():.0f} % of the table is in the camera's view: the other cells "
                f"{rest} ({100 * self.map.unseen:.0f} % never seen, read clean)"
            )
        return self.map.mask(int(self.settings.inflate_px))

    def _clear_map(self, _request, response: Trigger.Response) -> Trigger.Response:
        self.map.clear()
        response.success, response.message = (
            True,
            ("dirt map cleared: every cell unseen (the obstacle memory stays: rays clear it)"),
        )
        self.get_logger().info(response.message)
        return response

    def _mask_marker(self, mask: np.ndarray, stamp: TimeMsg) -> Marker:
        """The dirty cells as a cube list on the table top, in the world frame."""
        w, h = self.settings.table_size
        rows, cols = np.nonzero(mask)
        xy = np.column_stack(((cols + 0.5) * w / mask.shape[1], (rows + 0.5) * h / mask.shape[0]))
        p_world = dm.transform_points(
            dm.table_transform(self.settings.table_pose), np.column_stack((xy, np.zeros(len(xy))))
        )
        marker = Marker(
            header=Header(stamp=stamp, frame_id="world"),
            ns="dirt_mask",
            id=0,
            type=Marker.CUBE_LIST,
            action=Marker.ADD,
            scale=Vector3(x=w / mask.shape[1], y=h / mask.shape[0], z=0.005),
            color=ColorRGBA(r=1.0, g=0.3, b=0.0, a=0.8),
        )
        marker.pose.orientation.w = 1.0
        marker.points = [Point(x=float(x), y=float(y), z=float(z) + 0.003) for x, y, z in p_world]
        return marker

    # ---- obstacles --------------------------------------------------------------------------------

    def obstacle_params(self) -> ob.ObstacleParams:
        """The obstacle pipeline's tunables, from the node's parameters."""
        return replace(self.settings.obstacles, table_size=self.settings.table_size)

    def _on_cloud(self, msg: PointCloud2) -> None:
        with self.health.timed("obstacles compute"):
            self._obstacles_from(msg)

    def _obstacles_from(self, msg: PointCloud2) -> None:
        try:
            points = cloud_to_xyz(msg)
            points = points[np.linalg.norm(points, axis=1) <= MAX_POINT_RANGE]
            if len(points) == 0:
                raise ValueError(f"the cloud has no finite points within {MAX_POINT_RANGE:.0f} m")
            t = stamp_seconds(msg.header.stamp)
            T_world_base = self._base_pose_at(t)
            T_world_lidar = T_world_base @ robot.T_base_lidar
            points_world = dm.transform_points(T_world_lidar, points)
            params = self.obstacle_params()
            robot_now = self._robot_at(t, params, T_world_base)
            rays = [(T_world_lidar[:3, 3], points_world)]
            returns = [points_world[~robot_now(points_world)]]
            depth = self._depth_cloud
            if depth is not None and abs(depth[0] - t) <= self.settings.camera_depth_max_age:
                returns.append(depth[2])
                if not self._depth_fused:  # its rays clear the memory once: again they would clear nothing new
                    rays.append((depth[3], depth[1]))
                    self._depth_fused = True
            table_points, others = ob.obstacle_points(
                np.concatenate(returns), T_world_base, params, self.settings.table_pose
            )
            remembered = None  # without memory every point is the latest sweep's
            if self.settings.obstacle_memory:
                others = self.obstacle_memory.update(others, rays, robot_now)
                remembered = self.obstacle_memory.remembered
            if 0.0 <= t - self._boxes_at < 1.0 / max(float(self.settings.obstacle_rate), 1e-3):  # (t back: a sim reset)
                return
            self._boxes_at = t
            boxes = ob.boxes_from(
                table_points, others, T_world_base, params, self.settings.table_pose, remembered=remembered
            )
        except Exception as err:  # bad input (ValueError) or a failure inside: log, keep serving
            self._skip("LiDAR cloud", err)
            return
        header = Header(stamp=msg.header.stamp, frame_id="world")
        self.obstacle_points_pub.publish(xyz_to_cloud(others, header))
        box_msgs = [box_to_msg(b) for b in boxes]
        self.obstacles_pub.publish(ObstacleArray(header=header, boxes=box_msgs))
        blue, brown = ColorRGBA(r=0.2, g=0.6, b=1.0, a=0.4), ColorRGBA(r=0.6, g=0.4, b=0.2, a=0.4)
        markers = box_markers(
            header, box_msgs, "obstacles", blue, self._n_boxes_shown, "obstacle_ids", tint={"table": brown}
        )
        self._n_boxes_shown = len(box_msgs)
        self.markers_pub.publish(MarkerArray(markers=markers))


def main(args=None) -> None:
    # Signals are handled by wipe_ros.shutdown, not by rclpy: under load rclpy's own SIGTERM
    # handler now and then left this node spinning (seen in tests/wipe_perception/test_perception_node.py).
    shutdown.run_node(PerceptionNode, args)


if __name__ == "__main__":
    main()
