"""The crumbs task's last stage (paper §VI: "we compute a wiping trajectory to a bin once all crumbs
are closely together"): the crumbs are pushed over the table edge beside the bin, one reachable
push at a time, each re-planned on a fresh mask.

A pile at the table's centre is at the edge of the arm's reach, and the bin stands where the base
cannot, so one straight push from the centre into the bin is rarely reachable. :func:`cost_to_go`
finds, for every cell of the table, the fewest reachable pushes that bring a crumb there into the
bin (a breadth-first search back from the bin over short pushes, each one tested for reach);
:func:`next_push` takes the reachable push that lowers the crumbs' summed cost-to-go most, rolled
out through eq. (1) from particles sampled in the mask, so that an elongated pile, a pile split
by a push, or stragglers are pushed on as well as a compact pile.

Wipes are (x, y, theta, length) in the table frame (m, rad), as everywhere in the planner.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from wipe_planner.mission import dirty_pixel_centres
from wipe_planner.selection import sample_particles
from wipe_sim.sde import SDEParams, simulate_wipe_batch
from wipe_trajopt.reference import onto_table

Feasible = Callable[[tuple[float, float, float, float]], bool]


class NoPush(ValueError):
    """No reachable push brings the crumbs closer to the bin; the message says why."""


@dataclass(frozen=True)
class BinParams:
    target: tuple[float, float] = (0.22, 1.0)
    """table-frame point (m) on the edge beside the bin: the middle of the bin's opening"""
    half_span: float = 0.10
    """crumbs pushed over the edge within this (m) of ``target`` along the edge fall into the bin"""
    pad_half_width: float = 0.15
    """half the pad's width across the wipe (m): the band a push sweeps"""
    pad_half_length: float = 0.025
    """half the pad's length along the wipe (m): wipe_trajopt lands the pad's whole footprint on the table"""
    run_up: float = 0.05
    """a push starts this far (m) behind the crumbs it moves"""
    lead: float = 0.025
    """the pushed crumbs end this far (m) ahead of the pad's centre (half the pad along the wipe)"""
    cell: float = 0.10
    """side (m) of the cost-to-go grid's cells"""
    directions: int = 16
    """directions of the pushes, evenly spread"""
    steps: tuple[float, ...] = (0.15, 0.30)
    """how far (m) a push moves a crumb, besides the push over the edge"""
    over_edge_cos: float = 0.7
    """pushes over the edge run within this cosine of its normal"""
    lost: float = 8.0
    """cost (pushes) of a crumb pushed off the table beside the bin, or where no push reaches"""
    plow: float = 0.05
    """the rollouts run each push this much (m) longer: rigid crumbs heap up ahead of the pad,
    beyond the rectangle eq. (1) moves them in, and a push ending this near an edge spills them"""
    rollouts: int = 4
    """eq. (1) rollouts per candidate push"""
    min_gain: float = 0.05
    """a push must lower the crumbs' mean cost-to-go by this much (pushes per crumb)"""
    offsets: tuple[float, ...] = (0.1,)
    """cost-to-go: pushes also shifted this far (m) to either side of a cell's centre, where the push
    through the centre leaves it outside the pad's band once kept on the table"""
    cover: float = 0.03
    """cost-to-go: a crumb is swept when it lies this far (m) inside the pad's band"""
    shifts: tuple[float, ...] = (0.05,)
    """next_push: each push of the cost-to-go also tried this far (m) to either side"""
    escape_steps: tuple[float, ...] = (0.15, 0.30, 0.45)
    """next_push: from a dirty cell with no push of the cost-to-go (beside an obstacle that blocks
    every push toward the bin), pushes of these lengths (m) in every direction are candidates"""
    escape_offsets: tuple[float, ...] = (0.0, 0.06, 0.11)
    """... each from the cell's centre shifted this far (m) to either side: the pad's side sweeps it"""


