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
and makes them durable (``fsync`` of the MCAP file, an sqlite3 commit with its default
``synchronous = FULL``, and ``fsync`` of the bag directory so that the new file's entry
survives too). The recorder flushes every second, so a process killed outright
(SIGKILL) or a power cut leaves a storage file with everything up to the last flush
and no ``metadata.yaml``. :func:`recover` rebuilds a complete bag from such files.

Writer failure: an error from the storage (disk full, I/O error, a file-size limit)
stops the :class:`QueuedBagWriter` at once. It reports the failure through its
``on_failure`` callback, closes what it has (the metadata, if the disk still takes
it; else the storage file stays recoverable), and counts every message that did not
reach the disk durably as dropped. Free disk space is checked at the start and at
every flush: below ``DiskLimits.warn_bytes`` the writer warns, below
``DiskLimits.stop_bytes`` it stops cleanly (bag closed, metadata written) before the
disk is full, and counts what it could not record.
"""

from __future__ import annotations

import logging
import os
import queue
import shutil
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

from eye_description.rate_monitor import ERROR, OK, WARN, RateMonitor, RateReport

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

    def flush(self) -> None:
        """Write everything so far durably to disk (see module doc): close the MCAP chunk and fsync the
        file, or commit sqlite3; then fsync the bag directory, so that the storage file's entry is durable."""
        storage = self._writer.storage
        if isinstance(storage, McapWriter):
            if storage.chunk.bio.tell():
                storage.close_chunk()
            storage.bio.flush()
            os.fsync(storage.bio.fileno())
        elif isinstance(storage, Sqlite3Writer):
            storage.conn.commit()
        fsync_directory(self.path)

    def close(self) -> None:
        """Finish the storage file and write ``metadata.yaml``."""
        self._writer.close()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def fsync_directory(path: Path) -> None:
    """fsync a directory, so that the files created in it are durable (POSIX; a no-op where it cannot be)."""
    try:
        descriptor = os.open(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(descriptor)
    except OSError:
        pass  # some file systems refuse fsync on directories; the files themselves were synced
    finally:
        os.close(descriptor)


@dataclass(frozen=True)
class DiskLimits:
    """Free-space thresholds of a bag's file system, bytes: warn below ``warn_bytes``, stop below ``stop_bytes``."""

    warn_bytes: int = 2 << 30
    stop_bytes: int = 256 << 20

    def __post_init__(self) -> None:
        if not 0 <= self.stop_bytes <= self.warn_bytes:
            raise BagError(f"disk limits must satisfy 0 <= stop ({self.stop_bytes}) <= warn ({self.warn_bytes}) bytes")


def free_bytes(path: Path) -> int:
    """Free bytes (for unprivileged writers) on the file system that holds ``path`` or its nearest parent."""
    path = Path(path).absolute()
    while not path.exists() and path != path.parent:
        path = path.parent
    return shutil.disk_usage(path).free


@dataclass
class WriterStats:
    """Counters of a :class:`QueuedBagWriter`.

    ``written``: handed to the storage; ``durable``: on disk as of the last durable flush (what a power
    cut cannot take); ``dropped``: known not saved (a bad message; after a failure or a stop, everything
    received but not durable). ``failure``: why the writer stopped early ('' while healthy).
    ``free_bytes``: free space at the last check; ``low_disk``: below the warning threshold then.
    ``backlog_peak`` is the longest queue seen.
    """

    received: int = 0
    written: int = 0
    durable: int = 0
    dropped: int = 0
    backlog_peak: int = 0
    errors: dict[str, str] = field(default_factory=dict)
    failure: str = ""
    free_bytes: int | None = None
    low_disk: bool = False


class QueuedBagWriter:
    """A :class:`BagWriter` fed through an unbounded queue and written by its own thread.

    Callers (subscription callbacks) only enqueue, so disk I/O and the CDR check
    never hold up message reception. The writer is opened, used and closed in the
    writing thread (sqlite3 connections belong to the thread that made them), from
    ``open_writer``; an error opening it is raised here, and so is a disk with less
    than ``disk.stop_bytes`` free. A message that cannot be written (bad bytes,
    unknown type) is counted in ``stats.dropped``, its reason kept in ``stats.errors``
    and passed once per topic to ``on_error``. Every ``flush_period_s`` the writer is
    flushed durably (``None``: only at close) and the free space checked
    (``on_warning`` once below ``disk.warn_bytes``); :attr:`flushes` counts the flushes
    against that rate (a writer held up by its disk or by a backlog flushes late), read
    with :meth:`flush_report`.

    A failure of the storage, or free space below ``disk.stop_bytes``, ends the
    writing at once (module doc): ``stats.failure`` says why, ``on_failure`` is called
    with that message from the writing thread, the bag is closed as far as the disk
    allows, and every message received but not durable, then or later, counts as dropped.
    """

    _STOP = object()

    def __init__(self, open_writer: Callable[[], BagWriter], on_error: Callable[[str], None] = LOG.error,
                 flush_period_s: float | None = 1.0, rate_thresholds: tuple[float, float] = (0.9, 0.5), *,
                 on_failure: Callable[[str], None] = LOG.error, on_warning: Callable[[str], None] = LOG.warning,
                 disk: DiskLimits = DiskLimits(), disk_free: Callable[[Path], int] = free_bytes):
        self.flush_period_s = flush_period_s
        warn, error = rate_thresholds
        self.flushes = RateMonitor("flushes", 1.0 / flush_period_s, warn_fraction=warn,
                                   error_fraction=error) if flush_period_s else None
        self.stats = WriterStats()
        self.counts: dict[str, int] = {}
        self.disk = disk
        self._disk_free = disk_free
        self._on_error = on_error
        self._on_failure = on_failure
        self._on_warning = on_warning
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

    @property
    def failed(self) -> bool:
        return bool(self.stats.failure)

    def add_topic(self, topic: str, msgtype: str, qos: Sequence[Qos]) -> None:
        """Register a topic now, so that it is in the bag even if no message ever arrives."""
        self._queue.put((topic, msgtype, qos, None, None))

    def put(self, topic: str, msgtype: str, qos: Sequence[Qos], timestamp_ns: int, raw: bytes) -> None:
        with self._lock:
            self.stats.received += 1
            if self.stats.failure:
                self.stats.dropped += 1
                return
        self._queue.put((topic, msgtype, qos, timestamp_ns, raw))
        with self._lock:
            self.stats.backlog_peak = max(self.stats.backlog_peak, self._queue.qsize())

    def _check_disk(self, path: Path) -> str:
        """Free space of the bag's file system: '' if enough to go on, else why the writing must stop."""
        free = self._disk_free(path)
        self.stats.free_bytes = free
        if free < self.disk.stop_bytes:
            return (f"only {free / 2**20:.0f} MiB free on the disk of {path} (the recorder stops below "
                    f"{self.disk.stop_bytes / 2**20:.0f} MiB, before the disk is full)")
        low = free < self.disk.warn_bytes
        if low and not self.stats.low_disk:
            self._on_warning(f"bag {path}: only {free / 2**20:.0f} MiB free (warning below "
                             f"{self.disk.warn_bytes / 2**20:.0f} MiB)")
        self.stats.low_disk = low
        return ""

    def _durable_flush(self, writer: BagWriter) -> str:
        """Flush durably and check the disk; '' or why the writing must stop."""
        writer.flush()
        self.stats.durable = self.stats.written
        return self._check_disk(writer.path)

    def _run(self, open_writer: Callable[[], BagWriter]) -> None:
        try:
            writer = open_writer()
            problem = self._check_disk(writer.path)
            if problem:
                writer.close()
                raise BagError(problem)
        except BaseException as exc:
            self._open_error = exc
            self._opened.set()
            return
        self.counts = writer.counts
        self._opened.set()
        period = self.flush_period_s
        next_flush = time.monotonic() + period if period else None
        low_disk, storage_error = "", ""
        try:
            while not low_disk:
                if next_flush is not None and time.monotonic() >= next_flush:
                    low_disk = self._durable_flush(writer)
                    next_flush = time.monotonic() + period
                    with self._lock:
                        self.flushes.tick(time.monotonic())
                    if low_disk:
                        break
                try:
                    item = self._queue.get(timeout=period) if period else self._queue.get()
                except queue.Empty:
                    continue
                if item is self._STOP:
                    break
                self._write_item(writer, item)
        except Exception as exc:  # not the message's fault (BagError): the storage failed (ENOSPC, EIO, EFBIG, ...)
            storage_error = f"writing {writer.path} failed: {type(exc).__name__}: {exc}"
        if low_disk or storage_error:
            self._fail(low_disk or storage_error)
        try:
            writer.close()
        except Exception as exc:
            self._on_failure(f"closing {writer.path} failed: {type(exc).__name__}: {exc}; it has no metadata: "
                             f"`eye-bag recover {writer.path}` rebuilds it from what reached the disk")
        if low_disk or storage_error:
            while self._queue.get() is not self._STOP:
                pass  # counted as dropped already (received, not durable)

    def _write_item(self, writer: BagWriter, item) -> None:
        topic, msgtype, qos, stamp, raw = item
        try:
            if not writer.has_topic(topic):
                writer.add_topic(topic, msgtype, qos)
            if raw is not None:
                writer.write(topic, stamp, raw)
                self.stats.written += 1
        except BagError as exc:  # this message's fault: drop it, keep recording
            self.stats.dropped += raw is not None
            if topic not in self.stats.errors:
                self._on_error(f"bag: dropping {topic} messages: {exc}")
            self.stats.errors[topic] = str(exc)

    def _fail(self, reason: str) -> None:
        with self._lock:
            self.stats.failure = reason
            # Every message received and not known to be on disk is counted lost (a later
            # `eye-bag recover` may find more of them, never fewer); so are all that come later.
            self.stats.dropped = self.stats.received - self.stats.durable
        self._on_failure(f"recording stopped: {reason}; {self.stats.dropped} of {self.stats.received} messages "
                         f"not saved")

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
        if not self.stats.failure:
            self.stats.durable = self.stats.written
        return self.stats


COMMAND_TOPICS = ("eye/motor_trajectory", "eye/motor_commands", "eye/target*")
"""Topics that move the robot (``*``: any suffix, e.g. ``eye/target_gaze``), in any namespace. A bag replayed
beside a live robot must not drive it: the player leaves them out unless they are named explicitly."""


def is_command_topic(topic: str) -> bool:
    """Whether ``topic`` (e.g. ``/eye/motor_commands``, ``/robot2/eye/target_gaze``) is one of :data:`COMMAND_TOPICS`."""
    import fnmatch

    name = topic.strip("/")
    return any(fnmatch.fnmatchcase(name, pattern) or fnmatch.fnmatchcase(name, f"*/{pattern}")
               for pattern in COMMAND_TOPICS)


class PublicationGaps:
    """Messages lost between each topic's publisher and the recorder, from gaps in DDS publication sequence numbers.

    A DDS writer numbers its samples 1, 2, 3, …; the recorder sees each sample's number in its message info
    (``publication_sequence_number``). A sample dropped anywhere on the way (a full keep-last subscription
    queue, a best-effort loss on the network) leaves a gap. DDS itself reports neither: its ``message_lost``
    event stayed silent when a depth-5 queue overwrote 195 of 200 samples (README). What this cannot see:
    samples before the first one received (a late subscriber) and, on a topic with several publishers,
    anything (their numbers interleave: such a topic is marked :attr:`unmeasurable`).
    """

    def __init__(self) -> None:
        self._last: dict[str, int] = {}
        self.lost: dict[str, int] = {}
        self.unmeasurable: set[str] = set()

    def observe(self, topic: str, sequence: int | None) -> int:
        """Record one received sample's sequence number; return how many were lost just before it."""
        if sequence is None or topic in self.unmeasurable:
            return 0
        last = self._last.get(topic)
        self._last[topic] = sequence
        if last is None:
            return 0
        if sequence <= last:  # another publisher's numbering
            self.mark_unmeasurable(topic)
            return 0
        gap = sequence - last - 1
        if gap:
            self.lost[topic] = self.lost.get(topic, 0) + gap
        return gap

    def mark_unmeasurable(self, topic: str) -> None:
        self.unmeasurable.add(topic)
        self.lost.pop(topic, None)

    @property
    def total(self) -> int:
        return sum(self.lost.values())


def recording_health(stats: WriterStats, lost_in_transport: int) -> tuple[int, str]:
    """``(level, message)`` for a recorder's diagnostics (levels of :mod:`eye_description.rate_monitor`): ERROR if
    anything was lost or the writer stopped, WARN when the disk is low, else OK. The message never says
    "0 dropped" when something was."""
    parts = [f"{stats.written} written ({stats.durable} durable)", f"{stats.dropped} dropped",
             f"{lost_in_transport} lost before the recorder"]
    if stats.failure:
        return ERROR, f"STOPPED: {stats.failure}; " + ", ".join(parts)
    if stats.dropped or lost_in_transport:
        return ERROR, ", ".join(parts)
    if stats.low_disk:
        return WARN, ", ".join(parts) + f"; disk low: {(stats.free_bytes or 0) / 2**20:.0f} MiB free"
    return OK, ", ".join(parts)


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


TRUNCATED = "truncated last record"
"""The unfinished record at the end of a file whose writer was killed: expected after a SIGKILL or a power cut."""


@dataclass
class Recovery:
    """What :func:`recover` rebuilt: messages per topic, the storage files read, and what it skipped.

    ``skipped`` maps a reason (e.g. ``"corrupt record"``, ``"message that does not decode"``) to how many
    records or messages were left out for it; ``skipped_bytes`` counts the bytes of storage files not
    read as records (corrupt spans and a truncated tail); ``problems`` says where, one line each.
    """

    counts: dict[str, int]
    files: list[str]
    skipped: dict[str, int] = field(default_factory=dict)
    skipped_bytes: int = 0
    problems: list[str] = field(default_factory=list)

    @property
    def corrupt(self) -> dict[str, int]:
        """What was skipped for another reason than the tail a killed writer leaves unfinished."""
        return {reason: count for reason, count in self.skipped.items() if reason != TRUNCATED}

    def skip(self, reason: str, where: str, count: int = 1, nbytes: int = 0) -> None:
        self.skipped[reason] = self.skipped.get(reason, 0) + count
        self.skipped_bytes += nbytes
        self.problems.append(f"{where}: {reason}" + (f" ({nbytes} bytes)" if nbytes else ""))


def storage_files(path: Path) -> tuple[list[Path], str]:
    """The storage files of a bag directory in split order (``name_0``, ``name_1``, …, ``name_10``) and the storage."""
    def split_index(file: Path):
        stem, _, index = file.stem.rpartition("_")
        return (stem, int(index)) if index.isdigit() else (file.stem, -1)

    mcap_files, db_files = sorted(path.glob("*.mcap"), key=split_index), sorted(path.glob("*.db3"), key=split_index)
    if mcap_files and db_files:
        raise BagError(f"{path}: holds both .mcap and .db3 files; recover one storage at a time")
    if not mcap_files and not db_files:
        raise BagError(f"{path}: no .mcap or .db3 storage file to recover from")
    return (mcap_files, "mcap") if mcap_files else (db_files, "sqlite3")


def recover(path: str | Path, out: str | Path) -> Recovery:
    """Rebuild a complete bag at ``out`` from the storage files of a bag whose writer was killed.

    Reads what reached the disk of every storage file (a split bag's ``_0``, ``_1``, … in order): MCAP
    records one by one, or the committed sqlite3 rows, not the bag's missing or stale metadata, and
    writes every message, with its topic's type and offered QoS, to one new bag (same storage), in
    timestamp order. A corrupt record or a message whose CDR does not decode is skipped, not fatal,
    and reported in the returned :class:`Recovery`; so is a truncated tail. rosbags writes MCAP chunks
    without a CRC, so a bit flipped inside a message's payload is caught only if its CDR stops decoding;
    chunks with a CRC (``ros2 bag record``'s) are checked.
    """
    source = Path(path)
    if not source.is_dir():
        raise BagError(f"{source}: not a bag directory")
    files, storage = storage_files(source)
    recovery = Recovery({}, [file.name for file in files])
    topics, messages = {}, []
    for file in files:
        salvage = _salvage_mcap if storage == "mcap" else _salvage_sqlite3
        file_topics, file_messages = salvage(file, recovery)
        clashing = {topic for topic, (msgtype, qos) in file_topics.items()
                    if topics.setdefault(topic, (msgtype, qos))[0] != msgtype}
        kept = [m for m in file_messages if m[0] not in clashing]
        if clashing:
            recovery.skip("message of a topic whose type changed between files", f"{file.name} {sorted(clashing)}",
                          count=len(file_messages) - len(kept))
        messages += kept
    messages.sort(key=lambda item: item[1])
    with BagWriter(out, storage, custom_data={"recovered_from": str(source)}) as writer:
        for topic, (msgtype, qos) in topics.items():
            writer.add_topic(topic, msgtype, qos)
        for topic, stamp, raw in messages:
            try:
                writer.write(topic, stamp, raw)
            except BagError as exc:
                recovery.skip("message that does not decode", f"{topic} at {stamp} ns: {exc}")
        recovery.counts = dict(writer.counts)
    return recovery


_MCAP_MAGIC = b"\x89MCAP0\r\n"
_MCAP_OPCODES = frozenset(range(0x01, 0x11))
_RECORD_HEAD = 9  # opcode (1 byte) and content length (8 bytes, little endian)
_MESSAGE_HEADER = 22  # channel id, sequence, log time, publish time


def _mcap_records(data, start: int, end: int, parse: Callable[[int, memoryview], object],
                  recovery: Recovery, where: str, top_level: bool) -> Iterator[tuple[int, object]]:
    """Parse the MCAP records laid end to end in ``data[start:end]`` (bytes or an mmap; ``parse(opcode, content)``),
    skipping corrupt ones.

    A record that does not parse, or whose length runs past ``end``, is skipped: the scan resumes at the next
    offset where a record parses and is followed by another plausible record (or the end). At the top level a
    record that runs past the end of the file with nothing valid after it is the killed writer's unfinished
    last record: reported as truncated.
    """
    offset = start
    while offset + _RECORD_HEAD <= end:
        opcode = data[offset]
        length = int.from_bytes(data[offset + 1:offset + _RECORD_HEAD], "little")
        body_end = offset + _RECORD_HEAD + length
        record = _try_parse(data, offset, end, parse)
        if record is _BAD and top_level and opcode == _CHUNK and body_end > end:
            # A chunk running past the end of the file: cut by the killed writer, or its length field is wrong.
            content_end = _chunk_content_end(data, offset + _RECORD_HEAD)
            if content_end is not None and content_end <= end:
                repaired = _try_parse(data, offset, end, parse, length=content_end - offset - _RECORD_HEAD)
                if repaired is not _BAD:
                    recovery.skip("corrupt record", f"{where} at byte {offset}: chunk length field "
                                  f"{length}, its content {content_end - offset - _RECORD_HEAD} (read)")
                    yield opcode, repaired
                    offset = content_end
                    continue
            elif content_end is not None:  # its own header says so: the writer was cut off in this chunk
                yield opcode, _Truncated(offset, bytes(data[offset + _RECORD_HEAD:end]))
                return
        if record is _BAD:
            resume = _resynchronise(data, offset + 1, end, parse)
            if resume == end and top_level and opcode in _MCAP_OPCODES and body_end > end:
                yield opcode, _Truncated(offset, bytes(data[offset + _RECORD_HEAD:end]))  # nothing valid after it
                return
            recovery.skip("corrupt record", f"{where} at byte {offset}", nbytes=resume - offset)
            offset = resume
            continue
        yield opcode, record
        offset = body_end
    if end - offset > 0 and not (top_level and bytes(data[offset:end]) == _MCAP_MAGIC):
        recovery.skip("trailing bytes", f"{where} at byte {offset}", nbytes=end - offset)


_BAD = object()


@dataclass(frozen=True)
class _Truncated:
    """The killed writer's last record, cut by the end of the file: its offset and the content that exists."""

    offset: int
    content: bytes


_CHUNK = 0x06


def _chunk_records_start(content: bytes) -> int | None:
    """Where an uncompressed chunk's records begin in its (possibly cut) content; None if compressed or too short.

    MCAP Chunk: message start and end time, uncompressed size (u64 each), uncompressed CRC (u32),
    compression (u32 length + string), records length (u64), records.
    """
    if len(content) < 40:
        return None
    return 40 if int.from_bytes(content[28:32], "little") == 0 else None


def _chunk_content_end(data, content_start: int) -> int | None:
    """Where a chunk's content ends according to its own header (compression name and records length), or None."""
    header = bytes(data[content_start:content_start + 32])
    if len(header) < 32:
        return None
    compression_length = int.from_bytes(header[28:32], "little")
    if compression_length > 16:  # "", "zstd", "lz4"
        return None
    at = content_start + 32 + compression_length
    records_length = bytes(data[at:at + 8])
    return at + 8 + int.from_bytes(records_length, "little") if len(records_length) == 8 else None


def _try_parse(data, offset: int, end: int, parse, length: int | None = None) -> object:
    """The record at ``offset`` parsed (with its own length field, or ``length``), or ``_BAD``."""
    from mcap.exceptions import McapError

    opcode = data[offset]
    if length is None:
        length = int.from_bytes(data[offset + 1:offset + _RECORD_HEAD], "little")
    body_end = offset + _RECORD_HEAD + length
    if opcode not in _MCAP_OPCODES or body_end > end:
        return _BAD
    try:
        return parse(opcode, data[offset + _RECORD_HEAD:body_end])
    except (McapError, EOFError, ValueError, KeyError, IndexError, OverflowError, UnicodeDecodeError, struct.error):
        return _BAD


def _resynchronise(data, offset: int, end: int, parse) -> int:
    """The first offset from ``offset`` where a record parses and the next one is plausible (else ``end``)."""
    for candidate in range(offset, end - _RECORD_HEAD + 1):
        if data[candidate] not in _MCAP_OPCODES or _try_parse(data, candidate, end, parse) is _BAD:
            continue
        following = candidate + _RECORD_HEAD + int.from_bytes(data[candidate + 1:candidate + _RECORD_HEAD], "little")
        if following == end or (following + _RECORD_HEAD <= end and data[following] in _MCAP_OPCODES
                                and following + _RECORD_HEAD
                                + int.from_bytes(data[following + 1:following + _RECORD_HEAD], "little") <= end):
            return candidate
    return end


def _salvage_mcap(path: Path, recovery: Recovery):
    """Topics and messages of one MCAP file, record by record (see :func:`_mcap_records`)."""
    import mmap
    from io import BytesIO

    from mcap.data_stream import ReadDataStream
    from mcap.opcode import Opcode
    from mcap.records import Channel, Chunk, Message, Schema
    from mcap.stream_reader import get_chunk_data_stream

    def parse(opcode: int, content: bytes):
        stream = ReadDataStream(BytesIO(content))
        record = {Opcode.SCHEMA: Schema.read, Opcode.CHANNEL: Channel.read, Opcode.CHUNK: Chunk.read}.get(opcode)
        if opcode == Opcode.MESSAGE:
            if len(content) < _MESSAGE_HEADER:
                raise ValueError(f"a message record of {len(content)} bytes")
            parsed = Message.read(stream, len(content))
        elif record is not None:
            parsed = record(stream)
        else:
            stream.read(len(content))  # indexes, statistics, footer: validated only by their length
            return None
        if stream.count != len(content) and opcode != Opcode.MESSAGE:
            raise ValueError(f"record 0x{opcode:02x} is {len(content)} bytes, its fields {stream.count}")
        return parsed

    schemas, channels, topics, messages = {}, {}, {}, []

    def take(records, where):
        for opcode, record in records:
            if isinstance(record, Schema):
                schemas[record.id] = record.name
            elif isinstance(record, Channel):
                if record.schema_id not in schemas:
                    recovery.skip("channel of an unknown schema", f"{where} {record.topic}")
                    continue
                channels[record.id] = record.topic
                topics[record.topic] = (schemas[record.schema_id], parse_qos(record.metadata.get("offered_qos_profiles", "")))
            elif isinstance(record, Message):
                if record.channel_id in channels:
                    messages.append((channels[record.channel_id], record.log_time, bytes(record.data)))
                else:
                    recovery.skip("message of an unknown channel", f"{where} channel {record.channel_id}")
            elif isinstance(record, _Truncated):
                start = _chunk_records_start(record.content) if opcode == Opcode.CHUNK else None
                if start is None:
                    recovery.skip(TRUNCATED, f"{where} at byte {record.offset}", nbytes=len(record.content) + 9)
                    continue
                # An uncompressed chunk cut short: its whole records before the cut are messages that reached the disk.
                take(_mcap_records(record.content, start, len(record.content), parse, recovery,
                                   f"{where} cut chunk at byte {record.offset}", top_level=True), where)
            elif isinstance(record, Chunk):
                try:
                    stream, size = get_chunk_data_stream(record, validate_crc=True)
                    inner = stream.read(size)
                except Exception as exc:  # CRC mismatch, bad compression
                    recovery.skip("corrupt chunk", f"{where}: {exc}", nbytes=len(record.data))
                    continue
                take(_mcap_records(inner, 0, len(inner), parse, recovery, f"{where} chunk", top_level=False), where)

    with open(path, "rb") as stream:
        size = os.fstat(stream.fileno()).st_size
        if size < len(_MCAP_MAGIC) or stream.read(len(_MCAP_MAGIC)) != _MCAP_MAGIC:
            recovery.skip("not an MCAP file (bad magic)", path.name, nbytes=size)
            return {}, []
        with mmap.mmap(stream.fileno(), 0, access=mmap.ACCESS_READ) as mapped:  # slices of it are bytes copies
            take(_mcap_records(mapped, len(_MCAP_MAGIC), size, parse, recovery, path.name, top_level=True), path.name)
    return topics, messages


def _salvage_sqlite3(path: Path, recovery: Recovery):
    """Topics and the committed messages of one sqlite3 file; a malformed database keeps the rows read before it."""
    import sqlite3

    topics, messages = {}, []
    connection = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        rows = connection.execute("SELECT id, name, type, offered_qos_profiles FROM topics").fetchall()
        names = {row[0]: row[1] for row in rows}
        topics = {row[1]: (row[2], parse_qos(row[3])) for row in rows}
        for topic_id, stamp, data in connection.execute("SELECT topic_id, timestamp, data FROM messages ORDER BY id"):
            if topic_id in names:
                messages.append((names[topic_id], stamp, bytes(data)))
            else:
                recovery.skip("message of an unknown topic", f"{path.name} topic id {topic_id}")
    except sqlite3.DatabaseError as exc:
        recovery.skip("unreadable database pages", f"{path.name}: {exc}")
    finally:
        connection.close()
    return topics, messages
