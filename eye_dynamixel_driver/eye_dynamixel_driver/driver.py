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
import termios
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import dynamixel_sdk as sdk

from eye_description.frames import MUSCLES
from eye_plant_sim.motor import OperatingMode

from . import units
from .control_table import (ITEMS, MODEL_NUMBER_XM430_W210, PRESENT_BLOCK_ADDRESS, PRESENT_BLOCK_SIZE,
                            BUS_WATCHDOG_TRIPPED, describe_hardware_error)
from .protocol import MAX_DEVICE_ID
from .safety import Fault, TensionLimits, TensionModel, TensionMonitor

#: The largest Current Limit (38) the control table allows, A (1193 units of 2.69 mA: 3.209 A).
MAX_CURRENT_LIMIT_A = float(units.current_to_a(ITEMS["current_limit"].maximum))

_LOG = logging.getLogger("eye_dynamixel_driver")
PORT_ERRORS = (OSError, termios.error)
"""What a serial port that went away raises inside the SDK: OSError (pyserial's SerialException is one) and,
from pyserial's termios calls on a tty that hung up, termios.error."""
_RESULT_NAMES = {sdk.COMM_TX_FAIL: "tx_fail", sdk.COMM_RX_FAIL: "rx_fail", sdk.COMM_TX_ERROR: "tx_error",
                 sdk.COMM_RX_TIMEOUT: "rx_timeout", sdk.COMM_RX_CORRUPT: "rx_corrupt",
                 sdk.COMM_PORT_BUSY: "port_busy", sdk.COMM_NOT_AVAILABLE: "not_available"}
READ_FAILURE_COUNTS = ("rx_timeout", "rx_corrupt", "rx_fail", "rx_implausible", "sdk_parse_error")
"""The counters of failed read attempts (each one retried within the cycle's budget)."""


BRING_UP_ATTEMPTS = 30
"""Tries per bring-up transaction (each costs the SDK's 34 ms timeout when unanswered): about 1 s for a motor
that does not answer, so a bus slow to answer at first (motors just powered, or a fake bus's process waiting for
the CPU in a burst of the host's load) is waited for, and a motor that never answers still stops bring-up, named."""
FAST_SYNC_READ_GIVE_UP = 20
"""Fast Sync Reads unanswered in a row (with Sync Read working) after which the driver stops trying it."""
SILENT_PROBE_CYCLES = 20
"""In the fault state, a silent motor is probed every this many cycles (each probe costs the SDK's timeout)."""


class AlertSyncRead(sdk.GroupSyncRead):
    """``dynamixel_sdk.GroupSyncRead`` that keeps each motor's status error byte (``errors``), which the SDK's
    own group reads drop: its bit 7 is the Alert flag, set while the motor has a hardware error. The two
    receive methods are the SDK's (4.1.0), with the error byte stored instead of discarded."""

    def __init__(self, *args):
        super().__init__(*args)
        self.errors: dict[int, int] = {}

    def rxPacket(self):
        self.last_result = False
        if not self.data_dict:
            return sdk.COMM_NOT_AVAILABLE
        result = sdk.COMM_RX_FAIL
        for dxl_id in self.data_dict:
            self.data_dict[dxl_id], result, self.errors[dxl_id] = self.ph.readRx(self.port, dxl_id, self.data_length)
            if result != sdk.COMM_SUCCESS:
                return result
        self.last_result = True
        return result

    def fastSyncReadRxPacket(self):
        self.last_result = False
        if not self.data_dict:
            return sdk.COMM_NOT_AVAILABLE
        stride = self.data_length + 4  # error, ID, data, CRC
        raw, result, _ = self.ph.fastSyncReadRx(self.port, sdk.BROADCAST_ID, stride * len(self.data_dict))
        if result != sdk.COMM_SUCCESS:
            return result
        raw = bytearray(raw)
        for start in range(0, stride * len(self.data_dict), stride):
            dxl_id = raw[start + 1]
            if dxl_id not in self.data_dict:
                return sdk.COMM_RX_CORRUPT
            self.errors[dxl_id] = raw[start]
            self.data_dict[dxl_id] = bytearray(raw[start + 2:start + 2 + self.data_length])
        self.last_result = True
        return sdk.COMM_SUCCESS