@dataclass
class CostToGo:
    """V[r, c]: the fewest reachable pushes that bring a crumb at cell (r, c) into the bin (inf:
    none); ``pushes[(r, c)]``: the reachable pushes from the cell's centre to a cell of one less."""

    V: np.ndarray
    cell: float
    pushes: dict = field(default_factory=dict)
    tests: int = 0
    escapes: dict = field(default_factory=dict)
    """``escapes[(r, c)]``: the reachable pushes of any direction out of a cell with no level
    (:func:`escape_pushes`, filled as dirt is found there)"""

    def of(self, xy: np.ndarray, table_size, params: BinParams) -> np.ndarray:
        """Cost-to-go (pushes) of points (..., 2): 0 in the bin, ``lost`` off the table beside it."""
        w, h = table_size
        rows, cols = self.V.shape
        r = np.clip((xy[..., 1] / self.cell).astype(int), 0, rows - 1)
        c = np.clip((xy[..., 0] / self.cell).astype(int), 0, cols - 1)
        v = np.minimum(self.V[r, c], params.lost)
        on = (xy[..., 0] >= 0) & (xy[..., 0] <= w) & (xy[..., 1] >= 0) & (xy[..., 1] <= h)
        return np.where(on, v, np.where(in_bin(xy, table_size, params), 0.0, params.lost))


def edge_frame(target, table_size) -> tuple[np.ndarray, np.ndarray]:
    """Outward normal and tangent (unit, table frame) of the table edge nearest ``target``."""
    x, y = target
    w, h = table_size
    normals = [((0.0, -1.0), abs(y)), ((1.0, 0.0), abs(x - w)), ((0.0, 1.0), abs(y - h)), ((-1.0, 0.0), abs(x))]
    n = np.array(min(normals, key=lambda nd: nd[1])[0])
    return n, np.array([-n[1], n[0]])


def in_bin(xy: np.ndarray, table_size, params: BinParams) -> np.ndarray:
    """Whether points (..., 2) lie past the bin's edge within ``half_span`` of its opening."""
    n, t = edge_frame(params.target, table_size)
    rel = np.asarray(xy, float) - np.asarray(params.target, float)
    return (rel @ n > 0.0) & (np.abs(rel @ t) <= params.half_span)


def _push(p: np.ndarray, phi: float, step: float, params: BinParams) -> tuple[float, float, float, float]:
    """The wipe that moves a crumb at ``p`` by ``step`` along ``phi``: from ``run_up`` behind it to
    where the pad's front leaves it."""
    d = np.array([np.cos(phi), np.sin(phi)])
    start = p - params.run_up * d
    return float(start[0]), float(start[1]), float(phi % (2 * np.pi)), float(params.run_up + step - params.lead)


def _as_executed(push, table_size, params: BinParams):
    """The push as wipe_trajopt executes it (:func:`onto_table`): the pad's width on the table, and
    where it lands its length."""
    return onto_table(push, table_size, params.pad_half_width, params.pad_half_length)


def _moves(p: np.ndarray, table_size, params: BinParams):
    """(push, where the crumb at ``p`` ends) of every push that keeps its start on the table, as
    wipe_trajopt executes it (:func:`_as_executed`) and only where its band still sweeps ``p``:
    the ``steps`` and, toward the bin's edge, the step that carries it 5 cm past the edge; each
    from ``p`` and, where a push through ``p`` misses it once kept on the table, shifted across by
    ``offsets`` (a crumb in a corner is swept by the pad's side)."""
    n, _ = edge_frame(params.target, table_size)
    w, h = table_size
    for phi in np.arange(params.directions) * 2 * np.pi / params.directions:
        d = np.array([np.cos(phi), np.sin(phi)])
        across = np.array([-d[1], d[0]])
        steps = list(params.steps)
        if d @ n > params.over_edge_cos:
            edge = np.asarray(params.target, float) @ n
            steps.append((edge - p @ n) / (d @ n) + 0.05)
        for step in steps:
            for offset in (0.0,) + tuple(o * s for o in params.offsets for s in (1.0, -1.0)):
                start = p - params.run_up * d + offset * across
                if not (0.0 <= start[0] <= w and 0.0 <= start[1] <= h):
                    continue
                push = _push(p + offset * across, phi, step, params)
                x, y, _, length = _as_executed(push, table_size, params)
                rel = p - np.array([x, y])
                if (
                    abs(rel @ across) > params.pad_half_width - params.cover
                    or rel @ d < params.pad_half_length - 1e-9
                    or length < 0.02
                ):
                    continue  # the push as executed lands on this crumb or leaves it behind or beside the pad
                yield push, p + step * d
                break


