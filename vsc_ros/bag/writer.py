"""Crash-tolerant rosbag2-compatible MCAP writer fed with raw CDR bytes.

A bag is a directory ``<bag_dir>`` holding ``<basename>_0.mcap`` (``_1``, ``_2``, ... when it is split
by size or duration, as rosbag2's ``--max-bag-size`` / ``--max-bag-duration``) and ``metadata.yaml``,
laid out as rosbag2 (Jazzy, ``storage_identifier: mcap``) writes them, so ``ros2 bag info/play``,
rosbags and the mcap tools read it:

* MCAP header profile ``ros2``; one schema per message type (encoding ``ros2msg``, the
  concatenated definition of :mod:`vsc_ros.bag.msgdefs`); one channel per topic (message encoding
  ``cdr``, metadata ``offered_qos_profiles`` as a YAML string and ``topic_type_hash``).
* Messages: ``log_time`` = receive time, ``publish_time`` = send time (defaults to the log time),
  ``sequence`` as given.
* At close: an MCAP ``Metadata`` record named ``rosbag2`` with key ``serialized_metadata``, then the
  summary (schemas, channels, statistics, chunk/metadata indexes) and footer, then the final
  ``metadata.yaml`` (version 9, QoS as a YAML list with string policies).

Crash safety: messages go into zstd-compressed chunks. A chunk is closed and flushed to the OS when
its uncompressed size passes ``chunk_size`` bytes, when its log times span more than
``max_chunk_duration_ns``, or (background thread) when it has been open longer than
``autoflush_period_s`` of wall time. A SIGKILL therefore loses at most the open chunk. A
provisional ``metadata.yaml`` (``custom_data.closed: "false"``) is written at open and refreshed
when topics are added, at chunk flushes and splits; the final one says ``closed: "true"``. A bag left
unclosed is made whole again by :func:`vsc_ros.bag.recover.recover_bag` (``vsc-ros bag recover``).

All public methods take one lock, so the writer may be used from several callback threads.
"""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path
from typing import Any, Mapping

import yaml
from mcap.writer import LIBRARY_IDENTIFIER as _MCAP_LIBRARY
from mcap.writer import CompressionType, IndexType, Writer

from vsc_ros.bag import msgdefs

__all__ = [
    "BackgroundWriter",
    "BagWriter",
    "FileRecord",
    "TopicRecord",
    "bag_info",
    "write_metadata_yaml",
    "DEFAULT_QOS",
    "METADATA_VERSION",
    "ROS_DISTRO",
    "qos_to_dict",
    "LIBRARY",
]

METADATA_VERSION = 9  # rosbag2 Jazzy
ROS_DISTRO = "jazzy"
LIBRARY = f"vsc_ros.bag/0.1 ({_MCAP_LIBRARY})"

# Per-message record overhead inside a chunk: opcode 1 + length 8 + channel 2 + sequence 4 +
# log_time 8 + publish_time 8.
_MESSAGE_RECORD_OVERHEAD = 31

_INFINITE = {"sec": 9223372036, "nsec": 854775807}  # RMW_DURATION_INFINITE as rosbag2 dumps it

# What a default rclpy publisher (QoSProfile(depth=10)) offers as reported by rmw_fastrtps in Jazzy.
DEFAULT_QOS: dict[str, Any] = {
    "history": "keep_last",
    "depth": 10,
    "reliability": "reliable",
    "durability": "volatile",
    "deadline": dict(_INFINITE),
    "lifespan": dict(_INFINITE),
    "liveliness": "automatic",
    "liveliness_lease_duration": dict(_INFINITE),
    "avoid_ros_namespace_conventions": False,
}

_QOS_KEYS = tuple(DEFAULT_QOS)
_POLICY_KEYS = ("history", "reliability", "durability", "liveliness")
_DURATION_KEYS = ("deadline", "lifespan", "liveliness_lease_duration")


def _duration_dict(value: Any) -> dict[str, int]:
    if isinstance(value, Mapping):
        return {"sec": int(value["sec"]), "nsec": int(value["nsec"])}
    ns = getattr(value, "nanoseconds", None)  # rclpy.duration.Duration
    if ns is None:
        ns = int(value)  # plain nanoseconds
    ns = int(ns)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _policy_str(value: Any) -> str:
    if isinstance(value, str):
        return value.lower()
    name = getattr(value, "name", None)  # rclpy QoS*Policy enums
    if name is not None:
        return str(name).lower()
    raise TypeError(f"cannot convert QoS policy {value!r} to a string")


