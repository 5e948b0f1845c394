"""Whether the table was cleaned, from the simulator's ground truth (/sim/truth_summary, JSON; see
``wipe_sim.node``): for evaluation only, never an input of the loop.

Clean (the targets of the demo): spills, true dirty cells at most ``SPILLS_LEFT`` of the start;
crumbs, at least ``CRUMBS_IN_BIN`` of the crumbs in the bin.
"""

from __future__ import annotations

import json

SPILLS_LEFT = 0.01
CRUMBS_IN_BIN = 0.95


class Truth:
    """The latest /sim/truth_summary, as a dict (None before the first)."""

    def __init__(self, node):
        from std_msgs.msg import String

        self.latest: dict | None = None
        node.create_subscription(String, "/sim/truth_summary", self._on, 1)

    def _on(self, msg) -> None:
        self.latest = json.loads(msg.data)


def cleaned(task: str, before: dict, after: dict) -> bool:
    if task == "spills":
        return after["dirty_cells"] <= SPILLS_LEFT * before["dirty_cells"]
    d = after["dirt"]
    return d["in_bin"] >= CRUMBS_IN_BIN * d["start"]


def dirt_text(task: str, before: dict, after: dict) -> str:
    """The true dirt before and after, in the words of the targets."""
    if task == "spills":
        b, a = before["dirty_cells"], after["dirty_cells"]
        return f"true dirty cells {b} -> {a} ({1.0 - a / b if b else float('nan'):.0%} removed)"
    d = after["dirt"]
    return f"crumbs in the bin {d['in_bin']}/{d['start']}, within 15 cm of the centre {d['near_centre']}"


def contacts_text(after: dict) -> str:
    """Robot links other than the pad that touched the table, a chair, the bin or a box: onsets, seconds, peak."""
    return (
        ", ".join(
            f"{k} {c['onsets']}x {c['seconds']:.2f} s {c['peak_force']:.0f} N" for k, c in after["contacts"].items()
        )
        or "none"
    )


def force_text(after: dict) -> str:
    """The pad's largest normal force (PyBullet contacts, every physics step), on the table alone,
    its steps above the limit and where their onsets fell (the pad's touchdown or later)."""
    over = after.get("over_limit") or {}
    text = (
        f"largest pad normal force {after['peak_pad_force']:.1f} N "
        f"({after.get('peak_pad_table_force', after['peak_pad_force']):.1f} N on the table alone)"
    )
    if not over.get("steps"):
        return text + f", never above {after.get('force_limit', 25.0):.0f} N"
    return (
        text + f", above {after['force_limit']:.0f} N in {over['steps']} physics steps ({over['onsets']} times, "
        f"the longest {1000 * over['longest_s']:.0f} ms{onsets_text(after.get('over_limit_onsets'))})"
    )


TOUCHDOWN = 0.05  # s after the pad met the table that count as its touchdown


def onsets_text(onsets: list[dict] | None, touchdown: float = TOUCHDOWN) -> str:
    """Of the onsets above the limit: how many fell within ``touchdown`` s of the pad meeting the
    table, with the fastest descent the step before; how many while pressing longer; how many off it."""
    if not onsets:
        return ""
    landing, pressed, off = [], 0, 0
    for o in onsets:
        if o["on_table_s"] is None:
            off += 1
        elif o["on_table_s"] <= touchdown:
            landing.append(o)
        else:
            pressed += 1
    text = f"; {len(landing)} at a touchdown"
    if landing:
        text += f" (descending at up to {100 * max(-o['vz'] for o in landing):.1f} cm/s)"
    return text + f", {pressed} while pressed" + (f", {off} off the table" if off else "")


def verdict(task: str, before: dict, after: dict) -> str:
    """One line: cleaned or not, the true dirt, the largest pad force and the unwanted contacts."""
    word = "table cleaned" if cleaned(task, before, after) else "table NOT cleaned"
    return (
        f"{word}: {dirt_text(task, before, after)}; {force_text(after)}; "
        f"other links touching the table, a chair or the bin: {contacts_text(after)}"
    )
