"""Executors: one multi-threaded executor that does not spin while a worker picks up a callback,
the single-threaded nodes' executor (:func:`single_threaded`), and both in one process
(:class:`EventsWithWorkers`) for a node whose services or actions block.

rclpy's MultiThreadedExecutor (Jazzy) submits a ready callback to its thread pool and waits for
work again at once; until a worker has started that callback, the wait returns it again, so the
spinning thread loops, holding the GIL the worker needs (ros2/rclpy#1452, fixed upstream after
Jazzy's wheels). Every /clock message of a node on sim time starts such a loop.
"""

from __future__ import annotations

import threading
import time

from rclpy.executors import MultiThreadedExecutor


class _HandOff:
    """The executor's thread pool, whose ``submit`` returns once a worker has taken the callback."""

    def __init__(self, pool):
        self._pool = pool

    def submit(self, handler):
        taken = threading.Event()

        def run():
            taken.set()
            return handler()

        future = self._pool.submit(run)
        taken.wait()  # blocks without the GIL until a worker starts
        while not (handler.executing() or handler.done() or future.done()):
            time.sleep(0)  # the few bytecodes between the worker's set() and the handler's start
        return future

    def __getattr__(self, name):
        return getattr(self._pool, name)


class HandOffExecutor(MultiThreadedExecutor):
    """MultiThreadedExecutor that waits, after handing a callback to a worker, until the worker has
    started it before it waits for more work."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._executor = _HandOff(self._executor)


def single_threaded(context=None):
    """rclpy's EventsExecutor (experimental, C++, in Jazzy's wheels): one thread, callbacks run as
    their events arrive. The stock SingleThreadedExecutor rebuilds its wait set in Python for every
    message: a node taking 120 Hz /clock and ~95 Hz JointState spent 10.7 % of a core there, 3.0 %
    on this one."""
    from rclpy.experimental import EventsExecutor

    return EventsExecutor(context=context)


def worker_node(node, purpose: str):
    """A hidden node beside ``node`` (same context) for callbacks that block, spun by
    :class:`EventsWithWorkers`' pool. It takes no command-line arguments, so no use_sim_time and no
    /clock subscription of its own: ``node``'s clock is the time to use."""
    from rclpy.node import Node

    return Node(
        f"_{node.get_name()}_{purpose}",
        context=node.context,
        use_global_arguments=False,
        start_parameter_services=False,
        enable_rosout=False,
    )


class EventsWithWorkers:
    """``node`` on the EventsExecutor (the spinning thread): its subscriptions, timers and /clock
    at the C++ executor's cost; the nodes in ``node.worker_nodes`` (services and actions whose
    callbacks block or wait) on a HandOffExecutor with ``num_threads``, in a thread of its own.
    On the HandOffExecutor alone, /clock at 120 Hz and /joint_states cost the idle trajopt 17 % of a
    core (benchmarks/bench_idle.py)."""

    def __init__(self, num_threads: int, context=None):
        self._events = single_threaded(context)
        self._workers = HandOffExecutor(num_threads=num_threads, context=context)
        self._thread = threading.Thread(target=self._spin_workers, name="workers", daemon=True)

    def add_node(self, node) -> None:
        self._events.add_node(node)
        for worker in node.worker_nodes:
            self._workers.add_node(worker)
        if not self._thread.is_alive():
            self._thread.start()

    def spin_once(self, timeout_sec: float | None = None) -> None:
        self._events.spin_once(timeout_sec=timeout_sec)

    def _spin_workers(self) -> None:
        from rclpy.executors import ExternalShutdownException, ShutdownException

        try:
            self._workers.spin()
        except (ExternalShutdownException, ShutdownException):
            pass

    def shutdown(self, timeout_sec: float | None = 1.0) -> bool:
        """Stop the workers' pool (waits at most ``timeout_sec`` for running callbacks), join its
        spinning thread, stop the events. A daemon thread still inside rclpy's wait at interpreter
        exit aborts the process (std::terminate when it retakes the GIL), so it is joined here."""
        done = self._workers.shutdown(timeout_sec=timeout_sec)
        if self._thread.is_alive():
            self._thread.join(timeout=timeout_sec)
        self._events.shutdown()
        return done and not self._thread.is_alive()