def qos_to_dict(qos: Any = None) -> dict[str, Any]:
    """One QoS profile as rosbag2 (metadata version 9) serializes it.

    ``qos`` may be ``None`` (:data:`DEFAULT_QOS`), a mapping with any subset of the keys of
    :data:`DEFAULT_QOS` (durations as ``{sec, nsec}`` or nanoseconds), or an object with the
    attributes of ``rclpy.qos.QoSProfile``.
    """
    out = dict(DEFAULT_QOS)
    for k in _DURATION_KEYS:
        out[k] = dict(out[k])
    if qos is None:
        return out
    get = (lambda k: qos.get(k)) if isinstance(qos, Mapping) else (lambda k: getattr(qos, k, None))
    if isinstance(qos, Mapping):
        unknown = set(qos) - set(_QOS_KEYS)
        if unknown:
            raise ValueError(f"unknown QoS keys {sorted(unknown)}; expected some of {list(_QOS_KEYS)}")
    for k in _QOS_KEYS:
        v = get(k)
        if v is None:
            continue
        if k in _POLICY_KEYS:
            out[k] = _policy_str(v)
        elif k in _DURATION_KEYS:
            out[k] = _duration_dict(v)
        elif k == "depth":
            out[k] = int(v)
        else:
            out[k] = bool(v)
    return out


def _qos_list(qos: Any) -> list[dict[str, Any]]:
    if qos is None or isinstance(qos, Mapping) or hasattr(qos, "reliability"):
        return [qos_to_dict(qos)]
    return [qos_to_dict(q) for q in qos]  # an iterable of profiles (one per publisher)


_COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
    "": CompressionType.NONE,
    None: CompressionType.NONE,
}


class TopicRecord:
    """One topic of a bag as ``metadata.yaml`` lists it (and, in a writer, its MCAP channel)."""

    __slots__ = ("name", "type", "qos", "type_hash", "count", "channel_id", "channel_metadata")

    def __init__(self, name, type_name, qos, type_hash, count=0, channel_id=0, channel_metadata=None):
        self.name = name
        self.type = type_name
        self.qos = qos                  # list of QoS dicts (qos_to_dict form)
        self.type_hash = type_hash
        self.count = count
        self.channel_id = channel_id
        self.channel_metadata = channel_metadata or {}


class FileRecord:
    """One ``.mcap`` file of a bag: its path relative to the bag directory and its messages' log times."""

    __slots__ = ("relative", "start_ns", "end_ns", "count")

    def __init__(self, relative, start_ns=None, end_ns=None, count=0):
        self.relative = relative
        self.start_ns = start_ns
        self.end_ns = end_ns
        self.count = count

    def add(self, log_time_ns: int) -> None:
        self.count += 1
        if self.start_ns is None or log_time_ns < self.start_ns:
            self.start_ns = log_time_ns
        if self.end_ns is None or log_time_ns > self.end_ns:
            self.end_ns = log_time_ns

    @property
    def duration_ns(self) -> int:
        return (self.end_ns - self.start_ns) if self.count else 0


def bag_info(topics, files, custom_data: Mapping[str, str] | None, closed: bool) -> dict[str, Any]:
    """``rosbag2_bagfile_information`` (metadata version 9) of a bag made of ``files``.

    :param topics: :class:`TopicRecord` per topic (``count`` = messages over all files).
    :param files: :class:`FileRecord` per ``.mcap``, in split order (``relative_file_paths``).
    """
    files = list(files)
    starts = [f.start_ns for f in files if f.count]
    ends = [f.end_ns for f in files if f.count]
    start = min(starts) if starts else 0
    duration = (max(ends) - start) if starts else 0
    custom = {str(k): str(v) for k, v in (custom_data or {}).items()}
    custom["closed"] = "true" if closed else "false"
    return {
        "version": METADATA_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": sum(f.count for f in files),
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": t.name,
                    "type": t.type,
                    "serialization_format": "cdr",
                    "offered_qos_profiles": t.qos,
                    "type_description_hash": t.type_hash,
                },
                "message_count": t.count,
            }
            for t in topics
        ],
        # Chunk compression is MCAP storage-level; rosbag2 leaves these empty then.
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [f.relative for f in files],
        "files": [
            {
                "path": f.relative,
                "starting_time": {"nanoseconds_since_epoch": f.start_ns if f.count else 0},
                "duration": {"nanoseconds": f.duration_ns},
                "message_count": f.count,
            }
            for f in files
        ],
        "custom_data": custom,
        "ros_distro": ROS_DISTRO,
    }


