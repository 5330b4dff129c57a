"""Read rosbag2 MCAP bags (closed, or cut short by a crash).

``open_bag(path)`` takes a bag directory (``metadata.yaml`` + ``*.mcap``) or one ``.mcap`` file. A bag
split into several files (``<name>_0.mcap``, ``<name>_1.mcap``, ...) reads as one, file after file.
A complete file is read through its summary and indexes (``mcap.reader.make_reader``); a file
without a valid summary/footer (killed recorder, truncated copy) is read by a linear scan that
stops cleanly at the last complete record, so every message of every complete chunk is
recovered (:mod:`vsc_ros.bag.mcap_scan`: the summary checks and the scan). Messages are decoded with
``mcap_ros2.decoder.DecoderFactory`` from the schemas in the file, so no ROS installation is needed to read.
"""

from __future__ import annotations

import io
import os
import stat
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator

import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from vsc_ros.bag.mcap_scan import MCAP_MAGIC, BagError, failed_chunks, one_line, read_summary, scan

__all__ = ["Bag", "BagError", "McapFile", "TopicInfo", "open_bag", "path_inside", "split_order"]


@dataclass
class TopicInfo:
    type: str
    count: int


@dataclass
class McapFile:
    """What was found in one .mcap file of a bag."""

    path: Path
    indexed: bool  # valid footer + summary (the file was finished)
    message_count: int = 0  # messages readable from this file
    start_time_ns: int | None = None
    end_time_ns: int | None = None
    readable_bytes: int = 0  # for an unindexed file: end offset of the last complete record
    stop_reason: str = ""  # for an unindexed file: why the scan stopped
    topics: dict[str, TopicInfo] = field(default_factory=dict)
    # chunks failing their CRC (finished file: refused; else skipped)
    failed_chunks: list[str] = field(default_factory=list)
    chunk_count: int = 0


def _refuse_non_regular(path: Path) -> None:
    """BagError naming what ``path`` is (a FIFO, a directory, a device) unless it is a regular file."""
    try:
        mode = os.stat(path).st_mode
    except OSError as exc:
        raise BagError(f"cannot read {path}: {one_line(exc)}") from exc
    if not stat.S_ISREG(mode):
        kind = ("a FIFO" if stat.S_ISFIFO(mode) else "a directory" if stat.S_ISDIR(mode) else
                "a character device" if stat.S_ISCHR(mode) else "a block device" if stat.S_ISBLK(mode) else
                "a socket" if stat.S_ISSOCK(mode) else "not a regular file")
        raise BagError(f"{path}: is {kind}, not a regular file (an MCAP file is read only from a regular file)")


def open_bag(path: str | os.PathLike) -> "Bag":
    """Open a bag directory or an ``.mcap`` file. Raises :class:`BagError`."""
    return Bag(path)


