"""Rollout bookkeeping (termination, held metrics, off-table flags) and the evaluation's outputs."""

from __future__ import annotations

import json
import math

import numpy as np

from wipe_planner import evaluate
from wipe_planner.evaluate import batched, rollout, score

N = 20


def blob(centre, std, n=1000, seed=0) -> np.ndarray:
    return np.clip(np.random.default_rng(seed).normal(centre, std, (n, 2)), 0.01, 0.99)


def constant(wipe):
    return lambda masks: np.tile(np.asarray(wipe, float), (len(masks), 1))


def test_a_wipe_that_touches_nothing_never_terminates_and_changes_nothing():
    scenes = np.stack([blob((0.3, 0.6), 0.05, seed=s) for s in range(3)])
    r = rollout(constant((0.99, 0.01, 0.0, 0.0)), "crumbs", scenes, record=2)
    assert np.all(r.wipes == N + 1) and not r.off_table.any()
    assert np.allclose(r.metric, r.metric[:, :1]) and r.metric.shape == (3, N + 1)
    assert np.all(r.masks == r.masks[:, :1]) and r.masks[:, 0].any()
    assert np.allclose(r.actions, (0.99, 0.01, 0.0, 0.0)) and score(r) == 2 * N


def test_termination_is_counted_once_and_the_metric_is_held():
    gathered = blob((0.5, 0.5), 0.03)  # e(s) ~ 0.002 m^2 < 0.02: terminates after the first wipe
    spread = blob((0.2, 0.2), 0.05)
    r = rollout(constant((0.99, 0.01, 0.0, 0.0)), "crumbs", np.stack([gathered, spread]), record=1)
    assert list(r.wipes) == [1, N + 1]
    assert np.allclose(r.metric[0], r.metric[0, 0]) and r.metric[0, 0] < 0.02
    assert np.isfinite(r.actions[0, 0]).all() and np.isnan(r.actions[0, 1:]).all()  # no wipes after the end
    assert score(r) == (1 + 2 * N) / 2


def test_pushing_dirt_over_the_edge_is_flagged():
    near_edge = blob((0.5, 0.85), 0.03)
    r = rollout(constant((0.5, 0.7, math.pi / 2, 0.3)), "spills", near_edge[None])
    assert r.off_table[0] and score(r) == 2 * N


def test_the_spills_metric_is_dirty_pixels_and_a_good_wipe_cleans():
    spill = blob((0.5, 0.5), 0.02)
    r = rollout(constant((0.5, 0.3, math.pi / 2, 0.5)), "spills", spill[None])
    assert r.metric[0, 0] > 50 and r.metric[0, -1] < 0.2 * r.metric[0, 0]


def test_batched_resets_each_method_and_feeds_it_its_own_table():
    class Recorder:
        def __init__(self, k):
            self.k, self.seen, self.resets = k, [], 0

        def reset(self):
            self.resets += 1

        def act(self, mask):
            self.seen.append(mask.shape)
            return (0.99, 0.01, 0.0, self.k * 0.0)

    methods = [Recorder(k) for k in range(3)]
    act = batched(methods)
    masks = np.zeros((3, 1, 64, 64), np.uint8)
    assert act(masks).shape == (3, 4)
    assert all(m.resets == 1 and m.seen == [(64, 64)] for m in methods)


def test_evaluate_writes_every_figure_and_its_data(tmp_path, monkeypatch):
    monkeypatch.setattr(
        evaluate,
        "method_act_batch",
        lambda method, task, num, policy_dir, selection: constant(
            (0.5, 0.1, math.pi / 2, 0.8) if method == "RL" else (0.99, 0.01, 0.0, 0.0)
        ),
    )
    data = evaluate.evaluate(
        4,
        tmp_path,
        seed=1,
        tasks=("spills",),
        methods=("RL", "CenterBaseline"),
        record=2,
        families=("mixture", "ring"),
        progress=False,
    )
    for name in ("fig7_spills.png", "fig8_spills.png", "wipes.png", "eval.json"):
        assert (tmp_path / name).stat().st_size > 1000, name
    saved = json.loads((tmp_path / "eval.json").read_text())
    assert saved["fig7_and_wipes"] == json.loads(json.dumps(data["fig7_and_wipes"]))
    s = saved["fig7_and_wipes"]["spills"]["mixture"]["CenterBaseline"]
    assert s["median_wipes"] == N + 1 and s["off_table_fraction"] == 0 and len(s["metric_mean"]) == N + 1
    assert sum(s["wipes_histogram"]) == 4
    fig8 = saved["fig8"]["spills"]
    assert fig8["masks_shape"] == [2, N + 1, 64, 64] and len(fig8["masks_packbits_base64"]) == 2 * (N + 1)
    assert fig8["family"] == "ring" and saved["held_out_families"] == ["ring", "clusters", "sparse"]
    table = (tmp_path / "table.md").read_text().splitlines()
    assert table[0] == "| task / family | RL | CenterBaseline |" and len(table) == 4
    assert table[3].startswith("| spills / ring (held-out) | ") and "21, 0.0%, 0" in table[3]


def test_running_only_gives_the_policy_the_running_tables_alone():
    gathered, spread = blob((0.5, 0.5), 0.03), blob((0.2, 0.2), 0.05)
    sizes = []

    def act(masks):
        sizes.append(len(masks))
        return np.tile([0.99, 0.01, 0.0, 0.0], (len(masks), 1))

    r = rollout(act, "crumbs", np.stack([gathered, spread]), running_only=True)
    assert list(r.wipes) == [1, N + 1] and sizes == [2] + [1] * (N - 1)
