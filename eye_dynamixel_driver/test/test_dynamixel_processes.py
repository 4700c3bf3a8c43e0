"""Processes: ``eye-bus fake --pty`` driven by the official SDK through pyserial, ``eye-bus scan`` and
``bench``, and the ``dynamixel_driver`` node over real DDS, on the in-process fake and on the pty fake in
another process (for what must be seen from outside the driver: torque after SIGINT, watchdog after SIGKILL)."""

from __future__ import annotations

import json
import math
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import dynamixel_sdk as sdk
import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from eye_description.description import load_description
from eye_dynamixel_driver import units
from eye_dynamixel_driver.control_table import BUS_WATCHDOG_TRIPPED, ITEMS
from eye_dynamixel_driver.protocol import StatusError

NAMES = ["MR", "LR", "SR", "IR", "SO", "IO"]
A = {name: item.address for name, item in ITEMS.items()}


def wait_for_pty(bus_process, timeout_s: float = 30.0) -> str:
    """The pty path: the first line ``eye-bus fake --pty`` prints."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for line in bus_process.output().splitlines():
            if line.startswith("/dev/"):
                return line.strip()
        if bus_process.process.poll() is not None:
            raise RuntimeError(f"eye-bus exited: {bus_process.output()}")
        time.sleep(0.05)
    raise TimeoutError(f"no pty path from eye-bus: {bus_process.output()}")


@pytest.fixture
def fake_pty(ros_run):
    """``(process, pty path)`` of ``eye-bus fake --pty --baud 1000000`` (IDs 1-6, factory settings)."""
    bus = ros_run("eye_dynamixel_driver", "eye-bus", "fake", "--pty", "--baud", "1000000")
    return bus, wait_for_pty(bus)


def test_the_sdk_drives_the_fake_bus_over_a_pty(fake_pty):
    _, path = fake_pty
    port = sdk.PortHandler(path)
    assert port.openPort() and port.setBaudRate(1_000_000)
    ph = sdk.PacketHandler(2.0)
    try:
        assert ph.ping(port, 1) == (1030, sdk.COMM_SUCCESS, 0)
        assert ph.read1ByteTxRx(port, 6, A["firmware_version"]) == (48, sdk.COMM_SUCCESS, 0)
        assert ph.write1ByteTxRx(port, 2, A["return_delay_time"], 0) == (sdk.COMM_SUCCESS, 0)
        assert ph.read1ByteTxRx(port, 2, A["return_delay_time"]) == (0, sdk.COMM_SUCCESS, 0)
        # Out of range: an Operating Mode that does not exist; a Goal Position past Max Position Limit.
        assert ph.write1ByteTxRx(port, 2, A["operating_mode"], 7) == (sdk.COMM_SUCCESS, StatusError.DATA_RANGE)
        assert ph.write4ByteTxRx(port, 2, A["goal_position"], 4096) == (sdk.COMM_SUCCESS, StatusError.DATA_LIMIT)
        # EEPROM is locked while the torque is on.
        assert ph.write1ByteTxRx(port, 3, A["torque_enable"], 1) == (sdk.COMM_SUCCESS, 0)
        assert ph.write1ByteTxRx(port, 3, A["operating_mode"], 0) == (sdk.COMM_SUCCESS, StatusError.ACCESS)
        assert ph.write1ByteTxRx(port, 3, A["torque_enable"], 0) == (sdk.COMM_SUCCESS, 0)
        group = sdk.GroupSyncRead(port, ph, A["present_current"], 10)
        for device_id in range(1, 7):
            group.addParam(device_id)
        results = [group.fastSyncRead() for _ in range(20)]
        # Fast Sync Read works (a reply with FF FF FD in its data is one the SDK cannot parse: see README).
        assert results.count(sdk.COMM_SUCCESS) >= 10
        assert group.txRxPacket() == sdk.COMM_SUCCESS
        assert all(abs(group.getData(i, A["present_position"], 4) - 2048) <= 2 for i in range(1, 7))
    finally:
        port.closePort()


def test_eye_bus_scan_lists_id_model_and_firmware(fake_pty):
    _, path = fake_pty
    script = Path(sys.executable).parent / "eye-bus"
    done = subprocess.run([str(script), "scan", "--port", path, "--baud", "1000000", "--json"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert [(d["id"], d["model_number"], d["firmware_version"]) for d in report["devices"]] == \
        [(i, 1030, 48) for i in range(1, 7)]


def test_eye_bus_bench_json_reports_rates():
    script = Path(sys.executable).parent / "eye-bus"
    done = subprocess.run([str(script), "bench", "--cycles", "200", "--json"], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)  # exactly one JSON object
    for baud, wire_limit_hz in (("1000000", 641), ("4000000", 2564)):
        run = report["wire_timing"][baud]
        # 156 bytes per cycle: Sync Write 7+1+4+6*5+2 = 44, Fast Sync Read 20 out and 8+6*14 = 92 back.
        assert run["bytes_per_cycle_nominal"] == 156
        assert run["bytes_per_cycle"] >= 156  # more only when a read was retried
        assert run["wire_limit_hz"] == pytest.approx(wire_limit_hz, abs=1)
        assert 0 < run["cycle_hz"] <= run["wire_limit_hz"] * 1.001  # the emulated wire is never beaten
    assert report["software_overhead_us_per_cycle"] > 0


class Probe:
    """The driver's topics on the shared probe node (root conftest): publishes commands, collects states."""

    def __init__(self, ros):
        self.node, self.wait = ros.node, ros.wait
        self.states: list[JointState] = []
        self.diagnostics = ros.subscribe(DiagnosticArray, "/diagnostics", 10)
        self.node.create_subscription(JointState, "eye/motor_states", self._on_state, 50)
        self.commands = ros.publisher(JointState, "eye/motor_commands")
        self.trajectories = ros.publisher(JointTrajectory, "eye/motor_trajectory")

    def _on_state(self, msg: JointState) -> None:
        # Only the driver's full states: another test session on this machine may share the DDS domain.
        if list(msg.name) == NAMES and len(msg.position) == len(msg.velocity) == len(msg.effort) == 6:
            self.states.append(msg)

    def command(self, positions, efforts=(), names=NAMES) -> None:
        msg = JointState(name=list(names), position=[float(p) for p in positions],
                         effort=[float(e) for e in efforts])
        self.commands.publish(msg)

    def call(self, service_type, name: str, request):
        client = self.node.create_client(service_type, name)
        self.wait(lambda: client.service_is_ready(), what=f"service {name}")
        future = client.call_async(request)
        self.wait(future.done, what=f"reply from {name}")
        return future.result()

    def diagnostic_value(self, key: str) -> str | None:
        if not self.diagnostics:
            return None
        for status in self.diagnostics[-1].status:
            for value in status.values:
                if value.key == key:
                    return value.value
        return None


