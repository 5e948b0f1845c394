"""The perception node in its own process, fed synthetic camera, odometry and LiDAR messages.

Checks the plumbing end to end (conversions, sensor poses from /odom and the URDF mounts, the
colour/depth pairing) against the pure functions, and that bad input is skipped with a log line
while the node keeps serving.
"""

from __future__ import annotations

import subprocess
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from nav_msgs.msg import OccupancyGrid, Odometry  # noqa: E402
from perception_synthetic import TABLE_POSE, TABLE_SIZE, box_surface, intrinsics, render  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image, PointCloud2  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

from wipe_msgs.msg import ObstacleArray  # noqa: E402
from wipe_perception import dirt_mask as dm  # noqa: E402
from wipe_perception.node import CRUMBS_HSV, SPILLS_HSV, image_to_array  # noqa: E402
from wipe_ros.convert import cloud_to_xyz, xyz_to_cloud  # noqa: E402
from wipe_sim import robot  # noqa: E402
from wipe_sim.dirt import DirtParams  # noqa: E402

W, H = 160, 120
K = intrinsics(W, H, fov_y_deg=60.0)
BASE = (0.15, 0.0, 0.0)  # base pose (x, y, yaw): the mast camera looks over the table
SPILLS_RGB = tuple(round(255 * c) for c in DirtParams().spill_rgba[:3])  # the world's spill colour
CHAIRS = [((1.1, 0.95, 0.45), (0.42, 0.42, 0.9), 0.4), ((2.0, 0.3, 0.45), (0.42, 0.42, 0.9), -0.2)]


class Harness:
    def __init__(self, node):
        self.node = node
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(node)
        self.pubs = {
            t: node.create_publisher(m, t, 10)
            for t, m in [
                ("/camera/color/image_raw", Image),
                ("/camera/depth/image_raw", Image),
                ("/camera/camera_info", CameraInfo),
                ("/lidar/points", PointCloud2),
                ("/odom", Odometry),
            ]
        }
        self.got = {"mask": [], "obstacles": [], "markers": [], "points": [], "grid": []}
        node.create_subscription(OccupancyGrid, "/perception/dirt_grid", self.got["grid"].append, 10)
        node.create_subscription(PointCloud2, "/perception/obstacle_points", self.got["points"].append, 10)
        node.create_subscription(Image, "/perception/dirt_mask", self.got["mask"].append, 10)
        node.create_subscription(ObstacleArray, "/perception/obstacles", self.got["obstacles"].append, 10)
        node.create_subscription(MarkerArray, "/perception/markers", self.got["markers"].append, 10)

    def spin_for(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)

    def wait_for(self, key, count=1, timeout=10.0):
        end = time.monotonic() + timeout
        while len(self.got[key]) < count and time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.05)
        return self.got[key][count - 1] if len(self.got[key]) >= count else None

    def clear_map(self):
        from std_srvs.srv import Trigger

        client = self.node.create_client(Trigger, "/perception/clear_map")
        assert client.wait_for_service(timeout_sec=10.0)
        future = client.call_async(Trigger.Request())
        self.executor.spin_until_future_complete(future, timeout_sec=10.0)
        self.node.destroy_client(client)
        assert future.done() and future.result().success

    def stamp(self, sec):
        return rclpy.time.Time(seconds=sec).to_msg()

    def publish_odom(self, sec):
        x, y, yaw = BASE
        msg = Odometry()
        msg.header.stamp, msg.header.frame_id, msg.child_frame_id = self.stamp(sec), "odom", "base_link"
        msg.pose.pose.position.x, msg.pose.pose.position.y = x, y
        q = Rotation.from_euler("z", yaw).as_quat()
        o = msg.pose.pose.orientation
        o.x, o.y, o.z, o.w = (float(v) for v in q)
        self.pubs["/odom"].publish(msg)

    def publish_camera(self, sec, rgb, depth, color_encoding="rgb8", info=True):
        stamp = self.stamp(sec)
        if info:
            self.pubs["/camera/camera_info"].publish(CameraInfo(width=W, height=H, k=K.reshape(-1).tolist()))
        h, w = rgb.shape[:2]
        self.pubs["/camera/color/image_raw"].publish(
            Image(
                height=h,
                width=w,
                encoding=color_encoding,
                step=3 * w,
                data=rgb.tobytes(),
                header=_header(stamp, "camera"),
            )
        )
        h, w = depth.shape
        self.pubs["/camera/depth/image_raw"].publish(
            Image(
                height=h,
                width=w,
                encoding="32FC1",
                step=4 * w,
                data=depth.astype("<f4").tobytes(),
                header=_header(stamp, "camera"),
            )
        )


def _header(stamp, frame_id):
    from std_msgs.msg import Header

    return Header(stamp=stamp, frame_id=frame_id)


def camera_pose():
    return robot.T_world_base(*BASE) @ robot.T_base_camera_optical


