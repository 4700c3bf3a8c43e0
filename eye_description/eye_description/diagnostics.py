"""``/diagnostics`` helpers shared by the project's nodes (shell, like :mod:`.node_main`: no core imports it).

- :func:`status` builds a ``diagnostic_msgs/DiagnosticStatus`` from a plain dict of values;
- :func:`declare_rate_thresholds` declares the two rate-monitor parameters every periodic node
  takes, ``rate_warn_fraction`` (0.9) and ``rate_error_fraction`` (0.5), read-only, and returns them;
- :class:`RateLog` folds :class:`~eye_description.rate_monitor.RateReport` s into a level and a
  message, and logs those below OK (a node that stays in WARN says so in its log too, at most
  once per :data:`RATE_LOG_PERIOD_S` per activity).
"""

from __future__ import annotations

from collections.abc import Iterable

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rclpy.node import Node

from .parameters import declare
from .rate_monitor import ERROR, OK, RateReport

#: Shortest interval between two log lines about one activity's rate, s.
RATE_LOG_PERIOD_S = 10.0


def status(name: str, hardware_id: str, level: int, message: str, values: dict) -> DiagnosticStatus:
    """A DiagnosticStatus with ``values`` as key/value strings."""
    return DiagnosticStatus(level=bytes([level]), name=name, hardware_id=hardware_id, message=message,
                            values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()])


def declare_rate_thresholds(node: Node) -> tuple[float, float]:
    """Declare ``rate_warn_fraction`` and ``rate_error_fraction`` on ``node``; return (warn, error)."""
    def threshold(name: str, default: float, meaning: str) -> float:
        return float(declare(node, name, default, f"achieved / configured rate below which a periodic activity "
                             f"reports {meaning} on /diagnostics (fixed at start)", (0.0, 1.0), read_only=True))

    warn = threshold("rate_warn_fraction", 0.9, "WARN")
    error = threshold("rate_error_fraction", 0.5, "ERROR")
    if error > warn:
        raise ValueError(f"rate_error_fraction ({error}) must not exceed rate_warn_fraction ({warn})")
    return warn, error


class RateLog:
    """Folds :class:`~eye_description.rate_monitor.RateReport` s into a level, a message and values,
    and logs each report below OK, at most once per :data:`RATE_LOG_PERIOD_S` per activity."""

    def __init__(self, node: Node):
        self._node = node
        self._logged_at: dict[str, float] = {}

    def __call__(self, reports: Iterable[RateReport], now_s: float) -> tuple[int, str, dict[str, str]]:
        """(worst level, message naming the reports below OK, every report's values); ``now_s`` wall s."""
        level, behind, values = OK, [], {}
        for report in reports:
            values.update(report.values())
            if report.level == OK:
                continue
            level = max(level, report.level)
            behind.append(report.message)
            if now_s - self._logged_at.get(report.name, -RATE_LOG_PERIOD_S) >= RATE_LOG_PERIOD_S:
                self._logged_at[report.name] = now_s
                # One call site per severity: rclpy refuses a call site whose severity changes.
                if report.level >= ERROR:
                    self._node.get_logger().error(f"behind its rate: {report.message}")
                else:
                    self._node.get_logger().warning(f"behind its rate: {report.message}")
        return level, "; ".join(behind), values
