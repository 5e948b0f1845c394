"""Soft actor-critic (Haarnoja et al., 2018) with the CNN of paper Fig. 4, for planning wipes.

Reads top to bottom like CleanRL's ``sac_continuous_action.py``: the hyper-parameters
(:class:`SACConfig`), the observation preprocessing, the networks (:class:`Encoder`,
:class:`SoftQNetwork`, :class:`Actor`), the replay buffer, the table-symmetry augmentation of a
sampled batch, and one update step (:meth:`SAC.update`: critic loss, actor loss, entropy
temperature, target update).

The observation is the 64x64 mask o(s) of paper §IV-B; the action a = (x, y, theta, length) of
§IV-B lives in A = [0, w] x [0, h] x [0, 2 pi] x [0, L]. Design for cheap updates on a CPU: one
convolutional encoder is shared by the actor and the twin critics; only the critic loss trains it
and the actor reads its features detached (as in SAC-AE / DrQ), so one batch costs one encoder
pass with gradients plus one target-encoder pass.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

MASK_SIZE = 64
PATCH = 4  # space-to-depth block of the encoder's input
LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


@dataclass
class SACConfig:
    gamma: float = 0.95
    """discount factor over wipes (episodes are at most N = 20 wipes long)"""
    tau: float = 0.01
    """Polyak factor of the target encoder and critics"""
    q_lr: float = 1e-3
    """Adam learning rate of the encoder and the critics"""
    policy_lr: float = 1e-3
    """Adam learning rate of the actor"""
    alpha_lr: float = 3e-4
    """Adam learning rate of the entropy temperature"""
    init_alpha: float = 0.1
    """initial entropy temperature"""
    autotune: bool = True
    """tune the entropy temperature towards target_entropy = -dim(A)"""
    latent_dim: int = 64
    """size of the encoder's feature vector"""
    encoder_channels: int = 32
    """channels of the encoder's convolutions"""
    hidden_dim: int = 256
    """width of the actor's and critics' MLPs"""
    theta_margin: float = math.pi / 2
    """the actor's theta range is [-margin, 2 pi + margin], wrapped to [0, 2 pi): no direction
    sits at the saturated end of the tanh squashing"""


def preprocess(masks: torch.Tensor) -> torch.Tensor:
    """uint8 masks (B, 64, 64) or (B, 1, 64, 64), 255 = dirty, to the network input (B, 18, 16, 16).

    The binary mask is folded 4x4 pixels into 16 channels (space-to-depth, as ``pixel_unshuffle``
    but on the uint8 data, which is 2x faster: a lossless stride-4 patching, half the cost of an
    equivalent first convolution on a CPU), and two channels give the cells' x and y in [-1, 1]
    (CoordConv, Liu et al. 2018): the policy regresses table coordinates, and convolutions alone
    are blind to absolute position.
    """
    n = MASK_SIZE // PATCH
    x = masks.reshape(-1, n, PATCH, n, PATCH).permute(0, 2, 4, 1, 3).reshape(-1, PATCH * PATCH, n, n)
    x = x.gt(0).float()
    axis = torch.linspace(-1.0 + 1.0 / n, 1.0 - 1.0 / n, n, device=x.device)
    yy, xx = torch.meshgrid(axis, axis, indexing="ij")  # row r <-> y, column c <-> x (DESIGN.md)
    return torch.cat([x, torch.stack([xx, yy]).expand(x.shape[0], 2, n, n)], dim=1)


class Encoder(nn.Module):
    """Fig. 4's convolutions over the 64x64 mask, to a latent vector (LayerNorm + tanh bounded)."""

    def __init__(self, latent_dim: int = 64, channels: int = 32):
        super().__init__()
        self.convs = nn.Sequential(
            nn.Conv2d(PATCH * PATCH + 2, channels, kernel_size=3, stride=2, padding=1),
            nn.ReLU(),  # 8x8
            nn.Conv2d(channels, channels, kernel_size=3, stride=2, padding=1),
            nn.ReLU(),  # 4 x 4
            nn.Flatten(),
        )
        self.fc = nn.Sequential(nn.Linear(channels * 4 * 4, latent_dim), nn.LayerNorm(latent_dim), nn.Tanh())

    def forward(self, masks: torch.Tensor) -> torch.Tensor:
        return self.fc(self.convs(preprocess(masks)))


