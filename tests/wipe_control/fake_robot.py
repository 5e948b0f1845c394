"""A kinematic robot for wipe_control's node tests, run as its own process (like a real robot).

The arm is wherever /arm/joint_commands last put it, the base integrates /cmd_vel with the unicycle
of eq. (6), and the wrench is a K_TABLE spring under the pad at the table top. It publishes
/joint_states, /odom and /wiper/wrench at RATE.

The test drives it through stdin, one command per line, each answered by one JSON line on stdout:
    reset <10 floats>   put the robot at that state, forget the twists heard so far
    wrench on|off       publish /wiper/wrench or go silent on it
    twists              {"n": heard, "max_v": largest linear.x, "last": [v, w]} of /cmd_vel
    quit
It used to live in the test process, whose executor shares a GIL and a large heap with pytest: in
the full suite its streams stalled for 0.5 s now and then, which the node rightly reported.
"""

from __future__ import annotations

import json
import sys
import threading

import numpy as np
import rclpy
from geometry_msgs.msg import Twist, WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState
from wipe_plans import Z_TOP

from wipe_control.safety import ARM_JOINTS, STATE_JOINTS
from wipe_control.tracking import WholeBodyKinematics
from wipe_sim import robot

K_TABLE = 3000.0  # N/m
RATE = 100.0  # Hz


class FakeRobot(Node):
    def __init__(self, x0: np.ndarray):
        super().__init__("fake_robot")
        self.kin, self.x = WholeBodyKinematics(robot.urdf_path()), x0.copy()
        self.lock = threading.Lock()
        self.twist = (0.0, 0.0)
        self.n_twists, self.max_v = 0, 0.0
        self.send_wrench = True
        self.js = self.create_publisher(JointState, "/joint_states", 10)
        self.odom = self.create_publisher(Odometry, "/odom", 10)
        self.wrench = self.create_publisher(WrenchStamped, "/wiper/wrench", 10)
        self.create_subscription(Twist, "/cmd_vel", self.on_twist, 10)
        self.create_subscription(JointState, "/arm/joint_commands", self.on_arm, 10)
        self.create_timer(1.0 / RATE, self.tick)

    def on_twist(self, msg: Twist) -> None:
        with self.lock:
            self.twist = (msg.linear.x, msg.angular.z)
            self.n_twists += 1
            self.max_v = max(self.max_v, msg.linear.x)

    def on_arm(self, msg: JointState) -> None:
        if list(msg.name) != list(ARM_JOINTS) or len(msg.position) != 7:
            self.get_logger().error(f"bad arm command: {list(msg.name)}")
            return
        with self.lock:
            self.x[3:] = msg.position

    def command(self, line: str) -> dict:
        word, *rest = line.split()
        with self.lock:
            if word == "reset":
                self.x, self.twist, self.n_twists, self.max_v = np.array(rest, float), (0.0, 0.0), 0, 0.0
                self.send_wrench = True
            elif word == "wrench":
                self.send_wrench = rest == ["on"]
            elif word != "twists":
                return {"error": f"unknown command {word!r}"}
            return {"n": self.n_twists, "max_v": self.max_v, "last": list(self.twist)}

    def tick(self) -> None:
        with self.lock:
            v, w = self.twist
            psi = self.x[2]
            self.x[:3] += np.array([v * np.cos(psi), v * np.sin(psi), w]) / RATE  # eq. (6)
            x, send_wrench = self.x.copy(), self.send_wrench
        stamp = self.get_clock().now().to_msg()
        js = JointState(name=list(STATE_JOINTS), position=[float(v) for v in x])
        js.header.stamp = stamp
        self.js.publish(js)
        odom = Odometry()
        odom.header.stamp, odom.header.frame_id, odom.child_frame_id = stamp, "odom", "base_link"
        odom.pose.pose.position.x, odom.pose.pose.position.y = float(x[0]), float(x[1])
        odom.pose.pose.orientation.z, odom.pose.pose.orientation.w = float(np.sin(x[2] / 2)), float(np.cos(x[2] / 2))
        self.odom.publish(odom)
        if send_wrench:
            p_e, _ = self.kin.pose(x)
            wrench = WrenchStamped()
            wrench.header.stamp, wrench.header.frame_id = stamp, "wiper"
            wrench.wrench.force.z = K_TABLE * max(0.0, Z_TOP - p_e[2])
            self.wrench.publish(wrench)


def serve_stdin(fake: FakeRobot, executor: SingleThreadedExecutor) -> None:
    for line in sys.stdin:
        if not line.strip():
            continue
        if line.strip() == "quit":
            break
        print(json.dumps(fake.command(line)), flush=True)
    executor.shutdown(timeout_sec=0.0)


def main() -> None:
    rclpy.init()
    fake = FakeRobot(np.array(sys.argv[1:], float))
    executor = SingleThreadedExecutor()
    executor.add_node(fake)
    threading.Thread(target=serve_stdin, args=(fake, executor), daemon=True).start()
    print(json.dumps({"ready": True}), flush=True)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        fake.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
