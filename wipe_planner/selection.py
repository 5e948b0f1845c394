"""Model-predictive selection of the deployed wipe (beyond the paper): candidates from π, scored by
rolling them out through eq. (1) from particles sampled in the mask's dirty pixels.

For each table, the candidates (the actor's mean and K draws of π, already shielded) are each
simulated M times, the m-th rollout of every candidate from the same m-th particle sample (common
random numbers, so that candidates are compared on the same guess of where the dirt lies). The
expected outcome is, for crumbs, the eq. (2) error after the wipe, for spills the dirty pixels
left (plus a small term for the particles left, which breaks ties between wipes that clear no whole
pixel). A candidate that pushed any particle off the table in any rollout is never taken (the
chance constraint of §IV-C as a hard filter). With ``lookahead`` the best few candidates are
valued by the best of π's wipes after them (a two-wipe search through the model).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from wipe_sim.env import crumbs_error, dirty_pixels, observe
from wipe_sim.sde import SDEParams, off_table, simulate_wipe_batch

Feasible = Callable[[np.ndarray], bool]
"""a wipe (4,) -> whether the robot can execute it (e.g. a base pose reaches it)"""
DriveTime = Callable[[np.ndarray], float]
"""a wipe (4,) -> seconds the robot drives before it can start it"""
Proposer = Callable[[np.ndarray], np.ndarray]
"""masks (N, 64, 64) uint8 -> candidate wipes (N, C, 4), shielded, the mean first"""
DONE_BONUS = 1e6
"""subtracted from a rollout's outcome where it finishes the task (finishing ranks first)"""


@dataclass(frozen=True)
class SelectionParams:
    samples: int = 32
    """K: draws of π per table besides its mean (0: no selection)"""
    wide_fraction: float = 0.5
    """share of the K draws taken from π widened by ``wide_scale`` (a tempered π: other wipes where
    π's own are all alike)"""
    wide_scale: float = 4.0
    """factor on π's standard deviation (before the tanh squashing) for the widened draws"""
    symmetries: bool = True
    """also ask π about the mask's images under the table's symmetries (flips, and the transpose of
    a square table), the wipes mapped back: the mean of each image and K / (symmetries) draws"""
    rollouts: int = 4
    """M: rollouts of eq. (1) per candidate"""
    lookahead: bool = True
    """value the best ``lookahead_width`` candidates by the best wipe of π after them"""
    lookahead_width: int = 4
    """first wipes that the lookahead values"""
    lookahead_samples: int = 4
    """draws of π (besides its mean) for the lookahead's second wipe"""
    particles_per_pixel: int = 2
    """particles sampled in each dirty pixel (fewer where the mask has many)"""
    max_particles: int = 512
    """most particles per sampled table"""
    particle_weight: float = 0.05
    """spills: dirty pixels a whole table's particles count for, as a tie-break"""
    prefix_tries: int = 3
    """with a feasibility test: better candidates out of reach whose segments are also tried"""
    spills_prefix_tries: int = 12
    """the same for spills, whose segments include the wipe reversed: the last dirt often lies where
    only part of a wipe reaches"""
    prefix_fractions: tuple[float, ...] = (0.7, 0.45)
    """the segments tried: these fractions of ℓ at the wipe's start, then at its end (same
    direction; spills also the whole wipe and these fractions of it reversed): the reachable ones
    are compared with the rest in the model"""
    crumbs_done_error: float = 0.02
    """crumbs: eq. (2) error [m²] below which a rollout counts as finished (wipe_sim.env)"""
    wipe_overhead: float = 20.0
    """with a drive-time estimate: seconds a wipe takes besides driving to it (descent, wipe, lift,
    retract, observing, planning), for the rate that the choice maximizes"""
    rate_pool: int = 8
    """with a drive-time estimate: executable candidates (best first) among which the choice is made"""
    rate_min_share: float = 0.5
    """with a drive-time estimate: only candidates expected to gain at least this share of the
    best one's gain are compared by gain per second (the model over-predicts small gains)"""
    pad_half_width: float = field(default=0.0, metadata={"parameter": False})
    """> 0: the candidates are scored as wipe_trajopt executes them, moved onto the table so that
    this (m) to either side of the pad's path lies on it (``wipe_trajopt.reference.onto_table``);
    0: as proposed"""

    def __post_init__(self):
        for name in ("samples", "rollouts", "lookahead_width", "particles_per_pixel", "max_particles"):
            if getattr(self, name) < (0 if name == "samples" else 1):
                raise ValueError(f"{name} must be >= {0 if name == 'samples' else 1}, got {getattr(self, name)}")


