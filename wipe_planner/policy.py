"""The shipped wipe policies: the trained SAC actor of :mod:`wipe_planner.sac`, saved and loaded
without pickle.

A policy is two files side by side: ``<name>.safetensors`` (the encoder's and the actor's tensors)
and ``<name>.json`` (what rebuilds the networks, the training config and command, and the
checkpoint's evaluation). :func:`load_policy` loads the one shipped for a task from
``wipe_planner/policies/``; its :meth:`Policy.act` maps a 64x64 uint8 mask to the wipe
(x, y, theta, length) in the ``table`` frame: the actor's mean action (a sample under the stall
rule below), through the action shield; :func:`swept_outline` is the area that wipe covers (for
drawing it).

Action shield (a safety filter in the sense of paper §IV-D, ref. [45]: it modifies the policy's
action so that the chance constraint of §IV-C, no particle leaves T, holds). The policy was trained
with the penalty μ only (§IV-D's Lagrangian relaxation), and its raw wipes do push dirt over an edge
now and then: every such wipe in the evaluation points toward a near edge and runs on until the
wiper's front corners stand beyond it (by 1 to 57 cm). :func:`shield` shortens ℓ, keeping
(x, y, θ), just enough that all the dirt the wipe carries stays ``margin`` inside the table; a wipe
that carries nothing over an edge is returned unchanged. :class:`Policy` applies it in ``act`` and
``act_batch`` (the evaluation, the training's evaluation and the planner node all call those);
``shield_margin=None`` gives the raw policy.

Stall rule (``explore_on_stall``). The deterministic (mean) policy is a function of the mask alone,
so a wipe that changes nothing (it misses all the dirt left) is repeated with the same mask until
the episode runs out: every episode the raw policies fail to finish in the evaluation ends that
way. Where a table's mask is the same as at the policy's previous call, the wipe is therefore
drawn from the SAC policy's own Gaussian π(a | o) instead of taken at its mean (an action that
depends on the observations o(s_{t_j}), j <= i, as §IV-D allows). The draws come from a generator
seeded by ``seed`` at :meth:`Policy.reset`, so an evaluation stays reproducible.

Idle-wipe rule (``idle_draws`` K > 0). Eq. (1) moves only the particles inside W_t, and every
particle lies in a dirty pixel of o(s): a wipe whose swept area reaches no dirty pixel
(:func:`reached_dirt` = 0, each pixel's whole square counted) moves nothing, and costs a wipe. In
the evaluation 11 % of the shipped spills policy's deployed wipes cleaned nothing, 80 % of them
because they reach no dirt at all (most in the long episodes, over the last scattered pixels).
Where the wipe that would be executed (after the shield) reaches no dirt of a non-empty mask, it
is drawn again from π(a | o), up to K times, and the first draw that reaches dirt is taken:
π conditioned on the wipe doing something (where all K draws reach nothing, the wipe stays). Like
the stall rule it only ever replaces a wipe known to be wasted, and it draws from the same seeded
generator.
"""

from __future__ import annotations

import json
import subprocess
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from wipe_planner.sac import MASK_SIZE, Actor, Encoder
from wipe_planner.selection import SelectionParams, select, table_symmetries, transform_masks, untransform_wipes
from wipe_sim.sde import SDEParams, wiper_rect
from wipe_trajopt.reference import onto_table

POLICY_DIR = Path(__file__).resolve().parent / "policies"
TASKS = ("crumbs", "spills")
IDLE_DRAWS = 16
"""K of the idle-wipe rule as deployed (:func:`load_policy`, :func:`read_policy`)"""
SHIELD_MARGIN = 0.01
"""[m] the shield keeps carried dirt this far inside the table edges (the baselines' margin)"""
STALL_TOLERANCE = 0.05
"""the stall rule's tolerance as deployed (the planner node's ``stall_tolerance``)"""
SCORED_AS_EXECUTED = ("spills",)
"""tasks whose candidates the deployed selection scores as wipe_trajopt executes them"""
SHIELD_SIGMAS = 5.0
"""the shield's bound on eq. (1)'s diffusion, in standard deviations of its noise over the wipe"""


