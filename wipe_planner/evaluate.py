"""Evaluation of the wipe planners against the baselines (paper §VI, Figs. 7 and 8), per scene family.

    python -m wipe_planner.evaluate --rollouts 1000 --out out/eval

For each task and each family of :mod:`wipe_sim.scenes` (those of ``TRAIN_SCENES`` are trained on,
``HELD_OUT_SCENES`` never are) the same ``--rollouts`` scenes (50-2000 particles each) are wiped by
every method: RL, the actor's mean wipe; RLDeployed, the planner as ``load_policy`` and the planner
node give it (shield and model-predictive selection, :mod:`wipe_planner.selection`); RLRules (on
request), the mean behind the shield with the stall and idle-wipe rules; CenterBaseline,
CovarianceBaseline, GreedyBaseline. Written under ``--out``: ``fig7_<task>.png`` (the metric
against the wipe index, mean +- 1 sigma, one panel per family), ``fig8_<task>.png`` (rollouts of
the most deployed-like method on the first held-out family), ``wipes.png``, ``table.md`` (median
wipes, share finished within N = 20, off-table episodes) and ``eval.json`` (all the data).

The rollout loop (:func:`rollout`) is shared with the training's periodic evaluation. A policy
here is ``act_batch(masks (E, 1, 64, 64) uint8) -> wipes (E, 4)``; :func:`batched` turns
per-table methods with ``reset()`` and ``act(mask)`` (the baselines) into one.
"""

from __future__ import annotations

import argparse
import base64
import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from wipe_planner.policy import (  # noqa: E402
    IDLE_DRAWS,
    POLICY_DIR,
    SHIELD_MARGIN,
    code_version,
    load_policy,
    swept_outline,
)
from wipe_planner.selection import SelectionParams  # noqa: E402
from wipe_sim import baselines  # noqa: E402
from wipe_sim.env import (  # noqa: E402
    TASKS,  # noqa: E402
    EnvConfig,
    WipeVectorEnv,
    initial_states,
)
from wipe_sim.scenes import HELD_OUT_SCENES, SCENES, TRAIN_SCENES  # noqa: E402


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


def rollout(
    act_batch: Callable[[np.ndarray], np.ndarray],
    task: str,
    particles: np.ndarray,
    seed: int = 0,
    config: EnvConfig | None = None,
    record: int = 0,
    running_only: bool = False,
) -> Rollouts:
    """One episode from each initial state ``particles`` (E, n, 2; NaN rows: absent particles), all
    tables stepped together.

    The vector env auto-resets finished tables; their rows keep running (the results ignored):
    the policy sees the full batch (its stall rule compares row by row), or with ``running_only``
    (a policy without memory) only the running tables, the others wiping ℓ = 0.
    """
    E, R = len(particles), min(record, len(particles))
    config = replace(config or EnvConfig(task=task), task=task, n_particles=particles.shape[1])
    envs = WipeVectorEnv(task, num_envs=E, seed=seed, config=config)
    obs, info = envs.reset(options={"particles": particles})
    N = envs.config.max_wipes
    metric = np.empty((E, N + 1))
    metric[:, 0] = info["metric"]
    wipes = np.full(E, N + 1)
    off = np.asarray(info["off_table"], bool).copy()
    masks = np.zeros((R, N + 1, *obs.shape[-2:]), np.uint8)
    actions = np.full((R, N, 4), np.nan)
    masks[:, 0] = obs[:R, 0]
    running = np.ones(E, bool)
    for i in range(1, N + 1):
        if running_only:
            a = np.zeros((E, 4))
            a[running] = act_batch(obs[running])
        else:
            a = np.asarray(act_batch(obs), dtype=float)
        actions[running[:R], i - 1] = a[:R][running[:R]]
        obs, _, term, trunc, info = envs.step(a)
        # rows that just ended were reset: their last state is in the final_* entries
        done = term | trunc
        final = {k: np.where(done, info.get(f"final_{k}", info[k]), info[k]) for k in ("metric", "off_table")}
        last_obs = np.where(done[:, None, None, None], info.get("final_obs", obs), obs)
        metric[:, i] = np.where(running, final["metric"], metric[:, i - 1])
        off |= running & final["off_table"]
        masks[:, i] = np.where(running[:R, None, None], last_obs[:R, 0], masks[:, i - 1])
        wipes[running & term] = i
        running &= ~done
        if not running.any():
            metric[:, i + 1 :] = metric[:, i : i + 1]
            masks[:, i + 1 :] = masks[:, i : i + 1]
            break
    return Rollouts(metric, wipes, off, masks, actions)


