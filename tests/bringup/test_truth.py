"""The demo's verdict from the simulator's truth: the targets' thresholds, in words."""

from bringup.truth import cleaned, verdict


def summary(dirty_cells=0, in_bin=0, start=100, near_centre=0, contacts=None, force=12.0):
    return {
        "t": 1.0,
        "dirty_cells": dirty_cells,
        "peak_pad_force": force,
        "contacts": contacts or {},
        "dirt": {"in_bin": in_bin, "start": start, "near_centre": near_centre},
    }


def test_spills_are_clean_at_one_percent_of_the_start():
    before = summary(dirty_cells=300)
    assert cleaned("spills", before, summary(dirty_cells=3))
    assert not cleaned("spills", before, summary(dirty_cells=4))
    assert verdict("spills", before, summary(dirty_cells=3)).startswith(
        "table cleaned: true dirty cells 300 -> 3 (99% removed)"
    )


def test_crumbs_are_clean_with_95_percent_in_the_bin():
    assert cleaned("crumbs", summary(), summary(in_bin=95))
    assert not cleaned("crumbs", summary(), summary(in_bin=94))
    line = verdict(
        "crumbs",
        summary(),
        summary(
            in_bin=94,
            near_centre=6,
            force=31.5,
            contacts={"link_4>chair_1": {"onsets": 1, "seconds": 0.25, "peak_force": 7.0}},
        ),
    )
    assert line.startswith("table NOT cleaned: crumbs in the bin 94/100, within 15 cm of the centre 6")
    assert "largest pad normal force 31.5 N" in line and "link_4>chair_1 1x 0.25 s 7 N" in line


def test_the_force_above_the_limit_is_told_in_steps_and_its_longest_run():
    after = summary(force=40.0) | {
        "peak_pad_table_force": 30.0,
        "force_limit": 25.0,
        "over_limit": {"steps": 3, "onsets": 2, "longest_s": 2 / 240},
    }
    line = verdict("spills", summary(dirty_cells=10), after | {"dirty_cells": 0})
    assert (
        "largest pad normal force 40.0 N (30.0 N on the table alone), above 25 N in 3 physics steps (2 "
        "times, the longest 8 ms)" in line
    )
    quiet = summary() | {
        "peak_pad_table_force": 12.0,
        "force_limit": 25.0,
        "over_limit": {"steps": 0, "onsets": 0, "longest_s": 0.0},
    }
    assert "(12.0 N on the table alone), never above 25 N" in verdict("spills", summary(dirty_cells=10), quiet)


def test_the_onsets_above_the_limit_are_told_at_a_touchdown_or_while_pressed():
    onsets = [
        {"t": 10.0, "force": 40.0, "on_table_s": 0.0, "vz": -0.04},  # the step the pad met the table
        {"t": 20.0, "force": 30.0, "on_table_s": 0.02, "vz": -0.01},
        {"t": 30.0, "force": 28.0, "on_table_s": 1.5, "vz": 0.0},  # sliding, long after its touchdown
        {"t": 40.0, "force": 26.0, "on_table_s": None, "vz": 0.0},  # on a crumb, not on the table
    ]
    after = summary(force=40.0) | {
        "force_limit": 25.0,
        "over_limit": {"steps": 4, "onsets": 4, "longest_s": 1 / 240},
        "over_limit_onsets": onsets,
    }
    line = verdict("spills", summary(dirty_cells=10), after | {"dirty_cells": 0})
    assert "; 2 at a touchdown (descending at up to 4.0 cm/s), 1 while pressed, 1 off the table)" in line
