"""Driver core for six XM430-W210-R on one bus, through dynamixel_sdk only (no rclpy).

Everything on the wire goes through ROBOTIS's ``dynamixel_sdk``: its
PacketHandler for single reads and writes, ``GroupSyncRead`` (Fast Sync Read,
and plain Sync Read as the fallback) and ``GroupSyncWrite``. SI units outside,
register units inside (conversions in :mod:`units`).

- **Bring-up** (:meth:`DynamixelDriver.bring_up`): ping every ID and check
  model 1030; reboot motors that report a hardware error (after a Shutdown
  only a reboot restores torque); clear a tripped watchdog; set Operating Mode, Return Delay Time
  0, Current Limit and the position limits (EEPROM, so only with the torque
  off, and only when they differ: a driver restarted on a live robot does not
  drop the load); set the profile; Goal Position := Present Position; torque on;
  arm the Bus Watchdog.
- **One cycle** (:meth:`DynamixelDriver.cycle`): one Sync Write of the goals,
  then one Fast Sync Read of Present Current, Velocity and Position (10 bytes
  per motor), falling back to Sync Read when the Fast Sync Read fails; at a
  lower rate and in turn, Hardware Error Status, Bus Watchdog (a trip, after a
  host stall, is cleared and motion resumes from where the motor stopped) and
  voltage and temperature. Goals are written first
  so that a timed plan sampled at the start of the cycle reaches the motors
  within the write's wire time.
- **Safety**: commands are checked by :meth:`DynamixelDriver.command`: NaN or
  inf, wrong length, unknown joint names are rejected whole; positions and
  goal currents are clamped to the configured limits; each cycle the goal moves
  towards the command by at most the configured rate. The driver writes to a
  motor nothing but these goals, the hold value (its present position at
  torque-on) and its bring-up configuration.
- **Errors**: CRC errors, timeouts and corrupt replies are retried within a
  bounded budget per cycle and every one is counted in :attr:`counts`;
  Hardware Error Status is decoded; :meth:`reboot` reboots and re-runs the
  bring-up of the rebooted motors.
- **Shutdown**: :meth:`shutdown` turns the torque off (and disarms the watchdog).
"""

from __future__ import annotations

import collections
import enum
import logging
import math
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import dynamixel_sdk as sdk

from eye_description.frames import MUSCLES
from eye_plant_sim.motor import OperatingMode

from . import units
from .control_table import (ITEMS, MODEL_NUMBER_XM430_W210, PRESENT_BLOCK_ADDRESS, PRESENT_BLOCK_SIZE,
                            BUS_WATCHDOG_TRIPPED, describe_hardware_error)

_LOG = logging.getLogger("eye_dynamixel_driver")
_RESULT_NAMES = {sdk.COMM_TX_FAIL: "tx_fail", sdk.COMM_RX_FAIL: "rx_fail", sdk.COMM_TX_ERROR: "tx_error",
                 sdk.COMM_RX_TIMEOUT: "rx_timeout", sdk.COMM_RX_CORRUPT: "rx_corrupt",
                 sdk.COMM_PORT_BUSY: "port_busy", sdk.COMM_NOT_AVAILABLE: "not_available"}
READ_FAILURE_COUNTS = ("rx_timeout", "rx_corrupt", "rx_fail", "rx_implausible", "sdk_parse_error")
"""The counters of failed read attempts (each one retried within the cycle's budget)."""


BRING_UP_ATTEMPTS = 5
"""Tries per bring-up transaction (each costs the SDK's 34 ms timeout when unanswered)."""
FAST_SYNC_READ_GIVE_UP = 20
"""Fast Sync Reads unanswered in a row (with Sync Read working) after which the driver stops trying it."""


