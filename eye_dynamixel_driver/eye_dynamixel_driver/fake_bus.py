"""A byte-level fake RS-485 bus of emulated XM430-W210-R motors.

:class:`FakeBus` takes the bytes a host writes, parses them with the
emulator's own Protocol 2.0 codec (:mod:`protocol`), lets each addressed
:class:`~.fake_device.FakeXM430` act on them, and queues the status bytes a
real bus would return: per-device status packets (Ping, Read, Sync Read,
Bulk Read), the single combined packet of Fast Sync/Bulk Read, nothing for
broadcasts. It honours Status Return Level and Return Delay Time, arms and
trips Bus Watchdogs, and steps the motors' dynamics with
:class:`eye_plant_sim.motor.MotorBank` (the plant's motor model, the same
code) so that present position, velocity and current evolve as on the robot.

Options: ``wire_timing`` emulates when each byte is on the wire at
``baud_bps`` (10 bits per byte, one bus for both directions), and
:class:`FaultInjection` drops, corrupts or delays replies, mutes devices and
raises hardware errors, counting each injected fault in ``faults``.

:class:`FakePortHandler` is a ``dynamixel_sdk.PortHandler`` on this bus for
in-process use; :mod:`pty_bridge` serves it on a pseudo-terminal.
"""

from __future__ import annotations

import collections
import errno
import math
import random
import time
from dataclasses import dataclass, field
from typing import Callable, Iterable

import dynamixel_sdk
import numpy as np

from eye_description.description import load_description
from eye_plant_sim.motor import CONTROL_PERIOD_S, MotorBank

from .control_table import BAUD_RATES_BPS, ITEMS, HardwareError
from .fake_device import FakeXM430
from .protocol import (BROADCAST_ID, MAX_DEVICE_ID, CrcMismatch, Instruction, Packet, PacketReader, StatusError,
                       encode_fast_sync_status, encode_status)
from . import units

BITS_PER_BYTE = 10  # start bit, 8 data bits, stop bit
MAX_READ_WAIT_S = 0.05
"""Longest a FakePortHandler read sleeps for bytes in flight (a late reply is waited for by polling)."""
SLEEP_OVERSHOOT_S = 1e-4
"""How late time.sleep typically wakes on Linux; shorter waits are spun, not slept."""
MAX_ADVANCE_S = 5e-3
"""Most motor time simulated per host read or write on the wall clock: the motor model may fall behind the
clock on a loaded machine (slow motion) but never makes the bus wait long for it. On an :class:`EmulatedClock`
nothing waits for the host's CPU, so the motors always catch up with the clock (a host stall there is a stall
of the host, not of the motors)."""


def by_joint(names, values, joint_names, what: str = "effort") -> np.ndarray:
    """One finite value per joint, in ``joint_names`` order, from a JointState's ``names`` and ``values``
    (any order); ValueError names what is wrong with the sample."""
    names, values = list(names), list(values)
    if len(names) != len(values) or sorted(names) != sorted(joint_names):
        raise ValueError(f"need one {what} per joint {list(joint_names)}, got names {names} and "
                         f"{len(values)} {what}s")
    by_name = dict(zip(names, values))
    ordered = np.array([by_name[name] for name in joint_names], dtype=float)
    if not np.all(np.isfinite(ordered)):
        raise ValueError(f"{what}s must be finite, got {values}")
    return ordered


def load_torque_from_tensions(names, tensions_n, joint_names, spindle_radius_m: float) -> np.ndarray:
    """The fake motors' load torque (N·m, in ``joint_names`` order): cable tension × spindle radius.

    ``names``/``tensions_n`` are one cable-tension sample (eye/cable_tensions: JointState names and
    efforts, N), in any order. Raises ValueError naming what is wrong with the sample.
    """
    return by_joint(names, tensions_n, joint_names, "tension") * spindle_radius_m


class EmulatedClock:
    """Emulated time, s, for a fake bus and its host: it runs only when advanced, by the host (:meth:`advance`:
    a test's cycle) and by the waits of a :class:`FakePortHandler` on a bus that keeps it (a reply that never
    comes costs the SDK's packet timeout here, not on the wall clock)."""

    def __init__(self, now_s: float = 0.0):
        self.now = float(now_s)

    def __call__(self) -> float:
        return self.now

    def advance(self, seconds: float) -> None:
        self.now += seconds

    def wait_until(self, time_s: float) -> None:
        self.now = max(self.now, time_s)


