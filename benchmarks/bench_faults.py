"""Fault benchmark (issue 18): malformed inputs thrown at every interface, each node started alone.

    python benchmarks/bench_faults.py [--per-interface 500] [--interfaces trajopt,plan_wipe,...] [--seed 0]

Inputs are a valid base with 1-3 type-aware mutations (NaN, inf, huge, negative, empty, wrong sizes
and names, inconsistent steps and times; ~10 % left valid). Per interface it prints: tried,
answered, refused (named: the message names a mutated field), valid inputs accepted / refused,
crashes (the node exited), hangs (no answer within the timeout), wrong accepts (accepted although
the node's own validators, run here on the same input, refuse it; or an answer or output holding
non-finite numbers or values beyond the URDF limits) and the slowest answer. Topics have no answer:
the node must stay alive, keep publishing and answering, and its outputs stay sane. Targets:
0 crashes, 0 hangs, 0 wrong accepts, every refusal naming the field. The graph-level part of the
issue (kill each node mid-wipe: stop time, largest force) is ``benchmarks/bench_kills.py``.
"""

from __future__ import annotations

import argparse
import copy
import math
import re
import subprocess
import sys
import tempfile
import threading
import time
import traceback
from abc import ABC, abstractmethod
from collections import deque
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import rclpy
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Pose, Twist, Vector3, WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor, ShutdownException
from sensor_msgs.msg import CameraInfo, Image, JointState, PointCloud2
from std_msgs.msg import Header
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from wipe_control.node import ControlNode, NodeSettings
from wipe_control.tracking import ControllerConfig, WholeBodyKinematics
from wipe_msgs.action import ExecuteTrajectory, WipeTable
from wipe_msgs.msg import ObstacleArray, ObstacleBox, WipeAction
from wipe_msgs.srv import PlanTrajectory, PlanWipe
from wipe_planner import loop
from wipe_planner.node import MAX_AVOID
from wipe_ros import rosenv
from wipe_ros.action_client import LockedActionClient
from wipe_ros.convert import mask_from_image, xyz_to_cloud, yaw_to_quaternion
from wipe_sim import robot
from wipe_trajopt import validate
from wipe_trajopt.kinematics import Chain
from wipe_trajopt.node import TrajoptSettings

ROOT = Path(__file__).resolve().parent.parent
NAN, INF = float("nan"), float("inf")
FLOATS = (NAN, INF, -INF, 1e300, -1e300, -1.0, 0.0, 1e-300, 1e6, -1e6)
STRINGS = ("", " ", "nan", "x" * 5000, "ñandú ☕", "\n", "../..", "None", "0")
UNKNOWN_NAMES = ("elbow", "gripper", "", "base_link", "arm_joint_8", "ARM_JOINT_1")
INT_RANGES = {
    "boolean": (0, 1),
    "octet": (0, 255),
    "uint8": (0, 255),
    "int8": (-128, 127),
    "uint16": (0, 65535),
    "int16": (-32768, 32767),
    "uint32": (0, 2**32 - 1),
    "int32": (-(2**31), 2**31 - 1),
    "uint64": (0, 2**64 - 1),
    "int64": (-(2**63), 2**63 - 1),
}
X0 = np.r_[0.0, 0.0, 0.0, robot.HOME_ARM_Q]  # the robot's state for the standalone nodes
TRAJOPT = TrajoptSettings()  # the node's defaults


# ---- mutations -------------------------------------------------------------------------------------


class Bundle(SimpleNamespace):
    """Several messages sent as one input (e.g. camera_info, colour and depth), one per field."""

    def get_fields_and_field_types(self) -> dict[str, str]:
        return {k: f"msg/{type(v).__name__}" for k, v in vars(self).items()}


_STEP = re.compile(r"([A-Za-z_]\w*)|\[(\d+)\]")


def _steps(path: str) -> list:
    return [m.group(1) if m.group(1) else int(m.group(2)) for m in _STEP.finditer(path)]


def _get(obj, step):
    return obj[step] if isinstance(step, int) else getattr(obj, step)


def get(root, path: str):
    for step in _steps(path):
        root = _get(root, step)
    return root


def put(root, path: str, value) -> None:
    *head, last = _steps(path)
    for step in head:
        root = _get(root, step)
    if isinstance(last, int):
        root[last] = value
    else:
        setattr(root, last, value)


def _kind(typ: str) -> tuple[str, str]:
    """('scalar' | 'sequence' | 'array', element type) of a rosidl field type."""
    if typ.startswith("sequence<"):
        return "sequence", typ[len("sequence<") : -1].split(",")[0]
    if "[" in typ:
        return "array", typ[: typ.index("[")]
    return "scalar", typ


def leaves(msg, prefix: str = "") -> list[tuple[str, str]]:
    """(path, type) of every field of a message: nested messages and sequence elements walked."""
    out = []
    for name, typ in msg.get_fields_and_field_types().items():
        path, kind = prefix + name, _kind(typ)
        if kind[0] == "scalar" and "/" in typ:
            out += leaves(getattr(msg, name), path + ".")
            continue
        out.append((path, typ))
        if "/" in kind[1]:
            for i, element in enumerate(getattr(msg, name)):
                out += leaves(element, f"{path}[{i}].")
    return out