class ControlMode(enum.Enum):
    """The modes the driver offers (a subset of the XM430's Operating Modes)."""

    POSITION = "position"
    CURRENT_BASED_POSITION = "current_based_position"
    CURRENT = "current"

    @property
    def register(self) -> OperatingMode:
        return {ControlMode.POSITION: OperatingMode.POSITION,
                ControlMode.CURRENT_BASED_POSITION: OperatingMode.CURRENT_BASED_POSITION,
                ControlMode.CURRENT: OperatingMode.CURRENT}[self]

    @property
    def uses_position(self) -> bool:
        return self is not ControlMode.CURRENT

    @property
    def uses_current(self) -> bool:
        return self is not ControlMode.POSITION


class DriverError(RuntimeError):
    """Bring-up or a bus operation failed for good (after its retries)."""


@dataclass(frozen=True)
class DriverConfig:
    """What the driver does to the motors. Angles rad (spindle), currents A, times s.

    ``position_min_rad``/``position_max_rad``: the allowed goal range (also written to the
    motors' Min/Max Position Limit). ``current_limit_a``: the largest goal current (in
    current-based position mode, the cap on cable tension: tension x spindle radius / Kt) and the
    motors' Current Limit. ``max_velocity_rad_s``/``max_current_rate_a_s``: how fast the written
    goal may move towards the command. ``profile_*``: the motors' own profile, 0 = none.
    ``watchdog_s``: the Bus Watchdog (multiple of 20 ms, 0.02..2.54 s). ``retries``: extra read
    attempts per cycle. ``status_period_cycles``: cycles between two status reads (Hardware
    Error Status, Bus Watchdog, voltage and temperature in turn; 0: never).
    """

    ids: tuple[int, ...] = (1, 2, 3, 4, 5, 6)
    joint_names: tuple[str, ...] = MUSCLES
    mode: ControlMode = ControlMode.POSITION
    position_min_rad: float = -math.pi / 2
    position_max_rad: float = math.pi / 2
    current_limit_a: float = 1.0
    max_velocity_rad_s: float = 7.9
    max_current_rate_a_s: float = 50.0
    profile_velocity_rad_s: float = 0.0
    profile_acceleration_rad_s2: float = 0.0
    watchdog_s: float = 0.1
    retries: int = 2
    fast_sync_read: bool = True
    status_period_cycles: int = 50

    def __post_init__(self) -> None:
        problems = []
        if len(self.ids) != len(self.joint_names) or not self.ids:
            problems.append(f"{len(self.ids)} ids for {len(self.joint_names)} joint names")
        if len(set(self.ids)) != len(self.ids) or not all(0 <= i <= 252 for i in self.ids):
            problems.append(f"ids must be distinct in 0..252: {self.ids}")
        if len(set(self.joint_names)) != len(self.joint_names):
            problems.append(f"joint names must be distinct: {self.joint_names}")
        low, high = units.position_to_rad(0), units.position_to_rad(4095)
        if not low <= self.position_min_rad < self.position_max_rad <= high:
            problems.append(f"position limits [{self.position_min_rad}, {self.position_max_rad}] rad must be "
                            f"increasing within position mode's [{low:.4f}, {high:.4f}] rad")
        if not 0.0 < self.current_limit_a <= units.current_to_a(ITEMS["current_limit"].maximum):
            problems.append(f"current_limit_a {self.current_limit_a} must be in (0, 3.209] A")
        for name in ("max_velocity_rad_s", "max_current_rate_a_s"):
            if not getattr(self, name) > 0.0:
                problems.append(f"{name} must be > 0")
        for name in ("profile_velocity_rad_s", "profile_acceleration_rad_s2"):
            if not getattr(self, name) >= 0.0:
                problems.append(f"{name} must be >= 0")
        if not 0.02 <= self.watchdog_s <= 127 * units.S_PER_WATCHDOG_UNIT:
            problems.append(f"watchdog_s {self.watchdog_s} must be in [0.02, 2.54] s")
        if not 0 <= self.retries <= 10 or self.status_period_cycles < 0:
            problems.append("retries must be in 0..10 and status_period_cycles >= 0")
        if problems:
            raise ValueError("; ".join(problems))

    @property
    def n(self) -> int:
        return len(self.ids)


