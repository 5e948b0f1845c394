"""wipe_ros.health: input rates and ages, the last error, timings and the level rules, on a fake clock."""

from __future__ import annotations

import pytest

from wipe_ros.health import ERROR, OK, STALE, WARN, Health


class FakeClock:
    def __init__(self, t: float = 100.0):
        self.t = t

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def clock():
    return FakeClock()


def values(health: Health) -> dict[str, str]:
    return dict(health.report().values)


def test_a_required_input_never_heard_is_stale_and_named(clock):
    health = Health(clock=clock)
    health.watch("/odom", max_age=1.0)
    clock.t += 1.0
    report = health.report()
    assert report.level == STALE and "/odom: none received" in report.message
    assert values(health)["/odom age (s)"] == "none received"


def test_rate_and_age_of_a_steady_stream_then_stale_when_it_stops(clock):
    health = Health(window=5.0, clock=clock)
    health.watch("/odom", max_age=1.0)
    for _ in range(50):  # 10 Hz for 5 s
        clock.t += 0.1
        health.heard("/odom")
    report = health.report()
    assert report.level == OK and report.message == "OK"
    got = dict(report.values)
    assert float(got["/odom rate (Hz)"]) == pytest.approx(10.0, abs=0.3)
    assert float(got["/odom age (s)"]) == pytest.approx(0.0) and got["/odom age limit (s)"] == "1"
    clock.t += 1.5
    report = health.report()
    assert report.level == STALE and report.message == "/odom: 1.50 s old (limit 1 s)"
    assert float(dict(report.values)["/odom rate (Hz)"]) == pytest.approx(35 / 5.0, abs=0.3)  # the window slides
    clock.t += 10.0
    assert float(values(health)["/odom rate (Hz)"]) == 0.0


def test_the_nodes_own_age_and_a_limit_read_at_every_report(clock):
    """A node's age (e.g. ROS time minus the latest stamp) and a limit from its parameters are used as given."""
    age, limit = [None], [0.5]
    health = Health(clock=clock)
    health.watch("/joint_states", max_age=lambda: limit[0], age=lambda: age[0])
    assert "/joint_states: none received" in health.report().message
    age[0] = 0.7
    assert health.report().message == "/joint_states: 0.70 s old (limit 0.5 s)"
    limit[0] = 1.0
    assert health.report().level == OK
    age[0] = -2.0  # stamped ahead: a clock reset
    assert "stamped 2.00 s ahead of the clock" in health.report().message
    limit[0] = 0.0  # 0: unchecked
    assert health.report().level == OK and values(health)["/joint_states age limit (s)"] == "none"


def test_an_optional_input_over_its_limit_warns_and_one_without_limit_only_reports(clock):
    health = Health(clock=clock)
    health.watch("/joint_states", max_age=1.0, required=False)
    health.watch("/perception/obstacles")
    clock.t += 2.0
    report = health.report()
    assert report.level == WARN and report.message == "/joint_states: none received"
    assert dict(report.values)["/perception/obstacles age limit (s)"] == "none"


def test_a_recent_error_is_error_a_warning_warn_both_fall_back_after_hold(clock):
    health = Health(hold=10.0, clock=clock)
    assert values(health)["last error"] == "none"
    health.warn("plan_wipe rejected: the mask has no dirty pixel")
    clock.t += 2.0
    report = health.report()
    assert report.level == WARN and "warn 2 s ago: plan_wipe rejected" in report.message
    health.error("goal aborted: watchdog")
    clock.t += 3.0
    report = health.report()
    got = dict(report.values)
    assert report.level == ERROR and got["last error"] == "ERROR: goal aborted: watchdog"
    assert got["last error age (s)"] == "3.0"
    clock.t += 8.0
    report = health.report()
    assert report.level == OK and dict(report.values)["last error"] == "ERROR: goal aborted: watchdog"


def test_the_worst_level_wins_and_every_reason_is_named(clock):
    health = Health(clock=clock)
    health.watch("/odom", max_age=1.0)
    health.error("boom")
    report = health.report()
    assert report.level == STALE and "/odom: none received" in report.message and "boom" in report.message


def test_timings_give_last_median_p95_and_count(clock):
    health = Health(clock=clock)
    for ms in range(1, 101):
        health.timing("solve", ms / 1e3)
    got = values(health)
    assert got["solve last (ms)"] == "100.0" and got["solve median (ms)"] == "50.5"
    assert got["solve p95 (ms)"] == "95.0" and got["solve count"] == "100"
    with health.timed("mask"):
        pass
    assert float(values(health)["mask last (ms)"]) < 50.0


def test_tick_records_the_period_between_calls(clock):
    health = Health(clock=clock)
    for _ in range(5):
        health.tick("control loop period")
        clock.t += 0.004
    got = values(health)
    assert got["control loop period median (ms)"] == "4.0" and got["control loop period count"] == "4"


def test_a_per_second_gauge_is_the_rate_of_change_over_the_window(clock):
    """The sim's real-time factor: simulated seconds per wall second."""
    sim = [0.0]
    health = Health(window=5.0, clock=clock)
    health.gauge("real-time factor", lambda: sim[0], per_second=True)
    health.gauge("particles", lambda: 42)
    assert values(health)["real-time factor"] == "n/a (one sample)"
    for _ in range(10):
        clock.t += 1.0
        sim[0] += 0.5
        got = values(health)
    assert got["real-time factor"] == "0.500" and got["particles"] == "42.000"


def test_a_failing_gauge_reads_unreadable_and_the_report_goes_on(clock):
    health = Health(clock=clock)
    health.gauge("broken", lambda: 1 / 0)
    assert values(health)["broken"].startswith("unreadable: ZeroDivisionError")


def test_wrap_records_the_message_then_calls_the_callback(clock):
    health, got = Health(clock=clock), []
    health.watch("/odom")
    callback = health.wrap("/odom", got.append)
    clock.t += 1.0
    callback("msg")
    assert got == ["msg"] and values(health)["/odom age (s)"] == "0.000"


@pytest.mark.parametrize("window, hold", [(0.0, 1.0), (1.0, -1.0)])
def test_bad_settings_are_refused(window, hold):
    with pytest.raises(ValueError, match="window must be > 0"):
        Health(window=window, hold=hold)
