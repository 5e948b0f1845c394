"""The shipped wipe policies: the trained SAC actor of :mod:`wipe_planner.sac`, saved and loaded
without pickle.

A policy is two files side by side: ``<name>.safetensors`` (the encoder's and the actor's tensors)
and ``<name>.json`` (what rebuilds the networks, the training config and command, and the
checkpoint's evaluation). :func:`load_policy` loads the one shipped for a task from
``wipe_planner/policies/``; its :meth:`Policy.act` maps a 64x64 uint8 mask to the deterministic
(mean) wipe (x, y, theta, length) in the ``table`` frame; :func:`swept_outline` is the area that
wipe covers (for drawing it).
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
from wipe_sim.sde import SDEParams, wiper_rect

POLICY_DIR = Path(__file__).resolve().parent / "policies"
TASKS = ("crumbs", "spills")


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


class Policy:
    """A trained encoder + actor in evaluation mode; ``act`` returns the mean action."""

    def __init__(self, encoder: Encoder, actor: Actor, meta: dict):
        self.encoder, self.actor, self.meta = encoder.eval(), actor.eval(), meta
        self.task = meta.get("task")

    def reset(self) -> None:
        """Policies are memoryless (the baselines' interface has a reset)."""

    @torch.inference_mode()
    def act_batch(self, masks: np.ndarray) -> np.ndarray:
        """Wipes (B, 4) for uint8 masks (B, 64, 64) or (B, 1, 64, 64)."""
        z = self.encoder(torch.from_numpy(np.ascontiguousarray(masks)))
        return self.actor.squash(self.actor(z)[0]).numpy().astype(np.float64)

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


def save_policy(path: str | Path, encoder: Encoder, actor: Actor, meta: dict) -> Path:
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


def read_policy(path: str | Path) -> Policy:
    """Load a policy written by :func:`save_policy` (safetensors: no unpickling)."""
    path = Path(path).with_suffix("")
    meta = json.loads(Path(str(path) + ".json").read_text())
    tensors = load_file(str(path) + ".safetensors")
    encoder = Encoder(meta["latent_dim"], meta["encoder_channels"])
    actor = Actor(meta["latent_dim"], meta["hidden_dim"], meta["low"], meta["high"], meta["theta_margin"])
    for prefix, module in (("encoder.", encoder), ("actor.", actor)):
        module.load_state_dict({k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix)})
    return Policy(encoder, actor, meta)


def load_policy(task: str, directory: str | Path = POLICY_DIR) -> Policy:
    """The shipped policy of ``task`` (``crumbs`` | ``spills``)."""
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}: expected one of {TASKS}")
    path = Path(directory) / f"{task}.safetensors"
    if not path.exists():
        raise FileNotFoundError(f"no trained policy for {task!r} at {path}: "
                                f"train one with `python -m wipe_planner.train --task {task}`")
    return read_policy(path)
