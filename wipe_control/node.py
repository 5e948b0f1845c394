"""ROS 2 node ``wipe_control``: the action server /control/execute (wipe_msgs/action/ExecuteTrajectory).

Tracks a whole-body JointTrajectory (base through /cmd_vel, arm through /arm/joint_commands) while
regulating the pad's normal force from /wiper/wrench with the admittance law of
:mod:`wipe_control.admittance`; the science is in :mod:`wipe_control.tracking` and
:mod:`wipe_control.safety`, this file only wires ROS to it.

Clocks: the loop steps once per measured instant, as soon as both /joint_states and /wiper/wrench
of it are in (the sim sends both, same stamp, at its state rate); a wall (steady) timer at
``control_rate`` checks the watchdog between them. The trajectory clock (time from start,
admittance dt) is the measurements' stamp, on the node's clock (sim time with ``use_sim_time``,
the default) where the stamps are more than the watchdog's timeout off it, so the plan advances
with the physics even when the sim runs slower or faster than real time; a tick on the same time
would repeat the last command and does not step. The watchdog measures message ages on the steady
clock, so it also fires when the whole sim (and /clock) freezes.

One goal at a time: a goal arriving while another executes is rejected (a new plan starts from the
state the old one left, so preempting mid-wipe would jump). A goal that fails validation is accepted
and aborted at once, so the client reads the reason in the result's message.

/diagnostics (:mod:`wipe_ros.diagnostics`): each stream's rate and its age on the watchdog's
steady clock (STALE beyond ``safety.watchdog_timeout``), the last bad or aborted goal, the loop period.
"""

from __future__ import annotations

from concurrent.futures import Future
from dataclasses import dataclass, field

import numpy as np
from geometry_msgs.msg import Twist, WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.action.server import ServerGoalHandle
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.time import Time
from sensor_msgs.msg import JointState

from wipe_control.safety import ARM_JOINTS, BASE_JOINTS, GoalError, validate_goal
from wipe_control.tracking import (
    ControllerConfig,
    ExecutionStats,
    WholeBodyKinematics,
    WipeController,
)
from wipe_msgs.action import ExecuteTrajectory
from wipe_ros import diagnostics, params, shutdown
from wipe_ros.convert import planar_pose
from wipe_ros.executors import EventsWithWorkers, worker_node
from wipe_sim.robot import WIPER_LINK

STREAMS = ("/joint_states", "base pose (/odom)", "/wiper/wrench")


@dataclass(frozen=True)
class NodeSettings:
    """The node's own parameters (the controller's are :class:`ControllerConfig`'s fields)."""

    control_rate: float = 50.0
    """Rate of the wall-clock check between measurements (Hz): the watchdog, a cancel, a step if
    the clock advanced where the stamps are off it (the loop steps on each new instant); read at start."""
    feedback_rate: float = 20.0
    """Action feedback rate (Hz)."""
    force_setpoint: float = 10.0
    """Normal force while wiping (N), used when a goal's setpoint is 0."""
    retract_distance: float = 0.03
    """On a stop with the pad loaded, raise it this far along the table normal (m)."""
    urdf_path: str = ""
    """Robot URDF; empty: wipe_sim.robot.urdf_path(); read at start."""

    def __post_init__(self):
        if not (self.control_rate > 0 and self.feedback_rate > 0 and self.retract_distance >= 0):
            raise ValueError("control_rate and feedback_rate must be > 0 and retract_distance >= 0")


#: The node's parameters, declared from these (``python -m wipe_ros.params wipe_control.node``
#: lists them); a change applies from the next goal, but to the ones read at start (STATIC).
CONFIGS = (NodeSettings(), ControllerConfig())
STATIC = ("control_rate", "urdf_path")


@dataclass
class Execution:
    """The goal being executed and its bookkeeping."""

    handle: ServerGoalHandle
    controller: WipeController
    done: Future
    """Completed by the control loop with (status, message)."""
    stats: ExecutionStats = field(default_factory=ExecutionStats)
    t_prev: float | None = None
    """Node-clock time of the last tick (s); None before the first."""
    t_traj: float = 0.0
    """Trajectory time (s): node-clock time since the first tick, slowed while the tool lags."""
    last_error: float = 0.0
    """Tool tracking error of the last tick (m)."""
    last_feedback: float = -np.inf
    """Steady-clock time of the last feedback message (s)."""


