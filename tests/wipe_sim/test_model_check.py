"""The model check of wipe_sim.model_check: the EMD's properties, the naive predictors, the online
identification of (α, λ) on data eq. (1) generated, the saturation model's plain limit, and the
evaluation of one goal's log."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import pytest

from wipe_sim import model_check as mc
from wipe_sim.env import observe
from wipe_sim.sde import SDEParams


def _mask(cells) -> np.ndarray:
    m = np.zeros((64, 64), np.uint8)
    for r, c in cells:
        m[r, c] = 255
    return m


def _blob_mask(seed=0, centre=(0.5, 0.5), std=0.06, n=300) -> np.ndarray:
    pts = np.clip(np.random.default_rng(seed).normal(centre, std, (n, 2)), 0.01, 0.99)
    return observe(pts[None], np.zeros((1, n), bool), SDEParams())[0]


def test_emd_zero_for_equal_masks_and_empty_pairs():
    m = _blob_mask()
    assert mc.mask_emd(m, m) == pytest.approx(0.0, abs=1e-9)
    assert mc.mask_emd(m / 255.0, m) == pytest.approx(0.0, abs=1e-9)  # soft and uint8 alike
    assert mc.mask_emd(np.zeros((64, 64)), np.zeros((64, 64), np.uint8)) == 0.0


def test_emd_grows_with_a_shift_and_is_symmetric():
    m = _blob_mask(std=0.04)
    d = [mc.mask_emd(m, np.roll(m, s, axis=1)) for s in (2, 6, 12, 24)]
    assert all(a < b for a, b in zip(d, d[1:])), d
    # a whole-mass shift by s pixels costs about s cells' width (1/64 m each) per pixel
    assert d[2] == pytest.approx(12 / 64, rel=0.15)
    a, b = _blob_mask(1, (0.3, 0.4)), _blob_mask(2, (0.6, 0.7), n=150)
    assert mc.mask_emd(a, b) == pytest.approx(mc.mask_emd(b, a), rel=1e-6)
    assert mc.mask_emd(a, b) > 0


def test_emd_prices_missing_mass_and_stays_fast():
    a = _mask([(10, 10), (10, 11)])
    half = mc.emd_penalty((1.0, 1.0), 16)
    assert mc.mask_emd(a, _mask([(10, 10)])) == pytest.approx(0.5 * half)  # one of two pixels gone
    assert mc.mask_emd(a, np.zeros((64, 64))) == pytest.approx(half)
    # not normalized (pixel-metres): each missing pixel costs the penalty, a shift its distance
    assert mc.mask_emd(a, _mask([(10, 10)]), normalize=False) == pytest.approx(half)
    assert mc.mask_emd(a, np.zeros((64, 64)), normalize=False) == pytest.approx(2 * half)
    big = _blob_mask(5, std=0.04)
    work = mc.mask_emd(big, np.roll(big, 12, axis=1), normalize=False)
    assert work == pytest.approx(np.count_nonzero(big) * 12 / 64, rel=0.15)
    e = mc.errors(big / 255.0, np.roll(big, 12, axis=1))
    assert e["work"] == pytest.approx(work) and e["emd"] == pytest.approx(work / np.count_nonzero(big))
    m1, m2 = _blob_mask(3, (0.3, 0.3), 0.15, 600), _blob_mask(4, (0.6, 0.6), 0.15, 600)
    mc.mask_emd(m1, m2)
    t0 = time.process_time()  # CPU time: the wall clock of a shared machine measures its load
    for _ in range(5):
        mc.mask_emd(m1, m2)
    assert (time.process_time() - t0) / 5 < 0.05  # < 50 ms a pair (about 15 ms here)
    with pytest.raises(ValueError):
        mc.mask_emd(np.zeros((32, 32)), np.zeros((32, 32)))


def test_iou_of_soft_and_binary_masks():
    a = _mask([(1, 1), (1, 2)])
    assert mc.mask_iou(a, a) == 1.0
    assert mc.mask_iou(np.zeros((64, 64)), np.zeros((64, 64))) == 1.0
    soft = a / 255.0 * 0.4  # below the 1/2 threshold: clean
    assert mc.mask_iou(soft, a) == 0.0
    assert mc.mask_iou(_mask([(1, 1)]), a) == 0.5


def test_swept_area_cleaned_clears_the_wiper_rectangle():
    full = np.full((64, 64), 255, np.uint8)
    wipe = (0.2, 0.5, 0.0, 0.4)  # along +x from x = 0.2 to 0.6 at y = 0.5
    pred = mc.predict_swept_clean(full, wipe)
    cx = (np.arange(64) + 0.5) / 64
    X, Y = np.meshgrid(cx, cx)
    inside = (X >= 0.2 - 0.025) & (X <= 0.6 + 0.025) & (np.abs(Y - 0.5) <= 0.15)
    assert np.all(pred[inside] == 0) and np.all(pred[~inside] == 1)
    assert np.count_nonzero(inside) == pytest.approx((0.45 * 0.30) * 64 * 64, rel=0.1)
    # rotated a quarter turn: the rectangle along +y
    turned = mc.predict_swept_clean(full, (0.5, 0.2, np.pi / 2, 0.4))
    assert np.array_equal(turned == 0, (pred == 0).T)
    assert np.array_equal(mc.predict_nothing_moves(full), np.ones((64, 64)))


def test_sde_prediction_moves_the_swept_dirt_and_conserves_what_it_misses():
    m = _blob_mask(centre=(0.3, 0.5), std=0.03)
    pred = mc.predict_sde(m, (0.15, 0.5, 0.0, 0.5), SDEParams.crumbs(), samples=8)
    assert pred.shape == (64, 64) and 0.0 <= pred.min() and pred.max() <= 1.0
    cols = np.nonzero(pred.sum(0) > 0.5)[0]
    assert cols.min() / 64 > 0.55  # the blob was pushed to the wipe's end (x ~ 0.65)
    untouched = mc.predict_sde(m, (0.15, 0.9, 0.0, 0.5), SDEParams.crumbs(), samples=4)
    assert np.array_equal(untouched, m / 255.0)  # a wipe that misses the dirt moves nothing


def _sde_steps(params: SDEParams, n: int, seed: int = 0) -> list[mc.Step]:
    """Wipes through random blobs, each after-mask one draw of eq. (1) with ``params``."""
    rng = np.random.default_rng(seed)
    steps = []
    for _ in range(n):
        centre = rng.uniform(0.3, 0.7, 2)
        before = _blob_mask(int(rng.integers(1 << 30)), tuple(centre), 0.05, 250)
        theta = rng.uniform(0, 2 * np.pi)
        start = np.clip(centre - 0.2 * np.array([np.cos(theta), np.sin(theta)]), 0.05, 0.95)
        wipe = (*start, theta, 0.4)
        after = mc.rollouts(before, wipe, params, 1, rng)[0, 0]
        steps.append(mc.Step(before, wipe, after))
    return steps


@pytest.mark.parametrize("criterion", mc.CRITERIA)
def test_identification_recovers_alpha_and_lambda(criterion):
    check = mc.CheckParams(criterion=criterion)
    truth = SDEParams(alpha=0.05, lam=1.0)
    steps = _sde_steps(truth, 10)
    found, score = mc.identify(steps, SDEParams.crumbs(), check)
    assert 0.02 <= found.alpha <= 0.1, found  # the true values' grid neighbours
    assert 0.5 <= found.lam <= 2.0, found
    # the paper's parameters explain the same data worse
    assert score > mc._score(steps, [SDEParams.crumbs()] * len(steps), check)
    # and crumbs data without absorption give λ = 0 back
    found0, _ = mc.identify(_sde_steps(SDEParams(alpha=0.02, lam=0.0), 8, seed=1), SDEParams.spills(), check)
    assert found0.lam <= 0.25 and 0.01 <= found0.alpha <= 0.05, found0


def test_check_params_refuse_an_unknown_criterion():
    with pytest.raises(ValueError):
        mc.CheckParams(criterion="mse")


def test_saturation_reduces_to_the_plain_model_at_decay_one():
    sat = mc.Saturation(lam0=2.0, decay=1.0)
    assert [sat.lam(a) for a in (0.0, 100.0, 1e4)] == [2.0, 2.0, 2.0]
    assert mc.Saturation(2.0, 0.5, 100.0).lam(200.0) == pytest.approx(0.5)
    steps = _sde_steps(SDEParams(alpha=0.02, lam=2.0), 3)
    steps = [replace(s, absorbed_px=100.0 * k) for k, s in enumerate(steps)]
    check = mc.CheckParams(decays=(1.0,))
    base = SDEParams(alpha=0.02, lam=2.0)
    plain = mc._score(steps, [base] * 3, check)
    saturated = mc._score(steps, [replace(base, lam=sat.lam(s.absorbed_px)) for s in steps], check)
    assert saturated == plain
    fitted, _ = mc.identify_saturation(steps, base, check)
    assert fitted.decay == 1.0


def test_steps_from_log_pairs_wipes_with_observations():
    m0, m1, m2 = _mask([(1, 1), (2, 2), (3, 3)]), _mask([(1, 1), (2, 2)]), _mask([(1, 1)])
    wipe = (0.1, 0.1, 0.0, 0.2)
    # observation 1 was followed by a refused wipe: observation 2 is the next one's before
    steps = mc.steps_from_log([m0, m1, m1, m2], [(0, wipe), (2, wipe)], [m0, m1, m1, m2])
    assert len(steps) == 2 and steps[1].before is not None
    assert [s.absorbed_px for s in steps] == [0.0, 1.0]
    assert np.array_equal(steps[1].after, m2) and np.array_equal(steps[0].truth, m1)
    with pytest.raises(ValueError):
        mc.steps_from_log([m0], [(0, wipe)])


def test_evaluate_sequence_scores_every_predictor_online():
    steps = _sde_steps(SDEParams(alpha=0.05, lam=1.0), 3, seed=2)
    steps = [replace(s, truth=s.after) for s in steps]
    check = mc.CheckParams(samples=8, fit_samples=4, alphas=(0.01, 0.05), lams=(0.0, 1.0), decays=(1.0, 0.5))
    rows = mc.evaluate_sequence("spills", steps, check=check, fixed={"sde_other": SDEParams(alpha=0.1, lam=4.0)})
    assert [r.index for r in rows] == [1, 2, 3]
    assert rows[0].identified["alpha"] == 0.01 and rows[0].identified["lam"] == 2.0  # nothing seen: the paper's
    assert rows[2].identified["fitted_on"] == 2
    for r in rows:
        assert set(r.errors) == set(mc.PREDICTORS) | {"sde_other"}
        for e in r.errors.values():
            assert e["emd_true"] == e["emd_perceived"] and e["work_true"] == e["work_perceived"]
            assert 0.0 <= e["iou_true"] <= 1.0
    table = mc.summarize(rows, first=2)
    assert table["nothing_moves"]["n"] == 2 and "sde_other" in table
    # the wipes absorb: predicting that nothing moves is worse than eq. (1) with the true parameters
    assert table["nothing_moves"]["emd_perceived"] > table["sde_identified"]["emd_perceived"]
