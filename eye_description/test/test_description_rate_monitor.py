"""The rate monitor every periodic node reports with: achieved against configured rate, worst gap, levels."""

import pytest

from eye_description.rate_monitor import ERROR, OK, WARN, RateMonitor, parse_rate_values


def test_a_loop_at_its_rate_is_ok_and_reports_its_rate():
    monitor = RateMonitor("bus cycle", 200.0)
    for k in range(201):
        monitor.tick(k * 0.005)
    report = monitor.report(1.0)
    assert report.achieved_hz == pytest.approx(200.0)
    assert report.worst_gap_s == pytest.approx(0.005) and report.late == 0 and report.level == OK
    assert report.message == "bus cycle 200.0 Hz of 200 Hz (100 %), worst gap 5.0 ms"
    # The next window starts at the report: a second at the rate is 200 Hz again.
    for k in range(1, 201):
        monitor.tick(1.0 + k * 0.005)
    assert monitor.report(2.0).achieved_hz == pytest.approx(200.0)


def test_below_the_rate_warns_below_half_errs_and_a_stall_is_late_while_it_lasts():
    monitor = RateMonitor("bus cycle", 200.0)
    for k in range(134):
        monitor.tick(k * 0.0075)                    # every 7.5 ms: two thirds of the rate, no interval late
    report = monitor.report(133 * 0.0075)
    assert report.fraction == pytest.approx(2 / 3) and report.level == WARN and report.late == 0
    start = 133 * 0.0075
    for k in range(1, 91):
        monitor.tick(start + k * 0.005)             # 0.45 s at the rate, then silence until the report
    report = monitor.report(start + 1.0)
    assert report.worst_gap_s == pytest.approx(0.55) and report.late == 1
    assert report.level == ERROR and report.fraction == pytest.approx(0.45)


def test_a_few_late_intervals_warn_even_at_the_rate():
    monitor = RateMonitor("frames", 10.0)
    times = [0.0, 0.1, 0.35, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1]
    for t in times:
        monitor.tick(t)
    report = monitor.report()                          # stamp ticks: the window ends at the last one
    assert report.late == 1 and report.worst_gap_s == pytest.approx(0.25) and report.level == WARN
    assert report.achieved_hz == pytest.approx(10 / 1.1)


def test_an_activity_stopped_on_purpose_and_restarted_reports_no_gap():
    """``restart`` (a camera's acquisition started again): the pause is neither a gap nor late, and the window
    opens at the first tick after it; the totals go on."""
    monitor = RateMonitor("camera", 20.0)
    for k in range(11):
        monitor.tick(k * 0.05)
    monitor.report(0.5)
    monitor.restart()
    for k in range(11):
        monitor.tick(3.0 + k * 0.05)                  # 2.5 s later, at the rate again
    report = monitor.report()
    assert report.late == 0 and report.worst_gap_s == pytest.approx(0.05) and report.level == OK
    assert report.achieved_hz == pytest.approx(20.0) and monitor.total_ticks == 22
    without = RateMonitor("camera", 20.0)              # the same ticks without the restart: a late gap
    for t in [k * 0.05 for k in range(11)] + [3.0 + k * 0.05 for k in range(11)]:
        without.tick(t)
    assert without.report().late == 1


def test_values_round_trip_through_diagnostics_and_thresholds_are_checked():
    monitor = RateMonitor("bus cycle", 200.0, warn_fraction=0.8, error_fraction=0.4)
    for k in range(141):
        monitor.tick(k / 140)
    report = monitor.report(1.0)                       # 140 intervals in a second: 70 %, below the 80 % WARN
    assert report.level == WARN
    parsed = parse_rate_values({"mode": "real time", **report.values()})
    assert parsed == {"bus_cycle": {"configured_rate_hz": "200", "achieved_rate_hz": "140.00", "rate_fraction": "0.700",
                                    "worst_gap_ms": "7.14", "late": "0", "rate_level": "WARN"}}
    with pytest.raises(ValueError, match="error_fraction <= warn_fraction"):
        RateMonitor("x", 10.0, warn_fraction=0.4, error_fraction=0.5)
    with pytest.raises(ValueError, match="finite rate > 0"):
        monitor.set_rate(0.0)
