"""Test-wide set-up: every test session gets its own ROS domain and localhost-only discovery."""

from __future__ import annotations

import os

from wipe_ros2cli import rosenv

# Respect an explicit ROS_DOMAIN_ID (CI may pin one); otherwise derive one from the pid, so two
# pytest runs on one machine do not see each other's nodes.
rosenv.configure(int(os.environ["ROS_DOMAIN_ID"]) if "ROS_DOMAIN_ID" in os.environ else rosenv.pick_domain_id())
