"""Process environment for ROS: the venv as ament prefix, localhost-only discovery, a domain id.

Every script, test and the bringup call :func:`configure` (or :func:`child_env` for subprocesses)
so that parallel runs on one machine never see each other and Fast DDS never multicasts on the
network unless the user asked for it.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

# Fast DDS participant defaults of this project: announce every 0.5 s instead of 3 s, so a fresh
# process (a `ros2` command, a node) discovers the running ones in well under a second. Timing only;
# the wire protocol is unchanged (see the file).
DISCOVERY_PROFILE = Path(__file__).with_name("fastdds_discovery.xml")


def ament_prefix() -> str:
    """The prefix holding the ament index of this environment (the virtual environment)."""
    return sys.prefix


def configure(domain_id: int | None = None, environ: os._Environ | dict | None = None) -> dict:
    """Set the ROS variables in ``environ`` (default ``os.environ``) and return it.

    Localhost-only discovery unless ``ROS_AUTOMATIC_DISCOVERY_RANGE`` is already set, the
    project's Fast DDS profile unless ``FASTRTPS_DEFAULT_PROFILES_FILE`` is set; the given
    ``domain_id`` (0..101) overrides ``ROS_DOMAIN_ID``.
    """
    env = os.environ if environ is None else environ
    prefixes = [p for p in env.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if ament_prefix() not in prefixes:
        env["AMENT_PREFIX_PATH"] = os.pathsep.join([ament_prefix(), *prefixes])
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(DISCOVERY_PROFILE))
    if domain_id is not None:
        if not 0 <= int(domain_id) <= 101:
            raise ValueError(f"ROS_DOMAIN_ID must be in 0..101, got {domain_id}")
        env["ROS_DOMAIN_ID"] = str(int(domain_id))
    return env


def child_env(domain_id: int | None = None, **extra: str) -> dict:
    """A copy of this process's environment, configured for ROS, for a subprocess."""
    env = configure(domain_id, dict(os.environ))
    env["PYTHONUNBUFFERED"] = "1"
    env.update(extra)
    return env


def pick_domain_id(seed: int | None = None) -> int:
    """A domain id in 1..100 derived from ``seed`` (default: this process id)."""
    return (os.getpid() if seed is None else seed) % 100 + 1