def score(r: Rollouts, max_wipes: int = 20) -> float:
    """Checkpoint selection (lower is better): mean wipes to termination, where an episode that
    did not terminate or pushed a particle off the table counts as 2 N."""
    failed = (r.wipes > max_wipes) | r.off_table
    return float(np.mean(np.where(failed, 2 * max_wipes, r.wipes)))


RL_METHODS = {
    "RL": (None, False, 0, None),
    "RLRules": (SHIELD_MARGIN, True, IDLE_DRAWS, None),
    "RLDeployed": (SHIELD_MARGIN, False, 0, SelectionParams()),
}
"""the RL rows: (shield margin, stall rule, idle-wipe draws, selection) of :func:`load_policy`: the
actor's mean; shielded with the stall and idle-wipe rules; as deployed, with the selection"""
METHODS = ("RL", "RLDeployed", "CenterBaseline", "CovarianceBaseline", "GreedyBaseline")
ALL_METHODS = (*RL_METHODS, "CenterBaseline", "CovarianceBaseline", "GreedyBaseline")


def method_act_batch(
    method: str, task: str, num: int, policy_dir: str | None, selection: SelectionParams | None = None
):
    """``act_batch`` of a method for ``num`` tables (``selection`` overrides RLDeployed's)."""
    if method in RL_METHODS:
        margin, explore, idle_draws, default = RL_METHODS[method]
        chosen = (selection or default) if method == "RLDeployed" else None
        return load_policy(
            task, policy_dir or POLICY_DIR, margin, explore, idle_draws=idle_draws, selection=chosen
        ).act_batch
    return batched([getattr(baselines, method)() for _ in range(num)])


def summarize(r: Rollouts, max_wipes: int) -> dict:
    """The figures' data of one (task, scenes, method): Fig. 7 curves and the termination counts."""
    done = r.wipes <= max_wipes
    return {
        "metric_mean": r.metric.mean(0).tolist(),
        "metric_std": r.metric.std(0).tolist(),
        "median_wipes": float(np.median(r.wipes)),
        "mean_wipes_terminated": float(r.wipes[done].mean()) if done.any() else None,
        "terminated_fraction": float(done.mean()),
        "off_table_fraction": float(r.off_table.mean()),
        "off_table_episodes": int(r.off_table.sum()),
        "wipes_histogram": np.bincount(r.wipes, minlength=max_wipes + 2).tolist(),
    }