@pytest.fixture
def probe(ros_probe):
    return Probe(ros_probe)


def near(state: JointState, target: float, tolerance: float) -> bool:
    return all(abs(p - target) < tolerance for p in state.position)


@pytest.mark.dds
def test_node_on_the_in_process_fake_bus(ros_run, probe):
    driver = ros_run("eye_dynamixel_driver", "dynamixel_driver", "--ros-args", "-p", "port:=fake",
                     "-p", "cycle_rate_hz:=100.0", "-p", "tension_monitor:=false")  # no cables: slack is true
    probe.wait(lambda: len(probe.states) > 5, what="motor states")
    state = probe.states[-1]
    assert list(state.name) == NAMES and len(state.position) == len(state.velocity) == len(state.effort) == 6
    probe.wait(lambda: (probe.command([0.3] * 6), probe.states and near(probe.states[-1], 0.3, 0.01))[1],
               what="motors at 0.3 rad")
    # Bad input: NaN, and too few values. Dropped, counted, and the motors stay where they were.
    probe.command([math.nan] * 6)
    probe.command([0.1, 0.1])
    probe.wait(lambda: probe.diagnostic_value("count_rejected_not_finite") == "1"
               and probe.diagnostic_value("count_rejected_wrong_length") == "1", what="counts in /diagnostics")
    assert near(probe.states[-1], 0.3, 0.01)
    # A timed plan: to -0.2 rad in 0.5 s.
    plan = JointTrajectory(joint_names=NAMES, points=[
        JointTrajectoryPoint(positions=[-0.2] * 6, time_from_start=Duration(sec=0, nanosec=500_000_000))])
    probe.trajectories.publish(plan)
    probe.wait(lambda: near(probe.states[-1], -0.2, 0.01), what="the plan's end")
    # Torque off, then on again where the motors are; a reboot brings them up again.
    assert probe.call(SetBool, "eye/torque_enable", SetBool.Request(data=False)).success
    probe.wait(lambda: "torque off" in probe.diagnostics[-1].status[0].message if probe.diagnostics else False,
               what="torque off in /diagnostics")
    assert probe.call(SetBool, "eye/torque_enable", SetBool.Request(data=True)).success
    reply = probe.call(Trigger, "eye/reboot", Trigger.Request())
    assert reply.success, reply.message
    count = len(probe.states)
    probe.wait(lambda: len(probe.states) > count + 5, what="states after the reboot")
    assert near(probe.states[-1], -0.2, 0.02)
    assert driver.stop(signal.SIGINT) == 0
    assert "torque off" in driver.log_path.read_text()


