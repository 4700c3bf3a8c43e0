"""Node ``recorder``: record the graph's topics to a rosbag2 bag (``ros2 run eye_bringup recorder``).

Subscribes with ``raw=True`` (no deserialisation in Python) and hands the bytes
to :class:`eye_bringup.bag.QueuedBagWriter`, whose own thread trims CDR padding
and writes the MCAP/sqlite3 file, so the callbacks only enqueue. Topic types are
taken from the ``types`` parameter or discovered from the graph; topics that
appear later are picked up by a periodic discovery. Each message is stamped with
its reception time (``received_timestamp`` from the middleware, as ``ros2 bag
record`` does), or with the node's clock under ``use_sim_time``. The callbacks take
the middleware's message info (the reception time and the publisher's sequence
number) through :class:`eye_description.node_main.WithMessageInfo`, which passes it
under the EventsExecutor every node spins in.

On Ctrl-C (SIGINT) or SIGTERM the queue is drained and the bag closed, so a cut
short bag is complete (metadata written). Counts per topic, the writer backlog,
dropped messages and the writer's flushes against ``flush_period_s`` (a writer
held up flushes late: WARN below ``rate_warn_fraction``, ERROR below
``rate_error_fraction``) are published on ``/diagnostics`` every second and logged
at the end.

Nothing is lost silently (:mod:`eye_bringup.bag`): a writer failure (disk full, I/O
error) or a disk below ``disk_stop_mb`` stops the recording at once: ``/diagnostics``
goes to ERROR that moment, the bag is closed as far as the disk allows, and the node
exits with code 1, counting every message not saved. Messages lost before they reach
the recorder (a full subscription queue, a best-effort network loss) are counted from
gaps in each publisher's DDS sequence numbers (``lost before the recorder``).

Parameters (all fixed once the node runs):
  ``output`` (string): bag directory to create; default ``eye_<UTC date_time>``.
  ``storage`` (string): ``mcap`` (default) or ``sqlite3``.
  ``topics`` (string[]): topics to record (relative names resolve in the node's
  namespace); empty records every topic but hidden ones and those in ``exclude``.
  ``types`` (string[]): ``topic=pkg/msg/Type`` pairs that override the type seen in
  the graph (needed when a topic carries several types).
  ``exclude`` (string[]): topics not recorded when ``topics`` is empty.
  ``queue_depth`` (int): subscription keep-last depth (messages buffered per topic): 5000, so a
  1 kHz topic rides out 5 s of the recorder's Python side stalling (a 1 s queue lost states on a
  loaded machine: eye_bringup README); 120 MB resident at 1 kHz states + 30 Hz VGA images.
  ``discovery_period_s`` (double): how often the graph is searched for new topics.
  ``flush_period_s`` (double): how often the bag is written out; a recorder killed outright
  (SIGKILL, power loss) loses at most this much, and ``eye-bag recover`` rebuilds the bag.
  ``metadata`` (string[]): ``key=value`` pairs stored in the bag's ``custom_data``
  (e.g. ``profile=sim``, ``min_tension_n=0.5`` for the analysis).
  ``disk_warn_mb``, ``disk_stop_mb`` (int): free space on the bag's disk below which the recorder
  warns (2048 MiB), and below which it does not start or stops cleanly (256 MiB, more than a flush
  period of camera images).
"""

from __future__ import annotations

import datetime
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden

from eye_bringup.bag import (STORAGES, BagError, BagWriter, DiskLimits, PublicationGaps, QueuedBagWriter,
                             recording_health)
from eye_bringup.topic_monitor import message_type
from eye_bringup.ros_interop import subscription_qos, to_bag_qos
from eye_description.diagnostics import RateLog, declare_rate_thresholds
from eye_description.node_main import WithMessageInfo, spin_node
from eye_description.parameters import declare, declare_string_array
from eye_description.rate_monitor import OK


def _pairs(entries: list[str], what: str) -> dict[str, str]:
    pairs = {}
    for entry in entries:
        key, sep, value = entry.partition("=")
        if not sep or not key.strip() or not value.strip():
            raise ValueError(f"{what}: expected key=value, got {entry!r}")
        pairs[key.strip()] = value.strip()
    return pairs


#: Topics not recorded unless the ``exclude`` parameter says otherwise: the log and parameter events.
DEFAULT_EXCLUDE = ("/rosout", "/parameter_events")

