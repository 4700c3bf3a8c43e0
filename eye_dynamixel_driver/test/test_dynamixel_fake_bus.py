"""The fake bus through the official SDK, in process: register semantics, errors, watchdog, faults, dynamics.

Expected behaviour is the XM430-W210-R e-manual's (control table, error bits,
Bus Watchdog, Shutdown) and the motor datasheet's (torque constant, friction).
"""

from __future__ import annotations

import time

import dynamixel_sdk as sdk
import numpy as np
import pytest

from eye_description.description import load_description
from eye_dynamixel_driver.control_table import BUS_WATCHDOG_TRIPPED, ITEMS, HardwareError
from eye_dynamixel_driver.fake_bus import FakeBus, FakePortHandler, FaultInjection
from eye_dynamixel_driver.protocol import ALERT_BIT, StatusError
from eye_dynamixel_driver import units

A = {name: item.address for name, item in ITEMS.items()}


def make_port(bus: FakeBus, baud: int = 57600) -> FakePortHandler:
    port = FakePortHandler(bus)
    port.baudrate = baud
    assert port.openPort()
    return port


@pytest.fixture
def bus():
    return FakeBus((1, 2, 3))


@pytest.fixture
def port(bus):
    return make_port(bus)


ph = sdk.PacketHandler(2.0)


def wait_until(condition, timeout_s=20.0, poll_s=0.005):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(poll_s)
    return condition()


def test_ping_reports_model_1030_and_factory_settings(port):
    assert ph.ping(port, 1) == (1030, sdk.COMM_SUCCESS, 0)
    assert ph.read1ByteTxRx(port, 2, A["operating_mode"]) == (3, sdk.COMM_SUCCESS, 0)  # position mode
    assert ph.read1ByteTxRx(port, 2, A["return_delay_time"]) == (250, sdk.COMM_SUCCESS, 0)
    assert ph.read2ByteTxRx(port, 3, A["current_limit"]) == (1193, sdk.COMM_SUCCESS, 0)
    assert ph.read1ByteTxRx(port, 3, A["shutdown"]) == (52, sdk.COMM_SUCCESS, 0)
    assert ph.ping(port, 9)[1] == sdk.COMM_RX_TIMEOUT  # nobody there
    devices, result = ph.broadcastPing(port)
    assert result == sdk.COMM_SUCCESS and sorted(devices) == [1, 2, 3]


def test_errors_where_a_real_motor_gives_them(port):
    # Data Range: outside the item's fixed range or choices.
    assert ph.write1ByteTxRx(port, 1, A["operating_mode"], 2) == (sdk.COMM_SUCCESS, StatusError.DATA_RANGE)
    assert ph.write1ByteTxRx(port, 1, A["return_delay_time"], 255) == (sdk.COMM_SUCCESS, StatusError.DATA_RANGE)
    # Data Limit: past the limit another item sets (Max Position Limit 4095, Current Limit).
    assert ph.write4ByteTxRx(port, 1, A["goal_position"], 5000) == (sdk.COMM_SUCCESS, StatusError.DATA_LIMIT)
    assert ph.write2ByteTxRx(port, 1, A["current_limit"], 500)[1] == 0
    assert ph.write2ByteTxRx(port, 1, A["goal_current"], 600) == (sdk.COMM_SUCCESS, StatusError.DATA_LIMIT)
    # Data Length: half of a 4-byte item.
    assert ph.writeTxRx(port, 1, A["goal_position"], 2, [0, 8]) == (sdk.COMM_SUCCESS, StatusError.DATA_LENGTH)
    # Access: read-only items, and EEPROM while the torque is on.
    assert ph.write4ByteTxRx(port, 1, A["present_position"], 0) == (sdk.COMM_SUCCESS, StatusError.ACCESS)
    assert ph.write1ByteTxRx(port, 1, A["torque_enable"], 1) == (sdk.COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 1, A["operating_mode"], 5) == (sdk.COMM_SUCCESS, StatusError.ACCESS)
    assert ph.write1ByteTxRx(port, 1, A["return_delay_time"], 0) == (sdk.COMM_SUCCESS, StatusError.ACCESS)
    assert ph.read1ByteTxRx(port, 1, A["operating_mode"])[0] == 3  # nothing was written
    assert ph.write1ByteTxRx(port, 1, A["torque_enable"], 0) == (sdk.COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 1, A["operating_mode"], 5) == (sdk.COMM_SUCCESS, 0)
    # In extended and current-based position modes the goal is not bounded by the position limits.
    assert ph.write4ByteTxRx(port, 1, A["goal_position"], 5000) == (sdk.COMM_SUCCESS, 0)


