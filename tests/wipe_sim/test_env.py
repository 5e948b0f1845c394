"""The wiping MDP: observation o(s), inflation, metrics, rewards, termination, and both envs' APIs."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from wipe_sim.env import EnvConfig, WipeEnv, WipeVectorEnv, crumbs_error, dirty_pixels, inflate, observe
from wipe_sim.sde import SDEParams

P = SDEParams()


def test_observation_follows_the_mask_convention():
    pos = np.array([[0.0, 0.0], [0.5, 0.26], [1.0, 1.0], [0.999, 0.01], [1.2, 0.5], [0.3, 0.3]])
    absorbed = np.array([False, False, False, False, False, True])
    mask = observe(pos, absorbed, P)
    assert mask.shape == (64, 64) and mask.dtype == np.uint8
    # pixel (row r, col c) covers x ∈ [c/64, (c+1)/64), y ∈ [r/64, (r+1)/64); x = w̄ falls in col 63.
    expected = {(0, 0), (16, 32), (63, 63), (0, 63)}
    assert set(zip(*np.nonzero(mask))) == expected and np.all(mask[tuple(np.array(list(expected)).T)] == 255)
    # Off the table (x = 1.2) and absorbed particles are not dirt on the table.
    batched = observe(np.stack([pos, pos]), np.stack([absorbed, ~absorbed]), P)
    assert batched.shape == (2, 64, 64) and np.array_equal(batched[0], mask) and dirty_pixels(batched[1]) == 1


def test_inflate_grows_each_dirty_pixel_by_two():
    mask = np.zeros((64, 64), np.uint8)
    mask[30, 30] = 255
    big = inflate(mask, px=2)
    assert big[30, 32] == big[28, 30] == 255 and big[30, 33] == 0 and big[32, 32] == 0
    assert mask.sum() == 255  # the input is not modified
    assert np.array_equal(inflate(mask, px=0), mask)
    assert inflate(np.stack([mask, mask]), 1).shape == (2, 64, 64)


def test_crumbs_error_reading_of_eq2():
    centre = np.array([0.5, 0.5])
    ring = centre + np.sqrt(0.02) * np.column_stack([np.cos(np.arange(100)), np.sin(np.arange(100))])
    assert crumbs_error(ring, np.zeros(100, bool), P) == pytest.approx(0.02)  # RMS radius 14.1 cm
    assert crumbs_error(np.tile(centre, (10, 1)), np.zeros(10, bool), P) == pytest.approx(0.0)


@pytest.mark.filterwarnings("ignore:.*symmetric and normalized")  # A is the paper's box, not [-1, 1]
def test_registered_and_passes_the_gymnasium_checker():
    env = gym.make("wipe_sim.env:WipeCrumbs-v0")
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs) and set(info) >= {"metric", "off_table"}
    assert gym.make("WipeSpills-v0").unwrapped.config.sde == SDEParams.spills()
    check_env(WipeEnv("spills", seed=0), skip_render_check=True)
    low, high = env.action_space.low, env.action_space.high
    np.testing.assert_array_equal(low, 0)
    np.testing.assert_allclose(high, [1.0, 1.0, 2 * np.pi, 1.0], rtol=1e-6)


def test_reset_from_given_particles_and_seeded_determinism():
    env = WipeEnv("crumbs")
    pos = np.random.default_rng(0).uniform(0.1, 0.3, (1000, 2))
    obs, info = env.reset(options={"particles": pos})
    assert np.array_equal(obs[0], observe(pos, np.zeros(1000, bool), P))
    assert info["metric"] == pytest.approx(crumbs_error(pos, np.zeros(1000, bool), P)) and info["wipes"] == 0
    half = pos.copy()
    half[:400] = np.nan  # NaN rows: absent particles
    obs, info = env.reset(options={"particles": half})
    assert np.array_equal(obs[0], observe(pos[400:], np.zeros(600, bool), P)) and env.absorbed[:400].all()
    assert info["metric"] == pytest.approx(crumbs_error(pos[400:], np.zeros(600, bool), P))
    for bad in (np.inf, -np.inf):
        broken = pos.copy()
        broken[3, 0] = bad
        with pytest.raises(ValueError, match="finite"):
            env.reset(options={"particles": broken})
    broken = pos.copy()
    broken[3, 1] = np.nan  # half a row missing is an error, not an absence
    with pytest.raises(ValueError, match="finite"):
        env.reset(options={"particles": broken})
    with pytest.raises(ValueError, match="finite"):
        env.reset(options={"particles": pos[:10]})
    runs = []
    for _ in range(2):
        e = WipeEnv("spills", seed=7)
        o, _ = e.reset()
        o2, *_ = e.step(np.array([0.2, 0.5, 0.0, 0.6]))
        runs.append((o, o2))
    assert all(np.array_equal(a, b) for a, b in zip(*runs))


def test_crumbs_reward_and_termination():
    cfg = EnvConfig(task="crumbs", crumbs_reward_scale=10.0)
    env = WipeEnv("crumbs", seed=0, config=cfg)
    # A tight pile 20 cm left of the centre: e = 0.04 > 0.02. Wiping it to the centre ends the episode.
    pile = np.random.default_rng(1).normal((0.3, 0.5), 0.01, (1000, 2))
    env.reset(options={"particles": pile})
    _, reward, terminated, truncated, info = env.step(np.array([0.25, 0.5, 0.0, 0.25]))
    assert terminated and not truncated and info["metric"] < 0.02
    assert reward == pytest.approx(-10.0 * info["metric"], rel=1e-5) and not info["off_table"]


def test_spills_reward_termination_and_off_table_penalty():
    cfg = EnvConfig(task="spills", sde=SDEParams.spills(lam=100.0), spills_reward_scale=0.01, mu=3.0)
    env = WipeEnv("spills", seed=0, config=cfg)
    spill = np.random.default_rng(1).uniform((0.45, 0.45), (0.55, 0.55), (1000, 2))
    _, info = env.reset(options={"particles": spill})
    dirty = info["metric"]
    _, reward, terminated, _, info = env.step(np.array([0.4, 0.5, 0.0, 0.3]))  # absorbs all (λ = 100)
    assert terminated and info["metric"] == 0 and reward == pytest.approx(0.01 * dirty)
    # Pushing dirt over the edge x = w̄ costs μ at every wipe while it lies there.
    edge = np.column_stack([np.full(1000, 0.97), np.linspace(0.4, 0.6, 1000)])
    env = WipeEnv("crumbs", seed=0, config=EnvConfig(task="crumbs", mu=3.0, crumbs_reward_scale=1.0))
    env.reset(options={"particles": edge})
    _, reward, terminated, _, info = env.step(np.array([0.9, 0.5, 0.0, 0.3]))
    assert info["off_table"] and not terminated and reward == pytest.approx(-info["metric"] - 3.0, rel=1e-5)
    _, reward, *_ = env.step(np.array([0.5, 0.5, 0.0, 0.0]))
    assert reward == pytest.approx(-info["metric"] - 3.0, rel=1e-5)


def test_truncation_after_n_wipes_and_bad_actions():
    env = WipeEnv("crumbs", seed=0, config=EnvConfig(task="crumbs", max_wipes=3))
    env.reset()
    flags = [env.step(np.array([0.5, 0.5, 0.0, 0.0]))[3] for _ in range(3)]
    assert flags == [False, False, True]
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.array([np.nan, 0.5, 0.0, 0.3]))
    with pytest.raises(ValueError, match="expected 1 wipe"):
        env.step(np.array([0.5, 0.5, 0.0]))
    # Out-of-range actions are clipped into A: a 5 m wipe from x = -1 is one of L = 1 m from x = 0,
    # which pushes the dirt just over the far edge (it stops within one step, δ = 1.5 cm, of it).
    pos = np.column_stack([np.full(1000, 0.05), np.linspace(0.45, 0.55, 1000)])
    env.reset(options={"particles": pos})
    *_, info = env.step(np.array([-1.0, 0.5, 0.0, 5.0]))
    assert info["off_table"] and 1.0 < env.positions[:, 0].max() < 1.0 + 0.015 + 0.005


def test_crumbs_resets_are_never_already_solved():
    env = WipeVectorEnv("crumbs", num_envs=200, seed=3)
    _, info = env.reset()
    assert info["metric"].min() >= 0.02


def test_vector_env_batches_and_autoresets_in_the_same_step():
    B = 8
    env = WipeVectorEnv("spills", num_envs=B, seed=0, config=EnvConfig(task="spills", max_wipes=2))
    obs, info = env.reset()
    assert obs.shape == (B, 1, 64, 64) and obs.dtype == np.uint8 and info["metric"].shape == (B,)
    actions = np.tile([0.5, 0.5, 0.0, 0.0], (B, 1))
    obs1, rew, term, trunc, info = env.step(actions)
    assert rew.shape == term.shape == trunc.shape == (B,) and rew.dtype == np.float32
    assert not (term | trunc).any() and "final_obs" not in info and np.array_equal(obs1, obs)
    obs2, rew, term, trunc, info = env.step(actions)
    assert trunc.all() and np.array_equal(info["final_obs"], obs1) and np.all(info["final_wipes"] == 2)
    assert np.all(info["wipes"] == 0) and not np.array_equal(obs2, obs1)  # new episodes
    assert env.observation_space.shape == (B, 1, 64, 64) and env.action_space.shape == (B, 4)
    again = WipeVectorEnv("spills", num_envs=B, seed=0, config=EnvConfig(task="spills", max_wipes=2))
    assert np.array_equal(again.reset()[0], obs)


def test_scenes_start_on_the_table_and_differ_by_kind():
    from wipe_sim.scenes import sample_scenes

    rng = np.random.default_rng(0)
    gauss, mix = sample_scenes("gaussian", rng, 50, 500), sample_scenes("mixture", rng, 50, 500)
    assert gauss.shape == mix.shape == (50, 500, 2)
    for s in (gauss, mix):
        assert s.min() >= 0 and s.max() <= 1
    # A mixture of small blobs covers fewer pixels per particle than one big Gaussian.
    none = np.zeros((50, 500), bool)
    assert np.median(dirty_pixels(observe(mix, none, P))) < np.median(dirty_pixels(observe(gauss, none, P)))
    with pytest.raises(ValueError, match="unknown scene"):
        sample_scenes("blob", rng, 1)


def test_deployment_inflation_in_the_observation():
    pos = np.tile([[0.5, 0.5]], (1000, 1))
    env = WipeEnv("crumbs", config=EnvConfig(task="crumbs", inflate_px=2))
    obs, info = env.reset(options={"particles": pos})
    assert dirty_pixels(obs[0]) == dirty_pixels(inflate(observe(pos, np.zeros(1000, bool), P))) > 1
    assert info["metric"] == pytest.approx(0.0)