def wait_for_the_cable_load(probe, tension_n: float):
    """Publish ``tension_n`` on every cable until the present currents hold it: tension x spindle radius / Kt,
    within the gearbox's Coulomb friction band and one Present Current step."""
    description = load_description()
    tensions = probe.node.create_publisher(JointState, "eye/cable_tensions", 10)
    torque = tension_n * description.cables.spindle_radius_m
    kt, friction = description.motor.torque_constant_n_m_per_a, description.motor.coulomb_friction_n_m
    step = units.A_PER_CURRENT_UNIT

    def loaded():
        tensions.publish(JointState(name=NAMES, effort=[tension_n] * 6))
        return probe.states and all((torque - friction) / kt - step <= i <= (torque + friction) / kt + step
                                    for i in probe.states[-1].effort)

    probe.wait(loaded, what="present current following the cable load")
    return tensions


@pytest.mark.dds
def test_cable_tension_loads_the_fake_motors_and_parameters_are_validated(ros_run, probe):
    """Coupled to the plant: present current = tension x spindle radius / Kt, within the friction band."""
    ros_run("eye_dynamixel_driver", "dynamixel_driver", "--ros-args", "-p", "port:=fake", "-p", "cycle_rate_hz:=100.0")
    probe.wait(lambda: len(probe.states) > 5, what="motor states")
    wait_for_the_cable_load(probe, 10.0)
    client = AsyncParameterClient(probe.node, "dynamixel_driver")
    probe.wait(client.services_are_ready, what="parameter services")

    def set_parameter(name, value):
        future = client.set_parameters([Parameter(name, value=value)])
        probe.wait(future.done, what=f"setting {name}")
        return future.result().results[0]

    assert set_parameter("max_velocity_rad_s", 2.0).successful
    assert not set_parameter("max_velocity_rad_s", -1.0).successful  # outside its range
    assert not set_parameter("max_velocity_rad_s", math.nan).successful
    assert not set_parameter("port", "/dev/ttyUSB0").successful  # read-only after bring-up
    assert set_parameter("cycle_rate_hz", 50.0).successful
    count = len(probe.states)
    probe.wait(lambda: len(probe.states) > count + 10, what="states at the new rate")


def read_registers(path: str, name: str, ids=range(1, 7)) -> list[int]:
    port = sdk.PortHandler(path)
    assert port.openPort() and port.setBaudRate(1_000_000)
    ph = sdk.PacketHandler(2.0)
    reader = {1: ph.read1ByteTxRx, 2: ph.read2ByteTxRx, 4: ph.read4ByteTxRx}[ITEMS[name].size]
    try:
        values = []
        for device_id in ids:
            for _ in range(3):  # the fake's process may be starved past the SDK's 34 ms timeout on a loaded machine
                value, result, _ = reader(port, device_id, A[name])
                if result == sdk.COMM_SUCCESS:
                    break
            assert result == sdk.COMM_SUCCESS
            values.append(value)
        return values
    finally:
        port.closePort()


ON_A_NEW_PTY_BUS = ("-p", "write_firmware_settings:=true", "-p", "tension_monitor:=false")
"""Driver parameters for ``eye-bus fake --pty``: its motors start at factory settings (the driver writes the
description's, as a lab does once), and carry no cable (the tension monitor would rightly see slack)."""


def start_on_pty(ros_run, fake_pty, probe, *parameters):
    bus, path = fake_pty
    args = ["--ros-args", "-p", f"port:={path}", "-p", "baud:=1000000", "-p", "cycle_rate_hz:=100.0", *ON_A_NEW_PTY_BUS]
    for parameter in parameters:
        args += ["-p", parameter]
    driver = ros_run("eye_dynamixel_driver", "dynamixel_driver", *args)
    try:
        probe.wait(lambda: len(probe.states) > 5, what="motor states from the driver on the pty")
    except pytest.fail.Exception as error:
        pytest.fail(f"{error}; driver: {driver.output()[-2000:]}; bus: {bus.output()[-1000:]}")
    return bus, path, driver


