"""rosbag2 bag I/O with the ``rosbags`` library (no rclpy): the recorder's and player's core.

Bags are rosbag2 metadata version 9 (Jazzy), MCAP storage by default and sqlite3
as an option, with every topic's offered QoS profiles in the metadata and in the
MCAP channel metadata, in the form Jazzy's ``ros2 bag play`` reads (a YAML list of
``{history, depth, reliability, durability, deadline, lifespan, liveliness,
liveliness_lease_duration, avoid_ros_namespace_conventions}``). Message
definitions and RIHS01 type hashes come from the Jazzy typestore, chosen
explicitly (``Stores.ROS2_JAZZY``; rosbags' ``LATEST`` is Kilted).

CDR padding: ``rclpy.serialization.serialize_message`` (Fast CDR) may pad the
buffer past the message's end (e.g. 8 bytes after a JointState with empty
``velocity``/``effort``), and rosbags' deserializer refuses more than 3 trailing
bytes ("CDR message size mismatch"). :func:`exact_cdr` decodes the buffer with the
typestore, which both checks it and yields the exact CDR length, and trims to it.
rclpy's ``deserialize_message`` reads the trimmed bytes unchanged.

Crash safety: rosbags keeps the open MCAP chunk (up to 1 MiB) in memory and the
sqlite3 transaction open until ``close``; :meth:`BagWriter.flush` writes them out
(the recorder does it every second), so a process killed outright (SIGKILL, power
loss) leaves a storage file with everything up to the last flush and no
``metadata.yaml``. :func:`recover` rebuilds a complete bag from such a file.
"""

from __future__ import annotations

import logging
import queue
import struct
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.rosbag2.metadata import parse_qos
from rosbags.rosbag2.storage_mcap import McapWriter
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from eye_description.rate_monitor import RateMonitor, RateReport

LOG = logging.getLogger(__name__)

#: rosbag2 metadata version written (Jazzy's).
BAG_VERSION = 9
STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}


class BagError(RuntimeError):
    """A bag cannot be written or read as asked; the message says what is wrong."""


def jazzy_typestore() -> Typestore:
    """A fresh typestore with ROS 2 Jazzy's message definitions."""
    return get_typestore(Stores.ROS2_JAZZY)


_INFINITE = QosTime(9223372036, 854775807)  # rmw's RMW_DURATION_INFINITE as Jazzy's rosbag2 writes it


def make_qos(reliable: bool = True, transient_local: bool = False, depth: int = 10) -> Qos:
    """A rosbags QoS profile (keep-last ``depth``, infinite deadline/lifespan/lease, automatic liveliness)."""
    return Qos(QosHistory.KEEP_LAST, depth,
               QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
               QosDurability.TRANSIENT_LOCAL if transient_local else QosDurability.VOLATILE,
               _INFINITE, _INFINITE, QosLiveliness.AUTOMATIC, _INFINITE, False)


def exact_cdr(typestore: Typestore, msgtype: str, raw: bytes | memoryview) -> memoryview:
    """``raw`` trimmed to its exact CDR length (see module doc); raises BagError if it does not decode."""
    view = memoryview(raw)
    if len(view) < 4 or bytes(view[:2]) not in (b"\x00\x00", b"\x00\x01"):
        raise BagError(f"{msgtype}: not a CDR buffer (bad encapsulation header)")
    msgdef = typestore.get_msgdef(msgtype)
    decode = msgdef.deserialize_cdr_le if view[1] else msgdef.deserialize_cdr_be
    try:
        _, end = decode(view[4:], 0, msgdef.cls, typestore)
    except Exception as exc:  # struct.error, ValueError, UnicodeDecodeError, IndexError from generated code
        raise BagError(f"{msgtype}: CDR buffer of {len(view)} bytes does not decode: {exc}") from exc
    if end + 4 > len(view):
        raise BagError(f"{msgtype}: CDR buffer truncated ({len(view)} bytes, needs {end + 4})")
    return view[:end + 4]


