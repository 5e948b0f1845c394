"""The executive node (paper Fig. 2): action /wipe_table runs observe -> plan wipe (RL) ->
optimize (whole-body trajectory) -> execute (admittance control) until the table is clean or
`max_wipes` wipes are spent. For crumbs, a last wipe pushes the gathered pile into the bin.

Run: python -m wipe_planner.executive   (then: ros2 action send_goal --feedback /wipe_table
wipe_msgs/action/WipeTable "{task: spills, max_wipes: 10}")
The decisions (clean? metric? bin wipe?) live in wipe_planner.mission; this file is plumbing.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.time import Time
from sensor_msgs.msg import Image
from std_srvs.srv import Trigger
from wipe_msgs.action import ExecuteTrajectory, WipeTable
from wipe_msgs.msg import WipeAction
from wipe_msgs.srv import PlanTrajectory, PlanWipe

from wipe_planner import mission
from wipe_sim.baselines import GreedyBaseline
from wipe_sim.sde import SDEParams
from wipe_ros2cli import shutdown
from wipe_ros2cli.action_client import LockedActionClient

PARAMETERS = {
    # name: (default, description)
    "default_task": ("crumbs", "task used when a goal's task is empty: crumbs | spills"),
    "max_wipes": (20, "wipes per goal when the goal's max_wipes is 0 (paper: N = 20)"),
    "force_setpoint": (10.0, "normal force (N) the controller holds while wiping (paper: 10 N)"),
    "settle_time": (1.0, "seconds (ROS time) to wait after a wipe before a mask counts as fresh"),
    "mask_timeout": (20.0, "wall seconds to wait for a fresh /perception/dirt_mask"),
    "plan_timeout": (10.0, "wall seconds to wait for /planner/plan_wipe"),
    "trajopt_timeout": (60.0, "wall seconds to wait for /trajopt/plan"),
    "execute_timeout": (300.0, "wall seconds to wait for /control/execute"),
    "table_size": ([1.0, 1.0], "table width and depth (m): the mask's extent"),
    "crumbs_done_error": (0.02, "crumbs are gathered when the mask's eq. (2) error (m²) is below this"),
    "clean_tolerance_px": (0, "spills: stray dirty pixels that still count as clean"),
    "shorten_on_failure": ([0.6, 0.35], "when the optimizer refuses a wipe, retry it shortened to these fractions of its length (the policy would propose the same wipe again)"),
    "push_to_bin": (True, "crumbs: after gathering, push the pile over the bin edge"),
    "bin_target": ([0.22, 1.0], "table-frame point (m) on the edge beside the bin, where crumbs are pushed"),
    "clear_map_on_start": (True, "each goal starts by calling /perception/clear_map (std_srvs/Trigger), so no "
                                 "dirt remembered from before the goal (another scene, a /sim/reset) is wiped"),
    "max_failed_wipes": (3, "wipes in a row that may fail (refused by the optimizer at every length, or stopped by the "
                            "controller's safety checks) before the goal aborts; after a failure the loop observes again"),
    "fallback_heuristic": (True, "when the optimizer refuses the policy's wipe at every length, try the greedy "
                                 "heuristic's wipe on the same mask (the policy would propose the same wipe again)"),
}


class WipeFailed(RuntimeError):
    """One wipe could not be planned or executed; the robot is stopped and the loop may go on.
    ``moved``: the controller had started it (it counts as a wipe used)."""

    def __init__(self, message: str, moved: bool = False):
        super().__init__(message)
        self.moved = moved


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
        self._server = ActionServer(
            self, WipeTable, "/wipe_table", execute_callback=self._run, callback_group=self._cb,
            goal_callback=self._on_goal, cancel_callback=lambda _: CancelResponse.ACCEPT)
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
        raise RuntimeError(f"no fresh /perception/dirt_mask within {self.p('mask_timeout'):.0f} s "
                           "(is wipe_perception running and the camera publishing?)")

    @staticmethod
    def _mask_array(msg: Image) -> np.ndarray:
        if msg.encoding != "mono8" or len(msg.data) != msg.height * msg.width:
            raise RuntimeError(f"perceived mask is {msg.width}x{msg.height} {msg.encoding!r}; expected mono8")
        return np.frombuffer(bytes(msg.data), np.uint8).reshape(msg.height, msg.width)

    def _wait(self, future, timeout: float, what: str):
        done = threading.Event()
        future.add_done_callback(lambda _: done.set())
        if not done.wait(timeout):
            raise RuntimeError(f"{what}: no answer within {timeout:.0f} s")
        return future.result()

    # ---- stages ---------------------------------------------------------------------------------

    def _forget_dirt(self) -> None:
        """Ask perception to forget the dirt it remembers (its map of cells out of view)."""
        if not self._clear_map.wait_for_service(timeout_sec=2.0):
            self.get_logger().warning("/perception/clear_map is not available: the first mask may hold dirt seen before")
            return
        resp = self._wait(self._clear_map.call_async(Trigger.Request()), self.p("plan_timeout"), "/perception/clear_map")
        if not resp.success:
            self.get_logger().warning(f"/perception/clear_map: {resp.message}")

    def _plan_wipe(self, mask: Image, task: str) -> WipeAction:
        if not self._plan.wait_for_service(timeout_sec=self.p("plan_timeout")):
            raise RuntimeError("/planner/plan_wipe is not available")
        resp = self._wait(self._plan.call_async(PlanWipe.Request(mask=mask, task=task)),
                          self.p("plan_timeout"), "/planner/plan_wipe")
        if not resp.success:
            raise RuntimeError(f"planner: {resp.message}")
        return resp.wipe

    def _optimize(self, wipe: WipeAction) -> tuple[WipeAction, PlanTrajectory.Response]:
        """A trajectory for the wipe, or for the longest of its shortened versions that the
        optimizer accepts (same start and direction); the wipe actually planned is returned."""
        if not self._trajopt.wait_for_service(timeout_sec=self.p("plan_timeout")):
            raise RuntimeError("/trajopt/plan is not available")
        failures = []
        for fraction in [1.0, *self.p("shorten_on_failure")]:
            tried = WipeAction(x=wipe.x, y=wipe.y, theta=wipe.theta, length=wipe.length * fraction)
            # Empty obstacles and start state: the optimizer uses the latest perception and joint states.
            resp = self._wait(self._trajopt.call_async(PlanTrajectory.Request(wipe=tried)),
                              self.p("trajopt_timeout"), "/trajopt/plan")
            if resp.success:
                if fraction < 1.0:
                    self.get_logger().warning(f"wipe shortened to {fraction:.0%} of its length: {'; '.join(failures)}")
                return tried, resp
            failures.append(f"{tried.length:.2f} m: {resp.message}")
        raise WipeFailed(f"trajectory optimization refused the wipe at every length ({'; '.join(failures)})")

    def _execute_plan(self, plan: PlanTrajectory.Response, goal_handle) -> None:
        if not self._execute.wait_for_server(timeout_sec=self.p("plan_timeout")):
            raise RuntimeError("/control/execute is not available")
        goal = ExecuteTrajectory.Goal(trajectory=plan.trajectory, force_setpoint=float(self.p("force_setpoint")),
                                      contact_start=plan.contact_start, contact_end=plan.contact_end)
        handle = self._wait(self._execute.send_goal_async(goal), self.p("plan_timeout"), "/control/execute goal")
        if not handle.accepted:
            raise RuntimeError("controller rejected the trajectory")
        result_future = handle.get_result_async()
        deadline = time.monotonic() + self.p("execute_timeout")
        while not result_future.done():
            if goal_handle.is_cancel_requested:
                self._wait(handle.cancel_goal_async(), 5.0, "cancel /control/execute")
                raise InterruptedError("cancelled")
            if time.monotonic() > deadline:
                handle.cancel_goal_async()
                raise RuntimeError(f"execution did not finish within {self.p('execute_timeout'):.0f} s")
            time.sleep(0.02)
        result = result_future.result().result
        if not result.success:  # the controller stopped the robot (force limit, tracking, watchdog)
            raise WipeFailed(f"controller: {result.message}", moved=True)

    def _wipe(self, wipe: WipeAction, mask: np.ndarray, task: str, fallback: bool, feedback, goal_handle) -> None:
        """Optimize and execute one wipe; when the optimizer refuses it at every length and
        ``fallback`` is set, the greedy heuristic's wipe on the same mask instead. Raises
        WipeFailed (robot stopped) when it cannot be done."""
        feedback.last_wipe = wipe
        feedback.stage = "optimize"
        goal_handle.publish_feedback(feedback)
        try:
            wipe, plan = self._optimize(wipe)
        except WipeFailed as err:
            if not (fallback and self.p("fallback_heuristic")):
                raise
            x, y, theta, length = GreedyBaseline(SDEParams.for_task(task)).act(mask)
            self.get_logger().warning(f"{err}; trying the greedy heuristic's wipe ({x:.2f}, {y:.2f}) theta "
                                      f"{theta:.2f} length {length:.2f} instead")
            wipe, plan = self._optimize(WipeAction(x=float(x), y=float(y), theta=float(theta), length=float(length)))
        feedback.last_wipe = wipe
        feedback.stage = "execute"
        goal_handle.publish_feedback(feedback)
        self.get_logger().info(
            f"wipe {feedback.wipe_index}: ({wipe.x:.2f}, {wipe.y:.2f}) theta {wipe.theta:.2f} "
            f"length {wipe.length:.2f}; trajectory solved in {plan.solve_time * 1e3:.0f} ms")
        self._execute_plan(plan, goal_handle)

    # ---- the loop -------------------------------------------------------------------------------

    def _run(self, goal_handle) -> WipeTable.Result:
        with self._busy:
            return self._run_locked(goal_handle)

    def _run_locked(self, goal_handle) -> WipeTable.Result:
        task = goal_handle.request.task or self.p("default_task")
        max_wipes = int(goal_handle.request.max_wipes or self.p("max_wipes"))
        table_size = tuple(self.p("table_size"))
        criterion = mission.CleanCriterion(self.p("crumbs_done_error"), int(self.p("clean_tolerance_px")))
        result = WipeTable.Result()
        if task not in mission.TASKS:
            goal_handle.abort()
            result.message = f"unknown task {task!r}; expected one of {mission.TASKS}"
            self.get_logger().error(result.message)
            return result

        feedback = WipeTable.Feedback()
        if self.p("clear_map_on_start"):
            self._forget_dirt()
        last_motion = self.get_clock().now()
        pushed_to_bin = False
        mask = None
        failed_in_row, failures = 0, []
        try:
            while True:
                feedback.stage = "observe"
                mask_msg = self._fresh_mask(last_motion)
                mask = self._mask_array(mask_msg)
                feedback.dirt_remaining = int(np.count_nonzero(mask))
                feedback.metric = mission.mask_metric(task, mask, table_size)
                goal_handle.publish_feedback(feedback)
                clean = criterion.done(task, mask, table_size)
                if clean and (task != "crumbs" or not self.p("push_to_bin") or pushed_to_bin):
                    result.success = True
                    result.message = f"{task}: clean after {result.wipes_used} wipes"
                    break
                if result.wipes_used >= max_wipes:
                    result.message = f"{task}: not clean after {max_wipes} wipes"
                    break
                if goal_handle.is_cancel_requested:
                    raise InterruptedError("cancelled")

                feedback.wipe_index = result.wipes_used + 1
                if clean:  # crumbs gathered: push the pile into the bin (paper §VI)
                    x, y, theta, length = mission.bin_push_wipe(mask, table_size, tuple(self.p("bin_target")))
                    wipe = WipeAction(x=x, y=y, theta=theta, length=length)
                    pushed_to_bin = True
                else:
                    feedback.stage = "plan"
                    goal_handle.publish_feedback(feedback)
                    wipe = self._plan_wipe(mask_msg, task)
                try:
                    self._wipe(wipe, mask, task, not clean, feedback, goal_handle)
                    moved, failed_in_row = True, 0
                except WipeFailed as err:
                    failed_in_row += 1
                    failures.append(str(err))
                    moved = err.moved
                    self.get_logger().warning(f"wipe {feedback.wipe_index} failed ({failed_in_row} in a row, "
                                              f"at most {self.p('max_failed_wipes')}): {err}")
                if moved:  # a wipe the controller started counts, finished or stopped
                    result.wipes_used += 1
                    last_motion = self.get_clock().now() + rclpy.duration.Duration(seconds=self.p("settle_time"))
                if failed_in_row >= self.p("max_failed_wipes"):
                    raise RuntimeError(f"{failed_in_row} wipes failed in a row; the last: {failures[-1]}")
        except InterruptedError:
            result.message = "cancelled"
            self._finish(result, task, mask, table_size)
            goal_handle.canceled()
            return result
        except RuntimeError as err:
            result.message = str(err)
            self.get_logger().error(f"/wipe_table aborted: {err}")
            self._finish(result, task, mask, table_size)
            goal_handle.abort()
            return result
        if failures:
            result.message += f" ({len(failures)} failed along the way, the last: {failures[-1]})"
        self._finish(result, task, mask, table_size)
        if result.success:
            goal_handle.succeed()
        else:
            goal_handle.abort()
        self.get_logger().info(result.message)
        return result

    @staticmethod
    def _finish(result: WipeTable.Result, task: str, mask: np.ndarray | None, table_size) -> None:
        if mask is not None:
            result.final_metric = mission.mask_metric(task, mask, table_size)
            result.final_dirty_pixels = int(np.count_nonzero(mask))


def main(args=None) -> None:
    # Several threads: the /wipe_table goal blocks one while services and actions are answered.
    shutdown.run_node(Executive, args, lambda: MultiThreadedExecutor(num_threads=4))


if __name__ == "__main__":
    main()
