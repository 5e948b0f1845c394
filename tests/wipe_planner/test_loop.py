"""The executive's wipe loop (wipe_planner.loop) against fake stages: no ROS, each rule of the
module docstring on its own."""

from __future__ import annotations

import re

import numpy as np
import pytest

from wipe_planner import mission
from wipe_planner.loop import (
    INPUT_LIMITS,
    Cancelled,
    NoWipe,
    Refused,
    Rules,
    Stages,
    Stopped,
    Wipe,
    WipeLoop,
    changed_px,
    same_wipe,
    stale_inputs,
)

FALLBACK = Wipe(0.7, 0.8, np.pi / 2, 0.1)


class FakeTable:
    """A mask of spill blobs; the fake policy aims a 0.2 m wipe at the first dirty pixel, the fake
    optimizer refuses wipes longer than ``reach``, and an executed wipe erases what it covers."""

    def __init__(self, blobs: int = 3, reach: float = 0.25):
        self.mask = np.zeros((64, 64), np.uint8)
        for k in range(blobs):
            self.mask[10 + 15 * k : 14 + 15 * k, 20:30] = 255
        self.reach = reach
        self.observed, self.proposed, self.sent, self.executed, self.avoided = 0, [], [], [], []
        self.stages_seen: list[str] = []
        self.erases = True  # executed wipes clean what they cover
        self.stop_next = 0  # the controller stops this many of the next executions
        self.refusal = "infeasible: out of reach"

    def observe(self):
        self.observed += 1
        return self.mask.copy()

    def plan(self, mask, task, avoid=()):
        rows, cols = np.nonzero(mask)
        wipe = Wipe(cols.min() / 64, rows.min() / 64, 0.0, 0.2)
        self.proposed.append(wipe)
        self.avoided.append(list(avoid))
        return wipe

    def fallback(self, mask, task):
        return FALLBACK

    def optimize(self, wipe):
        self.sent.append(wipe)
        if wipe.length > self.reach:
            raise Refused(self.refusal)
        return wipe

    def execute(self, plan):
        if self.stop_next > 0:
            self.stop_next -= 1
            raise Stopped("normal force 31.0 N exceeds the limit of 25.0 N")
        self.executed.append(plan)
        if self.erases:
            r, c = int(round(plan.y * 64)), int(round(plan.x * 64))
            self.mask[max(r - 1, 0) : r + 6, max(c - 1, 0) : c + 12] = 0

    def stages(self, **changes) -> Stages:
        kw = dict(
            observe=self.observe,
            plan=self.plan,
            optimize=self.optimize,
            execute=self.execute,
            fallback=self.fallback,
            progress=lambda stage, *_: self.stages_seen.append(stage),
        )
        return Stages(**{**kw, **changes})


def run(table: FakeTable, **rules):
    return WipeLoop(Rules(**{"task": "spills", **rules}), table.stages()).run()


def test_wipes_until_clean_observing_before_every_decision():
    table = FakeTable(blobs=3)
    out = run(table)
    assert out.success and out.message == "spills: clean after 3 wipes"
    assert out.wipes_used == out.finished == len(table.executed) == 3
    assert table.observed == 4 and not out.mask.any()
    assert table.stages_seen[:5] == ["observe", "plan", "optimize", "execute", "observe"]
    assert table.stages_seen.count("observe") == 4


def test_a_refused_wipe_is_retried_shortened_in_order_its_end_kept_first():
    table = FakeTable(blobs=1, reach=0.1)
    run(table, shorten_on_failure=(0.6, 0.35))
    full, *parts = table.sent[:4]
    assert [w.length for w in table.sent[:4]] == pytest.approx([0.2, 0.12, 0.12, 0.07])
    assert all(w.theta == full.theta for w in parts)
    np.testing.assert_allclose(parts[0].ends()[1], full.ends()[1])  # the last 60 %: same end
    np.testing.assert_allclose(parts[1].ends()[0], full.ends()[0])  # the first 60 %: same start
    np.testing.assert_allclose(parts[2].ends()[1], full.ends()[1])
    assert table.executed[0] == parts[2]


@pytest.mark.parametrize("unreachable", ["start", "end"])
def test_a_wipe_whose_one_end_is_out_of_reach_runs_the_part_that_is_not(unreachable):
    """The optimizer mostly misses a wipe's start at the reach's edge: shortening from the start
    alone would send the same miss three times."""
    table = FakeTable(blobs=1, reach=1.0)
    wipe = Wipe(0.3, 0.15, 0.0, 0.3)
    bad = wipe.ends()[0 if unreachable == "start" else 1]
    table.plan = lambda mask, task, avoid=(): wipe

    def optimize(w):
        table.sent.append(w)
        if np.any(np.linalg.norm(w.ends() - bad, axis=1) < 0.05):
            raise Refused("tool misses the wipe by 0.090 m")
        return w

    WipeLoop(Rules(task="spills", max_wipes=1, shorten_on_failure=(0.6, 0.35)), table.stages(optimize=optimize)).run()
    executed = table.executed[0]
    assert executed.length == pytest.approx(0.18)
    np.testing.assert_allclose(
        executed.ends()[1 if unreachable == "start" else 0], wipe.ends()[1 if unreachable == "start" else 0]
    )
    assert len(table.sent) == (2 if unreachable == "start" else 3)


