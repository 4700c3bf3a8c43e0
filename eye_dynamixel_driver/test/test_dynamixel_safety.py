"""Issue 12 on the fake bus, in process and over the pty: the tension cap and monitor, the coordinated
fault reaction, the operator's reset, a silent motor, a lost port, partial torque failures, firmware
settings, the goal's step and acceleration limits, and the 10,000-cycle fault storm.

Times are measured on the driver's clock; the fault-timing tests run on the wall clock (the real cycle),
the others on an emulated clock shared by the driver and the bus, which advances one cycle at a time and by
the SDK's timeouts (so a loaded machine changes nothing, and a lost reply costs no wall time).
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import pytest

from eye_description.description import load_description
from eye_description.frames import MUSCLES
from eye_dynamixel_driver import units
from eye_dynamixel_driver.control_table import HardwareError
from eye_dynamixel_driver.driver import SILENT_PROBE_CYCLES, DriverConfig, DriverError, DynamixelDriver
from eye_dynamixel_driver.fake_bus import EmulatedClock, FakeBus, FaultInjection
from eye_dynamixel_driver.port import open_port
from eye_dynamixel_driver.pty_bridge import PtyBridge
from eye_dynamixel_driver.safety import TensionLimits
from eye_dynamixel_driver.trajectory import MAX_DURATION_S, MAX_POINTS, MotorPlan, PlanError
from eye_plant_sim.dynamics import EyeModel, step

DESCRIPTION = load_description(with_camera=False)
PERIOD_S = 0.005  # the node's default 200 Hz cycle
REACTION_BUDGET_S = 0.020  # issue 12: detection and reaction within 20 ms of the error on the bus


def robot_config(**overrides) -> DriverConfig:
    """The robot's configuration from the description (mode 5, 0.6 A cap, tension monitor); the fake bus is
    factory-fresh, so the firmware settings are written; the watchdog at its longest (a loaded machine)."""
    overrides.setdefault("write_firmware_settings", True)
    overrides.setdefault("watchdog_s", 2.54)
    return DriverConfig.from_description(DESCRIPTION, **overrides)


def fake_driver(clock=None, bus=None, **overrides):
    bus = bus or FakeBus(baud_bps=1_000_000, clock=clock or time.monotonic)
    port = open_port("fake", 1_000_000, fake_bus=bus)
    driver = DynamixelDriver(port, robot_config(**overrides), clock=clock or time.monotonic)
    return bus, port, driver


class CoupledEye:
    """The plant's six-cable eye on the fake bus: each cable's tension loads its motor (tension x spindle radius)
    and the eye turns with the motors' spindles, integrated at 1 ms (as eye_controller.execution does)."""

    def __init__(self, bus: FakeBus, description=DESCRIPTION):
        self.bus = bus
        self.model = EyeModel.from_description(description)
        self.rotation, self.omega = np.eye(3), np.zeros(3)
        self.tensions = self.model.tensions(self.rotation, bus.motors.position_rad)
        self.peak = self.tensions.copy()

    def advance(self, seconds: float) -> None:
        for _ in range(round(seconds / 1e-3)):
            motors = np.asarray(self.bus.motors.position_rad, float)
            self.tensions = self.model.tensions(self.rotation, motors)
            self.peak = np.maximum(self.peak, self.tensions)
            self.bus.set_load_torque(self.tensions * self.model.spindle_radius_m)
            self.rotation, self.omega, _ = step(self.model, self.rotation, self.omega, motors, 1e-3)


def stiff_cables(factor: float):
    """The robot with cables ``factor`` times stiffer than described (a stiffness nobody has measured)."""
    return dataclasses.replace(DESCRIPTION, cables=dataclasses.replace(
        DESCRIPTION.cables, stiffness_n_per_m=DESCRIPTION.cables.stiffness_n_per_m * factor))


def run_coupled(driver, bus, eye, clock, seconds, command=None):
    for _ in range(round(seconds / PERIOD_S)):
        if command is not None:
            driver.command(MUSCLES, command)
        clock.now += PERIOD_S
        driver.cycle()
        eye.advance(PERIOD_S)