def table_symmetries(table_size) -> list[tuple[bool, bool, bool]]:
    """The symmetries of the table as (flip x, flip y, transpose): 8 for a square, else 4. Each maps
    the table and its centre onto themselves, so eq. (1)-(3) are invariant under it."""
    square = math.isclose(table_size[0], table_size[1])
    return [g for g in itertools.product((False, True), repeat=3) if square or not g[2]]


def transform_masks(g, masks: np.ndarray) -> np.ndarray:
    """The images (..., 64, 64) of masks under g: x flip (columns), then y flip (rows), then transpose."""
    fx, fy, tr = g
    out = masks[..., ::-1] if fx else masks
    out = out[..., ::-1, :] if fy else out
    return np.ascontiguousarray(np.swapaxes(out, -1, -2) if tr else out)


def untransform_wipes(g, wipes: np.ndarray, table_size) -> np.ndarray:
    """Wipes (..., 4) on the image of a mask under g, mapped back onto the mask itself (g undone:
    transpose, then y flip, then x flip; each is its own inverse)."""
    w, h = table_size
    fx, fy, tr = g
    x, y, theta = wipes[..., 0].copy(), wipes[..., 1].copy(), wipes[..., 2].copy()
    if tr:
        x, y, theta = y, x, np.pi / 2 - theta
    if fy:
        y, theta = h - y, -theta
    if fx:
        x, theta = w - x, np.pi - theta
    return np.stack([x, y, np.remainder(theta, 2 * np.pi), wipes[..., 3]], -1)