def test_a_wipe_refused_at_every_length_falls_back_to_the_heuristic():
    table = FakeTable(blobs=1, reach=0.15)
    table.plan = lambda mask, task, avoid=(): Wipe(0.3, 0.2, 0.0, 0.5)  # too long even at 35 %
    out = run(table, max_wipes=1)
    assert table.executed == [FALLBACK] and out.refused == 0
    assert [w.length for w in table.sent] == pytest.approx([0.5, 0.3, 0.3, 0.175, 0.175, 0.1])


def test_without_the_fallback_a_refused_wipe_is_a_failure_and_nothing_moves():
    table = FakeTable(blobs=1, reach=0.15)
    table.plan = lambda mask, task, avoid=(): Wipe(0.3, 0.2, 0.0, 0.5)  # a planner with nothing else to offer
    out = run(table, fallback_heuristic=False, max_failed_wipes=2)
    assert table.executed == [] and out.wipes_used == 0
    assert out.status == "aborted" and "2 wipes failed in a row" in out.message
    # refused at 5 lengths and ends once; then proposed again, it is not sent again: a repeat of a refused wipe
    assert len(table.sent) == 5 and out.refused == 1 and out.skipped == 1
    assert "repeats a refused wipe" in out.message


def test_a_refused_wipe_is_followed_by_the_planners_next_and_avoided_for_the_goal():
    table = FakeTable(blobs=3)
    proposals = iter([Wipe(0.1, 0.1, 0.0, 0.2), Wipe(0.5, 0.1, 0.0, 0.2)])

    def plan(mask, task, avoid=()):
        table.avoided.append(list(avoid))
        return next(proposals, None) or FakeTable.plan(table, mask, task, avoid)

    def optimize(wipe):  # the first two proposals are refused at every length
        table.sent.append(wipe)
        if wipe.y == 0.1:
            raise Refused("tool misses the wipe by 0.050 m")
        return wipe

    out = WipeLoop(
        Rules(task="spills", fallback_heuristic=False, replans=1), table.stages(plan=plan, optimize=optimize)
    ).run()
    refused = [Wipe(0.1, 0.1, 0.0, 0.2), Wipe(0.5, 0.1, 0.0, 0.2)]
    assert table.avoided[0] == [] and table.avoided[1] == refused[:1]  # the next, in the same round
    assert out.refused == 1 and out.success
    assert all(avoid == refused for avoid in table.avoided[2:])  # kept after wipes ran
    assert len(table.executed) == 3 and all(w.y != 0.1 for w in table.executed)


def test_a_refusal_message_quotes_the_optimizer_and_invents_no_distance():
    table = FakeTable(blobs=1, reach=0.0)
    table.refusal = "solver stopped before optimality; tool misses the wipe by 0.031 m"
    out = run(table, max_failed_wipes=1)
    assert out.status == "aborted" and table.executed == []
    # the policy's (its next one repeats it: not sent) and the fallback's, 5 lengths and ends each
    assert out.message.count(table.refusal) == len(table.sent) == 10
    told = {f"{w.length:.2f}" for w in table.sent} | {"0.031"}
    assert set(re.findall(r"(\d+\.\d+) m\b", out.message)) == told


def test_a_controller_stop_counts_as_a_wipe_and_its_reason_is_kept():
    table = FakeTable(blobs=1)
    table.stop_next = 1
    out = run(table)
    assert out.success and out.wipes_used == 2 and out.stopped == 1 and out.finished == 1
    assert "1 failed along the way" in out.message
    assert "controller: normal force 31.0 N exceeds the limit of 25.0 N" in out.message


def test_wipes_failing_in_a_row_abort_but_a_success_resets_the_count():
    table = FakeTable(blobs=3)
    table.stop_next = 10
    out = run(table, max_failed_wipes=3)
    assert out.status == "aborted" and out.message.startswith("3 wipes failed in a row; the last: controller:")
    assert out.wipes_used == 3 and table.executed == []

    table = FakeTable(blobs=3)
    stops = iter([True, True, False, True, True, False, True, True, False])

    def execute(plan):
        if next(stops):
            raise Stopped("tracking error 6.0 cm exceeds 5.0 cm")
        FakeTable.execute(table, plan)

    out = WipeLoop(Rules(task="spills", max_failed_wipes=3), table.stages(execute=execute)).run()
    assert out.success and out.stopped == 6 and out.wipes_used == 9


