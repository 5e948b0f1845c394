"""Test-wide set-up: every test session gets its own ROS domain and localhost-only discovery."""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
from pathlib import Path

import pytest

from wipe_ros import rosenv

# With --import-mode=importlib (see pyproject.toml) a test folder is not put on sys.path; its helper
# modules (tests/wipe_control/wipe_plans.py, ...) are imported by their plain names, so add them.
for folder in sorted(Path(__file__).parent.iterdir()):
    if folder.is_dir() and not folder.name.startswith((".", "_")):
        sys.path.append(str(folder))

# Respect an explicit ROS_DOMAIN_ID (CI may pin one); otherwise derive one from the pid, so two
# pytest runs on one machine do not see each other's nodes.
rosenv.configure(int(os.environ["ROS_DOMAIN_ID"]) if "ROS_DOMAIN_ID" in os.environ else rosenv.pick_domain_id())

_ROS_WORDS = ("rclpy", "subprocess", "Popen", "start_node", "client_node")
_ros_modules: dict[Path, bool] = {}
#: Pure tests of more than ~1.5 s each (a solver, a PyBullet episode, a policy's rollouts), by node id
#: prefix: ``pytest -m "not ros and not slow"`` is the quick subset.
SLOW = (
    "tests/wipe_control/test_pybullet_wipe.py",
    "tests/wipe_trajopt/test_planner.py",
    "tests/wipe_planner/test_shipped.py",
    "tests/wipe_planner/test_policy.py::test_saved_policy_acts_as_the_trained_agent",
    "tests/wipe_planner/test_policy.py::test_training_run_writes_logs_checkpoints_and_is_reproducible",
    "tests/wipe_planner/test_sac.py::test_update_learns_to_wipe_where_the_blob_is",
    "tests/wipe_planner/test_bin_push.py::test_a_pile_in_front_of_the_opening_goes_over_the_edge",
    "tests/wipe_sim/test_model_check.py::test_identification_recovers_alpha_and_lambda[emd",
    "tests/bringup/test_report.py::test_report_writes_the_model_check_per_wipe",
)


def pytest_collection_modifyitems(config, items):
    """Mark ``ros`` every test whose module uses rclpy or starts processes (``pytest -m "not ros"``:
    the pure tests alone), and ``slow`` those of :data:`SLOW`."""
    for item in items:
        if item.nodeid.startswith(SLOW):
            item.add_marker(pytest.mark.slow)
        path = Path(item.path)
        if path not in _ros_modules:
            text = path.read_text()
            _ros_modules[path] = path.parent.name in ("integration", "wipe_ros2cli") or any(
                w in text for w in _ROS_WORDS
            )
        if _ros_modules[path]:
            item.add_marker(pytest.mark.ros)


@pytest.fixture(scope="session")
def start_node():
    """``start_node(module, merge_output=False, **params)``: the node ``python -m module`` as a process
    with the tests' ROS domain and localhost-only discovery, ``use_sim_time`` off unless given; text pipes (stderr into
    stdout with ``merge_output``). The caller stops it; any still running at the session's end are killed."""
    from bringup.supervisor import param_literal
    from wipe_ros.rosenv import child_env

    started: list[subprocess.Popen] = []

    def start(module: str, merge_output: bool = False, **params) -> subprocess.Popen:
        args = [sys.executable, "-m", module, "--ros-args"]
        for name, value in {"use_sim_time": False, **params}.items():
            args += ["-p", f"{name}:={param_literal(value)}"]
        err = subprocess.STDOUT if merge_output else subprocess.PIPE
        started.append(subprocess.Popen(args, env=child_env(), stdout=subprocess.PIPE, stderr=err, text=True))
        return started[-1]

    yield start
    for proc in started:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


@pytest.fixture(scope="session")
def client_node():
    """``with client_node(name) as (node, executor)``: a node in its own rclpy context, spun by a
    single-threaded executor; destroyed, with its context, on leaving."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    @contextlib.contextmanager
    def make(name: str):
        ctx = rclpy.Context()
        rclpy.init(context=ctx)
        node = rclpy.create_node(name, context=ctx)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        try:
            yield node, executor
        finally:
            executor.shutdown()
            node.destroy_node()
            rclpy.shutdown(context=ctx)

    return make
