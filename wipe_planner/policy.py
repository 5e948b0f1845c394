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

Critic selection (``select_samples`` K > 0, for a policy saved with its twin critics). The wipe is
the best of the actor's mean and K draws from π(a | o) by the critics' min_j Q_j(o, a), one step of
policy improvement on the learned Q (as in QT-Opt's sampling-based argmax); under the stall rule
the mean is left out. Candidates are scored before the shield (the critics were trained on the
raw wipes), and the chosen one is shielded.
"""

from __future__ import annotations

import json
import subprocess
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from wipe_planner.sac import MASK_SIZE, Actor, Encoder, SoftQNetwork, action_features
from wipe_sim.sde import SDEParams, wiper_rect

POLICY_DIR = Path(__file__).resolve().parent / "policies"
TASKS = ("crumbs", "spills")
SHIELD_MARGIN = 0.01
"""[m] the shield keeps carried dirt this far inside the table edges (the baselines' margin; it also
covers the diffusion of eq. (1), a few mm over the longest wipe)"""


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


def _exit_along(p: np.ndarray, d: np.ndarray, nrm: np.ndarray, w: np.ndarray, size: np.ndarray,
                margin: float) -> np.ndarray:
    """U(w): where the lines p + u d + w nrm leave the table shrunk by ``margin`` going along d, the
    largest u (B, J) that the edges d points toward allow (p, d, nrm (B, 2); w (B, J))."""
    u = np.full(w.shape, np.inf)
    for k in range(2):
        coord, dk = p[:, k, None] + w * nrm[:, k, None], d[:, k, None]   # k-coordinate at u = 0
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.minimum(u, np.where(dk > 1e-12, (size[k] - margin - coord) / dk, np.inf))
            u = np.minimum(u, np.where(dk < -1e-12, (margin - coord) / dk, np.inf))
    return u


def shield(wipes, masks=None, params: SDEParams = SDEParams(), margin: float = SHIELD_MARGIN) -> np.ndarray:
    """The wipes (B, 4) with ℓ shortened so that no dirt they push leaves the table (a copy).

    Eq. (1): a particle moves only while it is inside the wiper W_t (and on T), by v dt along θ plus
    α v R(θ) dB_t; it is carried ahead of the wiper's front edge and ends, at most, on the front edge
    of the final wiper (up to the noise). In the wipe's frame (u along θ from the start p, w across)
    a particle at across-offset w, |w| <= 30/2 cm, ahead of the wiper's back edge, ends on its own
    line at u <= ℓ + 5/2 cm, so it stays on the table if ℓ + 5/2 cm <= U(w), where U(w) is where
    the line leaves the table (shrunk by ``margin``) going along θ. Edges θ points away from never
    bound U: the carried dirt moves away from them.

    ``masks`` (B, 64, 64) or (B, 1, 64, 64), the policy's observation: only the across-offsets
    that hold dirty pixels (each pixel's whole square, since a particle may lie anywhere in it)
    bound ℓ, so a wipe whose corner overhangs a clean part of an edge is kept; U is concave in w
    (a minimum of linear functions), so each pixel's w-interval is checked at its ends. Without
    masks the whole 30-cm strip counts as dirty (ℓ <= U at both front corners). Where even ℓ = 0
    is too long (dirt under the wiper's start would go over the edge), the wipe becomes ℓ = 0,
    which moves nothing.
    """
    wipes = np.array(wipes, dtype=float).reshape(-1, 4)
    size = np.array([params.table_w, params.table_h])
    wipes[:, :2] = np.clip(wipes[:, :2], 0.0, size)          # the env's action box
    wipes[:, 3] = np.clip(wipes[:, 3], 0.0, params.L)
    p, theta = wipes[:, :2], wipes[:, 2]
    d = np.stack([np.cos(theta), np.sin(theta)], 1)
    nrm = np.stack([-d[:, 1], d[:, 0]], 1)
    ha, hb = params.wiper_along / 2, params.wiper_across / 2
    if masks is None:
        longest = _exit_along(p, d, nrm, np.tile([-hb, hb], (len(p), 1)), size, margin).min(1) - ha
    else:
        dirty = np.asarray(masks).reshape(len(p), -1, np.shape(masks)[-1]) > 0
        b, r, c = np.nonzero(dirty)
        cell = size / np.array(dirty.shape[:0:-1])            # pixel (r, c) spans x: c cell_x, y: r cell_y
        rel = np.stack([(c + 0.5) * cell[0], (r + 0.5) * cell[1]], 1) - p[b]
        uc, wc = np.sum(rel * d[b], 1), np.sum(rel * nrm[b], 1)
        # half the extent of the pixel's square along d and across (nrm)
        half_u = 0.5 * (cell[0] * np.abs(d[b, 0]) + cell[1] * np.abs(d[b, 1]))
        half_w = 0.5 * (cell[0] * np.abs(nrm[b, 0]) + cell[1] * np.abs(nrm[b, 1]))
        # pixels the wiper may reach: in the strip, ahead of its start's back edge, not beyond its end
        swept = ((uc + half_u >= -ha) & (uc - half_u <= wipes[b, 3] + ha)
                 & (wc - half_w <= hb) & (wc + half_w >= -hb))
        b, ends = b[swept], np.stack([np.maximum(wc - half_w, -hb), np.minimum(wc + half_w, hb)], 1)[swept]
        u_exit = _exit_along(p[b], d[b], nrm[b], ends, size, margin).min(1)
        longest = np.full(len(p), np.inf)
        np.minimum.at(longest, b, u_exit - ha)
    wipes[:, 3] = np.clip(np.minimum(wipes[:, 3], longest), 0.0, None)
    return wipes


class Policy:
    """A trained encoder + actor in evaluation mode; ``act`` returns the mean action (a sample of
    π where the mask did not change since the previous call, unless ``explore_on_stall`` is
    False), passed through :func:`shield` unless ``shield_margin`` is None."""

    def __init__(self, encoder: Encoder, actor: Actor, meta: dict, shield_margin: float | None = SHIELD_MARGIN,
                 explore_on_stall: bool = True, seed: int = 0, stall_tolerance: float = 0.0,
                 critics: tuple[SoftQNetwork, SoftQNetwork] | None = None, select_samples: int | None = None):
        self.encoder, self.actor, self.meta = encoder.eval(), actor.eval(), meta
        self.critics = tuple(q.eval() for q in critics) if critics else None
        self.select_samples = int(meta.get("select_samples", 0) if select_samples is None else select_samples)
        """K of the critic selection (0: off); needs ``critics``."""
        if self.select_samples < 0 or (self.select_samples and self.critics is None):
            raise ValueError(f"select_samples={self.select_samples} needs a policy saved with its critics")
        self.task = meta.get("task")
        self.shield_margin, self.explore_on_stall, self.seed = shield_margin, explore_on_stall, seed
        self.stall_tolerance = float(stall_tolerance)
        """A mask counts as unchanged when at most this fraction of its dirty pixels changed (0: the
        very same mask, as in the SDE; a perceived mask flickers by a few pixels from frame to frame)."""
        # the table of the action box A = [0, w] x [0, h] x [0, 2 pi] x [0, L] it was trained on
        self.sde = SDEParams(table_w=float(meta["high"][0]), table_h=float(meta["high"][1]))
        self._low = torch.as_tensor(meta.get("low", [0.0] * 4), dtype=torch.float32)
        self._high = torch.as_tensor(meta["high"], dtype=torch.float32)
        self.reset()

    def reset(self) -> None:
        """Forget the masks of the previous call and restart the stall rule's random draws."""
        self._last_masks = None
        self._rng = torch.Generator().manual_seed(self.seed)

    @torch.inference_mode()
    def act_batch(self, masks: np.ndarray) -> np.ndarray:
        """Wipes (B, 4) for uint8 masks (B, 64, 64) or (B, 1, 64, 64), row b for table b (the same
        tables, in the same order, from call to call: the stall rule compares row by row)."""
        masks = np.ascontiguousarray(masks)
        z = self.encoder(torch.from_numpy(masks))
        mean, log_std = self.actor(z)
        u, flat = mean, masks.reshape(len(masks), -1)
        stalled = torch.zeros(len(masks), dtype=torch.bool)
        if self.explore_on_stall:
            if self._last_masks is not None and self._last_masks.shape == flat.shape:
                changed = np.count_nonzero(flat != self._last_masks, axis=1)
                dirty = np.maximum(np.count_nonzero(flat, axis=1), 1)
                stalled = torch.from_numpy(changed <= self.stall_tolerance * dirty)
                if stalled.any() and not self.select_samples:  # a ~ π(a | o) there: u = mean + std ξ
                    sample = mean + log_std.exp() * torch.randn(mean.shape, generator=self._rng)
                    u = torch.where(stalled[:, None], sample, mean)
            self._last_masks = flat.copy()
        if self.select_samples:
            u = self._select(z, mean, log_std, stalled)
        wipes = self.actor.squash(u).numpy().astype(np.float64)
        if self.shield_margin is None:
            return wipes
        return shield(wipes, masks, self.sde, self.shield_margin)

    def _select(self, z: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor,
                stalled: torch.Tensor) -> torch.Tensor:
        """The Gaussian pre-image u (B, 4) of the best candidate per table: the mean (not where
        ``stalled``) and K draws of π, ranked by min_j Q_j(z, a) of the raw wipes."""
        B, K = len(mean), self.select_samples
        xi = torch.randn((B, K, mean.shape[1]), generator=self._rng)
        cand = torch.cat([mean[:, None], mean[:, None] + log_std.exp()[:, None] * xi], dim=1)  # (B, K + 1, 4)
        f = action_features(self.actor.squash(cand.reshape(B * (K + 1), -1)), self._low, self._high)
        zz = z.repeat_interleave(K + 1, dim=0)
        q = torch.minimum(self.critics[0](zz, f), self.critics[1](zz, f)).reshape(B, K + 1)
        q[:, 0] = torch.where(stalled, torch.tensor(-torch.inf), q[:, 0])
        return cand[torch.arange(B), q.argmax(dim=1)]

    def act(self, mask) -> tuple[float, float, float, float]:
        """The wipe (x, y, theta, length) [m, m, rad, m] in the table frame for one mask."""
        x, y, theta, length = self.act_batch(check_mask(mask)[None])[0]
        return float(x), float(y), float(theta), float(length)


def code_version() -> str:
    """``git describe`` of the checkout (with ``-dirty`` for uncommitted changes): the policy is
    reproducible bit for bit with the same command on the same wipe_sim and wipe_planner code."""
    try:
        return subprocess.run(["git", "describe", "--always", "--dirty"], cwd=Path(__file__).parent,
                              capture_output=True, text=True, timeout=10).stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def save_policy(path: str | Path, encoder: Encoder, actor: Actor, meta: dict,
                critics: tuple[SoftQNetwork, SoftQNetwork] | None = None) -> Path:
    """Write ``path``.safetensors and ``path``.json; ``meta`` must hold what :func:`read_policy`
    rebuilds the networks from: ``latent_dim``, ``encoder_channels``, ``hidden_dim``,
    ``theta_margin``, ``low`` and ``high``. With ``critics`` (the twin Q heads on the same
    encoder) the file also serves the critic selection (``meta['select_samples']``)."""
    path = Path(path).with_suffix("")
    path.parent.mkdir(parents=True, exist_ok=True)
    tensors = {f"encoder.{k}": v for k, v in encoder.state_dict().items()}
    tensors |= {f"actor.{k}": v for k, v in actor.state_dict().items()}
    for name, q in zip(("qf1", "qf2"), critics or ()):
        tensors |= {f"{name}.{k}": v for k, v in q.state_dict().items()}
    save_file({k: v.detach().cpu().contiguous() for k, v in tensors.items()}, str(path) + ".safetensors")
    Path(str(path) + ".json").write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
    return path


def read_policy(path: str | Path, shield_margin: float | None = SHIELD_MARGIN, explore_on_stall: bool = True,
                stall_tolerance: float = 0.0, select_samples: int | None = None) -> Policy:
    """Load a policy written by :func:`save_policy` (safetensors: no unpickling); ``shield_margin``,
    ``explore_on_stall`` and ``select_samples`` as :class:`Policy` (None, False and 0: the raw mean
    policy; ``select_samples`` None: the file's own)."""
    path = Path(path).with_suffix("")
    meta = json.loads(Path(str(path) + ".json").read_text())
    tensors = load_file(str(path) + ".safetensors")
    encoder = Encoder(meta["latent_dim"], meta["encoder_channels"])
    actor = Actor(meta["latent_dim"], meta["hidden_dim"], meta["low"], meta["high"], meta["theta_margin"])
    critics = None
    if any(k.startswith("qf1.") for k in tensors):
        critics = tuple(SoftQNetwork(meta["latent_dim"], meta["hidden_dim"]) for _ in range(2))
    for prefix, module in (("encoder.", encoder), ("actor.", actor), *zip(("qf1.", "qf2."), critics or ())):
        module.load_state_dict({k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix)})
    return Policy(encoder, actor, meta, shield_margin, explore_on_stall, stall_tolerance=stall_tolerance,
                  critics=critics, select_samples=select_samples)


def load_policy(task: str, directory: str | Path = POLICY_DIR, shield_margin: float | None = SHIELD_MARGIN,
                explore_on_stall: bool = True, stall_tolerance: float = 0.0,
                select_samples: int | None = None) -> Policy:
    """The shipped policy of ``task`` (``crumbs`` | ``spills``) as deployed: shielded, with the
    stall rule and the critic selection its file asks for (``shield_margin=None,
    explore_on_stall=False, select_samples=0``: the raw mean policy)."""
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}: expected one of {TASKS}")
    path = Path(directory) / f"{task}.safetensors"
    if not path.exists():
        raise FileNotFoundError(f"no trained policy for {task!r} at {path}: "
                                f"train one with `python -m wipe_planner.train --task {task}`")
    return read_policy(path, shield_margin, explore_on_stall, stall_tolerance, select_samples)
