"""Figures of the particle model and its scenes, written as PNG files.

    python -m wipe_sim.figures fig3 --out out/fig3.png      # paper Fig. 3: one wipe, three (λ, α)
    python -m wipe_sim.figures scenes --out out/scenes.png  # initial states: Fig. 6 and Fig. 8 kinds

Fig. 3 shows the initial state and the state after the same wipe for (λ, α) = (0, 0) (crumbs
pushed), (0, 0.05) (a spill pushed that spreads below the wiper) and (5, 0.05) (a spill partly
absorbed). As in the paper the particles on the table are drawn as a density, their histogram
convolved with a Gaussian filter (dirt in black); the region the wiper swept is marked in green.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (after choosing the headless backend)
import numpy as np  # noqa: E402
from matplotlib.patches import Polygon  # noqa: E402
from scipy.ndimage import gaussian_filter  # noqa: E402

from wipe_sim.scenes import sample_scenes  # noqa: E402
from wipe_sim.sde import SDEParams, simulate_wipe_batch  # noqa: E402

FIG3_SETTINGS = ((0.0, 0.0), (0.0, 0.05), (5.0, 0.05))  # (λ, α) of Fig. 3 (2)-(4)


def density(
    positions: np.ndarray, absorbed: np.ndarray, params: SDEParams, res: int = 256, blur_px: float = 2.5
) -> np.ndarray:
    """Gaussian-filtered histogram (res, res) of the particles on the table (row = y)."""
    keep = ~absorbed
    hist, _, _ = np.histogram2d(
        positions[keep, 1], positions[keep, 0], bins=res, range=[[0, params.table_h], [0, params.table_w]]
    )
    return gaussian_filter(hist, blur_px)


def swept_region(action, params: SDEParams) -> np.ndarray:
    """Corners (4, 2) of the area the wiper covers during a wipe: its rectangle swept from p to
    p + ℓ (cos θ, sin θ)."""
    x, y, theta, length = action
    d = np.array([np.cos(theta), np.sin(theta)])
    n = np.array([-d[1], d[0]])
    ha, hb = params.wiper_along / 2, params.wiper_across / 2
    return np.array([(x, y) + u * d + w * n for u, w in ((-ha, -hb), (length + ha, -hb), (length + ha, hb), (-ha, hb))])


def _show(ax, img, params, title, scale=None):
    """Dirt in black, saturated at ``scale`` (default: the image's own maximum)."""
    ax.imshow(
        -img,
        cmap="gray",
        vmin=-(scale or img.max() or 1.0),
        vmax=0,
        origin="lower",
        extent=(0, params.table_w, 0, params.table_h),
    )
    ax.set_title(title, fontsize=9)
    ax.set_xticks([])
    ax.set_yticks([])


def fig3(out: Path, seed: int = 0, n_particles: int = 1000, action=(0.25, 0.5, 0.0, 0.45)) -> Path:
    """Paper Fig. 3: one wipe of the same initial state under the three (λ, α) settings."""
    rng = np.random.default_rng(seed)
    base = SDEParams()
    pos0 = rng.normal((0.5, 0.5), (0.12, 0.08), (n_particles, 2)).clip(0.01, 0.99)
    fig, axes = plt.subplots(1, 4, figsize=(12, 3.3))
    img0 = density(pos0, np.zeros(n_particles, bool), base)
    _show(axes[0], img0, base, "(1) initial state")
    for ax, (k, (lam, alpha)) in zip(axes[1:], enumerate(FIG3_SETTINGS, start=2)):
        p = SDEParams(lam=lam, alpha=alpha)
        pos, ab = simulate_wipe_batch(pos0[None], np.zeros((1, n_particles), bool), np.array([action]), p, rng)
        _show(
            ax,
            density(pos[0], ab[0], p),
            p,
            f"({k}) λ = {lam:g}, α = {alpha:g}: {ab[0].mean():.0%} absorbed",
            scale=img0.max(),
        )
        ax.add_patch(Polygon(swept_region(action, p), closed=True, fill=True, alpha=0.25, color="tab:green"))
    fig.tight_layout()
    return _save(fig, out)


def scenes(out: Path, seed: int = 0, n_particles: int = 1000) -> Path:
    """Initial states: four Gaussians (training, Fig. 6) above four mixtures (Fig. 8)."""
    rng = np.random.default_rng(seed)
    p = SDEParams()
    fig, axes = plt.subplots(2, 4, figsize=(10, 5))
    for row, kind in zip(axes, ("gaussian", "mixture")):
        for ax, pos in zip(row, sample_scenes(kind, rng, 4, n_particles, p)):
            _show(ax, density(pos, np.zeros(n_particles, bool), p), p, kind)
    fig.tight_layout()
    return _save(fig, out)


def _save(fig, out: Path) -> Path:
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=150)
    plt.close(fig)
    return out


FIGURES = {"fig3": fig3, "scenes": scenes}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("figure", choices=sorted(FIGURES))
    parser.add_argument("--out", type=Path, default=None, help="PNG path (default out/<figure>.png)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--particles", type=int, default=1000, help="particles per table (paper: 10^3)")
    args = parser.parse_args(argv)
    out = FIGURES[args.figure](args.out or Path("out") / f"{args.figure}.png", args.seed, args.particles)
    print(out)


if __name__ == "__main__":
    main()