def mlp(in_dim: int, out_dim: int, hidden_dim: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Linear(in_dim, hidden_dim),
        nn.ReLU(),
        nn.Linear(hidden_dim, hidden_dim),
        nn.ReLU(),
        nn.Linear(hidden_dim, out_dim),
    )


def action_features(actions: torch.Tensor, low: torch.Tensor, high: torch.Tensor) -> torch.Tensor:
    """Critic input for env actions (x, y, theta, length): x, y, length scaled to [-1, 1] and
    theta as (cos, sin), so that theta = 0 and theta = 2 pi are the same wipe to the critic."""
    unit = 2.0 * (actions - low) / (high - low) - 1.0
    theta = actions[:, 2:3]
    return torch.cat([unit[:, 0:2], torch.cos(theta), torch.sin(theta), unit[:, 3:4]], dim=1)


class SoftQNetwork(nn.Module):
    """Q(z, a): one of the twin critics, on the encoder's latent z and the action features."""

    def __init__(self, latent_dim: int, hidden_dim: int):
        super().__init__()
        self.net = mlp(latent_dim + 5, 1, hidden_dim)

    def forward(self, z: torch.Tensor, a_features: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([z, a_features], dim=1)).squeeze(-1)


class Actor(nn.Module):
    """Squashed Gaussian policy pi(a | z) over the 4-D action, rescaled to the action bounds."""

    def __init__(self, latent_dim: int, hidden_dim: int, low, high, theta_margin: float):
        super().__init__()
        self.net = mlp(latent_dim, 8, hidden_dim)  # mean and log std of the 4-D Gaussian
        low = torch.as_tensor(low, dtype=torch.float32).clone()
        high = torch.as_tensor(high, dtype=torch.float32).clone()
        low[2], high[2] = low[2] - theta_margin, high[2] + theta_margin
        self.register_buffer("action_scale", (high - low) / 2.0)
        self.register_buffer("action_bias", (high + low) / 2.0)

    def forward(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, log_std = self.net(z).chunk(2, dim=1)
        log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (torch.tanh(log_std) + 1.0)
        return mean, log_std

    def squash(self, u: torch.Tensor) -> torch.Tensor:
        """Gaussian sample u to an env action: tanh, rescale, and theta wrapped to [0, 2 pi)."""
        a = torch.tanh(u) * self.action_scale + self.action_bias
        return torch.cat([a[:, :2], torch.remainder(a[:, 2:3], 2.0 * math.pi), a[:, 3:]], dim=1)

    def get_action(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Sampled env action, its log-probability (tanh change of variables) and the mean action."""
        mean, log_std = self(z)
        normal = torch.distributions.Normal(mean, log_std.exp())
        u = normal.rsample()
        y = torch.tanh(u)
        # log pi(a) = log N(u) - sum log |d a / d u|, a = scale * tanh(u) + bias (SAC paper, App. C)
        log_prob = normal.log_prob(u) - torch.log(self.action_scale * (1.0 - y.pow(2)) + 1e-6)
        return self.squash(u), log_prob.sum(1), self.squash(mean)


class ReplayBuffer:
    """Uniform replay of (o, a, r, o', done); masks stored as bits (512 bytes each, binary by the
    mask convention), so 10^6 transitions fit in about 1 GB."""

    def __init__(self, capacity: int, action_dim: int = 4, seed: int | None = None):
        self.capacity, self.size, self.pos = capacity, 0, 0
        n_bytes = MASK_SIZE * MASK_SIZE // 8
        self.obs = np.zeros((capacity, n_bytes), np.uint8)
        self.next_obs = np.zeros((capacity, n_bytes), np.uint8)
        self.actions = np.zeros((capacity, action_dim), np.float32)
        self.rewards = np.zeros(capacity, np.float32)
        self.dones = np.zeros(capacity, np.float32)
        self.rng = np.random.default_rng(seed)

    @staticmethod
    def pack(masks: np.ndarray) -> np.ndarray:
        return np.packbits(np.asarray(masks).reshape(len(masks), -1) > 0, axis=1)

    @staticmethod
    def unpack(bits: np.ndarray) -> np.ndarray:
        return np.unpackbits(bits, axis=1).reshape(-1, MASK_SIZE, MASK_SIZE) * np.uint8(255)

    def add(self, obs, actions, rewards, next_obs, dones) -> None:
        """Add a batch of B transitions (arrays with leading axis B)."""
        idx = (self.pos + np.arange(len(actions))) % self.capacity
        self.obs[idx], self.next_obs[idx] = self.pack(obs), self.pack(next_obs)
        self.actions[idx], self.rewards[idx], self.dones[idx] = actions, rewards, dones
        self.pos = int(idx[-1] + 1) % self.capacity
        self.size = min(self.size + len(idx), self.capacity)

    def sample(self, batch_size: int) -> tuple[torch.Tensor, ...]:
        idx = self.rng.integers(0, self.size, batch_size)
        return (
            torch.from_numpy(self.unpack(self.obs[idx])),
            torch.from_numpy(self.actions[idx]),
            torch.from_numpy(self.rewards[idx]),
            torch.from_numpy(self.unpack(self.next_obs[idx])),
            torch.from_numpy(self.dones[idx]),
        )


def symmetry_augment(obs, actions, next_obs, table_size, rng: np.random.Generator):
    """Each transition mapped by a random symmetry of the table (SAC on an exactly equivariant MDP):
    the flips x -> w - x (mask columns reversed, theta -> pi - theta) and y -> h - y (rows
    reversed, theta -> -theta), and on a square table the transpose x <-> y (theta -> pi/2 - theta).
    They map the centre to itself and the table onto itself, so eq. (2), eq. (3), the off-table
    penalty and the SDE (1) are invariant: every stored transition is also a valid one of its
    image, which multiplies the data the critics see by up to 8 at the price of three flips.
    """
    w, h = table_size
    obs, next_obs, actions = obs.clone(), next_obs.clone(), actions.clone()
    n_ops = 3 if math.isclose(w, h) else 2
    for op, pick in enumerate(rng.random((n_ops, len(actions))) < 0.5):
        i = torch.from_numpy(np.nonzero(pick)[0])
        x, y, theta = actions[i, 0], actions[i, 1], actions[i, 2]
        if op == 0:
            obs[i], next_obs[i] = obs[i].flip(-1), next_obs[i].flip(-1)
            actions[i, 0], actions[i, 2] = w - x, math.pi - theta
        elif op == 1:
            obs[i], next_obs[i] = obs[i].flip(-2), next_obs[i].flip(-2)
            actions[i, 1], actions[i, 2] = h - y, -theta
        else:
            obs[i], next_obs[i] = obs[i].transpose(-1, -2), next_obs[i].transpose(-1, -2)
            actions[i, 0], actions[i, 1], actions[i, 2] = y, x, math.pi / 2 - theta
    actions[:, 2] = torch.remainder(actions[:, 2], 2 * math.pi)
    return obs, actions, next_obs


def polyak(target: nn.Module, source: nn.Module, tau: float) -> None:
    with torch.no_grad():
        for tp, p in zip(target.parameters(), source.parameters()):
            tp.lerp_(p, tau)


class SAC(nn.Module):
    """The agent: shared encoder, actor, twin critics, their targets, and the temperature."""

    def __init__(self, cfg: SACConfig, low, high):
        super().__init__()
        self.cfg = cfg
        self.register_buffer("low", torch.as_tensor(low, dtype=torch.float32))
        self.register_buffer("high", torch.as_tensor(high, dtype=torch.float32))
        self.encoder = Encoder(cfg.latent_dim, cfg.encoder_channels)
        self.actor = Actor(cfg.latent_dim, cfg.hidden_dim, low, high, cfg.theta_margin)
        self.qf1 = SoftQNetwork(cfg.latent_dim, cfg.hidden_dim)
        self.qf2 = SoftQNetwork(cfg.latent_dim, cfg.hidden_dim)
        self.encoder_target = Encoder(cfg.latent_dim, cfg.encoder_channels)
        self.qf1_target = SoftQNetwork(cfg.latent_dim, cfg.hidden_dim)
        self.qf2_target = SoftQNetwork(cfg.latent_dim, cfg.hidden_dim)
        for target, source in self.target_pairs():
            target.load_state_dict(source.state_dict())
            target.requires_grad_(False)
        self.log_alpha = nn.Parameter(torch.tensor(math.log(cfg.init_alpha)), requires_grad=cfg.autotune)
        self.target_entropy = -float(len(low))
        critic_params = [*self.encoder.parameters(), *self.qf1.parameters(), *self.qf2.parameters()]
        self.q_optimizer = torch.optim.Adam(critic_params, lr=cfg.q_lr)
        self.actor_optimizer = torch.optim.Adam(self.actor.parameters(), lr=cfg.policy_lr)
        self.alpha_optimizer = torch.optim.Adam([self.log_alpha], lr=cfg.alpha_lr)

    def target_pairs(self):
        return [(self.encoder_target, self.encoder), (self.qf1_target, self.qf1), (self.qf2_target, self.qf2)]

    def features(self, actions: torch.Tensor) -> torch.Tensor:
        return action_features(actions, self.low, self.high)

    @torch.no_grad()
    def act(self, masks: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """Env actions (B, 4) for uint8 masks (B, 64, 64): sampled, or the mean for evaluation."""
        action, _, mean = self.actor.get_action(self.encoder(torch.as_tensor(masks, device=self.low.device)))
        return (mean if deterministic else action).cpu().numpy()

    def update(self, obs, actions, rewards, next_obs, dones) -> dict[str, float]:
        """One gradient step of the critics + encoder, the actor and the temperature."""
        alpha = self.log_alpha.exp().detach()
        # soft Bellman target: r + gamma (1 - done) (min_j Q'_j(o', a') - alpha log pi(a' | o'));
        # the target encoder also feeds the actor here (one encoder pass over o' instead of two)
        with torch.no_grad():
            z_next = self.encoder_target(next_obs)
            next_actions, next_log_pi, _ = self.actor.get_action(z_next)
            f_next = self.features(next_actions)
            min_q_next = torch.min(self.qf1_target(z_next, f_next), self.qf2_target(z_next, f_next))
            q_target = rewards + (1.0 - dones) * self.cfg.gamma * (min_q_next - alpha * next_log_pi)

        # critic loss (trains the shared encoder too)
        z = self.encoder(obs)
        f = self.features(actions)
        qf1_a, qf2_a = self.qf1(z, f), self.qf2(z, f)
        qf_loss = F.mse_loss(qf1_a, q_target) + F.mse_loss(qf2_a, q_target)
        self.q_optimizer.zero_grad()
        qf_loss.backward()
        self.q_optimizer.step()

        # actor loss: E[alpha log pi(a | o) - min_j Q_j(o, a)], encoder features detached
        z = z.detach()
        pi, log_pi, _ = self.actor.get_action(z)
        f_pi = self.features(pi)
        actor_loss = (alpha * log_pi - torch.min(self.qf1(z, f_pi), self.qf2(z, f_pi))).mean()
        self.actor_optimizer.zero_grad()
        actor_loss.backward()
        self.actor_optimizer.step()

        # entropy temperature: drive the policy's entropy towards target_entropy
        alpha_loss = torch.zeros(())
        if self.cfg.autotune:
            alpha_loss = (-self.log_alpha.exp() * (log_pi.detach() + self.target_entropy)).mean()
            self.alpha_optimizer.zero_grad()
            alpha_loss.backward()
            self.alpha_optimizer.step()

        for target, source in self.target_pairs():
            polyak(target, source, self.cfg.tau)
        return {
            "qf_loss": qf_loss.item(),
            "actor_loss": actor_loss.item(),
            "alpha": alpha.item(),
            "alpha_loss": alpha_loss.item(),
            "q_mean": qf1_a.mean().item(),
            "entropy": -log_pi.mean().item(),
        }
