"""The driver core on the in-process fake bus: bring-up, safety, faults, plans, reboot, latency timer."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from eye_dynamixel_driver import units
from eye_dynamixel_driver.control_table import HardwareError
from eye_dynamixel_driver.driver import (FAST_SYNC_READ_GIVE_UP, READ_FAILURE_COUNTS, ControlMode, DriverConfig,
                                         DriverError, DynamixelDriver)
from eye_dynamixel_driver.protocol import Instruction
from eye_dynamixel_driver.fake_bus import FakeBus, FaultInjection
from eye_dynamixel_driver.port import check_latency_timer, latency_timer_ms, open_port
from eye_dynamixel_driver.trajectory import MotorPlan, PlanError, plan_start

NAMES = ("MR", "LR", "SR", "IR", "SO", "IO")


def make_driver(bus: FakeBus, **config) -> DynamixelDriver:
    """A driver on ``bus``; the watchdog at its longest unless the test is about it (a loaded machine
    may pause a test process for more than 100 ms)."""
    config.setdefault("watchdog_s", 2.54)
    port = open_port("fake", 1_000_000, fake_bus=bus)
    return DynamixelDriver(port, DriverConfig(**config))


def cycle_until(driver: DynamixelDriver, condition, timeout_s: float = 30.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        state = driver.cycle()
        if state is not None and condition(state):
            return state
    raise TimeoutError("condition not reached")


def device_goals(bus: FakeBus) -> list[int]:
    return [device.get("goal_position") for device in bus.devices.values()]


def test_bring_up_configures_and_holds_the_present_position():
    start = np.array([0.3, -0.2, 0.1, 0.0, -0.4, 0.25])
    bus = FakeBus(baud_bps=1_000_000, initial_position_rad=start)
    driver = make_driver(bus, status_period_cycles=5)
    found = driver.bring_up()
    assert found == {i: (1030, 48) for i in range(1, 7)}
    for device in bus.devices.values():
        assert device.get("operating_mode") == 3 and device.get("return_delay_time") == 0
        assert device.torque_enabled and device.get("bus_watchdog") == 127  # 2.54 s
    assert device_goals(bus) == list(units.rad_to_position(start))
    for _ in range(50):
        state = driver.cycle()
    # No jump: still where the motors were.
    np.testing.assert_allclose(state.position_rad, start, atol=3 * units.RAD_PER_PULSE)
    assert not any(driver.counts[k] for k in READ_FAILURE_COUNTS if k != "rx_corrupt")


def test_bring_up_refuses_a_missing_or_foreign_motor():
    bus = FakeBus((1, 2, 3, 4, 5), baud_bps=1_000_000)
    with pytest.raises(DriverError, match="ID 6 .IO. does not answer"):
        make_driver(bus).bring_up()
    bus = FakeBus(baud_bps=1_000_000)
    bus.devices[4].set_present("model_number", 1020)  # an XM430-W350
    with pytest.raises(DriverError, match="ID 4 .IR. is model 1020"):
        make_driver(bus).bring_up()


def test_a_restarted_driver_picks_up_without_dropping_or_moving_the_load():
    bus = FakeBus(baud_bps=1_000_000, initial_position_rad=0.2)
    first = make_driver(bus)
    first.bring_up()
    first.command(NAMES, [0.5] * 6)
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline:  # until it has arrived and stopped
        state = first.cycle()
        if state is not None and abs(state.position_rad[0] - 0.5) < 0.01 and max(map(abs, state.velocity_rad_s)) == 0:
            break
    handover = first.cycle().position_rad
    # The first driver dies without shutting down; a second one takes over at once.
    second = make_driver(bus)
    torque_history = []
    original_write = bus.write

    def spy(data):
        taken = original_write(data)
        torque_history.append(all(d.torque_enabled for d in bus.devices.values()))
        return taken

    bus.write = spy
    second.bring_up()
    assert all(torque_history)  # EEPROM already right: the torque never went off
    for _ in range(30):
        state = second.cycle()
    np.testing.assert_allclose(state.position_rad, handover, atol=2 * units.RAD_PER_PULSE)


@pytest.mark.parametrize("names, positions, kind", [
    (NAMES, [0.1, math.nan, 0, 0, 0, 0], "rejected_not_finite"),
    (NAMES, [0.1, 0, math.inf, 0, 0, 0], "rejected_not_finite"),
    (NAMES, [0.1, 0.2], "rejected_wrong_length"),
    ((), [0.1] * 5, "rejected_wrong_length"),
    (("MR", "XX"), [0.1, 0.1], "rejected_unknown_joint"),
    (("MR", "MR"), [0.1, 0.2], "rejected_wrong_length"),
])
def test_bad_commands_never_reach_the_bus(names, positions, kind):
    bus = FakeBus(baud_bps=1_000_000)
    driver = make_driver(bus)
    driver.bring_up()
    driver.written_goals = []
    result = driver.command(names, positions)
    assert not result.accepted and result.problem
    assert driver.counts[kind] == 1
    for _ in range(20):
        driver.cycle()
    assert device_goals(bus) == [2048] * 6  # the hold value
    assert all(pulses == [2048] * 6 for _, pulses, _ in driver.written_goals)


def test_out_of_limit_commands_are_clamped_and_rate_limited():
    bus = FakeBus(baud_bps=1_000_000)
    driver = make_driver(bus, position_min_rad=-0.5, position_max_rad=0.5, max_velocity_rad_s=2.0)
    driver.bring_up()
    driver.written_goals = []
    result = driver.command(NAMES, [3.0, -3.0, 0.2, 0, 0, 0])
    assert result.accepted and len(result.clamped) == 2 and driver.counts["clamped"] == 2
    limit = units.rad_to_position(0.5)
    expected = [limit, 2 * 2048 - limit, units.rad_to_position(0.2)]
    cycle_until(driver, lambda state: device_goals(bus)[:3] == expected)
    writes = driver.written_goals
    for (t0, p0, _), (t1, p1, _) in zip(writes, writes[1:]):
        step = max(abs(a - b) for a, b in zip(p0, p1)) * units.RAD_PER_PULSE
        assert step <= 2.0 * (t1 - t0) + units.RAD_PER_PULSE  # max_velocity_rad_s, one pulse of rounding
        assert all(units.rad_to_position(-0.5) <= p <= limit for p in p1)


def test_current_based_position_mode_caps_the_goal_current():
    bus = FakeBus(baud_bps=1_000_000)
    driver = make_driver(bus, mode=ControlMode.CURRENT_BASED_POSITION, current_limit_a=0.23)
    driver.bring_up()
    assert all(d.get("operating_mode") == 5 for d in bus.devices.values())
    assert all(d.get("current_limit") == units.a_to_current(0.23) for d in bus.devices.values())
    result = driver.command(NAMES, [0.1] * 6, [0.1, 0.5, -0.2, 0.1, 0.1, 0.1])
    assert result.accepted and len(result.clamped) == 2  # 0.5 A above the cap, -0.2 A below 0
    expected = list(units.a_to_current(np.array([0.1, 0.23, 0.0, 0.1, 0.1, 0.1])))
    cycle_until(driver, lambda state: [d.get("goal_current") for d in bus.devices.values()] == expected)


def test_current_mode_drives_the_goal_current():
    """Current mode: the goal current is the command (clamped to +-Current Limit), rate-limited."""
    bus = FakeBus(baud_bps=1_000_000)
    driver = make_driver(bus, mode=ControlMode.CURRENT, current_limit_a=0.5, max_current_rate_a_s=10.0)
    driver.bring_up()
    assert all(d.get("operating_mode") == 0 for d in bus.devices.values())
    result = driver.command(NAMES, (), [0.2, -0.2, 0.9, 0.0, 0.0, 0.1])
    assert result.accepted and len(result.clamped) == 1
    assert not driver.command(NAMES, [0.1] * 6).accepted  # current mode needs the currents
    expected = list(units.a_to_current(np.array([0.2, -0.2, 0.5, 0.0, 0.0, 0.1])))
    cycle_until(driver, lambda state: [d.get("goal_current") for d in bus.devices.values()] == expected)
    # Free shafts under 0.2 A turn (0.26 N m > 0.02 N m friction); -0.2 A turns them the other way.
    state = cycle_until(driver, lambda state: state.velocity_rad_s[0] > 0.5 and state.velocity_rad_s[1] < -0.5)
    assert state.velocity_rad_s[3] == 0.0


@pytest.mark.slow
def test_fault_storm_ten_thousand_cycles():
    """1 % of replies dropped or corrupted: no crash, only commanded or hold goals, every fault seen.

    The bus and the driver share a clock that advances 1 ms per cycle (a 1 kHz loop), so the motor
    model simulates 10 s whatever the machine's load; the SDK's timeouts still run on the wall clock.
    """
    faults = FaultInjection(drop_reply=0.005, corrupt_reply=0.005, seed=11)
    clock = [0.0]
    bus = FakeBus(baud_bps=1_000_000, faults=faults, clock=lambda: clock[0])
    port = open_port("fake", 1_000_000, fake_bus=bus)
    driver = DynamixelDriver(port, DriverConfig(status_period_cycles=0), clock=lambda: clock[0])
    driver.bring_up()
    hold = units.rad_to_position(0.0)
    commanded = {hold}
    targets = np.linspace(-0.3, 0.3, 7)
    driver.written_goals = []
    unseen, failed_cycles = [], 0
    for cycle in range(10_000):
        if cycle % 500 == 0:
            target = float(targets[(cycle // 500) % len(targets)])
            driver.command(NAMES, [target] * 6)
            commanded.add(units.rad_to_position(target))
        injected_before = bus.fault_counts["drop"] + bus.fault_counts["corrupt"]
        failures_before = sum(driver.counts[k] for k in READ_FAILURE_COUNTS)
        clock[0] += 1e-3
        state = driver.cycle()
        faults_total = bus.fault_counts["drop"] + bus.fault_counts["corrupt"]
        failures = sum(driver.counts[k] for k in READ_FAILURE_COUNTS)
        if faults_total > injected_before and failures == failures_before:
            unseen.append(cycle)
        failed_cycles += state is None
    injected = bus.fault_counts["drop"] + bus.fault_counts["corrupt"]
    expected = 0.01 * bus.replies  # binomial: 1 % of the replies, within 4 standard deviations
    assert bus.replies >= 10_000 and abs(injected - expected) <= 4 * math.sqrt(expected)
    print(f"fault storm: {bus.replies} replies, injected {dict(bus.fault_counts)}, driver counts {dict(driver.counts)}")
    assert unseen == []  # every cycle with an injected fault counted a failed read
    assert failed_cycles <= 1  # with 2 retries, a cycle fails only if three reads in a row do
    assert driver.counts["cycle_read_failed"] == failed_cycles
    # Only goals on the rate-limited way between commanded values (or the hold value) were written.
    low, high = min(commanded), max(commanded)
    for _, pulses, _ in driver.written_goals:
        assert all(low <= p <= high for p in pulses)
    finals = {tuple(p) for _, p, _ in driver.written_goals[-100:]}
    assert finals == {(units.rad_to_position(float(targets[19 % 7])),) * 6}


def test_a_plan_is_followed_on_the_bus_within_a_millisecond():
    """The goal each Sync Write carries is the plan's value at the time the write reaches the bus."""
    bus = FakeBus(baud_bps=1_000_000, step_motors=False)  # timing only: the shafts need not move
    driver = make_driver(bus, max_velocity_rad_s=50.0, hardware_max_velocity_rad_s=50.0)  # frozen motors: timing only
    driver.bring_up()
    arrivals = []
    original_write = bus.write

    def record(data):
        now = time.monotonic()
        taken = original_write(data)
        if data[7] == 0x83:  # a Sync Write: the goals it carried are now in the registers
            arrivals.append((now, bus.devices[1].get("goal_position")))
        return taken

    bus.write = record
    start = time.monotonic() + 0.05
    ramp_rad_s = 3.0  # fast, so that a pulse of rounding is only 0.5 ms of plan time
    plan = MotorPlan.build(NAMES, start, [0.0, 0.4], [[0.0] * 6, [0.4 * ramp_rad_s] * 6], known_joints=NAMES)
    while time.monotonic() < plan.end_s + 0.05:
        sample = plan.sample(time.monotonic())
        if sample is not None:
            driver.command(plan.joint_names, sample[0])
        driver.cycle()
        time.sleep(0.002)
    errors_s = []
    for t, pulses in arrivals:
        rad = units.position_to_rad(pulses)
        if start + 0.01 < t < plan.end_s - 0.01:
            errors_s.append(t - (start + rad / ramp_rad_s))  # when the plan had this value
    assert len(errors_s) >= 10
    # Half a pulse of rounding, in time. The 95th percentile, because on this shared machine the OS
    # may preempt the process between sampling and writing (the benchmark reports the maximum).
    quantisation_s = units.RAD_PER_PULSE / ramp_rad_s / 2
    print(f"plan timing on the bus: {len(errors_s)} writes, |error| p95 {np.percentile(np.abs(errors_s), 95) * 1e3:.3f} "
          f"ms, max {np.max(np.abs(errors_s)) * 1e3:.3f} ms")
    assert np.percentile(np.abs(errors_s), 95) <= 1e-3 + quantisation_s


