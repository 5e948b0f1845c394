"""The planner node (paper Fig. 2, step 2): the RL policy of each task behind /planner/plan_wipe.

    python -m wipe_planner.node [--ros-args -p inflate_px:=2 -p use_sim_time:=false]

Service ``/planner/plan_wipe`` (wipe_msgs/srv/PlanWipe): a 64x64 ``mono8`` dirt mask in the table
frame (255 = dirty) and a task (``crumbs`` | ``spills``) -> the next wipe (x, y, theta, length);
task ``bin``: the next push of gathered crumbs toward the bin at ``bin_target``
(:mod:`wipe_planner.bin_push`), each one that a free base pose reaches.
The mask is inflated by ``inflate_px`` pixels (§VI) before the policy sees it. The wipe is chosen
by the model-predictive selection of :mod:`wipe_planner.selection` (parameters ``samples`` K,
``rollouts`` M, ``lookahead``) among the policy's mean and K draws, each passed through the action
shield (:func:`wipe_planner.policy.shield`: no dirt pushed over an edge, diffusion included) and
rolled out M times through eq. (1) from particles in the mask before inflation; with
``reachability`` the best one that a free base pose beside the table reaches, given the latest
/perception/obstacles (the test wipe_trajopt's base placement makes). With ``samples``
0 it is the shielded mean, drawn from the policy where the mask did not change since the last
request (stall rule) or where it would reach no dirt (idle-wipe rule). Each plan is also
published on ``/planner/wipe`` (wipe_msgs/msg/WipeAction) and drawn on ``/planner/markers``
(an arrow from the start to the end of the wipe and the outline of the swept area, frame
``table``). With ``rate_selection`` (off by default), of the best executable wipes the one with the most expected
gain per second (the drive to it from the base pose on /odom, plus ``wipe_overhead``).
A bad request gets ``success = false`` and a message; the node keeps serving.
/diagnostics (:mod:`wipe_ros.diagnostics`): the optional inputs' rates and ages, the last
rejected request, the policy's act() time.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from geometry_msgs.msg import Point
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile
from sensor_msgs.msg import Image
from std_msgs.msg import Header
from visualization_msgs.msg import Marker, MarkerArray

from wipe_msgs.msg import ObstacleArray, WipeAction
from wipe_msgs.srv import PlanWipe
from wipe_planner.bin_push import BinParams, CostToGo, cost_to_go, next_push
from wipe_planner.policy import (
    POLICY_DIR,
    SCORED_AS_EXECUTED,
    STALL_TOLERANCE,
    TASKS,
    cut_at_edge,
    load_deployed,
    swept_outline,
    wipe_test,
)
from wipe_planner.reach_map import reach_map
from wipe_planner.sac import MASK_SIZE
from wipe_planner.selection import SelectionParams
from wipe_ros import diagnostics, params, shutdown
from wipe_ros.convert import mask_from_image, mask_to_image, planar_pose
from wipe_sim.env import inflate
from wipe_sim.robot import urdf_path
from wipe_trajopt import validate
from wipe_trajopt.node import boxes_of
from wipe_trajopt.planner import Planner as TrajoptPlanner
from wipe_trajopt.planner import obstacle_boxes
from wipe_trajopt.reference import ReferenceParams, drive_time, reachable


@dataclass(frozen=True)
class PlannerSettings:
    """The planner node's parameters; the selection's are ``selection.*`` (:class:`SelectionParams`)."""

    policy_dir: str = ""
    """Folder holding <task>.safetensors/.json ('' = the shipped wipe_planner/policies); read at start."""
    inflate_px: int = 2
    """Dilate the perceived mask by this many pixels before the policy (paper §VI: 2)."""
    shield: bool = True
    """Shorten wipes that would push dirt of the mask over a table edge (false: the raw policy); read at start."""
    stall_tolerance: float = STALL_TOLERANCE
    """Stall rule: a mask counts as unchanged since the last request when at most this fraction of
    its dirty pixels changed (perceived masks flicker; 0: identical masks only); read at start."""
    idle_draws: int = 16
    """Idle-wipe rule: a wipe reaching no dirty pixel is drawn again up to this many times (0: off;
    only without the selection); read at start."""
    reachability: bool = True
    """The selection takes the best wipe some free base pose reaches, given /perception/obstacles
    (wipe_trajopt.reference.reachable); false: the best wipe; read at start."""
    rate_selection: bool = False
    """With reachability and /odom: of the best executable wipes, the one with the most
    expected gain per second of driving to it and ``selection.wipe_overhead``."""
    scored_as_executed: tuple[str, ...] = SCORED_AS_EXECUTED
    """Tasks whose candidates the selection scores as wipe_trajopt executes them (moved onto the
    table by the pad's half width); read at start."""
    table_pose: tuple[float, float, float, float] = (0.6, -0.5, 0.75, 0.0)
    """Table frame in the world: x, y, z_top (m), yaw (rad), for the reachability."""
    table_size: tuple[float, float] = (1.0, 1.0)
    """Table width and depth (m)."""
    min_length: float = 0.05
    """A policy wipe shorter than this (m) once cut at the table's edge is not proposed where a longer one can be."""
    reach_fraction: float = ReferenceParams.reach_fraction
    """The reachability test's largest shoulder-wrist distance, as a fraction of the stretched arm."""
    obstacle_margin: float = 0.05
    """Perceived obstacles (all but the table) grow by this on every side (m), as in wipe_trajopt."""
    bin_target: tuple[float, float] = BinParams.target
    """Task bin: table-frame point (m) on the edge beside the bin, the middle of its opening."""
    bin_half_span: float = BinParams.half_span
    """Task bin: crumbs pushed over the edge within this (m) of bin_target along the edge fall into the bin."""
    wiper_size: tuple[float, float] = (0.05, 0.30)
    """Wiper pad along and across the wipe (m), for the markers, the bin pushes and scored_as_executed."""
    frame_id: str = "table"
    """Frame of the wipe and of the markers (DESIGN.md: the table frame)."""
    selection: SelectionParams = SelectionParams()


#: The node's parameters (``python -m wipe_ros.params wipe_planner.node``); the policies are
#: loaded at start with the ones in STATIC (ros2 param set refused), the rest apply to the next call.
CONFIGS = (PlannerSettings(),)
MAX_AVOID = 1000  # wipes in one request's avoid list
STATIC = ("policy_dir", "shield", "stall_tolerance", "idle_draws", "reachability", "scored_as_executed") + tuple(
    f"selection.{f.name}" for f in dataclasses.fields(SelectionParams)
)


def same_boxes(boxes, others, tolerance: float = 0.05) -> bool:
    """Whether two lists of (centre, size, yaw) boxes pair up, each within ``tolerance`` (m, rad)."""
    if len(boxes) != len(others):
        return False
    left = list(others)
    for centre, size, yaw in boxes:
        match = next(
            (
                i
                for i, o in enumerate(left)
                if np.max(np.abs(np.r_[centre, size] - np.r_[o[0], o[1]])) < tolerance
                and abs((yaw - o[2] + np.pi / 2) % np.pi - np.pi / 2) < 2 * tolerance
            ),
            None,
        )
        if match is None:
            return False
        del left[match]  # by index: list.remove compares the arrays of the tuples with ==
    return True


class Planner(Node):
    def __init__(self):
        super().__init__("wipe_planner")
        if "use_sim_time" not in self._parameter_overrides:  # rclpy's default is False; the sim has /clock
            self.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])
        params.declare(self, *CONFIGS)
        self._read_parameters()
        params.watch(self, CONFIGS, self._read_parameters, static=STATIC)
        policy_dir = Path(self.settings.policy_dir or POLICY_DIR)
        self.policies, self.load_errors = {}, {}
        for task in TASKS:
            try:
                self.policies[task] = load_deployed(
                    task,
                    policy_dir,
                    self.settings.shield,
                    self.settings.stall_tolerance,
                    self.settings.idle_draws,
                    self.settings.selection,
                    self.settings.scored_as_executed,
                    0.5 * self.settings.wiper_size[1],
                )
            except (OSError, ValueError, KeyError, RuntimeError) as err:
                self.load_errors[task] = f"no {task} policy: {err}"
                self.get_logger().error(self.load_errors[task])
        trajopt = TrajoptPlanner(urdf_path()) if self.settings.reachability else None
        self.geometry = trajopt.geo if trajopt is not None else None
        self.speeds = (trajopt.chain.velocity[0], trajopt.chain.velocity[2]) if trajopt is not None else (0.0, 0.0)
        self.obstacles: ObstacleArray | None = None
        self.out_of_reach, self.push_kind = 0, ""
        self._cached: dict[str, tuple] = {}  # name -> (key, perceived boxes, value): see _for_obstacles
        self.health = diagnostics.publish(self)
        for topic in ("/perception/obstacles", "/odom"):  # optional: reachability, rate_selection
            self.health.watch(topic)
        obstacles = self.health.wrap("/perception/obstacles", self._on_obstacles)
        self.create_subscription(ObstacleArray, "/perception/obstacles", obstacles, 10)
        self.base: np.ndarray | None = None  # (x, y, yaw) from /odom, for the drive times
        self.create_subscription(Odometry, "/odom", self.health.wrap("/odom", self._on_odom), 10)
        self._warm_up()
        self.wipe_pub = self.create_publisher(WipeAction, "/planner/wipe", 10)
        self.marker_pub = self.create_publisher(MarkerArray, "/planner/markers", 10)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.reach_pub = self.create_publisher(Image, "/planner/reach_mask", latched)
        self.create_service(PlanWipe, "/planner/plan_wipe", self.on_plan_wipe)
        self.get_logger().info(
            f"planner ready: /planner/plan_wipe ({', '.join(self.policies) or 'no policy'} from {policy_dir})"
        )

    def _read_parameters(self) -> None:
        self.settings = params.read(self, CONFIGS[0])

    def _on_odom(self, msg: Odometry) -> None:
        base = planar_pose(msg.pose.pose)
        if np.all(np.isfinite(base)):
            self.base = base

    def _warm_up(self) -> None:
        """One plan per policy before the service is offered: the first compiles eq. (1)'s kernel
        (numba, ~10 s in a fresh checkout), which would time a caller out."""
        mask = np.zeros((MASK_SIZE, MASK_SIZE), np.uint8)
        mask[28:36, 28:36] = 255
        for policy in self.policies.values():
            policy.act(mask)
            policy.reset()

    def on_plan_wipe(self, request: PlanWipe.Request, response: PlanWipe.Response) -> PlanWipe.Response:
        try:
            if len(request.avoid) > MAX_AVOID:
                raise ValueError(f"avoid holds {len(request.avoid)} wipes, at most {MAX_AVOID} are served")
            avoid = [validate.finite(f"avoid[{i}]", (a.x, a.y, a.theta, a.length)) for i, a in enumerate(request.avoid)]
            self.publish_reach_map()
            wipe = self.plan(request.mask, request.task, avoid)
        except ValueError as err:
            response.success, response.message = False, str(err)
            self.get_logger().warning(f"plan_wipe rejected: {err}")
            self.health.warn(f"plan_wipe rejected: {err}")
            return response
        response.wipe = WipeAction(x=wipe[0], y=wipe[1], theta=wipe[2], length=wipe[3])
        response.success = True
        kind = f" ({self.push_kind})" if request.task == "bin" else ""
        response.message = (
            f"{request.task}{kind}: wipe from ({wipe[0]:.3f}, {wipe[1]:.3f}) m, "
            f"theta {wipe[2]:.2f} rad, length {wipe[3]:.3f} m"
        )
        if self.out_of_reach:
            response.message += f" ({self.out_of_reach} better wipes out of reach, too short or to avoid passed over)"
        self.get_logger().info(response.message)
        self.wipe_pub.publish(response.wipe)
        self.marker_pub.publish(self.markers(wipe))
        return response

    def plan(self, image: Image, task: str, avoid=()) -> tuple[float, float, float, float]:
        """Validate, inflate, act; every problem is a ValueError with a message for the caller."""
        if task not in (*TASKS, "bin"):
            raise ValueError(f"unknown task {task!r}: expected one of {', '.join(TASKS)}, bin")
        if task in TASKS and task not in self.policies:
            raise ValueError(self.load_errors[task])
        mask = mask_from_image(image, MASK_SIZE)
        if not mask.any():
            raise ValueError("the mask has no dirty pixel: nothing to wipe")
        if task == "bin":
            params = BinParams(
                target=tuple(self.settings.bin_target),
                half_span=float(self.settings.bin_half_span),
                lead=0.5 * float(self.settings.wiper_size[0]),
                pad_half_width=0.5 * float(self.settings.wiper_size[1]),
                pad_half_length=0.5 * float(self.settings.wiper_size[0]),
            )
            table_size, self.out_of_reach = tuple(self.settings.table_size), 0
            reach = self.reaches()
            wipe, self.push_kind = next_push(
                mask,
                table_size,
                params,
                reach=reach,
                avoid=wipe_test(None, avoid),
                field=self.bin_field(table_size, params, reach),
            )
            return np.array(wipe)
        # the policy sees the inflated mask (§VI); the selection's rollouts start from the mask itself
        with self.health.timed("act"):
            wipe = self.policies[task].act(
                inflate(mask, int(self.settings.inflate_px)),
                evidence=mask,
                feasible=self.feasible(avoid, cut=True),
                drive=self.drive(),
            )
        if not np.all(np.isfinite(wipe)):
            raise ValueError(f"the {task} policy returned a non-finite wipe {wipe}")
        return cut_at_edge(wipe, tuple(self.settings.table_size))

    def reaches(self):
        """wipe -> whether a free base pose reaches it, given the latest obstacles (None: no test)."""
        if self.geometry is None:
            return None
        table_pose, table_size = tuple(self.settings.table_pose), tuple(self.settings.table_size)
        boxes, params = self._boxes()
        return lambda wipe: reachable(wipe, table_pose, table_size, boxes, self.geometry, params)

    def _for_obstacles(self, name: str, key, compute, describe):
        """(``compute()``, whether it ran now), logged with ``describe(value)``: computed again only
        when ``key`` or the number of perceived boxes changed, or a box moved by 5 cm or more
        (:func:`same_boxes`)."""
        perceived = boxes_of(self.obstacles) if self.obstacles is not None and self.geometry is not None else []
        cached = self._cached.get(name)
        if cached is not None and cached[0] == key and same_boxes(cached[1], perceived):
            return cached[2], False
        with self.health.timed(name):
            value = compute()
        self._cached[name] = (key, perceived, value)
        self.get_logger().info(f"{name} for {len(perceived)} obstacles: {describe(value)}")
        return value, True

    def publish_reach_map(self) -> None:
        """Publish /planner/reach_mask (mono8, 255: the pad can wipe the pixel from a free base pose,
        latched) when the perceived boxes changed (~0.4 s to compute)."""
        reach = self.reaches()
        if reach is None:
            return
        table_size, half_width = tuple(self.settings.table_size), 0.5 * float(self.settings.wiper_size[1])
        mask, new = self._for_obstacles(
            "reach map",
            (tuple(self.settings.table_pose), table_size, float(self.settings.reach_fraction)),
            lambda: reach_map(reach, table_size, half_width, size=MASK_SIZE),
            lambda mask: f"{np.count_nonzero(~mask)} of {mask.size} px out of reach",
        )
        if new:
            header = Header(stamp=self.get_clock().now().to_msg(), frame_id=self.settings.frame_id)
            self.reach_pub.publish(mask_to_image(np.where(mask, 255, 0).astype(np.uint8), header))

    def bin_field(self, table_size, params: BinParams, reach) -> CostToGo:
        """The bin's cost-to-go for the latest obstacles (seconds to compute; see :meth:`_for_obstacles`)."""
        return self._for_obstacles(
            "bin cost-to-go",
            (tuple(self.settings.table_pose), table_size, params),
            lambda: cost_to_go(table_size, params, reach),
            lambda field: f"{field.tests} pushes tested for reach",
        )[0]

    def feasible(self, avoid=(), cut: bool = False):
        """wipe -> whether it avoids the ``avoid`` wipes (same start within 5 cm, direction within
        15 deg) and a free base pose reaches it, given the latest obstacles (None: no test); with
        ``cut``, the wipe as cut at the table's edge, at least ``min_length`` long."""
        self.out_of_reach = 0
        reaches = self.reaches()
        if reaches is None and not avoid and not cut:
            return None
        accepts = wipe_test(
            reaches, avoid, tuple(self.settings.table_size) if cut else None, float(self.settings.min_length)
        )

        def test(wipe) -> bool:
            ok = accepts(wipe)
            self.out_of_reach += not ok
            return ok

        return test

    def _on_obstacles(self, msg: ObstacleArray) -> None:
        """Keep the latest obstacles whose every box is valid; a bad message is logged and dropped
        (the last good one stays), so that it cannot fail every later request."""
        try:
            boxes_of(msg)
        except ValueError as err:
            self.get_logger().warning(f"dropping /perception/obstacles: {err}", throttle_duration_sec=5.0)
            return
        self.obstacles = msg

    def _boxes(self):
        """The boxes the robot must clear (the table and the latest perceived obstacles, as
        wipe_trajopt takes them) and the reachability test's parameters."""
        perceived = boxes_of(self.obstacles, float(self.settings.obstacle_margin)) if self.obstacles else []
        boxes = obstacle_boxes(perceived, tuple(self.settings.table_pose), tuple(self.settings.table_size))
        return boxes, ReferenceParams(reach_fraction=float(self.settings.reach_fraction))

    def drive(self):
        """wipe -> seconds the base drives to it from where it is now, given the latest obstacles
        (None without rate_selection, reachability or a base pose yet)."""
        if not (self.settings.rate_selection and self.geometry is not None and self.base is not None):
            return None
        table_pose, table_size = tuple(self.settings.table_pose), tuple(self.settings.table_size)
        (boxes, params), base, (v, omega) = self._boxes(), self.base.copy(), self.speeds

        def seconds(wipe) -> float:
            return drive_time(
                cut_at_edge(wipe, table_size), table_pose, table_size, boxes, self.geometry, base, v, omega, params
            )

        return seconds

    def markers(self, wipe) -> MarkerArray:
        """The wipe as an arrow (start -> end) and the swept area's outline, in the table frame."""
        x, y, theta, length = wipe
        along, across = self.settings.wiper_size
        stamp, frame = self.get_clock().now().to_msg(), self.settings.frame_id
        end = (x + length * np.cos(theta), y + length * np.sin(theta))
        arrow = Marker(
            ns="wipe",
            id=0,
            type=Marker.ARROW,
            action=Marker.ADD,
            points=[Point(x=float(x), y=float(y), z=0.01), Point(x=float(end[0]), y=float(end[1]), z=0.01)],
        )
        arrow.scale.x, arrow.scale.y, arrow.scale.z = 0.01, 0.03, 0.03  # shaft and head diameters, head length
        arrow.color.r, arrow.color.g, arrow.color.a = 1.0, 0.5, 1.0
        outline = Marker(
            ns="wipe",
            id=1,
            type=Marker.LINE_STRIP,
            action=Marker.ADD,
            points=[Point(x=float(px), y=float(py), z=0.005) for px, py in swept_outline(wipe, along, across)],
        )
        outline.scale.x = 0.005
        outline.color.g, outline.color.a = 1.0, 1.0
        for m in (arrow, outline):
            m.header.frame_id, m.header.stamp = frame, stamp
            m.pose.orientation.w = 1.0
        return MarkerArray(markers=[arrow, outline])


def main(args=None) -> None:
    torch.set_num_threads(1)  # one 64x64 mask per call: threads only add overhead and contention
    shutdown.run_node(Planner, args)


if __name__ == "__main__":
    main()
