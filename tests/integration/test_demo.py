"""The whole graph end to end, in real processes: the bringup starts all six nodes and the
executive runs one wipe of the spills task in the PyBullet world (perceive -> RL -> trajectory
optimization -> admittance control), then the demo writes its report and stops every node.
Slow (about two minutes): the one test of the full loop."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from wipe_ros import rosenv


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_one_wipe_through_the_whole_graph(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "bringup.demo",
            "--task",
            "spills",
            "--max-wipes",
            "1",
            "--seed",
            "0",
            "--out",
            str(out),
            "--timeout",
            "400",
        ],
        env=rosenv.child_env(),
        capture_output=True,
        text=True,
        timeout=580,
    )
    log = proc.stdout + proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert "spills" in summary, log[-4000:]
    m = summary["spills"]
    # The wipe was perceived, planned by the policy and optimized; the stages of the loop ran.
    assert m["history"] and m["history"][0]["perceived_dirty_px"] > 100, m
    assert m["history"][0]["true_dirty_px"] > 100, m
    assert len(m["wipes"]) == 1 and 0.0 <= m["wipes"][0][0] <= 1.0 and 0.0 <= m["wipes"][0][1] <= 1.0
    for stage in ("observe", "plan", "optimize", "execute"):
        assert f" {stage} " in log, log[-4000:]
    # Executed (the table is then not clean after one wipe), or stopped by the controller's own
    # safety (force or tracking limit): never a planning, perception or plumbing failure.
    # The executive reports a wipe the controller stopped as "(1 failed along the way, the last:
    # controller: ...)"; such a wipe may end before the pad touched the dirt.
    stopped_by_controller = m["message"].startswith("controller:") or "the last: controller:" in m["message"]
    assert (m["wipes_used"] == 1 and "not clean after 1 wipes" in m["message"]) or stopped_by_controller, m["message"]
    assert "failed along the way" not in m["message"] or stopped_by_controller, m["message"]
    if m["wipes_used"] == 1 and not stopped_by_controller:
        assert m["history"][-1]["true_dirty_px"] < m["history"][0]["true_dirty_px"], m["history"]
    assert (out / "spills" / "masks.png").exists() and (out / "report.md").exists()
    # The demo's verdict from the simulator's truth: one wipe does not clean this table.
    assert "[demo] spills: table NOT cleaned: true dirty cells" in log, log[-4000:]
    assert m["truth"]["before"]["dirty_cells"] > 100 and not m["truth"]["cleaned"], m["truth"]
    stopped = [line for line in log.splitlines() if line.startswith("[demo] stopped:")]
    assert stopped and "-9" not in stopped[0] and "None" not in stopped[0], stopped  # SIGINT sufficed
