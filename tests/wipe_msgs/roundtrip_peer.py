"""The other process of the wipe_msgs round-trip test: for every wipe_msgs interface, it echoes
each message back, answers a service request and runs an action goal, checking what it received
against the test's sample values (samples.py) and replying with samples of its own.

Naming: /rt/msg/<Name> is echoed on /rt/msg/<Name>/echo; /rt/srv/<Name>; /rt/action/<Name>.
Prints READY when all are created.
"""

import importlib
import sys
import time
from pathlib import Path

import rclpy
from rclpy.action import ActionServer
from rclpy.node import Node

sys.path.insert(0, str(Path(__file__).parent))
from peers import spin  # noqa: E402
from samples import sample  # noqa: E402

# Sample indices both processes use: what the test sends, and what the peer answers.
REQUEST_K, RESPONSE_K, FEEDBACK_K, RESULT_K = 5, 11, 13, 17
FEEDBACK_REPEATS = 6


def interfaces(kind: str) -> list[str]:
    """The names of the wipe_msgs interfaces of one kind (msg, srv, action), from the ament index."""
    from ament_index_python.packages import get_resource

    content, _ = get_resource("rosidl_interfaces", "wipe_msgs")
    return sorted({Path(line).stem for line in content.split() if line.startswith(kind + "/")})


def load(kind: str, name: str):
    return getattr(importlib.import_module(f"wipe_msgs.{kind}"), name)


class RoundTripPeer(Node):
    def __init__(self):
        super().__init__("roundtrip_peer")
        self.keep = []
        for name in interfaces("msg"):
            cls = load("msg", name)
            echo = self.create_publisher(cls, f"/rt/msg/{name}/echo", 10)
            self.keep.append(self.create_subscription(cls, f"/rt/msg/{name}", echo.publish, 10))
        for name in interfaces("srv"):
            srv = load("srv", name)
            self.create_service(srv, f"/rt/srv/{name}", lambda req, res, srv=srv: self.answer(srv, req))
        for name in interfaces("action"):
            action = load("action", name)
            self.keep.append(ActionServer(self, action, f"/rt/action/{name}",
                                          lambda handle, action=action: self.execute(action, handle)))

    def answer(self, srv, request):
        # A response of samples only for the expected request: a mangled request gets defaults.
        return sample(srv.Response, RESPONSE_K) if request == sample(srv.Request, REQUEST_K) else srv.Response()

    def execute(self, action, handle):
        if handle.request != sample(action.Goal, REQUEST_K):
            handle.abort()
            return action.Result()
        # Feedback is a topic: send it a few times so one arrives even if it matched late.
        for _ in range(FEEDBACK_REPEATS):
            handle.publish_feedback(sample(action.Feedback, FEEDBACK_K))
            time.sleep(0.05)
        handle.succeed()
        return sample(action.Result, RESULT_K)


def main():
    rclpy.init()
    spin(RoundTripPeer())


if __name__ == "__main__":
    main()
