"""ROS 2 node ``wipe_trajopt``: the service /trajopt/plan (wipe_msgs/srv/PlanTrajectory).

Converts the request (wipe, obstacle boxes, start state; empty fields: the latest /joint_states
and /perception/obstacles), calls :func:`wipe_trajopt.planner.Planner.plan`, answers with the
JointTrajectory (base_x, base_y, base_yaw, arm_joint_1..7: positions and velocities at most 0.1 s
apart along the plan's motion, see PlanResult.resampled),
the contact window, solve time and largest violation, and publishes it on /trajopt/trajectory.
A re-plan of the same wipe warm-starts from the previous plan. Bad requests get success=false and the reason.
"""

from __future__ import annotations

import json

import numpy as np
from builtin_interfaces.msg import Duration
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from wipe_msgs.msg import ObstacleArray
from wipe_msgs.srv import PlanTrajectory
from wipe_ros.convert import yaw_from_quaternion
from wipe_ros2cli import shutdown

from .kinematics import JOINT_NAMES
from .planner import Planner
from .reference import ReferenceParams

# name: (default, description). bringup/params/wipe_trajopt.yaml sets them.
PARAMETERS = {
    "table_pose": ([0.6, -0.5, 0.75, 0.0], "table frame in the world: x, y, z_top (m), yaw (rad)"),
    "table_size": ([1.0, 1.0], "table width and depth (m)"),
    "wipe_speed": (ReferenceParams.v, "pad speed along the wipe (m/s), paper §VI"),
    "hover": (ReferenceParams.hover, "height of the approach and retreat poses above the table (m)"),
    "drive_speed_fraction": (
        ReferenceParams.drive_speed_fraction,
        "speeds of the drive before the wipe (the arm carried) as a fraction of the base's URDF limits",
    ),
    "urdf_path": ("", "robot URDF; empty: wipe_sim.robot.urdf_path()"),
    "workspace_radius": (10.0, "a start state's base must lie within this distance (m) of the table frame's origin"),
    "obstacle_margin": (
        0.05,
        "perceived obstacles (all but the table) grow by this much on every side (m): "
        "perception places boxes to within ~5 cm and sees some from one side only",
    ),
}


def check_box(b, field: str) -> None:
    """ValueError naming ``field`` unless the ObstacleBox has a finite centre, a finite positive
    size and a finite, normalizable orientation."""
    q = b.pose.orientation
    numbers = {
        "pose.position": (b.pose.position.x, b.pose.position.y, b.pose.position.z),
        "pose.orientation": (q.x, q.y, q.z, q.w),
        "size": (b.size.x, b.size.y, b.size.z),
    }
    for name, values in numbers.items():
        if not np.all(np.isfinite(values)):
            raise ValueError(f"{field}.{name} must be finite, got {values}")
    if min(numbers["size"]) <= 0.0:
        raise ValueError(f"{field}.size is non-positive on an axis (before any margin): {numbers['size']}")
    if np.linalg.norm(numbers["pose.orientation"]) < 1e-6:
        raise ValueError(f"{field}.pose.orientation is not a rotation (norm ~0)")


def boxes_of(msg: ObstacleArray, margin: float = 0.0) -> list:
    """ObstacleBox messages -> (centre, size, yaw) tuples (yaw only: the boxes stand on the floor),
    each grown by ``margin`` on each side of its footprint, after :func:`check_box`. The box with id
    ``table`` is left out: the table is the known one of ``table_pose`` (a LiDAR fit of it, its
    legs hidden by the bin or a chair, can lie decimetres off and block the robot's own side)."""
    for i, b in enumerate(msg.boxes):
        check_box(b, f"obstacles.boxes[{i}]")
    return [
        (
            (b.pose.position.x, b.pose.position.y, b.pose.position.z),
            (b.size.x + 2.0 * margin, b.size.y + 2.0 * margin, b.size.z),
            yaw_from_quaternion(b.pose.orientation),
        )
        for b in msg.boxes
        if b.id != "table"
    ]


def state_of(msg: JointState) -> np.ndarray:
    """The 10-D state from a JointState naming all of JOINT_NAMES (any order); ValueError otherwise."""
    if len(msg.name) != len(msg.position):
        raise ValueError(f"joint state has {len(msg.name)} names but {len(msg.position)} positions")
    index = {n: i for i, n in enumerate(msg.name)}
    missing = [n for n in JOINT_NAMES if n not in index]
    if missing:
        raise ValueError(f"joint state lacks joints {missing} (needs {list(JOINT_NAMES)})")
    if len(index) != len(msg.name):
        raise ValueError(f"joint state names a joint twice: {list(msg.name)}")
    state = np.array([msg.position[index[n]] for n in JOINT_NAMES], float)
    if not np.all(np.isfinite(state)):
        raise ValueError(f"joint state positions must be finite, got {state.tolist()}")
    return state


def trajectory_msg(result, frame_id: str = "odom") -> JointTrajectory:
    msg = JointTrajectory()
    msg.header.frame_id = frame_id
    msg.joint_names = list(JOINT_NAMES)
    for t, x, v in zip(*result.resampled()):
        sec = int(t)
        msg.points.append(
            JointTrajectoryPoint(
                positions=x.tolist(),
                velocities=v.tolist(),
                time_from_start=Duration(sec=sec, nanosec=int(round((t - sec) * 1e9))),
            )
        )
    return msg