@pytest.mark.dds
def test_the_pty_bus_with_cable_tensions_is_loaded_like_the_in_process_one(ros_run, probe):
    bus = ros_run("eye_dynamixel_driver", "eye-bus", "fake", "--pty", "--baud", "1000000", "--cable-tensions")
    start_on_pty(ros_run, (bus, wait_for_pty(bus)), probe)
    tensions = wait_for_the_cable_load(probe, 10.0)
    tensions.publish(JointState(name=NAMES[:5], effort=[5.0] * 5))        # one cable short: dropped, counted
    probe.wait(lambda: "dropped eye/cable_tensions" in bus.output(), what="the bad sample logged by eye-bus")
    assert "1 bad messages so far" in bus.output()
    wait_for_the_cable_load(probe, 4.0)                                    # and the bus goes on following


@pytest.mark.dds
def test_sigint_leaves_the_torque_off(ros_run, fake_pty, probe):
    bus, path, driver = start_on_pty(ros_run, fake_pty, probe)
    assert driver.stop(signal.SIGINT) == 0
    assert read_registers(path, "torque_enable") == [0] * 6


@pytest.mark.dds
def test_sigterm_leaves_the_torque_off(ros_run, fake_pty, probe):
    bus, path, driver = start_on_pty(ros_run, fake_pty, probe)
    assert driver.stop(signal.SIGTERM) == 0
    assert read_registers(path, "torque_enable") == [0] * 6


@pytest.mark.dds
def test_after_sigkill_the_bus_watchdog_stops_the_motors(ros_run, fake_pty, probe):
    watchdog_s = 0.1
    bus, path, driver = start_on_pty(ros_run, fake_pty, probe, f"watchdog_s:={watchdog_s}", "max_velocity_rad_s:=0.5")
    probe.command([1.2] * 6)  # 2.4 s of motion at 0.5 rad/s
    probe.wait(lambda: probe.states and min(probe.states[-1].velocity) > 0.2, what="the motors moving")
    killed_at = time.monotonic()  # CLOCK_MONOTONIC, the clock eye-bus stamps its events with
    driver.process.send_signal(signal.SIGKILL)
    driver.process.wait(timeout=30)
    trips = {}
    pattern = re.compile(r"^(\d+\.\d+) ID (\d): bus watchdog tripped after ([\d.]+) ms")

    def collect():  # the trips after the kill (a loaded machine may have tripped one during bring-up)
        for line in bus.output().splitlines():
            match = pattern.match(line)
            if match and float(match[1]) > killed_at:
                trips[int(match[2])] = (float(match[1]), float(match[3]))
        return len(trips) == 6

    deadline = time.monotonic() + 30
    while not collect() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert sorted(trips) == [1, 2, 3, 4, 5, 6], bus.output()
    # Tripped within the configured time of the last packet, i.e. of the kill (plus the emulator's
    # 1 ms tick and scheduling on a loaded machine).
    tolerance_s = 0.05
    print("watchdog trips: " + ", ".join(f"ID {i}: {silence:.1f} ms of silence, {1e3 * (t - killed_at):.1f} ms after "
                                         f"the kill" for i, (t, silence) in sorted(trips.items())))
    for trip_time, silence_ms in trips.values():
        assert watchdog_s * 1e3 <= silence_ms <= (watchdog_s + tolerance_s) * 1e3
        assert trip_time - killed_at <= watchdog_s + tolerance_s
    # Let the motors brake for 0.3 s of their own time (Realtime Tick, ms): on a loaded machine eye-bus's motor
    # model runs in slow motion, behind the wall clock.
    tripped_tick = read_registers(path, "realtime_tick", ids=[1])[0]
    deadline = time.monotonic() + 30
    while (read_registers(path, "realtime_tick", ids=[1])[0] - tripped_tick) % 32768 < 300:
        assert time.monotonic() < deadline, "eye-bus's motors stopped advancing"
        time.sleep(0.05)
    assert read_registers(path, "bus_watchdog") == [BUS_WATCHDOG_TRIPPED] * 6
    assert read_registers(path, "present_velocity") == [0] * 6
    positions = read_registers(path, "present_position")
    assert all(2048 < p < 2048 + 1.2 / (2 * math.pi) * 4096 for p in positions)  # stopped short of the goal
    assert read_registers(path, "torque_enable") == [1] * 6  # the watchdog stops the motor, torque stays on