def test_writing_the_id_readdresses_the_device(bus, port):
    assert ph.write1ByteTxRx(port, 2, A["id"], 9) == (sdk.COMM_SUCCESS, 0)
    assert ph.ping(port, 9)[1] == sdk.COMM_SUCCESS and ph.ping(port, 2)[1] == sdk.COMM_RX_TIMEOUT


def test_writes_are_all_or_nothing(port):
    # Profile Acceleration (108) is fine, Profile Velocity (112) is out of range: neither is written.
    data = list((100).to_bytes(4, "little")) + list((40000).to_bytes(4, "little"))
    assert ph.writeTxRx(port, 2, A["profile_acceleration"], 8, data) == (sdk.COMM_SUCCESS, StatusError.DATA_RANGE)
    assert ph.read4ByteTxRx(port, 2, A["profile_acceleration"])[0] == 0


def test_reg_write_waits_for_action(port):
    assert ph.regWriteTxRx(port, 1, A["led"], 1, [1]) == (sdk.COMM_SUCCESS, 0)
    assert ph.read1ByteTxRx(port, 1, A["led"])[0] == 0
    assert ph.read1ByteTxRx(port, 1, A["registered_instruction"])[0] == 1
    ph.action(port, sdk.BROADCAST_ID)
    assert ph.read1ByteTxRx(port, 1, A["led"])[0] == 1


def test_status_return_level_one_answers_only_reads(port):
    ph.write1ByteTxRx(port, 3, A["status_return_level"], 1)  # whether this write is answered is unspecified
    assert ph.write1ByteTxRx(port, 3, A["led"], 1)[0] == sdk.COMM_RX_TIMEOUT
    assert ph.read1ByteTxRx(port, 3, A["led"]) == (1, sdk.COMM_SUCCESS, 0)


def test_group_reads_and_writes(port):
    write = sdk.GroupSyncWrite(port, ph, A["goal_position"], 4)
    for device_id, goal in ((1, 1000), (2, 2000), (3, 3000)):
        write.addParam(device_id, list(goal.to_bytes(4, "little")))
    assert write.txPacket() == sdk.COMM_SUCCESS
    read = sdk.GroupSyncRead(port, ph, A["goal_position"], 4)
    for device_id in (1, 2, 3):
        read.addParam(device_id)
    for call in (read.fastSyncRead, read.txRxPacket):
        assert call() == sdk.COMM_SUCCESS
        assert [read.getData(i, A["goal_position"], 4) for i in (1, 2, 3)] == [1000, 2000, 3000]
    bulk_write = sdk.GroupBulkWrite(port, ph)
    bulk_write.addParam(1, A["led"], 1, [1])
    bulk_write.addParam(2, A["profile_velocity"], 4, [50, 0, 0, 0])
    assert bulk_write.txPacket() == sdk.COMM_SUCCESS
    bulk_read = sdk.GroupBulkRead(port, ph)
    bulk_read.addParam(1, A["led"], 1)
    bulk_read.addParam(2, A["profile_velocity"], 4)
    assert bulk_read.txRxPacket() == sdk.COMM_SUCCESS
    assert bulk_read.getData(1, A["led"], 1) == 1 and bulk_read.getData(2, A["profile_velocity"], 4) == 50


def test_bus_watchdog_stops_the_motor_and_refuses_goals_until_cleared(bus, port):
    assert ph.write1ByteTxRx(port, 1, A["torque_enable"], 1)[1] == 0
    assert ph.write4ByteTxRx(port, 1, A["goal_position"], 3000)[1] == 0
    start = time.monotonic()  # before the last instruction, which starts the bus's silence
    assert ph.write1ByteTxRx(port, 1, A["bus_watchdog"], 5)[1] == 0  # 100 ms
    # Silence: only the clock runs (the bus is advanced as the pty server would).
    assert wait_until(lambda: (bus.advance(), bus.devices[1].watchdog_tripped)[1])
    silence = time.monotonic() - start
    assert silence >= 0.1
    assert ph.read1ByteTxRx(port, 1, A["bus_watchdog"])[0] == BUS_WATCHDOG_TRIPPED
    stop_goal = ph.read4ByteTxRx(port, 1, A["goal_position"])[0]
    assert 2048 < stop_goal < 3000  # the goal became the position at the trip, short of 3000
    time.sleep(0.3)
    bus.advance()
    assert ph.read4ByteTxRx(port, 1, A["present_velocity"])[0] == 0  # at rest
    assert abs(ph.read4ByteTxRx(port, 1, A["present_position"])[0] - stop_goal) < 40  # near where it was
    assert ph.write4ByteTxRx(port, 1, A["goal_position"], 2048) == (sdk.COMM_SUCCESS, StatusError.DATA_RANGE)
    assert ph.write1ByteTxRx(port, 1, A["bus_watchdog"], 0) == (sdk.COMM_SUCCESS, 0)
    assert ph.write4ByteTxRx(port, 1, A["goal_position"], 2048) == (sdk.COMM_SUCCESS, 0)