@pytest.fixture(scope="module")
def harness(start_node):
    proc = start_node("wipe_perception.node", merge_output=True)
    rclpy.init()
    node = rclpy.create_node("perception_test_driver")
    h = Harness(node)
    end = time.monotonic() + 20
    # Handshake: publish until the node answers on both paths, so no later message is lost to discovery.
    rgb, depth = render(K, camera_pose(), W, H)
    while not (h.got["mask"] and h.got["obstacles"]):
        assert time.monotonic() < end and proc.poll() is None, "perception node did not come up"
        h.publish_odom(1.0)
        h.publish_camera(1.0, rgb, depth)
        h.pubs["/lidar/points"].publish(xyz_to_cloud(np.array([[1.0, 0.0, 0.3]]), _header(h.stamp(1.0), "lidar_link")))
        h.spin_for(0.2)
    for got in h.got.values():
        got.clear()
    yield h, proc
    node.destroy_node()
    rclpy.shutdown()
    proc.terminate()
    try:
        out, _ = proc.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        pytest.fail(f"the node did not exit on SIGTERM: {proc.communicate()[0]}")
    assert proc.returncode == 0, out
    assert "Traceback" not in out, out
    # The bad inputs of the tests were logged, not silently dropped.
    assert "skipping camera frame" in out and "skipping LiDAR cloud: the cloud has no finite points" in out, out


def test_mask_matches_the_pure_pipeline(harness):
    h, _ = harness
    rgb, depth = render(K, camera_pose(), W, H, [(0.3, 0.2, 0.45, 0.3, SPILLS_RGB)])
    h.publish_odom(10.0)
    h.spin_for(0.2)
    h.publish_camera(10.0, rgb, depth)
    msg = h.wait_for("mask")
    assert msg is not None, "no mask published"
    assert (msg.encoding, msg.width, msg.height, msg.header.frame_id) == ("mono8", 64, 64, "table")
    assert msg.header.stamp.sec == 10
    expected = dm.dirt_mask(
        rgb, depth, K, camera_pose(), TABLE_POSE, TABLE_SIZE, CRUMBS_HSV + SPILLS_HSV, inflate_px=0
    )  # the node's default: the detected dirt
    got = image_to_array(msg)
    assert got.any() and np.array_equal(got, expected)
    markers = h.wait_for("markers")
    assert markers is not None
    (cubes,) = [m for m in markers.markers if m.ns == "dirt_mask"]
    assert cubes.header.frame_id == "world" and len(cubes.points) == np.count_nonzero(got)
    grid = h.wait_for("grid")  # the same mask as an OccupancyGrid on the table top
    assert grid is not None and grid.header.frame_id == "table" and (grid.info.width, grid.info.height) == (64, 64)
    assert grid.info.resolution == pytest.approx(TABLE_SIZE[0] / 64)
    assert np.array_equal(np.array(grid.data).reshape(64, 64), np.where(got > 0, 100, 0))


def test_bad_camera_input_is_skipped_and_the_node_keeps_going(harness):
    h, proc = harness
    rgb, depth = render(K, camera_pose(), W, H, [(0.6, 0.6, 0.7, 0.7, SPILLS_RGB)])
    h.clear_map()  # forget the earlier tests' dirt: a frame that sees nothing then reads clean
    n = len(h.got["mask"])
    h.publish_odom(20.0)
    h.spin_for(0.2)
    h.publish_camera(20.0, rgb, depth, color_encoding="bgra8")  # an encoding the node does not take
    h.publish_camera(20.05, rgb, depth[:-10])  # depth of another size
    h.publish_camera(20.1, rgb, np.full_like(depth, np.nan))  # all NaN: a clean (empty) mask
    h.publish_camera(35.0, rgb, depth)  # no odometry near this stamp
    h.spin_for(1.0)
    assert proc.poll() is None
    masks = h.got["mask"][n:]
    assert len(masks) == 1 and not image_to_array(masks[0]).any()
    h.publish_camera(20.15, rgb, depth)
    msg = h.wait_for("mask", n + 2)
    assert msg is not None and image_to_array(msg)[40, 40] == 255


def test_cells_out_of_view_keep_their_last_observation(harness):
    h, _ = harness
    rgb, depth = render(K, camera_pose(), W, H, [(0.3, 0.2, 0.45, 0.3, SPILLS_RGB)])
    h.publish_odom(40.0)
    h.spin_for(0.2)
    n = len(h.got["mask"])
    h.publish_camera(40.0, rgb, depth)
    seen = h.wait_for("mask", n + 1)
    h.publish_camera(40.1, rgb, np.full_like(depth, np.nan))  # the view blocked: nothing seen
    blocked = h.wait_for("mask", n + 2)
    assert seen is not None and blocked is not None
    assert image_to_array(seen).any() and np.array_equal(image_to_array(blocked), image_to_array(seen))
    h.clear_map()
    h.publish_camera(40.15, rgb, np.full_like(depth, np.nan))
    cleared = h.wait_for("mask", n + 3)
    assert cleared is not None and not image_to_array(cleared).any()


