"""Clean shutdown for the project's nodes: Python's own SIGINT/SIGTERM handlers set an event and
the node's spin loop stops within ``period`` seconds.

rclpy's default handlers shut the context down from inside the signal handler; under load that
now and then left a node spinning after SIGTERM (seen for wipe_perception and wipe_sim in tests),
and the bringup would have to SIGKILL it. Usage in a node's main():

    stop = shutdown.init(args)          # instead of rclpy.init(args=args)
    ... build the node and an executor ...
    shutdown.spin(executor, stop)       # instead of executor.spin() / rclpy.spin(node)

or, for a node with nothing special around it, ``shutdown.run_node(MyNode, args)``.
"""

from __future__ import annotations

import signal
import threading


def init(args=None) -> threading.Event:
    """rclpy.init without rclpy's signal handlers; returns the event SIGINT/SIGTERM set."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    return stop


def spin(executor, stop: threading.Event, period: float = 0.2) -> None:
    """Spin ``executor`` until ``stop`` is set or the context shuts down."""
    import rclpy

    while not stop.is_set() and rclpy.ok():
        executor.spin_once(timeout_sec=period)


def run_node(make_node, args=None, make_executor=None, bad_parameters: str | None = None) -> None:
    """init, build the node, spin it on ``make_executor()`` (default: ``executors.single_threaded``)
    until a signal, tear down. ``bad_parameters``: a logger name; a ValueError while building the
    node (a bad parameter) is then logged there as fatal, without a traceback, and the process
    exits with 2."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    from wipe_ros.executors import EventsWithWorkers, single_threaded

    stop = init(args)
    node = executor = None
    try:
        node = make_node()
        executor = (make_executor or single_threaded)()
        executor.add_node(node)
        spin(executor, stop)
    except ExternalShutdownException:
        pass
    except ValueError as e:
        if node is not None or bad_parameters is None:
            raise
        rclpy.logging.get_logger(bad_parameters).fatal(f"bad parameter: {e}")
        raise SystemExit(2) from None
    finally:
        if isinstance(executor, EventsWithWorkers):
            if node is not None and hasattr(node, "end_goals"):
                node.end_goals()  # a worker blocked on a goal would keep the process from exiting
            executor.shutdown()  # its workers' thread first: they spin the node's worker_nodes
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