def test_overload_shutdown_needs_a_reboot(bus, port):
    assert ph.write1ByteTxRx(port, 2, A["torque_enable"], 1)[1] == 0
    bus.devices[2].raise_hardware_error(HardwareError.OVERLOAD)
    value, result, error = ph.read1ByteTxRx(port, 2, A["hardware_error_status"])
    assert (value, result) == (HardwareError.OVERLOAD, sdk.COMM_SUCCESS) and error & ALERT_BIT
    assert ph.read1ByteTxRx(port, 2, A["torque_enable"])[0] == 0  # Shutdown (52) includes overload
    assert ph.write1ByteTxRx(port, 2, A["torque_enable"], 1)[1] == StatusError.RESULT_FAIL | ALERT_BIT
    assert ph.reboot(port, 2) == (sdk.COMM_SUCCESS, ALERT_BIT)  # answered before rebooting
    assert ph.read1ByteTxRx(port, 2, A["hardware_error_status"]) == (0, sdk.COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 2, A["torque_enable"], 1) == (sdk.COMM_SUCCESS, 0)


def test_injected_reply_faults_reach_the_sdk_as_errors():
    bus = FakeBus((1,), faults=FaultInjection(drop_reply=1.0))
    assert ph.ping(make_port(bus), 1)[1] == sdk.COMM_RX_TIMEOUT
    assert bus.fault_counts["drop"] == 1
    bus = FakeBus((1,), faults=FaultInjection(corrupt_reply=1.0, seed=3))
    assert ph.ping(make_port(bus), 1)[1] in (sdk.COMM_RX_CORRUPT, sdk.COMM_RX_TIMEOUT)
    assert bus.fault_counts["corrupt"] == 1
    for wire_timing in (False, True):  # a late reply is late whether or not the host sleeps for bytes
        bus = FakeBus((1,), baud_bps=1_000_000, wire_timing=wire_timing,
                      faults=FaultInjection(late_reply=1.0, late_reply_s=0.05))
        assert ph.ping(make_port(bus, 1_000_000), 1)[1] == sdk.COMM_RX_TIMEOUT
        assert bus.fault_counts["late"] == 1
    bus = FakeBus((1, 2), faults=FaultInjection(mute_ids=frozenset({2})))
    port = make_port(bus)
    assert ph.ping(port, 1)[1] == sdk.COMM_SUCCESS and ph.ping(port, 2)[1] == sdk.COMM_RX_TIMEOUT
    read = sdk.GroupSyncRead(port, ph, A["present_position"], 4)
    read.addParam(1)
    read.addParam(2)
    assert read.fastSyncRead() != sdk.COMM_SUCCESS  # the combined packet is cut where ID 2 is silent


def test_wire_timing_delivers_bytes_at_the_baud_rate():
    """A ping at 57600 bps: 10 bytes out, 14 back, 10 bits each, plus Return Delay Time 250 x 2 us."""
    bus = FakeBus((1,), baud_bps=57600, wire_timing=True, step_motors=False)
    port = make_port(bus)
    start = time.monotonic()
    assert ph.ping(port, 1)[1] == sdk.COMM_SUCCESS
    assert time.monotonic() - start >= (10 + 14) * 10 / 57600 + 500e-6


def test_the_motor_model_moves_the_shaft_to_the_goal(bus, port):
    """Position mode: the shaft reaches a 90 deg goal (1024 pulses) within the motor's speed."""
    assert ph.write1ByteTxRx(port, 1, A["torque_enable"], 1)[1] == 0
    start = time.monotonic()
    assert ph.write4ByteTxRx(port, 1, A["goal_position"], 2048 + 1024)[1] == 0
    assert wait_until(lambda: abs(ph.read4ByteTxRx(port, 1, A["present_position"])[0] - 3072) <= 20)
    # 90 deg at the 77 rpm no-load speed takes at least 0.195 s.
    assert time.monotonic() - start >= 0.25 * 60 / 77 * 0.9


def test_present_current_follows_the_cable_load(bus, port):
    """Holding against a load torque tau, the current is tau/Kt within the Coulomb friction band."""
    spec = load_description().motor
    load = np.array([0.25, 0.0, 0.0])
    bus.set_load_torque(load)
    assert ph.write1ByteTxRx(port, 1, A["torque_enable"], 1)[1] == 0
    time.sleep(0.5)
    bus.advance()
    current = units.current_to_a(units.to_signed(ph.read2ByteTxRx(port, 1, A["present_current"])[0], 2))
    kt = spec.torque_constant_n_m_per_a
    register_step = units.A_PER_CURRENT_UNIT  # Present Current's resolution
    assert (load[0] - spec.coulomb_friction_n_m) / kt - register_step <= current \
        <= (load[0] + spec.coulomb_friction_n_m) / kt + register_step
