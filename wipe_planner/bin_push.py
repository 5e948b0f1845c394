"""The crumbs task's last stage (paper §VI: "we compute a wiping trajectory to a bin once all crumbs
are closely together"): the gathered pile is pushed over the table edge beside the bin, one push
at a time, each re-planned on a fresh mask and each one the robot reaches.

A pile at the table's centre is at the edge of the arm's reach, and the bin stands where the base
cannot, so one straight push from the centre into the bin is rarely reachable. :func:`next_push`
returns the push over the edge when the pile lies in front of the bin opening and that push is
reachable (the pad centred on the opening: what lies beside it stays on the table for the next
push); otherwise a staging push (any direction, a few lengths) that brings the pile closest to
a point from which the push over the edge is reachable.

Wipes are (x, y, theta, length) in the table frame (m, rad), as everywhere in the planner.
"""

from __future__ import annotations

import heapq
import itertools
from dataclasses import dataclass
from typing import Callable

import numpy as np

from wipe_planner.mission import dirty_pixel_centres

Feasible = Callable[[tuple[float, float, float, float]], bool]


class NoPush(ValueError):
    """No reachable push brings the pile closer to the bin; the message says why."""


@dataclass(frozen=True)
class BinParams:
    target: tuple[float, float] = (0.22, 1.0)
    """table-frame point (m) on the edge beside the bin: the middle of the bin's opening"""
    half_span: float = 0.08
    """the pile is pushed over the edge once its centroid lies within this (m) of the target along the edge"""
    pad_half_width: float = 0.15
    """half the pad's width across the wipe (m): the band in front of the opening that a push sweeps"""
    run_up: float = 0.10
    """a push starts this far (m) behind the pile's rearmost dirty pixel"""
    lead: float = 0.025
    """the pushed crumbs end this far (m) ahead of the pad's centre (half the pad along the wipe)"""
    steps: tuple[float, ...] = (0.10, 0.20, 0.30, 0.45)
    """how far (m) a staging push moves the pile"""
    directions: int = 16
    """directions of the staging pushes, evenly spread"""
    margin: float = 0.10
    """a staging push leaves the pile's centre this far (m) inside the table"""
    depths: tuple[float, ...] = (0.10, 0.20, 0.30, 0.40, 0.50, 0.60)
    """pile depths (m, from the bin's edge) in front of the opening that the search heads for"""
    min_progress: float = 0.03
    """a staging push must bring the pile this much (m) closer to a reachable push over the edge"""


def edge_frame(target, table_size) -> tuple[np.ndarray, np.ndarray]:
    """Outward normal and tangent (unit, table frame) of the table edge nearest ``target``."""
    x, y = target
    w, h = table_size
    normals = [((0.0, -1.0), abs(y)), ((1.0, 0.0), abs(x - w)), ((0.0, 1.0), abs(y - h)), ((-1.0, 0.0), abs(x))]
    n = np.array(min(normals, key=lambda nd: nd[1])[0])
    return n, np.array([-n[1], n[0]])


def over_edge(pile: np.ndarray, table_size, params: BinParams) -> tuple[float, float, float, float] | None:
    """The push (normal to the bin's edge, the pad centred on the opening) that sweeps what lies
    in front of the opening of the pile (n, 2) over the edge into the bin, its pad ending on the
    edge; None when the pile's centroid lies farther than ``half_span`` from the opening's middle."""
    n, t = edge_frame(params.target, table_size)
    target = np.asarray(params.target, float)
    along = (pile - target) @ t
    if abs(along.mean()) > params.half_span:
        return None
    in_band = np.abs(along) <= params.pad_half_width
    swept = pile[in_band] if in_band.any() else pile
    depth = float(np.max((target - swept) @ n)) + params.run_up   # from the edge to the start
    depth = min(depth, float(abs(np.asarray(table_size) @ n)))
    start = target - n * depth
    return float(start[0]), float(start[1]), float(np.arctan2(n[1], n[0]) % (2 * np.pi)), depth


def pushes(pile: np.ndarray, centre: np.ndarray, table_size, params: BinParams):
    """The staging pushes of a pile (n, 2) with centroid ``centre``: (the centroid after, the push),
    each starting ``run_up`` behind the pile and leaving it ``margin`` inside the table."""
    size = np.asarray(table_size, float)
    for phi in np.arange(params.directions) * 2 * np.pi / params.directions:
        d = np.array([np.cos(phi), np.sin(phi)])
        rear = float(np.max((centre - pile) @ d)) + params.run_up
        start = centre - rear * d
        if np.any(start < 0.0) or np.any(start > size):
            continue
        for step in params.steps:
            after = centre + step * d
            if np.all(after >= params.margin) and np.all(after <= size - params.margin):
                yield after, (float(start[0]), float(start[1]), float(phi), float(rear + step - params.lead))


def next_push(mask: np.ndarray, table_size, params: BinParams = BinParams(),
              feasible: Feasible | None = None, budget: int = 600) -> tuple[tuple[float, float, float, float], str]:
    """The next push of the pile in ``mask`` toward the bin and what it is ("over the edge" or
    "staging"); raises NoPush when none is found within ``budget`` calls of ``feasible`` (the
    reachability test; None: every push is reachable).

    Staging pushes are searched (A*, fewest pushes) over the pile's centroid, the pile moving as a
    rigid shape by each push's step, until a pile position from which the push over the edge is
    reachable; the first push of that sequence is returned."""
    feasible = feasible or (lambda wipe: True)
    pile = dirty_pixel_centres(mask, table_size)
    if len(pile) == 0:
        raise NoPush("the mask has no dirty pixel: nothing to push into the bin")
    centre = pile.mean(axis=0)
    shape = pile - centre
    calls = [0]

    def reachable(wipe) -> bool:
        calls[0] += 1
        return feasible(wipe)

    def final(c):
        wipe = over_edge(shape + c, table_size, params)
        return wipe if wipe is not None and reachable(wipe) else None

    wipe = final(centre)
    if wipe is not None:
        return wipe, "over the edge"
    n, _ = edge_frame(params.target, table_size)
    goals = np.array([np.asarray(params.target, float) - n * depth for depth in params.depths])

    def h(c) -> float:  # pushes still needed, at least
        return float(np.min(np.linalg.norm(goals - c, axis=1))) / max(params.steps)

    def cell(c):
        return tuple(np.round(c / 0.05).astype(int))

    queue, tie, seen = [], itertools.count(), {cell(centre)}
    for after, push in pushes(pile, centre, table_size, params):
        heapq.heappush(queue, (1 + h(after), 1, next(tie), after, push, push))
    while queue and calls[0] < budget:
        _, g, _, c, first, push = heapq.heappop(queue)
        if cell(c) in seen or not reachable(push):
            continue
        seen.add(cell(c))
        if final(c) is not None:
            return first, "staging"
        for after, nxt in pushes(shape + c, c, table_size, params):
            if cell(after) not in seen:
                heapq.heappush(queue, (g + 1 + h(after), g + 1, next(tie), after, first, nxt))
    why = "the search gave up" if queue else "no sequence of reachable pushes leads there"
    raise NoPush(f"no reachable push over the edge at {params.target} for the pile at ({centre[0]:.2f}, "
                 f"{centre[1]:.2f}) m: {why} after {calls[0]} reachability tests")