def check_mask(mask) -> np.ndarray:
    """A (64, 64) or (1, 64, 64) uint8 mask as (64, 64); anything else is a ValueError."""
    mask = np.asarray(mask)
    if mask.dtype != np.uint8:
        raise ValueError(f"mask must be uint8 (mono8), got dtype {mask.dtype}")
    if mask.shape not in ((MASK_SIZE, MASK_SIZE), (1, MASK_SIZE, MASK_SIZE)):
        raise ValueError(f"mask must be {MASK_SIZE}x{MASK_SIZE}, got shape {mask.shape}")
    return mask.reshape(MASK_SIZE, MASK_SIZE)


def swept_outline(wipe: tuple[float, float, float, float], along: float, across: float) -> np.ndarray:
    """Closed outline (5, 2) of the area the wiper sweeps during ``wipe`` (x, y, theta, length)."""
    x, y, theta, length = wipe
    d = np.array([np.cos(theta), np.sin(theta)])
    centre = np.array([x, y]) + 0.5 * length * d
    corners = wiper_rect(*centre, theta, replace(SDEParams(), wiper_along=length + along, wiper_across=across))
    return np.vstack([corners, corners[:1]])


def near(wipe, other, distance: float = 0.05, angle: float = np.radians(15)) -> bool:
    """Whether two wipes (x, y, theta, length) start within ``distance`` (m) in directions within
    ``angle`` (rad) of each other (the same wipe, or a part of it)."""
    turn = abs((wipe[2] - other[2] + np.pi) % (2 * np.pi) - np.pi)
    return bool(np.hypot(wipe[0] - other[0], wipe[1] - other[1]) <= distance and turn <= angle)


def wipe_test(reaches, avoid=(), table_size=None, min_length: float = 0.0):
    """wipe -> whether it is none of the ``avoid`` wipes (:func:`near`) and ``reaches`` accepts it
    (None: no test); with ``table_size``, the wipe as cut at the table's edge, at least
    ``min_length`` (m) long."""

    def test(wipe) -> bool:
        if table_size is not None:
            wipe = cut_at_edge(wipe, table_size)
            if wipe[3] < min_length:
                return False
        return not any(near(wipe, a) for a in avoid) and (reaches is None or reaches(wipe))

    return test


def cut_at_edge(wipe, table_size) -> np.ndarray:
    """The wipe (x, y, θ, ℓ) with ℓ cut where its end would leave the table (the pad's centre stays
    on it; the env lets a wipe run off the table, the robot's pad cannot)."""
    wipe = np.array(wipe, dtype=float)
    p, d, nrm = _wipe_frame(wipe[None])
    room = _exit_along(p, d, nrm, np.zeros((1, 1)), np.asarray(table_size, float), 0.0)[0, 0]
    wipe[3] = float(np.clip(min(wipe[3], room), 0.0, None))
    return wipe


def _exit_along(
    p: np.ndarray, d: np.ndarray, nrm: np.ndarray, w: np.ndarray, size: np.ndarray, margin: float
) -> np.ndarray:
    """U(w): where the lines p + u d + w nrm leave the table shrunk by ``margin`` going along d, the
    largest u (B, J) that the edges d points toward allow (p, d, nrm (B, 2); w (B, J); margin a
    scalar or (B, 1))."""
    u = np.full(w.shape, np.inf)
    for k in range(2):
        coord, dk = p[:, k, None] + w * nrm[:, k, None], d[:, k, None]  # k-coordinate at u = 0
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.minimum(u, np.where(dk > 1e-12, (size[k] - margin - coord) / dk, np.inf))
            u = np.minimum(u, np.where(dk < -1e-12, (margin - coord) / dk, np.inf))
    return u