def plot_fig7(task: str, results: dict, path: Path, columns: int = 4) -> None:
    rows = -(-len(results) // columns)
    fig, axes = plt.subplots(
        rows, min(columns, len(results)), figsize=(5 * min(columns, len(results)), 3.8 * rows), squeeze=False
    )
    for ax in axes.flat[len(results) :]:
        ax.set_visible(False)
    for ax, (scene, by_method) in zip(axes.flat, results.items()):
        for method, s in by_method.items():
            mean, std = np.array(s["metric_mean"]), np.array(s["metric_std"])
            i = np.arange(len(mean))
            ax.plot(i, mean, label=f"{method} (median {s['median_wipes']:g} wipes)")
            ax.fill_between(i, mean - std, mean + std, alpha=0.15)
        held = " (held out)" if scene in HELD_OUT_SCENES else ""
        ax.set(
            title=f"{task}, {scene} scenes{held}",
            xlabel="wipe index i",
            ylabel="error e(s) of eq. (2) [m²]" if task == "crumbs" else "dirty pixels",
        )
        if task == "crumbs":
            ax.axhline(0.02, color="k", lw=0.8, ls="--")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_fig8(
    task: str,
    r: Rollouts,
    path: Path,
    method: str = "RL",
    family: str = "mixture",
    table_size=(1.0, 1.0),
    columns: int = 6,
) -> None:
    """Masks before each wipe with the wipe drawn (start dot, arrow to its end, the swept area
    shaded), one row per episode."""
    rows = len(r.masks)
    fig, axes = plt.subplots(rows, columns, figsize=(1.8 * columns, 1.8 * rows), squeeze=False)
    w, h = table_size
    for e in range(rows):
        for i in range(columns):
            ax = axes[e, i]
            ax.imshow(r.masks[e, i], cmap="gray_r", origin="lower", extent=(0, w, 0, h), vmin=0, vmax=255)
            if i < r.actions.shape[1] and np.all(np.isfinite(r.actions[e, i])):
                x, y, theta, length = r.actions[e, i]
                ax.fill(*swept_outline(r.actions[e, i], 0.05, 0.30).T, color="tab:green", alpha=0.2, lw=0)
                ax.plot(x, y, "o", color="tab:green", ms=3)
                ax.arrow(
                    x,
                    y,
                    length * np.cos(theta),
                    length * np.sin(theta),
                    color="tab:green",
                    width=0.008,
                    length_includes_head=True,
                )
            ax.set(xticks=[], yticks=[], xlim=(0, w), ylim=(0, h))
            if e == 0:
                ax.set_title(f"i = {i}", fontsize=8)
    fig.suptitle(f"{method} {task} policy on {family} scenes (Fig. 8)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_wipes(report: dict, path: Path) -> None:
    fig, axes = plt.subplots(1, len(report), figsize=(6 * len(report), 3.5), squeeze=False)
    for ax, (task, by_scene) in zip(axes[0], report.items()):
        labels, data = [], []
        for scene, by_method in by_scene.items():
            for method, s in by_method.items():
                hist = np.array(s["wipes_histogram"])
                labels.append(f"{method.replace('Baseline', '')}\n{scene}")
                data.append(np.repeat(np.arange(len(hist)), hist))
        ax.boxplot(data, showfliers=False)
        ax.set_xticks(range(1, len(labels) + 1), labels, fontsize=7)
        ax.set(title=f"{task}: wipes to termination ({len(hist) - 1} = not done)", ylabel="wipes")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def family_scenes(task: str, family: str, rollouts: int, seed: int, count_range=(50, 2000)) -> np.ndarray:
    """The evaluation's initial states of one family (the same for every method): (E, n, 2)."""
    k = SCENES.index(family)
    config = EnvConfig(task=task, scene=family, count_range=count_range)
    return initial_states(config, np.random.default_rng([seed, k, TASKS.index(task)]), rollouts)


def markdown_table(report: dict, methods) -> str:
    """The README's table: per task and family, each method's median wipes, share finished and
    off-table episodes."""
    lines = ["| task / family | " + " | ".join(methods) + " |", "| --- |" + " --- |" * len(methods)]
    for task, by_family in report.items():
        for family, by_method in by_family.items():
            tag = "held-out" if family in HELD_OUT_SCENES else "train"
            cells = [
                f"{by_method[m]['median_wipes']:g}, {by_method[m]['terminated_fraction']:.1%}, "
                f"{by_method[m]['off_table_episodes']}"
                for m in methods
            ]
            lines.append(f"| {task} / {family} ({tag}) | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def evaluate(
    rollouts: int,
    out: Path,
    seed: int = 0,
    tasks=TASKS,
    methods=METHODS,
    policy_dir: str | None = None,
    record: int = 4,
    families=SCENES,
    selection: SelectionParams | None = None,
    progress: bool = True,
) -> dict:
    """Every task x family x method on the same scenes; writes the figures, eval.json and table.md."""
    out.mkdir(parents=True, exist_ok=True)
    report, fig8 = {}, {}
    fig8_method = next((m for m in reversed(RL_METHODS) if m in methods), "RL")  # the most deployed-like
    fig8_family = next((f for f in families if f in HELD_OUT_SCENES), families[0])
    start = time.time()
    for task in tasks:
        report[task] = {}
        for family in families:
            scenes = family_scenes(task, family, rollouts, seed)
            report[task][family] = {}
            for method in methods:
                keep = record if (method, family) == (fig8_method, fig8_family) else 0
                r = rollout(
                    method_act_batch(method, task, rollouts, policy_dir, selection),
                    task,
                    scenes,
                    seed=seed,
                    record=keep,
                    running_only=method == "RLDeployed",
                )
                report[task][family][method] = summarize(r, r.metric.shape[1] - 1)
                if progress:
                    s = report[task][family][method]
                    print(
                        f"[{time.time() - start:6.0f} s] {task:7s} {family:9s} {method:19s} median wipes "
                        f"{s['median_wipes']:4g}  finished {s['terminated_fraction']:6.1%}  "
                        f"off-table episodes {s['off_table_episodes']}",
                        flush=True,
                    )
                if len(r.masks):
                    fig8[task] = {
                        "method": method,
                        "family": family,
                        "actions": r.actions.tolist(),
                        "metric": r.metric[:record].tolist(),
                        "masks_packbits_base64": [
                            base64.b64encode(np.packbits(m > 0)).decode() for m in r.masks.reshape(-1, 64, 64)
                        ],
                        "masks_shape": list(r.masks.shape),
                    }
                    plot_fig8(task, r, out / f"fig8_{task}.png", method, family)
        plot_fig7(task, report[task], out / f"fig7_{task}.png")
    plot_wipes(report, out / "wipes.png")
    (out / "table.md").write_text(markdown_table(report, methods))
    data = {
        "rollouts": rollouts,
        "seed": seed,
        "command": "python -m wipe_planner.evaluate " + " ".join(sys.argv[1:]),
        "code": code_version(),
        "wall_s": round(time.time() - start, 1),
        "train_families": list(TRAIN_SCENES),
        "held_out_families": list(HELD_OUT_SCENES),
        "fig7_and_wipes": report,
        "fig8": fig8,
    }
    (out / "eval.json").write_text(json.dumps(data, indent=1) + "\n")
    return data


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rollouts", type=int, default=1000, help="episodes per task, family and method")
    parser.add_argument("--out", type=Path, default=Path("out/eval"), help="folder of the PNGs, eval.json, table.md")
    parser.add_argument("--seed", type=int, default=0, help="seed of the scenes and of the SDE noise")
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    parser.add_argument(
        "--families",
        nargs="+",
        default=list(SCENES),
        choices=list(SCENES),
        help=f"scene families (held out of training: {', '.join(HELD_OUT_SCENES)})",
    )
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(ALL_METHODS))
    parser.add_argument("--policy-dir", default=None, help="policies to evaluate as RL (default: the shipped ones)")
    parser.add_argument("--samples", type=int, default=SelectionParams.samples, help="K of the deployed selection")
    parser.add_argument(
        "--rollouts-per-wipe", type=int, default=SelectionParams.rollouts, help="M of the deployed selection"
    )
    parser.add_argument(
        "--lookahead",
        type=int,
        choices=(0, 1),
        default=int(SelectionParams.lookahead),
        help="the deployed selection looks two wipes ahead (1) or one (0)",
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    selection = SelectionParams(samples=args.samples, rollouts=args.rollouts_per_wipe, lookahead=bool(args.lookahead))
    data = evaluate(
        args.rollouts,
        args.out,
        args.seed,
        args.tasks,
        args.methods,
        args.policy_dir,
        families=args.families,
        selection=selection,
    )
    print(markdown_table(data["fig7_and_wipes"], args.methods))
    print(f"{data['wall_s']:.0f} s; figures, eval.json and table.md in {args.out}")


if __name__ == "__main__":
    main()
