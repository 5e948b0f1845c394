"""Process supervision for the node graph: start each node as its own process, wait until it is
ready (its topics, services or actions appear in the ROS graph), watch it, and stop them all.

There is no `ros2 launch` on PyPI; this is the plain-Python replacement the bringup uses.
"""

from __future__ import annotations

import ctypes
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from wipe_ros import rosenv

REPO = Path(__file__).resolve().parent.parent
PARAMS_DIR = REPO / "bringup" / "params"


@dataclass
class NodeSpec:
    """One node process: `python -m <module> --ros-args --params-file <params> -p k:=v ...`."""

    name: str
    module: str
    # What must be visible in the graph before the node counts as ready:
    # ("topic", "/clock") means a publisher on /clock, ("service", ...), ("action", ...), ("port", "8765")
    # a TCP server on localhost:8765.
    ready: list[tuple[str, str]] = field(default_factory=list)
    params_file: Path | None = None
    overrides: dict[str, object] = field(default_factory=dict)
    nice: int = 0
    """Niceness added to the process (>= 0 needs no privileges): nodes off the real-time path
    yield the CPU to the simulator and the controller on a machine with few cores."""
    first: bool = False
    """Started alone, and ready, before the others start (the live view: up within a second or
    two, not after the seven processes' imports shared two cores)."""

    def command(self) -> list[str]:
        cmd = [sys.executable, "-m", self.module, "--ros-args"]
        if self.params_file is not None and self.params_file.exists():
            cmd += ["--params-file", str(self.params_file)]
        for key, value in self.overrides.items():
            cmd += ["-p", f"{key}:={param_literal(value)}"]
        return cmd


def param_literal(value: object) -> str:
    """A value as ``-p name:=<literal>`` takes it (YAML): booleans lower case, lists in brackets,
    the empty string quoted (rcl refuses a bare ``name:=``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(param_literal(v) for v in value) + "]"
    return str(value) if value != "" else "''"


class GraphProbe:
    """A hidden rclpy node that answers "does some node offer this topic/service/action yet?".

    Servers are looked up node by node: the graph's plain service list also names services that
    only have clients (an executive waiting for a planner would make the planner look ready)."""

    def __init__(self, node):
        self.node = node

    def _nodes(self):
        return self.node.get_node_names_and_namespaces()

    def present(self, kind: str, name: str) -> bool:
        if kind == "port":
            with socket.socket() as s:
                s.settimeout(0.2)
                return s.connect_ex(("127.0.0.1", int(name))) == 0
        if kind == "topic":
            return self.node.count_publishers(name) > 0
        if kind == "service":
            return any(
                n == name
                for node, ns in self._nodes()
                for n, _ in self.node.get_service_names_and_types_by_node(node, ns)
            )
        if kind == "action":
            from rclpy.action import get_action_server_names_and_types_by_node

            return any(
                n == name
                for node, ns in self._nodes()
                for n, _ in get_action_server_names_and_types_by_node(self.node, node, ns)
            )
        raise ValueError(f"unknown readiness kind {kind!r}")


class NodeDied(RuntimeError):
    pass


PF_EXITING = 0x4  # <linux/sched.h>: the task is in do_exit()


def exiting(pid: int) -> bool:
    """Whether process ``pid`` has begun to exit (Linux: its main thread's PF_EXITING flag, or a
    zombie): a killed process frees its memory before it can be reaped, ~0.1 s per GB."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:  # gone, or no /proc: poll() decides
        return False
    return fields[0] in ("Z", "X") or bool(int(fields[6]) & PF_EXITING)  # state, flags (fields 3, 9)


PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
# Looked up before any fork: loading a library in the forked child of a threaded process can deadlock.
_prctl = ctypes.CDLL(None, use_errno=True).prctl if sys.platform.startswith("linux") else None


def _child_setup(nice: int, parent: int) -> None:
    """In the child before exec: lower its priority by ``nice``, and have the kernel SIGTERM it when
    the thread that started it (in process ``parent``) ends, even by SIGKILL (Linux; elsewhere: nice only)."""
    if nice:
        os.nice(nice)
    if _prctl is None:
        return
    _prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    if os.getppid() != parent:  # the parent died before the prctl: nobody would send the signal
        os.kill(os.getpid(), signal.SIGTERM)