def test_max_wipes_ends_the_goal_unclean():
    table = FakeTable(blobs=3)
    out = run(table, max_wipes=2)
    assert out.status == "unclean" and not out.success and out.message == "spills: not clean after 2 wipes"
    assert len(table.executed) == 2 and table.observed == 3


def test_dirt_out_of_reach_is_not_planned_on_and_ends_the_goal_unclean_once_the_rest_is_clean():
    table = FakeTable(blobs=3)  # blobs in rows 10-13, 25-28, 40-43
    reach = np.ones((64, 64), bool)
    reach[36:, :] = False  # the third blob is out of reach
    out = WipeLoop(Rules(task="spills"), table.stages(reach=lambda: reach)).run()
    assert out.status == "unclean" and not out.success
    assert out.message == (
        "spills: clean within reach after 2 wipes; 40 dirty px left out of reach "
        "(no free base pose beside the table reaches them)"
    )
    assert len(table.executed) == 2 and all(w.y < 36 / 64 for w in table.proposed)
    assert np.count_nonzero(out.mask) == 40  # the goal reports the mask as seen, the dirt out of reach in it


def test_without_a_reach_map_all_dirt_counts():
    table = FakeTable(blobs=3)
    out = WipeLoop(Rules(task="spills"), table.stages(reach=lambda: None)).run()
    assert out.success and len(table.executed) == 3


def test_with_reach_limited_off_the_reach_map_is_ignored():
    table = FakeTable(blobs=3)
    reach = np.zeros((64, 64), bool)
    out = WipeLoop(Rules(task="spills", reach_limited=False), table.stages(reach=lambda: reach)).run()
    assert out.success and len(table.executed) == 3


def test_a_planner_error_aborts_with_its_message():
    table = FakeTable()

    def plan(mask, task, avoid):
        raise RuntimeError("planner: policy exploded")

    out = WipeLoop(Rules(task="spills"), table.stages(plan=plan)).run()
    assert out.status == "aborted" and out.message == "planner: policy exploded" and table.executed == []


FRESH = {"/perception/dirt_mask": 0.2, "/perception/obstacles": 0.4, "/joint_states": 0.01}


def test_wipes_start_while_every_input_is_fresh():
    table = FakeTable(blobs=2)
    out = WipeLoop(Rules(task="spills"), table.stages(inputs=lambda: dict(FRESH))).run()
    assert out.success and len(table.executed) == 2


@pytest.mark.parametrize(
    "topic, age, why",
    [
        ("/perception/obstacles", 4.2, "/perception/obstacles is 4.20 s old (at most 3 s, max_obstacle_age)"),
        ("/joint_states", 0.75, "/joint_states is 0.75 s old (at most 0.5 s, max_state_age)"),
        ("/perception/dirt_mask", 2.5, "/perception/dirt_mask is 2.50 s old (at most 2 s, max_mask_age)"),
        ("/joint_states", None, "no /joint_states received"),
        ("/perception/obstacles", -5.0, "/perception/obstacles is stamped 5.00 s ahead of the clock"),
    ],
)
def test_a_stale_input_refuses_the_next_wipe_naming_the_input_and_its_age(topic, age, why):
    """The refusal comes before the wipe is planned: nothing is planned, optimized or moved on stale inputs."""
    table, ages = FakeTable(blobs=3), dict(FRESH)

    def inputs():  # the input goes stale after the first wipe
        return {**ages, topic: age} if table.executed else ages

    waits, warnings = [], []
    out = WipeLoop(Rules(task="spills"), table.stages(inputs=inputs, wait=waits.append, warn=warnings.append)).run()
    assert out.status == "aborted" and out.message.startswith(
        "refusing to start wipe 2 on stale inputs (waited 5.0 s): "
    )
    assert why in out.message
    assert len(table.executed) == 1 and len(table.proposed) == 1 and out.wipes_used == 1
    assert sum(waits) == pytest.approx(5.0) and len(warnings) == 1
    assert warnings[0].startswith("wipe 2 waits up to 5 s for fresh inputs: ") and why in warnings[0]


def test_a_stale_input_that_comes_back_within_input_wait_lets_the_wipe_start():
    table, waits = FakeTable(blobs=1), []

    def inputs():  # fresh again after 1.5 s of waiting
        return {**FRESH, "/perception/obstacles": 4.0 if sum(waits) < 1.5 else 0.1}

    out = WipeLoop(Rules(task="spills"), table.stages(inputs=inputs, wait=waits.append)).run()
    assert out.success and len(table.executed) == 1 and sum(waits) == pytest.approx(1.5)