def test_firmware_without_fast_sync_read_falls_back_to_sync_read_for_good():
    """A bus whose devices answer Fast Sync Read with an Instruction Error, as older firmware does."""
    bus = FakeBus(baud_bps=1_000_000, unsupported_instructions={Instruction.FAST_SYNC_READ})
    driver = make_driver(bus, status_period_cycles=0)
    driver.bring_up()
    states = [driver.cycle() for _ in range(40)]
    assert all(state is not None for state in states)
    assert not driver.fast_sync_read_supported
    assert driver.counts["fast_sync_read_fallback"] == FAST_SYNC_READ_GIVE_UP


@pytest.mark.parametrize("device_id, kind", [(3, "rx_corrupt"), (6, "rx_implausible")])
def test_stuffed_fast_sync_read_replies_fall_back_to_sync_read(device_id, kind):
    """Present Current -1 then Present Velocity -3 put FF FF FD in the data, which the devices stuff.

    dynamixel-sdk 4.1.0 does not unstuff a Fast Sync Read: for a middle motor its ID check fails
    (corrupt), for the last one the values come out shifted (implausible). Either way the driver reads
    the true values with a Sync Read and keeps using Fast Sync Read.
    """
    bus = FakeBus(baud_bps=1_000_000, step_motors=False)
    driver = make_driver(bus, status_period_cycles=0)
    driver.bring_up()
    device = bus.devices[device_id]
    device.set_present("present_current", -1)
    device.set_present("present_velocity", -3)
    device.set_present("present_position", 2045)  # FD 07 00 00
    states = [driver.cycle() for _ in range(40)]
    row = device_id - 1
    for state in states:
        assert state.current_a[row] == pytest.approx(-units.A_PER_CURRENT_UNIT)
        assert state.velocity_rad_s[row] == pytest.approx(-3 * units.RAD_S_PER_VELOCITY_UNIT)
        assert state.position_rad[row] == pytest.approx(units.position_to_rad(2045))
    assert driver.counts[kind] == 40  # every Fast Sync Read, each followed by a good Sync Read
    assert driver.fast_sync_read_supported


