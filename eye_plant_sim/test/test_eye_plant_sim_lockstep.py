"""The plant's lockstep bookkeeping (no ROS): what the next tick waits for, in which order, and for how long."""

import math

import pytest

from eye_plant_sim.lockstep import DRIVER, REAL_TIME, Lockstep, names

TICK = 5_000_000


def test_a_tick_waits_for_the_motor_report_it_asked_for_and_only_that_one():
    lockstep = Lockstep(TICK, max_real_time_factor=math.inf)
    assert lockstep.blocker(0.0, frame_due=False) is None
    assert lockstep.request(0.0) == TICK
    assert lockstep.blocker(0.001, frame_due=False) == DRIVER
    assert not lockstep.report(2 * TICK) and lockstep.time_ns == 0       # a report for another time: not it
    assert lockstep.report(TICK) and lockstep.time_ns == TICK and lockstep.awaiting_ns is None
    lockstep.request(0.002)
    with pytest.raises(RuntimeError, match="awaits its motor report"):
        lockstep.request(0.003)


def test_gates_release_time_and_frame_consumers_hold_the_next_frame():
    lockstep = Lockstep(TICK, gates=("demo",), frame_consumers=("vision",), max_real_time_factor=math.inf)
    assert lockstep.blocker(0.0, frame_due=False) == "demo"              # nothing released yet
    lockstep.release("demo", 2 * TICK)
    assert lockstep.blocker(0.0, frame_due=True) == "vision"             # the consumer is not ready for frames
    lockstep.frame_done("vision", 0)                                      # ready
    assert lockstep.blocker(0.0, frame_due=True) is None
    lockstep.report(lockstep.request(0.0))
    lockstep.frame_published(TICK)
    assert lockstep.blocker(0.0, frame_due=False) is None                 # no frame at the next tick: it may go
    assert lockstep.blocker(0.0, frame_due=True) == "vision"              # a frame would: the last is not processed
    lockstep.frame_done("vision", TICK)
    lockstep.report(lockstep.request(0.0))
    assert lockstep.blocker(0.0, frame_due=False) == "demo"               # released up to 2 ticks, and there now
    lockstep.release("demo", TICK)                                        # a release never goes back
    assert lockstep.released_ns["demo"] == 2 * TICK


def test_the_real_time_factor_caps_simulated_time_against_the_wall_clock():
    lockstep = Lockstep(TICK, max_real_time_factor=1.0)
    lockstep.report(lockstep.request(10.0))                              # the schedule starts at the first request
    assert lockstep.blocker(10.001, frame_due=False) == REAL_TIME
    assert lockstep.real_time_due_s() == pytest.approx(10.010)
    assert lockstep.blocker(10.010, frame_due=False) is None
    lockstep.report(lockstep.request(10.010))
    # Far behind the schedule (a stall): the schedule starts over instead of racing to catch up.
    assert lockstep.blocker(11.0, frame_due=False) is None
    lockstep.report(lockstep.request(11.0))
    assert lockstep.blocker(11.001, frame_due=False) == REAL_TIME


def test_waits_are_accounted_to_their_cause():
    lockstep = Lockstep(TICK, gates=("demo",), max_real_time_factor=math.inf)
    lockstep.blocker(0.0, frame_due=False)                                # waits for the gate from 0 s
    lockstep.release("demo", 10 * TICK)
    lockstep.blocker(0.5, frame_due=False)                                # free at 0.5 s
    lockstep.request(0.5)
    lockstep.blocker(0.5, frame_due=False)                                # the driver from 0.5 s
    assert lockstep.waiting_since(0.8) == (DRIVER, pytest.approx(0.3))
    assert lockstep.take_waits(0.8) == {"demo": pytest.approx(0.5), DRIVER: pytest.approx(0.3)}
    assert lockstep.waiting_since(1.0) == (DRIVER, pytest.approx(0.5))   # accounting does not restart the stall


def test_topic_lists_are_checked():
    assert names([" a ", "b"]) == ("a", "b")
    with pytest.raises(ValueError, match="listed twice"):
        names(["a", "a"])
    with pytest.raises(ValueError, match="empty"):
        names([""])
