"""HandOffExecutor: still a multi-threaded executor (a blocked callback does not stop the others).
EventsWithWorkers: its workers' thread is gone once it is shut down."""

from __future__ import annotations

import threading
import time

import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.callback_groups import ReentrantCallbackGroup  # noqa: E402
from std_msgs.msg import Int32  # noqa: E402

from wipe_ros.executors import EventsWithWorkers, HandOffExecutor, worker_node  # noqa: E402


def test_callbacks_run_while_another_one_blocks_and_none_is_lost():
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("hand_off", context=context)
    group = ReentrantCallbackGroup()
    release, ticks, received = threading.Event(), [], []
    blocker = node.create_timer(0.01, lambda: (blocker.cancel(), release.wait(5.0)), callback_group=group)
    node.create_timer(0.01, lambda: ticks.append(time.monotonic()), callback_group=group)
    node.create_subscription(Int32, "/hand_off", lambda m: received.append(m.data), 100, callback_group=group)
    pub = node.create_publisher(Int32, "/hand_off", 100)
    executor = HandOffExecutor(num_threads=3, context=context)
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        time.sleep(0.5)  # the blocker holds one worker from its first tick on
        for k in range(50):
            pub.publish(Int32(data=k))
            time.sleep(0.005)
        time.sleep(0.5)
        assert not release.is_set() and len(ticks) > 20  # the other timer kept ticking
        assert sorted(received) == list(range(50))  # every message, once
    finally:
        release.set()
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)


def test_events_with_workers_shutdown_joins_the_workers_thread():
    # A daemon thread still in rclpy's wait when the interpreter exits aborts the process (exit -6).
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("with_workers", context=context)
    node.worker_nodes = (worker_node(node, "work"),)
    served = threading.Event()
    node.worker_nodes[0].create_timer(0.01, served.set)
    executor = EventsWithWorkers(num_threads=2, context=context)
    executor.add_node(node)
    try:
        for _ in range(20):
            executor.spin_once(timeout_sec=0.05)
        assert served.wait(2.0)  # the workers' thread spins the worker node
    finally:
        assert executor.shutdown(timeout_sec=2.0)
        node.worker_nodes[0].destroy_node()
        node.destroy_node()
        rclpy.shutdown(context=context)
    assert not [t for t in threading.enumerate() if t.name == "workers"]