@dataclass
class FaultInjection:
    """Fault rates (probabilities per reply or per device-cycle) and the seeded RNG that draws them.

    - ``drop_reply``: a reply packet is lost whole;
    - ``corrupt_reply``: one byte of a reply is flipped (the host sees a CRC error or garbage);
    - ``late_reply``: a reply comes ``late_reply_s`` late (after the host's timeout);
    - ``mute_ids``: devices that never answer (but still obey writes);
    - ``hardware_error``: per device and Sync Write received, a hardware error (``hardware_error_bits``,
      overload by default) is raised, with the Shutdown consequences.
    """

    drop_reply: float = 0.0
    corrupt_reply: float = 0.0
    late_reply: float = 0.0
    late_reply_s: float = 0.05
    mute_ids: frozenset[int] = frozenset()
    hardware_error: float = 0.0
    hardware_error_bits: int = int(HardwareError.OVERLOAD)
    seed: int = 0
    rng: random.Random = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.rng = random.Random(self.seed)

    @property
    def any_reply_fault(self) -> bool:
        return bool(self.drop_reply or self.corrupt_reply or self.late_reply)


#: Integration substep of the emulated motors, s: the firmware's control period. The plant's own studies
#: integrate the same model at 0.25 ms; at 1 ms a 0.5 rad step differs from that by a few mrad while it
#: moves and not at all once settled (test_dynamixel_fake_motor_substep), and costs a quarter of the CPU,
#: which the in-process fake bus leaves to the graph's other nodes.
EMULATION_SUBSTEP_S = CONTROL_PERIOD_S


def default_motor_bank(n: int, initial_position_rad=0.0):
    """The plant's XM430 model (:class:`eye_plant_sim.motor.MotorBank`) for ``n`` motors, spec from eye_description."""
    return MotorBank(load_description().motor, n, initial_position_rad=initial_position_rad,
                     max_substep_s=EMULATION_SUBSTEP_S)


@dataclass(frozen=True)
class Motion:
    """The emulated spindles' motion over one :meth:`FakeBus.advance`: after each control period, the
    time (s, the bus's clock), angle (rad) and speed (rad/s) of every motor, rows in ``ids`` order."""

    times_s: np.ndarray           # (k,)
    positions_rad: np.ndarray     # (k, n)
    velocities_rad_s: np.ndarray  # (k, n)


@dataclass
class _Chunk:
    start_s: float  # when the first byte is fully on the wire (wire timing) or 0
    data: bytes
    sent: int = 0


