"""Helpers for tests that talk to a ROS node in another process: run such a node (the script's
side) and start, read and stop its process (the test's side)."""

from __future__ import annotations

import queue
import signal
import subprocess
import sys
import threading
from contextlib import contextmanager
from pathlib import Path

from wipe_ros.rosenv import child_env


def spin(node) -> None:
    """The script's main loop: print READY, spin until Ctrl-C/SIGINT, shut down cleanly."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor

    executor = MultiThreadedExecutor(num_threads=2)
    executor.add_node(node)
    print("READY", flush=True)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def fast_discovery_env() -> dict:
    """child_env() with the project's Fast DDS profile (announcements every 0.5 s, not 3 s), so a
    freshly started process finds the others in well under a second."""
    from wipe_ros.rosenv import DISCOVERY_PROFILE

    return child_env(FASTRTPS_DEFAULT_PROFILES_FILE=str(DISCOVERY_PROFILE))


@contextmanager
def node_process(script: Path):
    """Run ``script`` in the test run's own ROS domain (fast discovery) until it printed READY; yield
    (process, queue of the lines it prints after that); stop it with SIGINT at the end."""
    proc = subprocess.Popen([sys.executable, str(script)], env=fast_discovery_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: queue.Queue[str] = queue.Queue()
    threading.Thread(target=lambda: [lines.put(line.strip()) for line in proc.stdout], daemon=True).start()
    try:
        assert lines.get(timeout=60) == "READY"
        yield proc, lines
    finally:
        interrupt(proc)


def interrupt(proc: subprocess.Popen, timeout: float = 10.0) -> None:
    """Stop a node's process as Ctrl-C would (SIGINT); kill it if it is not gone after ``timeout`` s."""
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
