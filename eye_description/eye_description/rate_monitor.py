"""Achieved against configured rate of a periodic activity, and its worst gaps (no rclpy).

Every periodic node of the stack (the driver's bus cycle, the plant's physics and publishing, the
eye camera, the vision estimator, the recorder's writer) keeps one :class:`RateMonitor` per
activity and reports it once a second on ``/diagnostics`` (:func:`eye_description.diagnostics`
builds the message). A monitor is told each time the activity happens (:meth:`RateMonitor.tick`,
at a time in seconds on whatever clock the activity keeps: the host's steady clock for a real-time
loop, the image stamps for a camera consumer) and, at each report, gives:

- ``achieved_hz``: ticks per second over the window since the previous report;
- ``fraction``: ``achieved_hz / configured_hz``;
- ``worst_gap_s``: the longest interval between two ticks in the window, counting the interval
  still open at the report when the activity has stalled;
- ``late``: intervals longer than :data:`LATE_PERIODS` periods (a missed deadline);
- ``level``: OK, WARN below ``warn_fraction`` (0.9 by default), ERROR below ``error_fraction``
  (0.5); WARN also when any interval was late.

The levels are the values of ``diagnostic_msgs/DiagnosticStatus`` (OK 0, WARN 1, ERROR 2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

OK, WARN, ERROR = 0, 1, 2
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR"}
#: The keys of :meth:`RateReport.values`, after the activity's name.
RATE_KEYS = ("configured_rate_hz", "achieved_rate_hz", "rate_fraction", "worst_gap_ms", "late", "rate_level")
#: An interval longer than this many configured periods is a missed deadline.
LATE_PERIODS = 2.0


@dataclass(frozen=True)
class RateReport:
    """One window of a :class:`RateMonitor` (rates Hz, times s, level OK/WARN/ERROR)."""

    name: str
    configured_hz: float
    achieved_hz: float
    worst_gap_s: float
    late: int
    ticks: int
    window_s: float
    level: int

    @classmethod
    def judged(cls, name: str, configured_hz: float, achieved_hz: float, worst_gap_s: float, late: int, ticks: int,
               window_s: float, warn_fraction: float = 0.9, error_fraction: float = 0.5) -> RateReport:
        """A report with its level: ERROR below ``error_fraction``, WARN below ``warn_fraction`` or with late intervals."""
        fraction = achieved_hz / configured_hz
        level = ERROR if fraction < error_fraction else WARN if fraction < warn_fraction or late else OK
        return cls(name, configured_hz, achieved_hz, worst_gap_s, late, ticks, window_s, level)

    @property
    def fraction(self) -> float:
        return self.achieved_hz / self.configured_hz if self.configured_hz > 0.0 else math.nan

    @property
    def message(self) -> str:
        """One line for a diagnostic status or a log, e.g. ``driver cycle 104.9 Hz of 200 Hz (52 %)``."""
        text = (f"{self.name} {self.achieved_hz:.1f} Hz of {self.configured_hz:g} Hz ({100.0 * self.fraction:.0f} %), "
                f"worst gap {1e3 * self.worst_gap_s:.1f} ms")
        return text + (f", {self.late} late" if self.late else "")

    def values(self) -> dict[str, str]:
        """The report as diagnostic key/values, ``<name>_<key>`` for each of :data:`RATE_KEYS` (what the
        analysis of a bag reads back, :func:`parse_rate_values`)."""
        prefix = self.name.replace(" ", "_")
        return {f"{prefix}_configured_rate_hz": f"{self.configured_hz:g}",
                f"{prefix}_achieved_rate_hz": f"{self.achieved_hz:.2f}",
                f"{prefix}_rate_fraction": f"{self.fraction:.3f}",
                f"{prefix}_worst_gap_ms": f"{1e3 * self.worst_gap_s:.2f}",
                f"{prefix}_late": str(self.late),
                f"{prefix}_rate_level": LEVEL_NAMES[self.level]}


class RateMonitor:
    """Counts the ticks of one activity against its configured rate (module doc)."""

    def __init__(self, name: str, configured_hz: float, *, warn_fraction: float = 0.9, error_fraction: float = 0.5):
        if not 0.0 <= error_fraction <= warn_fraction <= 1.0:
            raise ValueError(f"{name}: need 0 <= error_fraction <= warn_fraction <= 1, got "
                             f"{error_fraction!r} and {warn_fraction!r}")
        self.name = name
        self.warn_fraction, self.error_fraction = float(warn_fraction), float(error_fraction)
        self.set_rate(configured_hz)
        #: Ticks and late intervals since the monitor was made.
        self.total_ticks = 0
        self.total_late = 0
        self._last_tick: float | None = None
        self._window_start: float | None = None
        self._ticks_before_window = False
        self._window_ticks = 0
        self._worst_gap = 0.0
        self._late = 0

    @property
    def period_s(self) -> float:
        return 1.0 / self.configured_hz

    def set_rate(self, configured_hz: float) -> None:
        """Set the configured rate (also when a parameter changes at run time; the window goes on)."""
        if not (configured_hz > 0.0 and math.isfinite(configured_hz)):
            raise ValueError(f"{self.name}: configured rate must be a finite rate > 0 Hz, got {configured_hz!r}")
        self.configured_hz = float(configured_hz)

    def restart(self) -> None:
        """Forget the last tick and the window so far: the activity was stopped on purpose and starts again now
        (its pause is no gap, and its first tick opens a new window); totals go on."""
        self._last_tick = None
        self._window_start = None
        self._ticks_before_window = False
        self._window_ticks = 0
        self._worst_gap, self._late = 0.0, 0

    def _interval(self, gap_s: float) -> None:
        self._worst_gap = max(self._worst_gap, gap_s)
        if gap_s > LATE_PERIODS * self.period_s:
            self._late += 1
            self.total_late += 1

    def tick(self, now_s: float) -> None:
        """The activity happened at ``now_s`` (s)."""
        if self._last_tick is not None:
            self._interval(now_s - self._last_tick)
        if self._window_start is None:
            self._window_start = now_s
        self._last_tick = now_s
        self._window_ticks += 1
        self.total_ticks += 1

    def report(self, now_s: float | None = None) -> RateReport:
        """The window since the previous report (or the first tick), ending at ``now_s`` (s, the ticks' clock).

        Without ``now_s`` the window ends at the last tick (for ticks on a clock the caller cannot
        read, such as image stamps). With it, an interval still open at ``now_s`` counts towards
        the worst gap and the late count: a stalled activity reports its stall. A new window starts.
        """
        end = self._last_tick if now_s is None else now_s
        worst, late = self._worst_gap, self._late
        if now_s is not None and self._last_tick is not None and now_s - self._last_tick > worst:
            worst = now_s - self._last_tick
            late += worst > LATE_PERIODS * self.period_s
        intervals = self._window_ticks if self._ticks_before_window else max(0, self._window_ticks - 1)
        window = 0.0 if self._window_start is None or end is None else max(0.0, end - self._window_start)
        achieved = intervals / window if window > 0.0 else 0.0
        report = RateReport.judged(self.name, self.configured_hz, achieved, worst, late, self._window_ticks, window,
                                   self.warn_fraction, self.error_fraction)
        self._window_start = end
        self._ticks_before_window = self._last_tick is not None
        self._window_ticks = 0
        self._worst_gap, self._late = 0.0, 0
        return report


def parse_rate_values(values: dict[str, str]) -> dict[str, dict[str, str]]:
    """The rate reports in one status's values: ``{activity: {key: value}}`` (inverse of :meth:`RateReport.values`)."""
    found: dict[str, dict[str, str]] = {}
    for key, value in values.items():
        for rate_key in RATE_KEYS:
            if key.endswith("_" + rate_key):
                found.setdefault(key[:-len(rate_key) - 1], {})[rate_key] = value
                break
    return {name: entry for name, entry in found.items() if "rate_fraction" in entry and "rate_level" in entry}