@pytest.mark.parametrize("monitor", [True, False], ids=["monitored", "firmware_cap_only"])
def test_a_command_that_would_over_tension_a_cable_is_caught(monitor):
    """MR and LR wound against each other on a robot whose cables are 4x stiffer than described: 1.5 rad of
    winding would pull 48 N. The software monitor stops it with the peak (the plant's true tension) at most
    110 % of the 20 N maximum; without it, the firmware's 0.6 A cap alone holds it below the 60 N break."""
    clock = EmulatedClock()
    overrides = {} if monitor else {"tension_limits": None}
    bus, _, driver = fake_driver(clock, **overrides)
    driver.bring_up()
    eye = CoupledEye(bus, stiff_cables(4.0))
    run_coupled(driver, bus, eye, clock, 0.15)  # settle at the pretension (the eye's speed is below 0.1°/s by then)
    command = [1.5, 1.5, 0.0, 0.0, 0.0, 0.0]
    # 0.6 s: the peak comes within 0.3 s in either case (the hold, or the stall at the 0.6 A cap), then stays.
    run_coupled(driver, bus, eye, clock, 0.6, command)
    peak = eye.peak.max()
    print(f"over-tension ({'monitored' if monitor else 'firmware cap only'}): peak {peak:.1f} N, "
          f"fault {driver.fault.kind if driver.fault else None}")
    if monitor:
        assert driver.fault is not None and driver.fault.kind == "over_tension"
        assert set(driver.fault.ids) <= {1, 2} and ("cable MR" in driver.fault.message or "cable LR" in driver.fault.message)
        assert peak <= 1.1 * DESCRIPTION.cables.max_tension_n
        assert not driver.command(MUSCLES, [0.0] * 6).accepted  # latched: the operator resets
    else:
        assert driver.fault is None
        assert 1.5 * DESCRIPTION.cables.max_tension_n < peak < DESCRIPTION.cables.breaking_tension_n


def test_slack_is_latched_after_the_set_time_only_while_the_spindle_turns():
    """On the monitor's own torque balance (its weak point: the fake-bus scenario is open, README): a spindle
    paying out at 2 rad/s behind a goal written each cycle, whose mean current balances friction alone (no cable
    load), reads ~0 N; after 0.2 s below 0.5 N it is slack. At rest the same reading says nothing (the dry
    friction hides 1.3 N). The readings are what a position loop gives one reading a cycle, taken before each
    cycle's goal acts: the last control period's current, below the interval's mean by the sawtooth's half."""
    from eye_dynamixel_driver.safety import TensionModel, TensionMonitor

    model = TensionModel.from_description(DESCRIPTION)
    limits = TensionLimits.from_description(DESCRIPTION)
    paying_out = -2.0
    free_current = (model.viscous_friction_n_m_s * paying_out - model.coulomb_friction_n_m) / model.torque_constant_n_m_per_a
    sawtooth_half = model.position_gain_a_per_rad * paying_out * (PERIOD_S - model.control_period_s) / 2
    three_newtons = 3.0 * model.spindle_radius_m / model.torque_constant_n_m_per_a
    for velocity, current, slack_expected in ((paying_out, free_current, True), (0.0, 0.0, False),
                                              (paying_out, free_current + three_newtons, False)):
        monitor = TensionMonitor(model, limits)
        found = []
        for k in range(61):  # 0.3 s at 200 Hz
            t, position = k * PERIOD_S, velocity * k * PERIOD_S
            found += [(k, kind) for _, kind, _ in monitor.update(t, [current - sawtooth_half * (velocity != 0.0)],
                                                                 [velocity], [position], ["MR"])]
            monitor.goals_written(t, [position + velocity * PERIOD_S], [DESCRIPTION.safety.current_limit_a])
        if slack_expected:
            assert found and found[0][1] == "slack" and found[0][0] * PERIOD_S > limits.slack_time_s
            assert abs(monitor.filtered_n[0]) < 0.1
        else:
            assert found == []