class BagWriter:
    """A rosbag2 bag being written: topics added once, then serialized messages (see module doc).

    Use as a context manager or call :meth:`close`; ``close`` writes the metadata.
    """

    def __init__(self, path: str | Path, storage: str = "mcap", *, typestore: Typestore | None = None,
                 custom_data: dict[str, str] | None = None):
        if storage not in STORAGES:
            raise BagError(f"storage must be one of {sorted(STORAGES)}, got {storage!r}")
        self.path = Path(path)
        self.typestore = typestore or jazzy_typestore()
        self._writer = Writer(self.path, version=BAG_VERSION, storage_plugin=STORAGES[storage])
        for key, value in (custom_data or {}).items():
            self._writer.set_custom_data(str(key), str(value))
        self._writer.open()
        self._connections: dict[str, object] = {}
        self._types: dict[str, str] = {}
        self.counts: dict[str, int] = {}

    def add_topic(self, topic: str, msgtype: str, qos: Sequence[Qos] = ()) -> None:
        """Register ``topic`` with its type (``pkg/msg/Name``) and offered QoS profiles."""
        if topic in self._connections:
            if self._types[topic] != msgtype:
                raise BagError(f"{topic}: already recorded as {self._types[topic]}, not {msgtype}")
            return
        if msgtype not in self.typestore.fielddefs:
            raise BagError(f"{topic}: type {msgtype} is not in the Jazzy typestore")
        self._connections[topic] = self._writer.add_connection(topic, msgtype, typestore=self.typestore,
                                                               offered_qos_profiles=list(qos))
        self._types[topic] = msgtype
        self.counts[topic] = 0

    def has_topic(self, topic: str) -> bool:
        return topic in self._connections

    def write(self, topic: str, timestamp_ns: int, raw: bytes | memoryview) -> None:
        """Write one CDR-serialized message (padding trimmed) stamped ``timestamp_ns``."""
        if topic not in self._connections:
            raise BagError(f"{topic}: not added to the bag")
        data = exact_cdr(self.typestore, self._types[topic], raw)
        self._writer.write(self._connections[topic], int(timestamp_ns), data)
        self.counts[topic] += 1

    def write_message(self, topic: str, timestamp_ns: int, message: object) -> None:
        """Serialize a rosbags message object of the topic's type and write it."""
        self.write(topic, timestamp_ns, self.typestore.serialize_cdr(message, self._types[topic]))

    def flush(self) -> None:
        """Write everything so far to disk (see module doc): close the MCAP chunk or commit sqlite3."""
        storage = self._writer.storage
        if isinstance(storage, McapWriter):
            if storage.chunk.bio.tell():
                storage.close_chunk()
            storage.bio.flush()
        elif isinstance(storage, Sqlite3Writer):
            storage.conn.commit()

    def close(self) -> None:
        """Finish the storage file and write ``metadata.yaml``."""
        self._writer.close()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass
class WriterStats:
    """Counters of a :class:`QueuedBagWriter`; ``backlog_peak`` is the longest queue seen."""

    received: int = 0
    written: int = 0
    dropped: int = 0
    backlog_peak: int = 0
    errors: dict[str, str] = field(default_factory=dict)