@pytest.mark.dds
def test_a_restarted_driver_takes_over_without_a_jump_or_a_torque_drop(ros_run, fake_pty, probe):
    bus, path, first = start_on_pty(ros_run, fake_pty, probe)
    probe.wait(lambda: (probe.command([0.3] * 6), probe.states and near(probe.states[-1], 0.3, 0.005))[1],
               what="motors at 0.3 rad")
    first.process.send_signal(signal.SIGKILL)  # no shutdown: torque stays on, the watchdog stops the motors
    first.process.wait(timeout=30)
    log_before = len(bus.output().splitlines())
    probe.states.clear()
    second = ros_run("eye_dynamixel_driver", "dynamixel_driver", "--ros-args", "-p", f"port:={path}",
                     "-p", "baud:=1000000", "-p", "cycle_rate_hz:=100.0", *ON_A_NEW_PTY_BUS)
    probe.wait(lambda: len(probe.states) > 50, what="states from the second driver")
    tolerance = 3 * units.RAD_PER_PULSE
    assert all(near(state, 0.3, 0.005 + tolerance) for state in probe.states)  # no jump, from the first state on
    events = bus.output().splitlines()[log_before:]
    assert not [line for line in events if "torque off" in line], events  # the load was never dropped
    assert second.stop(signal.SIGINT) == 0


@pytest.mark.dds
def test_a_plan_sent_over_dds_never_reaches_the_bus_early(ros_run, probe):
    """End to end: JointTrajectory over DDS -> driver -> pty -> fake bus, each Goal Position's arrival
    against the plan's time for that value. Includes the pty's and the scheduler's latency, which a
    USB adapter would replace with its own; the driver's part is tested in test_dynamixel_driver_core."""
    bus = ros_run("eye_dynamixel_driver", "eye-bus", "fake", "--pty", "--baud", "1000000", "--log-goals")
    path = wait_for_pty(bus)
    ros_run("eye_dynamixel_driver", "dynamixel_driver", "--ros-args", "-p", f"port:={path}", "-p", "baud:=1000000",
            *ON_A_NEW_PTY_BUS, "-p", "cycle_rate_hz:=200.0", "-p", "max_velocity_rad_s:=7.9")  # the motors' Velocity Limit; the ramp is 3 rad/s
    probe.wait(lambda: len(probe.states) > 5, what="motor states")
    ramp_rad_s, duration_s = 3.0, 0.4
    realtime_minus_monotonic = time.time() - time.monotonic()
    start = time.time() + 1.0
    plan = JointTrajectory(joint_names=NAMES, points=[
        JointTrajectoryPoint(positions=[0.0] * 6, time_from_start=Duration(sec=0, nanosec=0)),
        JointTrajectoryPoint(positions=[ramp_rad_s * duration_s] * 6,
                             time_from_start=Duration(sec=0, nanosec=int(duration_s * 1e9)))])
    plan.header.stamp.sec, plan.header.stamp.nanosec = int(start), int((start % 1) * 1e9)
    probe.trajectories.publish(plan)
    probe.wait(lambda: near(probe.states[-1], ramp_rad_s * duration_s, 0.01), what="the end of the plan")
    pattern = re.compile(r"goal positions arrived at ([\d.]+): 1=(-?\d+)")
    errors_s = []
    for line in bus.output().splitlines():
        match = pattern.search(line)
        if match:
            arrived = float(match[1]) + realtime_minus_monotonic
            if start + 0.02 < arrived < start + duration_s - 0.02:
                planned = start + units.position_to_rad(int(match[2])) / ramp_rad_s
                errors_s.append(arrived - planned)
    assert len(errors_s) >= 5
    errors_ms = np.array(errors_s) * 1e3
    print(f"plan timing over DDS and a pty: {len(errors_s)} writes in {duration_s - 0.04:.2f} s, lateness median "
          f"{np.median(errors_ms):.3f} ms, p95 {np.percentile(errors_ms, 95):.3f} ms, max {errors_ms.max():.3f} ms, "
          f"min {errors_ms.min():.3f} ms")
    # Never early: a plan's value reaches the bus no sooner than its time (up to half a pulse of rounding).
    # How late depends on the pty and on the fake's process getting the CPU (reported, not asserted).
    quantisation_s = units.RAD_PER_PULSE / ramp_rad_s / 2
    assert min(errors_s) >= -quantisation_s - 1e-4