def test_a_goal_cancelled_while_waiting_for_inputs_is_cancelled():
    table, waits = FakeTable(blobs=1), []
    stages = table.stages(inputs=lambda: {"/joint_states": None}, wait=waits.append, cancelled=lambda: len(waits) >= 3)
    out = WipeLoop(Rules(task="spills"), stages).run()
    assert out.status == "cancelled" and table.executed == [] and len(waits) == 3


def test_every_stale_input_is_named_and_a_zero_limit_or_a_missing_topic_is_unchecked():
    ages = {"/perception/dirt_mask": 9.0, "/perception/obstacles": 9.0, "/joint_states": 9.0}
    assert len(stale_inputs(ages, Rules())) == 3 and set(INPUT_LIMITS) == set(ages)
    assert stale_inputs(ages, Rules(max_mask_age=0, max_obstacle_age=0, max_state_age=0)) == []
    assert stale_inputs({"/joint_states": 9.0}, Rules()) == [
        "/joint_states is 9.00 s old (at most 0.5 s, max_state_age)"
    ]
    assert stale_inputs(FRESH, Rules()) == []


def test_a_goal_already_clean_needs_no_fresh_inputs():
    """The check guards a wipe's start: a table clean at the first observation succeeds whatever the inputs."""
    table = FakeTable(blobs=0)
    out = WipeLoop(Rules(task="spills"), table.stages(inputs=lambda: {"/joint_states": None})).run()
    assert out.success and out.message == "spills: clean after 0 wipes"


def test_cancel_before_a_wipe_and_during_one():
    table = FakeTable(blobs=3)
    out = WipeLoop(Rules(task="spills"), table.stages(cancelled=lambda: len(table.executed) >= 1)).run()
    assert out.status == "cancelled" and len(table.executed) == 1 and out.wipes_used == 1

    def execute(plan):
        raise Cancelled()

    out = WipeLoop(Rules(task="spills"), FakeTable().stages(execute=execute)).run()
    assert out.status == "cancelled" and out.wipes_used == 0


def test_unknown_task_is_refused():
    with pytest.raises(ValueError, match="unknown task 'windows'"):
        Rules(task="windows")


# ---- crumbs: once gathered, the pile is pushed into the bin ---------------------------------------------------


def gathered_pile() -> np.ndarray:
    mask = np.zeros((64, 64), np.uint8)
    mask[30:34, 30:34] = 255  # at the centre: the clean criterion of crumbs holds
    return mask


PUSH = Wipe(0.5, 0.4, np.pi / 2, 0.6)


def bin_planner(table: FakeTable, tasks: list[str]):
    """The fake planner: the policy's wipe for crumbs | spills, ``PUSH`` for the task bin."""

    def plan(mask, task, avoid=()):
        tasks.append(task)
        return PUSH if task == "bin" else FakeTable.plan(table, mask, task, avoid)

    return plan


def test_gathered_crumbs_are_pushed_to_the_bin_until_the_table_is_clean():
    table, tasks = FakeTable(reach=1.0), []
    table.mask = gathered_pile()
    pushes = iter([lambda m: np.roll(m, 12, axis=0), lambda m: m * 0])  # half way, then into the bin
    second = Wipe(0.5, 0.6, np.pi / 2, 0.4)  # the next push, from where the pile is

    def plan(mask, task, avoid=()):
        tasks.append(task)
        return second if avoid else PUSH

    def execute(plan):
        table.executed.append(plan)
        table.mask = next(pushes)(table.mask)

    out = WipeLoop(Rules(task="crumbs"), table.stages(plan=plan, execute=execute)).run()
    assert out.success and out.message == "crumbs: clean after 2 wipes"
    # the staging push took no pixel off the table: it is idle on that evidence, and avoided
    assert tasks == ["bin", "bin"] and table.executed == [PUSH, second]


def test_a_pile_with_no_push_toward_the_bin_is_gathered_on_by_the_policy():
    table, tasks, infos = FakeTable(reach=1.0), [], []
    table.mask, table.erases = gathered_pile(), False

    def plan(mask, task, avoid=()):
        tasks.append(task)
        if task == "bin":
            raise NoWipe("planner: no reachable push brings the crumbs closer to the bin")
        return FakeTable.plan(table, mask, task, avoid)

    out = WipeLoop(Rules(task="crumbs", max_wipes=2), table.stages(plan=plan, info=infos.append)).run()
    assert tasks[:4] == ["bin", "crumbs", "bin", "crumbs"] and tasks.count("bin") == 2 and len(table.executed) == 2
    assert out.status == "unclean" and out.wipes_used == 2
    assert any("no push toward the bin (planner: no reachable push" in m for m in infos)


