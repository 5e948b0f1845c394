"""The trajopt node under a small solver budget: a plan past it is refused, a request meanwhile is
answered busy, and the node then plans."""

from __future__ import annotations

import time

import pytest
from trajopt_client import GOOD, running, start_state

#: 9.6 m from the table, inside the workspace: without a budget 12 solver calls (~600 iterations, ~8 s).
FAR = start_state(base=(-9.0, 0.0, 0.0))


@pytest.fixture(scope="module")
def trajopt(start_node, client_node):
    with running(start_node, client_node, require_obstacles=False, **{"budget.iterations": 100}) as t:
        yield t


def test_a_plan_past_its_budget_is_refused_a_request_meanwhile_is_answered_busy_then_the_node_plans(trajopt):
    t0 = time.monotonic()
    long = trajopt.call_async(wipe=GOOD, start_state=FAR)
    trajopt.spin(0.5)  # the node has started planning it
    second = trajopt.call_async(wipe=GOOD, start_state=start_state())
    trajopt.executor.spin_until_future_complete(second, timeout_sec=10.0)
    assert second.done() and not long.done(), "the second request waited for the first"
    assert not second.result().success and second.result().message.startswith("busy"), second.result().message
    trajopt.executor.spin_until_future_complete(long, timeout_sec=60.0)
    assert long.done(), "no answer to the request past its budget"
    resp = long.result()
    assert not resp.success and "out of budget" in resp.message and "over its 100" in resp.message, resp.message
    assert time.monotonic() - t0 < 30.0
    resp = trajopt.call(wipe=GOOD, start_state=start_state())
    assert resp.success, resp.message
