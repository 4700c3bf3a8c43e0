"""Serve a :class:`~.fake_bus.FakeBus` on a pseudo-terminal, so any serial client can use it.

The slave side (``/dev/pts/N``) behaves like the USB adapter's tty: open it
with pyserial, ``dynamixel_sdk.PortHandler`` or the ROBOTIS examples. The
server holds the slave open itself, so clients may come and go. It wakes at
least every millisecond to step the motors and the bus watchdogs, and when
wire timing is on, writes each byte no earlier than it reaches the host.

:attr:`PtyBridge.link` is a stable symlink to the current pty, like the
``/dev/serial/by-id/...`` link of a USB adapter. :meth:`PtyBridge.unplug`
pulls the adapter out: the pty is closed, so a client's reads and writes fail
with ``EIO`` (pyserial: ``SerialException``), while the motors run on;
:meth:`PtyBridge.replug` plugs it back as a new pty behind the same link.
"""

from __future__ import annotations

import errno
import os
import select
import tempfile
import threading
import time
import tty

from .fake_bus import CONTROL_PERIOD_S, FakeBus

IDLE_TICK_S = 1e-3
MAX_MOTOR_DUTY = 0.7


class PtyBridge:
    """A pty whose master end is the fake bus. Use :meth:`serve` (blocking) or :meth:`start` (thread)."""

    def __init__(self, bus: FakeBus, link: str | None = None):
        """``link``: where the stable symlink goes (its directory must exist; a symlink already there is
        replaced, and removed on :meth:`close`); default: ``ttyDXL`` in a temporary directory."""
        self.bus = bus
        self._link_dir = None if link is not None else tempfile.TemporaryDirectory(prefix="eye-bus-")
        self.link = link if link is not None else os.path.join(self._link_dir.name, "ttyDXL")
        self._lock = threading.Lock()
        self._open_pty()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _open_pty(self) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self.path = os.ttyname(self._slave)
        staged = self.link + ".new"
        os.symlink(self.path, staged)
        os.replace(staged, self.link)
        self.unplugged = False

    def unplug(self) -> None:
        """The adapter is pulled out: the pty goes away (clients get EIO); the motors and watchdogs run on."""
        with self._lock:
            if not self.unplugged:
                self.unplugged = True
                self._close_fds()

    def replug(self) -> None:
        """Plugged back in: a new pty behind the same :attr:`link`."""
        with self._lock:
            if self.unplugged:
                self._open_pty()

    def _close_fds(self) -> None:
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass

    def serve(self, duration_s: float | None = None) -> None:
        """Relay bytes until :meth:`stop` (or ``duration_s``).

        Instructions are answered as soon as they arrive, from the motors' latest
        state; the motor model is stepped between packets, one 1 ms control period
        at a time, so an answer waits for at most one step of it. The stepping takes
        at most ``MAX_MOTOR_DUTY`` of the wall time: on a loaded machine the motors
        then fall behind the clock (slow motion), while the server stays a process
        that sleeps, which the scheduler wakes promptly when a packet comes.
        """
        end = None if duration_s is None else time.monotonic() + duration_s
        bus = self.bus
        bus.step_on_io = False
        rest_until = 0.0
        while not self._stop.is_set() and (end is None or time.monotonic() < end):
            if self.unplugged:
                time.sleep(IDLE_TICK_S)
                bus.advance(max_advance_s=CONTROL_PERIOD_S)
                continue
            with self._lock:
                if self.unplugged:
                    continue
                rest_until = self._serve_once(bus, rest_until)

    def _serve_once(self, bus: FakeBus, rest_until: float) -> float:
        """Relay what the host sent and what the bus answers; step the motors when their rest is over."""
        master = self._master
        now = time.monotonic()
        timeout = IDLE_TICK_S if now >= rest_until else rest_until - now
        next_out = bus.next_output_time()
        if next_out is not None:
            timeout = min(timeout, max(0.0, next_out - bus.clock()))
        readable, _, _ = select.select([master], [], [], timeout)
        if readable:
            try:
                data = os.read(master, 4096)
            except OSError as error:
                if error.errno not in (errno.EAGAIN, errno.EIO):
                    raise
                data = b""
            if data:
                bus.write(data)
        self._flush()
        if time.monotonic() >= rest_until:
            started = time.monotonic()
            bus.advance(max_advance_s=CONTROL_PERIOD_S)
            finished = time.monotonic()
            rest_until = finished + (finished - started) * (1.0 / MAX_MOTOR_DUTY - 1.0)
            self._flush()
        return rest_until

    def _flush(self) -> None:
        out = self.bus.read(4096)
        if out:
            try:
                os.write(self._master, out)
            except OSError as error:
                if error.errno != errno.EAGAIN:
                    raise

    def start(self) -> "PtyBridge":
        self._thread = threading.Thread(target=self.serve, name="eye-bus-pty", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    def close(self) -> None:
        self.stop()
        if not self.unplugged:
            self._close_fds()
        if self._link_dir is not None:
            self._link_dir.cleanup()
        elif os.path.islink(self.link):
            os.unlink(self.link)

    def __enter__(self) -> "PtyBridge":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