class Bag:
    """An opened bag.

    Attributes: ``path`` (what was opened), ``files`` (:class:`McapFile` per .mcap), ``metadata``
    (the ``rosbag2_bagfile_information`` dict, or ``None``), ``topics`` (name ->
    :class:`TopicInfo` with the readable message count), ``closed``, ``message_count``,
    ``start_time_ns``, ``end_time_ns``.
    """

    def __init__(self, path: str | os.PathLike):
        p = Path(path)
        self.path = p
        if not p.exists():
            raise BagError(f"bag path does not exist: {p}")
        self.metadata: dict[str, Any] | None = None
        bag_dir = p if p.is_dir() else p.parent
        meta_path = bag_dir / "metadata.yaml"
        if meta_path.is_file():
            self.metadata = self._load_metadata(meta_path)

        if p.is_dir():
            mcaps = self._files_from_dir(p)
        else:
            mcaps = [p]
        self.files = [self._inspect(m) for m in mcaps]
        _refuse_failed_chunks(self.files)

        self.topics: dict[str, TopicInfo] = {}
        for f in self.files:
            for name, info in f.topics.items():
                cur = self.topics.get(name)
                if cur is None:
                    self.topics[name] = TopicInfo(info.type, info.count)
                else:
                    cur.count += info.count
        # Topics declared in metadata.yaml but without any channel in the readable data.
        if self.metadata:
            for entry in self.metadata.get("topics_with_message_count") or []:
                tm = entry.get("topic_metadata") or {}
                if tm.get("name") and tm["name"] not in self.topics:
                    self.topics[tm["name"]] = TopicInfo(str(tm.get("type", "")), 0)
        self.message_count = sum(f.message_count for f in self.files)
        starts = [f.start_time_ns for f in self.files if f.start_time_ns is not None]
        ends = [f.end_time_ns for f in self.files if f.end_time_ns is not None]
        self.start_time_ns = min(starts) if starts else None
        self.end_time_ns = max(ends) if ends else None

    # ------------------------------------------------------------------ properties
    @property
    def metadata_closed(self) -> bool:
        """metadata.yaml says the recording was closed (no metadata.yaml: taken as closed)."""
        if self.metadata is None:
            return True
        custom = self.metadata.get("custom_data") or {}
        return str(custom.get("closed", "true")).lower() == "true"

    @property
    def indexed(self) -> bool:
        return all(f.indexed for f in self.files)

    @property
    def closed(self) -> bool:
        """metadata.yaml says closed AND every .mcap has a valid summary and footer."""
        return self.metadata_closed and self.indexed

    @property
    def metadata_message_count(self) -> int | None:
        return None if self.metadata is None else int(self.metadata.get("message_count", 0))

    def __repr__(self) -> str:
        return (
            f"Bag({str(self.path)!r}, closed={self.closed}, messages={self.message_count}, "
            f"topics={ {k: (v.type, v.count) for k, v in self.topics.items()} })"
        )

    # ------------------------------------------------------------------ reading
    def messages(self, topics: Iterable[str] | str | None = None) -> Iterator[tuple[str, int, Any]]:
        """Yield ``(topic, log_time_ns, decoded message)``, in log-time order per file."""
        factory = DecoderFactory()
        decoders: dict[tuple, Any] = {}
        for topic, log_time, schema, channel, data in self._raw(topics):
            # by topic and schema, not channel id: the files of a split bag may number channels differently
            key = (topic, channel.message_encoding, None if schema is None else (schema.name, schema.data))
            dec = decoders.get(key)
            if dec is None:
                dec = factory.decoder_for(channel.message_encoding, schema)
                if dec is None:
                    raise BagError(
                        f"{self.path}: no decoder for topic {topic} "
                        f"(encoding {channel.message_encoding!r})"
                    )
                decoders[key] = dec
            yield topic, log_time, dec(data)

    def raw_messages(
        self, topics: Iterable[str] | str | None = None
    ) -> Iterator[tuple[str, int, bytes]]:
        """Yield ``(topic, log_time_ns, CDR bytes)``."""
        for topic, log_time, _schema, _channel, data in self._raw(topics):
            yield topic, log_time, data

    def _raw(self, topics):
        if isinstance(topics, str):
            topics = [topics]
        wanted = None if topics is None else set(topics)
        for f in self.files:
            if f.indexed:
                try:
                    with open(f.path, "rb") as fh:
                        reader = make_reader(fh, validate_crcs=True)
                        for schema, channel, msg in reader.iter_messages(
                            topics=None if wanted is None else list(wanted), log_time_order=True
                        ):
                            yield channel.topic, msg.log_time, schema, channel, msg.data
                except BagError:
                    raise
                except Exception as exc:  # noqa: BLE001 - one clear error for any decode failure
                    raise BagError(f"cannot read {f.path}: {one_line(exc)}") from exc
            else:
                for schema, channel, msg in scan(f.path)[0]:
                    if wanted is None or channel.topic in wanted:
                        yield channel.topic, msg.log_time, schema, channel, msg.data

    # ------------------------------------------------------------------ opening
    @staticmethod
    def _load_metadata(meta_path: Path) -> dict[str, Any] | None:
        try:
            with open(meta_path, encoding="utf-8") as f:
                doc = yaml.safe_load(f)
        except OSError as exc:
            raise BagError(f"cannot read {meta_path}: {one_line(exc)}") from exc
        except yaml.YAMLError as exc:
            raise BagError(f"{meta_path} is not valid YAML: {one_line(exc)}") from exc
        if not isinstance(doc, dict) or not isinstance(doc.get("rosbag2_bagfile_information"), dict):
            raise BagError(f"{meta_path} has no rosbag2_bagfile_information mapping")
        return doc["rosbag2_bagfile_information"]

    def _files_from_dir(self, d: Path) -> list[Path]:
        """The bag's .mcap files in split order: as ``metadata.yaml`` lists them (a listed file that
        is missing is an error: the bag would be read short), plus, while the bag is not closed, any
        file the recorder started after it last wrote ``metadata.yaml``."""
        listed: list[Path] = []
        if self.metadata:
            for rel in self.metadata.get("relative_file_paths") or []:
                cand = path_inside(d, str(rel), f"{d / 'metadata.yaml'} lists")
                if cand.suffix != ".mcap":
                    continue
                if not cand.is_file():
                    if os.path.lexists(cand):
                        _refuse_non_regular(cand)
                    raise BagError(f"{d / 'metadata.yaml'} lists {rel}, which is missing from {d}")
                listed.append(cand)
        if listed and self.metadata_closed:
            return listed
        extra = [path_inside(d, x.name, "the bag holds") for x in d.glob("*.mcap") if not x.is_dir()]  # a FIFO: refused
        extra = [x for x in extra if x not in listed]
        found = listed + sorted(extra, key=split_order)
        if not found:
            raise BagError(f"no .mcap file in bag directory {d}")
        return found

    def _inspect(self, path: Path) -> McapFile:
        _refuse_non_regular(path)   # a FIFO would block the open, a device be read without end
        try:
            with open(path, "rb") as fh:
                head = fh.read(8)
                fh.seek(0, io.SEEK_END)
                size = fh.tell()
        except OSError as exc:
            raise BagError(f"cannot read {path}: {one_line(exc)}") from exc
        if len(head) == 0:
            raise BagError(f"not an MCAP file (empty): {path}")
        if head != MCAP_MAGIC[: len(head)] or len(head) < 8:
            if head == MCAP_MAGIC[: len(head)]:
                return McapFile(path, indexed=False, stop_reason="file shorter than the magic")
            raise BagError(f"not an MCAP file (bad magic {head!r}): {path}")

        summary = read_summary(path, size)
        if summary is not None:
            info = McapFile(path, indexed=True, readable_bytes=size, failed_chunks=failed_chunks(path, summary),
                            chunk_count=len(summary.chunk_indexes))
            stats = summary.statistics
            for cid, ch in summary.channels.items():
                sch = summary.schemas.get(ch.schema_id)
                info.topics[ch.topic] = TopicInfo(
                    sch.name if sch else "", int(stats.channel_message_counts.get(cid, 0))
                )
            info.message_count = int(stats.message_count)
            if stats.message_count:
                info.start_time_ns = int(stats.message_start_time)
                info.end_time_ns = int(stats.message_end_time)
            return info

        # No valid summary: linear scan up to the last complete record.
        info = McapFile(path, indexed=False)
        it, state = scan(path)
        for schema, channel, msg in it:
            t = info.topics.get(channel.topic)
            if t is None:
                info.topics[channel.topic] = TopicInfo(schema.name if schema else "", 1)
            else:
                t.count += 1
            info.message_count += 1
            lt = msg.log_time
            info.start_time_ns = lt if info.start_time_ns is None else min(info.start_time_ns, lt)
            info.end_time_ns = lt if info.end_time_ns is None else max(info.end_time_ns, lt)
        for ch in state["channels"].values():  # channels without messages
            if ch.topic not in info.topics:
                sch = state["schemas"].get(ch.schema_id)
                info.topics[ch.topic] = TopicInfo(sch.name if sch else "", 0)
        info.readable_bytes = state["offset"]
        info.stop_reason = state["reason"]
        info.failed_chunks = state["failed_chunks"]
        return info