class Recorder(Node):
    def __init__(self, **kwargs):
        super().__init__("recorder", **kwargs)
        fixed = {"read_only": True}
        output = declare(self, "output", "", "bag directory to create", **fixed)
        storage = declare(self, "storage", "mcap", "rosbag2 storage plugin: mcap or sqlite3", **fixed)
        topics = declare_string_array(self, "topics", "topics to record; empty: all but exclude", **fixed)
        types = declare_string_array(self, "types", "topic=pkg/msg/Type pairs known in advance", **fixed)
        exclude = declare(self, "exclude", list(DEFAULT_EXCLUDE), "topics not recorded when topics is empty", **fixed)
        self._depth = declare(self, "queue_depth", 5000, "subscription keep-last depth per topic", (1, 100000), **fixed)
        discovery_period_s = declare(self, "discovery_period_s", 0.5, "period of the search for new topics, s",
                                     (0.05, 60.0), **fixed)
        flush_period_s = declare(self, "flush_period_s", 1.0, "how often the bag is written out to disk, s (what a "
                                 "SIGKILL can lose at most)", (0.05, 600.0), **fixed)
        metadata = declare_string_array(self, "metadata", "key=value pairs for the bag's custom_data", **fixed)
        disk_warn_mb = declare(self, "disk_warn_mb", DiskLimits.warn_bytes >> 20,
                               "warn when the bag's disk has less free space, MiB", (0, 1 << 30), **fixed)
        disk_stop_mb = declare(self, "disk_stop_mb", DiskLimits.stop_bytes >> 20,
                               "stop recording cleanly (or do not start) below this free space, MiB", (0, 1 << 30),
                               **fixed)

        if storage not in STORAGES:
            raise ValueError(f"parameter storage must be one of {sorted(STORAGES)}, got {storage!r}")
        output = output or datetime.datetime.now(datetime.timezone.utc).strftime("eye_%Y%m%d_%H%M%S")
        self._wanted = {self.resolve_topic_name(t) for t in topics}
        self._given_types = {self.resolve_topic_name(k): v for k, v in _pairs(types, "types").items()}
        self._exclude = {self.resolve_topic_name(t) for t in exclude}
        custom = _pairs(metadata, "metadata")
        custom.setdefault("recorder", "eye_bringup/recorder")

        self.bag_path = output
        self._recorded: dict[str, object] = {}
        self._skipped: dict[str, str] = {}
        self._gaps = PublicationGaps()
        self._diagnostics = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._rate_log = RateLog(self)
        disk = DiskLimits(warn_bytes=disk_warn_mb << 20, stop_bytes=disk_stop_mb << 20)
        self._writer = QueuedBagWriter(lambda: BagWriter(output, storage, custom_data=custom),
                                      on_error=self.get_logger().error,
                                      flush_period_s=flush_period_s,
                                      rate_thresholds=declare_rate_thresholds(self),
                                      on_failure=self._on_writer_failure, on_warning=self.get_logger().warning,
                                      disk=disk)
        self._use_sim_time = self.get_parameter("use_sim_time").value
        self._closed = False

        self._discover()
        steady = Clock(clock_type=ClockType.STEADY_TIME)  # discovery must not wait for /clock under sim time
        self.create_timer(discovery_period_s, self._discover, clock=steady)
        self.create_timer(1.0, self._publish_diagnostics, clock=steady)
        self.get_logger().info(f"recording to {output} ({storage}); topics: "
                               f"{sorted(self._wanted) if self._wanted else 'all'}")

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._recorded or topic in self._skipped:
                continue
            if self._wanted and topic not in self._wanted:
                continue
            if not self._wanted and (topic in self._exclude or topic_or_service_is_hidden(topic)):
                continue
            if topic in self._given_types:
                types = [self._given_types[topic]]
            elif len(types) != 1:
                self._skip(topic, f"has several types {types}; give one with the types parameter")
                continue
            offered = [info.qos_profile for info in self.get_publishers_info_by_topic(topic)]
            if not offered:
                continue  # only subscribers so far: wait for a publisher to learn its QoS
            self._subscribe(topic, types[0], offered)
        for topic in self._recorded:
            if topic not in self._gaps.unmeasurable and self.count_publishers(topic) > 1:
                self._gaps.mark_unmeasurable(topic)  # interleaved sequence numbers: losses not countable

    def _skip(self, topic: str, reason: str) -> None:
        self._skipped[topic] = reason
        self.get_logger().error(f"not recording {topic}: {reason}")

    def _subscribe(self, topic: str, msgtype: str, offered) -> None:
        try:
            cls = message_type(msgtype)
        except (ValueError, ImportError, AttributeError) as exc:
            self._skip(topic, str(exc))
            return
        qos = [to_bag_qos(p) for p in offered]
        self._writer.add_topic(topic, msgtype, qos)
        self._recorded[topic] = self.create_subscription(
            cls, topic, WithMessageInfo(lambda raw, info, t=topic, m=msgtype, q=qos: self._on_message(t, m, q, raw, info)),
            subscription_qos(offered, self._depth), raw=True)
        self.get_logger().info(f"recording {topic} [{msgtype}]")

    def _on_message(self, topic: str, msgtype: str, qos, raw: bytes, info) -> None:
        stamp = self.get_clock().now().nanoseconds if self._use_sim_time else info["received_timestamp"]
        self._writer.put(topic, msgtype, qos, stamp, raw)
        if self._gaps.observe(topic, info.get("publication_sequence_number")):
            self.get_logger().error(f"{topic}: {self._gaps.lost[topic]} messages lost before the recorder so far "
                                    f"(gaps in the publisher's sequence numbers)", throttle_duration_sec=1.0)

    def _on_writer_failure(self, message: str) -> None:
        """From the writing thread: say it loudly and at once; the spin loop then ends the node (exit code 1)."""
        self.get_logger().error(message)
        self._publish_diagnostics()

    @property
    def failed(self) -> bool:
        return self._writer.failed

    @property
    def exit_code(self) -> int:
        """1 if the recording stopped early (its messages counted as dropped), else 0."""
        return 1 if self._writer.failed else 0

    def _publish_diagnostics(self) -> None:
        stats = self._writer.stats
        status = DiagnosticStatus(name="eye_bringup: recorder", hardware_id=self.bag_path)
        level, message = recording_health(stats, self._gaps.total)
        flushes = self._writer.flush_report()
        rate_level, behind, rate_values = self._rate_log([flushes] if flushes else [], time.monotonic())
        status.level = bytes([max(level, rate_level)])
        status.message = message + (f"; {behind}" if behind else "")
        status.values = [KeyValue(key="bag", value=self.bag_path),
                         KeyValue(key="received", value=str(stats.received)),
                         KeyValue(key="written", value=str(stats.written)),
                         KeyValue(key="durable", value=str(stats.durable)),
                         KeyValue(key="dropped", value=str(stats.dropped)),
                         KeyValue(key="lost_before_recorder", value=str(self._gaps.total)),
                         KeyValue(key="free_mb", value=str((stats.free_bytes or 0) >> 20)),
                         KeyValue(key="failure", value=stats.failure),
                         KeyValue(key="backlog_peak", value=str(stats.backlog_peak))]
        status.values += [KeyValue(key=f"lost {t}", value=str(n)) for t, n in sorted(self._gaps.lost.items())]
        status.values += [KeyValue(key=f"loss not measurable {t}", value="several publishers")
                          for t in sorted(self._gaps.unmeasurable)]
        status.values += [KeyValue(key=k, value=v) for k, v in rate_values.items()]
        status.values += [KeyValue(key=f"count {t}", value=str(n)) for t, n in list(self._writer.counts.items())]
        status.values += [KeyValue(key=f"error {t}", value=e) for t, e in {**self._skipped, **stats.errors}.items()]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics.publish(msg)

    def close_bag(self) -> None:
        """Drain the queue and close the bag (idempotent)."""
        if self._closed:
            return
        self._closed = True
        for subscription in self._recorded.values():
            self.destroy_subscription(subscription)
        stats = self._writer.close()
        counts = ", ".join(f"{t}: {n}" for t, n in list(self._writer.counts.items())) or "none"
        level, health = recording_health(stats, self._gaps.total)
        # the context may already be shut down (signal): log without /rosout
        logger = rclpy.logging.get_logger(f"eye_bringup.{self.get_name()}")
        (logger.info if level == OK else logger.error)(
            f"bag {self.bag_path} closed: {health} ({counts}); writer backlog peak {stats.backlog_peak}")


def main(args=None) -> int:
    """Record until Ctrl-C (SIGINT), SIGTERM or an external shutdown; the bag is then closed whole.

    Exit code 0; 1 if the recording stopped early (writer failure, disk nearly full); 2 for bad parameters
    or a disk already below ``disk_stop_mb`` at the start."""
    return spin_node(Recorder, name="recorder", args=args,
                     fatal_errors=(ValueError, ImportError, AttributeError, BagError),
                     close=Recorder.close_bag, finished=lambda node: node.failed,
                     exit_code=lambda node: node.exit_code)


if __name__ == "__main__":
    raise SystemExit(main())