class FakeBus:
    """Emulated XM430-W210-R devices on one bus, answering real Protocol 2.0 bytes.

    ``ids``: the device IDs, also the order of the motor-model rows. ``baud_bps``:
    the bus bit rate, also written to each device's Baud Rate register when it is
    one the XM430 supports. ``motors``: an object with the MotorBank interface
    (default: :func:`default_motor_bank`). ``clock``: seconds, monotonic.
    ``step_motors=False`` freezes the motors (for benchmarking the host side only).
    ``event_log`` receives one line per torque change, watchdog trip, reboot and injected hardware error.
    ``unsupported_instructions`` get an Instruction Error, as from older firmware (e.g. Fast Sync
    Read before XM430 firmware v45).
    """

    def __init__(self, ids: Iterable[int] = (1, 2, 3, 4, 5, 6), *, baud_bps: int = 57600,
                 wire_timing: bool = False, faults: FaultInjection | None = None, motors=None,
                 initial_position_rad=0.0, clock: Callable[[], float] = time.monotonic,
                 event_log: Callable[[str], None] | None = None, step_motors: bool = True,
                 unsupported_instructions: Iterable[int] = ()):
        self.ids = tuple(int(i) for i in ids)
        if len(set(self.ids)) != len(self.ids) or not all(0 <= i <= MAX_DEVICE_ID for i in self.ids):
            raise ValueError(f"device IDs must be distinct, in 0..{MAX_DEVICE_ID}: {self.ids}")
        baud_value = next((value for value, bps in BAUD_RATES_BPS.items() if bps == baud_bps), None)
        self._device_rows = [FakeXM430(i, baud_value) for i in self.ids]  # in the motor model's row order
        self.devices = {device.id: device for device in self._device_rows}
        self.baud_bps = int(baud_bps)
        self.wire_timing = wire_timing
        self.faults = faults or FaultInjection()
        self.fault_counts: collections.Counter = collections.Counter()
        self.clock = clock
        self.event_log = event_log
        self.step_motors = step_motors
        self._handlers = {code: handler for code, handler in _HANDLERS.items() if code not in set(unsupported_instructions)}
        self.step_on_io = True
        self._max_advance_s = None if isinstance(clock, EmulatedClock) else MAX_ADVANCE_S
        #: Keep the motors' motion of each advance in :attr:`motion` (a lockstep driver hands it to the plant).
        self.record_motion = False
        self.motion: Motion | None = None
        self.log_goal_writes = False
        """Log each Sync Write of Goal Position with its arrival time (to measure plan timing from outside)."""
        """Step the motors on every host read and write (in process); a server clears it and calls advance()."""
        self.motors = motors if motors is not None else default_motor_bank(len(self.ids), initial_position_rad)
        self.load_torque_nm = np.zeros(len(self.ids))
        self._reader = PacketReader()
        self._out: collections.deque[_Chunk] = collections.deque()
        self._bus_free_s = 0.0
        self._last_step_s = self.clock()
        self._goals_cache: dict | None = None
        self._torque_logged = [False] * len(self.ids)
        self.bytes_in = 0
        self.bytes_out = 0
        self.packets_in = 0
        self.replies = 0
        """Status packets the devices sent (before any injected drop)."""
        present = units.rad_to_position(np.broadcast_to(np.asarray(self.motors.position_rad, float),
                                                        (len(self.ids),)))
        for row, device in enumerate(self._device_rows):
            device.reboot(int(present[row]))
        self._store_present()

    # -- host side --------------------------------------------------------------------------------
    def write(self, data: bytes) -> int:
        """The host puts ``data`` on the bus; return the number of bytes taken."""
        now = self.clock()
        if self.step_on_io:
            self.advance(now, self._max_advance_s)
            now = self.clock()  # the packet is handled after the emulator's own work
        else:
            self._check_watchdogs(now)  # a trip happens before the packet that comes too late
        data = bytes(data)
        self.bytes_in += len(data)
        if self.wire_timing:
            start = max(now, self._bus_free_s)
            arrived = start + len(data) * self._byte_time_s
        else:
            arrived = now
        self._bus_free_s = arrived
        for packet in self._reader.feed(data):
            self._handle(packet, arrived)
        return len(data)

    def available(self) -> int:
        """Bytes the host can read now."""
        now = self.clock()
        if self.step_on_io:
            self.advance(now, self._max_advance_s)
        return sum(self._ready(chunk, now) for chunk in self._out)

    def read(self, size: int) -> bytes:
        """Up to ``size`` of the bytes that have reached the host by now."""
        now = self.clock()
        if self.step_on_io:
            self.advance(now, self._max_advance_s)
        out = bytearray()
        while self._out and len(out) < size:
            chunk = self._out[0]
            ready = self._ready(chunk, now)
            take = min(ready, size - len(out))
            out += chunk.data[chunk.sent:chunk.sent + take]
            chunk.sent += take
            if chunk.sent == len(chunk.data):
                self._out.popleft()
            elif take == ready:
                break
        return bytes(out)

    def clear_input(self) -> None:
        """The host flushes its receive buffer: bytes already arrived are dropped, later ones still come."""
        now = self.clock()
        while self._out:
            chunk = self._out[0]
            ready = self._ready(chunk, now)
            chunk.sent += ready
            if chunk.sent < len(chunk.data):
                break
            self._out.popleft()
        self._reader.reset()

    def ready_time(self, size: int) -> float | None:
        """When ``size`` more bytes (or all those queued, if fewer) will have reached the host; None if none are queued."""
        remaining = size
        for chunk in self._out:
            left = len(chunk.data) - chunk.sent
            if left <= 0:
                continue
            take = min(left, remaining)
            remaining -= take
            end = chunk.start_s + (chunk.sent + take) * self._byte_time_s if self.wire_timing else chunk.start_s
            if remaining == 0:
                return end
        return end if remaining < size else None

    def next_output_time(self) -> float | None:
        """When the next queued byte reaches the host (for a pty server's sleep), or None."""
        for chunk in self._out:
            if chunk.sent < len(chunk.data):
                return chunk.start_s + (chunk.sent + 1) * self._byte_time_s if self.wire_timing else chunk.start_s
        return None

    @property
    def _byte_time_s(self) -> float:
        return BITS_PER_BYTE / self.baud_bps

    def _ready(self, chunk: _Chunk, now: float) -> int:
        remaining = len(chunk.data) - chunk.sent
        if now < chunk.start_s:
            return 0
        if not self.wire_timing:
            return remaining
        arrived = int((now - chunk.start_s) / self._byte_time_s) + 1
        return max(0, min(len(chunk.data), arrived) - chunk.sent)

    # -- coupling and time ------------------------------------------------------------------------
    def set_load_torque(self, torque_nm) -> None:
        """Load torque on each motor's output shaft, N·m, in ``ids`` order (cable tension x spindle radius)."""
        torque = np.asarray(torque_nm, dtype=float)
        if torque.shape != (len(self.ids),) or not np.all(np.isfinite(torque)):
            raise ValueError(f"load torque must be {len(self.ids)} finite values, got {torque_nm!r}")
        self.load_torque_nm = torque

    def advance(self, now: float | None = None, max_advance_s: float | None = None) -> None:
        """Check the watchdogs at ``now`` and step the motors by the whole control periods elapsed.

        The motors advance in steps of the XM430's 1 ms control period, so the present
        values change at most once a millisecond, as on the device. ``max_advance_s`` caps
        the motor time simulated in one call (a server stays responsive while it catches
        up; if the motor model runs slower than real time, :attr:`motor_lag_s` grows).
        """
        now = self.clock() if now is None else now
        self._check_watchdogs(now)
        # A period ends within a nanosecond of its time (a simulated clock's 5 ms is 4.999999... periods).
        periods = math.floor((now - self._last_step_s) / CONTROL_PERIOD_S + 1e-6)
        if periods <= 0 or not self.step_motors:
            return
        if max_advance_s is not None:
            periods = max(1, min(periods, math.floor(max_advance_s / CONTROL_PERIOD_S)))
        start = self._last_step_s
        self._last_step_s += periods * CONTROL_PERIOD_S
        if self._goals_cache is None:
            self._goals_cache = self._goals()
        trace = [] if self.record_motion else None
        self.motors.step(periods * CONTROL_PERIOD_S, **self._goals_cache, load_torque_nm=self.load_torque_nm,
                         trace=trace)
        if trace is not None:
            self.motion = Motion(start + CONTROL_PERIOD_S * np.arange(1, len(trace) + 1),
                                 np.array([p for p, _ in trace]), np.array([v for _, v in trace]))
        self._store_present()

    @property
    def motor_lag_s(self) -> float:
        """How far the motor model is behind the clock."""
        return max(0.0, self.clock() - self._last_step_s) if self.step_motors else 0.0

    def _check_watchdogs(self, now: float) -> None:
        for device in self.devices.values():
            if device.watchdog_expired(now):
                silence_ms = (now - device.last_instruction_s) * 1e3
                device.trip_watchdog()
                self._goals_cache = None
                self._log(f"ID {device.id}: bus watchdog tripped after {silence_ms:.1f} ms without an "
                          f"instruction (limit {device.watchdog_period_s * 1e3:.0f} ms); motor stopped")

    def _goals(self) -> dict:
        devices = self._device_rows

        def column(name):
            return np.array([d.get(name) for d in devices], dtype=float)

        return dict(
            mode=np.array([d.get("operating_mode") for d in devices], dtype=int),
            torque_enabled=np.array([d.torque_enabled for d in devices], dtype=bool),
            goal_position_rad=units.position_to_rad(column("goal_position")),
            goal_velocity_rad_s=units.velocity_to_rad_s(column("goal_velocity")),
            goal_current_a=units.current_to_a(column("goal_current")),
            goal_pwm=units.pwm_to_fraction(column("goal_pwm")),
            profile_velocity_rad_s=units.velocity_to_rad_s(column("profile_velocity")),
            profile_acceleration_rad_s2=units.acceleration_to_rad_s2(column("profile_acceleration")),
            current_limit_a=units.current_to_a(column("current_limit")),
            position_d_gain=column("position_d_gain"),
        )

    def _store_present(self) -> None:
        position = units.rad_to_position(np.asarray(self.motors.position_rad, dtype=float))
        velocity = units.rad_s_to_velocity(np.asarray(self.motors.velocity_rad_s, dtype=float))
        current = units.a_to_current(np.asarray(self.motors.current_a, dtype=float))
        tick_ms = int(self._last_step_s * 1e3) % 32768
        for row, device in enumerate(self._device_rows):
            device.set_present("present_position", int(position[row]))
            device.set_present("present_velocity", int(velocity[row]))
            device.set_present("present_current", int(np.clip(current[row], -32768, 32767)))
            device.set_present("moving", int(abs(velocity[row]) > device.get("moving_threshold")))
            device.set_present("realtime_tick", tick_ms)

    def _log(self, message: str) -> None:
        if self.event_log is not None:
            self.event_log(message)

    # -- instruction handling ---------------------------------------------------------------------
    def _handle(self, packet: Packet | CrcMismatch, now: float) -> None:
        self.packets_in += 1
        if isinstance(packet, CrcMismatch):
            device = self.devices.get(packet.packet_id)
            if device is not None:
                self._reply(device, encode_status(device.id, device.error_byte(StatusError.CRC)), now)
            return
        if packet.is_status:
            return  # another device's answer echoed on the half-duplex line
        if packet.instruction not in _READ_ONLY_INSTRUCTIONS:
            self._goals_cache = None
        handler = self._handlers.get(packet.instruction)
        targets = self._targets(packet)
        for device in targets:
            device.heard(now)
        if handler is None:
            if packet.id != BROADCAST_ID and packet.id in self.devices:
                device = self.devices[packet.id]
                self._reply(device, encode_status(device.id, device.error_byte(StatusError.INSTRUCTION)), now)
            return
        handler(self, packet, now)
        if packet.instruction not in _READ_ONLY_INSTRUCTIONS:
            if self.event_log is not None:
                torque = [device.torque_enabled for device in self._device_rows]
                for device, before, after in zip(self._device_rows, self._torque_logged, torque):
                    if before != after:
                        self._log(f"ID {device.id}: torque {'on' if after else 'off'}")
                self._torque_logged = torque
            # A write to ID (7) readdresses the device at once; two devices may then share an ID, and
            # the first in the motor order answers, as far as this emulation goes.
            self.devices = {}
            for device in self._device_rows:
                self.devices.setdefault(device.id, device)

    def _targets(self, packet: Packet) -> list[FakeXM430]:
        if packet.id != BROADCAST_ID:
            device = self.devices.get(packet.id)
            return [device] if device is not None else []
        if packet.instruction in (Instruction.SYNC_READ, Instruction.FAST_SYNC_READ):
            return [self.devices[i] for i in packet.params[4:] if i in self.devices]
        if packet.instruction == Instruction.SYNC_WRITE and len(packet.params) >= 4:
            length = packet.params[2] | (packet.params[3] << 8)
            ids = packet.params[4::length + 1]
            return [self.devices[i] for i in ids if i in self.devices]
        if packet.instruction in (Instruction.BULK_READ, Instruction.FAST_BULK_READ):
            return [self.devices[i] for i in packet.params[0::5] if i in self.devices]
        if packet.instruction == Instruction.BULK_WRITE:
            return [self.devices[i] for i, _, _ in _bulk_write_entries(packet.params) if i in self.devices]
        return list(self.devices.values())

    def _answers(self, device: FakeXM430, instruction: int) -> bool:
        """Status Return Level: 0 answers Ping only, 1 Ping and reads, 2 everything."""
        level = device.get("status_return_level")
        if instruction == Instruction.PING:
            return True
        if instruction in (Instruction.READ, Instruction.SYNC_READ, Instruction.FAST_SYNC_READ,
                           Instruction.BULK_READ, Instruction.FAST_BULK_READ):
            return level >= 1
        return level >= 2

    def _reply(self, device: FakeXM430, data: bytes, now: float, instruction: int | None = None) -> None:
        """Queue one status packet from ``device``, with its Return Delay Time and any injected fault."""
        if instruction is not None and not self._answers(device, instruction):
            return
        if device.id in self.faults.mute_ids:
            self.fault_counts["mute"] += 1
            return
        self._queue(data, now, device.get("return_delay_time") * units.S_PER_RETURN_DELAY_UNIT)

    def _queue(self, data: bytes, now: float, delay_s: float) -> None:
        faults, rng = self.faults, self.faults.rng
        self.replies += 1
        late_s = 0.0
        if faults.any_reply_fault:
            draw = rng.random()
            if draw < faults.drop_reply:
                self.fault_counts["drop"] += 1
                return
            draw -= faults.drop_reply
            if draw < faults.corrupt_reply:
                self.fault_counts["corrupt"] += 1
                index = rng.randrange(len(data))
                data = data[:index] + bytes((data[index] ^ (1 << rng.randrange(8)),)) + data[index + 1:]
            else:
                draw -= faults.corrupt_reply
                if draw < faults.late_reply:
                    self.fault_counts["late"] += 1
                    late_s = faults.late_reply_s
        if self.wire_timing:
            start = max(now + delay_s + late_s, self._bus_free_s)
            self._bus_free_s = start + len(data) * self._byte_time_s
        else:
            start = now + late_s  # without wire timing, replies are instant unless made late
        self.bytes_out += len(data)
        self._out.append(_Chunk(start, data))

    def _inject_hardware_errors(self, devices: list[FakeXM430]) -> None:
        faults = self.faults
        if not faults.hardware_error:
            return
        for device in devices:
            if faults.rng.random() < faults.hardware_error:
                self.fault_counts["hardware_error"] += 1
                device.raise_hardware_error(faults.hardware_error_bits)
                self._log(f"ID {device.id}: injected hardware error 0x{faults.hardware_error_bits:02X}")

    # Each handler: (bus, packet, now) -> None; replies are queued in device order.
    def _ping(self, packet: Packet, now: float) -> None:
        for device in self._targets(packet):
            model = device.get("model_number")
            params = bytes((model & 0xFF, model >> 8, device.get("firmware_version")))
            self._reply(device, encode_status(device.id, device.error_byte(), params), now, Instruction.PING)

    def _read(self, packet: Packet, now: float) -> None:
        device = self.devices.get(packet.id)
        if device is None or packet.id == BROADCAST_ID:
            return
        if len(packet.params) != 4:
            self._reply(device, encode_status(device.id, device.error_byte(StatusError.DATA_LENGTH)), now,
                        Instruction.READ)
            return
        address, length = _word(packet.params, 0), _word(packet.params, 2)
        error, data = device.read(address, length)
        self._reply(device, encode_status(device.id, device.error_byte(error), data), now, Instruction.READ)

    def _write(self, packet: Packet, now: float) -> None:
        self._write_like(packet, now, lambda device, address, data: device.write(address, data, now))

    def _reg_write(self, packet: Packet, now: float) -> None:
        self._write_like(packet, now, lambda device, address, data: device.reg_write(address, data))

    def _write_like(self, packet: Packet, now: float, apply) -> None:
        for device in self._targets(packet):
            answering_id = device.id  # a write to ID is answered from the ID it was sent to
            if len(packet.params) < 3:
                error = StatusError.DATA_LENGTH
            else:
                error = apply(device, _word(packet.params, 0), packet.params[2:])
            if packet.id != BROADCAST_ID:
                self._reply(device, encode_status(answering_id, device.error_byte(error)), now, packet.instruction)

    def _action(self, packet: Packet, now: float) -> None:
        for device in self._targets(packet):
            error = device.action(now)
            if packet.id != BROADCAST_ID:
                self._reply(device, encode_status(device.id, device.error_byte(error)), now, packet.instruction)

    def _reboot(self, packet: Packet, now: float) -> None:
        for device in self._targets(packet):
            if packet.id != BROADCAST_ID:
                self._reply(device, encode_status(device.id, device.error_byte()), now, packet.instruction)
            device.reboot(device.get("present_position"))
            self._log(f"ID {device.id}: rebooted")

    def _factory_reset(self, packet: Packet, now: float) -> None:
        option = packet.params[0] if packet.params else 0xFF
        for device in self._targets(packet):
            error = device.factory_reset(option)
            if packet.id != BROADCAST_ID:
                self._reply(device, encode_status(device.id, device.error_byte(error)), now, packet.instruction)

    def _clear(self, packet: Packet, now: float) -> None:
        for device in self._targets(packet):
            if packet.params != bytes((0x01, 0x44, 0x58, 0x4C, 0x22)):
                error = StatusError.DATA_RANGE
            elif device.torque_enabled:
                error = StatusError.RESULT_FAIL
            else:
                error = StatusError.NONE  # multi-turn clear: the emulated position stays within its turn
            if packet.id != BROADCAST_ID:
                self._reply(device, encode_status(device.id, device.error_byte(error)), now, packet.instruction)

    def _sync_read(self, packet: Packet, now: float) -> None:
        if len(packet.params) < 5:
            return
        address, length = _word(packet.params, 0), _word(packet.params, 2)
        for device_id in packet.params[4:]:
            device = self.devices.get(device_id)
            if device is None:
                continue
            error, data = device.read(address, length)
            self._reply(device, encode_status(device.id, device.error_byte(error), data), now, packet.instruction)

    def _fast_sync_read(self, packet: Packet, now: float) -> None:
        if len(packet.params) < 5:
            return
        address, length = _word(packet.params, 0), _word(packet.params, 2)
        self._fast_reply([(device_id, address, length) for device_id in packet.params[4:]], now, packet.instruction)

    def _fast_reply(self, requests: list[tuple[int, int, int]], now: float, instruction: int) -> None:
        """One packet built by the devices in turn; a device that does not answer cuts it short."""
        entries = []
        delay_s = 0.0
        cut = False
        for index, (device_id, address, length) in enumerate(requests):
            device = self.devices.get(device_id)
            if device is None or device.id in self.faults.mute_ids or not self._answers(device, instruction):
                if device is not None and device.id in self.faults.mute_ids:
                    self.fault_counts["mute"] += 1
                cut = True
                break
            if index == 0:
                delay_s = device.get("return_delay_time") * units.S_PER_RETURN_DELAY_UNIT
            error, data = device.read(address, length)
            entries.append((device.error_byte(error), device.id, data if not error else bytes(length)))
        if not entries:
            return
        data = encode_fast_sync_status(entries)
        if cut:
            data = data[:-2]  # the packet stops where the silent device should have spoken
        self._queue(data, now, delay_s)

    def _sync_write(self, packet: Packet, now: float) -> None:
        params = packet.params
        if len(params) < 4:
            return
        address, length = _word(params, 0), _word(params, 2)
        stride = length + 1
        targets = []
        for start in range(4, len(params) - length, stride):
            device = self.devices.get(params[start])
            if device is not None:
                device.write(address, params[start + 1:start + stride], now)
                targets.append(device)
        if self.log_goal_writes and address == ITEMS["goal_position"].address:
            self._log(f"goal positions arrived at {now:.6f}: " + " ".join(
                f"{device.id}={device.get('goal_position')}" for device in targets))
        self._inject_hardware_errors(targets)

    def _bulk_read(self, packet: Packet, now: float) -> None:
        for start in range(0, len(packet.params) - 4, 5):
            device = self.devices.get(packet.params[start])
            if device is None:
                continue
            error, data = device.read(_word(packet.params, start + 1), _word(packet.params, start + 3))
            self._reply(device, encode_status(device.id, device.error_byte(error), data), now, packet.instruction)

    def _fast_bulk_read(self, packet: Packet, now: float) -> None:
        requests = [(packet.params[s], _word(packet.params, s + 1), _word(packet.params, s + 3))
                    for s in range(0, len(packet.params) - 4, 5)]
        self._fast_reply(requests, now, packet.instruction)

    def _bulk_write(self, packet: Packet, now: float) -> None:
        for device_id, address, data in _bulk_write_entries(packet.params):
            device = self.devices.get(device_id)
            if device is not None:
                device.write(address, data, now)