def write_metadata_yaml(bag_dir: str | os.PathLike, info: Mapping[str, Any], fsync: bool = False) -> Path:
    """Write ``bag_dir/metadata.yaml`` atomically (a temporary file, then ``os.replace``)."""
    path = Path(bag_dir) / "metadata.yaml"
    text = dump_yaml({"rosbag2_bagfile_information": dict(info)})
    tmp = path.with_name("metadata.yaml.tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        if fsync:
            os.fsync(f.fileno())
    os.replace(tmp, path)
    return path


def new_mcap_writer(stream, compression: str | None = "zstd", chunk_size: int = 2**62) -> Writer:
    """An MCAP writer laid out as rosbag2's (indexes, statistics, repeated schemas and channels).

    The default ``chunk_size`` means chunks are closed by the caller (``flush``), never by the writer.
    """
    return Writer(
        stream,
        chunk_size=chunk_size,
        compression=_COMPRESSION[compression],
        index_types=IndexType.ALL,
        repeat_channels=True,
        repeat_schemas=True,
        use_chunking=True,
        use_statistics=True,
        use_summary_offsets=True,
    )


#: the directory inside a bag directory where ``vsc-ros run`` keeps the nodes' logs (the one entry a new
#: bag's directory may already hold)
RUN_LOG_DIR = "log"


def _check_options(compression, chunk_size, max_bag_size, max_bag_duration_ns) -> None:
    """ValueError for a BagWriter option out of range."""
    if compression not in _COMPRESSION:
        raise ValueError(f"compression must be one of 'zstd', 'lz4', 'none', got {compression!r}")
    if int(chunk_size) <= 0:
        raise ValueError("chunk_size must be positive")
    if int(max_bag_size) < 0:
        raise ValueError(f"max_bag_size must be 0 (no split) or a positive number of bytes, got {max_bag_size}")
    if int(max_bag_duration_ns) < 0:
        raise ValueError(f"max_bag_duration_ns must be 0 (no split) or positive, got {max_bag_duration_ns}")


def _new_bag_directory(bag_dir: Path) -> Path:
    """``bag_dir``, created; FileExistsError if it is a file or holds anything but the run log."""
    if bag_dir.exists():
        if not bag_dir.is_dir():
            raise FileExistsError(f"bag path {bag_dir} exists and is not a directory")
        if any(entry.name != RUN_LOG_DIR for entry in bag_dir.iterdir()):
            raise FileExistsError(f"bag directory {bag_dir} exists and is not empty")
    bag_dir.mkdir(parents=True, exist_ok=True)
    return bag_dir


class BagWriter:
    """Write a rosbag2-compatible MCAP bag directory from serialized (CDR) messages.

    :param bag_dir: directory to create; it must not exist or be empty (but for :data:`RUN_LOG_DIR`).
    :param chunk_size: close a chunk once its uncompressed size exceeds this many bytes.
    :param compression: ``'zstd'`` (default), ``'lz4'`` or ``'none'``.
    :param max_chunk_duration_ns: close a chunk once its messages' log times span more than this.
    :param autoflush_period_s: a background thread closes a chunk that has been open this long in
        wall time (covers topics that go quiet); ``None`` or ``0`` disables the thread.
    :param basename: file name stem; the files are ``<basename>_<i>.mcap`` (default: the directory
        name, as rosbag2 does).
    :param custom_data: extra ``custom_data`` string entries for ``metadata.yaml``.
    :param fsync: also ``os.fsync`` after every chunk (survives power loss, not only SIGKILL).
    :param metadata_refresh_s: refresh the provisional ``metadata.yaml`` at a chunk flush only if the last
        refresh is this old (0: at every flush; :meth:`flush` always refreshes).
    :param max_bag_size: split: start the next file before a message once the current file holds
        this many bytes (0: never), as rosbag2's ``--max-bag-size``. Sizes count what is on disk,
        so a file ends at the first chunk boundary past the limit (as with rosbag2's MCAP storage).
    :param max_bag_duration_ns: split: start the next file before a message whose log time is more
        than this after the current file's first message (0: never), as ``--max-bag-duration``.

    Every file of a split bag is a finished MCAP of its own (all schemas and channels, summary,
    footer); ``metadata.yaml`` lists them in order, so rosbag2, rosbags and :mod:`vsc_ros.bag.reader`
    read the bag as one.
    """

    def __init__(
        self,
        bag_dir: str | os.PathLike,
        chunk_size: int = 256 * 1024,
        compression: str | None = "zstd",
        max_chunk_duration_ns: int = 500_000_000,
        autoflush_period_s: float | None = 0.5,
        basename: str | None = None,
        custom_data: Mapping[str, str] | None = None,
        fsync: bool = False,
        metadata_refresh_s: float = 0.0,
        max_bag_size: int = 0,
        max_bag_duration_ns: int = 0,
    ):
        _check_options(compression, chunk_size, max_bag_size, max_bag_duration_ns)
        self.bag_dir = _new_bag_directory(Path(bag_dir))
        self.basename = basename if basename is not None else (self.bag_dir.resolve().name or "bag")
        self.metadata_path = self.bag_dir / "metadata.yaml"
        self.chunk_size = int(chunk_size)
        self.max_chunk_duration_ns = int(max_chunk_duration_ns)
        self.max_bag_size = int(max_bag_size)
        self.max_bag_duration_ns = int(max_bag_duration_ns)
        self.compression = compression or "none"
        self.fsync = bool(fsync)
        self.custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}

        self._lock = threading.RLock()
        self._metadata_written = 0.0
        self.metadata_refresh_s = float(metadata_refresh_s)
        self._topics: dict[str, TopicRecord] = {}
        self._schemas: dict[str, tuple[int, bytes]] = {}   # type -> (schema id, definition)
        self._files: list[FileRecord] = []
        self._message_count = 0
        self._chunk_bytes = 0
        self._chunk_msgs = 0
        self._chunk_min_ns = 0
        self._chunk_max_ns = 0
        self._chunk_opened_wall = 0.0
        self.chunks_flushed = 0
        self._closed = False

        self._open_file()
        self._write_metadata_yaml(closed=False)

        self._stop = threading.Event()
        self._thread = None
        if autoflush_period_s:
            self._autoflush_period_s = float(autoflush_period_s)
            self._thread = threading.Thread(
                target=self._autoflush_loop, name="BagWriter-autoflush", daemon=True
            )
            self._thread.start()

    # ------------------------------------------------------------------ public API
    def add_topic(self, name: str, type_name: str, qos: Any = None) -> int:
        """Register a topic; returns its MCAP channel id. Re-adding the same topic/type is a no-op."""
        pkg, short = msgdefs.normalize_type(type_name)
        full_type = f"{pkg}/msg/{short}"
        with self._lock:
            self._check_open()
            if name in self._topics:
                t = self._topics[name]
                if t.type != full_type:
                    raise ValueError(f"topic {name} already added with type {t.type}, not {full_type}")
                return t.channel_id
            qos_list = _qos_list(qos)
            thash = msgdefs.type_hash(full_type)
            if full_type not in self._schemas:
                text = msgdefs.full_definition(full_type).encode("utf-8")
                schema_id = self._writer.register_schema(name=full_type, encoding="ros2msg", data=text)
                self._schemas[full_type] = (schema_id, text)
            metadata = {"offered_qos_profiles": dump_yaml(qos_list).rstrip("\n"), "topic_type_hash": thash}
            channel_id = self._writer.register_channel(
                topic=name, message_encoding="cdr", schema_id=self._schemas[full_type][0], metadata=metadata
            )
            self._topics[name] = TopicRecord(name, full_type, qos_list, thash, channel_id=channel_id,
                                             channel_metadata=metadata)
            self._write_metadata_yaml(closed=False)
            return channel_id

    def write(
        self,
        topic: str,
        data: bytes,
        log_time_ns: int,
        publish_time_ns: int | None = None,
        sequence: int = 0,
    ) -> None:
        """Append one serialized message. ``log_time_ns`` is the receive time (ns)."""
        if not isinstance(data, bytes):
            data = bytes(data)
        log_time_ns = int(log_time_ns)
        with self._lock:
            self._check_open()
            t = self._topics.get(topic)
            if t is None:
                raise KeyError(f"topic {topic!r} was not added; call add_topic() first")
            if self._split_due(log_time_ns):
                self._split()
            elif self._chunk_msgs and (
                max(self._chunk_max_ns, log_time_ns) - min(self._chunk_min_ns, log_time_ns)
                > self.max_chunk_duration_ns
            ):
                self._flush_chunk()
            self._writer.add_message(
                channel_id=t.channel_id,
                log_time=log_time_ns,
                data=data,
                publish_time=log_time_ns if publish_time_ns is None else int(publish_time_ns),
                sequence=int(sequence),
            )
            t.count += 1
            self._message_count += 1
            self._files[-1].add(log_time_ns)
            if self._chunk_msgs == 0:
                self._chunk_min_ns = self._chunk_max_ns = log_time_ns
                self._chunk_opened_wall = time.monotonic()
            else:
                self._chunk_min_ns = min(self._chunk_min_ns, log_time_ns)
                self._chunk_max_ns = max(self._chunk_max_ns, log_time_ns)
            self._chunk_msgs += 1
            self._chunk_bytes += len(data) + _MESSAGE_RECORD_OVERHEAD
            if self._chunk_bytes >= self.chunk_size:
                self._flush_chunk()

    def flush(self) -> None:
        """Close the open chunk (if it has messages) and flush it to the OS."""
        with self._lock:
            if not self._closed:
                self._flush_chunk()
                self._write_metadata_yaml(closed=False)

    def close(self) -> None:
        """Finish the MCAP file (summary, indexes, footer) and write the final metadata.yaml."""
        with self._lock:
            if self._closed:
                return
            self._stop.set()
            self._finish_file(closed=True)
            self._closed = True
            self._write_metadata_yaml(closed=True)
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5)

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def message_count(self) -> int:
        return self._message_count

    @property
    def topic_counts(self) -> dict[str, int]:
        with self._lock:
            return {name: t.count for name, t in self._topics.items()}

    @property
    def files(self) -> list[str]:
        """The bag's ``.mcap`` files so far, relative to :attr:`bag_dir`, in split order."""
        with self._lock:
            return [f.relative for f in self._files]

    @property
    def relative_file(self) -> str:
        """The file being written (the last one of a split bag)."""
        return self._files[-1].relative

    @property
    def mcap_path(self) -> Path:
        return self.bag_dir / self.relative_file

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ internals
    def _check_open(self) -> None:
        if self._closed:
            raise ValueError(f"bag {self.bag_dir} is closed")

    def _open_file(self) -> None:
        """Start ``<basename>_<i>.mcap`` with every schema and channel registered so far (same ids)."""
        record = FileRecord(f"{self.basename}_{len(self._files)}.mcap")
        self._file = open(self.bag_dir / record.relative, "xb")   # never overwrite a file of the bag
        self._writer = new_mcap_writer(self._file, self.compression)
        self._writer.start(profile="ros2", library=LIBRARY)
        for full_type, (schema_id, text) in self._schemas.items():
            if self._writer.register_schema(name=full_type, encoding="ros2msg", data=text) != schema_id:
                raise RuntimeError("schema ids differ between the files of a split bag")
        for t in self._topics.values():
            channel_id = self._writer.register_channel(topic=t.name, message_encoding="cdr",
                                                       schema_id=self._schemas[t.type][0],
                                                       metadata=t.channel_metadata)
            if channel_id != t.channel_id:
                raise RuntimeError("channel ids differ between the files of a split bag")
        self._file.flush()
        self._files.append(record)

    def _finish_file(self, closed: bool) -> None:
        """Summary, indexes and footer of the current file; the rosbag2 metadata record as of now."""
        self._flush_chunk(update_metadata=False)
        info = self._bag_info(closed=closed)
        self._writer.add_metadata("rosbag2", {"serialized_metadata": dump_yaml(info)})
        self._writer.finish()
        self._file.flush()
        if self.fsync:
            os.fsync(self._file.fileno())
        self._file.close()

    def _split_due(self, log_time_ns: int) -> bool:
        current = self._files[-1]
        if not current.count:
            return False
        if self.max_bag_size and self._file.tell() >= self.max_bag_size:
            return True
        return bool(self.max_bag_duration_ns) and log_time_ns - current.start_ns > self.max_bag_duration_ns

    def _split(self) -> None:
        self._finish_file(closed=False)
        self._open_file()
        self._write_metadata_yaml(closed=False)

    def _flush_chunk(self, update_metadata: bool = True) -> None:
        if self._chunk_msgs == 0:
            return
        self._writer.flush()  # finalizes the chunk + its message indexes, flushes the stream
        if self.fsync:
            os.fsync(self._file.fileno())
        self._chunk_msgs = 0
        self._chunk_bytes = 0
        self.chunks_flushed += 1
        # the provisional metadata.yaml (message counts so far) at most every metadata_refresh_s: dumping
        # it is pure-Python YAML, milliseconds that a recorder composed with the control loop holds the GIL for
        if update_metadata and time.monotonic() - self._metadata_written >= self.metadata_refresh_s:
            self._write_metadata_yaml(closed=False)

    def _autoflush_loop(self) -> None:
        period = self._autoflush_period_s
        while not self._stop.wait(period / 4):
            with self._lock:
                if self._closed:
                    return
                if self._chunk_msgs and time.monotonic() - self._chunk_opened_wall >= period:
                    self._flush_chunk()

    def _bag_info(self, closed: bool) -> dict[str, Any]:
        return bag_info(self._topics.values(), self._files, self.custom_data, closed)

    def _write_metadata_yaml(self, closed: bool) -> None:
        self._metadata_written = time.monotonic()
        write_metadata_yaml(self.bag_dir, self._bag_info(closed), fsync=self.fsync)