def short(value, limit: int = 100) -> str:
    if isinstance(value, (bytes, bytearray)) or (isinstance(value, list) and len(value) > 12):
        text = f"<{len(value)} items: {list(value[:4])}...>"
    else:
        text = repr(value.tolist() if isinstance(value, np.ndarray) else value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def special_float(rng, typ: str = "double") -> float:
    v = float(FLOATS[rng.integers(len(FLOATS))])
    return float(np.clip(v, -3.4e38, 3.4e38)) if typ == "float" and math.isfinite(v) else v


def special_int(rng, typ: str, value: int) -> int:
    lo, hi = INT_RANGES[typ]
    options = [lo, hi, 0, 1, int(value) + 1, int(value) - 1, 2 * int(value), 2**31, -1]
    value = int(np.clip(options[rng.integers(len(options))], lo, hi))
    return bool(value) if typ == "boolean" else value


def special_string(rng, value: str) -> str:
    options = [*STRINGS, value.upper(), value + " ", value[:-1], value * 3]
    return options[rng.integers(len(options))]


def special_floats(rng, values: list, fixed: bool, typ: str) -> list:
    n, how = len(values), rng.integers(6 if not fixed else 2)
    if how == 0 and n:  # one entry
        values[rng.integers(n)] = special_float(rng, typ)
    elif how == 1 or (how == 0 and fixed):  # every entry
        values = [special_float(rng, typ) for _ in values]
    elif how == 2:
        values = []
    elif how == 3:
        values = values[:-1]
    elif how == 4:
        values = values + [special_float(rng, typ)]
    else:
        values = values * 3 if values else [special_float(rng, typ)] * 3
    return values


def special_names(rng, names: list) -> list:
    n, how = len(names), rng.integers(7)
    if how == 0:
        return []
    if how == 1 and n:
        return names[:-1]
    if how == 2 and n > 1:  # one name twice, another missing
        i, j = rng.choice(n, 2, replace=False)
        names[i] = names[j]
    elif how == 3 and n:
        names[rng.integers(n)] = UNKNOWN_NAMES[rng.integers(len(UNKNOWN_NAMES))]
    elif how == 4:
        names = names + [UNKNOWN_NAMES[rng.integers(len(UNKNOWN_NAMES))]]
    elif how == 5 and n:
        names[rng.integers(n)] = names[rng.integers(n)] + " "
    else:
        names = names[::-1]
    return names


def special_ints(rng, values: list, typ: str) -> list:
    n, how, (lo, hi) = len(values), rng.integers(5), INT_RANGES[typ]
    if how == 0:
        return []
    if how == 1 and n:
        return values[: rng.integers(n)]
    if how == 2:
        return values + [int(rng.integers(lo, min(hi, 2**31) + 1))] * int(rng.integers(1, max(2, n + 1)))
    if how == 3 and n:
        return [int(v) for v in rng.integers(lo, min(hi, 2**31) + 1, n)]
    return values[:1] * 3


def special_elements(rng, elements: list) -> list:
    n, how = len(elements), rng.integers(4)
    if how == 0 or not n:
        return []
    if how == 1:
        return elements[:-1]
    if how == 2:
        return elements + [copy.deepcopy(elements[rng.integers(n)])]
    return [copy.deepcopy(elements[i % n]) for i in range(60)]


def mutate_leaf(rng, msg, path: str, typ: str) -> str | None:
    """Put a type-aware bad value at ``path``; a 'path = value' description (None: none fits)."""
    value = get(msg, path)
    kind, element = _kind(typ)
    if kind == "scalar":
        if element in ("double", "float"):
            new = special_float(rng, element)
        elif element in INT_RANGES:
            new = special_int(rng, element, value)
        elif element in ("string", "wstring"):
            new = special_string(rng, value)
        else:
            return None
    elif element in ("double", "float"):
        new = special_floats(rng, list(value), kind == "array", element)
    elif element == "string":
        new = special_names(rng, list(value))
    elif element in INT_RANGES:
        if kind == "array":
            return None
        new = special_ints(rng, list(value), element)
    elif "/" in element and kind == "sequence":
        new = special_elements(rng, list(value))
    else:
        return None
    put(msg, path, new)
    return f"{path} = {short(new)}"


def mutate_any(rng, msg, skip: str | None = None) -> str | None:
    """A generic mutation of one field: a field kind (indices aside) at random, then one of its
    instances; ``skip``: a pattern of paths the node does not read."""
    groups: dict[str, list[tuple[str, str]]] = {}
    for path, typ in leaves(msg):
        if skip and re.search(skip, path):
            continue
        groups.setdefault(re.sub(r"\[\d+\]", "[]", path), []).append((path, typ))
    keys = sorted(groups)
    members = groups[keys[rng.integers(len(keys))]]
    return mutate_leaf(rng, msg, *members[rng.integers(len(members))])


@dataclass
class Case:
    """One input: the message(s), what was changed ('path = value'), the validators' refusal (None: valid)."""

    msg: object
    fields: tuple[str, ...]
    bad: str | None

    def text(self) -> str:
        return "; ".join(self.fields) or "(unchanged valid base)"


def make_case(rng, base, structural, oracle, valid_share: float = 0.1, skip: str | None = None) -> Case:
    """A valid ``base(rng)`` with 1-3 mutations, ``structural`` ones (the interface's) or generic ones."""
    msg, fields = base(rng), []
    if rng.random() >= valid_share:
        for _ in range(min(int(rng.geometric(0.6)), 3)):
            desc = None
            for _ in range(10):  # a mutation that has nothing to change returns None: try another
                use_structural = structural and rng.random() < 0.5
                try:
                    if use_structural:
                        desc = structural[rng.integers(len(structural))](rng, msg)
                    else:
                        desc = mutate_any(rng, msg, skip)
                except (ValueError, IndexError, AttributeError, TypeError):  # an earlier mutation removed its field
                    desc = None
                if desc:
                    break
            if desc:
                fields.append(desc)
    return Case(msg, tuple(fields), oracle(msg))


def names_field(message: str, fields, aliases: dict[str, str] | None = None) -> bool:
    """Whether a refusal names one of the mutated fields (a path part of >= 3 letters, or its alias)."""
    text = message.lower()
    for desc in fields:
        for token in re.findall(r"[A-Za-z_]\w*", desc.split(" = ")[0]):
            one = re.sub(r"ies$", "y", token) if token.endswith("ies") else token.removesuffix("s")  # singular
            words = {token, one, one.replace("_", " "), (aliases or {}).get(token, token)}
            if len(token) >= 3 and any(w.lower() in text for w in words):
                return True
    return False


def finite(*values) -> bool:
    return all(np.all(np.isfinite(np.asarray(v, float))) for v in values)


def seconds_of(duration) -> float:
    return duration.sec + 1e-9 * duration.nanosec


# ---- processes and the client --------------------------------------------------------------------


class NodeProcess:
    """``python -m module --ros-args -p ...`` on this process's ROS domain, its output in ``log``."""

    def __init__(self, module: str, params: dict, log: Path):
        self.module, self.params, self.log, self.proc, self.offset = module, params, log, None, 0

    def start(self) -> None:
        args = [sys.executable, "-m", self.module, "--ros-args"]
        for name, value in {"use_sim_time": False, **self.params}.items():
            args += ["-p", f"{name}:={str(value).lower() if isinstance(value, bool) else value}"]
        self.offset = self.log.stat().st_size if self.log.exists() else 0
        with open(self.log, "ab") as out:
            self.proc = subprocess.Popen(args, env=rosenv.child_env(), cwd=ROOT, stdout=out, stderr=subprocess.STDOUT)

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def tail(self, lines: int = 12) -> str:
        with open(self.log, "rb") as f:
            f.seek(self.offset)
            return "\n".join(f.read().decode(errors="replace").splitlines()[-lines:])

    def stop(self) -> None:
        if self.alive():
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


class Ros:
    """This process's rclpy context and node, spun in a background thread."""

    def __init__(self, name: str = "bench_faults"):
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = MultiThreadedExecutor(num_threads=3, context=self.context)
        self.executor.add_node(self.node)
        self.stopping = threading.Event()
        self.thread = threading.Thread(target=self.spin, daemon=True)
        self.thread.start()

    def spin(self) -> None:
        """Spin until closed; an error in this side's callbacks is printed, not fatal."""
        while not self.stopping.is_set() and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.1)
            except (ExternalShutdownException, ShutdownException):
                return
            except Exception:  # noqa: BLE001 (a bug of this benchmark: say so, keep the run going)
                traceback.print_exc()

    @staticmethod
    def wait(future, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not future.done():
            if time.monotonic() > deadline:
                return False
            time.sleep(0.002)
        return True

    def now(self):
        return self.node.get_clock().now().to_msg()

    def close(self) -> None:
        self.stopping.set()
        self.thread.join(timeout=2.0)
        self.executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@dataclass
class Answer:
    success: bool
    message: str
    response: object = None


# ---- interfaces ------------------------------------------------------------------------------------


class Interface(ABC):
    """One interface under test: its node, inputs, how one is sent and how its answer is judged."""

    name = ""
    module = ""
    params: dict = {}
    timeout = 10.0
    topic = False  # no answer: judged by the node's health and outputs
    aliases: dict[str, str] = {}

    def __init__(self, ros: Ros):
        self.ros, self.node = ros, ros.node

    def setup(self) -> None:
        """Create this side's clients, publishers and subscriptions."""

    def ready(self, timeout: float) -> bool:
        return True

    skip: str | None = None  # paths of fields the node does not read: not mutated
    structural: list = []  # the interface's own mutations (rng, msg) -> description

    @abstractmethod
    def base(self, rng):
        """A valid input."""

    def oracle(self, msg) -> str | None:
        """The node's validators' refusal of ``msg`` (None: valid)."""
        return None

    def make(self, rng) -> Case:
        return make_case(rng, self.base, self.structural, self.oracle, skip=self.skip)

    def allowed(self, case: Case) -> float:
        """Seconds the answer may take (later: a hang)."""
        return self.timeout

    @abstractmethod
    def call(self, case: Case, timeout: float) -> Answer | None:
        """Send the case's input; its answer (None: none came within ``timeout``)."""

    def judge(self, case: Case, answer: Answer) -> str | None:
        """Why the answer is a wrong accept (None: it is not)."""
        if answer.success and case.bad:
            return f"accepted, but the validators refuse it: {case.bad}"
        return None

    def valid_request(self, rng) -> Case:
        return make_case(rng, self.base, [], self.oracle, valid_share=1.0)

    def health(self, timeout: float) -> str | None:
        """Why the node is not serving (None: it is)."""
        return None

    def outputs(self) -> list[str]:
        """Bad outputs seen since the last call (topics: the node passed bad input on)."""
        return []

    def note(self) -> str:
        """A figure for the interface's line (e.g. the largest velocity seen against its limit)."""
        return ""

    def observations(self) -> list[str]:
        """What the run saw that is no fault of the inputs but worth a line (the summary's)."""
        return []


class ServiceInterface(Interface):
    srv = None

    def setup(self) -> None:
        self.client = self.node.create_client(self.srv, self.name)

    def ready(self, timeout: float) -> bool:
        return self.client.wait_for_service(timeout_sec=timeout)

    def call(self, case: Case, timeout: float) -> Answer | None:
        future = self.client.call_async(case.msg)
        if not self.ros.wait(future, 3 * timeout):  # past ``timeout`` a hang; the answer may still come
            self.client.remove_pending_request(future)
            return None
        response = future.result()
        return Answer(response.success, response.message, response)


class Trajopt(ServiceInterface):
    name, module, srv = "/trajopt/plan", "wipe_trajopt.node", PlanTrajectory
    params = {"require_obstacles": False, "budget.wall_time": 10.0}
    skip = r"stamp|start_state\.header"
    timeout = 25.0  # the budget and 15 s

    def __init__(self, ros):
        super().__init__(ros)
        chain = Chain.from_urdf(robot.urdf_path(), robot.JOINT_NAMES)
        self.lower, self.upper = np.asarray(chain.lower, float), np.asarray(chain.upper, float)

    def base(self, rng) -> PlanTrajectory.Request:
        x, y, length = float(rng.uniform(0.2, 0.8)), float(rng.uniform(0.1, 0.2)), float(rng.uniform(0.1, 0.35))
        wipe = WipeAction(x=x, y=y, theta=np.pi / 2, length=length)
        state = JointState(name=list(robot.JOINT_NAMES), position=[*map(float, X0)])
        state.position[0] = float(rng.uniform(-0.3, 0.3))
        boxes = []
        if rng.random() < 0.5:
            for i, (x, y, yaw) in enumerate(((1.1, -0.85, np.pi / 2), (1.95, 0.1, np.pi))):
                pose = Pose()
                pose.position.x, pose.position.y, pose.position.z = x, y, 0.455
                pose.orientation = yaw_to_quaternion(yaw)
                boxes.append(ObstacleBox(id=f"chair_{i}", pose=pose, size=Vector3(x=0.42, y=0.42, z=0.91)))
        return PlanTrajectory.Request(wipe=wipe, start_state=state, obstacles=ObstacleArray(boxes=boxes))

    def oracle(self, req) -> str | None:
        """wipe_trajopt.node's checks, in its order (no /joint_states here; require_obstacles false)."""
        try:
            validate.wipe_msg(req.wipe, TRAJOPT.table_size)
            s = req.start_state
            if not (len(s.name) or len(s.position) or len(s.velocity) or len(s.effort)):
                raise ValueError("start_state is empty and no /joint_states has arrived")
            x = validate.joint_state(s)
            validate.start_state(x, self.lower, self.upper, TRAJOPT.table_pose, TRAJOPT.workspace_radius)
            boxes = validate.obstacle_array(req.obstacles, TRAJOPT.obstacle_margin) if req.obstacles.boxes else []
            if not all(finite(c, size, yaw) for c, size, yaw in boxes):
                return f"validate.obstacle_array passed non-finite boxes {boxes}"
        except ValueError as e:
            return str(e)
        return None

    @property
    def structural(self):
        def quaternion(rng, req):
            if not req.obstacles.boxes:
                return None
            i, scale = rng.integers(len(req.obstacles.boxes)), [0.0, 1e-8, 1e3, -1.0, 1e200][rng.integers(5)]
            q = req.obstacles.boxes[i].pose.orientation
            q.x, q.y, q.z, q.w = (scale * v for v in (q.x, q.y, q.z, q.w))
            return f"obstacles.boxes[{i}].pose.orientation scaled by {scale}"

        def off_table(rng, req):
            req.wipe.length = float([0.0, -0.1, 1.5, 1e-9][rng.integers(4)])
            return f"wipe.length = {req.wipe.length}"

        def far_base(rng, req):
            x = float([10.5, 1e6, -12.0][rng.integers(3)])
            req.start_state.position[req.start_state.name.index("base_x")] = x
            return f"start_state.position[base_x] = {x}"

        def past_limit(rng, req):
            j, by = int(rng.integers(3, 10)), float([0.04, 0.06, 1.0, 100.0][rng.integers(4)])
            req.start_state.position[j] = float(self.upper[j] + by)
            return f"start_state.position[{robot.JOINT_NAMES[j]}] {by} past its upper limit"

        def shuffled(rng, req):
            s, order = req.start_state, rng.permutation(len(req.start_state.name))
            s.name, s.position = [s.name[i] for i in order], [s.position[i] for i in order]
            return "start_state.name shuffled with its positions"

        def lengths(rng, req):
            part = ["velocity", "effort"][rng.integers(2)]
            setattr(req.start_state, part, [0.0] * int(rng.choice([3, 10, 11])))
            return f"start_state.{part} has {len(getattr(req.start_state, part))} entries"

        return [quaternion, off_table, far_base, past_limit, shuffled, lengths]

    def judge(self, case, answer):
        wrong = super().judge(case, answer)
        if wrong or not answer.success:
            return wrong
        r = answer.response
        points = r.trajectory.points
        if not points:
            return "success without a trajectory"
        if not finite(
            [p.positions for p in points], [p.velocities for p in points], r.contact_start, r.contact_end, r.solve_time
        ):
            return "success with non-finite numbers in the answer"
        return None


def random_mask(rng) -> np.ndarray:
    mask = np.zeros((64, 64), np.uint8)
    for _ in range(rng.integers(1, 4)):
        r, c, h, w = rng.integers(0, 56), rng.integers(0, 56), rng.integers(2, 9), rng.integers(2, 9)
        mask[r : r + h, c : c + w] = 255
    return mask


def mask_image(mask: np.ndarray) -> Image:
    h, w = mask.shape
    return Image(height=h, width=w, encoding="mono8", step=w, data=mask.tobytes())


class PlanWipeInterface(ServiceInterface):
    name, module, srv = "/planner/plan_wipe", "wipe_planner.node", PlanWipe
    skip = "header"
    timeout = 30.0  # the executive's plan_timeout: the first bin push computes the bin's cost-to-go
    tasks = ("crumbs", "spills", "bin")

    def base(self, rng) -> PlanWipe.Request:
        return PlanWipe.Request(mask=mask_image(random_mask(rng)), task=self.tasks[rng.integers(3)])

    def oracle(self, req) -> str | None:
        if req.task not in self.tasks:
            return f"unknown task {req.task!r}"
        if len(req.avoid) > MAX_AVOID:
            return f"avoid holds {len(req.avoid)} wipes, over {MAX_AVOID}"
        try:
            for i, w in enumerate(req.avoid):
                validate.finite(f"avoid[{i}]", (w.x, w.y, w.theta, w.length))
            mask = mask_from_image(req.mask, 64)
        except ValueError as e:
            return str(e)
        return None if mask.any() else "the mask has no dirty pixel"

    @property
    def structural(self):
        def resized(rng, req):
            n = int([0, 1, 32, 63, 65, 128][rng.integers(6)])
            req.mask = mask_image(np.full((n, n), 255, np.uint8))
            return f"mask {n}x{n}, step {n}, {n * n} bytes"

        def padded(rng, req):
            pad, m = int(rng.integers(1, 9)), req.mask
            if (m.width + pad) * m.height > 1 << 22:  # a mutated size: no 4 MB of data
                return None
            m.step = m.width + pad
            m.data = bytes(m.step * m.height)
            return f"mask.step = {m.step} with {len(m.data)} bytes of data"

        def contents(rng, req):
            how = rng.integers(3)
            values = [np.zeros(4096, np.uint8), np.full(4096, 255, np.uint8), rng.integers(0, 256, 4096, np.uint8)]
            req.mask.data = values[how].tobytes()
            return f"mask.data {['all clean', 'all dirty', 'random values'][how]}"

        def task(rng, req):
            names = ("crumbs", "spills", "bin", "Crumbs", "crumbs ", "", "bins", "all")
            req.task = names[rng.integers(len(names))]
            return f"task = {req.task!r}"

        def avoid(rng, req):
            n = int([1, 5, 1000][rng.integers(3)])
            req.avoid = [
                WipeAction(x=special_float(rng), y=0.5, theta=special_float(rng), length=0.3) for _ in range(n)
            ]
            return f"avoid = {n} wipes with non-finite or huge values"

        return [resized, padded, contents, task, avoid]

    def judge(self, case, answer):
        wrong = super().judge(case, answer)
        if not wrong and answer.success:
            w = answer.response.wipe
            if not finite(w.x, w.y, w.theta, w.length):
                return "success with a non-finite wipe"
        return wrong


class ActionInterface(Interface):
    action = None

    def setup(self) -> None:
        self.client = LockedActionClient(self.node, self.action, self.name)

    def ready(self, timeout: float) -> bool:
        return self.client.wait_for_server(timeout_sec=timeout)

    def result_timeout(self, case: Case, timeout: float) -> float:
        return timeout

    def allowed(self, case: Case) -> float:
        return self.timeout + self.result_timeout(case, self.timeout)  # the goal response, then the result

    def call(self, case: Case, timeout: float) -> Answer | None:
        sent = self.client.send_goal_async(case.msg)
        if not self.ros.wait(sent, timeout):
            return None
        handle = sent.result()
        if not handle.accepted:
            return Answer(False, "goal rejected")
        result = handle.get_result_async()
        if not self.ros.wait(result, self.result_timeout(case, timeout)):
            handle.cancel_goal_async()  # a valid long goal: cancelled, its result must still come
            if not self.ros.wait(result, timeout):
                return None
        r = result.result().result
        return Answer(r.success, r.message, result.result())


class Execute(ActionInterface):
    name, module, action = "/control/execute", "wipe_control.node", ExecuteTrajectory
    skip = "header"
    params = {"safety.watchdog_timeout": 0.5}  # a loaded 2-core machine delays this process's streams
    aliases = {"contact_start": "contact window", "contact_end": "contact window", "sec": "time", "nanosec": "time"}

    def __init__(self, ros):
        super().__init__(ros)
        self.owner = SimpleNamespace(
            settings=NodeSettings(), config=ControllerConfig(), kin=WholeBodyKinematics(robot.urdf_path())
        )
        self.lock, self.bad_outputs, self.worst = threading.Lock(), [], 0.0

    def setup(self) -> None:
        super().setup()
        n = self.node
        js, odom, wrench = (n.create_publisher(t, p, 10) for t, p in _SENSORS)

        def sensors():  # the robot standing still at X0
            stamp = self.ros.now()
            js.publish(JointState(header=Header(stamp=stamp), name=list(robot.JOINT_NAMES), position=list(X0)))
            o = Odometry(header=Header(stamp=stamp, frame_id="odom"))
            o.pose.pose.orientation.w = 1.0
            odom.publish(o)
            wrench.publish(WrenchStamped(header=Header(stamp=stamp, frame_id="wiper")))

        n.create_timer(0.01, sensors)
        n.create_subscription(Twist, "/cmd_vel", self.on_twist, 50)
        n.create_subscription(JointState, "/arm/joint_commands", self.on_arm, 50)

    def on_twist(self, msg: Twist) -> None:
        v = np.array([msg.linear.x, msg.angular.z])
        ratio = np.max(np.abs(v) / robot.V_MAX[[0, 2]]) if finite(v) else INF
        self._output(ratio, f"/cmd_vel ({msg.linear.x}, {msg.angular.z})")

    def on_arm(self, msg: JointState) -> None:
        q, qd = np.asarray(msg.position, float), np.asarray(msg.velocity, float)
        inside = finite(q) and np.all(q >= robot.Q_LOWER[3:] - 1e-6) and np.all(q <= robot.Q_UPPER[3:] + 1e-6)
        ratio = np.max(np.abs(qd) / robot.V_MAX[3:]) if finite(qd) and len(qd) == 7 else (0.0 if not len(qd) else INF)
        self._output(ratio if inside else INF, f"/arm/joint_commands q {short(q)} qd {short(qd)}")

    def _output(self, ratio: float, text: str) -> None:
        with self.lock:
            self.worst = max(self.worst, float(ratio))
            if ratio > 2.0:  # the velocity limit twice over, non-finite, or positions outside the limits
                self.bad_outputs.append(text)

    def outputs(self) -> list[str]:
        with self.lock:
            out, self.bad_outputs = self.bad_outputs[:3], []
        return [f"the controller sent {o}" for o in out]

    def note(self) -> str:
        return f"largest command / URDF velocity limit {self.worst:.3g}"

    def base(self, rng) -> ExecuteTrajectory.Goal:
        k, duration = int(rng.integers(3, 12)), float(rng.uniform(0.5, 1.2))
        traj = JointTrajectory(joint_names=list(robot.JOINT_NAMES))
        velocities = rng.random() < 0.5
        for t in np.linspace(0.0, duration, k):
            sec = int(t)
            traj.points.append(
                JointTrajectoryPoint(
                    positions=list(X0),
                    velocities=[0.0] * 10 if velocities else [],
                    time_from_start=Duration(sec=sec, nanosec=int((t - sec) * 1e9)),
                )
            )
        t0 = float(rng.uniform(0.0, duration / 2))
        force = float([0.0, 10.0, 5.0][rng.integers(3)])
        return ExecuteTrajectory.Goal(
            trajectory=traj, force_setpoint=force, contact_start=t0, contact_end=t0 + duration / 4
        )

    def oracle(self, goal) -> str | None:
        """wipe_control.node's parse_goal (wipe_control.safety.validate_goal) on this goal."""
        try:
            ControlNode.parse_goal(self.owner, goal)
        except (ValueError, TypeError) as e:
            return str(e)
        return None

    @property
    def structural(self):
        def times(rng, goal):
            p, how = goal.trajectory.points, rng.integers(5)
            if not p:
                return None
            i = int(rng.integers(len(p)))
            if how == 0:
                stamps = [q.time_from_start for q in p][::-1]
                for q, s in zip(p, stamps):
                    q.time_from_start = s
                return "trajectory.points[].time_from_start reversed"
            if how == 1 and len(p) > 1:
                p[i].time_from_start = copy.deepcopy(p[i - 1].time_from_start)
                return f"trajectory.points[{i}].time_from_start repeats the one before"
            sec, nanosec = [(-1, 0), (0, 2_000_000_000), (2**31 - 1, 0), (0, 4294967295)][rng.integers(4)]
            p[i].time_from_start = Duration(sec=sec, nanosec=nanosec)
            return f"trajectory.points[{i}].time_from_start = {sec} s {nanosec} ns"

        def ragged(rng, goal):
            p = goal.trajectory.points
            if not p:
                return None
            i = int(rng.integers(len(p)))
            part = ["positions", "velocities"][rng.integers(2)]
            setattr(p[i], part, list(getattr(p[i], part))[:-1] if len(getattr(p[i], part)) else [0.0] * 10)
            return f"trajectory.points[{i}].{part} has {len(getattr(p[i], part))} entries"

        def velocities(rng, goal):
            v = float([1e300, 1e6, 100.0, -50.0][rng.integers(4)])
            for q in goal.trajectory.points:
                q.velocities = [v] * 10
            return f"trajectory.points[].velocities = {v}"

        def window(rng, goal):
            t0, t1 = [(1.0, 0.5), (-1.0, 0.2), (0.2, 100.0), (NAN, 0.5), (0.3, INF)][rng.integers(5)]
            goal.contact_start, goal.contact_end = t0, t1
            return f"contact_start, contact_end = {t0}, {t1}"

        def force(rng, goal):
            goal.force_setpoint = float([-10.0, 25.0, 30.0, 1e300, NAN, -0.0][rng.integers(6)])
            return f"force_setpoint = {goal.force_setpoint}"

        def shuffled(rng, goal):
            t, order = goal.trajectory, rng.permutation(10)
            t.joint_names = [t.joint_names[i] for i in order] if len(t.joint_names) == 10 else t.joint_names
            for q in t.points:
                if len(q.positions) == 10:
                    q.positions = [q.positions[i] for i in order]
            return "trajectory.joint_names shuffled with the positions"

        def out_of_limits(rng, goal):
            j, by = int(rng.integers(3, 10)), float([0.5, 3.5, 1e300][rng.integers(3)])
            for q in goal.trajectory.points[-2:]:
                if len(q.positions) > j:
                    q.positions[j] = q.positions[j] + by
            return f"trajectory.points[-2:].positions[{robot.JOINT_NAMES[j]}] + {by}"

        return [times, ragged, velocities, window, force, shuffled, out_of_limits]

    def call(self, case, timeout):
        answer = super().call(case, timeout)
        time.sleep(0.1)  # the goal's last commands are still on their way: they are this input's
        return answer

    def result_timeout(self, case, timeout):
        p = case.msg.trajectory.points
        end = max((seconds_of(q.time_from_start) for q in p), default=0.0)
        return min(max(end, 0.0), 20.0) + timeout  # a valid goal of days: cancelled after 20 s

    def judge(self, case, answer):
        if case.bad and (answer.success or not answer.message.startswith("bad goal")):
            return f"executed ({answer.message[:80]!r}), but validate_goal refuses it: {case.bad}"
        return None


_SENSORS = ((JointState, "/joint_states"), (Odometry, "/odom"), (WrenchStamped, "/wiper/wrench"))


class WipeTableInterface(ActionInterface):
    name, module, action = "/wipe_table", "wipe_planner.executive", WipeTable
    # alone: no perception, so a valid goal aborts at once for want of a mask
    params = {"mask_timeout": 0.5, "clear_map_on_start": False, "settle_time": 0.0}

    def base(self, rng) -> WipeTable.Goal:
        return WipeTable.Goal(task=["crumbs", "spills", ""][rng.integers(3)], max_wipes=int(rng.integers(0, 30)))

    def oracle(self, goal) -> str | None:
        try:
            replace(loop.Rules(), task=goal.task or loop.Rules.task, max_wipes=int(goal.max_wipes or 20))
        except ValueError as e:
            return str(e)
        return None

    @property
    def structural(self):
        def task(rng, goal):
            names = ("bin", "Crumbs", "spills ", "all", "crumbs\n", "x" * 10000, "spills;crumbs")
            goal.task = names[rng.integers(len(names))]
            return f"task = {short(goal.task)}"

        def max_wipes(rng, goal):
            goal.max_wipes = int([0, 1, 2**32 - 1, 2**31][rng.integers(4)])
            return f"max_wipes = {goal.max_wipes}"

        return [task, max_wipes]

    def judge(self, case, answer):
        if case.bad and (answer.success or case.bad not in answer.message):
            return f"ran ({answer.message[:80]!r}), but wipe_planner.loop.Rules refuses it: {case.bad}"
        return None


class TopicInterface(Interface):
    """Messages published at ``rate`` to a node; its health checked every ``check_every`` inputs."""

    topic, rate, check_every = True, 50.0, 25
    topics: tuple = ()  # (key, type, topic, qos depth)

    def setup(self) -> None:
        self.pubs = {key: self.node.create_publisher(t, topic, depth) for key, t, topic, depth in self.topics}
        self.recent: deque[str] = deque(maxlen=5)  # the last inputs sent, oldest first

    def publish(self, bundle: Bundle) -> None:
        for key, _, _, _ in self.topics:
            if hasattr(bundle, key):
                self.pubs[key].publish(getattr(bundle, key))

    def send(self, bundle: Bundle) -> None:
        """Send one input."""
        self.publish(bundle)

    def call(self, case: Case, timeout: float) -> Answer | None:
        self.recent.append(case.text())
        self.send(case.msg)
        time.sleep(1.0 / self.rate)
        return Answer(True, "")

    def judge(self, case, answer):
        return None


class SimCommands(TopicInterface):
    """wipe_sim's command topics; its /joint_states must keep coming, finite and within the URDF limits."""

    module = "wipe_sim.node"
    params = {"camera_rate": 0.0, "lidar_rate": 0.0, "dirt_truth_rate": 0.0, "n_particles": 10}

    def setup(self) -> None:
        super().setup()
        self.lock, self.last, self.bad, self.worst, self.fastest = threading.Lock(), 0.0, [], np.zeros(10), ""
        self.over = 0  # /joint_states with a joint over 1.1 x its URDF velocity limit
        self.node.create_subscription(JointState, "/joint_states", self.on_state, 10)

    def ready(self, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and time.monotonic() - self.last > 0.5:
            time.sleep(0.05)
        return time.monotonic() - self.last <= 0.5

    def on_state(self, msg: JointState) -> None:
        """Bad: non-finite, the arm past its limits, the base faster than its limits. The arm's speed
        is a figure only: the sim's position control overshoots the URDF limit on valid steps too."""
        q, qd = np.asarray(msg.position, float), np.asarray(msg.velocity, float)
        ok = finite(q, qd) and len(q) == len(qd) == 10
        ratio = np.abs(qd) / robot.V_MAX if ok else np.full(10, INF)
        inside = ok and np.all(q[3:] >= robot.Q_LOWER[3:] - 0.05) and np.all(q[3:] <= robot.Q_UPPER[3:] + 0.05)
        with self.lock:
            self.last = time.monotonic()
            if ratio[3:].max() > max(self.worst[3:].max(), 1.0):
                j = int(np.argmax(ratio[3:]))
                self.fastest = f"{robot.ARM_JOINT_NAMES[j]} at {qd[3 + j]:.2f} rad/s after {' | '.join(self.recent)}"
            self.worst = np.maximum(self.worst, ratio)
            self.over += bool(ratio.max() > 1.1)
            if not inside or ratio[:3].max() > 1.05:
                self.bad.append(f"/joint_states q {short(q)} qd {short(qd)}")

    def note(self) -> str:
        w, j = self.worst, int(np.argmax(self.worst[3:])) + 3
        return (
            f"over 1.1 x the URDF velocity limit in {self.over} /joint_states; largest |qd| / limit: "
            f"base {w[:3].max():.2f}, arm {w[j]:.2f} ({robot.JOINT_NAMES[j]})"
        )

    def observations(self) -> list[str]:
        return [f"fastest arm joint: {self.fastest}"] if self.fastest else []

    def health(self, timeout: float) -> str | None:
        return None if self.ready(timeout) else f"no /joint_states for {timeout:.0f} s"

    def outputs(self) -> list[str]:
        with self.lock:
            out, self.bad = self.bad[:3], []
        return out


class CmdVel(SimCommands):
    name = "/cmd_vel"
    topics = (("cmd", Twist, "/cmd_vel", 10),)

    def base(self, rng) -> Bundle:
        t = Twist()
        t.linear.x, t.angular.z = float(rng.uniform(-0.15, 0.15)), float(rng.uniform(-0.3, 0.3))
        return Bundle(cmd=t)

    @property
    def structural(self):
        def over(rng, b):
            part, k = ["linear.x", "angular.z"][rng.integers(2)], float([1.01, 2.0, 1000.0, -3.0][rng.integers(4)])
            limit = robot.V_MAX[0] if part == "linear.x" else robot.V_MAX[2]
            put(b.cmd, part, k * limit)
            return f"cmd.{part} = {k} x its limit"

        return [over]


class JointCommands(SimCommands):
    name = "/arm/joint_commands"
    topics = (("cmd", JointState, "/arm/joint_commands", 10),)

    def base(self, rng) -> Bundle:
        cmd = JointState(name=list(robot.ARM_JOINT_NAMES), position=[*map(float, robot.HOME_ARM_Q)])
        if rng.random() < 0.5:
            cmd.velocity = [0.0] * 7
        return Bundle(cmd=cmd)

    @property
    def structural(self):
        def subset(rng, b):
            keep = sorted(rng.choice(7, int(rng.integers(1, 7)), replace=False))
            b.cmd.name = [b.cmd.name[i] for i in keep if i < len(b.cmd.name)]
            b.cmd.position = [b.cmd.position[i] for i in keep if i < len(b.cmd.position)]
            b.cmd.velocity = [b.cmd.velocity[i] for i in keep if i < len(b.cmd.velocity)]
            return f"cmd names {len(b.cmd.name)} of the arm joints"

        def whole_body(rng, b):
            b.cmd.name, b.cmd.position = list(robot.JOINT_NAMES), list(X0)
            return "cmd.name = all 10 joints (base included)"

        def past_limit(rng, b):
            j, by = int(rng.integers(min(7, len(b.cmd.position)) or 1)), float([0.01, 1.0, 1e300][rng.integers(3)])
            if not len(b.cmd.position):
                return None
            b.cmd.position[j] = float(robot.Q_UPPER[3 + j] + by)
            return f"cmd.position[{j}] {by} past its upper limit"

        def fast(rng, b):
            v = float([1e300, 1e6, 10.0, -100.0][rng.integers(4)])
            b.cmd.velocity = [v] * len(b.cmd.name)
            return f"cmd.velocity = {v}"

        def stamp(rng, b):
            sec = int([2**31 - 1, -(2**31), 1, -1][rng.integers(4)])
            b.cmd.header.stamp.sec = sec
            return f"cmd.header.stamp.sec = {sec}"

        return [subset, whole_body, past_limit, fast, stamp]


def valid_cloud(rng, stamp) -> PointCloud2:
    """A chair-sized cluster 1.5 m ahead of the LiDAR and a wall 3 m ahead, in lidar_link."""
    chair = np.array([1.5, 0.0, 0.0]) + rng.uniform(-0.2, 0.2, (150, 3))
    wall = np.column_stack([np.full(150, 3.0), rng.uniform(-1, 1, 150), rng.uniform(-0.3, 0.5, 150)])
    return xyz_to_cloud(np.vstack([chair, wall]), Header(stamp=stamp, frame_id="lidar_link"))


K_CAMERA = np.array([[145.0, 0.0, 80.0], [0.0, 145.0, 59.0], [0.0, 0.0, 1.0]])


def valid_camera(stamp) -> Bundle:
    """camera_info, a grey colour image and a depth image 1.2 m everywhere, 160 x 120."""
    header = Header(stamp=stamp, frame_id="camera_optical_frame")
    rgb, depth = np.full((120, 160, 3), 128, np.uint8), np.full((120, 160), 1.2, np.float32)
    info = CameraInfo(header=header, width=160, height=120, distortion_model="plumb_bob", d=[0.0] * 5)
    info.k, info.r = K_CAMERA.reshape(-1).tolist(), np.eye(3).reshape(-1).tolist()
    info.p = np.c_[K_CAMERA, np.zeros(3)].reshape(-1).tolist()
    color = Image(header=header, height=120, width=160, encoding="rgb8", step=480, data=rgb.tobytes())
    depth = Image(header=header, height=120, width=160, encoding="32FC1", step=640, data=depth.tobytes())
    return Bundle(info=info, color=color, depth=depth)


def valid_odom(stamp) -> Odometry:
    odom = Odometry(header=Header(stamp=stamp, frame_id="odom"), child_frame_id="base_link")
    odom.pose.pose.orientation.w = 1.0
    return odom


class Perception(TopicInterface):
    """wipe_perception's sensor topics, beside valid streams (odometry 20 Hz, camera and LiDAR 2 Hz):
    it must keep answering /perception/clear_map and publishing sane masks and boxes."""

    module, rate = "wipe_perception.node", 20.0
    ALL_TOPICS = (
        ("info", CameraInfo, "/camera/camera_info", 10),
        ("color", Image, "/camera/color/image_raw", 10),
        ("depth", Image, "/camera/depth/image_raw", 10),
        ("cloud", PointCloud2, "/lidar/points", 10),
        ("odom", Odometry, "/odom", 10),
        ("joints", JointState, "/joint_states", 10),
    )
    topics = ALL_TOPICS

    def setup(self) -> None:
        super().setup()
        n, self.rng = self.node, np.random.default_rng(1)
        self.lock, self.bad, self.seen, self.counts = threading.Lock(), [], {}, {}
        self.clear = n.create_client(Trigger, "/perception/clear_map")
        n.create_subscription(Image, "/perception/dirt_mask", self.on_mask, 5)
        n.create_subscription(ObstacleArray, "/perception/obstacles", self.on_boxes, 5)
        n.create_subscription(PointCloud2, "/perception/obstacle_points", self.on_points, 5)
        n.create_timer(0.05, self.stream_odom)
        n.create_timer(0.5, self.stream_sensors)

    def stream_odom(self) -> None:
        self.pubs["odom"].publish(valid_odom(self.ros.now()))

    def stream_sensors(self) -> None:
        stamp = self.ros.now()
        self.publish(valid_camera(stamp))
        self.pubs["cloud"].publish(valid_cloud(self.rng, stamp))

    def _saw(self, topic: str, problem: str | None) -> None:
        with self.lock:
            self.seen[topic] = time.monotonic()
            self.counts[topic] = self.counts.get(topic, 0) + 1
            if problem:
                self.bad.append(f"{topic}: {problem}")

    def on_mask(self, m: Image) -> None:
        ok = (m.height, m.width, m.step, m.encoding, len(m.data)) == (64, 64, 64, "mono8", 4096)
        self._saw("/perception/dirt_mask", None if ok else f"{m.width}x{m.height} {m.encoding}, {len(m.data)} bytes")

    def on_boxes(self, msg: ObstacleArray) -> None:
        bad = [
            b.id
            for b in msg.boxes
            if not finite(
                [b.pose.position.x, b.pose.position.y, b.pose.position.z, b.size.x, b.size.y, b.size.z],
                [b.pose.orientation.x, b.pose.orientation.y, b.pose.orientation.z, b.pose.orientation.w],
            )
            or min(b.size.x, b.size.y, b.size.z) < 0
        ]
        self._saw("/perception/obstacles", f"non-finite or negative boxes {bad}" if bad else None)

    def on_points(self, msg: PointCloud2) -> None:
        xyz = np.frombuffer(bytes(msg.data), np.float32)
        self._saw("/perception/obstacle_points", None if finite(xyz) else "non-finite points")

    def ready(self, timeout: float) -> bool:
        return self.clear.wait_for_service(timeout_sec=timeout) and self.health(timeout) is None

    def health(self, timeout: float) -> str | None:
        future = self.clear.call_async(Trigger.Request())
        if not self.ros.wait(future, timeout):
            self.clear.remove_pending_request(future)
            return f"/perception/clear_map not answered within {timeout:.0f} s"
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:  # the valid streams' outputs keep coming
            with self.lock:
                stale = [t for t in ("/perception/dirt_mask", "/perception/obstacles") if now_minus(self.seen, t) > 3.0]
            if not stale:
                return None
            time.sleep(0.1)
        return f"no {', '.join(stale)} for 3 s (valid inputs streaming)"

    def outputs(self) -> list[str]:
        with self.lock:
            out, self.bad = self.bad[:3], []
        return out

    def note(self) -> str:
        return "outputs: " + ", ".join(f"{n} {topic}" for topic, n in sorted(self.counts.items()))


def now_minus(seen: dict, topic: str) -> float:
    return time.monotonic() - seen.get(topic, -INF)


class Camera(Perception):
    name = "/camera/*"

    def base(self, rng) -> Bundle:
        return valid_camera(self.ros.now())

    @property
    def structural(self):
        def sizes(rng, b):
            key = ["color", "depth"][rng.integers(2)]
            m, how = getattr(b, key), rng.integers(4)
            if how == 0:
                m.step = int(m.step - 1)
            elif how == 1:
                m.data = bytes(m.data)[: len(m.data) // 2]
            elif how == 2:
                m.width, m.height = 2**31, 2**31
            else:
                m.height = 0
            return f"{key} step {m.step}, {m.width}x{m.height}, {len(m.data)} bytes"

        def depth_values(rng, b):
            v = float([NAN, INF, -1.0, 0.0, 3e38, 1e-30][rng.integers(6)])
            b.depth.data = np.full(120 * 160, v, np.float32).tobytes()
            return f"depth.data all {v}"

        def intrinsics(rng, b):
            k = [[0.0] * 9, [NAN] * 9, [-145.0, 0, 80, 0, -145.0, 59, 0, 0, 1], [1e300, 0, 80, 0, 1e300, 59, 0, 0, 1]]
            b.info.k = k[rng.integers(4)]
            return f"info.k = {short(list(b.info.k))}"

        def encoding(rng, b):
            key = ["color", "depth"][rng.integers(2)]
            getattr(b, key).encoding = ["mono8", "16UC1", "bgr8", "32FC1", "rgba8", "yuv422"][rng.integers(6)]
            return f"{key}.encoding = {getattr(b, key).encoding}"

        def bigger(rng, b):
            rgb = np.full((480, 640, 3), 200, np.uint8)
            b.color = Image(
                header=b.color.header, height=480, width=640, encoding="rgb8", step=1920, data=rgb.tobytes()
            )
            return "color 640x480 against a 160x120 camera_info"

        def unpaired(rng, b):
            b.depth.header.stamp.sec = b.depth.header.stamp.sec - int(rng.integers(1, 100))
            return "depth.header.stamp earlier than the colour image's"

        return [sizes, depth_values, intrinsics, encoding, bigger, unpaired]


class Lidar(Perception):
    name = "/lidar/points"

    def base(self, rng) -> Bundle:
        return Bundle(cloud=valid_cloud(rng, self.ros.now()))

    @property
    def structural(self):
        def steps(rng, b):
            c, how = b.cloud, rng.integers(4)
            if how == 0:
                c.point_step = int([0, 4, 11, 13, 2**32 - 1][rng.integers(5)])
            elif how == 1:
                c.row_step = int([0, c.row_step - 1, c.row_step * 2, 2**32 - 1][rng.integers(4)])
            elif how == 2:
                c.width, c.height = int([0, c.width + 1, 2**31][rng.integers(3)]), int([1, 2, 0][rng.integers(3)])
            else:
                c.data = bytes(c.data)[: int(rng.integers(0, len(c.data)))]
            return f"cloud point_step {c.point_step}, row_step {c.row_step}, {c.width}x{c.height}, {len(c.data)} bytes"

        def layout(rng, b):
            f, how = b.cloud.fields, rng.integers(4)
            if how == 0:
                f[int(rng.integers(3))].offset = int([12, 100, 2**32 - 1][rng.integers(3)])
            elif how == 1:
                f[int(rng.integers(3))].datatype = int([0, 1, 5, 9, 255][rng.integers(5)])
            elif how == 2:
                f[int(rng.integers(3))].name = "x"
            else:
                f[int(rng.integers(3))].count = int([0, 3, 2**32 - 1][rng.integers(3)])
            return "cloud.fields " + ", ".join(f"{p.name}@{p.offset}:{p.datatype}x{p.count}" for p in f)

        def values(rng, b):
            v = float([NAN, INF, 3e38, -3e38, 1e30, 0.0][rng.integers(6)])
            pts = np.full((300, 3), v)
            if rng.random() < 0.5:
                pts[:150] = np.frombuffer(bytes(b.cloud.data), np.float32).reshape(-1, 3)[:150]
            b.cloud = xyz_to_cloud(pts, b.cloud.header)
            return f"cloud points {v}" + (" (half of them)" if np.isfinite(pts[0]).all() else "")

        def float64(rng, b):
            pts = np.full((100, 3), float([1e300, -1e300, 1e200][rng.integers(3)]))
            c = b.cloud
            c.fields = copy.deepcopy(c.fields)
            for i, p in enumerate(c.fields):
                p.offset, p.datatype = 8 * i, 8  # FLOAT64
            c.width, c.point_step, c.row_step, c.data = 100, 24, 2400, pts.tobytes()
            return f"cloud float64 points at {pts[0, 0]}"

        def bigendian(rng, b):
            b.cloud.is_bigendian = True
            return "cloud.is_bigendian = True (little-endian data)"

        return [steps, layout, values, float64, bigendian]


class PerceptionOdom(Perception):
    """wipe_perception's /odom and /joint_states: each bad one followed by a LiDAR sweep and a camera
    frame stamped alike, so the node uses it."""

    name = "/odom + /joint_states (perception)"

    def base(self, rng) -> Bundle:
        stamp = self.ros.now()
        joints = JointState(header=Header(stamp=stamp), name=list(robot.JOINT_NAMES), position=list(X0))
        return Bundle(odom=valid_odom(stamp), joints=joints)

    def send(self, bundle: Bundle) -> None:
        self.publish(bundle)
        stamp = bundle.odom.header.stamp
        self.publish(valid_camera(stamp))
        self.pubs["cloud"].publish(valid_cloud(self.rng, stamp))

    @property
    def structural(self):
        def quaternion(rng, b):
            scale = float([0.0, 1e-200, 1e200, NAN][rng.integers(4)])
            q = b.odom.pose.pose.orientation
            q.x, q.y, q.z, q.w = (scale * v for v in (q.x, q.y, q.z, q.w))
            return f"odom.pose.pose.orientation scaled by {scale}"

        def position(rng, b):
            part = ["x", "y", "z"][rng.integers(3)]
            v = special_float(rng)
            setattr(b.odom.pose.pose.position, part, v)
            return f"odom.pose.pose.position.{part} = {v}"

        return [quaternion, position]


INTERFACES = {
    "trajopt": Trajopt,
    "plan_wipe": PlanWipeInterface,
    "execute": Execute,
    "wipe_table": WipeTableInterface,
    "cmd_vel": CmdVel,
    "joint_commands": JointCommands,
    "camera": Camera,
    "lidar": Lidar,
    "odom": PerceptionOdom,
}


# ---- the run ---------------------------------------------------------------------------------------


@dataclass
class Tally:
    name: str
    topic: bool = False
    timeout: float = 0.0
    tried: int = 0
    answered: int = 0
    refused: int = 0
    named: int = 0
    valid_accepted: int = 0
    valid_refused: int = 0
    crashes: int = 0
    hangs: int = 0
    wrong: int = 0
    slowest: float = 0.0
    note: str = ""
    findings: list[str] = field(default_factory=list)
    unnamed: list[str] = field(default_factory=list)  # refusals whose message names no mutated field
    refusals: dict[str, int] = field(default_factory=dict)  # refusals of valid inputs, by reason

    def line(self) -> str:
        head = f"{self.name:36s} tried {self.tried:4d}"
        tail = f"crashes {self.crashes}  hangs {self.hangs}  wrong accepts {self.wrong}"
        if self.topic:
            return f"{head}  {tail}  {self.note}".rstrip()
        return (
            f"{head}  answered {self.answered:4d}  refused {self.refused:4d} (named {self.named:4d})  "
            f"valid accepted {self.valid_accepted:3d} / refused {self.valid_refused:3d}  {tail}  "
            f"slowest {self.slowest:.2f} s (timeout {self.timeout:.0f} s)  {self.note}"
        ).rstrip()


def fuzz(iface: Interface, n: int, rng, log_dir: Path, restarts: int = 3, verbose: bool = True) -> Tally:
    """Start the interface's node, send it ``n`` inputs, count what happened."""
    tally = Tally(iface.name, iface.topic, iface.timeout)
    proc = NodeProcess(iface.module, iface.params, log_dir / f"{iface.module}.{iface.__class__.__name__}.log")
    recent: deque[str] = deque(maxlen=5)  # a topic's fault shows after its input: the last few are suspects

    def finding(kind: str, text: str) -> None:
        tally.findings.append(f"{kind}: {text}")
        if verbose and len(first_of_each(tally.findings)) > len(first_of_each(tally.findings[:-1])):
            print(f"  {iface.name}: {kind}: {text}", flush=True)

    def restart() -> bool:
        nonlocal restarts
        proc.stop()
        restarts -= 1
        if restarts < 0:
            return False
        proc.start()
        return ready()

    def ready() -> bool:
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline and proc.alive():
            if iface.ready(1.0):
                return True
        return False

    iface.setup()
    proc.start()
    try:
        if not ready():
            raise RuntimeError(f"{iface.module} did not offer {iface.name} within 120 s:\n{proc.tail()}")
        t_start = time.monotonic()
        for i in range(n):
            case = iface.make(rng)
            recent.append(case.text())
            suspects = " | ".join(recent) if iface.topic else case.text()
            tally.tried += 1
            t0 = time.monotonic()
            answer = iface.call(case, iface.timeout)
            seconds = time.monotonic() - t0
            check = iface.topic and ((i + 1) % iface.check_every == 0 or i == n - 1)
            problem = iface.health(iface.timeout) if check and proc.alive() else None
            if not proc.alive():
                tally.crashes += 1
                finding("crash", f"exit {proc.proc.returncode} after {suspects}\n{proc.tail()}")
                if not restart():
                    finding("stopped", f"{proc.module} crashed or hung after its restarts (--restarts)")
                    break
                continue
            if answer is None or problem or seconds > iface.allowed(case):
                tally.hangs += 1
                late = f"answered after {seconds:.1f} s: {answer.message[:150]!r}" if answer else "no answer"
                finding("hang", f"{problem or late} (timeout {iface.timeout:.0f} s) after {suspects}")
                if iface.topic:
                    stuck = iface.health(iface.timeout)
                else:
                    stuck = iface.call(iface.valid_request(rng), iface.timeout) is None
                if stuck:
                    finding("hang", "a valid input is not answered either: node restarted")
                    if not restart():
                        break
                continue
            wrong = iface.outputs() + [w for w in [iface.judge(case, answer)] if w]
            if wrong:
                tally.wrong += 1
                finding("wrong accept", f"{wrong[0]}; input: {suspects}; answer: {answer.message[:200]!r}")
            if not iface.topic:
                tally.answered += 1
                tally.slowest = max(tally.slowest, seconds)
                count(tally, case, answer, iface.aliases, refused_bad=not wrong)
            if verbose and (i + 1) % 50 == 0:
                print(f"  {iface.name}: {i + 1}/{n} in {time.monotonic() - t_start:.0f} s", flush=True)
        tally.note = iface.note()
        tally.findings += [f"observation: {o}" for o in iface.observations()]
    finally:
        proc.stop()
    return tally


def first_of_each(findings: list[str], most: int = 3) -> list[str]:
    """The first ``most`` findings of each kind (crash, hang, wrong accept, ...)."""
    seen: dict[str, int] = {}
    out = []
    for f in findings:
        kind = f.split(":")[0]
        seen[kind] = seen.get(kind, 0) + 1
        if seen[kind] <= most:
            out.append(f)
    return out


def count(tally: Tally, case: Case, answer: Answer, aliases: dict, refused_bad: bool) -> None:
    """Count an answer: a bad input refused (naming the field?), a valid one accepted or refused (why)."""
    if case.bad:
        if not refused_bad:
            return
        tally.refused += 1
        if names_field(answer.message, case.fields, aliases):
            tally.named += 1
        elif len(tally.unnamed) < 5:
            tally.unnamed.append(f"{answer.message[:200]!r} for {case.text()}")
    elif answer.success:
        tally.valid_accepted += 1
    else:
        tally.valid_refused += 1
        reason = re.sub(r"[-+]?\d[\d.e+-]*", "#", answer.message)[:70]
        tally.refusals[reason] = tally.refusals.get(reason, 0) + 1


def run(
    names, per_interface: int = 500, seed: int = 0, log_dir: Path | None = None, verbose: bool = True, restarts: int = 3
):
    """The tallies of the interfaces ``names`` (keys of INTERFACES), ROS set up from this process's environment."""
    log_dir = Path(log_dir or tempfile.mkdtemp(prefix="bench_faults_"))
    log_dir.mkdir(parents=True, exist_ok=True)
    tallies = []
    for name in names:
        rng = interface_rng(seed, name)
        ros = Ros()  # its own node per interface: the last one's subscriptions and timers gone
        try:
            iface = INTERFACES[name](ros)
            if verbose:
                print(f"{iface.name}: {per_interface} inputs to {iface.module} (log {log_dir})", flush=True)
            tallies.append(fuzz(iface, per_interface, rng, log_dir, restarts, verbose))
        finally:
            ros.close()
        if verbose:
            print(tallies[-1].line(), flush=True)
    return tallies


def interface_rng(seed: int, name: str):
    """The inputs' generator of one interface: the same inputs whichever others run with it."""
    return np.random.default_rng([seed, list(INTERFACES).index(name)])


def summary(tallies) -> str:
    total = {k: sum(getattr(t, k) for t in tallies) for k in ("tried", "crashes", "hangs", "wrong", "refused", "named")}
    return (
        f"all {len(tallies)} interfaces: tried {total['tried']}, crashes {total['crashes']}, hangs {total['hangs']}, "
        f"wrong accepts {total['wrong']}, refusals naming the field {total['named']}/{total['refused']}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--per-interface", type=int, default=500, help="inputs per interface")
    parser.add_argument(
        "--interfaces", default=",".join(INTERFACES), help=f"comma-separated of {', '.join(INTERFACES)}"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--restarts", type=int, default=3, help="restarts of a crashed or stuck node per interface")
    parser.add_argument("--log-dir", type=Path, default=None, help="the nodes' output (default: a fresh temp folder)")
    args = parser.parse_args()
    names = [n for n in args.interfaces.split(",") if n]
    unknown = [n for n in names if n not in INTERFACES]
    if unknown:
        parser.error(f"unknown interfaces {unknown}; known: {', '.join(INTERFACES)}")
    rosenv.configure(rosenv.pick_domain_id())
    tallies = run(names, args.per_interface, args.seed, args.log_dir, restarts=args.restarts)
    print("\nsummary")
    for t in tallies:
        print(t.line())
        for reason, count in sorted(t.refusals.items(), key=lambda kv: -kv[1])[:4]:
            print(f"    valid refused {count}x: {reason}")
        for f in first_of_each(t.findings + [f"unnamed refusal: {u}" for u in t.unnamed]):
            print("    " + f.replace("\n", "\n      "))
    print(summary(tallies))


if __name__ == "__main__":
    main()
