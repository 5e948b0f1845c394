"""The model against the world (paper §VI, Fig. 10, measured): predict the mask after each wipe
with eq. (1), compare it with what the wipe did, and identify (α, λ) online from the wipes seen.

Pure numpy / scipy, no ROS. A *prediction* is a soft 64x64 mask (float, the probability that a
pixel is dirty after the wipe) from the mask before it and the wipe as executed (table frame):

- :func:`predict_sde`: eq. (1) from particles sampled in the dirty pixels (the planner's
  ``wipe_planner.selection.sample_particles``), M rollouts of ``simulate_wipe_batch``, o(s) of
  each, averaged;
- :func:`predict_nothing_moves`: the mask before;
- :func:`predict_swept_clean`: the mask before with every pixel the wiper's rectangle passes over
  cleared (the union of W_t over the wipe).

Measures (:func:`mask_iou`, :func:`mask_emd`): the IoU of the prediction thresholded at 1/2, and an
earth mover's distance [m] between the soft prediction and the observed mask (see
:func:`mask_emd`: exact min-cost flow on a coarse grid, L1 ground distance, unbalanced mass
priced as in Pele & Werman's EMD-hat).

Identification (:func:`identify`): over a grid of (α, λ), the best fit to the observed masks
after the wipes seen so far: by default the smallest summed EMD of the predictions (pixel-metres;
chosen on the benchmark's tuning seeds), or the log-likelihood, each pixel a Bernoulli of the
rollouts' probability (blurred by ``blur_px`` and kept in [ε, 1 - ε]: perception jitter and
flicker); common random numbers across the grid. The saturation model (:class:`Saturation`, the
paper's last future work): the pad absorbs less the more it has absorbed, λ_k = λ0 · d^(A_k /
scale) for the k-th wipe, A_k the dirty pixels the earlier wipes removed (observed); d = 1 is the
plain model. (λ0, d) are fitted the same way, α kept from the plain fit.

:func:`evaluate_sequence` runs all of it over one goal's observations and executed wipes (the
benchmark and the demo report call it); :func:`summarize` averages its rows.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.sparse
from scipy.ndimage import gaussian_filter
from scipy.optimize import linprog

from wipe_planner.selection import sample_particles
from wipe_sim.env import observe
from wipe_sim.sde import SDEParams, simulate_wipe_batch

MASK = 64
PREDICTORS = ("sde_default", "sde_identified", "sde_saturation", "nothing_moves", "swept_clean")
"""Names of the predictors :func:`evaluate_sequence` scores, in table order."""
CRITERIA = ("likelihood", "emd", "emd_work")
"""What :func:`identify` may maximize (``CheckParams.criterion``)."""


@dataclass(frozen=True)
class CheckParams:
    """Everything that defines a model check besides the data (one object for benchmark and report)."""

    samples: int = 32
    """M: rollouts of eq. (1) per prediction"""
    fit_samples: int = 16
    """rollouts per wipe and grid point in the identification"""
    per_pixel: int = 2
    """particles sampled in each dirty pixel (as the planner's selection)"""
    alphas: tuple[float, ...] = (0.003, 0.01, 0.02, 0.05, 0.1, 0.2)
    """α grid of the identification"""
    lams: tuple[float, ...] = (0.0, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0)
    """λ (and λ0) grid [1/s]"""
    decays: tuple[float, ...] = (1.0, 0.8, 0.6, 0.4, 0.2)
    """d grid of the saturation model (1 = no saturation)"""
    saturation_scale: float = 100.0
    """A_k is counted in units of this many dirty pixels removed"""
    blur_px: float = 1.0
    """σ [px] of the Gaussian blur on the rollouts' pixel probabilities in the likelihood"""
    eps: float = 0.02
    """pixel probabilities kept in [eps, 1 - eps] in the likelihood (a perception error rate)"""
    emd_grid: int = 16
    """cells per side of the EMD's coarse grid (64 / emd_grid pixels each)"""
    emd_penalty: float | None = None
    """EMD price per pixel created or destroyed [m]; None: half the largest ground distance"""
    pad_half_width: float = 0.15
    """half the pad's long side [m] (the swept area; a wipe is assumed already moved onto the table)"""
    seed: int = 0
    """seed of the rollouts (each prediction and each fit draws from its own stream of it)"""
    criterion: str = "emd_work"
    """what the identification maximizes over the grid: ``likelihood`` (of the observed masks, see
    :func:`log_likelihood`), ``emd`` or ``emd_work`` (minus the summed EMD of the soft predictions
    to them, normalized or not: :func:`mask_emd`)"""

    def __post_init__(self):
        if self.criterion not in CRITERIA:
            raise ValueError(f"criterion must be one of {CRITERIA}, got {self.criterion!r}")


# ------------------------------------------------------------------------------------------ measures


def mask_iou(a: np.ndarray, b: np.ndarray, threshold: float = 0.5) -> float:
    """IoU of two masks (uint8 255 = dirty, or soft in [0, 1]: dirty where >= ``threshold``); two
    empty masks agree (1)."""
    a, b = _dirty(a) >= threshold, _dirty(b) >= threshold
    union = np.count_nonzero(a | b)
    return 1.0 if union == 0 else np.count_nonzero(a & b) / union


def _dirty(mask: np.ndarray) -> np.ndarray:
    """A mask as floats in [0, 1]: uint8 masks are divided by 255, float masks taken as they are."""
    mask = np.asarray(mask)
    if mask.shape[-2:] != (MASK, MASK):
        raise ValueError(f"expected a {MASK}x{MASK} mask, got shape {mask.shape}")
    return mask / 255.0 if mask.dtype == np.uint8 else mask.astype(float)


@functools.cache
def _flow_graph(g: int, dx: float, dy: float, penalty: float):
    """Incidence matrix (g² + 1 nodes, edges) and edge costs of the grid's min-cost flow: both
    directions between 4-neighbour cells (cost dx or dy) and between every cell and a dummy node
    (cost ``penalty``) that creates or destroys mass."""
    idx = np.arange(g * g).reshape(g, g)
    cells, dummy = np.arange(g * g), np.full(g * g, g * g)
    heads, tails, cost = [], [], []
    for a, b, c in ((idx[:, :-1], idx[:, 1:], dx), (idx[:-1, :], idx[1:, :], dy), (cells, dummy, penalty)):
        a, b = a.ravel(), b.ravel()
        tails += [a, b]
        heads += [b, a]
        cost.append(np.full(2 * len(a), c))
    tails, heads, cost = np.concatenate(tails), np.concatenate(heads), np.concatenate(cost)
    e = np.arange(len(cost))
    A = scipy.sparse.csr_matrix(
        (np.r_[np.ones(len(e)), -np.ones(len(e))], (np.r_[tails, heads], np.r_[e, e])), shape=(g * g + 1, len(e))
    )
    return A, cost


def emd_penalty(table_size=(1.0, 1.0), grid: int = 16) -> float:
    """Half the largest L1 distance between two cell centres of the coarse grid [m]: the smallest
    price per unbalanced pixel for which EMD-hat is a metric (Pele & Werman 2009)."""
    return 0.5 * (table_size[0] + table_size[1]) * (1.0 - 1.0 / grid)


def mask_emd(
    a: np.ndarray,
    b: np.ndarray,
    table_size=(1.0, 1.0),
    grid: int = 16,
    penalty: float | None = None,
    normalize: bool = True,
) -> float:
    """Earth mover's distance between two masks (uint8 255 = dirty, or soft in [0, 1]).

    Each mask is a mass distribution: its dirty pixels (soft: their probabilities) summed into a
    ``grid`` x ``grid`` coarse grid. The cost of moving mass is the L1 distance between cell
    centres (exact as a min-cost flow on the 4-neighbour grid, one sparse linear program for
    scipy's HiGHS); mass that one mask has and the other lacks (absorbed spills, crumbs piled into
    fewer pixels, dirt pushed off the table) costs ``penalty`` per pixel (default
    :func:`emd_penalty`). ``normalize``: the total divided by the larger of the two masses, metres
    per dirty pixel; else the total itself, pixel-metres (Pele & Werman's EMD-hat: a metric, and a
    wipe that leaves little dirt weighs little). 0 for equal masks and for two empty ones; symmetric.
    """
    cost, total = _emd(a, b, table_size, grid, penalty)
    return cost / total if normalize and total > 0 else cost


def _emd(a, b, table_size, grid: int, penalty: float | None) -> tuple[float, float]:
    """(transport cost [px m], the larger mass [px]) of :func:`mask_emd`."""
    if MASK % grid:
        raise ValueError(f"grid must divide {MASK}, got {grid}")
    k = MASK // grid
    pa = _dirty(a).reshape(grid, k, grid, k).sum((1, 3)).ravel()
    pb = _dirty(b).reshape(grid, k, grid, k).sum((1, 3)).ravel()
    total = max(pa.sum(), pb.sum())
    if total <= 1e-12:
        return 0.0, 0.0
    penalty = emd_penalty(table_size, grid) if penalty is None else float(penalty)
    A, cost = _flow_graph(grid, table_size[0] / grid, table_size[1] / grid, penalty)
    supply = np.r_[pa - pb, pb.sum() - pa.sum()]
    res = linprog(cost, A_eq=A, b_eq=supply, bounds=(0, None), method="highs")
    if res.status != 0:
        raise RuntimeError(f"EMD linear program failed: {res.message}")
    return float(res.fun), float(total)


def errors(pred: np.ndarray, observed: np.ndarray, table_size=(1.0, 1.0), grid: int = 16, penalty=None) -> dict:
    """A prediction's errors against one observed mask: ``emd`` [m per dirty px] and ``work``
    [px m] (:func:`mask_emd` normalized and not) and ``iou`` (:func:`mask_iou`)."""
    cost, total = _emd(pred, observed, table_size, grid, penalty)
    return {"emd": cost / total if total > 0 else 0.0, "work": cost, "iou": mask_iou(pred, observed)}


# ---------------------------------------------------------------------------------------- predictors


def sde_params(task: str, table_size=(1.0, 1.0), **overrides) -> SDEParams:
    """The paper's SDE parameters of ``task`` on a table of ``table_size`` [m]."""
    return SDEParams.for_task(task, table_w=float(table_size[0]), table_h=float(table_size[1]), **overrides)


def rollouts(masks, wipes, params: SDEParams, samples: int, rng: np.random.Generator, per_pixel: int = 2):
    """o(s) after each wipe (B, 4) from ``samples`` particle sets sampled in each mask's dirty
    pixels (B, 64, 64): (B, samples, 64, 64) uint8."""
    masks = np.asarray(masks).reshape(-1, MASK, MASK)
    wipes = np.asarray(wipes, float).reshape(-1, 4)
    B = len(masks)
    pos, absent, _ = sample_particles(masks, samples, rng, params, per_pixel, max_particles=per_pixel * MASK * MASK)
    n = pos.shape[2]
    s, z = simulate_wipe_batch(
        pos.reshape(-1, n, 2), absent.reshape(-1, n), np.repeat(wipes, samples, axis=0), params, rng
    )
    return observe(s, z, params).reshape(B, samples, MASK, MASK)


def predict_sde(mask, wipe, params: SDEParams, samples: int = 32, rng=None, per_pixel: int = 2) -> np.ndarray:
    """eq. (1)'s soft mask after ``wipe`` (x, y, θ, ℓ) from ``mask``: the share of ``samples``
    rollouts in which each pixel is dirty (64, 64) float."""
    rng = np.random.default_rng(0) if rng is None else rng
    return rollouts(mask, wipe, params, samples, rng, per_pixel)[0].mean(0) / 255.0


def predict_nothing_moves(mask) -> np.ndarray:
    """The naive prediction that the wipe changes nothing (64, 64) float."""
    return _dirty(mask).copy()


def swept_area(wipe, table_size=(1.0, 1.0), params: SDEParams | None = None) -> np.ndarray:
    """Boolean (64, 64): the pixels whose centre the wiper's rectangle passes over during ``wipe``
    (x, y, θ, ℓ): ℓ + ``wiper_along`` along θ, ``wiper_across`` across, from the start's back edge."""
    params = SDEParams(table_w=table_size[0], table_h=table_size[1]) if params is None else params
    x, y, theta, length = (float(v) for v in wipe)
    cx = (np.arange(MASK) + 0.5) * params.table_w / MASK
    cy = (np.arange(MASK) + 0.5) * params.table_h / MASK
    X, Y = np.meshgrid(cx, cy)  # rows are y, columns x (DESIGN.md)
    u = (X - x) * math.cos(theta) + (Y - y) * math.sin(theta)
    w = (Y - y) * math.cos(theta) - (X - x) * math.sin(theta)
    ha, hb = params.wiper_along / 2, params.wiper_across / 2
    return (u >= -ha) & (u <= length + ha) & (np.abs(w) <= hb)


def predict_swept_clean(mask, wipe, table_size=(1.0, 1.0), params: SDEParams | None = None) -> np.ndarray:
    """The naive prediction that the wipe cleans what it passes over (64, 64) float."""
    out = _dirty(mask).copy()
    out[swept_area(wipe, table_size, params)] = 0.0
    return out


# ---------------------------------------------------------------------------------- identification


@dataclass(frozen=True)
class Saturation:
    """λ of the k-th wipe when the pad saturates: λ0 · d^(A_k / scale), A_k the dirty pixels the
    wipes before it removed. d = 1: λ0 throughout (the plain eq. (1))."""

    lam0: float
    """λ of a fresh pad [1/s]"""
    decay: float = 1.0
    """d: factor on λ per ``scale`` pixels absorbed"""
    scale: float = 100.0
    """pixels [px]"""

    def lam(self, absorbed_px: float) -> float:
        """λ [1/s] after ``absorbed_px`` dirty pixels have been removed."""
        return float(self.lam0 * self.decay ** (max(absorbed_px, 0.0) / self.scale))


@dataclass(frozen=True)
class Step:
    """One executed wipe and what was observed around it."""

    before: np.ndarray
    """perceived mask (64, 64) uint8 the prediction starts from"""
    wipe: tuple[float, float, float, float]
    """the wipe as executed (x, y, θ, ℓ), table frame [m, m, rad, m]"""
    after: np.ndarray
    """perceived mask after the wipe (the identification's data)"""
    absorbed_px: float = 0.0
    """A_k: dirty pixels the wipes before this one removed (perceived)"""
    truth: np.ndarray | None = None
    """true mask after the wipe, where known"""


def log_likelihood(prob: np.ndarray, observed: np.ndarray, blur_px: float = 1.0, eps: float = 0.02) -> float:
    """Σ over pixels of the Bernoulli log-likelihood of the ``observed`` mask (64, 64) under the pixel
    probabilities ``prob`` (64, 64), blurred by ``blur_px`` and clipped to [eps, 1 - eps]."""
    p = gaussian_filter(np.asarray(prob, float), blur_px) if blur_px > 0 else np.asarray(prob, float)
    p = np.clip(p, eps, 1.0 - eps)
    y = _dirty(observed) > 0.5
    return float(np.sum(np.where(y, np.log(p), np.log1p(-p))))


def _score(steps: list[Step], params_per_step: list[SDEParams], check: CheckParams) -> float:
    """How well each step's params explain its observed mask after it (higher is better): the total
    log-likelihood, or with ``check.criterion`` ``emd`` / ``emd_work`` minus the total EMD. One batch per
    distinct params; the same random stream for every call (common random numbers)."""
    rng = np.random.default_rng(check.seed)
    total = 0.0
    groups: dict[SDEParams, list[int]] = {}
    for i, p in enumerate(params_per_step):
        groups.setdefault(p, []).append(i)
    for p, idx in groups.items():
        masks = np.stack([steps[i].before for i in idx])
        wipes = np.array([steps[i].wipe for i in idx])
        probs = rollouts(masks, wipes, p, check.fit_samples, rng, check.per_pixel).mean(1) / 255.0
        if check.criterion in ("emd", "emd_work"):
            size, grid, norm = (p.table_w, p.table_h), check.emd_grid, check.criterion == "emd"
            total -= sum(mask_emd(q, steps[i].after, size, grid, check.emd_penalty, norm) for q, i in zip(probs, idx))
        else:
            total += sum(log_likelihood(q, steps[i].after, check.blur_px, check.eps) for q, i in zip(probs, idx))
    return total


def identify(steps: list[Step], base: SDEParams, check: CheckParams = CheckParams()) -> tuple[SDEParams, float]:
    """(α, λ) of the grid that best explains the observed ``steps`` (``check.criterion``): ``base``
    with them, and the score. No steps: ``base`` as given (and 0)."""
    if not steps:
        return base, 0.0
    best = None
    for alpha in check.alphas:
        for lam in check.lams:
            p = replace(base, alpha=alpha, lam=lam)
            ll = _score(steps, [p] * len(steps), check)
            if best is None or ll > best[1]:
                best = (p, ll)
    return best


def identify_saturation(
    steps: list[Step], base: SDEParams, check: CheckParams = CheckParams()
) -> tuple[Saturation, float]:
    """(λ0, d) of the grid that best explains ``steps`` under the saturation model (same criterion),
    α from :func:`identify` (in ``base``). No steps: (base.lam, 1)."""
    if not steps:
        return Saturation(base.lam, 1.0, check.saturation_scale), 0.0
    best = None
    for lam0 in check.lams:
        for decay in check.decays:
            sat = Saturation(lam0, decay, check.saturation_scale)
            ll = _score(steps, [replace(base, lam=sat.lam(s.absorbed_px)) for s in steps], check)
            if best is None or ll > best[1]:
                best = (sat, ll)
    return best


# -------------------------------------------------------------------------------------- evaluation


@dataclass
class StepResult:
    """Predictions and errors of one executed wipe."""

    index: int
    """1-based wipe number in the goal"""
    wipe: tuple[float, float, float, float]
    identified: dict = field(default_factory=dict)
    """parameters used: alpha, lam (identified from the earlier wipes), lam0, decay, lam_k (saturation)"""
    predictions: dict[str, np.ndarray] = field(default_factory=dict)
    """soft masks (64, 64) per predictor"""
    errors: dict[str, dict[str, float]] = field(default_factory=dict)
    """per predictor: emd_, work_ and iou_perceived, and _true where the truth is known (:func:`errors`)"""


def evaluate_sequence(
    task: str,
    steps: list[Step],
    table_size=(1.0, 1.0),
    check: CheckParams = CheckParams(),
    fixed: dict[str, SDEParams] | None = None,
) -> list[StepResult]:
    """Score every predictor on each step of one goal, in order: the identified and saturation
    models fitted on the steps before (online; the first step uses the paper's parameters), and
    eq. (1) with each of the ``fixed`` parameters (e.g. identified on other scenes) by its name."""
    default = sde_params(task, table_size)
    results = []
    for k, step in enumerate(steps):
        seen = steps[:k]
        ident, _ = identify(seen, default, check)
        sat, _ = identify_saturation(seen, ident, check) if seen else (Saturation(ident.lam, 1.0), 0.0)
        lam_k = sat.lam(step.absorbed_px)
        rng = np.random.default_rng([check.seed, k])
        preds = {
            "sde_default": predict_sde(step.before, step.wipe, default, check.samples, rng, check.per_pixel),
            "sde_identified": predict_sde(step.before, step.wipe, ident, check.samples, rng, check.per_pixel),
            "sde_saturation": predict_sde(
                step.before, step.wipe, replace(ident, lam=lam_k), check.samples, rng, check.per_pixel
            ),
            "nothing_moves": predict_nothing_moves(step.before),
            "swept_clean": predict_swept_clean(step.before, step.wipe, table_size, default),
        }
        for name, params in (fixed or {}).items():
            preds[name] = predict_sde(step.before, step.wipe, params, check.samples, rng, check.per_pixel)
        scores = {}
        for name, pred in preds.items():
            refs = {"perceived": step.after, "true": step.truth}
            scores[name] = {
                f"{measure}_{ref}": value
                for ref, observed in refs.items()
                if observed is not None
                for measure, value in errors(pred, observed, table_size, check.emd_grid, check.emd_penalty).items()
            }
        results.append(
            StepResult(
                index=k + 1,
                wipe=tuple(map(float, step.wipe)),
                identified={
                    "alpha": ident.alpha,
                    "lam": ident.lam,
                    "lam0": sat.lam0,
                    "decay": sat.decay,
                    "lam_k": lam_k,
                    "fitted_on": k,
                },
                predictions=preds,
                errors=scores,
            )
        )
    return results


def steps_from_log(
    perceived: list[np.ndarray], executed: list, truths: list[np.ndarray | None] | None = None
) -> list[Step]:
    """Steps from a goal's observations m_0, m_1, ... (perceived, and optionally the true masks at
    the same moments) and its executed wipes as (i, wipe): ``wipe`` (x, y, θ, ℓ) ran between
    observations i and i + 1 (an observation after a refused wipe has no wipe before it)."""
    truths = [None] * len(perceived) if truths is None else list(truths)
    if len(truths) != len(perceived):
        raise ValueError(f"{len(perceived)} perceived masks but {len(truths)} true ones")
    steps, absorbed = [], 0.0
    for i, wipe in executed:
        i = int(i)
        if not 0 <= i < len(perceived) - 1:
            raise ValueError(f"wipe after observation {i}: no observation after it (of {len(perceived)})")
        before, after = np.asarray(perceived[i]), np.asarray(perceived[i + 1])
        truth = None if truths[i + 1] is None else np.asarray(truths[i + 1])
        steps.append(Step(before, tuple(map(float, wipe)), after, absorbed, truth))
        absorbed += max(0, np.count_nonzero(before) - np.count_nonzero(after))
    return steps


def summarize(results: list[StepResult], first: int = 1) -> dict[str, dict[str, float]]:
    """Mean of each predictor's errors over the steps with index >= ``first`` (NaN where none):
    {predictor: {measure: mean}}, with ``n`` the number of steps."""
    rows = [r for r in results if r.index >= first]
    out = {}
    names = list(PREDICTORS) + sorted({n for r in rows for n in r.errors} - set(PREDICTORS))
    for name in names:
        measures = sorted({m for r in rows for m in r.errors.get(name, {})})
        out[name] = {m: float(np.mean([r.errors[name][m] for r in rows if m in r.errors[name]])) for m in measures}
        out[name]["n"] = len(rows)
    return out


def check_goal(
    task: str,
    perceived: list[np.ndarray],
    executed: list,
    truths: list[np.ndarray | None] | None = None,
    table_size=(1.0, 1.0),
    check: CheckParams = CheckParams(),
    first: int = 4,
) -> tuple[list[Step], list[StepResult], dict]:
    """The model check of one goal's log (see :func:`steps_from_log` for the arguments): its steps,
    their results, and a JSON-able summary: per wipe the parameters used and every predictor's
    errors, and the means over all wipes and over the wipes from ``first`` on."""
    steps = steps_from_log(perceived, executed, truths)
    results = evaluate_sequence(task, steps, table_size, check)
    summary = {
        "per_wipe": [
            {"wipe": r.index, "executed": list(r.wipe), "identified": r.identified, "errors": r.errors} for r in results
        ],
        "mean_all": summarize(results, 1),
        f"mean_from_wipe_{first}": summarize(results, first),
    }
    return steps, results, summary