@pytest.mark.parametrize("wire_timing", [False, True], ids=["reads_at_the_cycle", "reads_after_the_wire"])
def test_the_tension_monitor_reads_the_cables_load_through_the_motor_current(wire_timing):
    """On the coupled eye, through a move of every spindle (the driver's goal ramps at up to 7.9 rad/s) and at
    rest after it, the estimate is the cables' tension within what the dry friction hides: ±τc / r (1.3 N) at
    rest, twice that where a spindle reverses within an interval (the friction's sign changes in it), and one
    Present Current unit (2.69 mA, 0.23 N). Readings at the cycle's own instant (the lockstep graph's order),
    and, with wire timing, after the goals' and the request's bytes (a real bus's order: the motors answer
    with their last control period as the request arrives)."""
    clock = EmulatedClock()
    bus, _, driver = fake_driver(clock, FakeBus(baud_bps=1_000_000, clock=clock, wire_timing=wire_timing))
    driver.bring_up()
    eye = CoupledEye(bus)
    run_coupled(driver, bus, eye, clock, 0.1)  # the servo takes up the pretension
    model = driver.config.tension_model
    current_unit_n = units.A_PER_CURRENT_UNIT * model.torque_constant_n_m_per_a / model.spindle_radius_m
    errors = []
    for _ in range(round(0.55 / PERIOD_S)):  # 0.3 s moving to the command and settling, then 0.25 s at rest
        if len(errors) < round(0.3 / PERIOD_S):
            driver.command(MUSCLES, [0.3, -0.3, 0.2, -0.2, 0.1, -0.1])
        clock.now += PERIOD_S
        driver.cycle()
        eye.advance(PERIOD_S)
        errors.append(np.abs(driver.tension_monitor.filtered_n - eye.tensions))
    assert driver.fault is None
    assert np.max(errors) <= 2 * model.rest_uncertainty_n + current_unit_n, np.max(errors, axis=1)
    estimate = np.array(driver.last_state.tension_n)
    assert np.all(np.abs(estimate - eye.tensions) <= model.rest_uncertainty_n + current_unit_n)


def wall_clock_cycles(driver, seconds, on_cycle=None):
    """Cycle at 200 Hz on the wall clock; ``on_cycle(t)`` before each."""
    end = time.monotonic() + seconds
    next_cycle = time.monotonic()
    while time.monotonic() < end:
        if on_cycle is not None:
            on_cycle(time.monotonic())
        driver.cycle()
        next_cycle += PERIOD_S
        time.sleep(max(0.0, next_cycle - time.monotonic()))


INJECT_AFTER_S = 0.05
"""How far into its 1 s plan the overload is raised (10 cycles: the plan is under way)."""
CYCLES_AFTER_S = 0.15
"""How long the cycles go on after it: the reaction comes within a cycle or two, then the holds are checked."""


def overload_during_a_plan(driver, inject) -> float:
    """A 1 s plan runs; ``inject()`` raises an overload on motor 3 ``INJECT_AFTER_S`` into it, and the cycles go on
    ``CYCLES_AFTER_S`` after. Returns when ``inject`` returned; the goals written are in ``driver.written_goals``."""
    plan = MotorPlan.build(MUSCLES, time.monotonic() + 0.05, [0.0, 1.0], [[0.0] * 6, [0.4] * 6], known_joints=MUSCLES)
    injected = []

    def run_plan(t):
        sample = plan.sample(t)
        if sample is not None and driver.fault is None:
            driver.command(MUSCLES, sample[0])
        if not injected and t >= plan.start_s + INJECT_AFTER_S:
            inject()
            injected.append(time.monotonic())

    driver.written_goals = []
    wall_clock_cycles(driver, 0.05 + INJECT_AFTER_S + CYCLES_AFTER_S, run_plan)
    return injected[0]


def hardware_error_during_a_plan(driver, bus):
    """:func:`overload_during_a_plan` in process. Returns (error time, goals written after)."""
    injected = overload_during_a_plan(driver, lambda: bus.devices[3].raise_hardware_error(HardwareError.OVERLOAD))
    return injected, [(t, p) for t, p, _ in driver.written_goals if t > injected]