class QueuedBagWriter:
    """A :class:`BagWriter` fed through an unbounded queue and written by its own thread.

    Callers (subscription callbacks) only enqueue, so disk I/O and the CDR check
    never hold up message reception. The writer is opened, used and closed in the
    writing thread (sqlite3 connections belong to the thread that made them), from
    ``open_writer``; an error opening it is raised here. A message that cannot be
    written (bad bytes, unknown type) is counted in ``stats.dropped``, its reason kept
    in ``stats.errors`` and passed once per topic to ``on_error``. Every
    ``flush_period_s`` the writer is flushed (``None``: only at close); :attr:`flushes`
    counts the flushes against that rate (a writer held up by its disk or by a backlog
    flushes late), read with :meth:`flush_report`.
    """

    _STOP = object()

    def __init__(self, open_writer: Callable[[], BagWriter], on_error: Callable[[str], None] = LOG.error,
                 flush_period_s: float | None = 1.0, rate_thresholds: tuple[float, float] = (0.9, 0.5)):
        self.flush_period_s = flush_period_s
        warn, error = rate_thresholds
        self.flushes = RateMonitor("flushes", 1.0 / flush_period_s, warn_fraction=warn,
                                   error_fraction=error) if flush_period_s else None
        self.stats = WriterStats()
        self.counts: dict[str, int] = {}
        self._on_error = on_error
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._opened = threading.Event()
        self._open_error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, args=(open_writer,), name="bag-writer", daemon=True)
        self._thread.start()
        self._opened.wait()
        if self._open_error is not None:
            self._thread.join()
            raise self._open_error

    def add_topic(self, topic: str, msgtype: str, qos: Sequence[Qos]) -> None:
        """Register a topic now, so that it is in the bag even if no message ever arrives."""
        self._queue.put((topic, msgtype, qos, None, None))

    def put(self, topic: str, msgtype: str, qos: Sequence[Qos], timestamp_ns: int, raw: bytes) -> None:
        self._queue.put((topic, msgtype, qos, timestamp_ns, raw))
        with self._lock:
            self.stats.received += 1
            self.stats.backlog_peak = max(self.stats.backlog_peak, self._queue.qsize())

    def _run(self, open_writer: Callable[[], BagWriter]) -> None:
        try:
            writer = open_writer()
        except BaseException as exc:
            self._open_error = exc
            self._opened.set()
            return
        self.counts = writer.counts
        self._opened.set()
        period = self.flush_period_s
        next_flush = time.monotonic() + period if period else None
        try:
            while True:
                if next_flush is not None and time.monotonic() >= next_flush:
                    writer.flush()
                    next_flush = time.monotonic() + period
                    with self._lock:
                        self.flushes.tick(time.monotonic())
                try:
                    item = self._queue.get(timeout=period) if period else self._queue.get()
                except queue.Empty:
                    continue
                if item is self._STOP:
                    break
                topic, msgtype, qos, stamp, raw = item
                try:
                    if not writer.has_topic(topic):
                        writer.add_topic(topic, msgtype, qos)
                    if raw is not None:
                        writer.write(topic, stamp, raw)
                        self.stats.written += 1
                except Exception as exc:
                    self.stats.dropped += 1
                    if topic not in self.stats.errors:
                        self._on_error(f"bag: dropping {topic} messages: {exc}")
                    self.stats.errors[topic] = str(exc)
        finally:
            writer.close()

    def flush_report(self) -> RateReport | None:
        """The flushes since the last report against ``flush_period_s`` (None without periodic flushes)."""
        if self.flushes is None:
            return None
        with self._lock:
            return self.flushes.report(time.monotonic())

    def close(self) -> WriterStats:
        """Write everything still queued, then close the bag (metadata written)."""
        self._queue.put(self._STOP)
        self._thread.join()
        return self.stats


@dataclass(frozen=True)
class BagMessage:
    """One message as stored: topic, type, bag timestamp (ns) and CDR bytes."""

    topic: str
    msgtype: str
    timestamp_ns: int
    raw: bytes


@dataclass(frozen=True)
class TopicInfo:
    msgtype: str
    count: int
    qos: tuple[Qos, ...]


