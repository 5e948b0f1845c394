"""The executive's decisions, free of ROS: when is the table clean, what is the metric of a perceived
mask, and the last wipe of the crumbs task that pushes the gathered pile into the bin (paper §VI:
"we compute a wiping trajectory to a bin once all crumbs are closely together").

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


def crumbs_spread(mask: np.ndarray, table_size: tuple[float, float]) -> float:
    """Eq. (2) read on a mask: mean distance (m) of the dirty pixels to the table centre (0 if clean)."""
    p = dirty_pixel_centres(mask, table_size)
    if len(p) == 0:
        return 0.0
    return float(np.linalg.norm(p - np.asarray(table_size) / 2.0, axis=1).mean())


def mask_metric(task: str, mask: np.ndarray, table_size: tuple[float, float]) -> float:
    """The paper's metric of the task: crumbs, the eq. (2) spread (m); spills, the dirty pixels."""
    if task == "crumbs":
        return crumbs_spread(mask, table_size)
    if task == "spills":
        return float(np.count_nonzero(mask))
    raise ValueError(f"unknown task {task!r}; expected one of {TASKS}")


@dataclass(frozen=True)
class CleanCriterion:
    """When the task is done (paper §VI).

    spills: no dirty pixel is left. crumbs: every dirty pixel lies within `crumbs_radius` of the
    table centre (the paper equates its eq. (2) threshold of 0.02 with "all particles within a 15 cm
    radius"; a perceived, inflated mask is read with the radius, which is what can be observed).
    """

    crumbs_radius: float = 0.15
    # Perception noise: this many stray dirty pixels still count as clean.
    tolerance_px: int = 0

    def done(self, task: str, mask: np.ndarray, table_size: tuple[float, float]) -> bool:
        if task == "spills":
            return int(np.count_nonzero(mask)) <= self.tolerance_px
        if task == "crumbs":
            p = dirty_pixel_centres(mask, table_size)
            outside = np.linalg.norm(p - np.asarray(table_size) / 2.0, axis=1) > self.crumbs_radius
            return int(outside.sum()) <= self.tolerance_px
        raise ValueError(f"unknown task {task!r}; expected one of {TASKS}")


def bin_push_wipe(mask: np.ndarray, table_size: tuple[float, float], target: tuple[float, float],
                  run_up: float = 0.15) -> tuple[float, float, float, float] | None:
    """A wipe (x, y, theta, length) that starts `run_up` behind the gathered pile and pushes it to
    `target`, the table-frame point on the edge beside the bin. None when the mask is clean."""
    p = dirty_pixel_centres(mask, table_size)
    if len(p) == 0:
        return None
    pile = p.mean(axis=0)
    d = np.asarray(target, float) - pile
    if np.linalg.norm(d) < 1e-6:
        raise ValueError("the pile already lies on the bin target")
    d /= np.linalg.norm(d)
    start = np.clip(pile - run_up * d, 0.0, np.asarray(table_size, float))
    length = float(np.linalg.norm(np.asarray(target, float) - start))
    return float(start[0]), float(start[1]), float(np.arctan2(d[1], d[0]) % (2 * np.pi)), length
