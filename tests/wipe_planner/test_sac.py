"""SAC building blocks: preprocessing, squashed Gaussian, replay buffer, and that an update learns."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from torch.distributions import AffineTransform, Normal, TanhTransform, TransformedDistribution

from wipe_planner.sac import SAC, Actor, ReplayBuffer, SACConfig, action_features, preprocess, symmetry_augment
from wipe_sim.env import observe
from wipe_sim.sde import SDEParams, simulate_wipe_batch

LOW = np.zeros(4, np.float32)
HIGH = np.array([1.0, 1.0, 2 * math.pi, 1.0], np.float32)


def test_preprocess_space_to_depth_keeps_every_pixel_in_place():
    masks = torch.zeros(2, 1, 64, 64, dtype=torch.uint8)
    masks[0, 0, 37, 10] = 255  # row 37 -> cell 9, offset 1; column 10 -> cell 2, offset 2
    x = preprocess(masks)
    assert x.shape == (2, 18, 16, 16)
    assert x[0, :16].sum() == 1 and x[0, 1 * 4 + 2, 9, 2] == 1 and x[1, :16].sum() == 0
    # coordinate channels: channel 16 grows along columns (x), channel 17 along rows (y)
    assert torch.all(x[0, 16, :, 1:] > x[0, 16, :, :-1]) and torch.all(x[0, 16, 1:, :] == x[0, 16, :-1, :])
    assert torch.all(x[0, 17, 1:, :] > x[0, 17, :-1, :]) and x[0, 17].min() > -1 and x[0, 17].max() < 1


def test_actor_actions_in_bounds_and_log_prob_is_the_tanh_change_of_variables():
    torch.manual_seed(0)
    actor = Actor(8, 32, LOW, HIGH, theta_margin=0.0)
    z = torch.randn(512, 8)
    a, log_prob, mean = actor.get_action(z)
    assert torch.all(a >= torch.as_tensor(LOW)) and torch.all(a[:, [0, 1, 3]] <= torch.as_tensor(HIGH[[0, 1, 3]]))
    assert torch.all(a[:, 2] < 2 * math.pi) and torch.all(torch.isfinite(log_prob))
    # reference density: tanh then affine transform of the same Gaussian (no theta margin here)
    mu, log_std = actor(z)
    ref = TransformedDistribution(
        Normal(mu, log_std.exp()), [TanhTransform(), AffineTransform(actor.action_bias, actor.action_scale)]
    )
    torch.manual_seed(1)
    a, log_prob, _ = actor.get_action(z)
    inner = (a[:, [0, 1, 3]] > 1e-3).all(1) & (a[:, [0, 1, 3]] < 1 - 1e-3).all(1)
    inner &= (a[:, 2] > 1e-2) & (a[:, 2] < 2 * math.pi - 1e-2)
    expected = ref.log_prob(a[inner]).sum(1)
    assert torch.allclose(log_prob[inner], expected, atol=2e-2)


def test_theta_margin_wraps_directions_into_the_action_space():
    actor = Actor(4, 16, LOW, HIGH, theta_margin=math.pi / 2)
    u = torch.tensor([[0.0, 0.0, -0.9, 0.0], [0.0, 0.0, 0.9, 0.0]])  # tanh(u) * 1.5 pi + pi
    theta = actor.squash(torch.atanh(u))[:, 2]
    expected = np.mod(np.array([-0.9, 0.9]) * 1.5 * np.pi + np.pi, 2 * np.pi)
    assert np.allclose(theta.numpy(), expected, atol=1e-5) and torch.all((theta >= 0) & (theta < 2 * math.pi))


def test_critic_features_identify_theta_zero_and_two_pi():
    a = torch.tensor([[0.2, 0.3, 0.0, 0.5], [0.2, 0.3, 2 * math.pi, 0.5], [0.2, 0.3, math.pi, 0.5]])
    f = action_features(a, torch.as_tensor(LOW), torch.as_tensor(HIGH))
    assert torch.allclose(f[0], f[1], atol=1e-6) and not torch.allclose(f[0], f[2])
    assert torch.allclose(f[0], torch.tensor([-0.6, -0.4, 1.0, 0.0, 0.0]), atol=1e-6)


def test_replay_buffer_round_trips_masks_and_wraps_around():
    rng = np.random.default_rng(0)
    rb = ReplayBuffer(capacity=10, seed=0)
    masks = (rng.random((14, 1, 64, 64)) < 0.1).astype(np.uint8) * 255
    for start in (0, 7):  # 14 transitions into 10 slots: the first 4 are overwritten
        sl = slice(start, start + 7)
        rb.add(masks[sl], rng.random((7, 4)), np.arange(start, start + 7), masks[sl][:, :, ::-1], np.ones(7))
    assert rb.size == 10 and rb.pos == 4
    assert set(rb.rewards.astype(int)) == set(range(4, 14))
    obs, actions, rewards, next_obs, dones = rb.sample(64)
    assert obs.shape == (64, 64, 64) and obs.dtype == torch.uint8 and actions.shape == (64, 4)
    for o, r, o2 in zip(obs.numpy(), rewards.numpy().astype(int), next_obs.numpy()):
        assert np.array_equal(o, masks[r, 0]) and np.array_equal(o2, masks[r, 0, ::-1])
    assert torch.all(dones == 1)


@pytest.fixture
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as in training; small batches are slower on two contended threads
    yield
    torch.set_num_threads(threads)


@pytest.mark.timeout(120)
def test_update_learns_to_wipe_where_the_blob_is(one_thread):
    """A one-step task of the same spaces: reward -||(x, y) - blob centre||; after 200 updates the
    mean action must sit on the blob (about 4 cm off here), well within what the best constant
    wipe start achieves (about 26 cm)."""
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:64, 0:64]

    def scenes(n):
        centres = rng.uniform(0.15, 0.85, (n, 2))
        c = centres * 64
        masks = ((xx - c[:, 0, None, None]) ** 2 + (yy - c[:, 1, None, None]) ** 2 < 36).astype(np.uint8) * 255
        return masks, centres

    agent = SAC(SACConfig(gamma=0.0, latent_dim=32, hidden_dim=64, q_lr=1e-3, policy_lr=1e-3), LOW, HIGH)
    rb = ReplayBuffer(4096, seed=0)
    for it in range(200):
        masks, centres = scenes(16)
        actions = rng.uniform(LOW, HIGH, (16, 4)) if it < 20 else agent.act(masks)
        reward = -np.linalg.norm(actions[:, :2] - centres, axis=1)
        rb.add(masks, actions.astype(np.float32), reward, masks, np.ones(16))
        info = agent.update(*rb.sample(64))
    assert all(np.isfinite(v) for v in info.values())
    masks, centres = scenes(200)
    err = np.linalg.norm(agent.act(masks, deterministic=True)[:, :2] - centres, axis=1).mean()
    constant = np.linalg.norm(centres - centres.mean(0), axis=1).mean()
    assert err < 0.5 * constant, (err, constant)


def table_symmetry(positions: np.ndarray, k: int) -> np.ndarray:
    """Element k (bits: flip x, flip y, transpose, applied in that order) of the unit square's D4."""
    p = positions.copy()
    if k & 1:
        p[..., 0] = 1.0 - p[..., 0]
    if k & 2:
        p[..., 1] = 1.0 - p[..., 1]
    if k & 4:
        p = p[..., ::-1].copy()
    return p