def test_crumbs_close_together_off_the_centre_go_to_the_bin():
    table, tasks = FakeTable(reach=1.0), []
    table.mask = np.zeros((64, 64), np.uint8)
    table.mask[50:56, 8:14] = 255  # one tight pile near a corner: eq. (2) far from done
    assert not mission.CleanCriterion().done("crumbs", table.mask, (1.0, 1.0))
    WipeLoop(Rules(task="crumbs", max_wipes=1), table.stages(plan=bin_planner(table, tasks))).run()
    assert tasks == ["bin"]
    tasks.clear()
    rules = Rules(task="crumbs", max_wipes=1, gather_spread=0.0, gather_share=0.0)
    WipeLoop(rules, table.stages(plan=bin_planner(table, tasks))).run()
    assert tasks == ["crumbs"]


def test_crumbs_mostly_in_one_pile_go_to_the_bin_whatever_lies_apart():
    mask = np.zeros((64, 64), np.uint8)
    mask[28:36, 28:36] = 255  # 64 px at the centre
    mask[2, 2:62:3] = 255  # 20 px strewn along an edge: eq. (2) and the spread far from done
    assert mission.gathered_share(mask, (1.0, 1.0), 0.15) == pytest.approx(64 / 84)
    assert mission.pile_spread(mask, (1.0, 1.0)) > Rules.gather_spread
    assert not mission.CleanCriterion().done("crumbs", mask, (1.0, 1.0))
    for gather_share, first in ((0.0, "crumbs"), (0.8, "crumbs"), (Rules.gather_share, "bin")):
        table, tasks = FakeTable(reach=1.0), []
        table.mask = mask.copy()
        rules = Rules(task="crumbs", max_wipes=1, gather_share=gather_share)
        WipeLoop(rules, table.stages(plan=bin_planner(table, tasks))).run()
        assert tasks[0] == first, gather_share


def test_crumbs_the_policy_brings_no_closer_go_to_the_bin_as_they_lie():
    table, tasks = FakeTable(reach=1.0), []
    corners = [np.zeros((64, 64), np.uint8) for _ in range(2)]
    corners[0][2:6, 2:6] = corners[0][58:62, 58:62] = 255  # two piles far apart, on either diagonal:
    corners[1][2:6, 58:62] = corners[1][58:62, 2:6] = 255  # the same eq. (2) error
    table.mask = corners[0].copy()

    def execute(plan):  # every gathering wipe moves the crumbs to the other diagonal
        table.executed.append(plan)
        table.mask = corners[len(table.executed) % 2].copy()

    WipeLoop(
        Rules(task="crumbs", max_wipes=6, gather_stall=4, idle_gain=0.0),
        table.stages(plan=bin_planner(table, tasks), execute=execute),
    ).run()
    assert tasks[:5] == ["crumbs"] * 4 + ["bin"] and set(tasks[5:]) == {"bin"}  # and stays there
    tasks.clear()
    table.mask = corners[0].copy()
    WipeLoop(
        Rules(task="crumbs", max_wipes=6, gather_stall=0, idle_gain=0.0),
        table.stages(plan=bin_planner(table, tasks), execute=execute),
    ).run()
    assert set(tasks) == {"crumbs"}


def test_crumbs_gathered_too_slowly_go_to_the_bin_by_gather_gain():
    """Each gathering wipe brings eq. (2)'s error ~3 % down, ~8 % over 3 observations: a stall where
    ``gather_gain`` asks 10 % of them, gathering on where it asks 5 %."""
    masks = []
    for c in range(0, 14, 2):  # a far pile, and c crumbs at the centre
        m = np.zeros((64, 64), np.uint8)
        m[4:12, 4:12] = 255
        m[32, 24 : 24 + c] = 255
        masks.append(m)
    table, tasks = FakeTable(reach=1.0), []

    def execute(plan):
        table.executed.append(plan)
        table.mask = masks[min(len(table.executed), len(masks) - 1)].copy()

    for gain, to_bin in ((0.10, True), (0.05, False)):
        table.mask, tasks[:] = masks[0].copy(), []
        table.executed.clear()
        rules = Rules(
            task="crumbs",
            max_wipes=5,
            gather_stall=3,
            gather_gain=gain,
            gather_spread=0.0,
            gather_share=0.0,
            idle_gain=0.0,
        )
        WipeLoop(rules, table.stages(plan=bin_planner(table, tasks), execute=execute)).run()
        assert tasks[:3] == ["crumbs"] * 3 and ("bin" in tasks) == to_bin, (gain, tasks)
    with pytest.raises(ValueError, match="gather_gain"):
        Rules(task="crumbs", gather_gain=1.0)


