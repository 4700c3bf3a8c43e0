"""The plant's side of the lockstep graph (no rclpy): when the simulation may take its next step.

In a lockstep graph the plant owns simulated time. Its tick is a handshake with the graph:

1. The plant holds the eye's state at ``t`` (published, stamped ``t``). It asks the motors to
   advance to ``t + h``: one ``eye/motor_step`` message, stamped ``t + h``, whose efforts are the
   load torques on the motor shafts (tension × spindle radius at ``t``, held over the step), and
   ``/clock`` = ``t + h`` for every other node.
2. The driver steps its emulated motors to ``t + h`` under that load, runs its bus cycle there
   (the plan sampled at ``t + h``), publishes ``eye/motor_states`` stamped ``t + h`` (the bus
   reading, for everyone), and ``eye/motor_motion``: the emulated spindles' angles after each
   1 ms control period of the step (trajectory_msgs/JointTrajectory stamped ``t``).
3. With that motion the plant integrates the eye from ``t`` to ``t + h`` (the cables are wound by
   the spindles themselves, not by their 1.5 mrad position-register steps, which would scatter
   the eye's rest orientation by about 0.01°), publishes the state at ``t + h``, and asks for the
   next step, as soon as
   - every **gate** (a node that scripts the experiment, e.g. ``eye-demo``) has released
     simulated time at least up to the next step, on its ``rosgraph_msgs/Clock`` topic; and
   - if the next step renders a camera frame, every **frame consumer** (the vision node) has
     reported, on its ``rosgraph_msgs/Clock`` topic, the stamp of the previous frame (before the
     first frame: 0, meaning it is subscribed and ready); and
   - the graph does not run ahead of ``max_real_time_factor`` × the wall clock.

Everything a node does with simulated time then follows from the messages' contents and
stamps, not from when they arrive: the same inputs give the same run on any machine and under
any load; a slow machine runs slower than real time. :class:`Lockstep` keeps the bookkeeping
in integer nanoseconds and says what the next step waits for (:meth:`Lockstep.blocker`) and
for how long each cause has held it up (:meth:`Lockstep.take_waits`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

#: Wall seconds a step may fall behind its real-time-factor schedule before the schedule restarts
#: from the present (after a stall the graph does not race to catch up).
RESCHEDULE_AFTER_S = 0.1

DRIVER = "driver"
REAL_TIME = "real_time_factor"


@dataclass
class Lockstep:
    """Lockstep bookkeeping of one plant (module doc). Times in ns of simulated time, wall times in s."""

    step_ns: int
    gates: tuple[str, ...] = ()
    frame_consumers: tuple[str, ...] = ()
    max_real_time_factor: float = 1.0
    time_ns: int = 0
    #: The step asked for whose motor report has not come yet.
    awaiting_ns: int | None = None
    #: Stamp of the last camera frame published.
    last_frame_ns: int | None = None
    released_ns: dict[str, int] = field(default_factory=dict)
    frames_done_ns: dict[str, int] = field(default_factory=dict)
    _schedule: tuple[float, int] | None = None
    _waits: dict[str, float] = field(default_factory=dict)
    _blocked: tuple[str, float] | None = None
    _blocked_since: float = 0.0

    def __post_init__(self) -> None:
        if self.step_ns <= 0:
            raise ValueError(f"the lockstep tick must be > 0 ns, got {self.step_ns}")
        if not self.max_real_time_factor > 0.0:
            raise ValueError(f"max_real_time_factor must be > 0, got {self.max_real_time_factor}")
        self.released_ns = {gate: -1 for gate in self.gates}
        self.frames_done_ns = {consumer: -1 for consumer in self.frame_consumers}

    @property
    def next_ns(self) -> int:
        return self.time_ns + self.step_ns

    # -- inputs ---------------------------------------------------------------------------------------
    def release(self, gate: str, until_ns: int) -> None:
        """``gate`` lets simulated time run up to ``until_ns`` (a release never goes back)."""
        self.released_ns[gate] = max(self.released_ns[gate], int(until_ns))

    def frame_done(self, consumer: str, stamp_ns: int) -> None:
        """``consumer`` has processed every frame up to ``stamp_ns``."""
        self.frames_done_ns[consumer] = max(self.frames_done_ns[consumer], int(stamp_ns))

    def frame_published(self, stamp_ns: int) -> None:
        self.last_frame_ns = int(stamp_ns)

    def report(self, stamp_ns: int) -> bool:
        """A motor report stamped ``stamp_ns`` came; True when it is the one the step waits for."""
        if self.awaiting_ns is None or int(stamp_ns) != self.awaiting_ns:
            return False
        self.time_ns, self.awaiting_ns = self.awaiting_ns, None
        return True

    # -- the next step --------------------------------------------------------------------------------
    def blocker(self, wall_s: float, frame_due: bool) -> str | None:
        """What the next step waits for, or None when it may be asked for now.

        ``frame_due``: whether the state at :attr:`next_ns` gets a camera frame.
        """
        if self.awaiting_ns is not None:
            return self._wait(DRIVER, wall_s)
        for gate, released in self.released_ns.items():
            if released < self.next_ns:
                return self._wait(gate, wall_s)
        if frame_due:
            # A consumer first reports 0 when it is ready to receive frames, then each frame's stamp.
            previous = 0 if self.last_frame_ns is None else self.last_frame_ns
            for consumer, done in self.frames_done_ns.items():
                if done < previous:
                    return self._wait(consumer, wall_s)
        due = self.real_time_due_s()
        if due is not None:
            if wall_s < due:
                return self._wait(REAL_TIME, wall_s)
            if wall_s - due > RESCHEDULE_AFTER_S:
                self._schedule = None
        self._wait(None, wall_s)
        return None

    def real_time_due_s(self) -> float | None:
        """Wall time (s) before which the next step would run ahead of ``max_real_time_factor``, or None."""
        if self._schedule is None:
            return None
        wall0, sim0 = self._schedule
        return wall0 + (self.next_ns - sim0) * 1e-9 / self.max_real_time_factor

    def request(self, wall_s: float) -> int:
        """Ask for the next step (after :meth:`blocker` said None); returns its time, ns."""
        if self.awaiting_ns is not None:
            raise RuntimeError(f"step to {self.awaiting_ns} ns still awaits its motor report")
        self.awaiting_ns = self.next_ns
        if self._schedule is None and math.isfinite(self.max_real_time_factor):
            self._schedule = (wall_s, self.time_ns)
        return self.awaiting_ns

    def _wait(self, cause: str | None, wall_s: float) -> str | None:
        """Account the wall time since the last call to the cause then in force; ``cause`` holds from now."""
        if self._blocked is not None:
            previous, counted_to = self._blocked
            self._waits[previous] = self._waits.get(previous, 0.0) + (wall_s - counted_to)
            if previous != cause:
                self._blocked_since = wall_s
        elif cause is not None:
            self._blocked_since = wall_s
        self._blocked = None if cause is None else (cause, wall_s)
        return cause

    def waiting_since(self, wall_s: float) -> tuple[str, float] | None:
        """(cause, wall seconds) of the wait in progress, or None."""
        if self._blocked is None:
            return None
        return self._blocked[0], wall_s - self._blocked_since

    def take_waits(self, wall_s: float) -> dict[str, float]:
        """Wall seconds each cause held the steps up since the last call (the wait in progress included)."""
        if self._blocked is not None:
            self._wait(self._blocked[0], wall_s)
        waits, self._waits = self._waits, {}
        return waits


def names(topics: Iterable[str]) -> tuple[str, ...]:
    """Distinct, non-empty topic names, in order (gate and consumer parameters)."""
    seen: list[str] = []
    for topic in topics:
        topic = str(topic).strip()
        if not topic:
            raise ValueError("a lockstep gate or frame consumer topic is empty")
        if topic in seen:
            raise ValueError(f"lockstep topic {topic!r} is listed twice")
        seen.append(topic)
    return tuple(seen)
