"""Crash-tolerant rosbag2-compatible MCAP writer fed with raw CDR bytes.

A bag is a directory ``<bag_dir>`` holding ``<basename>_0.mcap`` and ``metadata.yaml``, laid out as
rosbag2 (Jazzy, ``storage_identifier: mcap``) writes them, so ``ros2 bag info/play``, rosbags and
the mcap tools read it:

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
when topics are added and at chunk flushes; the final one says ``closed: "true"``.

All public methods take one lock, so the writer may be used from several callback threads.
"""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path
from typing import Any, Mapping

import yaml
from mcap.writer import CompressionType, IndexType, Writer
from mcap.writer import LIBRARY_IDENTIFIER as _MCAP_LIBRARY

from . import msgdefs

__all__ = [
    "BagWriter",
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


class _Topic:
    __slots__ = ("name", "type", "channel_id", "qos", "type_hash", "count")

    def __init__(self, name, type_name, channel_id, qos, type_hash):
        self.name = name
        self.type = type_name
        self.channel_id = channel_id
        self.qos = qos
        self.type_hash = type_hash
        self.count = 0


#: the directory inside a bag directory where ``vsc-ros run`` keeps the nodes' logs (the one entry a new
#: bag's directory may already hold)
RUN_LOG_DIR = "log"


class BagWriter:
    """Write a rosbag2-compatible MCAP bag directory from serialized (CDR) messages.

    :param bag_dir: directory to create; it must not exist or be empty (but for :data:`RUN_LOG_DIR`).
    :param chunk_size: close a chunk once its uncompressed size exceeds this many bytes.
    :param compression: ``'zstd'`` (default), ``'lz4'`` or ``'none'``.
    :param max_chunk_duration_ns: close a chunk once its messages' log times span more than this.
    :param autoflush_period_s: a background thread closes a chunk that has been open this long in
        wall time (covers topics that go quiet); ``None`` or ``0`` disables the thread.
    :param basename: file name stem; the file is ``<basename>_0.mcap`` (default: the directory
        name, as rosbag2 does).
    :param custom_data: extra ``custom_data`` string entries for ``metadata.yaml``.
    :param fsync: also ``os.fsync`` after every chunk (survives power loss, not only SIGKILL).
    :param metadata_refresh_s: refresh the provisional ``metadata.yaml`` at a chunk flush only if the last
        refresh is this old (0: at every flush; :meth:`flush` always refreshes).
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
    ):
        if compression not in _COMPRESSION:
            raise ValueError(f"compression must be one of 'zstd', 'lz4', 'none', got {compression!r}")
        if int(chunk_size) <= 0:
            raise ValueError("chunk_size must be positive")
        self.bag_dir = Path(bag_dir)
        if self.bag_dir.exists():
            if not self.bag_dir.is_dir():
                raise FileExistsError(f"bag path {self.bag_dir} exists and is not a directory")
            if any(entry.name != RUN_LOG_DIR for entry in self.bag_dir.iterdir()):
                raise FileExistsError(f"bag directory {self.bag_dir} exists and is not empty")
        self.bag_dir.mkdir(parents=True, exist_ok=True)
        name = basename if basename is not None else (self.bag_dir.resolve().name or "bag")
        self.relative_file = f"{name}_0.mcap"
        self.mcap_path = self.bag_dir / self.relative_file
        self.metadata_path = self.bag_dir / "metadata.yaml"
        self.chunk_size = int(chunk_size)
        self.max_chunk_duration_ns = int(max_chunk_duration_ns)
        self.compression = compression or "none"
        self.fsync = bool(fsync)
        self.custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}

        self._lock = threading.RLock()
        self._metadata_written = 0.0
        self.metadata_refresh_s = float(metadata_refresh_s)
        self._topics: dict[str, _Topic] = {}
        self._schemas: dict[str, int] = {}
        self._message_count = 0
        self._start_ns: int | None = None
        self._end_ns: int | None = None
        self._chunk_bytes = 0
        self._chunk_msgs = 0
        self._chunk_min_ns = 0
        self._chunk_max_ns = 0
        self._chunk_opened_wall = 0.0
        self.chunks_flushed = 0
        self._closed = False

        self._file = open(self.mcap_path, "wb")
        self._writer = Writer(
            self._file,
            # Chunks are closed by this class (size and time), never by the mcap Writer itself.
            chunk_size=2**62,
            compression=_COMPRESSION[compression],
            index_types=IndexType.ALL,
            repeat_channels=True,
            repeat_schemas=True,
            use_chunking=True,
            use_statistics=True,
            use_summary_offsets=True,
        )
        self._writer.start(profile="ros2", library=LIBRARY)
        self._file.flush()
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
            schema_id = self._schemas.get(full_type)
            if schema_id is None:
                text = msgdefs.full_definition(full_type)
                schema_id = self._writer.register_schema(
                    name=full_type, encoding="ros2msg", data=text.encode("utf-8")
                )
                self._schemas[full_type] = schema_id
            channel_id = self._writer.register_channel(
                topic=name,
                message_encoding="cdr",
                schema_id=schema_id,
                metadata={
                    "offered_qos_profiles": _dump_yaml(qos_list).rstrip("\n"),
                    "topic_type_hash": thash,
                },
            )
            self._topics[name] = _Topic(name, full_type, channel_id, qos_list, thash)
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
            if self._chunk_msgs and (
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
            if self._start_ns is None or log_time_ns < self._start_ns:
                self._start_ns = log_time_ns
            if self._end_ns is None or log_time_ns > self._end_ns:
                self._end_ns = log_time_ns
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
        """Finish the MCAP (summary, indexes, footer) and write the final metadata.yaml."""
        with self._lock:
            if self._closed:
                return
            self._stop.set()
            self._flush_chunk(update_metadata=False)
            info = self._bag_info(closed=True)
            self._writer.add_metadata(
                "rosbag2", {"serialized_metadata": _dump_yaml(info)}
            )
            self._writer.finish()
            self._file.flush()
            if self.fsync:
                os.fsync(self._file.fileno())
            self._file.close()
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

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ internals
    def _check_open(self) -> None:
        if self._closed:
            raise ValueError(f"bag {self.bag_dir} is closed")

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
        start = self._start_ns or 0
        duration = (self._end_ns - self._start_ns) if self._message_count else 0
        custom = dict(self.custom_data)
        custom["closed"] = "true" if closed else "false"
        return {
            "version": METADATA_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": self._message_count,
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
                for t in self._topics.values()
            ],
            # Chunk compression is MCAP storage-level; rosbag2 leaves these empty then.
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [self.relative_file],
            "files": [
                {
                    "path": self.relative_file,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": duration},
                    "message_count": self._message_count,
                }
            ],
            "custom_data": custom,
            "ros_distro": ROS_DISTRO,
        }

    def _write_metadata_yaml(self, closed: bool) -> None:
        self._metadata_written = time.monotonic()
        text = _dump_yaml({"rosbag2_bagfile_information": self._bag_info(closed)})
        tmp = self.metadata_path.with_name("metadata.yaml.tmp")
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            if self.fsync:
                os.fsync(f.fileno())
        os.replace(tmp, self.metadata_path)


def _dump_yaml(obj: Any) -> str:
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