def test_without_push_to_bin_gathered_crumbs_are_done_at_once():
    table = FakeTable(reach=1.0)
    table.mask = gathered_pile()
    out = run(table, task="crumbs", push_to_bin=False)
    assert out.success and out.wipes_used == 0 and table.executed == []


def test_scattered_crumbs_are_gathered_before_the_bin_push():
    table, tasks = FakeTable(reach=1.0), []
    table.mask = gathered_pile()
    table.mask[2:5, 2:6] = 255  # far from the centre: not gathered
    out = WipeLoop(Rules(task="crumbs", max_wipes=2), table.stages(plan=bin_planner(table, tasks))).run()
    assert tasks == ["crumbs", "bin"] and table.executed == [table.proposed[0], PUSH]
    assert out.status == "unclean"  # the fake push erased nothing


def test_a_pile_pushed_apart_is_pushed_on():
    table, tasks = FakeTable(reach=1.0), []
    table.mask = gathered_pile()

    def execute(plan):  # the push leaves half the crumbs behind and carries half to the far edge
        table.executed.append(plan)
        table.mask[:] = 0
        table.mask[30:32, 30:34] = table.mask[60:62, 30:34] = 255

    WipeLoop(Rules(task="crumbs", max_wipes=2), table.stages(plan=bin_planner(table, tasks), execute=execute)).run()
    assert tasks[:2] == ["bin", "bin"] and set(tasks) == {"bin"}


def test_crumbs_that_no_longer_form_one_pile_are_gathered_again():
    table, tasks = FakeTable(reach=1.0), []
    table.mask = gathered_pile()

    def execute(plan):  # the push scatters the pile to two opposite corners
        table.executed.append(plan)
        if plan == PUSH:
            table.mask[:] = 0
            table.mask[0:2, 0:4] = table.mask[62:64, 60:64] = 255

    WipeLoop(Rules(task="crumbs", max_wipes=2), table.stages(plan=bin_planner(table, tasks), execute=execute)).run()
    assert tasks == ["bin", "crumbs"]


def test_the_crumbs_left_after_the_pushes_took_most_are_pushed_as_they_lie():
    def tasks_after_a_push(**rules):
        table, tasks = FakeTable(reach=1.0), []
        table.mask = gathered_pile()  # 16 px

        def execute(plan):  # 12 px into the bin, 4 left scattered in two corners
            table.executed.append(plan)
            if plan == PUSH:
                table.mask[:] = 0
                table.mask[0:1, 0:2] = table.mask[63:64, 62:64] = 255

        WipeLoop(
            Rules(task="crumbs", max_wipes=3, **rules), table.stages(plan=bin_planner(table, tasks), execute=execute)
        ).run()
        return tasks

    assert set(tasks_after_a_push()) == {"bin"}  # and stays in the bin phase
    assert tasks_after_a_push(bin_progress=0.2)[:2] == ["bin", "crumbs"]  # 25 % left > 20 %: gathered again


# ---- a wipe that changed nothing is not planned again on the same evidence ----------------------


def test_an_idle_wipe_proposed_again_gives_way_to_the_fallback():
    table = FakeTable(blobs=1, reach=1.0)
    table.erases = False
    out = run(table, max_wipes=2)
    policy = table.proposed[0]
    assert table.proposed[1] == policy  # the planner proposed it again ...
    assert table.executed == [policy, FALLBACK]  # ... and it was not executed again
    assert out.wipes_used == 2


def test_without_a_fallback_the_repeat_is_skipped_until_the_goal_aborts():
    table = FakeTable(blobs=1, reach=1.0)
    table.erases = False
    out = run(table, fallback_heuristic=False, max_failed_wipes=3)
    assert len(table.executed) == 1 and out.skipped == 3 and out.wipes_used == 1
    assert out.status == "aborted" and "repeats a wipe that changed nothing" in out.message


def test_perception_noise_within_unchanged_px_is_no_change():
    table = FakeTable(blobs=1, reach=1.0)
    flicker = iter(range(40, 64))

    def execute(plan):  # nothing cleaned; one stray pixel appears
        table.executed.append(plan)
        table.mask[63, next(flicker)] = 255

    WipeLoop(Rules(task="spills", max_wipes=2, unchanged_px=2), table.stages(execute=execute)).run()
    assert table.executed[1] == FALLBACK


def test_a_wipe_that_changed_the_mask_may_be_executed_again():
    table = FakeTable(blobs=1, reach=1.0)
    table.plan = lambda mask, task, avoid=(): Wipe(0.3, 0.2, 0.0, 0.2)
    strips = iter(range(10, 14))

    def execute(plan):  # each pass wipes one row of the blob
        table.executed.append(plan)
        table.mask[next(strips)] = 0

    out = WipeLoop(Rules(task="spills"), table.stages(execute=execute)).run()
    assert out.success and table.executed == [Wipe(0.3, 0.2, 0.0, 0.2)] * 4