def _present_block(data) -> tuple[int, int, int]:
    """(Present Current, Present Velocity, Present Position) register values from the 10-byte block at 126."""
    return (units.to_signed(data[0] | (data[1] << 8), 2),
            units.to_signed(data[2] | (data[3] << 8) | (data[4] << 16) | (data[5] << 24), 4),
            units.to_signed(data[6] | (data[7] << 8) | (data[8] << 16) | (data[9] << 24), 4))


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

    @classmethod
    def from_register(cls, operating_mode: int) -> "ControlMode":
        for mode in cls:
            if mode.register == operating_mode:
                return mode
        raise ValueError(f"Operating Mode {operating_mode} is not one the driver offers")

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
    position_d_gain: int | None = None
    safety: object | None = None
    write_firmware_settings: bool = False
    reboot_at_bring_up: bool = False
    tension_model: TensionModel | None = None
    tension_limits: TensionLimits | None = None
    max_acceleration_rad_s2: float = 2000.0
    max_step_s: float = 0.02
    hardware_error_period_s: float = 0.1
    silent_misses: int = 5
    hardware_max_velocity_rad_s: float = units.velocity_to_rad_s(ITEMS["velocity_limit"].default)
    reconnect_backoff_s: tuple[float, float] = (0.1, 5.0)

    @classmethod
    def from_description(cls, description, **overrides) -> "DriverConfig":
        """The robot's configuration (eye_description): its firmware safety settings, tension cap and monitor.

        Mode, Current Limit, Position D Gain and the goal range come from ``description.safety``; the tension
        monitor from the cables and the motor model; ``overrides`` replace any field.
        """
        safety = description.safety
        values = dict(mode=ControlMode.from_register(safety.operating_mode), current_limit_a=safety.current_limit_a,
                      position_d_gain=safety.position_d_gain, safety=safety,
                      position_min_rad=safety.position_limit_min_rad, position_max_rad=safety.position_limit_max_rad,
                      tension_limits=TensionLimits.from_description(description),
                      hardware_max_velocity_rad_s=safety.velocity_limit_rad_s,
                      max_velocity_rad_s=min(7.9, safety.velocity_limit_rad_s))
        values.update(overrides)
        if "tension_model" not in values and values["mode"].uses_position:  # the position loop the motors run
            values["tension_model"] = TensionModel.from_description(description, values["mode"].register,
                                                                    values["position_d_gain"])
        return cls(**values)

    def __post_init__(self) -> None:
        problems = []
        if len(self.ids) != len(self.joint_names) or not self.ids:
            problems.append(f"{len(self.ids)} ids for {len(self.joint_names)} joint names")
        if len(set(self.ids)) != len(self.ids) or not all(0 <= i <= MAX_DEVICE_ID for i in self.ids):
            problems.append(f"ids must be distinct in 0..{MAX_DEVICE_ID}: {self.ids}")
        if len(set(self.joint_names)) != len(self.joint_names):
            problems.append(f"joint names must be distinct: {self.joint_names}")
        low, high = units.position_to_rad(0), units.position_to_rad(4095)
        if not low <= self.position_min_rad < self.position_max_rad <= high:
            problems.append(f"position limits [{self.position_min_rad}, {self.position_max_rad}] rad must be "
                            f"increasing within position mode's [{low:.4f}, {high:.4f}] rad")
        if not 0.0 < self.current_limit_a <= MAX_CURRENT_LIMIT_A:
            problems.append(f"current_limit_a {self.current_limit_a} must be in (0, {MAX_CURRENT_LIMIT_A:.3f}] A")
        for name in ("max_velocity_rad_s", "max_current_rate_a_s", "max_acceleration_rad_s2", "max_step_s",
                     "hardware_error_period_s"):
            if not getattr(self, name) > 0.0:
                problems.append(f"{name} must be > 0")
        if self.max_velocity_rad_s > self.hardware_max_velocity_rad_s:
            problems.append(f"max_velocity_rad_s {self.max_velocity_rad_s} rad/s exceeds the motors' Velocity Limit "
                            f"{self.hardware_max_velocity_rad_s:.4f} rad/s: raising a limit beyond the hardware's is "
                            f"refused")
        if self.silent_misses < 1:
            problems.append("silent_misses must be >= 1")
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
    silent_ids: tuple[int, ...] = ()
    """Motors that did not answer this cycle: their values are NaN."""
    sampled_s: float | None = None
    """When the read that returned these values was sent (the motors answer with their latest control period's
    values as the request arrives; ``stamp_s`` is when the reply was in); None: ``stamp_s``."""
    tension_n: list[float] | None = None
    """Each cable's tension estimated from its motor's current (:class:`~.safety.TensionModel`), N."""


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
        self._read_group = self._sync_read_group(PRESENT_BLOCK_ADDRESS, PRESENT_BLOCK_SIZE, alerts=True)
        self._status_groups = ((ITEMS["bus_watchdog"].address, 1), (ITEMS["present_input_voltage"].address, 3))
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
        self.fault: Fault | None = None
        """The latched fault (None when healthy): commands are refused and the motors hold until :meth:`reset_fault`."""
        self.fault_history: list[Fault] = []
        self.motor_torque = {i: False for i in config.ids}
        """Each motor's Torque Enable as last read back (or written and acknowledged)."""
        self.port_ok = True
        self._reconnect_at = 0.0
        self._backoff_s = config.reconnect_backoff_s[0]
        self._misses = {i: 0 for i in config.ids}
        self._silent_reacted: set[int] = set()
        """IDs whose silence has latched a fault (each is reacted to once, until the operator's reset)."""
        self._torque_before_fault = False
        self._group_failures = 0
        self.silent_ids: set[int] = set()
        #: The last cycle's reading failed or missed a motor: the next goals hold (:meth:`_write_goals`).
        self._blind = False
        self._goal_velocity = [0.0] * n
        self._hardware_error_read_s = -math.inf
        self._groups: dict[tuple[int, int, tuple[int, ...]], sdk.GroupSyncRead] = {}
        self.tension_monitor = TensionMonitor(config.tension_model, config.tension_limits) \
            if config.tension_model is not None and config.tension_limits is not None and config.mode.uses_position \
            else None

    # -- SDK plumbing ---------------------------------------------------------------------------
    def _sync_read_group(self, address: int, size: int, ids: Sequence[int] | None = None,
                         alerts: bool = False) -> sdk.GroupSyncRead:
        group = (AlertSyncRead if alerts else sdk.GroupSyncRead)(self.port, self.packet_handler, address, size)
        for device_id in (self.config.ids if ids is None else ids):
            group.addParam(device_id)
        return group

    def _group_of(self, address: int, size: int, ids: tuple[int, ...]) -> sdk.GroupSyncRead:
        """A Sync Read group of ``ids`` (cached): the answering motors while one is silent."""
        key = (address, size, ids)
        if key not in self._groups:
            self._groups[key] = self._sync_read_group(address, size, ids, alerts=address == PRESENT_BLOCK_ADDRESS)
        return self._groups[key]

    @property
    def answering_ids(self) -> tuple[int, ...]:
        return tuple(i for i in self.config.ids if i not in self.silent_ids)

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
        """EEPROM items the driver sets on its own (Return Delay Time, for speed) and, without ``safety``,
        the mode, Current Limit and position limits; with ``safety`` those are :meth:`_safety_registers`."""
        config = self.config
        settings = {"return_delay_time": 0}
        if config.safety is None:
            settings.update({
                "operating_mode": int(config.mode.register),
                "current_limit": int(units.a_to_current(config.current_limit_a)),
                "min_position_limit": int(units.rad_to_position(config.position_min_rad)),
                "max_position_limit": int(units.rad_to_position(config.position_max_rad)),
            })
        return settings

    def _safety_registers(self) -> dict[str, int]:
        """The firmware safety settings (``config.safety``, eye_description) as register values."""
        safety = self.config.safety
        return {
            "operating_mode": int(safety.operating_mode),
            "shutdown": int(safety.shutdown),
            "temperature_limit": int(safety.temperature_limit_c),
            "pwm_limit": int(safety.pwm_limit),
            "current_limit": int(units.a_to_current(safety.current_limit_a)),
            "velocity_limit": int(units.rad_s_to_velocity(safety.velocity_limit_rad_s)),
            "min_position_limit": int(units.rad_to_position(safety.position_limit_min_rad)),
            "max_position_limit": int(units.rad_to_position(safety.position_limit_max_rad)),
        }

    def bring_up(self) -> dict[int, tuple[int, int]]:
        """Ping, check the firmware safety settings, configure and torque on at the present position; arm the watchdog.

        Bring-up is not time-critical, so each of its transactions gets ``BRING_UP_ATTEMPTS``.
        A motor that reports a hardware error (overload, overheating, ...) is not rebooted unless
        ``reboot_at_bring_up``: the driver comes up with the torque off and the fault latched, for an
        operator to look, reboot and reset. Firmware safety settings that differ from ``config.safety``
        refuse the torque-on (DriverError naming each) unless ``write_firmware_settings``.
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
        described = ", ".join(f"ID {i} ({self._name(i)}) {'+'.join(describe_hardware_error(e))}"
                              for i, e in faulty.items())
        if faulty and self.config.reboot_at_bring_up:
            self.log.warning(f"rebooting motors with a hardware error, as reboot_at_bring_up asks: {described}")
            self.counts["reboot_at_bring_up"] += len(faulty)
            self._reboot_and_wait(tuple(faulty))
            faulty = {}
        self.check_firmware_settings()
        for device_id in self.config.ids:
            self.configure(device_id)
        if faulty:
            for device_id, error in faulty.items():
                self.status[device_id].hardware_error = error
            self._read_back_torque()
            self._latch(Fault("hardware_error", tuple(faulty), f"at bring-up: {described}; not rebooted "
                              f"automatically: check the motor, then reboot it (eye/reboot) and reset the fault",
                              self.clock()))
            self.set_torque(False)
            self.fault.reacted_s = self.clock()
            return found
        self.set_torque(True)
        return found

    def check_firmware_settings(self) -> None:
        """Compare each motor's firmware safety settings with ``config.safety``; write or refuse (see bring_up)."""
        if self.config.safety is None:
            return
        wanted = self._safety_registers()
        differing = {}
        for device_id in self.config.ids:
            found = {name: self._read_register(device_id, name) for name in wanted}
            wrong = {name: (value, wanted[name]) for name, value in found.items() if value != wanted[name]}
            if wrong:
                differing[device_id] = wrong
        if not differing:
            return
        listed = "; ".join(f"ID {i} ({self._name(i)}): " + ", ".join(f"{name} {have} (want {want})"
                                                                    for name, (have, want) in wrong.items())
                           for i, wrong in differing.items())
        if not self.config.write_firmware_settings:
            raise DriverError(f"firmware safety settings differ from the description: {listed}. Torque stays off; "
                              f"set write_firmware_settings to write them (EEPROM, torque off)")
        self.log.warning(f"writing firmware safety settings (write_firmware_settings): {listed}")
        for device_id, wrong in differing.items():
            if self._read_register(device_id, "torque_enable"):
                self._write_register(device_id, "torque_enable", 0)
            for name in ("operating_mode", *sorted(set(wrong) - {"operating_mode"})):
                if name in wrong:
                    self._write_register(device_id, name, wanted[name])
            self.counts["firmware_settings_written"] += 1

    def configure(self, device_id: int) -> None:
        """Clear the watchdog, write the EEPROM settings that differ (torque off only then), set gains and profile."""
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
        if self.config.position_d_gain is not None:  # RAM, reset by a reboot or a change of mode
            self._write_register(device_id, "position_d_gain", int(self.config.position_d_gain))
        self._write_register(device_id, "profile_velocity", int(units.rad_s_to_velocity(
            self.config.profile_velocity_rad_s)))
        self._write_register(device_id, "profile_acceleration", int(units.rad_s2_to_acceleration(
            self.config.profile_acceleration_rad_s2)))

    def _read_back_torque(self, ids: Sequence[int] | None = None) -> dict[int, bool | None]:
        """Read Torque Enable of ``ids`` (all): the driver's view is the motors' registers. None: no answer."""
        seen = {}
        for device_id in (self.config.ids if ids is None else ids):
            try:
                seen[device_id] = bool(self._read_register(device_id, "torque_enable"))
                self.motor_torque[device_id] = seen[device_id]
            except DriverError:
                seen[device_id] = None  # unknown: keep the last known value
        self.torque_enabled = any(self.motor_torque.values())
        return seen

    def set_torque(self, enabled: bool) -> None:
        """Torque on at the present position (goal := present first) and arm the watchdog; or torque off.

        Every motor is tried; the result is read back, so that :attr:`motor_torque` matches the registers
        even when some writes fail (DriverError names them). Torque on is refused while a fault is latched:
        only the operator's :meth:`reset_fault` turns it back on.
        """
        if enabled and self.fault is not None:
            raise DriverError(f"torque on refused: a {self.fault.kind} fault is latched ({self.fault.message}); "
                              "clear it with eye/reset_fault")
        self._set_torque(enabled)

    def _set_torque(self, enabled: bool) -> None:
        config = self.config
        failures = []
        if not enabled:
            for device_id in config.ids:
                try:
                    self._write_register(device_id, "torque_enable", 0, attempts=config.retries + 3)
                except DriverError as error:
                    failures.append(str(error))
            seen = self._read_back_torque()
            still_on = [i for i, on in seen.items() if on or (on is None and self.motor_torque[i])]
            self.torque_enabled = bool(still_on)
            if failures or still_on:
                raise DriverError("; ".join(failures + ([f"torque still on, or unknown, for IDs {still_on}"]
                                                        if still_on else [])))
            return
        for row, device_id in enumerate(config.ids):
            try:
                self._hold_and_enable(row, device_id)
            except DriverError as error:
                failures.append(str(error))
        seen = self._read_back_torque()
        # Armed last and together, so that the first cycle follows within the interval for every motor.
        for device_id in config.ids:
            try:
                self._write_register(device_id, "bus_watchdog", self._watchdog_units)
                self.status[device_id].watchdog_tripped = False
            except DriverError as error:
                failures.append(str(error))
        self._last_write_s = None
        self._goal_velocity = [0.0] * config.n
        off = [i for i, on in seen.items() if not on]
        if failures or off:
            raise DriverError("; ".join(failures) + (f"; torque off for IDs {off} (read back)" if off else ""))

    def _hold_and_enable(self, row: int, device_id: int) -> None:
        config = self.config
        present = self._read_register(device_id, "present_position")
        hold = min(max(present, units.rad_to_position(config.position_min_rad)),
                   units.rad_to_position(config.position_max_rad))
        if hold != present:
            self.log.warning(f"ID {device_id} ({self._name(device_id)}): present position "
                             f"{units.position_to_rad(present):.3f} rad is outside the limits; holding at "
                             f"{units.position_to_rad(hold):.3f} rad")
        self._write_register(device_id, "bus_watchdog", 0)  # a tripped watchdog refuses goals
        self._write_register(device_id, "goal_position", hold)
        start_current = config.current_limit_a if config.mode is ControlMode.CURRENT_BASED_POSITION else 0.0
        if config.mode.uses_current:
            self._write_register(device_id, "goal_current", int(units.a_to_current(start_current)))
        hold_rad = units.position_to_rad(hold)
        self.target_position_rad[row] = self.goal_position_rad[row] = hold_rad
        self.target_current_a[row] = self.goal_current_a[row] = start_current
        self._write_register(device_id, "torque_enable", 1)
        self.motor_torque[device_id] = True

    def reboot(self, ids: Sequence[int] | None = None, *, plan_running: bool = False) -> None:
        """Reboot motors (clears hardware errors and shutdown), wait for them, configure them again.

        Refused while a plan runs (``plan_running``): a reboot drops the torque of the rebooted motors. Outside
        a fault the torque comes back on where it was on; in the fault state it stays off until
        :meth:`reset_fault`.
        """
        if plan_running:
            raise DriverError("reboot refused: a plan is running (stop it, or wait for its end)")
        ids = tuple(ids) if ids is not None else self.config.ids
        was_enabled = self.torque_enabled
        self._reboot_and_wait(ids)
        for device_id in ids:
            self.configure(device_id)
        self._read_back_torque()
        if was_enabled and self.fault is None:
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
            self.motor_torque[device_id] = False

    def shutdown(self) -> None:
        """Torque off on every motor, then disarm the watchdog of those whose torque reads back off.

        Errors are logged, never raised (the port may be gone). A motor whose torque may still be on keeps
        its armed watchdog, which stops it when the packets stop. A transaction abandoned half-way (an
        exception inside the SDK) leaves the SDK's ``port.is_using`` set; nothing else uses this port, so it
        is released first.
        """
        self.port.is_using = False
        try:
            self.set_torque(False)
        except (DriverError, *PORT_ERRORS) as error:
            self.log.error(f"torque off failed: {error}")
        for device_id in self.config.ids:
            if self.motor_torque.get(device_id, True):
                self.log.error(f"ID {device_id} ({self._name(device_id)}): torque may still be on; its bus watchdog "
                               f"stays armed and stops it {self.config.watchdog_s:g} s after the last packet")
                continue
            try:
                self._write_register(device_id, "bus_watchdog", 0)
            except (DriverError, *PORT_ERRORS) as error:
                self.log.error(f"watchdog disarm failed: {error}")

    def reconfigure(self, config: DriverConfig) -> None:
        """Take the limits of ``config`` at run time (speed, current rate, tension: a checked ``DriverConfig``
        has refused any beyond the hardware's); the bus configuration (ids, mode, registers) must not change."""
        fixed = ("ids", "joint_names", "mode", "current_limit_a", "position_min_rad", "position_max_rad",
                 "watchdog_s", "safety", "position_d_gain")
        changed = [name for name in fixed if getattr(config, name) != getattr(self.config, name)]
        if changed:
            raise ValueError(f"{', '.join(changed)} are set at bring-up; restart the driver to change them")
        self.config = config
        if self.tension_monitor is not None and config.tension_limits is not None:
            self.tension_monitor.limits = config.tension_limits

    # -- commands -------------------------------------------------------------------------------
    def command(self, names: Sequence[str], positions_rad: Sequence[float] = (),
                currents_a: Sequence[float] = ()) -> CommandResult:
        """Set new targets. ``names`` empty means all joints in configured order.

        Positions are used in the position modes, currents (goal current, A) in the current
        modes; a field the mode does not use may be empty. Rejected whole, and counted, on NaN
        or inf, wrong lengths or unknown names; clamped, and counted, past the limits.
        """
        config = self.config
        if self.fault is not None:
            return self._reject("faulted", f"the driver is in the fault state ({self.fault.kind}: "
                                           f"{self.fault.message}); an operator must reset it (eye/reset_fault)")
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
        """Write the goals, read the state, watch for faults; None when no motor could be read (counted).

        The port failing (``OSError``: a USB adapter unplugged; pyserial's SerialException is one) latches a
        ``port_lost`` fault; later cycles try to reconnect with a doubling back-off and never raise.
        """
        now = self.clock()
        if not self.port_ok:
            self._try_reconnect(now)
            return None
        try:
            state = self._cycle(now)
        except PORT_ERRORS as error:
            self._port_lost(error, now)
            return None
        self.cycles += 1
        if state is None:
            self.counts["cycle_read_failed"] += 1
        else:
            self.last_state = state
        return state

    def _cycle(self, now: float) -> MotorState | None:
        if self.torque_enabled:
            self._write_goals(now, hold=self._blind)
        state = self._read_state()
        self._blind = state is None or bool(state.silent_ids)
        config = self.config
        if now - self._hardware_error_read_s >= config.hardware_error_period_s:
            self._hardware_error_read_s = now
            self._read_hardware_errors()
        if config.status_period_cycles and (self.cycles + 1) % config.status_period_cycles == 0:
            self._read_status()
        if state is not None:
            self._watch(state)
        return state

    def _write_goals(self, now: float, hold: bool = False) -> None:
        """Move each goal towards its target, at most ``max_velocity_rad_s`` and ``max_acceleration_rad_s2``
        (a time step of at most ``max_step_s``: after a host stall the goal does not leap), then Sync Write.

        ``hold``: the last reading failed or missed a motor, so the tension monitor cannot see every cable: the
        goals stay where they are (and restart from rest) until a full reading comes. Winding on blind, a
        cable wound against a stiff load had reached 1.6x the maximum tension before a silent motor's fault
        latched (its misses cost the SDK's packet timeouts, about half a second)."""
        config = self.config
        dt = (0.0 if hold or self._last_write_s is None
              else min(max(0.0, now - self._last_write_s), config.max_step_s))
        self._last_write_s = now
        max_current_step = config.max_current_rate_a_s * dt
        position_pulses, current_units = [], []
        for row, device_id in enumerate(config.ids):
            if config.mode.uses_position:
                goal = self._step_goal(row, dt)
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
            if self.tension_monitor is not None:  # the goals act on the motion from now on
                caps = ([min(abs(i), config.current_limit_a) for i in self.goal_current_a] if config.mode.uses_current
                        else [math.inf] * len(config.ids))  # position mode: only the supply bounds the current
                self.tension_monitor.goals_written(self.clock(), self.goal_position_rad, caps)

    def _step_goal(self, row: int, dt: float) -> float:
        """One row's goal after ``dt``: towards the target with bounded speed and acceleration, stopping on it."""
        config = self.config
        goal, target, velocity = self.goal_position_rad[row], self.target_position_rad[row], self._goal_velocity[row]
        if self.fault is not None or dt <= 0.0:
            self._goal_velocity[row] = 0.0
            if self.fault is not None:
                self.goal_position_rad[row] = target  # the hold value, written as is
                return target
            return goal
        distance = target - goal
        a_max, v_max = config.max_acceleration_rad_s2, config.max_velocity_rad_s
        # Fastest speed from which the goal can still stop on the target at a_max: v^2 <= 2 a |d|.
        wanted = math.copysign(min(v_max, math.sqrt(2.0 * a_max * abs(distance)), abs(distance) / dt), distance)
        velocity = min(max(wanted, velocity - a_max * dt), velocity + a_max * dt)
        step = velocity * dt
        if distance == 0.0 or (step - distance) * math.copysign(1.0, distance) >= 0.0:
            goal, velocity = target, 0.0
        else:
            goal += step
        self.goal_position_rad[row], self._goal_velocity[row] = goal, velocity
        return goal

    def _group_read(self, group: sdk.GroupSyncRead, fast: bool) -> int:
        """One Fast Sync Read or Sync Read through the SDK; a reply the SDK chokes on counts as corrupt."""
        try:
            return group.fastSyncRead() if fast else group.txRxPacket()
        except (IndexError, ValueError):  # e.g. a Fast Sync Read answered by a single device's status
            self.port.is_using = False
            self.counts["sdk_parse_error"] += 1
            return sdk.COMM_RX_CORRUPT

    def _read_state(self) -> MotorState | None:
        """Present current, velocity and position of every motor that answers (module doc).

        One Fast Sync Read (then Sync Reads) of the answering motors. When every attempt fails two cycles in a
        row (one such cycle is usually noise, and the reads on their own cost a timeout each), each motor is
        read on its own, so that a silent one (no reply) does not blind the driver to the others: its values are
        NaN, its ID in ``silent_ids``; later cycles read the others as a group and probe it on its own (each
        cycle until the fault latches, then every ``SILENT_PROBE_CYCLES``). ``silent_misses`` misses in a row
        latch a ``silent_motor`` fault.
        """
        config = self.config
        answering = self.answering_ids
        sampled = self.clock()
        values = self._read_group_values(answering) if answering else None
        if values is not None:
            values, sampled = values
        if values is None:
            self._group_failures += 1
            if self._group_failures < 2 and not self.silent_ids:
                return None  # one failed cycle is noise (its retries were spent): try the group again next cycle
            values, probed = {}, config.ids
        else:
            self._group_failures = 0
            probe = self.fault is None or self.cycles % SILENT_PROBE_CYCLES == 0
            probed = tuple(sorted(self.silent_ids)) if probe else ()
        for device_id in probed:
            data, result, error = self.packet_handler.readTxRx(self.port, device_id, PRESENT_BLOCK_ADDRESS,
                                                               PRESENT_BLOCK_SIZE)
            if self._count_result(result, error & 0x7F, device_id) and len(data) >= PRESENT_BLOCK_SIZE:
                values[device_id] = _present_block(data)
        stamp = self.clock()
        for device_id in config.ids:
            if device_id in values:
                if device_id in self.silent_ids:
                    self.log.warning(f"ID {device_id} ({self._name(device_id)}) answers again after "
                                     f"{self._misses[device_id]} missed reads")
                self._misses[device_id] = 0
                self.silent_ids.discard(device_id)
            elif device_id in probed or device_id in answering:
                self._misses[device_id] += 1
                self.counts["silent_reads"] += 1
                if device_id not in self.silent_ids:
                    self.log.error(f"ID {device_id} ({self._name(device_id)}) does not answer: reading the other "
                                   f"motors without it")
                self.silent_ids.add(device_id)
        if not values:
            return None
        position = [values[i][2] if i in values else None for i in config.ids]
        self._previous_pulses = (stamp, {i: values[i][2] for i in values})
        nan = math.nan
        return MotorState(stamp, [units.position_to_rad(p) if p is not None else nan for p in position],
                          [units.velocity_to_rad_s(values[i][1]) if i in values else nan for i in config.ids],
                          [units.current_to_a(values[i][0]) if i in values else nan for i in config.ids],
                          silent_ids=tuple(i for i in config.ids if i not in values), sampled_s=sampled)

    def _read_group_values(self, ids: tuple[int, ...]) -> tuple[dict[int, tuple[int, int, int]], float] | None:
        """``({id: (current, velocity, position)}, sent_s)``: register values from one group read of ``ids`` (with
        retries) and when the request that returned them was sent."""
        group = self._read_group if ids == self.config.ids else self._group_of(PRESENT_BLOCK_ADDRESS,
                                                                               PRESENT_BLOCK_SIZE, ids)
        for attempt in range(self.config.retries + 1):
            fast = self.fast_sync_read_supported and attempt == 0
            sent = self.clock()
            result = self._group_read(group, fast)
            stamp = self.clock()
            if not self._count_result(result):
                if fast:
                    self.counts["fast_sync_read_fallback"] += 1
                    # Only silence suggests firmware without it: a corrupt reply is noise or stuffing.
                    self._fast_failures_in_a_row += result == sdk.COMM_RX_TIMEOUT
                continue
            data_by_id = {device_id: group.data_dict[device_id] for device_id in ids}
            if any(len(data) < PRESENT_BLOCK_SIZE for data in data_by_id.values()):
                self.counts["rx_corrupt"] += 1
                continue
            values = {device_id: _present_block(data) for device_id, data in data_by_id.items()}
            if fast and not self._plausible(values, stamp):
                self.counts["rx_implausible"] += 1
                continue  # the retry is a Sync Read, whose stuffing the SDK does remove
            if any(group.errors.get(i, 0) & 0x80 and not self.status[i].hardware_error for i in ids):
                self._hardware_error_read_s = -math.inf  # an Alert: read Hardware Error Status in this cycle
            if fast:
                self._fast_failures_in_a_row = 0
            elif self._fast_failures_in_a_row >= FAST_SYNC_READ_GIVE_UP and self.fast_sync_read_supported:
                self.fast_sync_read_supported = False
                self.log.warning(f"Fast Sync Read went unanswered {self._fast_failures_in_a_row} times in a row "
                                 f"while Sync Read works (firmware without it?): using Sync Read from now on")
            return values, sent
        return None

    def _plausible(self, values: dict[int, tuple[int, int, int]], stamp: float) -> bool:
        """Reject a Fast Sync Read whose values these motors cannot report.

        Velocities beyond the 1023-unit register range, currents beyond Current Limit's maximum
        1193; positions beyond a turn outside the configured limits (position modes) and, in every
        mode, farther from the previous reading than the top speed allows (plus a turn). This
        catches the one case the SDK's checks miss: dynamixel-sdk 4.1.0 parses a Fast Sync Read
        status without removing byte stuffing, so when the last motor's data holds ``FF FF FD``
        its values come out shifted, into the position bytes (see the README).
        """
        if not all(abs(v) <= 1023 and abs(c) <= 1193 for c, v, _ in values.values()):
            return False
        if self.config.mode.uses_position:
            low, high = self._plausible_position
            if not all(low <= p <= high for _, _, p in values.values()):
                return False
        previous = self._previous_pulses
        if previous is not None:
            reach = units.PULSES_PER_REVOLUTION + 1023 * units.RAD_S_PER_VELOCITY_UNIT / units.RAD_PER_PULSE \
                * max(0.0, stamp - previous[0])
            if any(abs(p - previous[1][i]) > reach for i, (_, _, p) in values.items() if i in previous[1]):
                return False
        return True

    def _read_hardware_errors(self) -> None:
        """Hardware Error Status of the answering motors: in the cycle whose state read carried a new Alert bit
        (:class:`AlertSyncRead` keeps it), and every ``hardware_error_period_s`` as a backstop; a new error
        latches a fault at once."""
        ids = self.answering_ids
        if not ids:
            return
        address = ITEMS["hardware_error_status"].address
        group = self._group_of(address, 1, ids)
        # Plain Sync Read: dynamixel-sdk 4.1.0's Fast Sync Read of this one byte went unanswered over a pty
        # (a 34 ms timeout each cycle, measured), while the six short status packets arrive at once.
        if not self._count_result(self._group_read(group, False)):
            return
        new = {}
        for device_id in ids:
            error = group.getData(device_id, address, 1)
            status = self.status[device_id]
            if error and error != status.hardware_error:
                self.counts["hardware_error"] += 1
                new[device_id] = error
            status.hardware_error = error
        if new:
            listed = ", ".join(f"ID {i} (cable {self._name(i)}) {'+'.join(describe_hardware_error(e))}"
                               for i, e in new.items())
            self._enter_fault(Fault("hardware_error", tuple(new), f"hardware error: {listed}; the motor's firmware "
                                    f"cut its torque; reboot it (eye/reboot), then reset the fault", self.clock()),
                              torque_off=tuple(new))

    def _read_status(self) -> None:
        group_index = self._status_slot
        self._status_slot = (self._status_slot + 1) % len(self._status_groups)
        ids = self.answering_ids
        if not ids:
            return
        address, size = self._status_groups[group_index]
        group = self._group_of(address, size, ids)
        if not self._count_result(self._group_read(group, self.fast_sync_read_supported)):
            return
        for row, device_id in enumerate(self.config.ids):
            if device_id not in ids:
                continue
            status = self.status[device_id]
            if address == ITEMS["bus_watchdog"].address:
                status.watchdog_tripped = group.getData(device_id, address, 1) == BUS_WATCHDOG_TRIPPED
                if status.watchdog_tripped and self.motor_torque[device_id]:
                    self._recover_from_watchdog(row, device_id)
            else:
                status.input_voltage_v = group.getData(device_id, address, 2) * units.V_PER_VOLTAGE_UNIT
                status.temperature_c = group.getData(device_id, address + 2, 1)

    # -- faults ------------------------------------------------------------------------------------
    def _watch(self, state: MotorState) -> None:
        """After each reading: the tension monitor and the silent motors (module doc of :mod:`.safety`)."""
        reacted = self._silent_reacted | set(self.fault.ids if self.fault is not None else ())
        silent = tuple(i for i in self.config.ids
                       if self._misses[i] >= self.config.silent_misses and i not in reacted)
        if silent:
            self._silent_reacted.update(silent)
            names = ", ".join(f"ID {i} (cable {self._name(i)})" for i in silent)
            self._enter_fault(Fault("silent_motor", silent, f"{names} silent for {self.config.silent_misses} reads in "
                                    f"a row: check its cable and power", self.clock()), torque_off=silent)
        monitor = self.tension_monitor
        if monitor is None:
            return
        problems = monitor.update(state.stamp_s if state.sampled_s is None else state.sampled_s, state.current_a,
                                  state.velocity_rad_s, state.position_rad, self.config.joint_names)
        state.tension_n = [float(t) for t in monitor.filtered_n]
        if problems and self.fault is None:
            kind = problems[0][1]
            ids = tuple(self.config.ids[row] for row, k, _ in problems if k == kind)
            self.counts[f"{kind}_detected"] += 1
            self._enter_fault(Fault(kind, ids, "; ".join(m for _, k, m in problems if k == kind), self.clock()))

    def _latch(self, fault: Fault) -> None:
        self.counts[f"fault_{fault.kind}"] += 1
        self.fault_history.append(fault)
        self.log.error(f"FAULT ({fault.kind}): {fault.message}")
        if self.fault is None:
            self.fault = fault
            self._torque_before_fault = self.torque_enabled

    def _enter_fault(self, fault: Fault, torque_off: tuple[int, ...] = ()) -> None:
        """Latch ``fault`` and react at once: every motor's goal := its present position (the plan stops, the
        others hold), and ``torque_off`` motors get Torque Enable 0; ``fault.reacted_s`` once it is on the bus."""
        self._latch(fault)
        config = self.config
        state = self.last_state
        for row, device_id in enumerate(config.ids):
            present = state.position_rad[row] if state is not None else math.nan
            hold = present if math.isfinite(present) else self.goal_position_rad[row]
            hold = min(max(hold, config.position_min_rad), config.position_max_rad)
            self.target_position_rad[row] = self.goal_position_rad[row] = hold
            self._goal_velocity[row] = 0.0
        if self.torque_enabled and config.mode.uses_position:
            self._write_goals(self.clock())
        if torque_off:  # one Sync Write (no status to wait for), then read back
            torque_write = sdk.GroupSyncWrite(self.port, self.packet_handler, ITEMS["torque_enable"].address, 1)
            for device_id in torque_off:
                torque_write.addParam(device_id, [0])
            self._count_result(torque_write.txPacket())
        fault.reacted_s = self.clock()
        for device_id, on in self._read_back_torque(torque_off).items():
            if on is not False:  # e.g. a silent motor: it may have obeyed without answering
                self.log.error(f"torque off for ID {device_id} ({self._name(device_id)}) not confirmed (read back {on})")

    def reset_fault(self) -> str:
        """The operator clears the latched fault; refused (DriverError) while its cause is still there.

        Checks the port, re-reads every motor's Hardware Error Status (a motor in shutdown needs a reboot
        first) and that none is silent; then clears the latch and, if the torque was on before the fault,
        turns it on at the present positions (no jump). Returns what it did.
        """
        fault = self.fault
        if fault is None:
            return "no fault latched"
        if not self.port_ok:
            raise DriverError(f"reset refused: the serial port {self.port.getPortName()} is still lost")
        if self.silent_ids:
            raise DriverError(f"reset refused: IDs {sorted(self.silent_ids)} still do not answer")
        errors = {i: self._read_register(i, "hardware_error_status") for i in self.config.ids}
        errors = {i: e for i, e in errors.items() if e}
        if errors:
            raise DriverError("reset refused: " + ", ".join(f"ID {i} ({self._name(i)}) still reports "
                                                            f"{'+'.join(describe_hardware_error(e))}"
                                                            for i, e in errors.items())
                              + "; reboot it first (eye/reboot)")
        for device_id in self.config.ids:
            self.status[device_id].hardware_error = 0
        torque_on = self._torque_before_fault
        if torque_on:
            try:
                self._set_torque(True)  # goal := present first, so the latch can go without a jump
            except DriverError as error:
                raise DriverError(f"reset refused: torque-on failed, the fault stays latched: {error}") from error
        self.fault = None
        self._misses = {i: 0 for i in self.config.ids}
        self._silent_reacted = set()
        if self.tension_monitor is not None:
            self.tension_monitor.reset()
        self.counts["fault_reset"] += 1
        self.log.warning(f"fault cleared by the operator ({fault.kind}: {fault.message})")
        return f"cleared {fault.kind}; " + ("torque on at the present positions" if torque_on else "torque stays off")

    def _port_lost(self, error: Exception, now: float) -> None:
        self.port.is_using = False
        self.port_ok = False
        self.counts["port_lost"] += 1
        self._backoff_s = self.config.reconnect_backoff_s[0]
        self._reconnect_at = now + self._backoff_s
        self._latch(Fault("port_lost", (), f"serial port {self.port.getPortName()} lost ({error}); the motors' bus "
                          f"watchdogs stop them; reconnecting with back-off", now))
        self.fault.reacted_s = self.fault.reacted_s or self.clock()

    def _try_reconnect(self, now: float) -> bool:
        """Reopen the port when the back-off allows; on success re-read torque and positions (the fault stays)."""
        if now < self._reconnect_at:
            return False
        name = self.port.getPortName()
        try:
            try:
                self.port.closePort()
            except PORT_ERRORS:
                pass
            if not self.port.openPort():
                raise OSError(f"cannot open {name}")
            self.port.is_using = False
            for device_id in self.config.ids:
                if self.packet_handler.ping(self.port, device_id)[1] != sdk.COMM_SUCCESS:
                    raise OSError(f"ID {device_id} does not answer on {name}")
            seen = self._read_back_torque()
            for row, device_id in enumerate(self.config.ids):
                present = units.position_to_rad(self._read_register(device_id, "present_position"))
                self.target_position_rad[row] = self.goal_position_rad[row] = present
                if self._read_register(device_id, "bus_watchdog") == BUS_WATCHDOG_TRIPPED:
                    self._write_register(device_id, "bus_watchdog", 0)  # a tripped watchdog refuses the hold goals
                    self._write_register(device_id, "bus_watchdog", self._watchdog_units)
        except (*PORT_ERRORS, DriverError) as error:
            self.port.is_using = False
            self.counts["reconnect_failed"] += 1
            self._backoff_s = min(2.0 * self._backoff_s, self.config.reconnect_backoff_s[1])
            self._reconnect_at = now + self._backoff_s
            self.log.warning(f"reconnecting to {name} failed ({error}); next try in {self._backoff_s:.1f} s")
            return False
        self.port_ok = True
        self.counts["reconnect"] += 1
        self._last_write_s = None
        self.log.warning(f"reconnected to {name}; torque read back {seen}; holding until the fault is reset")
        return True

    def _recover_from_watchdog(self, row: int, device_id: int) -> None:
        """The host went silent past the watchdog and the motor stopped: resume from where it stopped."""
        self.counts["watchdog_trip"] += 1
        self.log.warning(f"ID {device_id} ({self._name(device_id)}): bus watchdog tripped (the host was silent "
                         f"> {self.config.watchdog_s * 1e3:.0f} ms); resuming from the present position")
        try:
            self._write_register(device_id, "bus_watchdog", 0)
            present = self._read_register(device_id, "present_position")
            self.goal_position_rad[row] = units.position_to_rad(present)
            self._goal_velocity[row] = 0.0          # it stopped: the goal accelerates again from rest
            if self.fault is not None:              # a latched fault holds it where it stopped
                self.target_position_rad[row] = self.goal_position_rad[row]
            self._write_register(device_id, "bus_watchdog", self._watchdog_units)
            self.status[device_id].watchdog_tripped = False
        except DriverError as error:
            self.log.error(str(error))