def dump_yaml(obj: Any) -> str:
    return yaml.safe_dump(obj, sort_keys=False, default_flow_style=False, allow_unicode=True)


class BackgroundWriter:
    """Hands messages to a :class:`BagWriter` on a thread of its own, in batches.

    A recorder callback then only appends to a deque (well under a microsecond, no thread woken), and
    never waits while a chunk is compressed and written or ``metadata.yaml`` is refreshed, which takes
    milliseconds: measured in a composed graph, those waits held up the control loop by up to 68 ms.
    The thread wakes every ``period_s`` and writes what has queued up: waking it per message (a blocking
    queue) cost more than the write itself on this machine. An error of the writing thread (disk full,
    say) is kept in :attr:`error` and raised by :meth:`close`.
    """

    def __init__(self, writer: BagWriter, period_s: float = 0.01):
        from collections import deque

        self.writer = writer
        self.error: BaseException | None = None
        self._pending: "deque" = deque()
        self._period_s = float(period_s)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._drain_loop, name="BagWriter-background", daemon=True)
        self._thread.start()

    def add_topic(self, name: str, type_name: str, qos: Any = None) -> int:
        return self.writer.add_topic(name, type_name, qos)

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        self._pending.append((topic, data, log_time_ns, publish_time_ns))   # deque.append: thread-safe

    def _drain(self) -> None:
        pending, write = self._pending, self.writer.write
        while pending:
            item = pending.popleft()
            if self.error is None:
                try:
                    write(*item)
                except BaseException as error:  # noqa: BLE001 - reported by close()
                    self.error = error

    def _drain_loop(self) -> None:
        while not self._stop.wait(self._period_s):
            self._drain()

    @property
    def bag_dir(self) -> Path:
        return self.writer.bag_dir

    @property
    def message_count(self) -> int:
        return self.writer.message_count

    def close(self) -> None:
        """Write everything queued, then close the bag."""
        self._stop.set()
        self._thread.join()
        self._drain()
        self.writer.close()
        if self.error is not None:
            raise self.error
