"""Episodes of the wiping MDP (wipe_sim.env) under any batched policy: the one loop that the
training's periodic evaluation and ``wipe_planner.evaluate`` share.

A policy here is ``act_batch(masks (E, 1, 64, 64) uint8) -> wipes (E, 4)``; :func:`batched` turns
per-table methods with ``reset()`` and ``act(mask)`` (the baselines) into one.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from wipe_sim.env import EnvConfig, WipeVectorEnv


@dataclass
class Rollouts:
    """E episodes of at most N wipes."""

    metric: np.ndarray
    """(E, N + 1): the task's metric before the first wipe and after each one, held at its final
    value once the episode has terminated"""
    wipes: np.ndarray
    """(E,): wipes to termination; N + 1 where the episode did not terminate within N wipes"""
    off_table: np.ndarray
    """(E,) bool: whether any particle was off the table after any wipe of the episode"""
    masks: np.ndarray
    """(R, N + 1, 64, 64): the observations of the first R episodes (held after termination)"""
    actions: np.ndarray
    """(R, N, 4): their wipes (NaN after termination)"""


def batched(methods: list) -> Callable[[np.ndarray], np.ndarray]:
    """One ``act_batch`` from E per-table methods (each reset first, then fed its table's mask)."""
    for method in methods:
        method.reset()
    return lambda masks: np.array([m.act(mask.reshape(mask.shape[-2:])) for m, mask in zip(methods, masks)])


def rollout(act_batch: Callable[[np.ndarray], np.ndarray], task: str, particles: np.ndarray, seed: int = 0,
            config: EnvConfig | None = None, record: int = 0) -> Rollouts:
    """One episode from each initial state ``particles`` (E, n, 2), all tables stepped together.

    The vector env auto-resets finished tables; their rows keep running (the actions are
    computed but the results ignored) so that the policy always sees a full batch.
    """
    E = len(particles)
    config = replace(config or EnvConfig(task=task), task=task, n_particles=particles.shape[1])
    envs = WipeVectorEnv(task, num_envs=E, seed=seed, config=config)
    obs, info = envs.reset(options={"particles": particles})
    N = envs.config.max_wipes
    metric = np.empty((E, N + 1))
    metric[:, 0] = info["metric"]
    wipes = np.full(E, N + 1)
    off = np.asarray(info["off_table"], bool).copy()
    masks = np.zeros((min(record, E), N + 1, *obs.shape[-2:]), np.uint8)
    actions = np.full((len(masks), N, 4), np.nan)
    masks[:, 0] = obs[: len(masks), 0]
    running = np.ones(E, bool)
    for i in range(1, N + 1):
        a = np.asarray(act_batch(obs), dtype=float)
        actions[running[: len(masks)], i - 1] = a[: len(masks)][running[: len(masks)]]
        obs, _, term, trunc, info = envs.step(a)
        done = term | trunc
        final = {k: info.get(f"final_{k}", info[k]) for k in ("metric", "off_table")}
        final_obs = info.get("final_obs", obs)
        m = np.where(done, final["metric"], info["metric"])
        metric[:, i] = np.where(running, m, metric[:, i - 1])
        off |= running & np.where(done, final["off_table"], info["off_table"])
        masks[:, i] = np.where(running[: len(masks), None, None], np.where(
            done[: len(masks), None, None], final_obs[: len(masks), 0], obs[: len(masks), 0]), masks[:, i - 1])
        wipes[running & term] = i
        running &= ~done
        if not running.any():
            metric[:, i + 1:] = metric[:, i: i + 1]
            masks[:, i + 1:] = masks[:, i: i + 1]
            break
    return Rollouts(metric, wipes, off, masks, actions)


def score(r: Rollouts, max_wipes: int = 20) -> float:
    """Checkpoint selection (lower is better): mean wipes to termination, where an episode that
    did not terminate or pushed a particle off the table counts as 2 N."""
    failed = (r.wipes > max_wipes) | r.off_table
    return float(np.mean(np.where(failed, 2 * max_wipes, r.wipes)))