def test_symmetry_augment_maps_a_transition_to_a_transition_of_the_sde():
    """Every augmented (o, a, o') must be what the SDE gives from the mirrored particles."""
    params = SDEParams.crumbs(alpha=0.0)  # deterministic pushing: the images must match exactly
    rng = np.random.default_rng(3)
    P = rng.uniform(0.1, 0.6, (1, 400, 2)) * np.array([1.0, 0.7])  # no symmetry of its own
    absorbed = np.zeros((1, 400), bool)
    a = np.array([[0.15, 0.2, 0.5, 0.35]])
    P1, _ = simulate_wipe_batch(P, absorbed, a, params, rng)
    n = 48
    obs = torch.from_numpy(np.repeat(observe(P, absorbed, params), n, 0))
    next_obs = torch.from_numpy(np.repeat(observe(P1, absorbed, params), n, 0))
    actions = torch.from_numpy(np.repeat(a, n, 0)).float()
    aug_obs, aug_actions, aug_next = symmetry_augment(obs, actions, next_obs, (1.0, 1.0), rng)
    assert torch.equal(obs, torch.from_numpy(np.repeat(observe(P, absorbed, params), n, 0)))  # inputs kept
    images = [observe(table_symmetry(P, k), absorbed, params)[0] for k in range(8)]
    seen = set()
    for o, act, o1 in zip(aug_obs.numpy(), aug_actions.numpy().astype(float), aug_next.numpy()):
        (k,) = [k for k in range(8) if np.array_equal(images[k], o)]
        seen.add(k)
        Pk1, _ = simulate_wipe_batch(table_symmetry(P, k), absorbed, act[None], params, rng)
        assert np.count_nonzero(observe(Pk1, absorbed, params)[0] != o1) <= 2  # float ties at pixel edges
        assert np.isclose(act[3], a[0, 3]) and 0 <= act[2] < 2 * math.pi
    assert len(seen) >= 6