def test_plans_are_validated():
    with pytest.raises(PlanError, match="strictly increasing"):
        MotorPlan.build(NAMES, 0.0, [0.0, 0.0], [[0.0] * 6] * 2)
    with pytest.raises(PlanError, match="finite"):
        MotorPlan.build(NAMES, 0.0, [0.0, 1.0], [[0.0] * 6, [math.nan] * 6])
    with pytest.raises(PlanError, match="6 positions"):
        MotorPlan.build(NAMES, 0.0, [0.0, 1.0], [[0.0] * 6, [0.0] * 5])
    with pytest.raises(PlanError, match="unknown joint"):
        MotorPlan.build(("MR", "ZZ"), 0.0, [0.0], [[0.0, 0.0]], known_joints=NAMES)
    plan = MotorPlan.build(("MR",), 10.0, [0.0, 1.0], [[0.0], [1.0]], velocities_rad_s=[[0.0], [0.0]])
    assert plan.sample(9.0) is None
    assert plan.sample(10.5)[0] == pytest.approx([0.5])  # Hermite with zero end velocities: symmetric
    assert plan.sample(12.0)[0] == [1.0]


def test_a_plan_whose_first_point_is_late_ramps_from_the_present_goals():
    """As ROS trajectory controllers do: a point at the start with the present goals (in the plan's joint
    order), zero velocities, the first point's currents; a plan starting at its first point is kept as sent."""
    goals = {"MR": 0.1, "LR": -0.2}
    plan = MotorPlan.build(("LR", "MR"), 5.0, [0.5, 1.0], [[0.3, 0.4], [0.5, 0.6]], [[1.0, 1.0], [0.0, 0.0]],
                           [[0.2, 0.3], [0.2, 0.3]], known_joints=NAMES, ramp_from_rad=goals)
    assert plan.times_s == (0.0, 0.5, 1.0)
    assert plan.positions_rad[0] == (-0.2, 0.1)
    assert plan.velocities_rad_s[0] == (0.0, 0.0) and plan.currents_a[0] == (0.2, 0.3)
    assert plan.sample(5.0)[0] == pytest.approx([-0.2, 0.1])
    kept = MotorPlan.build(("MR",), 5.0, [0.0, 1.0], [[0.3], [0.5]], ramp_from_rad=goals)
    assert kept.times_s == (0.0, 1.0) and kept.positions_rad[0] == (0.3,)
    with pytest.raises(PlanError, match="unknown joint"):
        MotorPlan.build(("MR", "ZZ"), 5.0, [0.5], [[0.0, 0.0]], known_joints=NAMES, ramp_from_rad=goals)


