"""The executive node (paper Fig. 2): action /wipe_table runs observe -> plan wipe (RL) ->
optimize (whole-body trajectory) -> execute (admittance control) until the table is clean or
`max_wipes` wipes are spent. For crumbs, the gathered pile is then pushed into the bin.

Run: python -m wipe_planner.executive   (then: ros2 action send_goal --feedback /wipe_table
wipe_msgs/action/WipeTable "{task: spills, max_wipes: 10}")
The decisions (when to observe, which wipe, retry, fallback, skip, done, abort) live in
wipe_planner.loop and wipe_planner.mission; this file builds the loop's stages from the clients.
The ages of the inputs a wipe starts on (ROS time minus the latest stamp of the mask,
/perception/obstacles and /joint_states) feed both the loop's stale-input rule and /diagnostics
(:mod:`wipe_ros.diagnostics`, STALE beyond the same limits), beside the last aborted goal and the
planner's and optimizer's call times.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, replace

import numpy as np
import rclpy
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile
from rclpy.time import Time
from sensor_msgs.msg import Image, JointState
from std_srvs.srv import Trigger

from wipe_msgs.action import ExecuteTrajectory, WipeTable
from wipe_msgs.msg import ObstacleArray, WipeAction
from wipe_msgs.srv import PlanTrajectory, PlanWipe
from wipe_planner import loop, mission
from wipe_ros import diagnostics, params, shutdown
from wipe_ros.action_client import LockedActionClient
from wipe_ros.convert import mask_from_image, mask_to_image
from wipe_ros.executors import EventsWithWorkers, worker_node
from wipe_ros.latest import LatestReader
from wipe_sim.baselines import GreedyBaseline
from wipe_sim.env import MASK_SIZE
from wipe_sim.sde import SDEParams


@dataclass(frozen=True)
class ExecutiveSettings:
    """The executive's own parameters; the loop's are :class:`wipe_planner.loop.Rules`' fields."""

    force_setpoint: float = 10.0
    """Normal force the controller holds while wiping (N; paper: 10 N)."""
    settle_time: float = 0.3
    """Seconds (ROS time) after a wipe before a mask counts as fresh (the plan's last 4 s lift the
    pad and stow the arm: the crumbs lie still by then)."""
    mask_timeout: float = 20.0
    """Wall seconds to wait for a fresh /perception/dirt_mask."""
    plan_timeout: float = 30.0
    """Wall seconds to wait for /planner/plan_wipe (a bin push may compute the bin's cost-to-go first)."""
    trajopt_timeout: float = 60.0
    """Wall seconds to wait for /trajopt/plan."""
    execute_timeout: float = 300.0
    """Wall seconds to wait for /control/execute."""
    vanish_time: float = 1.0
    """Wall seconds a server may be missing from the graph while a call or a wipe waits on it,
    before the goal aborts (a killed process leaves the graph within the 3 s Fast DDS lease)."""
    clear_map_on_start: bool = True
    """Each goal starts by calling /perception/clear_map, so no dirt remembered from before is wiped."""


#: The node's parameters (``python -m wipe_ros.params wipe_planner.executive``), read at every
#: use: ``ros2 param set`` applies from the next call or goal.
CONFIGS = (ExecutiveSettings(), loop.Rules())


def wipe_msg(wipe: loop.Wipe) -> WipeAction:
    return WipeAction(x=float(wipe.x), y=float(wipe.y), theta=float(wipe.theta), length=float(wipe.length))


