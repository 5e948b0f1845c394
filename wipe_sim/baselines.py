"""Hand-written wiping policies to compare the RL policies against (paper §VI, issue 3).

Each takes only what a deployed policy sees, the 64x64 ``mono8`` dirt mask of DESIGN.md (255 =
dirty; the perceived mask or o(s)), never the particles, and returns a wipe (x, y, theta, length)
in the ``table`` frame. ``reset()`` starts a new episode. Dirt is located at the centres of the
dirty pixels. None of them plans a wipe that pushes dirt over a table edge: a wipe starts on the
table (``margin`` = 1 cm inside its edges; the wiper may overhang there) and ends where the whole
wiper lies on the table, so pushed dirt moves between two points of the table.

- :class:`CenterBaseline` (the paper's baseline): wipe i runs toward the table centre c in the
  direction θ_i = i π/4 (so it comes from the eight compass directions in turn). It starts at the
  table's edge, c − r (cos θ_i, sin θ_i) with r the distance from c to the edge (less ``margin``)
  in direction −θ_i, and ends at c: length ℓ_i = r. The mask is not looked at.
- :class:`CovarianceBaseline` (the paper's second baseline): wipe along the principal axis e of the
  dirty pixels' covariance (largest eigenvalue σ₁²), oriented toward the table centre, from
  half a wiper behind μ − 2σ₁ e to μ + 2σ₁ e (the ±2σ extent of the dirt along e), cut to the table;
  where the wiper fits nowhere on that line (it runs along an edge), from μ toward the centre.
- :class:`GreedyBaseline` (the strong heuristic of issue 3): wipe from half a wiper behind the dirty
  pixel farthest from the centre straight to the centre. Once all dirt lies within ``gathered``
  (20 cm) of the centre the wipe goes on ``overshoot`` (20 cm) past it, so that the gathered dirt
  stays under the wiper long enough to be absorbed. The same rule serves both tasks: gathered
  crumbs have (nearly always) met the goal by then, while a spill piled at the centre needs
  wiping through (a crumbs-only variant needs a median of 13 wipes for spills instead of 7).

An empty mask gives the no-op wipe (w̄/2, h̄/2, 0, 0).
"""

from __future__ import annotations

import math

import numpy as np

from wipe_sim.sde import SDEParams


def dirty_points(mask: np.ndarray, params: SDEParams) -> np.ndarray:
    """Table-frame centres (N, 2) of the dirty pixels of an (H, W) or (1, H, W) mask (64 x 64 in
    DESIGN.md; pixel (r, c) covers x ∈ [c w̄/W, (c+1) w̄/W), y ∈ [r h̄/H, (r+1) h̄/H))."""
    mask = np.asarray(mask)
    if mask.ndim == 3 and mask.shape[0] == 1:
        mask = mask[0]
    if mask.ndim != 2 or mask.size == 0:
        raise ValueError(f"a dirt mask is an (H, W) or (1, H, W) image, got shape {mask.shape}")
    rows, cols = np.nonzero(mask)
    h, w = mask.shape
    return np.column_stack([(cols + 0.5) * params.table_w / w, (rows + 0.5) * params.table_h / h])


def _ray(p: np.ndarray, d: np.ndarray, params: SDEParams, margin: float) -> float:
    """Largest r >= 0 with p + r d inside the table shrunk by ``margin`` (0 if p is outside it)."""
    r = math.inf
    for k, size in ((0, params.table_w), (1, params.table_h)):
        if d[k] > 1e-12:
            r = min(r, (size - margin - p[k]) / d[k])
        elif d[k] < -1e-12:
            r = min(r, (p[k] - margin) / -d[k])
    return max(r, 0.0)


def _fit(p: np.ndarray, d: np.ndarray, params: SDEParams, margin: float) -> tuple[float, float]:
    """Interval [lo, hi] of r for which the wiper centred at p + r d, oriented along d, lies on the
    table ``margin`` inside its edges (lo > hi when it never does)."""
    n = np.array([-d[1], d[0]])
    ha, hb = params.wiper_along / 2, params.wiper_across / 2
    lo, hi = -math.inf, math.inf
    for sa, sb in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
        corner = p + sa * ha * d + sb * hb * n
        for k, size in ((0, params.table_w), (1, params.table_h)):
            a, b = (margin - corner[k], size - margin - corner[k])  # a <= r d_k <= b
            if abs(d[k]) < 1e-12:
                if a > 0 or b < 0:
                    return math.inf, -math.inf
            elif d[k] > 0:
                lo, hi = max(lo, a / d[k]), min(hi, b / d[k])
            else:
                lo, hi = max(lo, b / d[k]), min(hi, a / d[k])
    return lo, hi