def cost_to_go(table_size, params: BinParams, reach: Feasible | None = None) -> CostToGo:
    """Breadth-first back from the bin: level k holds the cells with a reachable push to level
    k - 1 (level 0: the bin); each push is tested for reach once (``reach`` None: all reachable)."""
    reach = reach or (lambda wipe: True)
    w, h = table_size
    rows, cols = int(round(h / params.cell)), int(round(w / params.cell))
    V = np.full((rows, cols), np.inf)
    out = CostToGo(V, params.cell)
    centre = {
        (r, c): np.array([(c + 0.5) * params.cell, (r + 0.5) * params.cell]) for r in range(rows) for c in range(cols)
    }

    def level_of(q) -> float:
        if 0.0 <= q[0] <= w and 0.0 <= q[1] <= h:
            return V[min(int(q[1] / params.cell), rows - 1), min(int(q[0] / params.cell), cols - 1)]
        return 0.0 if in_bin(q, table_size, params) else np.inf

    level = 0
    while True:
        level += 1
        new = []
        for rc, p in centre.items():
            if np.isfinite(V[rc]):
                continue
            found = []
            for wipe, q in _moves(p, table_size, params):
                if level_of(q) == level - 1:
                    out.tests += 1
                    if reach(wipe):
                        found.append(wipe)
            if found:
                new.append(rc)
                out.pushes[rc] = found
        if not new:
            return out
        for rc in new:
            V[rc] = level


def escape_pushes(rc, field: CostToGo, table_size, params: BinParams, reach: Feasible) -> list:
    """The reachable pushes out of cell ``rc`` that the cost-to-go has none for: every direction,
    ``escape_steps`` long, from ``run_up`` behind its centre shifted across by ``escape_offsets``
    (tested once per cell and kept in ``field.escapes``). Where they leave the crumbs is for the
    rollouts to judge."""
    if rc not in field.escapes:
        w, h = table_size
        centre = (np.array(rc[::-1], float) + 0.5) * field.cell
        found = []
        for phi in np.arange(params.directions) * 2 * np.pi / params.directions:
            across = np.array([-np.sin(phi), np.cos(phi)])
            for offset in sorted({o * s for o in params.escape_offsets for s in (1.0, -1.0)}):
                for step in params.escape_steps:
                    push = _push(centre + offset * across, phi, step, params)
                    if not (0.0 <= push[0] <= w and 0.0 <= push[1] <= h):
                        break  # the start is off the table at every step
                    field.tests += 1
                    if reach(push):
                        found.append(push)
        field.escapes[rc] = found
    return field.escapes[rc]


def pushable(field: CostToGo, table_size, params: BinParams, reach: Feasible) -> np.ndarray:
    """(rows, cols) bool over the cost-to-go's cells: a crumb there can be pushed at all (the cell
    has a level or an escape push); the rest lie where no reachable push gets behind them."""
    ok = np.isfinite(field.V)
    for r, c in zip(*np.nonzero(~ok)):
        ok[r, c] = bool(escape_pushes((int(r), int(c)), field, table_size, params, reach))
    return ok


def _extended(wipe, pile: np.ndarray, table_size, params: BinParams):
    """The push started ``run_up`` behind the rearmost crumb (within 0.3 m) in its band, to the
    same end: it carries along what lies just behind its cell. None when that is the push itself."""
    x, y, phi, length = wipe
    d = np.array([np.cos(phi), np.sin(phi)])
    start, end = np.array([x, y]), np.array([x, y]) + length * d
    rel = pile - start
    behind = rel @ d
    band = (np.abs(rel @ np.array([-d[1], d[0]])) <= params.pad_half_width) & (behind < 0) & (behind >= -0.3)
    if not band.any():
        return None
    new = start + (behind[band].min() - params.run_up) * d
    w, h = table_size
    if not (0.0 <= new[0] <= w and 0.0 <= new[1] <= h):
        return None
    return float(new[0]), float(new[1]), float(phi), float(np.linalg.norm(end - new))