def _word(data: bytes, index: int) -> int:
    return data[index] | (data[index + 1] << 8)


def _bulk_write_entries(params: bytes) -> list[tuple[int, int, bytes]]:
    entries, index = [], 0
    while index + 5 <= len(params):
        length = _word(params, index + 3)
        entries.append((params[index], _word(params, index + 1), params[index + 5:index + 5 + length]))
        index += 5 + length
    return entries


_READ_ONLY_INSTRUCTIONS = frozenset({Instruction.PING, Instruction.READ, Instruction.SYNC_READ,
                                    Instruction.FAST_SYNC_READ, Instruction.BULK_READ, Instruction.FAST_BULK_READ})

_HANDLERS = {
    Instruction.PING: FakeBus._ping,
    Instruction.READ: FakeBus._read,
    Instruction.WRITE: FakeBus._write,
    Instruction.REG_WRITE: FakeBus._reg_write,
    Instruction.ACTION: FakeBus._action,
    Instruction.FACTORY_RESET: FakeBus._factory_reset,
    Instruction.REBOOT: FakeBus._reboot,
    Instruction.CLEAR: FakeBus._clear,
    Instruction.SYNC_READ: FakeBus._sync_read,
    Instruction.FAST_SYNC_READ: FakeBus._fast_sync_read,
    Instruction.SYNC_WRITE: FakeBus._sync_write,
    Instruction.BULK_READ: FakeBus._bulk_read,
    Instruction.FAST_BULK_READ: FakeBus._fast_bulk_read,
    Instruction.BULK_WRITE: FakeBus._bulk_write,
}


