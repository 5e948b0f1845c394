"""A small ROS node for the ``ros2`` command's tests: a topic of each kind, a subscriber, a service,
an action server with feedback, and parameters.

Run as a script: prints ``READY`` once everything is created, then one JSON line per /cli_test/cmd
message it receives, so the test can check what ``ros2 topic pub`` delivered.
"""

import json
import sys
import time
from pathlib import Path

import rclpy
from geometry_msgs.msg import Twist
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.node import Node
from sensor_msgs.msg import Image
from std_msgs.msg import String

from wipe_msgs.action import WipeTable
from wipe_msgs.srv import PlanWipe

sys.path.insert(0, str(Path(__file__).parents[1] / "wipe_msgs"))
from peers import spin  # noqa: E402

MASK_SIZE = 64
# The published mask's dirty pixels: rows 10..19 of columns 0..31 (320 pixels).
DIRTY_ROWS, DIRTY_COLS = range(10, 20), range(32)


class CliTestNode(Node):
    def __init__(self):
        super().__init__("cli_test_node")
        self.declare_parameter("gain", 0.5, ParameterDescriptor(description="a double to get and set"))
        self.declare_parameter("label", "wiper", ParameterDescriptor(description="a string"))
        self.declare_parameter("limits", [1, 2, 3], ParameterDescriptor(description="an integer array"))
        self.chatter = self.create_publisher(String, "/cli_test/chatter", 10)
        self.mask_pub = self.create_publisher(Image, "/cli_test/mask", 10)
        self.count = 0
        self.create_timer(0.05, self.publish_chatter)  # 20 Hz, for `topic hz`
        self.create_timer(0.2, self.publish_mask)
        self.create_subscription(Twist, "/cli_test/cmd", self.on_cmd, 10)
        self.create_service(PlanWipe, "/cli_test/plan_wipe", self.plan_wipe)
        ActionServer(
            self,
            WipeTable,
            "/cli_test/wipe_table",
            self.wipe_table,
            goal_callback=self.accept_goal,
            cancel_callback=lambda _: CancelResponse.ACCEPT,
        )

    def publish_chatter(self):
        self.count += 1
        self.chatter.publish(String(data=f"hello {self.count}"))

    def publish_mask(self):
        data = bytearray(MASK_SIZE * MASK_SIZE)
        for r in DIRTY_ROWS:
            data[r * MASK_SIZE + DIRTY_COLS.start : r * MASK_SIZE + DIRTY_COLS.stop] = b"\xff" * len(DIRTY_COLS)
        msg = Image(height=MASK_SIZE, width=MASK_SIZE, encoding="mono8", step=MASK_SIZE, data=bytes(data))
        msg.header.frame_id = "table"
        self.mask_pub.publish(msg)

    def on_cmd(self, msg: Twist):
        print(json.dumps({"linear_x": msg.linear.x, "angular_z": msg.angular.z}), flush=True)

    def plan_wipe(self, request, response):
        mask = request.mask
        if (mask.width, mask.height, mask.encoding) != (MASK_SIZE, MASK_SIZE, "mono8") or len(
            mask.data
        ) != MASK_SIZE * MASK_SIZE:
            response.success = False
            response.message = (
                f"mask must be {MASK_SIZE}x{MASK_SIZE} mono8, got {mask.width}x{mask.height} {mask.encoding!r}"
            )
            return response
        if request.task not in ("crumbs", "spills"):
            response.success = False
            response.message = f"unknown task {request.task!r}"
            return response
        # An answer that depends on the request: x is the dirty fraction, y the task's length.
        response.success = True
        response.message = f"planned for {request.task}"
        response.wipe.x = sum(1 for v in mask.data if v) / len(mask.data)
        response.wipe.y = float(len(request.task))
        response.wipe.theta = 0.5
        response.wipe.length = 0.3
        return response

    def accept_goal(self, goal):
        return GoalResponse.ACCEPT if goal.task in ("crumbs", "spills") else GoalResponse.REJECT

    def wipe_table(self, handle):
        n = handle.request.max_wipes
        for i in range(1, n + 1):
            if handle.is_cancel_requested:
                handle.canceled()
                return WipeTable.Result(success=False, message="canceled", wipes_used=i - 1)
            feedback = WipeTable.Feedback(wipe_index=i, dirt_remaining=max(0, 100 - 10 * i), stage="execute")
            feedback.last_wipe.theta = 0.1 * i
            handle.publish_feedback(feedback)
            time.sleep(0.05)
        handle.succeed()
        return WipeTable.Result(
            success=True, message=f"wiped for {handle.request.task}", wipes_used=n, final_metric=0.25
        )


def main():
    rclpy.init()
    spin(CliTestNode())
    return 0


if __name__ == "__main__":
    sys.exit(main())
