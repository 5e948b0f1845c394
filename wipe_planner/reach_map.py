"""Which pixels of the table's dirt mask the pad can wipe at all, given the obstacles: the pad's
centre on a grid point that a free base pose beside the table reaches (the test the planner
makes of its wipes, ``wipe_trajopt.reference.reachable``), and every pixel within the pad's half
width of such a point (the pad turns about its centre)."""

from __future__ import annotations

from typing import Callable

import numpy as np

Reaches = Callable[[tuple[float, float, float, float]], bool]
"""a wipe (x, y, theta, length) in the table frame -> whether a free base pose reaches it"""


def reach_map(reaches: Reaches, table_size, pad_half_width: float, cells: int = 16, size: int = 64) -> np.ndarray:
    """(size, size) bool, row = y, col = x: the pixels the pad covers from some grid point of a
    ``cells`` x ``cells`` grid over the table that ``reaches`` accepts (a wipe of length 0 there)."""
    w, h = (float(v) for v in table_size)
    gx, gy = (np.arange(cells) + 0.5) / cells * w, (np.arange(cells) + 0.5) / cells * h
    points = np.array([(x, y) for y in gy for x in gx if reaches((float(x), float(y), 0.0, 0.0))])
    if not len(points):
        return np.zeros((size, size), bool)
    px, py = (np.arange(size) + 0.5) / size * w, (np.arange(size) + 0.5) / size * h
    pixels = np.stack(np.meshgrid(px, py), axis=-1).reshape(-1, 2)  # row-major: y rows, x columns
    nearest = np.min(np.linalg.norm(pixels[:, None, :] - points[None], axis=-1), axis=1)
    return (nearest <= pad_half_width).reshape(size, size)


def out_of_reach(mask: np.ndarray, reach: np.ndarray | None) -> np.ndarray:
    """The dirty pixels of ``mask`` (255 = dirty) outside ``reach`` (None: none are)."""
    dirty = np.asarray(mask) > 0
    return np.zeros_like(dirty) if reach is None else dirty & ~np.asarray(reach, bool)