@pytest.mark.parametrize("idle_gain", [0.05, 0.0])
def test_the_idle_wipes_are_forgotten_once_the_evidence_changes(idle_gain):
    table = FakeTable(blobs=1, reach=1.0)
    policy = Wipe(0.3, 0.2, 0.0, 0.2)
    table.plan = lambda mask, task, avoid=(): policy

    def execute(plan):  # the policy's wipe does nothing; the fallback's cleans half the blob
        table.executed.append(plan)
        if plan == FALLBACK:
            table.mask[10:12] = 0

    WipeLoop(Rules(task="spills", max_wipes=3, idle_gain=idle_gain), table.stages(execute=execute)).run()
    assert table.executed == [policy, FALLBACK, policy]


def test_idle_wipes_stay_avoided_while_the_dirt_only_moves():
    table = FakeTable(blobs=1, reach=1.0)
    policy = Wipe(0.3, 0.2, 0.0, 0.2)
    table.plan = lambda mask, task, avoid=(): (table.avoided.append(list(avoid)), policy)[1]

    def execute(plan):  # nothing cleaned; the fallback moves the blob 8 rows down
        table.executed.append(plan)
        if plan == FALLBACK:
            table.mask = np.roll(table.mask, 8, axis=0)

    out = WipeLoop(Rules(task="spills", max_wipes=3, max_failed_wipes=1), table.stages(execute=execute)).run()
    assert table.executed == [policy, FALLBACK] and table.avoided[-1] == [policy, FALLBACK]
    assert out.skipped == 1 and "repeats a wipe that changed nothing" in out.message


def test_a_wipe_that_lowered_the_measure_by_less_than_idle_gain_is_idle_and_avoided():
    """A perceived mask flickers by more than ``unchanged_px``: a wipe that moved some pixels but
    left the dirt as it was (spills: 1 of 40 dirty pixels gone, 6 stray ones appear) counts as idle."""
    table = FakeTable(blobs=1, reach=1.0)
    policy = Wipe(0.3, 0.2, 0.0, 0.2)
    table.plan = lambda mask, task, avoid=(): (table.avoided.append(list(avoid)), policy)[1]
    flicker = iter(range(0, 60, 6))

    def execute(plan):
        table.executed.append(plan)
        c = next(flicker)
        table.mask[63, c : c + 6] = 255 - table.mask[63, c : c + 6]  # 6 pixels flicker
        table.mask[10, 20 + len(table.executed)] = 0  # one dirty pixel wiped

    WipeLoop(Rules(task="spills", max_wipes=2, unchanged_px=2), table.stages(execute=execute)).run()
    assert table.executed == [policy, FALLBACK]
    assert table.avoided[1] == [policy]  # the planner is told to avoid it
    table = FakeTable(blobs=1, reach=1.0)
    table.plan = lambda mask, task, avoid=(): policy
    flicker = iter(range(0, 60, 6))
    WipeLoop(Rules(task="spills", max_wipes=2, unchanged_px=2, idle_gain=0.0), table.stages(execute=execute)).run()
    assert table.executed == [policy, policy]  # pixels alone: not idle


def test_crumbs_wipes_are_idle_when_eq_2_does_not_fall():
    table, tasks = FakeTable(reach=1.0), []
    table.mask = np.zeros((64, 64), np.uint8)
    table.mask[5:9, 5:9] = table.mask[55:59, 55:59] = 255  # two piles at opposite corners: not gathered
    policy = Wipe(0.1, 0.1, np.pi / 4, 0.3)
    table.plan = lambda mask, task, avoid=(): (tasks.append(list(avoid)), policy)[1]

    def execute(plan):  # the piles shift sideways: pixels change, eq. (2) does not fall
        table.executed.append(plan)
        table.mask = np.roll(table.mask, 1, axis=1)

    WipeLoop(Rules(task="crumbs", max_wipes=2, gather_stall=0), table.stages(execute=execute)).run()
    assert table.executed == [policy, FALLBACK] and tasks[1] == [policy]


def test_masks_and_wipes_compare_as_documented():
    a = np.zeros((64, 64), np.uint8)
    b = a.copy()
    b[0, :3] = 255
    assert changed_px(a, b) == 3 and changed_px(a, a) == 0
    w = Wipe(0.2, 0.2, 0.0, 0.3)
    assert same_wipe(w, Wipe(0.21, 0.21, 0.0, 0.3), 0.03)
    assert not same_wipe(w, Wipe(0.2, 0.2, 0.3, 0.3), 0.03)  # the end swings 9 cm
    assert not same_wipe(w, Wipe(0.2, 0.2, 0.0, 0.2), 0.03)  # 10 cm shorter
    assert same_wipe(w, Wipe(0.5, 0.2, np.pi, 0.3), 0.03) is False  # the reverse stroke is another wipe


