"""The shipped policies against the centre baseline on scenes of families held out of training."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from wipe_planner.evaluate import batched, family_scenes, rollout
from wipe_planner.policy import IDLE_DRAWS, POLICY_DIR, Policy, load_policy, read_policy
from wipe_planner.sac import Actor, Encoder
from wipe_sim.baselines import CenterBaseline
from wipe_sim.scenes import HELD_OUT_SCENES

SCENES_PER_FAMILY = 8


def held_out(task: str) -> np.ndarray:
    return np.concatenate([family_scenes(task, f, SCENES_PER_FAMILY, seed=99) for f in HELD_OUT_SCENES])


def untrained(task: str, seed: int = 0) -> Policy:
    """A random network of the shipped architecture, deployed like the shipped one (no selection)."""
    torch.manual_seed(seed)
    meta = read_policy(POLICY_DIR / task).meta
    encoder = Encoder(meta["latent_dim"], meta["encoder_channels"])
    actor = Actor(meta["latent_dim"], meta["hidden_dim"], meta["low"], meta["high"], meta["theta_margin"])
    return Policy(encoder, actor, meta, idle_draws=IDLE_DRAWS)


def mean_wipes(act_batch, task: str, scenes: np.ndarray) -> float:
    return float(np.mean(rollout(act_batch, task, scenes, seed=5).wipes))


@pytest.fixture(scope="module", params=["crumbs", "spills"])
def case(request):
    task = request.param
    scenes = held_out(task)
    centre = mean_wipes(batched([CenterBaseline() for _ in scenes]), task, scenes)
    return task, scenes, centre


def test_the_shipped_actor_needs_fewer_wipes_than_the_centre_baseline_and_a_random_one_does_not(case):
    task, scenes, centre = case
    actor = load_policy(task, selection=None)  # the network's own wipes, shielded
    assert mean_wipes(actor.act_batch, task, scenes) < centre
    assert mean_wipes(untrained(task).act_batch, task, scenes) >= centre  # the test can fail


def test_the_deployed_planner_needs_fewer_wipes_than_the_centre_baseline(case):
    task, scenes, centre = case
    deployed = load_policy(task)
    assert mean_wipes(deployed.act_batch, task, scenes) < 0.6 * centre
