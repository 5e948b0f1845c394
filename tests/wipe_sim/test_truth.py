"""Ground truth for evaluation (wipe_sim.world): crumbs near the table centre, contacts of robot
links other than the pad with the table, a chair or the bin, and their tally over physics steps."""

from __future__ import annotations

import pybullet as p
import pytest

from wipe_sim import robot
from wipe_sim.world import Scene, TruthTally, World

# An arm pose that puts the flange and link 7 into the table top with the base at its edge.
INTO_TABLE = (0.81, -0.96, -2.72, -2.03, 1.86, 1.73, 0.65)


def set_arm(world: World, q) -> None:
    for j, qi in zip(world._j[3:], q):
        p.resetJointState(world.robot, j, qi, 0.0, physicsClientId=world.client)
    p.performCollisionDetection(physicsClientId=world.client)


def test_near_centre_counts_the_crumbs_within_the_radius_of_the_table_centre():
    particles = [(0.5, 0.5), (0.6, 0.55), (0.5, 0.68), (0.1, 0.1)]  # 0, 11, 18 and 57 cm from it
    w = World(Scene(task="crumbs", particles=particles))
    try:
        assert w.dirt_summary()["near_centre"] == 2
        assert w.dirt_summary(radius=0.2)["near_centre"] == 3
    finally:
        w.close()


def test_the_base_against_the_bin_is_a_contact_too():
    w = World(Scene(task="crumbs", seed=0, base_start=(0.84, 0.95, 0.0)))  # overlapping the bin's north half
    try:
        w.step(2)
        assert {(link, body) for link, body, _ in w.robot_contacts()} == {("base_link", "bin")}
    finally:
        w.close()


def test_robot_contacts_name_the_link_and_the_body_and_leave_the_pad_out():
    w = World(Scene(task="crumbs", seed=0, base_start=(0.55, 0.0, 0.0)))
    try:
        assert w.robot_contacts() == []  # home pose: nothing touches
        set_arm(w, INTO_TABLE)
        contacts = w.robot_contacts()
        links = {link for link, body, _ in contacts}
        assert {body for _, body, _ in contacts} == {"table"} and "arm_link_7" in links
        assert robot.WIPER_LINK not in links
        assert w.robot_contacts(prefixes=("chair_",)) == []
    finally:
        w.close()


def test_the_tally_counts_onsets_seconds_and_the_pad_force():
    w = World(Scene(task="crumbs", seed=0, base_start=(0.55, 0.0, 0.0)))
    try:
        tally = TruthTally()
        tally.update(w)
        assert tally.contacts == {} and tally.peak_pad_force == 0.0
        set_arm(w, INTO_TABLE)
        for _ in range(3):
            tally.update(w)
        c = tally.contacts["arm_link_7>table"]
        assert c["onsets"] == 1 and c["seconds"] == pytest.approx(3 * w.dt)
        set_arm(w, robot.HOME_ARM_Q)
        tally.update(w)
        set_arm(w, INTO_TABLE)
        tally.update(w)
        assert tally.contacts["arm_link_7>table"]["onsets"] == 2

        w2 = World(Scene(task="crumbs", seed=0, base_start=(0.15, 0.0, 0.0)))
        try:
            t2, low, step = TruthTally(), TruthTally(force_limit=1.0), w2.step

            def step_and_tally(n: int = 1) -> None:  # the sim node's loop: a tally after every step
                for _ in range(n):
                    step()
                    t2.update(w2)
                    low.update(w2)

            w2.step = step_and_tally
            w2.sweep_pad((0.94, 0.0), (0.96, 0.0), depth=0.004)
            assert t2.peak_pad_force > 1.0 and t2.contacts == {}  # the pad pressing is no unwanted contact
            assert 1.0 < t2.peak_pad_table_force <= t2.peak_pad_force + 1e-9
            # pressed through the half-second hold at depth and the slide: a run above 1 N over 0.5 s
            assert low.over_limit["onsets"] >= 1 and low.over_limit["longest_s"] > 0.5
            assert low.over_limit["steps"] * w2.dt >= low.over_limit["longest_s"] - 1e-9
            assert len(low.onsets) == min(low.over_limit["onsets"], low.max_onsets)
            first = low.onsets[0]  # pressing the table: above 1 N once the pad met it, moving down or still
            assert first["force"] > 1.0 and first["on_table_s"] is not None and first["on_table_s"] >= 0.0
            assert first["vz"] <= 1e-3
            # sweep_pad drops the pad onto the table fast: above 25 N at the touchdown step, moving down
            touchdown = t2.onsets[0]
            assert touchdown["on_table_s"] == 0.0 and touchdown["vz"] < -0.1 and touchdown["force"] > 25.0
        finally:
            w2.close()
    finally:
        w.close()
