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
unclosed is made whole again by :func:`vsc_ros.bag.recover.recover_bag` (``vsc-ros bag recover``). The
``metadata.yaml`` itself (topics, QoS profiles, files) is :mod:`vsc_ros.bag.metadata`'s.

All public methods take one lock, so the writer may be used from several callback threads.
"""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path
from typing import Any, Mapping

from mcap.writer import LIBRARY_IDENTIFIER as _MCAP_LIBRARY
from mcap.writer import CompressionType, IndexType, Writer

from vsc_ros.bag import msgdefs
from vsc_ros.bag.metadata import FileRecord, TopicRecord, bag_info, dump_yaml, qos_profiles, write_metadata_yaml

__all__ = ["BackgroundWriter", "BagWriter", "LIBRARY", "RUN_LOG_DIR", "new_mcap_writer"]

LIBRARY = f"vsc_ros.bag/0.1 ({_MCAP_LIBRARY})"

# Per-message record overhead inside a chunk: opcode 1 + length 8 + channel 2 + sequence 4 +
# log_time 8 + publish_time 8.
_MESSAGE_RECORD_OVERHEAD = 31

_COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
    "": CompressionType.NONE,
    None: CompressionType.NONE,
}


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

    Every file of a split bag is a finished MCAP of its own (all schemas and channels, summary, footer);
    ``metadata.yaml`` lists them in order, so rosbag2, rosbags and :mod:`vsc_ros.bag.reader` read the bag as one.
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
            qos_list = qos_profiles(qos)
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


IDLE_DRAIN_S = 0.1   #: the background writer's wake period while nothing comes (s)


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
        # idle (nothing came since the last wake), a wake every IDLE_DRAIN_S: 100 Hz wakes cost an idle recorder
        period = self._period_s   # 0.012 core here, a third of its idle CPU; what comes meanwhile waits in memory
        while not self._stop.wait(period):
            period = self._period_s if self._pending else max(self._period_s, IDLE_DRAIN_S)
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
