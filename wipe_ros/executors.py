"""Executors: one multi-threaded executor that does not spin while a worker picks up a callback,
and the single-threaded nodes' executor (:func:`single_threaded`).

rclpy's MultiThreadedExecutor (Jazzy) submits a ready callback to its thread pool and waits for
work again at once; until a worker has started that callback, the wait returns it again, so the
spinning thread loops, holding the GIL the worker needs (ros2/rclpy#1452, fixed upstream after
Jazzy's wheels). Every /clock message of a node on sim time starts such a loop.
"""

from __future__ import annotations

import time

from rclpy.executors import MultiThreadedExecutor


class _HandOff:
    """The executor's thread pool, whose ``submit`` returns once a worker has taken the callback."""

    def __init__(self, pool):
        self._pool = pool

    def submit(self, handler):
        future = self._pool.submit(handler)
        while not (handler.executing() or handler.done() or future.done()):
            time.sleep(1e-4)
        return future

    def __getattr__(self, name):
        return getattr(self._pool, name)


class HandOffExecutor(MultiThreadedExecutor):
    """MultiThreadedExecutor that waits, after handing a callback to a worker, until the worker has
    started it before it waits for more work."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._executor = _HandOff(self._executor)


def single_threaded():
    """rclpy's EventsExecutor (experimental, C++, in Jazzy's wheels): one thread, callbacks run as
    their events arrive. The stock SingleThreadedExecutor rebuilds its wait set in Python for every
    message: a node taking 120 Hz /clock and ~95 Hz JointState spent 10.7 % of a core there, 3.0 %
    on this one."""
    from rclpy.experimental import EventsExecutor

    return EventsExecutor()