def check_coordinated_reaction(driver, devices, injected_s, goals_after):
    """Returns (detection, reaction) delays, s, from the error's appearance on the bus."""
    fault = driver.fault
    assert fault is not None and fault.kind == "hardware_error" and fault.ids == (3,)
    assert "cable SR" in fault.message and "overload" in fault.message
    detection, reaction = fault.detected_s - injected_s, fault.reacted_s - injected_s
    print(f"hardware error: detected after {detection * 1e3:.1f} ms, reaction on the bus after {reaction * 1e3:.1f} ms")
    assert 0.0 <= detection <= reaction
    assert not devices[3].torque_enabled and all(devices[i].torque_enabled for i in (1, 2, 4, 5, 6))
    held = [p for t, p in goals_after if t >= fault.reacted_s]
    assert held and all(p == held[0] for p in held)  # the plan stopped on all six: one hold value each
    present = [d.get("present_position") for d in devices.values()]
    for row in (0, 1, 3, 4, 5):  # the others hold where they are (the motors are frozen: where they started)
        assert held[0][row] == present[row]
    assert not driver.command(MUSCLES, [0.0] * 6).accepted
    return detection, reaction


def recover_from_overload(driver, devices):
    with pytest.raises(DriverError, match="still reports overload"):
        driver.reset_fault()
    driver.reboot([3])
    assert driver.fault is not None and not devices[3].torque_enabled  # a reboot does not clear the latch
    assert "torque on" in driver.reset_fault() and all(d.torque_enabled for d in devices.values())
    assert driver.command(MUSCLES, [0.0] * 6).accepted


def check_timing(delays):
    """The budget holds in the median of the trials: on this shared 2-core machine the scheduler may preempt a
    process for a cycle or more (the README's table gives every trial, with the load)."""
    detections, reactions = zip(*delays)
    assert np.median(reactions) <= REACTION_BUDGET_S, delays


def test_a_hardware_error_during_a_plan_stops_it_holds_the_others_and_latches():
    """On the wall clock, with the fake motors frozen (``step_motors=False``): the motor model's CPU cost on a
    loaded machine would otherwise set the cycle time; the protocol, the registers and the timing are real."""
    bus, _, driver = fake_driver(bus=FakeBus(baud_bps=1_000_000, step_motors=False))
    driver.bring_up()
    delays = []
    for trial in range(3):
        injected, goals_after = hardware_error_during_a_plan(driver, bus)
        delays.append(check_coordinated_reaction(driver, bus.devices, injected, goals_after))
        if trial == 0:
            with pytest.raises(DriverError, match="reboot refused: a plan is running"):
                driver.reboot([3], plan_running=True)
        recover_from_overload(driver, bus.devices)
    check_timing(delays)


@pytest.fixture
def pty_bus(request):
    bus = FakeBus(baud_bps=1_000_000, step_motors=getattr(request, "param", True))
    bridge = PtyBridge(bus).start()
    yield bus, bridge
    bridge.close()


def pty_driver(bridge, **overrides):
    port = open_port(bridge.link, 1_000_000)
    return port, DynamixelDriver(port, robot_config(**overrides))


@pytest.fixture
def pty_process(tmp_path):
    """``eye-bus fake --pty --link --signal-faults 3`` in a process of its own, as the sim_pty profile runs it:
    ``(process, link path, stderr log)``."""
    import subprocess
    import sys
    from pathlib import Path

    log = open(tmp_path / "eye-bus.err", "w+")
    process = subprocess.Popen([str(Path(sys.executable).parent / "eye-bus"), "fake", "--pty", "--baud", "1000000",
                                "--link", "--signal-faults", "3"], stdout=subprocess.PIPE, stderr=log, text=True)
    link = process.stdout.readline().strip()
    yield process, link, log
    process.terminate()
    process.wait(timeout=10)
    log.close()


def injected_at(log, what: str) -> float:
    """The CLOCK_MONOTONIC stamp of the eye-bus event containing ``what`` (the same clock as time.monotonic)."""
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        log.seek(0)
        for line in log.read().splitlines():
            if what in line:
                return float(line.split()[0])
        time.sleep(0.01)
    raise TimeoutError(what)


