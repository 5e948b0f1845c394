"""The executive node (paper Fig. 2): action /wipe_table runs observe -> plan wipe (RL) ->
optimize (whole-body trajectory) -> execute (admittance control) until the table is clean or
`max_wipes` wipes are spent. For crumbs, the gathered pile is then pushed into the bin.

Run: python -m wipe_planner.executive   (then: ros2 action send_goal --feedback /wipe_table
wipe_msgs/action/WipeTable "{task: spills, max_wipes: 10}")
The decisions (when to observe, which wipe, retry, fallback, skip, done, abort) live in
wipe_planner.loop and wipe_planner.mission; this file builds the loop's stages from the clients.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.time import Time
from sensor_msgs.msg import Image
from std_srvs.srv import Trigger

from wipe_msgs.action import ExecuteTrajectory, WipeTable
from wipe_msgs.msg import WipeAction
from wipe_msgs.srv import PlanTrajectory, PlanWipe
from wipe_planner import loop, mission
from wipe_ros.convert import mask_from_image, mask_to_image
from wipe_ros2cli import shutdown
from wipe_ros2cli.action_client import LockedActionClient
from wipe_ros2cli.executors import HandOffExecutor
from wipe_sim.baselines import GreedyBaseline
from wipe_sim.sde import SDEParams

PARAMETERS = {
    # name: (default, description)
    "default_task": ("crumbs", "task used when a goal's task is empty: crumbs | spills"),
    "max_wipes": (20, "wipes per goal when the goal's max_wipes is 0 (paper: N = 20)"),
    "force_setpoint": (10.0, "normal force (N) the controller holds while wiping (paper: 10 N)"),
    "settle_time": (1.0, "seconds (ROS time) to wait after a wipe before a mask counts as fresh"),
    "mask_timeout": (20.0, "wall seconds to wait for a fresh /perception/dirt_mask"),
    "plan_timeout": (
        30.0,
        "wall seconds to wait for /planner/plan_wipe (the first bin push computes the bin's cost-to-go: seconds)",
    ),
    "trajopt_timeout": (60.0, "wall seconds to wait for /trajopt/plan"),
    "execute_timeout": (300.0, "wall seconds to wait for /control/execute"),
    "vanish_time": (
        1.0,
        "wall seconds a server may be missing from the graph while a call or a wipe waits on it, before the goal "
        "aborts (a process killed leaves the graph within Fast DDS's lease, 3 s with the project's profile)",
    ),
    "table_size": ([1.0, 1.0], "table width and depth (m): the mask's extent"),
    "crumbs_done_error": (0.02, "crumbs are gathered when the mask's eq. (2) error (m²) is below this"),
    "clean_tolerance_px": (0, "spills: stray dirty pixels that still count as clean"),
    "shorten_on_failure": (
        [0.6, 0.35],
        "when the optimizer refuses a wipe, retry it shortened to these fractions of its length, at each its "
        "last part (the end kept), then its first part (the policy would propose the same wipe again)",
    ),
    "push_to_bin": (
        True,
        "crumbs: once gathered, push the pile into the bin (the planner's task bin) until the table is clean",
    ),
    "pile_spread": (
        0.15,
        "crumbs: once at the bin, the crumbs are pushed on while their spread about their "
        "centroid is below this (m², eq. (2) about the pile); above it they are gathered again",
    ),
    "gather_spread": (
        0.025,
        "crumbs: crumbs closer together than this (m², eq. (2) about their centroid) are "
        "pushed to the bin wherever they lie, as well as once gathered at the centre",
    ),
    "gather_stall": (
        4,
        "crumbs: crumbs whose eq. (2) error has not fallen 5 % below its best in this many "
        "observations are pushed to the bin as they lie, for the rest of the goal (0: never)",
    ),
    "bin_progress": (
        0.7,
        "crumbs: once the bin pushes leave at most this fraction of the dirty pixels seen when "
        "they began, the rest are pushed to the bin as they lie, however they spread (0: never)",
    ),
    "clear_map_on_start": (
        True,
        "each goal starts by calling /perception/clear_map (std_srvs/Trigger), so no "
        "dirt remembered from before the goal (another scene, a /sim/reset) is wiped",
    ),
    "max_failed_wipes": (
        3,
        "wipes in a row that may fail (refused by the optimizer at every length, or stopped by the "
        "controller's safety checks) before the goal aborts; after a failure the loop observes again",
    ),
    "replans": (
        1,
        "when the optimizer refuses the policy's wipe at every length, ask the planner this many more "
        "times in the same round, every refused wipe avoided",
    ),
    "fallback_heuristic": (
        True,
        "when the optimizer refuses the planner's wipes at every length, try the greedy "
        "heuristic's wipe on the same mask",
    ),
    "unchanged_px": (
        2,
        "a wipe that ran to its end changed nothing when at most this many mask pixels changed; "
        "the planner's proposal of such a wipe again on that evidence is not executed "
        "(fallback or skip)",
    ),
    "idle_gain": (
        0.05,
        "... or when the task's measure (crumbs being gathered: eq. (2) error; spills: dirty pixels) "
        "fell by less than this fraction of itself; such wipes are avoided until it falls this far "
        "below (0: pixels only)",
    ),
    "same_wipe_tolerance": (0.03, "two wipes are the same when their starts and their ends lie this close (m)"),
}


def wipe_msg(wipe: loop.Wipe) -> WipeAction:
    return WipeAction(x=float(wipe.x), y=float(wipe.y), theta=float(wipe.theta), length=float(wipe.length))


class Executive(Node):
    def __init__(self):
        super().__init__("wipe_executive")
        for name, (default, description) in PARAMETERS.items():
            self.declare_parameter(name, default, ParameterDescriptor(description=description))
        self._cb = ReentrantCallbackGroup()
        self._mask_lock = threading.Lock()
        self._mask: Image | None = None
        self.create_subscription(Image, "/perception/dirt_mask", self._on_mask, 1, callback_group=self._cb)
        self._plan = self.create_client(PlanWipe, "/planner/plan_wipe", callback_group=self._cb)
        self._trajopt = self.create_client(PlanTrajectory, "/trajopt/plan", callback_group=self._cb)
        # Goals are sent from the /wipe_table thread while the executor spins: rclpy's plain client can
        # then drop the goal response (see wipe_ros2cli.action_client).
        self._execute = LockedActionClient(self, ExecuteTrajectory, "/control/execute", callback_group=self._cb)
        self._clear_map = self.create_client(Trigger, "/perception/clear_map", callback_group=self._cb)
        self._busy = threading.Lock()
        self._gone_since: float | None = None  # wall time a server awaited was first missing
        self._server = ActionServer(
            self,
            WipeTable,
            "/wipe_table",
            execute_callback=self._run,
            callback_group=self._cb,
            goal_callback=self._on_goal,
            cancel_callback=lambda _: CancelResponse.ACCEPT,
        )
        self.get_logger().info("executive ready: action /wipe_table")

    def p(self, name):
        return self.get_parameter(name).value

    # ---- inputs -------------------------------------------------------------------------------

    def _on_mask(self, msg: Image) -> None:
        with self._mask_lock:
            self._mask = msg

    def _on_goal(self, goal: WipeTable.Goal) -> GoalResponse:
        if self._busy.locked():
            self.get_logger().warning("rejecting /wipe_table goal: a goal is already running")
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def _fresh_mask(self, after: Time) -> Image:
        """The first mask stamped at or after `after` (perception's stamp is its camera frame's)."""
        deadline = time.monotonic() + self.p("mask_timeout")
        while time.monotonic() < deadline:
            with self._mask_lock:
                msg = self._mask
            if msg is not None and Time.from_msg(msg.header.stamp) >= after:
                return msg
            time.sleep(0.02)
        raise RuntimeError(
            f"no fresh /perception/dirt_mask within {self.p('mask_timeout'):.0f} s "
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
        if now - self._gone_since >= self.p("vanish_time"):
            self._gone_since = None
            raise RuntimeError(f"{what}: its server left the graph (gone for {self.p('vanish_time'):.1f} s)")

    # ---- stages ---------------------------------------------------------------------------------

    def _forget_dirt(self) -> None:
        """Ask perception to forget the dirt it remembers (its map of cells out of view)."""
        if not self._clear_map.wait_for_service(timeout_sec=2.0):
            self.get_logger().warning(
                "/perception/clear_map is not available: the first mask may hold dirt seen before"
            )
            return
        resp = self._wait(
            self._clear_map.call_async(Trigger.Request()), self.p("plan_timeout"), "/perception/clear_map"
        )
        if not resp.success:
            self.get_logger().warning(f"/perception/clear_map: {resp.message}")

    def _plan_wipe(self, mask: np.ndarray, task: str, avoid: list[loop.Wipe], header) -> loop.Wipe:
        if not self._plan.wait_for_service(timeout_sec=self.p("plan_timeout")):
            raise RuntimeError("/planner/plan_wipe is not available")
        request = PlanWipe.Request(mask=mask_to_image(mask, header), task=task, avoid=[wipe_msg(w) for w in avoid])
        resp = self._wait(
            self._plan.call_async(request), self.p("plan_timeout"), "/planner/plan_wipe", self._plan.service_is_ready
        )
        if not resp.success:  # a bad mask is an error; no reachable push to the bin is an outcome
            raise (loop.NoWipe if task == "bin" else RuntimeError)(f"planner: {resp.message}")
        return loop.Wipe(resp.wipe.x, resp.wipe.y, resp.wipe.theta, resp.wipe.length)

    def _optimize(self, wipe: loop.Wipe) -> PlanTrajectory.Response:
        """A trajectory for the wipe; raises loop.Refused with the optimizer's message."""
        if not self._trajopt.wait_for_service(timeout_sec=self.p("plan_timeout")):
            raise RuntimeError("/trajopt/plan is not available")
        # Empty obstacles and start state: the optimizer uses the latest perception and joint states.
        resp = self._wait(
            self._trajopt.call_async(PlanTrajectory.Request(wipe=wipe_msg(wipe))),
            self.p("trajopt_timeout"),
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
        if not self._execute.wait_for_server(timeout_sec=self.p("plan_timeout")):
            raise RuntimeError("/control/execute is not available")
        goal = ExecuteTrajectory.Goal(
            trajectory=plan.trajectory,
            force_setpoint=float(self.p("force_setpoint")),
            contact_start=plan.contact_start,
            contact_end=plan.contact_end,
        )
        handle = self._wait(self._execute.send_goal_async(goal), self.p("plan_timeout"), "/control/execute goal")
        if not handle.accepted:
            raise RuntimeError("controller rejected the trajectory")
        try:
            result_future = handle.get_result_async()
            deadline = time.monotonic() + self.p("execute_timeout")
            while not result_future.done():
                if goal_handle.is_cancel_requested:
                    self._wait(handle.cancel_goal_async(), 5.0, "cancel /control/execute")
                    raise loop.Cancelled()
                if time.monotonic() > deadline:
                    handle.cancel_goal_async()
                    raise RuntimeError(f"execution did not finish within {self.p('execute_timeout'):.0f} s")
                self._check_alive(self._execute.server_is_ready, "/control/execute (wipe_control) mid-wipe")
                time.sleep(0.02)
        finally:
            self._settled_after = self.get_clock().now() + rclpy.duration.Duration(seconds=self.p("settle_time"))
        result = result_future.result().result
        if not result.success:  # the controller stopped the robot (force limit, tracking, watchdog)
            raise loop.Stopped(result.message)

    # ---- the goal -------------------------------------------------------------------------------

    def _run(self, goal_handle) -> WipeTable.Result:
        with self._busy:
            return self._run_locked(goal_handle)

    def _rules(self, task: str, max_wipes: int) -> loop.Rules:
        return loop.Rules(
            task=task,
            max_wipes=max_wipes,
            table_size=tuple(self.p("table_size")),
            criterion=mission.CleanCriterion(self.p("crumbs_done_error"), int(self.p("clean_tolerance_px"))),
            shorten_on_failure=tuple(self.p("shorten_on_failure")),
            push_to_bin=bool(self.p("push_to_bin")),
            pile_spread=float(self.p("pile_spread")),
            gather_spread=float(self.p("gather_spread")),
            gather_stall=int(self.p("gather_stall")),
            bin_progress=float(self.p("bin_progress")),
            max_failed_wipes=int(self.p("max_failed_wipes")),
            replans=int(self.p("replans")),
            fallback_heuristic=bool(self.p("fallback_heuristic")),
            unchanged_px=int(self.p("unchanged_px")),
            idle_gain=float(self.p("idle_gain")),
            same_wipe_tolerance=float(self.p("same_wipe_tolerance")),
        )

    def _run_locked(self, goal_handle) -> WipeTable.Result:
        """Builds the loop's stages from the clients, runs wipe_planner.loop, reports its outcome."""
        task = goal_handle.request.task or self.p("default_task")
        result = WipeTable.Result()
        try:
            rules = self._rules(task, int(goal_handle.request.max_wipes or self.p("max_wipes")))
        except ValueError as err:
            goal_handle.abort()
            result.message = str(err)
            self.get_logger().error(result.message)
            return result
        if self.p("clear_map_on_start"):
            self._forget_dirt()
        self._settled_after = self.get_clock().now()
        header = [None]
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
        outcome = loop.WipeLoop(
            rules,
            loop.Stages(
                observe=observe,
                plan=lambda mask, task, avoid: self._plan_wipe(mask, task, avoid, header[0]),
                optimize=self._optimize,
                execute=lambda plan: self._execute_plan(plan, goal_handle),
                fallback=lambda mask, task: GreedyBaseline(SDEParams.for_task(task)).act(mask),
                cancelled=lambda: goal_handle.is_cancel_requested,
                progress=progress,
                warn=logger.warning,
                info=logger.info,
            ),
        ).run()

        result.success, result.message, result.wipes_used = outcome.success, outcome.message, outcome.wipes_used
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
            logger.error(summary)
        else:
            logger.info(summary)
        return result


def main(args=None) -> None:
    # Several threads: the /wipe_table goal blocks one while services and actions are answered.
    shutdown.run_node(Executive, args, lambda: HandOffExecutor(num_threads=4))


if __name__ == "__main__":
    main()