def sample_particles(
    masks: np.ndarray,
    rollouts: int,
    rng: np.random.Generator,
    params: SDEParams,
    per_pixel: int = 2,
    max_particles: int = 512,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``rollouts`` particle sets per mask, uniform in its dirty pixels' squares: positions
    (B, M, n, 2) [m], absent flags (B, M, n) (padding) and the share of each mask's dirty pixels
    that the sets sample (B,) (1 unless the mask has more than ``max_particles`` dirty pixels)."""
    masks = np.asarray(masks).reshape(len(masks), *np.shape(masks)[-2:])
    B, H, W = masks.shape
    cell = np.array([params.table_w / W, params.table_h / H])
    per_table = []
    for mask in masks:
        rows, cols = np.nonzero(mask)
        if len(rows) > max_particles:  # a subset of the pixels, one particle each
            keep = rng.choice(len(rows), max_particles, replace=False)
            rows, cols = rows[keep], cols[keep]
        k = max(1, min(per_pixel, max_particles // max(len(rows), 1)))
        per_table.append(np.repeat(np.stack([cols, rows], 1), k, axis=0))
    n = max(1, max(len(c) for c in per_table))
    positions = np.zeros((B, rollouts, n, 2))
    absent = np.ones((B, rollouts, n), dtype=bool)
    for b, corners in enumerate(per_table):
        m = len(corners)
        positions[b, :, :m] = (corners + rng.random((rollouts, m, 2))) * cell
        absent[b, :, :m] = False
    share = np.array([min(1.0, max_particles / max(np.count_nonzero(mask), 1)) for mask in masks])
    return positions, absent, share


def outcome(
    task: str, positions: np.ndarray, absorbed: np.ndarray, params: SDEParams, share=1.0, particle_weight: float = 0.0
) -> np.ndarray:
    """Per table (...): crumbs, eq. (2)'s error [m²]; spills, the dirty pixels (scaled back by the
    sampled ``share``) plus ``particle_weight`` times the fraction of particles left. Lower is better."""
    if task == "crumbs":
        return crumbs_error(positions, absorbed, params)
    left = np.sum(~absorbed, -1) / max(absorbed.shape[-1], 1)
    return dirty_pixels(observe(positions, absorbed, params)) / share + particle_weight * left


def rollout_candidates(
    task: str,
    positions: np.ndarray,
    absent: np.ndarray,
    candidates: np.ndarray,
    params: SDEParams,
    rng: np.random.Generator,
    share=None,
    particle_weight: float = 0.0,
    chunk: int = 4096,
):
    """Simulate every candidate (B, C, 4) from every particle set (B, M, n, 2): the outcome
    (B, C, M), whether a particle went off the table (B, C, M), and the final states (B, C, M, n, 2)
    and absorbed flags (B, C, M, n)."""
    B, M, n, _ = positions.shape
    C = candidates.shape[1]
    s = np.broadcast_to(positions[:, None], (B, C, M, n, 2)).reshape(-1, n, 2)
    z = np.broadcast_to(absent[:, None], (B, C, M, n)).reshape(-1, n)
    a = np.broadcast_to(candidates[:, :, None], (B, C, M, 4)).reshape(-1, 4)
    out_s, out_z = np.empty_like(s), np.empty_like(z)
    for i in range(0, len(s), chunk):
        out_s[i : i + chunk], out_z[i : i + chunk] = simulate_wipe_batch(
            s[i : i + chunk], z[i : i + chunk], a[i : i + chunk], params, rng
        )
    out_s, out_z = out_s.reshape(B, C, M, n, 2), out_z.reshape(B, C, M, n)
    share = np.ones(B) if share is None else np.asarray(share, float)
    # absent padding counts as absorbed: off_table, eq. (2) and o(s) all skip it
    score = outcome(task, out_s, out_z, params, share[:, None, None], particle_weight)
    return score, off_table(out_s, out_z, params), out_s, out_z


def _with_done(task: str, score: np.ndarray, selection: SelectionParams) -> np.ndarray:
    """``score`` with a bonus where a rollout finishes the task, so that finishing ranks first."""
    done = score < selection.crumbs_done_error if task == "crumbs" else score < 0.5
    return score - DONE_BONUS * done


def select(
    task: str,
    evidence: np.ndarray,
    candidates: np.ndarray,
    params: SDEParams,
    rng: np.random.Generator,
    selection: SelectionParams = SelectionParams(),
    propose: Proposer | None = None,
    feasible: Feasible | None = None,
    drive: DriveTime | None = None,
) -> np.ndarray:
    """The chosen wipe (B, 4) among ``candidates`` (B, C, 4) for the masks ``evidence`` (B, 64, 64):
    the best safe one, and with ``feasible`` the best safe one the robot can execute or the first
    reachable segment of a better one (where none can, the best safe one); with ``drive`` too, of
    the best ``rate_pool`` executable ones the one that cleans fastest (expected gain per second
    of driving and ``wipe_overhead``). Where every candidate may push dirt off, the mean's wipe at
    ℓ = 0 (which moves nothing)."""
    B, C, _ = candidates.shape
    pos, absent, share = sample_particles(
        evidence, selection.rollouts, rng, params, selection.particles_per_pixel, selection.max_particles
    )
    score, off, s, z = rollout_candidates(task, pos, absent, candidates, params, rng, share, selection.particle_weight)
    value = one_step = np.where(off.any(-1), np.inf, _with_done(task, score, selection).mean(-1))  # (B, C)
    if selection.lookahead and propose is not None:
        value = _lookahead(task, value, score, s, z, share, params, rng, selection, propose)
    best = np.argmin(value, axis=1)
    wipes = candidates[np.arange(B), best].copy()
    unsafe = ~np.isfinite(value[np.arange(B), best])
    wipes[unsafe] = candidates[unsafe, 0]
    wipes[unsafe, 3] = 0.0
    if feasible is not None:
        for b in np.flatnonzero(~unsafe):
            wipes[b] = _best_feasible(
                task,
                value[b],
                one_step[b],
                candidates[b],
                pos[b : b + 1],
                absent[b : b + 1],
                share[b : b + 1],
                params,
                rng,
                selection,
                feasible,
                drive,
            )
    return wipes


def segments(task: str, wipe, fractions) -> list[np.ndarray]:
    """Shorter wipes within ``wipe`` (x, y, θ, ℓ), to try where the whole one is out of reach: per
    fraction f, its first f ℓ, then its last f ℓ (the same push); for spills (absorption does not
    care which way the pad slides) also the whole wipe and its first f ℓ driven the other way."""
    x, y, theta, length = (float(v) for v in wipe)
    d = np.array([np.cos(theta), np.sin(theta)])
    end = np.array([x, y]) + length * d
    out = []
    for f in fractions:
        out.append(np.r_[x, y, theta, f * length])
        out.append(np.r_[np.array([x, y]) + (1 - f) * length * d, theta, f * length])
    if task == "spills":
        back = (theta + np.pi) % (2 * np.pi)
        out += [np.r_[end, back, f * length] for f in (1.0, *fractions)]
    return out


def _best_feasible(
    task,
    value,
    one_step,
    candidates,
    pos,
    absent,
    share,
    params,
    rng,
    selection: SelectionParams,
    feasible: Feasible,
    drive: DriveTime | None = None,
) -> np.ndarray:
    """Of one table's candidates (C, 4), best first (by ``value``, then the safe ones the lookahead
    left out by their ``one_step`` value): the first the robot can execute, unless a reachable
    segment of a better one (:func:`segments`: a wipe too long for one reach, or reached only from
    its other end) does better in the model. With ``drive``, the first ``rate_pool`` executable ones (and
    those segments) are compared by expected gain per second instead. Where none can be executed,
    the best."""
    tries = selection.spills_prefix_tries if task == "spills" else selection.prefix_tries
    ranked = [c for c in np.argsort(value, kind="stable") if np.isfinite(value[c])]
    left_out = np.isfinite(one_step) & ~np.isfinite(value)
    order = ranked + [c for c in np.argsort(one_step, kind="stable") if left_out[c]]
    prefixes, chosen, tried = [], [], []
    for c in order:
        if feasible(candidates[c]):
            chosen.append(candidates[c])
            if drive is None or len(chosen) >= selection.rate_pool:
                break
        elif len(tried) < tries and not chosen:
            tried.append(c)
            prefixes += [w for w in segments(task, candidates[c], selection.prefix_fractions) if feasible(w)]
    if not chosen and not prefixes:
        return candidates[order[0]] if order else candidates[0]
    pool = np.array(chosen + prefixes)
    if len(pool) == 1:
        return pool[0]
    score, off, _, _ = rollout_candidates(task, pos, absent, pool[None], params, rng, share, selection.particle_weight)
    one_step = np.where(off[0].any(-1), np.inf, _with_done(task, score[0], selection).mean(-1))
    if drive is None:
        return pool[int(np.argmin(one_step))]
    now = float(np.mean(outcome(task, pos[0], absent[0], params, share[0], selection.particle_weight)))
    seconds = selection.wipe_overhead + np.array([drive(w) for w in pool])
    gain = np.where(np.isfinite(one_step), now - one_step, -np.inf)
    eligible = gain >= selection.rate_min_share * np.max(gain)
    rate = np.where(eligible, gain / seconds, -np.inf)  # gain per second
    if not np.any(rate > 0):
        return pool[int(np.argmin(one_step))]
    return pool[int(np.argmax(rate))]


def _lookahead(
    task, value, score, s, z, share, params, rng, selection: SelectionParams, propose: Proposer
) -> np.ndarray:
    """The best ``lookahead_width`` safe first wipes valued by the expected outcome after the best
    safe second wipe of π from each of their rollouts (a rollout the first wipe finishes keeps its
    one-wipe value); the other candidates are left out (inf)."""
    B, C, M, n, _ = s.shape
    J = min(selection.lookahead_width, C)
    rows = np.arange(B)[:, None]
    top = np.argsort(value, axis=1)[:, :J]  # (B, J)
    s1, z1 = s[rows, top].reshape(B * J * M, n, 2), z[rows, top].reshape(B * J * M, n)
    second = propose(observe(s1, z1, params))  # (BJM, C2, 4)
    score2, off2, _, _ = rollout_candidates(
        task, s1[:, None], z1[:, None], second, params, rng, np.repeat(share, J * M), selection.particle_weight
    )
    best2 = np.where(off2[..., 0], np.inf, _with_done(task, score2[..., 0], selection)).min(1)
    first = _with_done(task, score[rows, top], selection)  # (B, J, M)
    two = np.where(first < -DONE_BONUS / 2, first, best2.reshape(B, J, M)).mean(-1)
    out = np.full_like(value, np.inf)
    out[rows, top] = np.where(np.isfinite(value[rows, top]), two, np.inf)
    return out
