"""Test-wide set-up: every test session gets its own ROS domain and localhost-only discovery."""

from __future__ import annotations

import os
import sys
from pathlib import Path

from wipe_ros2cli import rosenv

# With --import-mode=importlib (see pyproject.toml) a test folder is not put on sys.path; its helper
# modules (tests/wipe_control/wipe_plans.py, ...) are imported by their plain names, so add them.
for folder in sorted(Path(__file__).parent.iterdir()):
    if folder.is_dir() and not folder.name.startswith((".", "_")):
        sys.path.append(str(folder))

# Respect an explicit ROS_DOMAIN_ID (CI may pin one); otherwise derive one from the pid, so two
# pytest runs on one machine do not see each other's nodes.
rosenv.configure(int(os.environ["ROS_DOMAIN_ID"]) if "ROS_DOMAIN_ID" in os.environ else rosenv.pick_domain_id())

_ROS_WORDS = ("rclpy", "subprocess", "Popen")
_ros_modules: dict[Path, bool] = {}


def pytest_collection_modifyitems(config, items):
    """Mark ``ros`` every test whose module uses rclpy or starts processes (``pytest -m "not ros"``:
    the pure tests alone)."""
    import pytest

    for item in items:
        path = Path(item.path)
        if path not in _ros_modules:
            text = path.read_text()
            _ros_modules[path] = path.parent.name in ("integration", "wipe_ros2cli") or any(
                w in text for w in _ROS_WORDS
            )
        if _ros_modules[path]:
            item.add_marker(pytest.mark.ros)