class ControlNode(Node):
    def __init__(self) -> None:
        super().__init__("wipe_control")
        # rclpy declares use_sim_time itself with default False; ours is True (the sim publishes
        # /clock) unless the command line or a parameter file sets it.
        if "use_sim_time" not in self._parameter_overrides:
            self.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])
        params.declare(self, *CONFIGS)
        self._read_parameters()
        params.watch(self, CONFIGS, self._read_parameters, static=STATIC)
        urdf = self.settings.urdf_path
        if not urdf:
            from wipe_sim.robot import urdf_path

            urdf = urdf_path()
        self.kin = WholeBodyKinematics(urdf)
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)

        # Latest measurements: state x (10,), normal force, and when each stream last arrived.
        self.x = np.full(10, np.nan)
        self.x_stamp = 0.0  # header stamp of the joint states in x (node clock, s)
        self.f_stamp = 0.0  # header stamp of the wrench in f_n (node clock, s)
        self.f_n = np.nan
        self.base_from_joints = False  # whether /joint_states names the base joints (then /odom is not read)
        self.last_seen: dict[str, float] = {}

        self.cmd_vel = self.create_publisher(Twist, "/cmd_vel", 10)
        self.arm_cmd = self.create_publisher(JointState, "/arm/joint_commands", 10)
        # The normal-force setpoint (force.z, N, into the table) at the feedback rate during a goal:
        # plotted against /wiper/wrench's force.z.
        self.setpoint_pub = self.create_publisher(WrenchStamped, "/control/force_setpoint", 10)
        self.health = diagnostics.publish(self)
        for stream in STREAMS:
            self.health.watch(stream, lambda: self.config.safety.watchdog_timeout, lambda s=stream: self.age(s))
        self.create_subscription(JointState, "/joint_states", self.health.wrap(STREAMS[0], self.on_joint_states), 20)
        self.create_subscription(Odometry, "/odom", self.health.wrap(STREAMS[1], self.on_odom), 20)
        self.create_subscription(WrenchStamped, "/wiper/wrench", self.health.wrap(STREAMS[2], self.on_wrench), 20)

        self.active: Execution | None = None
        self.busy = False  # a goal is accepted and not finished
        # The goal's callback waits for minutes (on a thread of a worker node's pool) while the loop
        # steps on this node's EventsExecutor (wipe_ros.executors.EventsWithWorkers). rclpy's
        # EventsExecutor spins at 100 % of a core while an action's coroutine awaits a future.
        self._actions = worker_node(self, "actions")
        self.worker_nodes = (self._actions,)
        self.server = ActionServer(
            self._actions,
            ExecuteTrajectory,
            "/control/execute",
            self.execute,
            goal_callback=self.on_goal,
            cancel_callback=lambda _: CancelResponse.ACCEPT,
        )
        rate = self.settings.control_rate
        self.timer = self.create_timer(1.0 / rate, self.tick, clock=self.steady)
        self.get_logger().info(f"wipe_control ready: /control/execute, steps on each state, watchdog {rate:.0f} Hz")

    def end_goals(self) -> None:
        """On shutdown: stop the robot and end the goal being executed (its thread waits for it)."""
        run = self.active
        if run is not None and not run.done.done():
            self.finish("aborted", "wipe_control shut down; robot stopped")

    def destroy_node(self):
        self.end_goals()
        self.server.destroy()  # rclpy's destroy_node leaves an action server in the graph
        self._actions.destroy_node()
        return super().destroy_node()

    def _read_parameters(self) -> None:
        """The settings and the controller's config from the parameters (a goal takes them at its start)."""
        self.settings, self.config = (params.read(self, c) for c in CONFIGS)

    # ----------------------------------------------------------------------------------- inputs
    def wall(self) -> float:
        return self.steady.now().nanoseconds * 1e-9

    def age(self, stream: str) -> float | None:
        """Seconds (steady clock) since ``stream`` last gave a good message, as the watchdog sees it."""
        return self.wall() - self.last_seen[stream] if stream in self.last_seen else None

    def on_joint_states(self, msg: JointState) -> None:
        pos = dict(zip(msg.name, msg.position))
        if not all(j in pos for j in ARM_JOINTS):
            self.get_logger().warn(
                f"/joint_states lacks arm joints {[j for j in ARM_JOINTS if j not in pos]}; ignored",
                throttle_duration_sec=2.0,
            )
            return
        q = np.array([pos[j] for j in ARM_JOINTS])
        if not np.all(np.isfinite(q)):
            self.get_logger().warn("/joint_states has non-finite arm positions; ignored", throttle_duration_sec=2.0)
            return
        self.x[3:] = q
        self.x_stamp = Time.from_msg(msg.header.stamp).nanoseconds * 1e-9
        self.last_seen[STREAMS[0]] = self.wall()
        base = [pos.get(j, np.nan) for j in BASE_JOINTS]
        if np.all(np.isfinite(base)):  # the base joints, measured with the arm's, before a slower /odom
            self.x[:3], self.base_from_joints = base, True
            self.last_seen[STREAMS[1]] = self.wall()
        self.tick()

    def on_odom(self, msg: Odometry) -> None:
        base = planar_pose(msg.pose.pose)
        if not np.all(np.isfinite(base)):
            self.get_logger().warn("/odom has a non-finite pose; ignored", throttle_duration_sec=2.0)
            return
        if self.base_from_joints:  # /joint_states carries the base: /odom (slower, other stamps) only adds lag
            return
        self.x[:3] = base
        self.last_seen[STREAMS[1]] = self.wall()

    def on_wrench(self, msg: WrenchStamped) -> None:
        # The tared F/T reading in the wiper frame: the wrench the pad applies to the world
        # (wipe_sim.world.World.wrench). The frame's z points into the table, so F_z is the pressing force.
        f_n = msg.wrench.force.z
        if not np.isfinite(f_n):
            self.get_logger().warn("/wiper/wrench is not finite; ignored", throttle_duration_sec=2.0)
            return
        self.f_n = float(f_n)
        self.f_stamp = Time.from_msg(msg.header.stamp).nanoseconds * 1e-9
        self.last_seen[STREAMS[2]] = self.wall()
        self.tick()  # a new measurement: step once both of this instant are in

    # ----------------------------------------------------------------------------------- goals
    def on_goal(self, request: ExecuteTrajectory.Goal) -> GoalResponse:
        if self.busy:
            self.get_logger().warn("rejected a goal: another trajectory is executing (one goal at a time)")
            return GoalResponse.REJECT
        self.busy = True  # from acceptance on: execute() may start a little later
        return GoalResponse.ACCEPT

    def parse_goal(self, request: ExecuteTrajectory.Goal):
        traj = request.trajectory
        points = traj.points
        times = np.array([pt.time_from_start.sec + pt.time_from_start.nanosec * 1e-9 for pt in points])
        if any(len(pt.positions) != len(traj.joint_names) for pt in points):
            raise GoalError(f"every point needs {len(traj.joint_names)} positions, one per joint name")
        positions = np.array([pt.positions for pt in points], dtype=float).reshape(len(points), len(traj.joint_names))
        have_vel = [len(pt.velocities) > 0 for pt in points]
        if any(have_vel) and not all(have_vel):
            raise GoalError("velocities must be given for every point or for none")
        ragged = [k for k, pt in enumerate(points) if have_vel[k] and len(pt.velocities) != len(traj.joint_names)]
        if ragged:
            k = ragged[0]
            raise GoalError(
                f"points[{k}].velocities has {len(points[k].velocities)} entries, one per joint name "
                f"({len(traj.joint_names)}) needed"
            )
        velocities = np.array([pt.velocities for pt in points], dtype=float) if all(have_vel) and points else None
        setpoint = request.force_setpoint if request.force_setpoint != 0.0 else self.settings.force_setpoint
        return validate_goal(
            list(traj.joint_names),
            times,
            positions,
            velocities,
            (request.contact_start, request.contact_end),
            setpoint,
            self.config.safety.force_limit,
            self.kin.position_limits,
            self.kin.velocity_limits,
        )

    def execute(self, goal_handle) -> ExecuteTrajectory.Result:
        try:
            return self.run(goal_handle)
        finally:
            self.active, self.busy = None, False

    def run(self, goal_handle) -> ExecuteTrajectory.Result:
        """Execute the goal (on a worker thread: it waits while the loop, on the node's thread, steps)."""
        result = ExecuteTrajectory.Result()
        try:  # GoalError: a bad request; ValueError: e.g. velocities no spline can honour
            goal = self.parse_goal(goal_handle.request)
            controller = WipeController(self.kin, goal, self.config, STREAMS, start=self.wall())
        except ValueError as e:
            self.get_logger().error(f"goal aborted: {e}")
            self.health.warn(f"bad goal: {e}")
            goal_handle.abort()
            result.message = f"bad goal: {e}"
            return result
        done = Future()  # concurrent.futures: set by the loop's thread, waited on here
        for stream, t in self.last_seen.items():
            controller.safety.watchdog.feed(stream, t)
        self.active = Execution(goal_handle, controller, done)
        self.get_logger().info(
            f"executing a {controller.duration:.2f} s trajectory, contact {goal.contact_window} s "
            f"at {goal.force_setpoint:.1f} N"
        )
        status, message = done.result()
        stats = self.active.stats
        result.success = status == "succeeded"
        result.message = f"{message} ({stats.loop_summary()})"
        result.rms_tracking_error = stats.rms_tracking_error
        result.rms_force_error = stats.rms_force_error
        result.max_force = stats.max_force
        {"succeeded": goal_handle.succeed, "canceled": goal_handle.canceled}.get(status, goal_handle.abort)()
        line = (
            f"goal {status}: {result.message}; RMS force error {stats.rms_force_error:.2f} N, "
            f"peak {stats.max_force:.1f} N"
        )
        if result.success:  # two call sites: rclpy forbids one site logging at two severities
            self.get_logger().info(line)
        else:
            self.get_logger().warn(line)
            if status != "canceled":
                self.health.error(line)
        return result

    # ----------------------------------------------------------------------------------- loop
    def tick(self) -> None:
        """One pass of the loop: the watchdog, then a step if the time advanced (from the timer and
        on each /joint_states and /wiper/wrench)."""
        run = self.active
        if run is None or run.done.done():
            return
        ctrl = run.controller
        now = self.get_clock().now().nanoseconds * 1e-9
        measured = min(self.x_stamp, self.f_stamp)  # the instant both joint states and wrench reached
        if abs(measured - now) <= ctrl.config.safety.watchdog_timeout:
            now = measured  # step on the measurements' time: once per instant, when the second arrives
        wall = self.wall()
        for stream, t in self.last_seen.items():
            ctrl.safety.watchdog.feed(stream, t)
        if run.handle.is_cancel_requested:
            return self.finish("canceled", "cancelled by the client; robot stopped")
        stale = ctrl.safety.watchdog_reason(wall)
        if stale:  # checked before stepping: the state may not even be known yet
            return self.finish("aborted", stale)
        if not ctrl.safety.watchdog.all_heard():  # a fresh node: the first messages are on their way
            return
        if run.t_prev is not None and now <= run.t_prev:
            return  # no sim time passed since the last step: the same inputs, the same command
        dt = 0.0 if run.t_prev is None else now - run.t_prev
        run.t_prev = now
        self.health.tick("control loop period")
        run.stats.ticks.append(wall)
        # The trajectory clock runs at real (sim) time while the tool tracks its plan, slower when it
        # lags, so the robot catches up (ControllerConfig.slow_down_error), and stands still while
        # the pad presses before it slides (press_hold).
        scale = ctrl.clock_rate(run.last_error)
        run.t_traj += dt * scale
        t = run.t_traj
        # Compare the plan with the state at the time it was measured, if the stamp is plausible.
        latency = now - self.x_stamp
        plausible = 0.0 <= latency <= ctrl.config.safety.watchdog_timeout
        t_meas = t - scale * latency if plausible else t
        if plausible:
            run.stats.latencies.append(latency)
        out = ctrl.step(t, dt, self.x, self.f_n, wall, t_meas, rate=scale)
        if out.abort:
            return self.finish("aborted", out.abort)
        run.last_error = out.tracking_error
        run.stats.add(out, ctrl.goal.force_setpoint)
        self.publish(out.u_r, out.u_psi, out.q_arm, out.qd_arm)
        if wall - run.last_feedback >= 1.0 / self.settings.feedback_rate:
            run.last_feedback = wall
            fb = ExecuteTrajectory.Feedback(
                time_from_start=t,
                tracking_error=out.tracking_error,
                force=out.force,
                force_setpoint=out.force_ref,
                in_contact_phase=out.in_contact_phase,
            )
            run.handle.publish_feedback(fb)
            setpoint = WrenchStamped()
            setpoint.header.stamp, setpoint.header.frame_id = self.get_clock().now().to_msg(), WIPER_LINK
            setpoint.wrench.force.z = float(out.force_ref)
            self.setpoint_pub.publish(setpoint)
        if t >= ctrl.duration:
            self.finish("succeeded", f"trajectory of {ctrl.duration:.2f} s executed")

    def publish(self, u_r: float, u_psi: float, q_arm: np.ndarray, qd_arm: np.ndarray | None) -> None:
        twist = Twist()
        twist.linear.x, twist.angular.z = float(u_r), float(u_psi)
        self.cmd_vel.publish(twist)
        cmd = JointState(name=list(ARM_JOINTS), position=[float(v) for v in q_arm])
        cmd.header.stamp = self.get_clock().now().to_msg()
        if qd_arm is not None:
            cmd.velocity = [float(v) for v in qd_arm]
        self.arm_cmd.publish(cmd)

    def finish(self, status: str, message: str) -> None:
        """Stop the robot (zero twist, arm held where it is, the pad lifted if loaded) and end the goal."""
        run = self.active
        if np.all(np.isfinite(self.x)):
            loaded = np.isfinite(self.f_n) and self.f_n > 1.0
            q_hold = run.controller.hold(self.x, self.settings.retract_distance if loaded else 0.0)
            self.publish(0.0, 0.0, q_hold, np.zeros(7))
        else:
            self.cmd_vel.publish(Twist())
        run.done.set_result((status, message))


def main(args=None) -> None:
    make_executor = lambda: EventsWithWorkers(num_threads=2)  # noqa: E731
    shutdown.run_node(ControlNode, args, make_executor, bad_parameters="wipe_control")  # bad parameter: exit 2


if __name__ == "__main__":
    main()