def split_order(path: Path) -> tuple:
    """Sort key of a bag's files: ``x_2.mcap`` before ``x_10.mcap`` (the split index as a number)."""
    stem, _, index = path.stem.rpartition("_")
    return (stem, int(index)) if index.isdigit() else (path.stem, -1)


def _refuse_failed_chunks(files: list[McapFile]) -> None:
    """One error naming the chunks of finished files that fail their CRC: their messages would be read wrong."""
    for f in files:
        if f.indexed and f.failed_chunks:   # an unfinished file's are skipped and named in its stop reason
            more = f" and {len(f.failed_chunks) - 1} more" if len(f.failed_chunks) > 1 else ""
            raise BagError(f"{f.path}: {len(f.failed_chunks)} of {f.chunk_count} chunks fail their CRC check, "
                           f"the bag is corrupt: {f.failed_chunks[0]}{more}")


def path_inside(directory: Path, name: str, what: str) -> Path:
    """``directory / name`` when that names a file inside ``directory`` (symbolic links resolved), else
    :class:`BagError`: a bag is data from elsewhere, nothing in it may name a file outside it."""
    candidate = directory / name
    base = directory.resolve()
    if Path(name).is_absolute() or not candidate.resolve().is_relative_to(base):
        raise BagError(f"{what} {name}, which is outside the bag directory {directory}: refused")
    return candidate
