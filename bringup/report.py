"""The demo's report: per task a metrics JSON, the perceived and true masks after each wipe with
the planned wipes drawn on them, the dirt-vs-wipe plot and the last camera frame; an index in
out/report.md."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

WIPER_LENGTH = 0.30  # m, the pad's long side (DESIGN.md)


def _draw_wipe(ax, wipe, table_size, color="tab:orange") -> None:
    """A wipe (x, y, theta, length) in table metres drawn on a mask shown in pixel units."""
    x, y, theta, length = wipe
    sx, sy = 64 / table_size[0], 64 / table_size[1]
    d = np.array([np.cos(theta), np.sin(theta)])
    ax.annotate(
        "",
        xy=((x + length * d[0]) * sx, (y + length * d[1]) * sy),
        xytext=(x * sx, y * sy),
        arrowprops={"arrowstyle": "->", "color": color, "lw": 1.5},
    )
    n = np.array([-d[1], d[0]]) * WIPER_LENGTH / 2
    ax.plot([(x - n[0]) * sx, (x + n[0]) * sx], [(y - n[1]) * sy, (y + n[1]) * sy], color=color, lw=2)


def write_task(folder: Path, metrics: dict, snapshots, camera, table_size=(1.0, 1.0), reach=None) -> None:
    """The task's figures and metrics.json under ``folder``; ``reach`` (64, 64; > 0: the pad can wipe
    there, /planner/reach_mask) outlines the dirt out of reach on the perceived masks (None: not drawn)."""
    folder.mkdir(parents=True, exist_ok=True)
    metrics["execution_summary"] = [execution_summary(run) for run in metrics.get("executions", [])]
    if snapshots and metrics.get("executed_wipes"):
        metrics["model_check"] = write_model_check(folder / "prediction.png", metrics, snapshots, table_size)
    (folder / "metrics.json").write_text(json.dumps(metrics, indent=2))
    wipes = metrics.get("wipes", [])
    if snapshots:
        n = len(snapshots)
        fig, axes = plt.subplots(2, n, figsize=(2.2 * n, 4.6), squeeze=False)
        for i, (label, perceived, truth) in enumerate(snapshots):
            for row, (img, name) in enumerate(((perceived, "perceived"), (truth, "true"))):
                ax = axes[row, i]
                if img is not None:
                    ax.imshow(img, cmap="gray_r", vmin=0, vmax=255, origin="lower")
                if row == 0 and reach is not None and not np.all(reach):
                    ax.contour(np.asarray(reach) > 0, levels=[0.5], colors="tab:red", linewidths=0.8, origin="lower")
                if row == 0 and i < len(wipes):  # the wipe planned from this observation
                    _draw_wipe(ax, wipes[i], table_size)
                ax.set_title(f"{label}\n{name}" if row == 0 else name, fontsize=8)
                ax.set_xticks([])
                ax.set_yticks([])
        out_of_reach = ", the pad's reach in red" if reach is not None and not np.all(reach) else ""
        fig.suptitle(
            f"{metrics['task']}: masks in the table frame (x right, y up), planned wipe in orange{out_of_reach}"
        )
        fig.tight_layout()
        fig.savefig(folder / "masks.png", dpi=110)
        plt.close(fig)
    history = metrics.get("history", [])
    if history:
        fig, ax = plt.subplots(figsize=(5, 3.2))
        idx = [h["wipe"] for h in history]
        ax.plot(idx, [h["perceived_dirty_px"] for h in history], "o-", label="perceived")
        if all(h["true_dirty_px"] is not None for h in history):
            ax.plot(idx, [h["true_dirty_px"] for h in history], "s--", label="true")
        ax.set_xlabel("wipe index i")
        ax.set_ylabel("dirty pixels (of 4096)")
        ax.set_title(metrics["task"])
        ax.legend(loc="upper left")
        if any(h.get("iou") is not None for h in history):  # perceived against true, per observation
            iou = ax.twinx()
            iou.plot(idx, [h.get("iou") for h in history], "^:", color="tab:green")
            iou.set_ylim(0.0, 1.05)
            iou.set_ylabel("perceived-vs-true IoU", color="tab:green")
        fig.tight_layout()
        fig.savefig(folder / "dirt_vs_wipe.png", dpi=110)
        plt.close(fig)
    if camera is not None:
        plt.imsave(folder / "camera.png", camera)
    executions = metrics.get("executions", [])
    if executions:
        plot_executions(executions, folder / "execution.png", metrics["task"])


def write_model_check(path: Path, metrics: dict, snapshots, table_size=(1.0, 1.0)) -> dict:
    """The model against the world (paper Fig. 10, per wipe): ``wipe_sim.model_check`` on the goal's
    perceived and true masks and its executed wipes (``metrics["executed_wipes"]``: observation
    index before, x, y, theta, length, as the executive sent them; moved onto the table as
    wipe_trajopt executes them). Draws, per wipe, the mask before with the wipe, eq. (1)'s
    prediction with (alpha, lambda) identified (by likelihood) from the wipes before, and the perceived and true
    masks after; returns the errors (JSON-able)."""
    from wipe_sim import model_check as mc
    from wipe_trajopt.reference import onto_table

    perceived = [np.zeros((64, 64), np.uint8) if p is None else p for _, p, _ in snapshots]
    truths = [t for _, _, t in snapshots]
    half_width = WIPER_LENGTH / 2
    executed = [
        (int(row[0]), onto_table(row[1:], table_size, half_width))
        for row in metrics["executed_wipes"]
        if int(row[0]) + 1 < len(snapshots)  # a wipe after the last observation has no outcome
    ]
    # identified by likelihood, not the benchmark's EMD criterion (one LP per grid point and wipe)
    check = mc.CheckParams(criterion="likelihood")
    steps, results, summary = mc.check_goal(metrics["task"], perceived, executed, truths, table_size, check)
    if not results:
        return summary
    n = len(results)
    fig, axes = plt.subplots(n, 4, figsize=(8.4, 2.3 * n), squeeze=False)
    for row, (step, r) in enumerate(zip(steps, results)):
        ident, naive = r.errors["sde_identified"], r.errors["nothing_moves"]
        panels = [
            (step.before, f"wipe {r.index}: before", None),
            (r.predictions["sde_identified"], "predicted", ident),
            (step.after, "perceived after", None),
            (step.truth, "true after", None),
        ]
        for col, (img, title, err) in enumerate(panels):
            ax = axes[row, col]
            if img is not None:
                shown = img / 255.0 if np.asarray(img).dtype == np.uint8 else img
                ax.imshow(shown, cmap="gray_r", vmin=0, vmax=1, origin="lower")
            if col < 2:
                _draw_wipe(ax, r.wipe, table_size)
            if err is not None:
                title += (
                    f"\nalpha {r.identified['alpha']:g}, lambda {r.identified['lam']:g}\n"
                    f"EMD {err['work_perceived']:.2f} px m (nothing moves: {naive['work_perceived']:.2f})"
                )
            ax.set_title(title, fontsize=7)
            ax.set_xticks([])
            ax.set_yticks([])
    fig.suptitle(
        f"{metrics['task']}: eq. (1)'s prediction (alpha, lambda identified from the wipes before) against the world",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return summary


def execution_summary(run: dict) -> dict:
    """Peak force, RMS force error while the full setpoint is commanded, largest tracking error."""
    f, f_ref, err = (np.asarray(run[k], float) for k in ("force", "force_setpoint", "tracking_error"))
    pressing = np.asarray(run["in_contact"], bool) & (f_ref >= f_ref.max() - 1e-9) & (f_ref > 0)
    return {
        "duration_s": float(run["t"][-1]),
        "max_force_n": float(f.max()),
        "rms_force_error_n": float(np.sqrt(np.mean((f - f_ref)[pressing] ** 2))) if pressing.any() else None,
        "max_tracking_error_m": float(err.max()),
    }


def plot_executions(executions: list[dict], path: Path, task: str) -> None:
    """One row per executed trajectory: normal force against its setpoint, and the tool's tracking
    error, from the controller's action feedback."""
    fig, axes = plt.subplots(len(executions), 2, figsize=(9, 2.1 * len(executions)), squeeze=False)
    for i, run in enumerate(executions):
        t = np.asarray(run["t"])
        contact = np.asarray(run["in_contact"], bool)
        ax = axes[i, 0]
        ax.plot(t, run["force"], lw=1, label="measured")
        ax.plot(t, run["force_setpoint"], "--", lw=1, label="setpoint")
        if contact.any():
            ax.axvspan(t[contact][0], t[contact][-1], color="tab:green", alpha=0.1, label="contact phase")
        ax.set_ylabel("normal force (N)")
        ax.set_title(f"execution {i + 1}", fontsize=8)
        axes[i, 1].plot(t, 100 * np.asarray(run["tracking_error"]), lw=1, color="tab:red")
        axes[i, 1].set_ylabel("tool error (cm)")
    axes[0, 0].legend(fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("trajectory time (s)")
    fig.suptitle(f"{task}: the controller's feedback per wipe (20 Hz)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def write_index(out: Path, summary: dict) -> None:
    lines = [
        "# Demo report",
        "",
        "| task | success | wipes | final metric | perceived dirty px | true dirty px | wall s |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for task, m in summary.items():
        lines.append(
            f"| {task} | {m['success']} | {m['wipes_used']} | {m['final_metric']:.3f} | "
            f"{m['final_perceived_dirty_px']} | {m.get('final_true_dirty_px', 'n/a')} | {m['wall_time_s']} |"
        )
    lines.append("")
    for task, m in summary.items():
        truth = m.get("truth", {}).get("verdict", "no ground truth received")
        iou = (
            f"Perceived against true dirt, IoU per observation: median {m['iou_median']:.2f}, worst "
            f"{m['iou_worst']:.2f}"
            if "iou_median" in m
            else "No true mask received: no IoU"
        )
        lines += [
            f"## {task}",
            "",
            m["message"],
            "",
            f"Ground truth: {truth}",
            "",
            iou,
            "",
            f"![masks]({task}/masks.png)",
            "",
            f"![dirt vs wipe]({task}/dirt_vs_wipe.png)",
            "",
            f"![camera]({task}/camera.png)",
            "",
        ]
        lines += model_check_lines(task, m.get("model_check"))
        if m.get("executions"):
            lines += [
                "| execution | s | peak force N | RMS force error N | max tool error cm |",
                "| --- | --- | --- | --- | --- |",
            ]
            for i, e in enumerate(m["execution_summary"]):
                rms = "n/a" if e["rms_force_error_n"] is None else f"{e['rms_force_error_n']:.2f}"
                lines.append(
                    f"| {i + 1} | {e['duration_s']:.1f} | {e['max_force_n']:.1f} | {rms} | "
                    f"{100 * e['max_tracking_error_m']:.1f} |"
                )
            lines += ["", f"![execution]({task}/execution.png)", ""]
    (out / "report.md").write_text("\n".join(lines))


def model_check_lines(task: str, check: dict | None) -> list[str]:
    """The report's model-check section of one task: mean EMD (cm) and IoU of each predictor against
    the perceived and the true masks, and the per-wipe figure."""
    if not check or not check.get("per_wipe"):
        return []
    key = next(k for k in check if k.startswith("mean_from_wipe_"))
    lines = [
        f"Model check (eq. (1) against the world, per wipe: `{task}/prediction.png`): mean over all "
        f"{check['mean_all']['nothing_moves']['n']} wipes (over wipes >= {key.rsplit('_', 1)[1]}: "
        f"{check[key]['nothing_moves']['n']})",
        "",
        "| predictor | EMD perceived cm/px | EMD perceived px m | EMD true cm/px | EMD true px m "
        "| IoU perceived | IoU true |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]

    def cell(name, measure, scale, fmt):
        values = [check[k][name].get(measure, float("nan")) * scale for k in ("mean_all", key)]
        text = format(values[0], fmt)
        return text if check[key][name]["n"] == 0 else f"{text} ({format(values[1], fmt)})"

    for name in check["mean_all"]:
        lines.append(
            f"| {name} | {cell(name, 'emd_perceived', 100, '.1f')} | {cell(name, 'work_perceived', 1, '.2f')} | "
            f"{cell(name, 'emd_true', 100, '.1f')} | {cell(name, 'work_true', 1, '.2f')} | "
            f"{cell(name, 'iou_perceived', 1, '.2f')} | {cell(name, 'iou_true', 1, '.2f')} |"
        )
    return lines + ["", f"![prediction]({task}/prediction.png)", ""]