class BagReader:
    """Read a rosbag2 bag (MCAP or sqlite3) with rosbags alone; types from the Jazzy store or the bag."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        try:
            self._reader = Reader(self.path)
            self._reader.open()
        except Exception as exc:
            raise BagError(f"{self.path}: cannot open bag: {exc}") from exc
        self.typestore = jazzy_typestore()
        for connection in self._reader.connections:
            if connection.msgtype not in self.typestore.fielddefs and connection.msgdef.data:
                self.typestore.register(get_types_from_msg(connection.msgdef.data, connection.msgtype))

    @property
    def topics(self) -> dict[str, TopicInfo]:
        infos: dict[str, TopicInfo] = {}
        for c in self._reader.connections:
            previous = infos.get(c.topic)
            infos[c.topic] = TopicInfo(c.msgtype, c.msgcount + (previous.count if previous else 0),
                                       tuple(c.ext.offered_qos_profiles))
        return infos

    @property
    def custom_data(self) -> dict[str, str]:
        return dict(self._reader.storage.metadata.custom or {})

    @property
    def start_ns(self) -> int:
        return self._reader.start_time

    @property
    def message_count(self) -> int:
        return self._reader.message_count

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """Messages in bag-timestamp order, optionally only those of ``topics``."""
        wanted = None if topics is None else set(topics)
        connections = [c for c in self._reader.connections if wanted is None or c.topic in wanted]
        if not connections:
            return
        for connection, stamp, raw in self._reader.messages(connections=connections):
            yield BagMessage(connection.topic, connection.msgtype, stamp, bytes(raw))

    def deserialize(self, message: BagMessage) -> object:
        """The rosbags message object of ``message``."""
        return self.typestore.deserialize_cdr(message.raw, message.msgtype)

    def close(self) -> None:
        self._reader.close()

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def recover(path: str | Path, out: str | Path) -> dict[str, int]:
    """Rebuild a complete bag at ``out`` from the storage file of a bag whose writer was killed.

    Reads what reached the disk (MCAP records up to the last complete one, or the
    committed sqlite3 rows) with the ``mcap`` library or ``sqlite3``, not with the
    bag's missing metadata, and writes every message, with its topic's type and
    offered QoS, to a new bag (same storage). Returns the message count per topic.
    """
    source = Path(path)
    if not source.is_dir():
        raise BagError(f"{source}: not a bag directory")
    mcap_files, db_files = sorted(source.glob("*.mcap")), sorted(source.glob("*.db3"))
    if mcap_files:
        (topics, messages), storage = _salvage_mcap(mcap_files[0]), "mcap"
    elif db_files:
        (topics, messages), storage = _salvage_sqlite3(db_files[0]), "sqlite3"
    else:
        raise BagError(f"{source}: no .mcap or .db3 storage file to recover from")
    with BagWriter(out, storage, custom_data={"recovered_from": str(source)}) as writer:
        for topic, (msgtype, qos) in topics.items():
            writer.add_topic(topic, msgtype, qos)
        for topic, stamp, raw in messages:
            writer.write(topic, stamp, raw)
        return dict(writer.counts)


def _salvage_mcap(path: Path):
    from mcap.exceptions import McapError
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    schemas, channels, topics, messages = {}, {}, {}, []
    with open(path, "rb") as stream:
        try:
            for record in StreamReader(stream).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record.name
                elif isinstance(record, Channel):
                    channels[record.id] = record.topic
                    qos = parse_qos(record.metadata.get("offered_qos_profiles", ""))
                    topics[record.topic] = (schemas[record.schema_id], qos)
                elif isinstance(record, Message) and record.channel_id in channels:
                    messages.append((channels[record.channel_id], record.log_time, record.data))
        except (McapError, EOFError, ValueError, OSError, struct.error):
            pass  # the file ends where the killed writer stopped: keep what came before
    messages.sort(key=lambda item: item[1])
    return topics, messages


def _salvage_sqlite3(path: Path):
    import sqlite3

    connection = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        rows = connection.execute("SELECT id, name, type, offered_qos_profiles FROM topics").fetchall()
        names = {row[0]: row[1] for row in rows}
        topics = {row[1]: (row[2], parse_qos(row[3])) for row in rows}
        messages = [(names[topic_id], stamp, bytes(data)) for topic_id, stamp, data in connection.execute(
            "SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp")]
    finally:
        connection.close()
    return topics, messages
