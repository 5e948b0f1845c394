"""Plans in a child process that a request's deadline can end: one fatrop call cannot be stopped
from within (CasADi's fatrop interface calls no iteration callback), a process can be killed.

:class:`SolveWorker` starts the process, which builds a :class:`~wipe_trajopt.planner.Planner`
once and then serves plans over a pipe. A plan not answered within its budget's wall time plus
``PlanBudget.kill_after`` is answered out of budget, the process killed and a fresh one started
(the solver's build, a few seconds, in the background).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import threading
import time
from collections.abc import Callable

from .planner import PlanBudget, Planner, PlanResult

#: Seconds between the child's checks that the process which started it still lives.
PARENT_POLL = 0.5


class WorkerError(RuntimeError):
    """The planner raised in the child process; the message is the exception's repr."""


def _watch_parent(parent: int) -> None:
    """End this process when its parent is gone (a solve would otherwise run on to its max_iter)."""
    while os.getppid() == parent:
        time.sleep(PARENT_POLL)
    os._exit(1)


def _serve(conn, make: Callable[..., Planner], args: tuple, parent: int) -> None:
    """The child: build the planner and its solver, say ready, then answer each (args, kwargs, radius)."""
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()
    planner = make(*args)
    planner.ocp()
    conn.send(("ready", None))
    while True:
        try:
            request = conn.recv()
        except EOFError:
            return
        if request is None:
            return
        plan_args, kwargs, workspace_radius = request
        planner.workspace_radius = workspace_radius
        try:
            conn.send(("result", planner.plan(*plan_args, **kwargs)))
        except Exception as e:  # the planner's fault, reported to the caller; this process serves on
            conn.send(("error", repr(e)))


class SolveWorker:
    """A planner in a child process (spawned: the parent's threads, e.g. rclpy's, are not forked).
    One plan at a time; :meth:`plan` blocks the calling thread."""

    def __init__(self, make: Callable[..., Planner], *args, ready_timeout: float = 120.0):
        """``make(*args)``: a picklable factory of the Planner (e.g. the class and its URDF path)."""
        self._make, self._args, self.ready_timeout = make, args, ready_timeout
        self._ctx = mp.get_context("spawn")
        self._lock = threading.Lock()
        self._ready = threading.Event()  # a child is up with its solver built
        self._settled = threading.Event()  # the last start has ended, ready or not (start_error)
        self._proc = self._conn = None
        self.restarts = 0
        self.start_error: str | None = None
        self._start()

    def _start(self) -> None:
        """Start the child and wait until its solver is built (or ``ready_timeout`` passes)."""
        self._settled.clear()
        try:
            self._spawn()
        finally:
            self._settled.set()

    def _spawn(self) -> None:
        parent_conn, child_conn = self._ctx.Pipe()
        proc = self._ctx.Process(
            target=_serve, args=(child_conn, self._make, self._args, os.getpid()), daemon=True, name="trajopt-solver"
        )
        proc.start()
        child_conn.close()
        if parent_conn.poll(self.ready_timeout):
            try:
                parent_conn.recv()
            except EOFError:
                self.start_error = f"the solver process exited while building (code {proc.exitcode})"
                return
            self._proc, self._conn, self.start_error = proc, parent_conn, None
            self._ready.set()
        else:
            proc.kill()
            self.start_error = f"the solver process was not ready within {self.ready_timeout:.0f} s"

    def wait_ready(self, timeout: float) -> bool:
        return self._ready.wait(timeout)

    @property
    def pid(self) -> int | None:
        return self._proc.pid if self._proc is not None else None

    def plan(self, *args, budget: PlanBudget, workspace_radius: float, **kwargs) -> PlanResult:
        """``Planner.plan(*args, budget=budget, **kwargs)`` in the child, answered by the budget's wall
        time plus ``kill_after`` at the latest (then out of budget, and the child restarted)."""
        self._settled.wait(self.ready_timeout)  # after a kill, a fresh child builds its solver
        if not self._ready.is_set() and self._settled.is_set():
            self._start()  # the last start failed: try once more
        if not self._ready.is_set():
            why = self.start_error or "the solver process is starting"
            return PlanResult(False, f"not ready: {why}; call again")
        with self._lock:
            t0 = time.perf_counter()
            self._conn.send((args, {**kwargs, "budget": budget}, workspace_radius))
            kind, deadline = "timeout", budget.wall_time + budget.kill_after
            if self._conn.poll(deadline):
                try:
                    kind, value = self._conn.recv()
                except EOFError:
                    kind, value = "died", None
                if kind == "result":
                    return value
                if kind == "error":
                    raise WorkerError(value)
            wall = time.perf_counter() - t0
            self._restart()
        if kind == "died":
            return PlanResult(False, f"internal error: the solver process died after {wall:.1f} s", solve_time=wall)
        return PlanResult(
            False,
            f"out of budget: one solver call ran {wall:.1f} s, past its {budget.wall_time} s of wall time and "
            f"{budget.kill_after} s more (budget.kill_after); its process was killed and is restarting",
            solve_time=wall,
        )

    def _restart(self) -> None:
        """Kill the child and start a fresh one in the background."""
        self._ready.clear()
        self._kill()
        self.restarts += 1
        threading.Thread(target=self._start, daemon=True, name="trajopt-solver-restart").start()

    def _kill(self) -> None:
        if self._proc is not None:
            self._proc.kill()
            self._proc.join(timeout=5.0)
            self._conn.close()
            self._proc = self._conn = None

    def close(self) -> None:
        """Ask the child to exit, then kill it if it is still there."""
        self._ready.clear()
        if self._conn is not None:
            try:
                self._conn.send(None)
            except (BrokenPipeError, OSError):
                pass
            self._proc.join(timeout=1.0)
        self._kill()