def test_over_the_pty_a_hardware_error_during_a_plan_gets_the_same_reaction(pty_process):
    """The fake bus in its own process (its motors stepping there), the overload raised by a signal at a time
    the bus logs on CLOCK_MONOTONIC: detection and reaction measured across the pty. The 20 ms budget is checked
    in process (above); here a pty transaction on this loaded 2-core machine takes milliseconds and the cycle
    falls behind its 5 ms, so the check is that the first cycle after the error sees it and reacts at once."""
    import os
    import signal

    process, link, log = pty_process
    port = open_port(link, 1_000_000)
    # No tension monitor here: eye-bus's motors are unloaded and run in slow motion on a loaded machine (their
    # time is not the wall clock the readings are stamped with), which the torque balance cannot know.
    driver = DynamixelDriver(port, robot_config(tension_limits=None))
    driver.bring_up()
    delays = []
    for trial in range(3):
        overload_during_a_plan(driver, lambda: os.kill(process.pid, signal.SIGUSR1))
        log.seek(0)
        injected = [float(line.split()[0]) for line in log.read().splitlines() if "overload raised" in line][trial]
        goals_after = [(t, p) for t, p, _ in driver.written_goals if t > injected]
        fault = driver.fault
        assert fault is not None and fault.kind == "hardware_error" and fault.ids == (3,) and "cable SR" in fault.message
        detection, reaction = fault.detected_s - injected, fault.reacted_s - injected
        # The cycles' own goal writes (the reaction's hold write, between detection and reaction, is not one).
        starts = [t for t, _, _ in driver.written_goals if not fault.detected_s <= t <= fault.reacted_s]
        cycle_s = float(np.median(np.diff(starts[:40])))
        print(f"hardware error over the pty: detected after {detection * 1e3:.1f} ms, reaction after "
              f"{reaction * 1e3:.1f} ms (cycles of {cycle_s * 1e3:.1f} ms)")
        assert 0.0 <= detection <= reaction
        # Seen by the first cycle that started after the error, and answered in that same cycle.
        later = [t for t in starts if t > injected]
        assert len(later) >= 2 and fault.reacted_s <= later[1]
        held = [p for t, p in goals_after if t >= fault.reacted_s]
        assert held and all(p == held[0] for p in held)
        assert not driver.command(MUSCLES, [0.0] * 6).accepted
        delays.append((detection, reaction))
        with pytest.raises(DriverError, match="still reports overload"):
            driver.reset_fault()
        driver.reboot([3])
        assert "torque on" in driver.reset_fault()
    driver.shutdown()


def silent_motor(driver, bus, cycles_silent, tick):
    bus.faults.mute_ids = frozenset({4})
    states = [tick() for _ in range(cycles_silent)]
    bus.faults.mute_ids = frozenset()
    return states


def check_silent_motor(driver, states):
    misses = driver.config.silent_misses
    assert states[0] is None  # the first cycle without a reply counts as noise: no state, the group is tried again
    for state in states[1:]:
        assert state is not None and state.silent_ids == (4,)
        assert math.isnan(state.position_rad[3]) and all(math.isfinite(state.position_rad[r]) for r in (0, 1, 2, 4, 5))
    assert driver.fault is not None and driver.fault.kind == "silent_motor" and driver.fault.ids == (4,)
    assert "cable IR" in driver.fault.message and driver.counts["silent_reads"] >= misses


def brought_up_driver_ticking():
    """A brought-up driver on the emulated fake bus, and ``tick()``: one bus cycle a driver period later."""
    clock = EmulatedClock()
    bus, _, driver = fake_driver(clock)
    driver.bring_up()

    def tick():
        clock.now += PERIOD_S
        return driver.cycle()
    return bus, driver, tick


def test_a_silent_motor_does_not_blind_the_driver_to_the_others():
    bus, driver, tick = brought_up_driver_ticking()
    states = silent_motor(driver, bus, driver.config.silent_misses + 3, tick)
    check_silent_motor(driver, states)
    for _ in range(25):  # it answers again: flagged no more, but the fault stays until the operator resets it
        state = tick()
    assert state.silent_ids == () and driver.fault.kind == "silent_motor"
    assert "cleared silent_motor" in driver.reset_fault()


