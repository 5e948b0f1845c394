"""The solver's child process: a plan comes back, a planner's exception is reported and the child
serves on, a plan past its budget is answered out of budget by its deadline and the child is
replaced, and the child ends with its parent."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from wipe_trajopt.planner import PlanBudget, PlanResult
from wipe_trajopt.worker import SolveWorker, WorkerError


class SleepyPlanner:
    """Stands in for Planner: ``plan(seconds)`` sleeps that long (a solver call that runs on)."""

    def __init__(self, name: str):
        self.name, self.workspace_radius = name, 0.0

    def ocp(self) -> None:
        pass

    def plan(self, seconds: float, budget: PlanBudget | None = None) -> PlanResult:
        if seconds < 0:
            raise ValueError(f"{self.name}: negative time")
        time.sleep(seconds)
        return PlanResult(True, f"{self.name} slept {seconds} s, radius {self.workspace_radius}", solve_time=seconds)


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.fixture
def worker():
    w = SolveWorker(SleepyPlanner, "sleepy", ready_timeout=30.0)
    yield w
    w.close()


BUDGET = PlanBudget(wall_time=0.5, kill_after=0.5)


def test_a_plan_comes_back_and_a_planner_error_is_reported_then_it_serves_on(worker):
    result = worker.plan(0.0, budget=BUDGET, workspace_radius=2.5)
    assert result.success and result.message == "sleepy slept 0.0 s, radius 2.5"
    with pytest.raises(WorkerError, match="negative time"):
        worker.plan(-1.0, budget=BUDGET, workspace_radius=2.5)
    assert worker.plan(0.1, budget=BUDGET, workspace_radius=1.0).success and worker.restarts == 0


def test_a_plan_past_its_budget_is_answered_by_its_deadline_and_the_child_replaced(worker):
    old = worker.pid
    t0 = time.monotonic()
    result = worker.plan(30.0, budget=BUDGET, workspace_radius=1.0)
    took = time.monotonic() - t0
    assert not result.success and result.message.startswith("out of budget: one solver call ran"), result.message
    assert "budget.kill_after" in result.message
    assert 1.0 <= took < 3.0, took  # wall_time + kill_after, then the kill
    assert not _alive(old) and worker.restarts == 1
    assert worker.wait_ready(30.0) and worker.pid != old
    assert worker.plan(0.0, budget=BUDGET, workspace_radius=1.0).success


PARENT = """
import sys, time
sys.path.insert(0, sys.argv[1])
from test_worker import SleepyPlanner
from wipe_trajopt.worker import SolveWorker
w = SolveWorker(SleepyPlanner, "orphan")
print("child", w.pid, flush=True)
time.sleep(60)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_the_child_ends_when_its_parent_is_killed():
    parent = subprocess.Popen(
        [sys.executable, "-c", PARENT, str(Path(__file__).parent)], stdout=subprocess.PIPE, text=True
    )
    try:
        child = int(next(line for line in parent.stdout if line.startswith("child ")).split()[1])
        assert _alive(child)
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(timeout=10)
        deadline = time.monotonic() + 5.0
        while _alive(child) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(child), "the solver process outlived its node"
    finally:
        parent.kill()
        parent.stdout.close()