class TrajoptNode(Node):
    def __init__(self):
        super().__init__("wipe_trajopt")
        if "use_sim_time" not in self._parameter_overrides:  # rclpy's default is False; the sim has /clock
            self.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])
        for name, (default, description) in PARAMETERS.items():
            self.declare_parameter(name, default, ParameterDescriptor(description=description))
        p = {n: self.get_parameter(n).value for n in PARAMETERS}
        self.table_pose, self.table_size = tuple(p["table_pose"]), tuple(p["table_size"])
        if p["urdf_path"]:
            urdf = p["urdf_path"]
        else:
            from wipe_sim.robot import urdf_path

            urdf = urdf_path()
        self.planner = Planner(
            urdf,
            ReferenceParams(
                v=float(p["wipe_speed"]), hover=float(p["hover"]), drive_speed_fraction=float(p["drive_speed_fraction"])
            ),
        )
        self.planner.ocp()  # build the solver now, not in the first request
        self.previous = None
        self.joint_state: JointState | None = None
        self.obstacles: ObstacleArray | None = None
        self.create_subscription(JointState, "/joint_states", lambda m: setattr(self, "joint_state", m), 10)
        self.create_subscription(ObstacleArray, "/perception/obstacles", lambda m: setattr(self, "obstacles", m), 10)
        self.publisher = self.create_publisher(JointTrajectory, "/trajopt/trajectory", 10)
        self.create_service(PlanTrajectory, "/trajopt/plan", self.on_plan)
        self.get_logger().info("serving /trajopt/plan")

    def check_state(self, state: np.ndarray) -> None:
        """ValueError unless the base lies within ``workspace_radius`` of the table and every arm
        joint within its URDF limits (1e-3 rad of slack)."""
        radius = float(self.get_parameter("workspace_radius").value)
        distance = float(np.hypot(state[0] - self.table_pose[0], state[1] - self.table_pose[1]))
        if distance > radius:
            raise ValueError(
                f"start_state's base is {distance:.1f} m from the table, beyond workspace_radius {radius} m"
            )
        lower, upper = self.planner.chain.lower, self.planner.chain.upper
        out = [
            f"{JOINT_NAMES[i]} {state[i]:.3f} not in [{lower[i]:.3f}, {upper[i]:.3f}]"
            for i in range(3, len(JOINT_NAMES))
            if not lower[i] - 1e-3 <= state[i] <= upper[i] + 1e-3
        ]
        if out:
            raise ValueError("start_state outside the joint limits: " + "; ".join(out))

    def on_plan(self, request: PlanTrajectory.Request, response: PlanTrajectory.Response):
        try:
            if request.start_state.name or len(request.start_state.position):
                state = state_of(request.start_state)
            elif self.joint_state is not None:
                state = state_of(self.joint_state)
            else:
                raise ValueError("no start_state in the request and no /joint_states received yet")
            self.check_state(state)
            margin = float(self.get_parameter("obstacle_margin").value)
            source = request.obstacles if request.obstacles.boxes else self.obstacles
            boxes = boxes_of(source, margin) if source is not None else []
            wipe = (request.wipe.x, request.wipe.y, request.wipe.theta, request.wipe.length)
            if not np.all(np.isfinite(wipe)) or wipe[3] <= 0.0:
                raise ValueError(f"wipe must be finite with a positive length, got {wipe}")
        except ValueError as e:
            response.success, response.message = False, f"bad request: {e}"
            self.get_logger().warn(response.message)
            return response
        # Warm start from the previous plan when re-planning the same wipe (a new wipe: the cheap guess).
        warm = self.previous[1] if self.previous is not None and np.allclose(self.previous[0], wipe) else None
        result = self.planner.plan(state, wipe, boxes, self.table_pose, self.table_size, warm)
        response.success, response.message = result.success, result.message
        response.solve_time = float(result.solve_time)
        response.max_violation = float(min(result.max_violation, 1e300))
        if len(result.states):
            response.trajectory = trajectory_msg(result)
            response.trajectory.header.stamp = self.get_clock().now().to_msg()
            response.contact_start, response.contact_end = map(float, result.contact_window)
        if result.success:
            self.previous = (wipe, result)
            self.publisher.publish(response.trajectory)
        # Each answer names its request as Planner.plan takes it (the obstacles grown by the
        # margin), to replay it in-process.
        request_json = json.dumps(
            {
                "state": np.round(state, 5).tolist(),
                "wipe": np.round(wipe, 5).tolist(),
                "obstacles": [
                    [np.round(c, 4).tolist(), np.round(sz, 4).tolist(), round(float(yaw), 4)] for c, sz, yaw in boxes
                ],
            }
        )
        if result.success:
            self.get_logger().info(
                f"planned in {result.solve_time * 1e3:.0f} ms, contact {result.contact_window}; request {request_json}"
            )
        else:
            self.get_logger().warn(f"plan failed: {result.message}; request {request_json}")
        return response


def main(args=None) -> None:
    shutdown.run_node(TrajoptNode, args)


if __name__ == "__main__":
    main()