class Executive(Node):
    def __init__(self):
        super().__init__("wipe_executive")
        params.declare(self, *CONFIGS)
        self._read_parameters()
        params.watch(self, CONFIGS, self._read_parameters)
        self._cb = ReentrantCallbackGroup()
        self._mask_lock = threading.Lock()
        self._mask: Image | None = None
        self._stamps: dict[str, float] = {}  # the latest header stamp (s) of each input of loop.INPUT_LIMITS
        self.health = diagnostics.publish(self)
        for topic, limit in loop.INPUT_LIMITS.items():
            self.health.watch(
                topic, lambda limit=limit: getattr(self.rules, limit), lambda topic=topic: self._age(topic)
            )
        for msg_type, topic in ((Image, "/perception/dirt_mask"), (ObstacleArray, "/perception/obstacles")):
            on_input = self.health.wrap(topic, lambda msg, topic=topic: self._on_input(topic, msg))
            self.create_subscription(msg_type, topic, on_input, 1, callback_group=self._cb)
        self._joint_states = LatestReader(self, JointState, "/joint_states")  # 120 Hz: read when asked
        self._reach: np.ndarray | None = None  # the pixels the pad can wipe (/planner/reach_mask, latched)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.create_subscription(Image, "/planner/reach_mask", self._on_reach, latched, callback_group=self._cb)
        # The /wipe_table goal waits on the calls below for minutes: they live on a worker node with a
        # thread pool (wipe_ros.executors.EventsWithWorkers); this node's inputs and /clock do not.
        self._actions = worker_node(self, "actions")
        self.worker_nodes = (self._actions,)
        self._plan = self._actions.create_client(PlanWipe, "/planner/plan_wipe", callback_group=self._cb)
        self._trajopt = self._actions.create_client(PlanTrajectory, "/trajopt/plan", callback_group=self._cb)
        # Goals are sent from the /wipe_table thread while the executor spins: rclpy's plain client can
        # then drop the goal response (see wipe_ros.action_client).
        self._execute = LockedActionClient(
            self._actions, ExecuteTrajectory, "/control/execute", callback_group=self._cb
        )
        self._clear_map = self._actions.create_client(Trigger, "/perception/clear_map", callback_group=self._cb)
        self._busy = threading.Lock()
        self._gone_since: float | None = None  # wall time a server awaited was first missing
        self._server = ActionServer(
            self._actions,
            WipeTable,
            "/wipe_table",
            execute_callback=self._run,
            callback_group=self._cb,
            goal_callback=self._on_goal,
            cancel_callback=lambda _: CancelResponse.ACCEPT,
        )
        self.get_logger().info("executive ready: action /wipe_table")

    def _read_parameters(self) -> None:
        self.settings, self.rules = (params.read(self, c) for c in CONFIGS)

    def destroy_node(self):
        self._server.destroy()  # rclpy's destroy_node leaves an action server in the graph
        self._joint_states.destroy()
        self._actions.destroy_node()
        return super().destroy_node()

    # ---- inputs -------------------------------------------------------------------------------

    def _on_input(self, topic: str, msg) -> None:
        """Keep the latest stamp of an input (and the latest mask)."""
        self._stamps[topic] = Time.from_msg(msg.header.stamp).nanoseconds * 1e-9
        if topic == "/perception/dirt_mask":
            with self._mask_lock:
                self._mask = msg

    def _on_reach(self, msg: Image) -> None:
        try:
            self._reach = mask_from_image(msg, MASK_SIZE) > 0
        except ValueError as err:
            self.get_logger().warning(f"dropping /planner/reach_mask: {err}")

    def _age(self, topic: str) -> float | None:
        """Seconds (ROS time) since the latest stamp of ``topic`` (None: none received)."""
        if topic == "/joint_states":
            msg, new = self._joint_states.take()
            if new:
                self.health.heard(topic, new)
                self._on_input(topic, msg)
        stamp = self._stamps.get(topic)
        return None if stamp is None else self.get_clock().now().nanoseconds * 1e-9 - stamp

    def _input_ages(self) -> dict[str, float | None]:
        return {topic: self._age(topic) for topic in loop.INPUT_LIMITS}

    def _on_goal(self, goal: WipeTable.Goal) -> GoalResponse:
        if self._busy.locked():
            self.get_logger().warning("rejecting /wipe_table goal: a goal is already running")
            self.health.warn("rejected a /wipe_table goal: a goal is already running")
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def _fresh_mask(self, after: Time) -> Image:
        """The first mask stamped at or after `after` (perception's stamp is its camera frame's)."""
        deadline = time.monotonic() + self.settings.mask_timeout
        while time.monotonic() < deadline:
            with self._mask_lock:
                msg = self._mask
            if msg is not None and Time.from_msg(msg.header.stamp) >= after:
                return msg
            time.sleep(0.02)
        raise RuntimeError(
            f"no fresh /perception/dirt_mask within {self.settings.mask_timeout:.0f} s "
            "(is wipe_perception running and the camera publishing?)"
        )

    def _wait(self, future, timeout: float, what: str, alive=None):
        """The future's result; RuntimeError when none came within ``timeout`` (wall s), or when
        ``alive()`` (is the server in the graph?) has been false for ``vanish_time``."""
        deadline = time.monotonic() + timeout
        while not future.done():
            if time.monotonic() > deadline:
                raise RuntimeError(f"{what}: no answer within {timeout:.0f} s")
            self._check_alive(alive, what)
            time.sleep(0.02)
        return future.result()

    def _check_alive(self, alive, what: str) -> None:
        """RuntimeError when ``alive()`` has been false for ``vanish_time`` in a row (wall s)."""
        if alive is None or alive():
            self._gone_since = None
            return
        now = time.monotonic()
        self._gone_since = self._gone_since or now
        if now - self._gone_since >= self.settings.vanish_time:
            self._gone_since = None
            raise RuntimeError(f"{what}: its server left the graph (gone for {self.settings.vanish_time:.1f} s)")

    # ---- stages ---------------------------------------------------------------------------------

    def _forget_dirt(self) -> None:
        """Ask perception to forget the dirt it remembers (its map of cells out of view)."""
        if not self._clear_map.wait_for_service(timeout_sec=2.0):
            self.get_logger().warning(
                "/perception/clear_map is not available: the first mask may hold dirt seen before"
            )
            return
        resp = self._wait(
            self._clear_map.call_async(Trigger.Request()), self.settings.plan_timeout, "/perception/clear_map"
        )
        if not resp.success:
            self.get_logger().warning(f"/perception/clear_map: {resp.message}")

    def _plan_wipe(self, mask: np.ndarray, task: str, avoid: list[loop.Wipe], header) -> loop.Wipe:
        if not self._plan.wait_for_service(timeout_sec=self.settings.plan_timeout):
            raise RuntimeError("/planner/plan_wipe is not available")
        request = PlanWipe.Request(mask=mask_to_image(mask, header), task=task, avoid=[wipe_msg(w) for w in avoid])
        with self.health.timed("plan_wipe call"):
            resp = self._wait(
                self._plan.call_async(request),
                self.settings.plan_timeout,
                "/planner/plan_wipe",
                self._plan.service_is_ready,
            )
        if not resp.success:  # a bad mask is an error; no reachable push to the bin is an outcome
            raise (loop.NoWipe if task == "bin" else RuntimeError)(f"planner: {resp.message}")
        return loop.Wipe(resp.wipe.x, resp.wipe.y, resp.wipe.theta, resp.wipe.length)

    def _optimize(self, wipe: loop.Wipe) -> PlanTrajectory.Response:
        """A trajectory for the wipe; raises loop.Refused with the optimizer's message."""
        if not self._trajopt.wait_for_service(timeout_sec=self.settings.plan_timeout):
            raise RuntimeError("/trajopt/plan is not available")
        # Empty obstacles and start state: the optimizer uses the latest perception and joint states.
        with self.health.timed("trajopt call"):
            resp = self._wait(
                self._trajopt.call_async(PlanTrajectory.Request(wipe=wipe_msg(wipe))),
                self.settings.trajopt_timeout,
                "/trajopt/plan",
                self._trajopt.service_is_ready,
            )
        if not resp.success:
            raise loop.Refused(resp.message)
        self.get_logger().info(f"trajectory solved in {resp.solve_time * 1e3:.0f} ms")
        return resp

    def _execute_plan(self, plan: PlanTrajectory.Response, goal_handle) -> None:
        """Run the plan on the controller; raises loop.Stopped or loop.Cancelled. Motion, finished
        or not, moves the time a fresh mask must be stamped after."""
        if not self._execute.wait_for_server(timeout_sec=self.settings.plan_timeout):
            raise RuntimeError("/control/execute is not available")
        goal = ExecuteTrajectory.Goal(
            trajectory=plan.trajectory,
            force_setpoint=float(self.settings.force_setpoint),
            contact_start=plan.contact_start,
            contact_end=plan.contact_end,
        )
        handle = self._wait(self._execute.send_goal_async(goal), self.settings.plan_timeout, "/control/execute goal")
        if not handle.accepted:
            raise RuntimeError("controller rejected the trajectory")
        try:
            result_future = handle.get_result_async()
            deadline = time.monotonic() + self.settings.execute_timeout
            while not result_future.done():
                if goal_handle.is_cancel_requested:
                    self._wait(handle.cancel_goal_async(), 5.0, "cancel /control/execute")
                    raise loop.Cancelled()
                if time.monotonic() > deadline:
                    handle.cancel_goal_async()
                    raise RuntimeError(f"execution did not finish within {self.settings.execute_timeout:.0f} s")
                self._check_alive(self._execute.server_is_ready, "/control/execute (wipe_control) mid-wipe")
                time.sleep(0.02)
        finally:
            self._settled_after = self.get_clock().now() + rclpy.duration.Duration(seconds=self.settings.settle_time)
        result = result_future.result().result
        if not result.success:  # the controller stopped the robot (force limit, tracking, watchdog)
            raise loop.Stopped(result.message)

    # ---- the goal -------------------------------------------------------------------------------

    def _run(self, goal_handle) -> WipeTable.Result:
        with self._busy:
            return self._run_locked(goal_handle)

    def _rules(self, task: str, max_wipes: int) -> loop.Rules:
        return replace(self.rules, task=task, max_wipes=max_wipes)

    def _run_locked(self, goal_handle) -> WipeTable.Result:
        """Builds the loop's stages from the clients, runs wipe_planner.loop, reports its outcome."""
        task = goal_handle.request.task or self.rules.task
        try:
            rules = self._rules(task, int(goal_handle.request.max_wipes or self.rules.max_wipes))
        except ValueError as err:
            goal_handle.abort()
            self.get_logger().error(str(err))
            return WipeTable.Result(message=str(err))
        if self.settings.clear_map_on_start:
            self._forget_dirt()
        self._settled_after = self.get_clock().now()
        outcome = loop.WipeLoop(rules, self._stages(goal_handle, task, rules)).run()
        return self._report(goal_handle, task, rules, outcome)

    def _stages(self, goal_handle, task: str, rules: loop.Rules) -> loop.Stages:
        """The loop's stages for one goal: observe the fresh mask, plan, optimize, execute, feedback."""
        header = [None]  # the last observed mask's header: the plan request carries its stamp
        feedback = WipeTable.Feedback()

        def observe() -> np.ndarray:
            msg = self._fresh_mask(self._settled_after)
            header[0] = msg.header
            try:
                return mask_from_image(msg)
            except ValueError as err:
                raise RuntimeError(f"perceived mask: {err}") from None

        def progress(stage: str, index: int, mask: np.ndarray | None, wipe: loop.Wipe | None) -> None:
            feedback.stage, feedback.wipe_index = stage, index
            if stage == "observe":
                feedback.dirt_remaining = int(np.count_nonzero(mask))
                feedback.metric = mission.mask_metric(task, mask, rules.table_size)
            if wipe is not None:
                feedback.last_wipe = wipe_msg(wipe)
            goal_handle.publish_feedback(feedback)

        logger = self.get_logger()
        return loop.Stages(
            observe=observe,
            plan=lambda mask, task, avoid: self._plan_wipe(mask, task, avoid, header[0]),
            optimize=self._optimize,
            execute=lambda plan: self._execute_plan(plan, goal_handle),
            fallback=lambda mask, task: GreedyBaseline(SDEParams.for_task(task)).act(mask),
            cancelled=lambda: goal_handle.is_cancel_requested,
            progress=progress,
            warn=logger.warning,
            info=logger.info,
            inputs=self._input_ages,
            reach=lambda: self._reach,
        )

    def _report(self, goal_handle, task: str, rules: loop.Rules, outcome: loop.Outcome) -> WipeTable.Result:
        """End the goal as the loop's outcome says, log its tally, and return its result."""
        result = WipeTable.Result(success=outcome.success, message=outcome.message, wipes_used=outcome.wipes_used)
        if outcome.mask is not None:
            result.final_metric = mission.mask_metric(task, outcome.mask, rules.table_size)
            result.final_dirty_pixels = int(np.count_nonzero(outcome.mask))
        tally = (
            f"{outcome.finished} wipes finished, {outcome.stopped} stopped by the controller, "
            f"{outcome.refused} refused by the optimizer, {outcome.skipped} skipped as repeats"
        )
        if outcome.status == "cancelled":
            goal_handle.canceled()
        elif outcome.success:
            goal_handle.succeed()
        else:
            goal_handle.abort()
        summary = f"/wipe_table {outcome.status}: {outcome.message}; {tally}"
        if outcome.status == "aborted":
            self.get_logger().error(summary)
            self.health.error(summary)
        else:
            self.get_logger().info(summary)
        return result


def main(args=None) -> None:
    # Several threads: the /wipe_table goal blocks one while services and actions are answered.
    shutdown.run_node(Executive, args, lambda: EventsWithWorkers(num_threads=4))


if __name__ == "__main__":
    main()
