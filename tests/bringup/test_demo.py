"""The demo's command line: a bad ROS_DOMAIN_ID is one line on stderr and exit code 2."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from bringup.supervisor import REPO


@pytest.mark.parametrize("domain", ["150", "abc", "-1"])
def test_a_bad_domain_id_is_one_line_and_exit_code_2(domain, tmp_path):
    env = {**os.environ, "ROS_DOMAIN_ID": domain}
    run = subprocess.run(
        [sys.executable, "-m", "bringup.demo", "--task", "crumbs", "--out", str(tmp_path)],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert run.returncode == 2, run.stderr
    (line,) = run.stderr.splitlines()
    assert line.startswith("[demo] ROS_DOMAIN_ID must be") and "0..101" in line and domain in line