def test_overload_is_decoded_latched_and_cleared_only_by_reboot_and_reset():
    """Overload: the motor's firmware cuts its torque; the driver latches the fault and holds. A reboot clears
    the motor's error but the torque stays off until the operator resets the fault (issue 12)."""
    bus = FakeBus(baud_bps=1_000_000)
    driver = make_driver(bus, status_period_cycles=1)
    driver.bring_up()
    bus.devices[3].raise_hardware_error(HardwareError.OVERLOAD)
    for _ in range(4):
        driver.cycle()
    assert driver.status[3].hardware_errors == ["overload"]
    assert driver.counts["hardware_error"] == 1 and driver.fault.kind == "hardware_error"
    assert not bus.devices[3].torque_enabled
    with pytest.raises(DriverError, match="ID 3 .* still reports overload"):
        driver.reset_fault()
    driver.reboot([3])
    assert not bus.devices[3].torque_enabled and bus.devices[3].get("hardware_error_status") == 0
    assert bus.devices[3].get("return_delay_time") == 0  # reconfigured
    assert driver.reset_fault() == "cleared hardware_error; torque on at the present positions"
    assert all(d.torque_enabled for d in bus.devices.values()) and driver.fault is None
    for _ in range(4):
        driver.cycle()
    assert driver.status[3].hardware_errors == []