def test_a_motor_falling_silent_stops_the_winding_while_the_monitor_cannot_see_every_cable():
    """MR and LR wound against each other on the 4x stiffer robot (as above); 50 ms in, IR falls silent. Its
    misses cost the SDK's packet timeouts, so its fault latches about half a second later, and until then no
    full reading comes: the goals hold meanwhile, so the peak stays below the maximum (winding on blind, it
    reached 1.6x the maximum)."""
    clock = EmulatedClock()
    bus, _, driver = fake_driver(clock)
    driver.bring_up()
    eye = CoupledEye(bus, stiff_cables(4.0))
    run_coupled(driver, bus, eye, clock, 0.15)
    command = [1.5, 1.5, 0.0, 0.0, 0.0, 0.0]
    run_coupled(driver, bus, eye, clock, 0.05, command)
    assert driver.fault is None
    bus.faults.mute_ids = frozenset({4})
    start = clock.now
    while driver.fault is None and clock.now - start < 2.0:
        driver.command(MUSCLES, command)
        before = clock.now
        clock.now += PERIOD_S
        driver.cycle()
        eye.advance(round((clock.now - before) / 1e-3) * 1e-3)  # the SDK's timeouts pass on the bus's clock too
    assert driver.fault is not None and driver.fault.kind == "silent_motor" and clock.now - start > 0.3
    assert eye.peak.max() < DESCRIPTION.cables.max_tension_n


def test_a_latched_fault_refuses_torque_on_and_a_second_silent_motor_latches_once():
    """While a fault is latched only the operator's reset turns the torque on; a motor falling silent then is
    reacted to once (torque off, in the fault history), not again on every cycle."""
    bus, driver, tick = brought_up_driver_ticking()
    check_silent_motor(driver, silent_motor(driver, bus, driver.config.silent_misses + 3, tick))
    with pytest.raises(DriverError, match="torque on refused: a silent_motor fault is latched"):
        driver.set_torque(True)
    before = len(driver.fault_history)
    bus.faults.mute_ids = frozenset({2})
    for _ in range((driver.config.silent_misses + 2) * SILENT_PROBE_CYCLES):  # probed every SILENT_PROBE_CYCLES
        tick()
    bus.faults.mute_ids = frozenset()
    assert [fault.ids for fault in driver.fault_history[before:]] == [(2,)]
    assert driver.fault.ids == (4,)                      # the first fault stays the latched one
    for _ in range(25):
        tick()
    assert "torque on" in driver.reset_fault() and driver.torque_enabled


def test_over_the_pty_a_silent_motor_is_read_around(pty_bus):
    bus, bridge = pty_bus
    port, driver = pty_driver(bridge)
    driver.bring_up()
    check_silent_motor(driver, silent_motor(driver, bus, driver.config.silent_misses + 3, driver.cycle))
    driver.shutdown()


def test_a_lost_port_latches_a_fault_and_reconnects_with_back_off():
    clock = EmulatedClock()
    bus, port, driver = fake_driver(clock)
    driver.bring_up()
    for _ in range(5):
        clock.now += PERIOD_S
        driver.cycle()
    port.unplug()
    attempts = []
    for _ in range(round(2.0 / PERIOD_S)):  # two seconds unplugged: no exception, back-off 0.1, 0.2, 0.4, 0.8 s
        clock.now += PERIOD_S
        assert driver.cycle() is None
        attempts.append(driver.counts["reconnect_failed"])
    assert driver.fault.kind == "port_lost" and "fake" in driver.fault.message
    assert 3 <= driver.counts["reconnect_failed"] <= 5  # doubling, not every cycle
    port.replug()
    clock.now += 2.0
    driver.cycle()
    assert driver.port_ok and driver.counts["reconnect"] == 1
    assert driver.motor_torque == {i: True for i in range(1, 7)}  # read back from the motors
    assert driver.cycle() is not None and driver.fault.kind == "port_lost"  # still latched: holding
    assert driver.reset_fault().startswith("cleared port_lost")
    port.unplug()
    driver.shutdown()  # clean-up on a lost port logs, never raises


def test_over_the_pty_an_unplugged_adapter_is_survived_and_reconnected(pty_bus):
    bus, bridge = pty_bus
    port, driver = pty_driver(bridge)
    driver.bring_up()
    for _ in range(5):
        driver.cycle()
    bridge.unplug()
    deadline = time.monotonic() + 10.0
    while driver.port_ok and time.monotonic() < deadline:
        driver.cycle()
    assert driver.fault is not None and driver.fault.kind == "port_lost" and bridge.link in driver.fault.message
    for _ in range(20):
        assert driver.cycle() is None
    bridge.replug()
    while not driver.port_ok and time.monotonic() < deadline + 10.0:
        driver.cycle()
        time.sleep(0.01)
    assert driver.port_ok and all(driver.motor_torque.values())
    assert driver.reset_fault().startswith("cleared port_lost")
    assert driver.cycle() is not None
    driver.shutdown()


