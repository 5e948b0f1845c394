"""The executive's decisions, free of ROS: when is the table clean and what is the metric of a
perceived mask (the push of gathered crumbs into the bin is :mod:`wipe_planner.bin_push`).

Masks follow DESIGN.md: 64x64 uint8, pixel (r, c) covers x in [c w/64, (c+1) w/64), y in
[r h/64, (r+1) h/64) of the table frame; 255 = dirty.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TASKS = ("crumbs", "spills")


def dirty_pixel_centres(mask: np.ndarray, table_size: tuple[float, float]) -> np.ndarray:
    """(n, 2) table-frame coordinates (m) of the centres of the dirty pixels."""
    rows, cols = np.nonzero(mask > 0)
    w, h = table_size
    return np.stack([(cols + 0.5) * w / mask.shape[1], (rows + 0.5) * h / mask.shape[0]], axis=1)


def _mean_squared_distance(mask: np.ndarray, table_size, centre=None) -> float:
    """Mean squared distance (m²) of the dirty pixel centres to ``centre`` (None: their centroid); 0 if clean."""
    p = dirty_pixel_centres(mask, table_size)
    if len(p) == 0:
        return 0.0
    return float(np.sum((p - (p.mean(axis=0) if centre is None else centre)) ** 2, axis=1).mean())


def crumbs_error(mask: np.ndarray, table_size: tuple[float, float]) -> float:
    """Eq. (2) read on a mask: mean squared distance (m²) of the dirty pixel centres to the table
    centre, the reading of wipe_sim.env (there over particles, here over what can be seen); 0 if clean."""
    return _mean_squared_distance(mask, table_size, np.asarray(table_size) / 2.0)


def pile_spread(mask: np.ndarray, table_size) -> float:
    """Eq. (2) about the pile instead of the table centre: the dirty pixel centres' mean squared
    distance (m²) to their own centroid (0 if clean)."""
    return _mean_squared_distance(mask, table_size)


def gathered_share(mask: np.ndarray, table_size, radius: float) -> float:
    """Share of the dirty pixels within ``radius`` (m) of their median point (1 if clean): how much
    of the dirt forms one pile, whatever lies apart from it."""
    p = dirty_pixel_centres(mask, table_size)
    if len(p) == 0:
        return 1.0
    return float(np.mean(np.hypot(*(p - np.median(p, axis=0)).T) <= radius))


def mask_metric(task: str, mask: np.ndarray, table_size: tuple[float, float]) -> float:
    """The paper's metric of the task: crumbs, the eq. (2) error (m²); spills, the dirty pixels."""
    if task == "crumbs":
        return crumbs_error(mask, table_size)
    if task == "spills":
        return float(np.count_nonzero(mask))
    raise ValueError(f"unknown task {task!r}; expected one of {TASKS}")


@dataclass(frozen=True)
class CleanCriterion:
    """When the task is done (paper §VI).

    spills: no dirty pixel is left (beyond `tolerance_px`). crumbs: the eq. (2) error of the mask
    is below `crumbs_done_error` (0.02 m², an RMS distance of 14 cm: the paper's "all particles
    within a 15 cm radius"), the termination rule the policy was trained with (wipe_sim.env).
    """

    crumbs_done_error: float = 0.02
    """Crumbs are gathered when the mask's eq. (2) error is below this (m²)."""
    tolerance_px: int = 0
    """Spills: this many stray dirty pixels still count as clean (perception noise)."""

    def done(self, task: str, mask: np.ndarray, table_size: tuple[float, float]) -> bool:
        if task == "spills":
            return int(np.count_nonzero(mask)) <= self.tolerance_px
        if task == "crumbs":
            return crumbs_error(mask, table_size) < self.crumbs_done_error
        raise ValueError(f"unknown task {task!r}; expected one of {TASKS}")
