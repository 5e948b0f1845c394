"""An rclpy ActionClient that is safe to call from one thread while an executor spins in another.

rclpy's ActionClient (Jazzy) sends a goal, cancel or result request and only then records the
future that the response completes. With a multi-threaded executor spinning, the response can be
taken and processed in between; the client then logs "Ignoring unexpected goal response. There
may be more than one action server ..." and the caller's future never completes (seen in the
demo under load: the controller executed the goal, the executive gave up on it). One lock held
while a request is sent and recorded, and while a response is processed, closes that gap.
"""

from __future__ import annotations

import threading

from rclpy.action import ActionClient


class LockedActionClient(ActionClient):
    """ActionClient whose requests and response handling are serialized by one lock."""

    def __init__(self, *args, **kwargs):
        self._request_lock = threading.RLock()
        super().__init__(*args, **kwargs)

    def send_goal_async(self, *args, **kwargs):
        with self._request_lock:
            return super().send_goal_async(*args, **kwargs)

    def _cancel_goal_async(self, goal_handle):
        with self._request_lock:
            return super()._cancel_goal_async(goal_handle)

    def _get_result_async(self, goal_handle):
        with self._request_lock:
            return super()._get_result_async(goal_handle)

    async def execute(self, taken_data):
        # The base method awaits only a feedback callback, run in place: the lock is held across it,
        # so a feedback callback that sends a request from another thread would wait for it.
        with self._request_lock:
            return await super().execute(taken_data)
