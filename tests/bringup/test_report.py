"""The demo report's model check (bringup.report): computed offline from the logged masks and
executed wipes, drawn per wipe, written into metrics.json and report.md. Synthetic data: masks that
eq. (1) itself moved, no graph."""

from __future__ import annotations

import json

import matplotlib.pyplot as plt
import numpy as np

from bringup import report
from wipe_sim import model_check as mc
from wipe_sim.env import observe
from wipe_sim.sde import SDEParams


def _goal(task: str):
    """Snapshots (label, perceived, true) of 4 observations, an execute record after observations
    0, 1 and 3 (observation 2 followed a refused wipe; the wipe after the last one has no outcome)."""
    rng = np.random.default_rng(0)
    params = SDEParams.for_task(task)
    pts = np.clip(rng.normal((0.45, 0.5), 0.06, (300, 2)), 0.01, 0.99)
    masks = [observe(pts[None], np.zeros((1, 300), bool), params)[0]]
    wipes = [(0.3, 0.5, 0.0, 0.3), (0.62, 0.3, np.pi / 2, 0.3)]
    for w in wipes:
        masks.append(mc.rollouts(masks[-1], w, params, 1, rng)[0, 0])
    masks.append(masks[-1])  # observed again after a refused wipe
    snapshots = [(f"after wipe {i}", m, m) for i, m in enumerate(masks)]
    executed = [[0, *wipes[0]], [1, *wipes[1]], [3, 0.2, 0.2, 0.0, 0.3]]
    return snapshots, executed


def test_report_writes_the_model_check_per_wipe(tmp_path):
    snapshots, executed = _goal("spills")
    metrics = {"task": "spills", "wipes": [e[1:] for e in executed], "executed_wipes": executed, "history": []}
    report.write_task(tmp_path / "spills", metrics, snapshots, None)
    assert (tmp_path / "spills" / "prediction.png").stat().st_size > 10_000
    saved = json.loads((tmp_path / "spills" / "metrics.json").read_text())
    check = saved["model_check"]
    assert [w["wipe"] for w in check["per_wipe"]] == [1, 2]
    first = check["per_wipe"][0]
    assert first["identified"]["alpha"] == 0.01 and first["identified"]["lam"] == 2.0  # nothing seen yet
    assert check["per_wipe"][1]["identified"]["fitted_on"] == 1
    assert set(first["errors"]) == set(mc.PREDICTORS)
    # the truth is the perceived mask here, and eq. (1) with the paper's spills parameters made it
    for e in first["errors"].values():
        assert e["emd_true"] == e["emd_perceived"]
    assert first["errors"]["sde_default"]["emd_perceived"] < first["errors"]["nothing_moves"]["emd_perceived"]
    summary = {
        "spills": {
            **metrics,
            "success": True,
            "wipes_used": 2,
            "final_metric": 0.0,
            "final_perceived_dirty_px": 0,
            "wall_time_s": 1.0,
            "message": "ok",
        }
    }
    report.write_index(tmp_path, summary)
    text = (tmp_path / "report.md").read_text()
    assert "| sde_identified |" in text and "spills/prediction.png" in text


def test_report_without_executed_wipes_has_no_model_check(tmp_path):
    snapshots, _ = _goal("crumbs")
    metrics = {"task": "crumbs", "wipes": [], "history": []}
    report.write_task(tmp_path / "crumbs", metrics, snapshots, None)
    assert "model_check" not in json.loads((tmp_path / "crumbs" / "metrics.json").read_text())
    assert not (tmp_path / "crumbs" / "prediction.png").exists()
    assert report.model_check_lines("crumbs", None) == []


def test_the_masks_figure_outlines_the_pads_reach_when_part_is_out_of_reach(tmp_path):
    snapshots, _ = _goal("crumbs")
    metrics = {"task": "crumbs", "wipes": [], "history": []}
    report.write_task(tmp_path / "all", metrics, snapshots, None)
    reach = np.full((64, 64), 255, np.uint8)
    reach[40:, 40:] = 0
    report.write_task(tmp_path / "part", dict(metrics), snapshots, None, reach=reach)
    plain, outlined = (plt.imread(tmp_path / d / "masks.png") for d in ("all", "part"))

    def red(img):  # tab:red is (0.84, 0.15, 0.16)
        return np.count_nonzero((img[..., 0] > 0.7) & (img[..., 1] < 0.4) & (img[..., 2] < 0.4))

    assert red(outlined) > red(plain) + 100