def test_a_tripped_watchdog_after_a_host_stall_is_cleared_and_motion_resumes():
    """On a shared clock (1 ms per cycle), so that the only stall is the one the test makes."""
    clock = [0.0]
    bus = FakeBus(baud_bps=1_000_000, clock=lambda: clock[0])
    port = open_port("fake", 1_000_000, fake_bus=bus)
    driver = DynamixelDriver(port, DriverConfig(status_period_cycles=1, watchdog_s=0.04), clock=lambda: clock[0])
    driver.bring_up()
    clock[0] += 0.05  # the host stalls for 50 ms
    bus.advance()
    assert all(d.watchdog_tripped for d in bus.devices.values())
    driver.command(NAMES, [0.2] * 6)
    for _ in range(10):
        clock[0] += 1e-3
        driver.cycle()
    assert driver.counts["watchdog_trip"] == 6
    assert all(d.get("bus_watchdog") == 2 for d in bus.devices.values())  # cleared and re-armed, 40 ms
    for _ in range(300):
        clock[0] += 1e-3
        state = driver.cycle()
    assert min(state.position_rad) > 0.05  # moving towards the command again


def test_bring_up_does_not_reboot_a_motor_left_in_shutdown_unless_asked():
    """No automatic reboot of a motor in overload or overheating: the driver comes up with the torque off and
    the fault latched, naming the motor; ``reboot_at_bring_up`` is the operator's explicit request."""
    bus = FakeBus(baud_bps=1_000_000)
    bus.devices[5].raise_hardware_error(HardwareError.OVERHEATING)
    driver = make_driver(bus)
    driver.bring_up()
    assert driver.counts["reboot_at_bring_up"] == 0 and driver.counts["reboot"] == 0
    assert driver.fault.kind == "hardware_error" and driver.fault.ids == (5,) and "SO" in driver.fault.message
    assert not any(d.torque_enabled for d in bus.devices.values())
    assert not driver.command(NAMES, [0.1] * 6).accepted and driver.counts["rejected_faulted"] == 1
    asked = FakeBus(baud_bps=1_000_000)
    asked.devices[5].raise_hardware_error(HardwareError.OVERHEATING)
    driver = make_driver(asked, reboot_at_bring_up=True)
    driver.bring_up()
    assert driver.counts["reboot_at_bring_up"] == 1 and driver.fault is None
    assert all(d.torque_enabled and d.get("hardware_error_status") == 0 for d in asked.devices.values())


