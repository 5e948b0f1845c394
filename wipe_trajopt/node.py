"""ROS 2 node ``wipe_trajopt``: the service /trajopt/plan (wipe_msgs/srv/PlanTrajectory).

Checks the request (:mod:`wipe_trajopt.validate`; empty fields: the latest /joint_states and
/perception/obstacles, refused when absent or older than ``max_state_age``, ``max_obstacle_age``),
calls :func:`wipe_trajopt.planner.Planner.plan` within its budget (in a child process, killed
and restarted when one solver call runs past it: :mod:`wipe_trajopt.worker`), answers with the JointTrajectory
(base_x, base_y, base_yaw, arm_joint_1..7: positions and velocities at most 0.1 s apart along the
plan's motion, see PlanResult.resampled), the contact window, solve time and largest violation,
and publishes it on /trajopt/trajectory. A re-plan of the same request warm-starts from the
previous plan. Bad requests get success=false and the reason; a request while a plan runs gets
success=false, busy (the service has a thread pool of its own, beside the subscriptions).
/diagnostics (:mod:`wipe_ros.diagnostics`): the inputs' rates and ages (ROS time minus the latest
stamp, STALE beyond ``max_state_age``, ``max_obstacle_age``), the last refusal, the solve time.
"""

from __future__ import annotations

import dataclasses
import json
import threading
import time
from dataclasses import dataclass

import numpy as np
from builtin_interfaces.msg import Duration
from nav_msgs.msg import Path
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from wipe_msgs.msg import ObstacleArray
from wipe_msgs.srv import PlanTrajectory
from wipe_ros import diagnostics, params, shutdown
from wipe_ros.convert import path_msg
from wipe_ros.executors import EventsWithWorkers, worker_node
from wipe_ros.latest import LatestReader

from . import validate
from .kinematics import JOINT_NAMES, TOOL_FRAME, Chain, tool_pose_function
from .planner import PlanBudget, Planner
from .reference import ReferenceParams
from .worker import SolveWorker, WorkerError


@dataclass(frozen=True)
class TrajoptSettings:
    """The node's parameters: its own, the reference's (``reference.*``) and the budget's (``budget.*``)."""

    table_pose: tuple[float, float, float, float] = (0.6, -0.5, 0.75, 0.0)
    """Table frame in the world: x, y, z_top (m), yaw (rad)."""
    table_size: tuple[float, float] = (1.0, 1.0)
    """Table width and depth (m)."""
    urdf_path: str = ""
    """Robot URDF; empty: wipe_sim.robot.urdf_path()."""
    workspace_radius: float = validate.WORKSPACE_RADIUS
    """A start state's base must lie within this distance (m) of the table frame's origin."""
    obstacle_margin: float = 0.05
    """Perceived obstacles (all but the table) grow by this on every side (m): perception places
    boxes to within ~5 cm and sees some from one side only."""
    max_state_age: float = 0.5
    """A request without start_state is refused when the latest /joint_states is older (s)."""
    max_obstacle_age: float = 3.0
    """A request without obstacles is refused when the latest /perception/obstacles is older (s)."""
    require_obstacles: bool = True
    """A request without obstacles is refused until /perception/obstacles has arrived; false: the table alone."""
    reference: ReferenceParams = ReferenceParams()
    budget: PlanBudget = PlanBudget()


#: The node's parameters (``python -m wipe_ros.params wipe_trajopt.node``); a change applies to the
#: next request, but to those the solver is built from (STATIC: restart the node).
CONFIGS = (TrajoptSettings(),)
STATIC = ("table_pose", "table_size", "urdf_path") + tuple(
    f"reference.{f.name}" for f in dataclasses.fields(ReferenceParams)
)
#: A request re-plans the previous one (and warm-starts from it) when its wipe is the same and its
#: start state and boxes are within this (m, rad) of the previous one's.
REPLAN_TOLERANCE = 0.05

#: ObstacleArray -> (centre, size, yaw) boxes, checked (wipe_planner's node reads the perceived boxes so too).
boxes_of = validate.obstacle_array


def stamp_seconds(stamp) -> float:
    return stamp.sec + 1e-9 * stamp.nanosec