def test_a_partial_torque_off_leaves_the_watchdog_armed_where_torque_may_be_on():
    """Motor 2 obeys writes but never answers (a broken return line): its torque-off cannot be confirmed, so the
    driver's view keeps it on and shutdown leaves its watchdog armed; the others read back off and are disarmed."""
    bus, _, driver = fake_driver(EmulatedClock())  # its unanswered reads cost the SDK's timeouts in emulated time
    driver.bring_up()
    bus.faults.mute_ids = frozenset({2})
    with pytest.raises(DriverError, match=r"torque still on, or unknown, for IDs \[2\]"):
        driver.set_torque(False)
    assert driver.motor_torque == {1: False, 2: True, 3: False, 4: False, 5: False, 6: False}
    driver.shutdown()
    assert bus.devices[2].get("bus_watchdog") == 127 and all(bus.devices[i].get("bus_watchdog") == 0 for i in (1, 3, 4, 5, 6))


def test_firmware_safety_settings_are_checked_and_written_only_when_asked():
    bus = FakeBus(baud_bps=1_000_000)  # factory settings: position mode, Current Limit 1193, limits 0..4095
    driver = DynamixelDriver(open_port("fake", 1_000_000, fake_bus=bus), robot_config(write_firmware_settings=False))
    with pytest.raises(DriverError, match=r"ID 1 \(MR\): operating_mode 3 \(want 5\).*current_limit 1193 \(want 223\)"):
        driver.bring_up()
    assert not any(d.torque_enabled for d in bus.devices.values())
    driver = DynamixelDriver(open_port("fake", 1_000_000, fake_bus=bus), robot_config(write_firmware_settings=True))
    driver.bring_up()
    for device in bus.devices.values():
        assert device.get("operating_mode") == 5 and device.get("current_limit") == 223
        assert device.get("position_d_gain") == DESCRIPTION.safety.position_d_gain and device.torque_enabled
    assert driver.counts["firmware_settings_written"] == 6


def test_after_a_host_stall_the_goal_does_not_leap_and_it_accelerates_within_its_limit():
    clock = EmulatedClock()
    bus, _, driver = fake_driver(clock)
    driver.bring_up()
    driver.written_goals = []
    driver.command(MUSCLES, [1.0] * 6)
    clock.now += PERIOD_S
    driver.cycle()
    clock.now += 1.0  # the host stalls for a second
    driver.cycle()
    for _ in range(100):
        clock.now += PERIOD_S
        driver.cycle()
    config = driver.config
    goals = [(t, units.position_to_rad(p[0])) for t, p, _ in driver.written_goals]
    (stall_step, stall_dt), *steps = [(b - a, t1 - t0) for (t0, a), (t1, b) in zip(goals, goals[1:])]
    assert stall_dt == pytest.approx(1.0)
    assert stall_step <= config.max_velocity_rad_s * config.max_step_s + units.RAD_PER_PULSE  # not 7.9 rad: 0.16
    assert driver.fault is None, driver.fault
    speeds = [d / dt for d, dt in steps]
    quantisation = 2 * units.RAD_PER_PULSE / PERIOD_S
    assert max(speeds) <= config.max_velocity_rad_s + quantisation and max(speeds) > 0.9 * config.max_velocity_rad_s
    for v0, v1 in zip(speeds, speeds[1:]):
        assert abs(v1 - v0) <= config.max_acceleration_rad_s2 * PERIOD_S + quantisation
    assert goals[-1][1] == pytest.approx(1.0, abs=units.RAD_PER_PULSE)


def test_limits_are_not_raised_beyond_the_hardware_at_run_time():
    config = robot_config()
    with pytest.raises(ValueError, match="exceeds the motors' Velocity Limit 7.9137"):
        dataclasses.replace(config, max_velocity_rad_s=9.0)
    with pytest.raises(ValueError, match="beyond the description's maximum cable tension is refused"):
        dataclasses.replace(config.tension_limits, max_tension_n=25.0)
    assert dataclasses.replace(config.tension_limits, max_tension_n=15.0).max_tension_n == 15.0  # lowering is fine