def next_push(
    mask: np.ndarray,
    table_size,
    params: BinParams = BinParams(),
    reach: Feasible | None = None,
    avoid: Feasible | None = None,
    field: CostToGo | None = None,
    sde: SDEParams | None = None,
    rng: np.random.Generator | None = None,
) -> tuple[tuple[float, float, float, float], str]:
    """The next push of the crumbs in ``mask`` toward the bin and what it is ("over the edge" when
    its rollouts put crumbs in the bin, else "staging"); raises NoPush when no reachable push
    lowers their mean cost-to-go by ``min_gain``.

    Candidates: the cost-to-go's pushes from every cell holding dirt, each also started behind the
    crumbs just behind it (when reachable), and from a dirty cell it has none for its
    :func:`escape_pushes`; those allowed by ``avoid``, moved as wipe_trajopt moves a
    wipe to keep the pad's width on the table; each is rolled out through eq. (1) (``sde``: the
    crumbs' parameters) and scored by the crumbs' mean cost-to-go after it."""
    reach = reach or (lambda wipe: True)
    sde = sde or SDEParams.for_task("crumbs", table_w=float(table_size[0]), table_h=float(table_size[1]))
    rng = rng or np.random.default_rng(0)
    field = field or cost_to_go(table_size, params, reach)
    pile = dirty_pixel_centres(mask, table_size)
    if len(pile) == 0:
        raise NoPush("the mask has no dirty pixel: nothing to push into the bin")
    rows, cols = field.V.shape
    cells = {(min(int(y / field.cell), rows - 1), min(int(x / field.cell), cols - 1)) for x, y in pile}
    candidates = []
    for rc in sorted(cells):
        if rc not in field.pushes:  # no level here: any reachable push out of it may help
            candidates += escape_pushes(rc, field, table_size, params, reach)
        for wipe in field.pushes.get(rc, []):
            longer = _extended(wipe, pile, table_size, params)
            candidates += ([longer] if longer is not None and reach(longer) else []) + [wipe]
            for shift in params.shifts:  # the same push beside the cell's centre: the pile's side in the band
                across = shift * np.array([-np.sin(wipe[2]), np.cos(wipe[2]), 0.0, 0.0])
                candidates += [w for w in (tuple(np.add(wipe, across)), tuple(np.subtract(wipe, across))) if reach(w)]
    # scored, avoided and sent as wipe_trajopt executes them: the pad's width on the table, its length where it lands
    executed = {tuple(map(float, _as_executed(c, table_size, params))) for c in candidates}
    candidates = sorted(c for c in executed if c[3] >= 0.02 and (avoid is None or avoid(c)))
    centre = pile.mean(axis=0)
    where = f"the crumbs at ({centre[0]:.2f}, {centre[1]:.2f}) m"
    if not candidates:
        raise NoPush(
            f"no reachable push toward the bin at {params.target} for {where} "
            f"(cost-to-go {np.min(field.of(pile, table_size, params)):.0f}+ pushes; "
            f"{field.tests} pushes tested for reach)"
        )
    pos, absent, _ = sample_particles(mask[None], params.rollouts, rng, sde)
    M, n = pos.shape[1], pos.shape[2]
    C = len(candidates)
    s = np.broadcast_to(pos[0][None], (C, M, n, 2)).reshape(-1, n, 2).copy()
    z = np.broadcast_to(absent[0][None], (C, M, n)).reshape(-1, n).copy()
    a = np.repeat(np.asarray(candidates, float) + [0.0, 0.0, 0.0, params.plow], M, axis=0)
    s1, z1 = simulate_wipe_batch(s, z, a, sde, rng)
    keep = ~z1.reshape(C, M, n)  # absorbed or padding: gone
    v = field.of(s1.reshape(C, M, n, 2), table_size, params)
    score = np.sum(np.where(keep, v, 0.0), axis=-1).mean(axis=1) / max(int(np.sum(~absent[0])), 1)
    now = float(np.mean(field.of(pos[0][~absent[0]], table_size, params)))
    # The field's verdicts were cached for boxes within 5 cm of today's, and a push near a chair
    # flips with the perceived box's 1-2 cm jitter: the best push is tested again, as sent, now.
    order = [int(i) for i in np.argsort(score, kind="stable") if score[i] <= now - params.min_gain]
    best = next((i for i in order if reach(candidates[i])), None)
    if best is None:
        lowest = f"{score[order[0]]:.2f} (out of reach now)" if order else f"{np.min(score):.2f}"
        raise NoPush(
            f"no reachable push brings {where} closer to the bin at {params.target}: the best of "
            f"{C} lowers their mean cost-to-go from {now:.2f} to {lowest} pushes"
        )
    binned = np.mean(np.sum(in_bin(s1.reshape(C, M, n, 2)[best], table_size, params) & keep[best], axis=-1))
    return candidates[best], ("over the edge" if binned >= 1.0 else "staging")