def same_request(a, b) -> bool:
    """Whether two (state, wipe, boxes) requests are one re-planned: see REPLAN_TOLERANCE."""
    (xa, wa, ba), (xb, wb, bb) = a, b
    if len(ba) != len(bb) or not np.allclose(wa, wb):
        return False
    flat = [np.concatenate([x] + [np.r_[c, s, yaw] for c, s, yaw in boxes]) for x, boxes in ((xa, ba), (xb, bb))]
    return float(np.max(np.abs(flat[0] - flat[1]))) <= REPLAN_TOLERANCE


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
        params.declare(self, *CONFIGS)
        self.settings = params.read(self, CONFIGS[0])
        self.table_pose, self.table_size = self.settings.table_pose, self.settings.table_size
        urdf = self.settings.urdf_path
        if not urdf:
            from wipe_sim.robot import urdf_path

            urdf = urdf_path()
        # The planner in a child process that a plan past its budget can end (wipe_trajopt.worker);
        # its solver is built now, not in the first request.
        self.solver = SolveWorker(Planner, urdf, self.settings.reference)
        self.chain = Chain.from_urdf(urdf, JOINT_NAMES)  # the limits the requests are checked against
        self.tool_pose = tool_pose_function(self.chain, TOOL_FRAME)
        if self.solver.start_error:
            raise RuntimeError(self.solver.start_error)
        params.watch(self, CONFIGS, self._read_parameters, static=STATIC)
        self.previous = None  # ((state, wipe, boxes), result) of the last plan, when it succeeded
        self._joint_states = LatestReader(self, JointState, "/joint_states")  # 120 Hz: read when asked
        self.obstacles: tuple[float, list] | None = None  # the latest valid /perception/obstacles: stamp (s), boxes
        self.busy, self.busy_since = threading.Lock(), 0.0
        self.health = diagnostics.publish(self)
        self.health.watch(
            "/joint_states", lambda: self.settings.max_state_age, lambda: self.stamp_age(self.joint_state())
        )
        self.health.watch("/perception/obstacles", lambda: self.settings.max_obstacle_age, self.obstacles_age)
        self.create_subscription(
            ObstacleArray, "/perception/obstacles", self.health.wrap("/perception/obstacles", self.on_obstacles), 10
        )
        self.publisher = self.create_publisher(JointTrajectory, "/trajopt/trajectory", 10)
        self.path_publisher = self.create_publisher(Path, "/trajopt/tool_path", 10)
        # The service's threads (a solve, and a "busy" answer meanwhile) on a worker node: this node's
        # 120 Hz inputs and /clock stay on the EventsExecutor (wipe_ros.executors.EventsWithWorkers).
        self._service_node = worker_node(self, "service")
        self.worker_nodes = (self._service_node,)
        self._service_node.create_service(
            PlanTrajectory, "/trajopt/plan", self.on_plan, callback_group=ReentrantCallbackGroup()
        )
        self.get_logger().info("serving /trajopt/plan")

    def destroy_node(self):
        self._joint_states.destroy()
        self._service_node.destroy_node()
        self.solver.close()
        return super().destroy_node()

    def _read_parameters(self) -> None:
        self.settings = params.read(self, CONFIGS[0])

    def on_obstacles(self, msg: ObstacleArray) -> None:
        """Keep the latest valid obstacles, grown by ``obstacle_margin``; a bad message is logged and
        dropped (the last good one stays, until it is stale)."""
        try:
            boxes = boxes_of(msg, self.settings.obstacle_margin, "/perception/obstacles")
            self.obstacles = (stamp_seconds(msg.header.stamp), boxes)
        except ValueError as err:
            self.get_logger().warning(f"dropping /perception/obstacles: {err}", throttle_duration_sec=5.0)

    def joint_state(self) -> JointState | None:
        """The newest /joint_states (None before the first); counts the arrivals for /diagnostics."""
        msg, new = self._joint_states.take()
        if new:
            self.health.heard("/joint_states", new)
        return msg

    def now(self) -> float:
        """The node's clock (s; sim time on sim time): what input ages are measured against."""
        return self.get_clock().now().nanoseconds * 1e-9

    def stamp_age(self, msg) -> float | None:
        """Seconds from ``msg``'s header stamp to the clock (None: no message)."""
        return None if msg is None else self.now() - stamp_seconds(msg.header.stamp)

    def obstacles_age(self) -> float | None:
        latest = self.obstacles
        return None if latest is None else self.now() - latest[0]

    def age(self, topic: str, stamp: float, limit: str) -> None:
        """ValueError unless ``topic``'s data stamped ``stamp`` (s) is within ``limit`` (a parameter) of the clock."""
        validate.age(f"{topic} ({limit})", stamp, self.now(), float(getattr(self.settings, limit)))

    def refuse(self, response: PlanTrajectory.Response, message: str, fault: bool = False) -> PlanTrajectory.Response:
        """Answer success=false with ``message``; the last error of /diagnostics (``fault``: an ERROR)."""
        response.success, response.message = False, message
        self.get_logger().warn(message)
        (self.health.error if fault else self.health.warn)(message)
        return response

    def start_state(self, msg: JointState) -> np.ndarray:
        """The request's start state, or, when it is empty, the latest /joint_states if fresh."""
        if len(msg.name) or len(msg.position) or len(msg.velocity) or len(msg.effort):
            x = validate.joint_state(msg)
        elif (latest := self.joint_state()) is None:
            raise ValueError("start_state is empty and no /joint_states has arrived")
        else:
            self.age("/joint_states", stamp_seconds(latest.header.stamp), "max_state_age")
            x = validate.joint_state(latest, "/joint_states")
        chain = self.chain
        return validate.start_state(x, chain.lower, chain.upper, self.table_pose, self.settings.workspace_radius)

    def obstacle_boxes(self, msg: ObstacleArray) -> list:
        """The request's boxes, or, when it has none, the latest /perception/obstacles if fresh
        (none: the table alone, unless ``require_obstacles``); grown by ``obstacle_margin``."""
        if msg.boxes:
            return boxes_of(msg, self.settings.obstacle_margin)
        latest = self.obstacles
        if latest is None:
            if self.settings.require_obstacles:
                raise ValueError("obstacles is empty and no /perception/obstacles has arrived (require_obstacles)")
            return []
        self.age("/perception/obstacles", latest[0], "max_obstacle_age")
        return latest[1]

    def publish_tool_path(self, states: np.ndarray, stamp) -> None:
        """/trajopt/tool_path: the pad's planned pose at each point of the trajectory, in the world frame."""
        poses = [self.tool_pose(x) for x in states]
        positions = np.array([np.asarray(p).ravel() for p, _ in poses])
        rotations = np.array([np.asarray(R) for _, R in poses])
        self.path_publisher.publish(path_msg(positions, rotations, Header(stamp=stamp, frame_id="world")))

    def on_plan(self, request: PlanTrajectory.Request, response: PlanTrajectory.Response):
        if not self.busy.acquire(blocking=False):
            return self.refuse(
                response,
                f"busy: planning another request for {time.monotonic() - self.busy_since:.1f} s "
                f"(budget.wall_time {self.settings.budget.wall_time} s); call again",
            )
        try:
            self.busy_since = time.monotonic()
            return self.plan(request, response)
        finally:
            self.busy.release()

    def plan(self, request: PlanTrajectory.Request, response: PlanTrajectory.Response):
        try:
            wipe = validate.wipe_msg(request.wipe, self.table_size)
            state = self.start_state(request.start_state)
            boxes = self.obstacle_boxes(request.obstacles)
        except ValueError as e:
            return self.refuse(response, f"bad request: {e}")
        # A re-plan of the same request warm-starts from the previous plan (else: the cheap guess).
        warm = self.previous[1] if self.previous and same_request(self.previous[0], (state, wipe, boxes)) else None
        try:
            result = self.solver.plan(
                state,
                wipe,
                boxes,
                self.table_pose,
                self.table_size,
                warm,
                budget=self.settings.budget,
                workspace_radius=self.settings.workspace_radius,
            )
        except WorkerError as e:  # a fault inside the planner: answered, and the node keeps serving
            self.previous = None
            return self.refuse(response, f"internal error: the planner raised {e}", fault=True)
        except Exception as e:
            self.previous = None
            return self.refuse(response, f"internal error: {e!r}", fault=True)
        self.previous = ((state, wipe, boxes), result) if result.success else None
        self.health.timing("solve", result.solve_time)
        response.success, response.message = result.success, result.message
        response.solve_time = float(result.solve_time)
        response.max_violation = float(min(result.max_violation, 1e300))
        if len(result.states):
            response.trajectory = trajectory_msg(result)
            response.trajectory.header.stamp = self.get_clock().now().to_msg()
            response.contact_start, response.contact_end = map(float, result.contact_window)
        if result.success:
            self.publisher.publish(response.trajectory)
            self.publish_tool_path(
                np.array([p.positions for p in response.trajectory.points]), response.trajectory.header.stamp
            )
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
            self.health.warn(f"plan failed: {result.message}")
        return response


def main(args=None) -> None:
    # Threads: the plan, a second request's answer (busy), the subscriptions.
    shutdown.run_node(TrajoptNode, args, make_executor=lambda: EventsWithWorkers(num_threads=3))


if __name__ == "__main__":
    main()