def test_obstacles_from_a_cloud_in_the_lidar_frame(harness):
    h, proc = harness
    rng = np.random.default_rng(0)
    world = np.concatenate(
        [box_surface((1.1, 0.0, 0.375), (1.0, 1.0, 0.75), 0.0, 4000, rng)]
        + [box_surface(*c, 1500, rng) for c in CHAIRS]
        + [np.column_stack((rng.uniform(-1, 3, (2000, 2)), np.zeros(2000)))]
    )
    T_world_lidar = robot.T_world_base(*BASE) @ robot.T_base_lidar
    lidar = dm.transform_points(np.linalg.inv(T_world_lidar), world)
    h.publish_odom(30.0)
    h.spin_for(0.2)
    h.pubs["/lidar/points"].publish(xyz_to_cloud(np.empty((0, 3)), _header(h.stamp(30.0), "lidar_link")))
    h.pubs["/lidar/points"].publish(xyz_to_cloud(lidar, _header(h.stamp(30.0), "lidar_link")))
    msg = h.wait_for("obstacles")
    assert msg is not None and proc.poll() is None
    assert msg.header.frame_id == "world"
    boxes = {b.id: b for b in msg.boxes}
    assert set(boxes) == {"table", "chair_0", "chair_1"}
    remembered = h.wait_for("points")  # the obstacle memory's points: the chairs' (not the table's, floor's)
    assert remembered is not None and remembered.header.frame_id == "world"
    xyz = cloud_to_xyz(remembered)
    assert len(xyz) > 100 and xyz[:, 2].min() > 0.03
    in_chair = np.zeros(len(xyz), bool)
    for (cx, cy, _), (sx, sy, _), yaw in CHAIRS:
        d = xyz[:, :2] - (cx, cy)
        u, v = d @ (np.cos(yaw), np.sin(yaw)), d @ (-np.sin(yaw), np.cos(yaw))
        in_chair |= (np.abs(u) <= sx / 2 + 0.03) & (np.abs(v) <= sy / 2 + 0.03)
    assert in_chair.all()
    assert boxes["table"].pose.position.x == pytest.approx(1.1, abs=0.02)
    h.spin_for(0.3)
    labels = [m.text for arr in h.got["markers"] for m in arr.markers if m.ns == "obstacle_ids"]
    assert sorted(labels) == sorted(boxes)
    for (cx, cy, _), _, yaw in CHAIRS:
        b = min(msg.boxes, key=lambda b: np.hypot(b.pose.position.x - cx, b.pose.position.y - cy))
        assert np.hypot(b.pose.position.x - cx, b.pose.position.y - cy) < 0.02
        q = b.pose.orientation
        found = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_euler("xyz")[2]
        assert abs((found - yaw + np.pi / 4) % (np.pi / 2) - np.pi / 4) < np.deg2rad(2)


def test_task_parameter_selects_the_colour_ranges(harness):
    # In this process (rclpy is up): the node class itself, no spinning needed.
    from wipe_perception.node import CRUMBS_HSV, SPILLS_HSV, PerceptionNode

    node = PerceptionNode()
    try:
        assert node.hsv_ranges().tolist() == [list(CRUMBS_HSV), list(SPILLS_HSV)]
        node.set_parameters([rclpy.parameter.Parameter("task", value="spills")])
        assert node.hsv_ranges().tolist() == [list(SPILLS_HSV)]
        soup = node.set_parameters([rclpy.parameter.Parameter("task", value="soup")])[0]
        assert not soup.successful and "task must be all, crumbs or spills" in soup.reason
        assert node.hsv_ranges().tolist() == [list(SPILLS_HSV)]  # the refused value never applied
        assert node.get_parameter("use_sim_time").value is True  # the default for every node of the graph
    finally:
        node.destroy_node()


def test_an_odometry_pose_that_is_not_a_pose_is_refused_not_fatal():
    """bench_faults found wipe_perception exiting on an /odom with a zero quaternion: the pose is
    now refused with a ValueError (the node logs and drops it); an unnormalized one is normalized."""
    from geometry_msgs.msg import Pose

    from wipe_perception.node import pose_to_matrix

    pose = Pose()
    pose.orientation.w = 0.0
    with pytest.raises(ValueError, match="normalizable quaternion"):
        pose_to_matrix(pose)
    pose.orientation.w, pose.position.x = 1.0, float("nan")
    with pytest.raises(ValueError, match="finite"):
        pose_to_matrix(pose)
    pose.position.x, pose.orientation.z, pose.orientation.w = 1.0, 2.0, 2.0  # 90 deg about z, norm 2.83
    T = pose_to_matrix(pose)
    np.testing.assert_allclose(T[:3, :3] @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-12)
    assert T[0, 3] == 1.0
