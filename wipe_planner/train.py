"""Train a SAC wipe policy (paper §IV-D, §VI) on the batched wiping environment.

    python -m wipe_planner.train --task crumbs --seed 1 --export-dir wipe_planner/policies

Every field of :class:`Config` is a command-line flag (``--total-updates 20000``). A run writes
under ``runs/<task>_seed<seed>/``: ``progress.csv`` (one row per log interval), ``latest.*`` and
``best.*`` policies (checkpoints: a run stopped early still leaves a policy), and ``config.json``.
The best checkpoint (lowest :func:`wipe_planner.evaluate.score` on validation scenes of the
training mix, drawn from another seed) is exported to ``--export-dir`` as ``<task>.safetensors`` + ``<task>.json``.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import inspect
import json
import shutil
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from wipe_planner.evaluate import rollout, score
from wipe_planner.policy import code_version, save_policy
from wipe_planner.sac import SAC, ReplayBuffer, SACConfig, symmetry_augment
from wipe_sim import baselines
from wipe_sim.env import EnvConfig, WipeVectorEnv, initial_states


@dataclass
class Config(SACConfig):
    task: str = "crumbs"
    """crumbs | spills"""
    seed: int = 1
    """seed of torch, the replay buffer, the environments and the evaluation scenes"""
    total_updates: int = 20_000
    """gradient updates of the run (batch_size transitions each)"""
    num_envs: int = 256
    """tables stepped together: one vector step adds num_envs transitions"""
    scene: str = "train"
    """initial states: a family or mix of wipe_sim.scenes (train: the training families; held-out ones never)"""
    count_min: int = 50
    """fewest particles of a training scene"""
    count_max: int = 2000
    """most particles of a training scene"""
    updates_per_step: int = 1
    """gradient updates after each vector step"""
    learning_starts: int = 4096
    """transitions collected before the first update (uniformly random wipes, or the guide's)"""
    guide: str = "GreedyBaseline"
    """wipe_sim.baselines policy that drives the first guide_fraction of the tables ('' = none)"""
    guide_fraction: float = 0.25
    """share of the tables that always follow the guide, its wipes perturbed by guide_noise"""
    guide_noise: float = 0.05
    """std of the Gaussian noise on the guide's wipes, as a fraction of each action range"""
    batch_size: int = 128
    """transitions per gradient update (paper: 256; 128 halves the cost of an update on a CPU)"""
    augment: bool = True
    """map each sampled transition by a random symmetry of the table (sac.symmetry_augment)"""
    buffer_size: int = 1_000_000
    """replay capacity (transitions; masks are stored as bits)"""
    eval_every: int = 1000
    """updates between evaluations of the deterministic policy (and checkpoints)"""
    eval_episodes: int = 100
    """validation scenes (of --scene, another seed) per evaluation"""
    log_every: int = 100
    """updates between rows of progress.csv"""
    max_minutes: float = 0.0
    """stop after this many wall-clock minutes (0: no limit); the run is then not reproducible"""
    torch_threads: int = 1
    """torch CPU threads"""
    device: str = "cpu"
    """torch device of the networks (cpu | cuda)"""
    run_dir: str = "runs"
    """where runs/<task>_seed<seed>/ goes"""
    export_dir: str = ""
    """copy the best checkpoint here as <task>.safetensors / .json ('' = do not export)"""


def parse_args(argv: list[str] | None = None) -> Config:
    """The command line generated from :class:`Config`: one ``--field-name`` per field."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    types = {"int": int, "float": float, "str": str, "bool": lambda s: s.lower() in ("1", "true", "yes")}
    docs = field_docs(Config)
    for f in dataclasses.fields(Config):
        parser.add_argument(
            "--" + f.name.replace("_", "-"),
            type=types[f.type],
            default=f.default,
            help=f"{docs.get(f.name, '')} (default: {f.default})",
        )
    return Config(**vars(parser.parse_args(argv)))


def field_docs(cls) -> dict[str, str]:
    """The one-line docstring under each dataclass field (CleanRL style), for ``--help``."""
    docs = {}
    for klass in reversed(cls.__mro__):
        try:
            lines = inspect.getsource(klass).splitlines()
        except (OSError, TypeError):
            continue
        for line, nxt in zip(lines, lines[1:]):
            name = line.strip().split(":")[0]
            if name in klass.__dict__.get("__dataclass_fields__", {}) and nxt.strip().startswith('"""'):
                docs[name] = nxt.strip().strip('"')
    return docs


def policy_meta(cfg: Config, agent: SAC, extra: dict) -> dict:
    """The sidecar JSON of a checkpoint: what rebuilds the networks, the config and command."""
    arch = {k: getattr(cfg, k) for k in ("latent_dim", "encoder_channels", "hidden_dim", "theta_margin")}
    return {
        "task": cfg.task,
        "low": agent.low.tolist(),
        "high": agent.high.tolist(),
        **arch,
        "config": asdict(cfg),
        "command": command_line(cfg),
        **extra,
    }


def command_line(cfg: Config) -> str:
    """The training command that reproduces ``cfg`` (the fields that differ from the defaults)."""
    flags = [
        f"--{f.name.replace('_', '-')} {getattr(cfg, f.name)}"
        for f in dataclasses.fields(cfg)
        if getattr(cfg, f.name) != f.default
    ]
    return " ".join(["python -m wipe_planner.train", *flags])


LOG_COLUMNS = (
    "update",
    "env_steps",
    "wall_s",
    "updates_per_s",
    "episodes",
    "return",
    "wipes",
    "qf_loss",
    "actor_loss",
    "alpha",
    "entropy",
    "q_mean",
    "eval_score",
    "eval_median_wipes",
    "eval_off_table",
)


class Collector:
    """One environment step of every table into the replay buffer: uniform random wipes until
    ``learning_starts``, then SAC's; the first ``guide_fraction`` of the tables follow the guide
    heuristic with noise (off-policy data that shows SAC the good wipes its own exploration finds
    only after far more updates than a CPU affords). Keeps the finished episodes' returns and wipes."""

    def __init__(self, cfg: Config, envs: WipeVectorEnv, agent: SAC, rb: ReplayBuffer, rng: np.random.Generator):
        self.cfg, self.envs, self.agent, self.rb, self.rng = cfg, envs, agent, rb, rng
        self.low, self.high = envs.single_action_space.low, envs.single_action_space.high
        n_guided = round(cfg.guide_fraction * cfg.num_envs) if cfg.guide else 0
        self.guides = [getattr(baselines, cfg.guide)(envs.config.sde) for _ in range(n_guided)]
        self.returns, self.wipes, self.env_steps = [], [], 0
        self._return = np.zeros(cfg.num_envs)
        self.obs, _ = envs.reset(seed=cfg.seed)

    def step(self) -> None:
        cfg, low, high = self.cfg, self.low, self.high
        if self.env_steps < cfg.learning_starts:
            actions = self.rng.uniform(low, high, size=(cfg.num_envs, len(low))).astype(np.float32)
        else:
            actions = self.agent.act(self.obs)
        if self.guides:
            guided = np.array([g.act(o[0]) for g, o in zip(self.guides, self.obs)])
            guided += self.rng.normal(0.0, cfg.guide_noise, guided.shape) * (high - low)
            actions[: len(self.guides)] = np.clip(guided, low, high)
        next_obs, rewards, term, trunc, infos = self.envs.step(actions)
        done = term | trunc
        real_next = np.where(done[:, None, None, None], infos["final_obs"], next_obs) if done.any() else next_obs
        # a truncated episode (N wipes) bootstraps, a terminated one does not
        self.rb.add(self.obs, actions, rewards, real_next, term.astype(np.float32))
        self._return += rewards
        for i in np.nonzero(done)[0]:
            if i < len(self.guides):
                self.guides[i].reset()
            self.returns.append(self._return[i])
            self.wipes.append(infos["final_wipes"][i])
            self._return[i] = 0.0
        self.obs = next_obs
        self.env_steps += cfg.num_envs


def evaluate_agent(agent: SAC, task: str, scenes, seed: int) -> dict:
    """A checkpoint's score: of the mean policy on the validation scenes."""
    r = rollout(lambda m: agent.act(m, deterministic=True), task, scenes, seed=seed)
    for module in (agent.encoder, agent.actor, agent.qf1, agent.qf2):
        module.train()
    return {
        "eval_score": score(r),
        "eval_median_wipes": float(np.median(r.wipes)),
        "eval_off_table": float(np.mean(r.off_table)),
    }


def train(cfg: Config) -> dict:
    """Run SAC; returns a summary (best score, updates, wall time)."""
    torch.set_num_threads(cfg.torch_threads)
    torch.manual_seed(cfg.seed)
    run = Path(cfg.run_dir) / f"{cfg.task}_seed{cfg.seed}"
    run.mkdir(parents=True, exist_ok=True)
    (run / "config.json").write_text(json.dumps(asdict(cfg), indent=2) + "\n")
    version = code_version()

    env_config = EnvConfig(task=cfg.task, scene=cfg.scene, count_range=(cfg.count_min, cfg.count_max))
    envs = WipeVectorEnv(cfg.task, num_envs=cfg.num_envs, seed=cfg.seed, config=env_config)
    agent = SAC(cfg, envs.single_action_space.low, envs.single_action_space.high).to(cfg.device)
    rb = ReplayBuffer(cfg.buffer_size, seed=cfg.seed)
    eval_scenes = initial_states(envs.config, np.random.default_rng(10_000 + cfg.seed), cfg.eval_episodes)
    rng = np.random.default_rng(cfg.seed)
    table_size = (envs.config.sde.table_w, envs.config.sde.table_h)
    collector = Collector(cfg, envs, agent, rb, rng)

    log_file = open(run / "progress.csv", "w", newline="")
    log = csv.writer(log_file)
    log.writerow(LOG_COLUMNS)
    best = {"score": float("inf"), "update": 0}
    start, update, losses, last_eval = time.time(), 0, {}, {}
    bar = tqdm(total=cfg.total_updates, desc=f"SAC {cfg.task}", unit="upd", dynamic_ncols=True)
    while update < cfg.total_updates:
        collector.step()
        if collector.env_steps < cfg.learning_starts:
            continue
        for _ in range(cfg.updates_per_step):  # sample, critic loss, actor loss, entropy, target: SAC.update
            obs_b, actions_b, rewards_b, next_obs_b, dones_b = rb.sample(cfg.batch_size)
            if cfg.augment:
                obs_b, actions_b, next_obs_b = symmetry_augment(obs_b, actions_b, next_obs_b, table_size, rng)
            losses = agent.update(*[t.to(cfg.device) for t in (obs_b, actions_b, rewards_b, next_obs_b, dones_b)])
            update += 1
            bar.update(1)
            if update % cfg.eval_every == 0 or update == cfg.total_updates:
                last_eval = evaluate_agent(agent, cfg.task, eval_scenes, cfg.seed)
                progress = {"update": update, "env_steps": collector.env_steps, "code": version, **last_eval}
                meta = policy_meta(cfg, agent, progress)
                save_policy(run / "latest", agent.encoder, agent.actor, meta)
                if last_eval["eval_score"] < best["score"]:
                    best = {"score": last_eval["eval_score"], "update": update}
                    save_policy(run / "best", agent.encoder, agent.actor, meta)
            if update % cfg.log_every == 0:
                log.writerow(_log_row(update, collector, time.time() - start, bar, losses, last_eval))
                log_file.flush()
                returns = collector.returns
                bar.set_postfix(
                    ret=f"{np.mean(returns[-100:]):.2f}" if returns else "-",
                    steps_s=f"{collector.env_steps / (time.time() - start):.0f}",
                    best=f"{best['score']:.2f}",
                )
            if update >= cfg.total_updates:
                break
        if cfg.max_minutes and time.time() - start > 60 * cfg.max_minutes:
            tqdm.write(f"stopping at update {update}: max_minutes={cfg.max_minutes} reached")
            break
    bar.close()
    log_file.close()
    summary = {
        "best_score": best["score"],
        "best_update": best["update"],
        "updates": update,
        "env_steps": collector.env_steps,
        "wall_s": round(time.time() - start, 1),
    }
    (run / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    if cfg.export_dir and best["update"]:
        for suffix in (".safetensors", ".json"):
            Path(cfg.export_dir).mkdir(parents=True, exist_ok=True)
            shutil.copy(run / f"best{suffix}", Path(cfg.export_dir) / f"{cfg.task}{suffix}")
    return summary


def _log_row(update: int, collector: Collector, elapsed: float, bar, losses: dict, last_eval: dict) -> list:
    """One row of progress.csv, in LOG_COLUMNS order."""
    returns, wipes = collector.returns, collector.wipes
    return [
        update,
        collector.env_steps,
        round(elapsed, 1),
        round(bar.format_dict["rate"] or 0.0, 2),
        len(returns),
        np.mean(returns[-100:]) if returns else "",
        np.mean(wipes[-100:]) if wipes else "",
        *(round(losses[k], 5) for k in ("qf_loss", "actor_loss", "alpha", "entropy", "q_mean")),
        *(last_eval.get(k, "") for k in ("eval_score", "eval_median_wipes", "eval_off_table")),
    ]


def main(argv: list[str] | None = None) -> None:
    print(json.dumps(train(parse_args(argv))))


if __name__ == "__main__":
    main()