@dataclass
class MotorState:
    """One cycle's reading, in ``ids`` order: rad, rad/s, A; ``stamp_s`` on the driver's clock."""

    stamp_s: float
    position_rad: list[float]
    velocity_rad_s: list[float]
    current_a: list[float]


@dataclass
class MotorStatus:
    """The slower status of one motor, from the periodic status reads."""

    hardware_error: int = 0
    temperature_c: int | None = None
    input_voltage_v: float | None = None
    watchdog_tripped: bool = False

    @property
    def hardware_errors(self) -> list[str]:
        return describe_hardware_error(self.hardware_error)


@dataclass
class CommandResult:
    """What :meth:`DynamixelDriver.command` did with one command."""

    accepted: bool
    problem: str = ""
    clamped: list[str] = field(default_factory=list)


class DynamixelDriver:
    """Six (or n) XM430-W210-R on one dynamixel_sdk port. Not thread-safe: call from one thread."""

    def __init__(self, port: sdk.PortHandler, config: DriverConfig, *,
                 clock: Callable[[], float] = time.monotonic, logger: logging.Logger | None = None):
        self.port = port
        self.config = config
        self.clock = clock
        self.log = logger or _LOG
        self.packet_handler = sdk.PacketHandler(2.0)
        self.counts: collections.Counter = collections.Counter()
        self.status = {i: MotorStatus() for i in config.ids}
        self.torque_enabled = False
        self.cycles = 0
        self._read_group = self._sync_read_group(PRESENT_BLOCK_ADDRESS, PRESENT_BLOCK_SIZE)
        self._status_groups = (self._sync_read_group(ITEMS["hardware_error_status"].address, 1),
                               self._sync_read_group(ITEMS["bus_watchdog"].address, 1),
                               self._sync_read_group(ITEMS["present_input_voltage"].address, 3))
        self._status_slot = 0
        self._position_write = sdk.GroupSyncWrite(port, self.packet_handler, ITEMS["goal_position"].address, 4)
        self._current_write = sdk.GroupSyncWrite(port, self.packet_handler, ITEMS["goal_current"].address, 2)
        for device_id in config.ids:
            self._position_write.addParam(device_id, [0, 0, 0, 0])
            self._current_write.addParam(device_id, [0, 0])
        n = config.n
        self._index = {name: row for row, name in enumerate(config.joint_names)}
        self.target_position_rad = [0.0] * n
        self.target_current_a = [0.0] * n
        self.goal_position_rad = [0.0] * n
        self.goal_current_a = [0.0] * n
        self.last_state: MotorState | None = None
        self._last_write_s: float | None = None
        self.fast_sync_read_supported = config.fast_sync_read
        self._attempts = config.retries + 1
        self._fast_failures_in_a_row = 0
        self._previous_pulses: tuple[float, list[int]] | None = None
        self._plausible_position = (units.rad_to_position(config.position_min_rad) - units.PULSES_PER_REVOLUTION,
                                    units.rad_to_position(config.position_max_rad) + units.PULSES_PER_REVOLUTION)
        self.written_goals: list[tuple[float, list[int], list[int]]] | None = None
        """When set to a list, every Sync Write is recorded as (time, position pulses, current units)."""

    # -- SDK plumbing ---------------------------------------------------------------------------
    def _sync_read_group(self, address: int, size: int) -> sdk.GroupSyncRead:
        group = sdk.GroupSyncRead(self.port, self.packet_handler, address, size)
        for device_id in self.config.ids:
            group.addParam(device_id)
        return group

    def _count_result(self, result: int, error: int = 0, device_id: int | None = None) -> bool:
        """Count a failed SDK result or a status error byte; True when both are clean."""
        if result != sdk.COMM_SUCCESS:
            self.counts[_RESULT_NAMES.get(result, f"comm_{result}")] += 1
            return False
        if error & 0x7F:
            self.counts["status_error"] += 1
            self.log.warning(f"ID {device_id}: {self.packet_handler.getRxPacketError(error & 0x7F)}")
            return False
        if error & 0x80:
            self.counts["alert"] += 1
        return True

    def _write_register(self, device_id: int, name: str, value: int, attempts: int | None = None) -> None:
        """Write one item (retried); raise DriverError naming the ID and item when it fails."""
        item = ITEMS[name]
        writers = {1: self.packet_handler.write1ByteTxRx, 2: self.packet_handler.write2ByteTxRx,
                   4: self.packet_handler.write4ByteTxRx}
        raw = units.to_unsigned(int(value), item.size)
        last = ""
        for _ in range(attempts or self._attempts):
            result, error = writers[item.size](self.port, device_id, item.address, raw)
            if self._count_result(result, error, device_id):
                return
            last = self.packet_handler.getTxRxResult(result) if result != sdk.COMM_SUCCESS \
                else self.packet_handler.getRxPacketError(error)
        raise DriverError(f"ID {device_id}: writing {name} = {value} failed: {last}")

    def _read_register(self, device_id: int, name: str) -> int:
        item = ITEMS[name]
        readers = {1: self.packet_handler.read1ByteTxRx, 2: self.packet_handler.read2ByteTxRx,
                   4: self.packet_handler.read4ByteTxRx}
        last = ""
        for _ in range(self._attempts):
            value, result, error = readers[item.size](self.port, device_id, item.address)
            if self._count_result(result, error, device_id):
                return units.to_signed(value, item.size) if item.signed else value
            last = self.packet_handler.getTxRxResult(result)
        raise DriverError(f"ID {device_id}: reading {name} failed: {last}")

    # -- bring-up -------------------------------------------------------------------------------
    def ping_all(self) -> dict[int, tuple[int, int]]:
        """Ping every configured ID: ``{id: (model number, firmware version)}``; DriverError if any is wrong."""
        found = {}
        for device_id in self.config.ids:
            for _ in range(self._attempts):
                model, result, error = self.packet_handler.ping(self.port, device_id)
                if self._count_result(result, error, device_id):
                    break
            else:
                raise DriverError(f"ID {device_id} ({self._name(device_id)}) does not answer a ping: "
                                  f"{self.packet_handler.getTxRxResult(result)}")
            if model != MODEL_NUMBER_XM430_W210:
                raise DriverError(f"ID {device_id} ({self._name(device_id)}) is model {model}, "
                                  f"not an XM430-W210 ({MODEL_NUMBER_XM430_W210})")
            found[device_id] = (model, self._read_register(device_id, "firmware_version"))
        return found

    @property
    def _watchdog_units(self) -> int:
        return max(1, round(self.config.watchdog_s / units.S_PER_WATCHDOG_UNIT))

    def _name(self, device_id: int) -> str:
        return self.config.joint_names[self.config.ids.index(device_id)]

    def _eeprom_settings(self) -> dict[str, int]:
        config = self.config
        return {
            "operating_mode": int(config.mode.register),
            "return_delay_time": 0,
            "current_limit": int(units.a_to_current(config.current_limit_a)),
            "min_position_limit": int(units.rad_to_position(config.position_min_rad)),
            "max_position_limit": int(units.rad_to_position(config.position_max_rad)),
        }

    def bring_up(self) -> dict[int, tuple[int, int]]:
        """Ping, configure and torque on at the present position (no jump); arm the watchdog.

        Bring-up is not time-critical, so each of its transactions gets ``BRING_UP_ATTEMPTS``.
        """
        self._attempts = max(BRING_UP_ATTEMPTS, self.config.retries + 1)
        try:
            return self._bring_up()
        finally:
            self._attempts = self.config.retries + 1

    def _bring_up(self) -> dict[int, tuple[int, int]]:
        found = self.ping_all()
        faulty = {i: self._read_register(i, "hardware_error_status") for i in self.config.ids}
        faulty = {i: error for i, error in faulty.items() if error}
        if faulty:
            # After a Shutdown only a reboot restores torque; at start-up the torque is off anyway.
            self.log.warning("rebooting motors with a hardware error: " + ", ".join(
                f"ID {i} ({self._name(i)}) {describe_hardware_error(e)}" for i, e in faulty.items()))
            self.counts["reboot_at_bring_up"] += len(faulty)
            self._reboot_and_wait(tuple(faulty))
        for device_id in self.config.ids:
            self.configure(device_id)
        self.set_torque(True)
        return found

    def configure(self, device_id: int) -> None:
        """Clear the watchdog, write the EEPROM settings that differ (torque off only then), set the profile."""
        if self._read_register(device_id, "bus_watchdog") != 0:
            self._write_register(device_id, "bus_watchdog", 0)
        wanted = self._eeprom_settings()
        differing = {name: value for name, value in wanted.items() if self._read_register(device_id, name) != value}
        if differing:
            if self._read_register(device_id, "torque_enable"):
                self.log.warning(f"ID {device_id} ({self._name(device_id)}): torque off to change {sorted(differing)}")
                self._write_register(device_id, "torque_enable", 0)
            for name, value in differing.items():
                self._write_register(device_id, name, value)
        self._write_register(device_id, "profile_velocity", int(units.rad_s_to_velocity(
            self.config.profile_velocity_rad_s)))
        self._write_register(device_id, "profile_acceleration", int(units.rad_s2_to_acceleration(
            self.config.profile_acceleration_rad_s2)))

    def set_torque(self, enabled: bool) -> None:
        """Torque on at the present position (goal := present first) and arm the watchdog; or torque off."""
        config = self.config
        if not enabled:
            failures = []
            for device_id in config.ids:
                try:
                    self._write_register(device_id, "torque_enable", 0, attempts=config.retries + 3)
                except DriverError as error:
                    failures.append(str(error))
            self.torque_enabled = False
            if failures:
                raise DriverError("; ".join(failures))
            return
        for row, device_id in enumerate(config.ids):
            present = self._read_register(device_id, "present_position")
            hold = min(max(present, units.rad_to_position(config.position_min_rad)),
                       units.rad_to_position(config.position_max_rad))
            if hold != present:
                self.log.warning(f"ID {device_id} ({self._name(device_id)}): present position "
                                 f"{units.position_to_rad(present):.3f} rad is outside the limits; holding at "
                                 f"{units.position_to_rad(hold):.3f} rad")
            self._write_register(device_id, "bus_watchdog", 0)  # a tripped watchdog refuses goals
            self._write_register(device_id, "goal_position", hold)
            if config.mode.uses_current:
                start_current = config.current_limit_a if config.mode is ControlMode.CURRENT_BASED_POSITION else 0.0
                self._write_register(device_id, "goal_current", int(units.a_to_current(start_current)))
            hold_rad = units.position_to_rad(hold)
            self.target_position_rad[row] = self.goal_position_rad[row] = hold_rad
            self.target_current_a[row] = self.goal_current_a[row] = \
                config.current_limit_a if config.mode is ControlMode.CURRENT_BASED_POSITION else 0.0
            self._write_register(device_id, "torque_enable", 1)
        # Armed last and together, so that the first cycle follows within the interval for every motor.
        for device_id in config.ids:
            self._write_register(device_id, "bus_watchdog", self._watchdog_units)
            self.status[device_id].watchdog_tripped = False
        self.torque_enabled = True
        self._last_write_s = None

    def reboot(self, ids: Sequence[int] | None = None) -> None:
        """Reboot motors (clears hardware errors and shutdown), wait for them, bring them up again."""
        ids = tuple(ids) if ids is not None else self.config.ids
        was_enabled = self.torque_enabled
        self._reboot_and_wait(ids)
        for device_id in ids:
            self.configure(device_id)
        if was_enabled:
            self.set_torque(True)

    def _reboot_and_wait(self, ids: tuple[int, ...]) -> None:
        for device_id in ids:
            result, error = self.packet_handler.reboot(self.port, device_id)
            self._count_result(result, error & 0x7F, device_id)  # the alert bit is why we reboot
            self.counts["reboot"] += 1
        deadline = time.monotonic() + 3.0  # the host's clock: a simulated one may stand still meanwhile
        pending = set(ids)
        while pending and time.monotonic() < deadline:
            for device_id in sorted(pending):
                _, result, _ = self.packet_handler.ping(self.port, device_id)
                if result == sdk.COMM_SUCCESS:
                    pending.discard(device_id)
            time.sleep(0.01)
        if pending:
            raise DriverError(f"IDs {sorted(pending)} did not come back within 3 s of a reboot")
        for device_id in ids:
            self.status[device_id] = MotorStatus()

    def shutdown(self) -> None:
        """Torque off on every motor and disarm the watchdog; errors are logged, not raised.

        A transaction abandoned half-way (an exception inside the SDK) leaves the SDK's
        ``port.is_using`` set; nothing else uses this port, so it is released first.
        """
        self.port.is_using = False
        try:
            self.set_torque(False)
        except DriverError as error:
            self.log.error(f"torque off failed: {error}")
        for device_id in self.config.ids:
            try:
                self._write_register(device_id, "bus_watchdog", 0)
            except DriverError as error:
                self.log.error(f"watchdog disarm failed: {error}")

    # -- commands -------------------------------------------------------------------------------
    def command(self, names: Sequence[str], positions_rad: Sequence[float] = (),
                currents_a: Sequence[float] = ()) -> CommandResult:
        """Set new targets. ``names`` empty means all joints in configured order.

        Positions are used in the position modes, currents (goal current, A) in the current
        modes; a field the mode does not use may be empty. Rejected whole, and counted, on NaN
        or inf, wrong lengths or unknown names; clamped, and counted, past the limits.
        """
        config = self.config
        names = list(names) or list(config.joint_names)
        rows = []
        for name in names:
            if name not in self._index:
                return self._reject("unknown_joint", f"unknown joint name {name!r} (joints: {config.joint_names})")
            rows.append(self._index[name])
        if len(set(rows)) != len(rows):
            return self._reject("wrong_length", f"joint names repeat: {names}")
        used = {"position": config.mode.uses_position, "current": config.mode.uses_current}
        required = {"position": config.mode.uses_position, "current": config.mode is ControlMode.CURRENT}
        values: dict[str, list[float] | None] = {}
        for field_name, data in (("position", positions_rad), ("current", currents_a)):
            data = list(data)
            if not used[field_name] or (not data and not required[field_name]):
                values[field_name] = None  # not used in this mode, or optional and absent: keep the target
                continue
            if len(data) != len(rows):
                return self._reject("wrong_length", f"{len(data)} {field_name} values for {len(rows)} joints")
            try:
                data = [float(v) for v in data]
            except (TypeError, ValueError):
                return self._reject("not_finite", f"{field_name} values must be numbers: {data}")
            if not all(math.isfinite(v) for v in data):
                return self._reject("not_finite", f"{field_name} values must be finite: {data}")
            values[field_name] = data
        result = CommandResult(True)
        if values["position"] is not None:
            for row, value in zip(rows, values["position"]):
                clamped = min(max(value, config.position_min_rad), config.position_max_rad)
                if clamped != value:
                    result.clamped.append(f"{config.joint_names[row]} position {value:.4f} rad -> {clamped:.4f}")
                self.target_position_rad[row] = clamped
        if values["current"] is not None:
            for row, value in zip(rows, values["current"]):
                low = 0.0 if config.mode is ControlMode.CURRENT_BASED_POSITION else -config.current_limit_a
                clamped = min(max(value, low), config.current_limit_a)
                if clamped != value:
                    result.clamped.append(f"{config.joint_names[row]} current {value:.4f} A -> {clamped:.4f}")
                self.target_current_a[row] = clamped
        if result.clamped:
            self.counts["clamped"] += len(result.clamped)
        return result

    def _reject(self, kind: str, problem: str) -> CommandResult:
        self.counts[f"rejected_{kind}"] += 1
        return CommandResult(False, problem)

    # -- the cycle ------------------------------------------------------------------------------
    def cycle(self) -> MotorState | None:
        """Write the goals, read the state; None when every read attempt failed (counted)."""
        now = self.clock()
        if self.torque_enabled:
            self._write_goals(now)
        state = self._read_state()
        self.cycles += 1
        config = self.config
        if config.status_period_cycles and self.cycles % config.status_period_cycles == 0:
            self._read_status()
        if state is None:
            self.counts["cycle_read_failed"] += 1
        else:
            self.last_state = state
        return state

    def _write_goals(self, now: float) -> None:
        config = self.config
        dt = 0.0 if self._last_write_s is None else max(0.0, now - self._last_write_s)
        self._last_write_s = now
        max_step = config.max_velocity_rad_s * dt
        max_current_step = config.max_current_rate_a_s * dt
        position_pulses, current_units = [], []
        for row, device_id in enumerate(config.ids):
            if config.mode.uses_position:
                goal = self.goal_position_rad[row]
                goal += min(max(self.target_position_rad[row] - goal, -max_step), max_step)
                self.goal_position_rad[row] = goal
                pulses = units.rad_to_position(goal)
                position_pulses.append(pulses)
                raw = units.to_unsigned(pulses, 4)
                self._position_write.changeParam(device_id, [raw & 0xFF, (raw >> 8) & 0xFF,
                                                             (raw >> 16) & 0xFF, raw >> 24])
            if config.mode.uses_current:
                goal = self.goal_current_a[row]
                goal += min(max(self.target_current_a[row] - goal, -max_current_step), max_current_step)
                self.goal_current_a[row] = goal
                current = units.a_to_current(goal)
                current_units.append(current)
                raw = units.to_unsigned(current, 2)
                self._current_write.changeParam(device_id, [raw & 0xFF, raw >> 8])
        if self.written_goals is not None:
            self.written_goals.append((now, position_pulses, current_units))
        if config.mode.uses_current:
            self._count_result(self._current_write.txPacket())
        if config.mode.uses_position:
            self._count_result(self._position_write.txPacket())

    def _group_read(self, group: sdk.GroupSyncRead, fast: bool) -> int:
        """One Fast Sync Read or Sync Read through the SDK; a reply the SDK chokes on counts as corrupt."""
        try:
            return group.fastSyncRead() if fast else group.txRxPacket()
        except (IndexError, ValueError):  # e.g. a Fast Sync Read answered by a single device's status
            self.port.is_using = False
            self.counts["sdk_parse_error"] += 1
            return sdk.COMM_RX_CORRUPT

    def _read_state(self) -> MotorState | None:
        group = self._read_group
        config = self.config
        for attempt in range(config.retries + 1):
            fast = self.fast_sync_read_supported and attempt == 0
            result = self._group_read(group, fast)
            stamp = self.clock()
            if not self._count_result(result):
                if fast:
                    self.counts["fast_sync_read_fallback"] += 1
                    # Only silence suggests firmware without it: a corrupt reply is noise or stuffing.
                    self._fast_failures_in_a_row += result == sdk.COMM_RX_TIMEOUT
                continue
            data_by_id = [group.data_dict[device_id] for device_id in config.ids]
            if any(len(data) < PRESENT_BLOCK_SIZE for data in data_by_id):
                self.counts["rx_corrupt"] += 1
                continue
            position, velocity, current = [], [], []
            for data in data_by_id:
                current.append(units.to_signed(data[0] | (data[1] << 8), 2))
                velocity.append(units.to_signed(data[2] | (data[3] << 8) | (data[4] << 16) | (data[5] << 24), 4))
                position.append(units.to_signed(data[6] | (data[7] << 8) | (data[8] << 16) | (data[9] << 24), 4))
            if fast and not self._plausible(position, velocity, current, stamp):
                self.counts["rx_implausible"] += 1
                continue  # the retry is a Sync Read, whose stuffing the SDK does remove
            if fast:
                self._fast_failures_in_a_row = 0
            elif self._fast_failures_in_a_row >= FAST_SYNC_READ_GIVE_UP and self.fast_sync_read_supported:
                self.fast_sync_read_supported = False
                self.log.warning(f"Fast Sync Read went unanswered {self._fast_failures_in_a_row} times in a row "
                                 f"while Sync Read works (firmware without it?): using Sync Read from now on")
            self._previous_pulses = (stamp, position)
            return MotorState(stamp, [units.position_to_rad(p) for p in position],
                              [units.velocity_to_rad_s(v) for v in velocity], [units.current_to_a(c) for c in current])
        return None

    def _plausible(self, position: list[int], velocity: list[int], current: list[int], stamp: float) -> bool:
        """Reject a Fast Sync Read whose values these motors cannot report.

        Velocities beyond the 1023-unit register range, currents beyond Current Limit's maximum
        1193; positions beyond a turn outside the configured limits (position modes) and, in every
        mode, farther from the previous reading than the top speed allows (plus a turn). This
        catches the one case the SDK's checks miss: dynamixel-sdk 4.1.0 parses a Fast Sync Read
        status without removing byte stuffing, so when the last motor's data holds ``FF FF FD``
        its values come out shifted, into the position bytes (see the README).
        """
        if not (all(abs(v) <= 1023 for v in velocity) and all(abs(c) <= 1193 for c in current)):
            return False
        if self.config.mode.uses_position:
            low, high = self._plausible_position
            if not all(low <= p <= high for p in position):
                return False
        previous = self._previous_pulses
        if previous is not None:
            reach = units.PULSES_PER_REVOLUTION + 1023 * units.RAD_S_PER_VELOCITY_UNIT / units.RAD_PER_PULSE \
                * max(0.0, stamp - previous[0])
            if any(abs(p - q) > reach for p, q in zip(position, previous[1])):
                return False
        return True

    def _read_status(self) -> None:
        group = self._status_groups[self._status_slot]
        self._status_slot = (self._status_slot + 1) % len(self._status_groups)
        if not self._count_result(self._group_read(group, self.fast_sync_read_supported)):
            return
        address = group.start_address
        for row, device_id in enumerate(self.config.ids):
            status = self.status[device_id]
            if address == ITEMS["hardware_error_status"].address:
                error = group.getData(device_id, address, 1)
                if error and error != status.hardware_error:
                    self.counts["hardware_error"] += 1
                    self.log.error(f"ID {device_id} ({self._name(device_id)}): hardware error "
                                   f"{describe_hardware_error(error)}; reboot to clear")
                status.hardware_error = error
            elif address == ITEMS["bus_watchdog"].address:
                status.watchdog_tripped = group.getData(device_id, address, 1) == BUS_WATCHDOG_TRIPPED
                if status.watchdog_tripped and self.torque_enabled:
                    self._recover_from_watchdog(row, device_id)
            else:
                status.input_voltage_v = group.getData(device_id, address, 2) * units.V_PER_VOLTAGE_UNIT
                status.temperature_c = group.getData(device_id, address + 2, 1)

    def _recover_from_watchdog(self, row: int, device_id: int) -> None:
        """The host went silent past the watchdog and the motor stopped: resume from where it stopped."""
        self.counts["watchdog_trip"] += 1
        self.log.warning(f"ID {device_id} ({self._name(device_id)}): bus watchdog tripped (the host was silent "
                         f"> {self.config.watchdog_s * 1e3:.0f} ms); resuming from the present position")
        try:
            self._write_register(device_id, "bus_watchdog", 0)
            present = self._read_register(device_id, "present_position")
            self.goal_position_rad[row] = units.position_to_rad(present)
            self._write_register(device_id, "bus_watchdog", self._watchdog_units)
            self.status[device_id].watchdog_tripped = False
        except DriverError as error:
            self.log.error(str(error))

    def read_watchdog(self) -> dict[int, bool]:
        """Whether each motor's Bus Watchdog has tripped (reads -1)."""
        tripped = {}
        for device_id in self.config.ids:
            tripped[device_id] = self._read_register(device_id, "bus_watchdog") == BUS_WATCHDOG_TRIPPED
            self.status[device_id].watchdog_tripped = tripped[device_id]
        return tripped