def test_a_refused_push_gives_way_to_the_planners_next_push_avoiding_it():
    table, tasks = FakeTable(reach=1.0), []
    table.mask = gathered_pile()
    refused, other = Wipe(0.5, 0.4, np.pi / 2, 0.6), Wipe(0.3, 0.4, np.pi / 2, 0.6)

    def plan(mask, task, avoid=()):
        tasks.append(task)
        table.avoided.append(list(avoid))
        if task != "bin":
            return FakeTable.plan(table, mask, task, avoid)
        return other if any(same_wipe(refused, a, 0.01) for a in avoid) else refused

    def optimize(wipe):
        table.sent.append(wipe)
        if wipe.x == refused.x:  # at every length
            raise Refused("tool misses the wipe by 0.036 m")
        return wipe

    def execute(plan):
        table.executed.append(plan)
        table.mask = table.mask * 0

    out = WipeLoop(Rules(task="crumbs"), table.stages(plan=plan, optimize=optimize, execute=execute)).run()
    assert out.success and table.executed == [other] and tasks == ["bin", "bin"]
    assert table.avoided[1] == [refused]  # the next push was asked for avoiding the refused one
    assert out.refused == 0 and out.wipes_used == 1


@pytest.mark.parametrize("bin_repeats, runs", [(2, 2), (0, 3)])
def test_a_push_runs_at_most_bin_repeats_times_in_a_row(bin_repeats, runs):
    """The perceived pile loses 5 of 64 pixels each time (flicker: more than ``idle_gain``), so the
    idle rule never holds; the same push still runs only ``bin_repeats`` times in a row."""
    table = FakeTable(reach=1.0)
    table.mask = np.zeros((64, 64), np.uint8)
    table.mask[28:36, 28:36] = 255
    other = Wipe(0.3, 0.4, np.pi / 2, 0.6)

    def plan(mask, task, avoid=()):
        table.avoided.append(list(avoid))
        return other if any(same_wipe(PUSH, a, 0.01) for a in avoid) else PUSH

    def execute(plan):
        table.executed.append(plan)
        rows, cols = np.nonzero(table.mask)
        table.mask[rows[:5], cols[:5]] = 0

    rules = Rules(task="crumbs", max_wipes=3, bin_repeats=bin_repeats)
    WipeLoop(rules, table.stages(plan=plan, execute=execute)).run()
    assert table.executed == [PUSH] * runs + [other] * (3 - runs)
    assert [PUSH in a for a in table.avoided] == [False] * runs + [True] * (3 - runs)


def test_a_refused_push_is_retried_by_its_first_part_first():
    table = FakeTable(reach=0.5)
    table.mask = gathered_pile()
    table.plan = lambda mask, task, avoid=(): PUSH if task == "bin" else FakeTable.plan(table, mask, task, avoid)
    WipeLoop(Rules(task="crumbs", max_wipes=1), table.stages()).run()
    assert table.sent[:2] == [PUSH, PUSH.shortened(0.6)]  # the crumbs lie at its start
    assert table.executed == [PUSH.shortened(0.6)]


def test_an_idle_shortened_wipe_makes_its_proposal_idle():
    table = FakeTable(blobs=1, reach=0.15)
    table.erases = False
    out = run(table, max_wipes=2)
    policy = table.proposed[0]
    assert table.proposed[1] == policy  # proposed again on the same evidence ...
    assert table.executed == [policy.tail(0.6), FALLBACK]  # ... and its part not run again
    assert out.wipes_used == 2


def test_when_no_push_is_left_after_a_refusal_the_policy_gathers_on():
    table, tasks = FakeTable(reach=1.0), []
    table.mask = gathered_pile()

    def plan(mask, task, avoid=()):
        tasks.append(task)
        if task == "bin" and avoid:
            raise NoWipe("no reachable push brings the crumbs closer to the bin")
        return PUSH if task == "bin" else FakeTable.plan(table, mask, task, avoid)

    def optimize(wipe):
        if wipe.x == PUSH.x and wipe.theta == PUSH.theta:
            raise Refused("tool misses the wipe by 0.036 m")
        return wipe

    out = WipeLoop(Rules(task="crumbs", max_wipes=1), table.stages(plan=plan, optimize=optimize)).run()
    assert tasks[:3] == ["bin", "bin", "crumbs"] and len(table.executed) == 1 and out.wipes_used == 1