class Supervisor:
    """Starts NodeSpecs, logs each to `<log_dir>/<name>.log`, stops them all at once. The nodes
    get SIGTERM from the kernel when the thread that called start_all ends, also by a SIGKILL of this
    process (Linux): call it from the main thread."""

    def __init__(self, specs: list[NodeSpec], log_dir: Path, probe: GraphProbe, env: dict | None = None):
        self.specs = specs
        self.log_dir = Path(log_dir)
        self.probe = probe
        self.env = env if env is not None else rosenv.child_env()
        self.procs: dict[str, subprocess.Popen] = {}
        self._logs: dict[str, object] = {}
        self._started: dict[str, float] = {}

    def start_all(self, timeout: float = 60.0, spin=None) -> None:
        """Start every node at once (each tolerates its inputs arriving late), then wait until all
        are ready; `spin(t)` lets the probe's node see the graph."""
        self.log_dir.mkdir(parents=True, exist_ok=True)
        first = [s for s in self.specs if s.first]
        if first:
            self._start(first)
            self._wait_ready(first, timeout, spin)
        self._start([s for s in self.specs if not s.first])
        self._wait_ready([s for s in self.specs if not s.first], timeout, spin)

    def _start(self, specs: list[NodeSpec]) -> None:
        for spec in specs:
            log_path = self.log_dir / f"{spec.name}.log"
            print(f"[bringup] starting {spec.name}: python -m {spec.module} (log: {log_path})", flush=True)
            log = open(log_path, "w")
            self._logs[spec.name] = log
            self._started[spec.name] = time.monotonic()
            self.procs[spec.name] = subprocess.Popen(
                spec.command(),
                cwd=REPO,
                env=self.env,
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
                preexec_fn=lambda n=spec.nice, parent=os.getpid(): _child_setup(n, parent),
            )

    def _wait_ready(self, specs: list[NodeSpec], timeout: float, spin) -> None:
        t0 = time.monotonic()
        waiting = list(specs)
        while waiting:
            self.check_alive()
            for spec in [s for s in waiting if all(self.probe.present(k, n) for k, n in s.ready)]:
                print(f"[bringup] {spec.name} ready after {time.monotonic() - t0:.1f} s", flush=True)
                waiting.remove(spec)
            if waiting and time.monotonic() - t0 > timeout:
                missing = [f"{s.name}: {k} {n}" for s in waiting for k, n in s.ready if not self.probe.present(k, n)]
                raise TimeoutError(
                    f"not ready after {timeout:.0f} s (missing {'; '.join(missing)}); see the logs in {self.log_dir}"
                )
            if spin is not None:
                spin(0.05)
            else:
                time.sleep(0.05)

    def cpu_shares(self) -> dict[str, float]:
        """Each running node's CPU time (user + system, all threads, with the processes it started,
        e.g. trajopt's solver) since it started, as a share of one core over the wall time since
        then, from /proc/<pid>/stat (Linux); exited nodes left out."""
        tick = os.sysconf("SC_CLK_TCK")
        groups: dict[int, float] = {}  # each node leads its own process group (start_new_session)
        for stat in Path("/proc").glob("[0-9]*/stat"):
            try:
                fields = stat.read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            pgrp = int(fields[2])  # field 5
            groups[pgrp] = groups.get(pgrp, 0.0) + (int(fields[11]) + int(fields[12])) / tick  # utime, stime
        used = {}
        for name, proc in self.procs.items():
            if proc.poll() is None and proc.pid in groups:
                used[name] = groups[proc.pid] / max(time.monotonic() - self._started[name], 1e-9)
        return used

    def check_alive(self) -> None:
        for name, proc in self.procs.items():
            code = proc.poll()
            if code is not None:
                raise NodeDied(f"{name} exited with code {code}; last lines of its log:\n{self.tail(name)}")
            if exiting(proc.pid):
                raise NodeDied(f"{name} is exiting (killed?); last lines of its log:\n{self.tail(name)}")

    def dead(self, name: str) -> bool:
        """Whether node ``name`` has exited or is exiting (see :func:`exiting`)."""
        proc = self.procs[name]
        return proc.poll() is not None or exiting(proc.pid)

    def tail(self, name: str, lines: int = 15) -> str:
        path = self.log_dir / f"{name}.log"
        try:
            return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return "(no log)"

    def stop_all(self, grace: float = 5.0, keep: tuple[str, ...] = ()) -> dict[str, int | None]:
        """SIGINT every node but ``keep`` at once (the controller stops the robot without waiting for the
        others to exit), then SIGTERM, then SIGKILL those still running; returns exit codes."""
        names = list(reversed([n for n in self.procs if n not in keep]))
        for sig, wait in ((signal.SIGINT, grace), (signal.SIGTERM, 2.0), (signal.SIGKILL, 2.0)):
            running = [n for n in names if self.procs[n].poll() is None]
            for name in running:
                try:
                    os.killpg(self.procs[name].pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + wait
            for name in running:
                try:
                    self.procs[name].wait(timeout=max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass
        codes: dict[str, int | None] = {}
        for name in names:
            codes[name] = self.procs[name].poll()
            self._logs[name].close()
            del self.procs[name]
        return codes