def _wipe(start: np.ndarray, theta: float, length: float) -> tuple[float, float, float, float]:
    return float(start[0]), float(start[1]), float(theta % (2 * math.pi)), float(max(length, 0.0))


class _MaskPolicy:
    """Shared set-up: table geometry and the no-op wipe."""

    def __init__(self, params: SDEParams | None = None, margin: float = 0.01):
        self.params = params or SDEParams()
        self.margin = margin
        self.centre = np.array([self.params.table_w / 2, self.params.table_h / 2])

    def reset(self) -> None:
        """Start a new episode (the stateless baselines have nothing to forget)."""

    def _noop(self):
        return _wipe(self.centre, 0.0, 0.0)

    def _along(self, p: np.ndarray, d: np.ndarray, back: float, ahead: float):
        """Wipe along d from p − back d to p + ahead d: the start is kept on the table, the end where
        the whole wiper lies on it (``ahead`` moved into the interval where it fits). Pushed dirt
        then moves on a segment between two points of the (convex) table: none goes over an edge."""
        lo, hi = _fit(p, d, self.params, self.margin)  # non-empty on every line through the centre
        ahead = min(max(ahead, lo), hi)
        back = min(back, _ray(p, -d, self.params, self.margin), self.params.L - ahead)  # ℓ <= L
        return _wipe(p - back * d, math.atan2(d[1], d[0]), max(back + ahead, 0.0))

    def _toward_centre(self, point: np.ndarray, extra: float = 0.0):
        """Wipe from half a wiper behind ``point`` to the centre and ``extra`` beyond: ``point`` and
        all dirt no farther from the centre in the wiper's band lie ahead of its back edge."""
        d = self.centre - point
        dist = float(np.linalg.norm(d))
        d = d / dist if dist > 1e-9 else np.array([1.0, 0.0])
        return self._along(self.centre, d, dist + self.params.wiper_along / 2, extra)


class CenterBaseline(_MaskPolicy):
    """Paper §VI: wipe to the table centre, the direction rotating by π/4 each wipe."""

    def __init__(self, params: SDEParams | None = None, margin: float = 0.01, step: float = math.pi / 4):
        super().__init__(params, margin)
        self.step = step
        self.i = 0

    def reset(self) -> None:
        self.i = 0

    def act(self, mask: np.ndarray):
        theta = self.i * self.step
        self.i += 1
        return self._along(self.centre, np.array([math.cos(theta), math.sin(theta)]), math.inf, 0.0)


class CovarianceBaseline(_MaskPolicy):
    """Paper §VI: wipe along the direction of largest covariance of the dirt."""

    def act(self, mask: np.ndarray):
        pts = dirty_points(mask, self.params)
        if len(pts) == 0:
            return self._noop()
        mu = pts.mean(axis=0)
        cov = np.cov(pts.T) if len(pts) > 1 else np.zeros((2, 2))
        evals, evecs = np.linalg.eigh(cov)
        e = evecs[:, -1]
        if np.dot(self.centre - mu, e) < 0:  # toward the centre
            e = -e
        lo, hi = _fit(mu, e, self.params, self.margin)
        if lo > hi:  # the wiper fits nowhere on that line (it runs along an edge)
            return self._toward_centre(mu)
        two_sigma = 2 * math.sqrt(max(evals[-1], 0.0))
        return self._along(mu, e, two_sigma + self.params.wiper_along / 2, two_sigma)


class GreedyBaseline(_MaskPolicy):
    """Strong heuristic: from the dirty pixel farthest from the centre straight to the centre; once
    all dirt lies within ``gathered`` of the centre, ``overshoot`` past it."""

    def __init__(
        self, params: SDEParams | None = None, margin: float = 0.01, overshoot: float = 0.2, gathered: float = 0.2
    ):
        super().__init__(params, margin)
        self.overshoot, self.gathered = overshoot, gathered

    def act(self, mask: np.ndarray):
        pts = dirty_points(mask, self.params)
        if len(pts) == 0:
            return self._noop()
        dist = np.linalg.norm(pts - self.centre, axis=1)
        far = pts[np.argmax(dist)]
        return self._toward_centre(far, self.overshoot if dist.max() < self.gathered else 0.0)