def test_plans_are_bounded_in_points_and_duration():
    with pytest.raises(PlanError, match=f"at most {MAX_POINTS}"):
        MotorPlan.build(("MR",), 0.0, [k * 1e-3 for k in range(MAX_POINTS + 1)], [[0.0]] * (MAX_POINTS + 1))
    with pytest.raises(PlanError, match="lasts 61 s"):
        MotorPlan.build(("MR",), 0.0, [0.0, MAX_DURATION_S + 1.0], [[0.0], [0.1]])


def test_fault_storm_of_ten_thousand_cycles():
    """Dropped, corrupt and late replies throughout, a motor silent for 50 cycles, one overload and one port loss:
    no crash, no goal but the commanded, rate-limited ones and the holds, every fault counted, and the latched
    state cleared only by the reset. On a shared clock, 1 ms a cycle, with the motors frozen (the bus's protocol,
    registers and faults are what is under test; the motor model would cost most of the run). The SDK's timeouts
    run on the same emulated clock: every lost reply costs 34 ms of it."""
    clock = EmulatedClock()
    # Late replies come 50 ms late, after the SDK's 34 ms timeout: the next transaction may find them first.
    faults = FaultInjection(drop_reply=0.002, corrupt_reply=0.003, late_reply=0.001, late_reply_s=0.05, seed=12)
    bus, port, driver = fake_driver(clock, FakeBus(baud_bps=1_000_000, faults=faults, clock=clock, step_motors=False),
                                    status_period_cycles=20, tension_limits=None)
    driver.bring_up()
    targets = np.linspace(-0.3, 0.3, 7)
    commanded = {units.rad_to_position(0.0)} | {units.rad_to_position(float(t)) for t in targets}
    driver.written_goals = []
    events = {2000: "silent", 2050: "speaks", 4000: "overload", 6000: "unplug", 6300: "replug"}
    resets, refused, crashes = [], 0, 0
    for cycle in range(10_000):
        event = events.get(cycle)
        if event == "silent":
            bus.faults.mute_ids = frozenset({4})
        elif event == "speaks":
            bus.faults.mute_ids = frozenset()
        elif event == "overload":
            bus.devices[2].raise_hardware_error(HardwareError.OVERLOAD)
        elif event == "unplug":
            port.unplug()
        elif event == "replug":
            port.replug()
        if driver.fault is not None and cycle % 250 == 0:  # the operator: reboot what needs it, then reset
            try:
                if driver.fault.kind == "hardware_error":
                    driver.reboot(list(driver.fault.ids))
                resets.append((cycle, driver.reset_fault()))
            except DriverError:
                refused += 1
        if cycle % 500 == 0:
            result = driver.command(MUSCLES, [float(targets[(cycle // 500) % len(targets)])] * 6)
            assert result.accepted == (driver.fault is None)
        clock.now += 1e-3
        try:
            driver.cycle()
        except Exception:  # noqa: BLE001 - the point: nothing may escape a cycle
            crashes += 1
    print(f"fault storm: {bus.replies} replies, injected {dict(bus.fault_counts)}; driver {dict(driver.counts)}; "
          f"faults {[f.kind for f in driver.fault_history]}; resets {resets}")
    assert crashes == 0
    assert [f.kind for f in driver.fault_history] == ["silent_motor", "hardware_error", "port_lost"]
    assert [kind.split()[1].rstrip(";") for _, kind in resets] == ["silent_motor", "hardware_error", "port_lost"]
    assert all(c > events_cycle for (c, _), events_cycle in zip(resets, (2000, 4000, 6000)))
    assert driver.counts["fault_reset"] == 3 and driver.counts["hardware_error"] == 1 and driver.counts["port_lost"] == 1
    injected = sum(bus.fault_counts[k] for k in ("drop", "corrupt", "late"))
    assert injected > 50 and sum(driver.counts[k] for k in ("rx_timeout", "rx_corrupt", "rx_fail",
                                                                 "sdk_parse_error", "rx_implausible")) >= injected * 0.9
    low, high = min(commanded), max(commanded)
    for _, pulses, _ in driver.written_goals:
        assert all(low - 40 <= p <= high + 40 for p in pulses)  # commanded range, or a hold where a motor coasted
    assert driver.fault is None and driver.command(MUSCLES, [0.0] * 6).accepted
