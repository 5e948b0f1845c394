"""Saving, loading and the shipped policies; the training command end to end on a tiny budget."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from wipe_planner import train
from wipe_planner.policy import POLICY_DIR, TASKS, check_mask, load_policy, read_policy, save_policy
from wipe_planner.sac import SAC, SACConfig
from wipe_sim.env import WipeEnv

LOW = np.zeros(4, np.float32)
HIGH = np.array([1.0, 1.0, 2 * math.pi, 1.0], np.float32)


def random_masks(n: int, seed: int = 0) -> np.ndarray:
    return (np.random.default_rng(seed).random((n, 64, 64)) < 0.05).astype(np.uint8) * 255


def test_saved_policy_acts_as_the_trained_agent(tmp_path):
    torch.manual_seed(0)
    cfg = SACConfig(latent_dim=16, hidden_dim=32, encoder_channels=8)
    agent = SAC(cfg, LOW, HIGH)
    meta = {
        "task": "crumbs",
        "low": LOW.tolist(),
        "high": HIGH.tolist(),
        "latent_dim": 16,
        "encoder_channels": 8,
        "hidden_dim": 32,
        "theta_margin": cfg.theta_margin,
    }
    save_policy(tmp_path / "crumbs", agent.encoder, agent.actor, meta)
    policy = read_policy(tmp_path / "crumbs.safetensors", None, explore_on_stall=False)  # the raw actor
    masks = random_masks(8)
    assert np.allclose(policy.act_batch(masks), agent.act(masks, deterministic=True), atol=1e-6)
    assert np.allclose(policy.act(masks[3]), policy.act_batch(masks[3:4])[0])
    assert policy.act(masks[3][None]) == policy.act(masks[3])  # (1, 64, 64) is accepted too
    assert load_policy("crumbs", tmp_path, None, False, selection=None).act(masks[0]) == policy.act(masks[0])


@pytest.mark.parametrize(
    "bad, words",
    [
        (np.zeros((64, 64), np.float32), "uint8"),
        (np.zeros((32, 32), np.uint8), "64x64"),
        (np.zeros((2, 64, 64), np.uint8), "64x64"),
    ],
)
def test_check_mask_rejects_bad_masks(bad, words):
    with pytest.raises(ValueError, match=words):
        check_mask(bad)


def test_load_policy_errors_name_the_problem(tmp_path):
    with pytest.raises(ValueError, match="unknown task"):
        load_policy("mop")
    with pytest.raises(FileNotFoundError, match="wipe_planner.train --task spills"):
        load_policy("spills", tmp_path)


@pytest.mark.parametrize("task", TASKS)
def test_shipped_policy_is_small_reproducible_and_wipes_inside_the_table(task):
    weights = POLICY_DIR / f"{task}.safetensors"
    assert weights.stat().st_size < 2e6
    meta = json.loads((POLICY_DIR / f"{task}.json").read_text())
    assert meta["task"] == task and meta["command"].startswith("python -m wipe_planner.train")
    assert meta["config"]["task"] == task and "seed" in meta["config"]
    policy = load_policy(task)
    env = WipeEnv(task, seed=0)
    for seed in range(5):
        obs, _ = env.reset(seed=seed)
        x, y, theta, length = policy.act(obs)
        assert 0 <= x <= 1 and 0 <= y <= 1 and 0 <= theta < 2 * math.pi and 0 <= length <= 1


def tiny_config(tmp_path, **overrides) -> train.Config:
    return train.Config(
        **{
            "task": "spills",
            "seed": 3,
            "total_updates": 6,
            "num_envs": 8,
            "learning_starts": 32,
            "batch_size": 16,
            "buffer_size": 512,
            "eval_every": 3,
            "eval_episodes": 4,
            "log_every": 2,
            "latent_dim": 16,
            "hidden_dim": 32,
            "encoder_channels": 8,
            "run_dir": str(tmp_path / "runs"),
            "export_dir": str(tmp_path / "export"),
            **overrides,
        }
    )


def test_training_run_writes_logs_checkpoints_and_is_reproducible(tmp_path):
    threads = torch.get_num_threads()
    first = train.train(tiny_config(tmp_path / "a"))
    second = train.train(tiny_config(tmp_path / "b"))
    torch.set_num_threads(threads)
    # the first update comes in the vector step that reaches learning_starts
    assert first["updates"] == 6 and first["env_steps"] == 32 + 5 * 8
    assert second["best_update"] == first["best_update"]
    run = tmp_path / "a" / "runs" / "spills_seed3"
    rows = (run / "progress.csv").read_text().splitlines()
    assert rows[0].startswith("update,env_steps") and len(rows) == 1 + 3
    for name in ("best", "latest"):
        assert (run / f"{name}.safetensors").exists() and (run / f"{name}.json").exists()
    exported = tmp_path / "a" / "export" / "spills.safetensors"
    assert exported.read_bytes() == (tmp_path / "b" / "export" / "spills.safetensors").read_bytes()
    meta = json.loads((tmp_path / "a" / "export" / "spills.json").read_text())
    assert meta["update"] == first["best_update"] and meta["config"]["seed"] == 3
    policy = load_policy("spills", tmp_path / "a" / "export")
    assert len(policy.act(random_masks(1)[0])) == 4


def test_cli_is_generated_from_the_config(capsys):
    cfg = train.parse_args(["--task", "spills", "--total-updates", "12", "--augment", "false", "--q-lr", "0.002"])
    assert (cfg.task, cfg.total_updates, cfg.augment, cfg.q_lr) == ("spills", 12, False, 0.002)
    assert cfg.gamma == SACConfig.gamma and cfg.num_envs == train.Config.num_envs
    with pytest.raises(SystemExit):
        train.parse_args(["--help"])
    help_text = capsys.readouterr().out
    assert "--total-updates" in help_text and "discount factor over wipes" in help_text


def test_command_line_reproduces_the_config():
    cfg = train.Config(task="spills", seed=4, augment=False, tau=0.02)
    command = train.command_line(cfg)
    assert command == "python -m wipe_planner.train --tau 0.02 --task spills --seed 4 --augment False"
    assert train.parse_args(command.split()[3:]) == cfg


def test_candidates_scored_as_executed_keep_the_pad_on_the_table():
    """With ``pad_half_width`` the selection's candidates are the wipes wipe_trajopt executes: the
    pad's width on the table (a wipe from an edge moved inside it), so the rollouts score the dirt
    the pad reaches; without it, oblique wipes from the edge are scored where the pad cannot go."""
    from wipe_planner.selection import SelectionParams
    from wipe_trajopt.reference import onto_table

    mask = np.zeros((64, 64), np.uint8)
    mask[10:50, 60:64] = 255  # a strip of spill along the +x edge
    off = []
    for half in (0.0, 0.15):
        policy = load_policy("spills", selection=SelectionParams(pad_half_width=half))
        wipes = policy.propose(mask[None])[0]
        moved = np.array([onto_table(w, (1.0, 1.0), 0.15) for w in wipes])
        off.append(int(np.sum(np.abs(moved[:, :2] - wipes[:, :2]).max(axis=1) > 1e-6)))
    assert off[0] > 0 and off[1] == 0, off


def test_the_deployed_planner_scores_the_listed_tasks_as_executed():
    """load_deployed (the planner node's and the loop bench's policies): the tasks in
    ``scored_as_executed`` keep the pad's width on the table in the selection, the others not."""
    from wipe_planner.policy import SCORED_AS_EXECUTED, load_deployed

    assert SCORED_AS_EXECUTED == ("spills",)
    assert load_deployed("spills").selection.pad_half_width == 0.15
    assert load_deployed("crumbs").selection.pad_half_width == 0.0
    both = load_deployed("crumbs", scored_as_executed=("crumbs", "spills"), pad_half_width=0.1)
    assert both.selection.pad_half_width == 0.1 and both.shield_margin is not None