class FakePortHandler(dynamixel_sdk.PortHandler):
    """A ``dynamixel_sdk.PortHandler`` wired to a :class:`FakeBus` instead of a serial port.

    The SDK's PacketHandler and group reads/writes use it unchanged, timeouts included (they
    assume the SDK's ``LATENCY_TIMER``, as on a real port). On a bus whose clock is an
    :class:`EmulatedClock` the SDK's packet timeouts run on that clock: a read waits, in emulated
    time, for the bytes on their way or, if none will come before the SDK's deadline, until the
    deadline, so a lost reply costs 34 ms of emulated time and no wall time (the SDK's protocol code
    still runs, and still decides). :meth:`unplug` makes it behave as a
    USB adapter pulled out mid-run: every read and write raises ``OSError`` (``EIO``, what pyserial
    raises as ``SerialException``) and opening it fails, until :meth:`replug`. The motors behind it
    keep running (and their bus watchdogs keep counting).
    """

    def __init__(self, bus: FakeBus, port_name: str = "fake"):
        super().__init__(port_name)
        self.bus = bus
        self.unplugged = False

    def unplug(self) -> None:
        self.unplugged = True

    def replug(self) -> None:
        self.unplugged = False

    def _check_plugged(self) -> None:
        if self.unplugged:
            raise OSError(errno.EIO, f"{self.port_name}: device disconnected (fake bus unplugged)")

    def setupPort(self, cflag_baud):
        self._check_plugged()
        self.is_open = True
        self.tx_time_per_byte = (1000.0 / self.baudrate) * BITS_PER_BYTE
        self.bus.clear_input()
        return True

    def closePort(self):
        self.is_open = False

    def clearPort(self):
        self._check_plugged()
        self.bus.clear_input()

    def getBytesAvailable(self):
        self._check_plugged()
        return self.bus.available()

    def getCurrentTime(self):
        """The SDK's time base for packet timeouts, ms: an emulated bus clock's, else the SDK's (the wall clock)."""
        clock = self.bus.clock
        return clock() * 1e3 if isinstance(clock, EmulatedClock) else super().getCurrentTime()

    def readPort(self, length):
        """Like a blocking serial read: wait (sleeping, not spinning) for bytes already on their way,
        but never past the SDK's packet timeout, so a late reply is still late. On an emulated clock
        the wait passes on that clock, to the bytes or just past the deadline (the SDK's check is strict)."""
        self._check_plugged()
        ready = self.bus.ready_time(length)
        clock = self.bus.clock
        if isinstance(clock, EmulatedClock):
            deadline_s = (self.packet_start_time + self.packet_timeout) * 1e-3
            clock.wait_until(ready if ready is not None and ready <= deadline_s else deadline_s + 1e-6)
        elif ready is not None:
            timeout_left_s = (self.packet_timeout - self.getTimeSinceStart()) / 1e3
            wait = min(ready - self.bus.clock(), timeout_left_s, MAX_READ_WAIT_S)
            if wait > SLEEP_OVERSHOOT_S:
                time.sleep(wait - SLEEP_OVERSHOOT_S)  # the SDK's polling loop spins for the rest
        return self.bus.read(length)

    def writePort(self, packet):
        self._check_plugged()
        return self.bus.write(bytes(packet))