def _wipe_frame(wipes: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each wipe's start p, unit direction d along θ and unit normal across it, all (B, 2)."""
    theta = wipes[:, 2]
    d = np.stack([np.cos(theta), np.sin(theta)], 1)
    return wipes[:, :2], d, np.stack([-d[:, 1], d[:, 0]], 1)


def _reached_pixels(wipes: np.ndarray, masks, params: SDEParams, edges: bool = False) -> tuple[np.ndarray, ...]:
    """The dirty pixels of ``masks`` (B, 64, 64) or (B, 1, 64, 64) that the wiper may reach during
    ``wipes`` (B, 4): each pixel's whole square counts (a particle may lie anywhere in it), tested
    by its extent along θ and across in the wipe's frame (u along θ from the start, w across): in
    the 30-cm strip, ahead of the start's back edge, not beyond the end's front edge. Returns the
    wipe index b (M,) of each reached pixel, its across-interval [w_lo, w_hi] (M, 2), cut to the
    strip, and where its square begins along θ (M,): it stays reached by the same wipe shortened to
    any ℓ >= that - 5/2 cm. With ``edges``, also the square's distance (M, 4) to the edges x = 0,
    x = w̄, y = 0, y = h̄."""
    size = np.array([params.table_w, params.table_h])
    p, d, nrm = _wipe_frame(wipes)
    ha, hb = params.wiper_along / 2, params.wiper_across / 2
    dirty = np.asarray(masks).reshape(len(p), -1, np.shape(masks)[-1]) > 0
    b, r, c = np.nonzero(dirty)
    cell = size / np.array(dirty.shape[:0:-1])  # pixel (r, c) spans x: c cell_x, y: r cell_y
    rel = np.stack([(c + 0.5) * cell[0], (r + 0.5) * cell[1]], 1) - p[b]
    uc, wc = np.sum(rel * d[b], 1), np.sum(rel * nrm[b], 1)
    # half the extent of the pixel's square along d and across (nrm)
    half_u = 0.5 * (cell[0] * np.abs(d[b, 0]) + cell[1] * np.abs(d[b, 1]))
    half_w = 0.5 * (cell[0] * np.abs(nrm[b, 0]) + cell[1] * np.abs(nrm[b, 1]))
    swept = (uc + half_u >= -ha) & (uc - half_u <= wipes[b, 3] + ha) & (wc - half_w <= hb) & (wc + half_w >= -hb)
    ends = np.stack([np.maximum(wc - half_w, -hb), np.minimum(wc + half_w, hb)], 1)
    if not edges:
        return b[swept], ends[swept], (uc - half_u)[swept]
    x0, y0 = c * cell[0], r * cell[1]
    gaps = np.stack([x0, size[0] - x0 - cell[0], y0, size[1] - y0 - cell[1]], 1)
    return b[swept], ends[swept], (uc - half_u)[swept], gaps[swept]


def reached_dirt(wipes, masks, params: SDEParams = SDEParams()) -> np.ndarray:
    """Dirty pixels (B,) of each mask that the wiper may reach during its wipe (see
    :func:`_reached_pixels`). Zero means the wipe moves nothing: eq. (1) moves only the particles
    inside W_t, and every particle lies in a dirty pixel of its observation o(s)."""
    wipes = np.asarray(wipes, dtype=float).reshape(-1, 4)
    return np.bincount(_reached_pixels(wipes, masks, params)[0], minlength=len(wipes))


def _diffusion_sigma(length: np.ndarray, params: SDEParams) -> np.ndarray:
    """Std [m] of eq. (1)'s noise α v R(θ) dB over a whole wipe of ``length``: α v √T_i = α √(v ℓ)."""
    return params.alpha * np.sqrt(params.v * np.maximum(length, 0.0))


def _drifts_off(gaps: np.ndarray, d: np.ndarray, length: np.ndarray, params: SDEParams, sigmas: float) -> np.ndarray:
    """Whether a particle at ``gaps`` (M, 4) from the edges x = 0, x = w̄, y = 0, y = h̄, carried by
    a wipe of direction d (M, 2) and ``length`` (M,), may diffuse over an edge it does not move
    toward: its gap grows by a t (a = v times the speed away) while the noise of eq. (1) reaches
    ``sigmas`` α v √t; the least gap over the Euler-Maruyama steps t ∈ [h, T_i] is tested."""
    away = np.stack([d[:, 0], -d[:, 0], d[:, 1], -d[:, 1]], 1) * params.v  # (M, 4) [m/s], > 0: away
    T = length / params.v
    h = np.where(T > 0, T / np.maximum(np.ceil(T / params.dt - 1e-9), 1), 0.0)  # the EM step
    b = sigmas * params.alpha * params.v
    with np.errstate(divide="ignore", invalid="ignore"):
        t_star = np.where(away > 0, (b / (2 * away)) ** 2, np.inf)  # where a t - b √t is least
    t = np.clip(t_star, h[:, None], T[:, None])
    least = gaps + np.maximum(away, 0.0) * t - b * np.sqrt(t)
    return np.any((away >= 0) & (least < 0) & (T[:, None] > 0), axis=1)


def shield(
    wipes,
    masks=None,
    params: SDEParams = SDEParams(),
    margin: float = SHIELD_MARGIN,
    return_reached: bool = False,
    sigmas: float = SHIELD_SIGMAS,
):
    """The wipes (B, 4) with ℓ shortened so that no dirt they push leaves the table, diffusion
    included (a copy); with ``return_reached`` (and ``masks``) also :func:`reached_dirt` of the
    shortened wipes (B,).

    Eq. (1): a particle moves only while inside the wiper W_t, by v dt along θ plus α v R(θ) dB_t.
    In the wipe's frame (u along θ from the start p, w across) a carried particle at across-offset
    w, |w| <= 15 cm, ends at u <= ℓ + 2.5 cm: toward the edges θ points at it stays on the table if
    ℓ + 2.5 cm <= U(w), where U(w) is where its line leaves the table shrunk by ``margin`` plus
    ``sigmas`` times the noise's std over the wipe, α √(v ℓ). Toward the other edges (those θ is
    parallel to or points away from) only the noise moves it: a pixel whose particles might diffuse
    over such an edge (:func:`_drifts_off`) is not reached at all (ℓ stops before it).

    ``masks`` (B, 64, 64) or (B, 1, 64, 64): only the dirty pixels (each pixel's whole square: a
    particle may lie anywhere in it) bound ℓ; without masks every pixel counts as dirty. Where even
    ℓ = 0 is too long the wipe becomes ℓ = 0, which moves nothing.
    """
    wipes = np.array(wipes, dtype=float).reshape(-1, 4)
    size = np.array([params.table_w, params.table_h])
    wipes[:, :2] = np.clip(wipes[:, :2], 0.0, size)  # the env's action box
    wipes[:, 3] = np.clip(wipes[:, 3], 0.0, params.L)
    p, d, nrm = _wipe_frame(wipes)
    ha = params.wiper_along / 2
    spread = margin + sigmas * _diffusion_sigma(wipes[:, 3], params)[:, None]  # (B, 1)
    if masks is None:
        masks = np.full((len(wipes), 64, 64), 255, np.uint8)
    b, ends, u_lo, gaps = _reached_pixels(wipes, masks, params, edges=True)
    longest = np.full(len(p), np.inf)
    np.minimum.at(longest, b, _exit_along(p[b], d[b], nrm[b], ends, size, spread[b]).min(1) - ha)
    for _ in range(4):  # a shorter wipe has other EM steps: re-test the pixels it still reaches
        length = np.clip(np.minimum(wipes[:, 3], longest), 0.0, None)
        reached = u_lo <= length[b] + ha
        risky = reached & _drifts_off(gaps, d[b], length[b], params, sigmas)
        if not risky.any():
            break
        np.minimum.at(longest, b[risky], u_lo[risky] - ha - 1e-6)
    wipes[:, 3] = np.clip(np.minimum(wipes[:, 3], longest), 0.0, None)
    if not return_reached:
        return wipes
    # shortening keeps (x, y, θ): the pixels still reached are those that begin within the new ℓ
    return wipes, np.bincount(b[u_lo <= wipes[b, 3] + ha], minlength=len(wipes))


class Policy:
    """A trained encoder + actor in evaluation mode; ``act`` returns the mean action (a sample of
    π where the mask did not change since the previous call, unless ``explore_on_stall`` is
    False), passed through :func:`shield` unless ``shield_margin`` is None."""

    def __init__(
        self,
        encoder: Encoder,
        actor: Actor,
        meta: dict,
        shield_margin: float | None = SHIELD_MARGIN,
        explore_on_stall: bool = True,
        seed: int = 0,
        stall_tolerance: float = 0.0,
        idle_draws: int = 0,
        selection: SelectionParams | None = None,
    ):
        self.encoder, self.actor, self.meta = encoder.eval(), actor.eval(), meta
        self.task = meta.get("task")
        self.shield_margin, self.explore_on_stall, self.seed = shield_margin, explore_on_stall, seed
        self.idle_draws = int(idle_draws)
        """K of the idle-wipe rule: draws of π that may replace a wipe that reaches no dirt (0: off)."""
        if self.idle_draws < 0:
            raise ValueError(f"idle_draws must be >= 0, got {self.idle_draws}")
        self.stall_tolerance = float(stall_tolerance)
        """A mask counts as unchanged when at most this fraction of its dirty pixels changed (0: the
        very same mask, as in the SDE; a perceived mask flickers by a few pixels from frame to frame)."""
        self.selection = selection if selection is not None and selection.samples else None
        """the model-predictive selection (wipe_planner.selection); None: the mean and the rules above"""
        # eq. (1) of the task, on the table of the action box A = [0, w] x [0, h] x [0, 2 pi] x [0, L]
        table = {"table_w": float(meta["high"][0]), "table_h": float(meta["high"][1])}
        self.sde = SDEParams.for_task(self.task, **table) if self.task in TASKS else SDEParams(**table)
        self._low = torch.as_tensor(meta.get("low", [0.0] * 4), dtype=torch.float32)
        self._high = torch.as_tensor(meta["high"], dtype=torch.float32)
        self.reset()

    def reset(self) -> None:
        """Forget the masks of the previous call and restart the stall rule's random draws."""
        self._last_masks = None
        self._rng = torch.Generator().manual_seed(self.seed)
        self._np_rng = np.random.default_rng(self.seed)

    @torch.inference_mode()
    def act_batch(self, masks: np.ndarray, evidence: np.ndarray | None = None, feasible=None, drive=None) -> np.ndarray:
        """Wipes (B, 4) for uint8 masks (B, 64, 64) or (B, 1, 64, 64), row b for table b (the same
        tables, in the same order, from call to call: the stall rule compares row by row). The
        selection's rollouts start from ``evidence`` (B, 64, 64) when given (the mask before its
        inflation), else from ``masks``; ``feasible`` (wipe -> bool) restricts its choice to wipes
        the robot can execute, ``drive`` (wipe -> seconds) to the one that cleans fastest."""
        masks = np.ascontiguousarray(masks)
        if self.selection is not None:
            candidates = self.propose(masks)
            evidence = masks if evidence is None else np.asarray(evidence)
            return select(
                self.task,
                evidence.reshape(len(masks), MASK_SIZE, MASK_SIZE),
                candidates,
                self.sde,
                self._np_rng,
                self.selection,
                self._propose_second,
                feasible,
                drive,
            )
        z = self.encoder(torch.from_numpy(masks))
        mean, log_std = self.actor(z)
        u, flat = mean, masks.reshape(len(masks), -1)
        if self.explore_on_stall:
            if self._last_masks is not None and self._last_masks.shape == flat.shape:
                changed = np.count_nonzero(flat != self._last_masks, axis=1)
                dirty = np.maximum(np.count_nonzero(flat, axis=1), 1)
                stalled = torch.from_numpy(changed <= self.stall_tolerance * dirty)
                if stalled.any():  # a ~ π(a | o) there: u = mean + std ξ
                    sample = self._draw(mean, log_std)
                    u = torch.where(stalled[:, None], sample, mean)
            self._last_masks = flat.copy()
        wipes, reached = self._executed(u, masks)
        if self.idle_draws:
            wipes = self._redraw_idle(wipes, reached, mean, log_std, masks, flat)
        return wipes

    @torch.inference_mode()
    def propose(self, masks: np.ndarray, samples: int | None = None, symmetries: bool | None = None) -> np.ndarray:
        """The selection's candidates (B, C, 4) for each mask (B, 64, 64), shielded: the mean wipe
        and draws of π(a | o), some widened (``SelectionParams.wide_fraction``); with
        ``SelectionParams.symmetries`` the same for the mask's images under the table's symmetries,
        the wipes mapped back (the mean of each image, K / (symmetries) draws each). ``samples`` and
        ``symmetries`` override the selection's."""
        masks = np.ascontiguousarray(masks).reshape(len(masks), MASK_SIZE, MASK_SIZE)
        table = (self.sde.table_w, self.sde.table_h)
        symmetries = self.selection.symmetries if symmetries is None else symmetries
        group = table_symmetries(table) if symmetries else [(False, False, False)]
        images = np.stack([transform_masks(g, masks) for g in group], 1)  # (B, S, 64, 64)
        B, S = images.shape[:2]
        K = max((self.selection.samples if samples is None else samples) // S, 1)
        mean, log_std = self.actor(self.encoder(torch.from_numpy(images.reshape(B * S, 1, MASK_SIZE, MASK_SIZE))))
        xi = torch.randn((B * S, K, mean.shape[1]), generator=self._rng)
        wide = torch.arange(K) < round(self.selection.wide_fraction * K)  # the tempered draws
        xi = torch.where(wide[None, :, None], self.selection.wide_scale * xi, xi)
        u = torch.cat([mean[:, None], mean[:, None] + log_std.exp()[:, None] * xi], dim=1)
        wipes = self.actor.squash(u.reshape(B * S * (K + 1), -1)).numpy().astype(np.float64).reshape(B, S, K + 1, 4)
        wipes = np.stack([untransform_wipes(g, wipes[:, i], table) for i, g in enumerate(group)], 1)
        wipes = wipes.reshape(B * S * (K + 1), 4)
        if self.shield_margin is not None:
            wipes = shield(wipes, np.repeat(masks, S * (K + 1), axis=0), self.sde, self.shield_margin)
        if self.selection.pad_half_width > 0:  # as executed: a wipe from an edge starts inside it
            wipes = np.array([onto_table(w, table, self.selection.pad_half_width) for w in wipes])
        return wipes.reshape(B, S * (K + 1), 4)

    def _propose_second(self, masks: np.ndarray) -> np.ndarray:
        """The lookahead's second wipes: the mean and ``lookahead_samples`` draws, no symmetries."""
        return self.propose(masks, self.selection.lookahead_samples, symmetries=False)

    def _draw(self, mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
        """Gaussian pre-images u ~ N(mean, std²) of draws a ~ π(a | o), from the seeded generator."""
        return mean + log_std.exp() * torch.randn(mean.shape, generator=self._rng)

    def _executed(self, u: torch.Tensor, masks: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """The wipes (B, 4) of the Gaussian pre-images u, squashed, then shielded (unless the margin
        is None), and the dirty pixels each reaches (None for raw wipes without the idle-wipe rule)."""
        wipes = self.actor.squash(u).numpy().astype(np.float64)
        if self.shield_margin is not None:
            return shield(wipes, masks, self.sde, self.shield_margin, return_reached=True)
        return wipes, reached_dirt(wipes, masks, self.sde) if self.idle_draws else None

    def _redraw_idle(
        self,
        wipes: np.ndarray,
        reached: np.ndarray,
        mean: torch.Tensor,
        log_std: torch.Tensor,
        masks: np.ndarray,
        flat: np.ndarray,
    ) -> np.ndarray:
        """The idle-wipe rule: rows whose wipe reaches no dirt of a non-empty mask take the first of
        up to ``idle_draws`` draws of π that does."""
        idle = np.flatnonzero((reached == 0) & flat.any(axis=1))
        for _ in range(self.idle_draws):
            if not len(idle):
                break
            rows = torch.from_numpy(idle)
            candidates, reach = self._executed(self._draw(mean[rows], log_std[rows]), masks[idle])
            reach = reach > 0
            wipes[idle[reach]] = candidates[reach]
            idle = idle[~reach]
        return wipes

    def act(self, mask, evidence=None, feasible=None, drive=None) -> tuple[float, float, float, float]:
        """The wipe (x, y, theta, length) [m, m, rad, m] in the table frame for one mask (the
        selection's rollouts from ``evidence``, the mask before inflation, when given; its choice
        among the wipes ``feasible`` accepts, by gain per second with ``drive``)."""
        evidence = None if evidence is None else check_mask(evidence)[None]
        x, y, theta, length = self.act_batch(check_mask(mask)[None], evidence, feasible, drive)[0]
        return float(x), float(y), float(theta), float(length)


def code_version() -> str:
    """``git describe`` of the checkout (with ``-dirty`` for uncommitted changes): the policy is
    reproducible bit for bit with the same command on the same wipe_sim and wipe_planner code."""
    try:
        return (
            subprocess.run(
                ["git", "describe", "--always", "--dirty"],
                cwd=Path(__file__).parent,
                capture_output=True,
                text=True,
                timeout=10,
            ).stdout.strip()
            or "unknown"
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def save_policy(
    path: str | Path,
    encoder: Encoder,
    actor: Actor,
    meta: dict,
) -> Path:
    """Write ``path``.safetensors and ``path``.json; ``meta`` must hold what :func:`read_policy`
    rebuilds the networks from: ``latent_dim``, ``encoder_channels``, ``hidden_dim``,
    ``theta_margin``, ``low`` and ``high``."""
    path = Path(path).with_suffix("")
    path.parent.mkdir(parents=True, exist_ok=True)
    tensors = {f"encoder.{k}": v for k, v in encoder.state_dict().items()}
    tensors |= {f"actor.{k}": v for k, v in actor.state_dict().items()}
    save_file({k: v.detach().cpu().contiguous() for k, v in tensors.items()}, str(path) + ".safetensors")
    Path(str(path) + ".json").write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
    return path


def read_policy(
    path: str | Path,
    shield_margin: float | None = SHIELD_MARGIN,
    explore_on_stall: bool = True,
    stall_tolerance: float = 0.0,
    idle_draws: int = IDLE_DRAWS,
    selection: SelectionParams | None = None,
) -> Policy:
    """Load a policy written by :func:`save_policy` (safetensors: no unpickling); ``shield_margin``
    and ``explore_on_stall`` as :class:`Policy` (None and False: the raw mean policy)."""
    path = Path(path).with_suffix("")
    meta = json.loads(Path(str(path) + ".json").read_text())
    tensors = load_file(str(path) + ".safetensors")
    encoder = Encoder(meta["latent_dim"], meta["encoder_channels"])
    actor = Actor(meta["latent_dim"], meta["hidden_dim"], meta["low"], meta["high"], meta["theta_margin"])
    for prefix, module in (("encoder.", encoder), ("actor.", actor)):
        module.load_state_dict({k[len(prefix) :]: v for k, v in tensors.items() if k.startswith(prefix)})
    return Policy(
        encoder,
        actor,
        meta,
        shield_margin,
        explore_on_stall,
        stall_tolerance=stall_tolerance,
        idle_draws=idle_draws,
        selection=selection,
    )


def load_deployed(
    task: str,
    directory: str | Path = POLICY_DIR,
    shield: bool = True,
    stall_tolerance: float = STALL_TOLERANCE,
    idle_draws: int = IDLE_DRAWS,
    selection: SelectionParams = SelectionParams(),
    scored_as_executed: tuple[str, ...] = SCORED_AS_EXECUTED,
    pad_half_width: float = 0.15,
) -> Policy:
    """The policy of ``task`` as the planner node deploys it: shielded, the selection scoring the
    tasks in ``scored_as_executed`` as executed (a wipe moved onto the table by the pad's half width, m)."""
    executed = replace(selection, pad_half_width=pad_half_width if task in scored_as_executed else 0.0)
    return load_policy(
        task,
        directory,
        SHIELD_MARGIN if shield else None,
        stall_tolerance=stall_tolerance,
        idle_draws=idle_draws,
        selection=executed,
    )


def load_policy(
    task: str,
    directory: str | Path = POLICY_DIR,
    shield_margin: float | None = SHIELD_MARGIN,
    explore_on_stall: bool = True,
    stall_tolerance: float = 0.0,
    idle_draws: int = IDLE_DRAWS,
    selection: SelectionParams | None = SelectionParams(),
) -> Policy:
    """The shipped policy of ``task`` (``crumbs`` | ``spills``) as deployed: shielded, with the
    model-predictive selection (``selection=None``: the mean with the stall and idle-wipe rules;
    ``shield_margin=None, explore_on_stall=False, idle_draws=0, selection=None``:
    the raw mean policy)."""
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}: expected one of {TASKS}")
    path = Path(directory) / f"{task}.safetensors"
    if not path.exists():
        raise FileNotFoundError(
            f"no trained policy for {task!r} at {path}: train one with `python -m wipe_planner.train --task {task}`"
        )
    return read_policy(path, shield_margin, explore_on_stall, stall_tolerance, idle_draws, selection)