def test_shutdown_turns_the_torque_off_and_disarms_the_watchdog():
    bus = FakeBus(baud_bps=1_000_000)
    driver = make_driver(bus)
    driver.bring_up()
    driver.cycle()
    driver.shutdown()
    assert not any(d.torque_enabled for d in bus.devices.values())
    assert all(d.get("bus_watchdog") == 0 for d in bus.devices.values())


def test_latency_timer_is_read_from_sysfs_and_warned_about_once(tmp_path):
    device = tmp_path / "ttyUSB7"
    device.mkdir()
    (device / "latency_timer").write_text("16\n")
    warnings = []
    assert latency_timer_ms("/dev/ttyUSB7", tmp_path) == 16
    assert check_latency_timer("/dev/ttyUSB7", warnings.append, tmp_path) == 16
    assert check_latency_timer("/dev/ttyUSB7", warnings.append, tmp_path) == 16
    assert len(warnings) == 1 and "16 ms" in warnings[0] and "echo 1" in warnings[0]
    (device / "latency_timer").write_text("1\n")
    assert check_latency_timer("/dev/ttyUSB7", warnings.append, tmp_path) == 1 and len(warnings) == 1
    assert latency_timer_ms("/dev/pts/3", tmp_path) is None  # a pty has none


def test_config_is_validated():
    with pytest.raises(ValueError, match="ids"):
        DriverConfig(ids=(1, 1, 2, 3, 4, 5))
    with pytest.raises(ValueError, match="position limits"):
        DriverConfig(position_min_rad=0.5, position_max_rad=0.1)
    with pytest.raises(ValueError, match="watchdog"):
        DriverConfig(watchdog_s=5.0)


def test_a_plans_stamp_is_judged_against_the_clock():
    """Tolerances 0.1 s late, 10 s ahead, at t = 100 s: unstamped starts now; late within the tolerance starts
    part-way; beyond either bound the plan is to be refused."""
    judge = lambda stamp: plan_start(stamp, 100.0, 0.1, 10.0)
    assert judge(0.0) == (100.0, "unstamped")
    assert judge(100.5) == (100.5, "on_time")
    assert judge(100.0) == (100.0, "late") and judge(99.95) == (99.95, "late")
    assert judge(99.8)[1] == "stale" and judge(1.0)[1] == "stale"
    assert judge(110.5)[1] == "ahead" and judge(109.5)[1] == "on_time"
