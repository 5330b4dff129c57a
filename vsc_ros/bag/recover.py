"""Make a bag whose recorder died (SIGKILL, power loss, full disk) a closed rosbag2 bag again.

A killed :class:`vsc_ros.bag.writer.BagWriter` leaves its last ``.mcap`` without summary and footer
(rosbags: "File end magic is invalid"; ``ros2 bag info`` fails) and a provisional ``metadata.yaml``
(``custom_data.closed: "false"``). :func:`recover_bag` rewrites each unfinished file: every message of
every complete chunk (all that reached the file; :func:`vsc_ros.bag.mcap_scan.scan` stops at the last
complete record) goes, with its log time, publish time and sequence, into a new MCAP with the ros2
profile, all schemas and channels, the rosbag2 metadata record, summary, indexes and footer. Then the
final ``metadata.yaml`` (counts, times and files as found, QoS from the channels) says ``closed: "true"``.

The original stays beside the new file (``<file>.unrecovered``, a hard link) until the new file and the
new ``metadata.yaml`` are complete on disk; only then is it removed (unless ``keep_original``). A
recovery that is itself interrupted can be run again: finished files are kept, unfinished ones rewritten.
"""
from __future__ import annotations

import os
import shutil
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import yaml
from mcap.records import Schema

from vsc_ros.bag import msgdefs
from vsc_ros.bag.mcap_scan import BagError, read_summary, scan
from vsc_ros.bag.reader import open_bag
from vsc_ros.bag.metadata import DEFAULT_QOS, FileRecord, TopicRecord, bag_info, dump_yaml, write_metadata_yaml
from vsc_ros.bag.writer import LIBRARY, new_mcap_writer

__all__ = ["FileRecovery", "Recovery", "recover_bag", "BACKUP_SUFFIX"]

#: the original of a rewritten file, kept beside it until the rewrite is complete
BACKUP_SUFFIX = ".unrecovered"
_TMP_SUFFIX = ".recovering"
#: chunk size of rewritten files (uncompressed bytes; what rosbag2's MCAP storage uses by default is 768 KiB)
_CHUNK_SIZE = 1 << 20


@dataclass
class FileRecovery:
    """What happened to one ``.mcap`` of the bag."""

    path: Path
    rewritten: bool          # False: the file was finished already and is kept as it is
    messages: int
    size: int                # bytes of the file before recovery
    readable_bytes: int      # end of its last complete record
    stop_reason: str = ""    # why the scan of an unfinished file stopped

    def to_dict(self) -> dict[str, Any]:
        return {"file": self.path.name, "rewritten": self.rewritten, "messages": self.messages,
                "size": self.size, "readable_bytes": self.readable_bytes, "stop_reason": self.stop_reason}


@dataclass
class Recovery:
    """The outcome of :func:`recover_bag`."""

    bag: Path
    was_closed: bool                       # nothing to do: the bag was closed already
    files: list[FileRecovery] = field(default_factory=list)
    topics: dict[str, int] = field(default_factory=dict)
    kept_originals: list[Path] = field(default_factory=list)

    @property
    def message_count(self) -> int:
        return sum(f.messages for f in self.files)

    def to_dict(self) -> dict[str, Any]:
        return {"bag": str(self.bag), "was_closed": self.was_closed, "message_count": self.message_count,
                "topics": self.topics, "files": [f.to_dict() for f in self.files],
                "kept_originals": [str(p) for p in self.kept_originals]}

    def summary(self) -> str:
        if self.was_closed:
            return f"{self.bag}: already closed ({self.message_count} messages); nothing to recover"
        parts = []
        for f in self.files:
            if f.rewritten:
                parts.append(f"{f.path.name}: {f.messages} messages, read up to byte {f.readable_bytes} of "
                             f"{f.size} ({f.stop_reason}), rewritten")
            else:
                parts.append(f"{f.path.name}: {f.messages} messages, finished, kept")
        kept = f"; originals kept: {', '.join(p.name for p in self.kept_originals)}" if self.kept_originals else ""
        return (f"{self.bag}: recovered {self.message_count} messages on {len(self.topics)} topics into a "
                f"closed bag ({'; '.join(parts)}){kept}")


def recover_bag(path: str | os.PathLike, keep_original: bool = False) -> Recovery:
    """Rewrite a bag that was not closed into a closed one, in place. Raises :class:`BagError`.

    ``path`` is a bag directory or one ``.mcap`` file (with no ``metadata.yaml`` beside it: only that
    file is rewritten). A closed bag is left untouched (``Recovery.was_closed``).
    """
    p = Path(path)
    if p.is_file() and (p.parent / "metadata.yaml").is_file():
        p = p.parent
    bag = open_bag(p)   # every "not a bag" error, with its one-line message
    if bag.closed:
        return Recovery(p, was_closed=True,
                        files=[FileRecovery(f.path, False, f.message_count, f.readable_bytes, f.readable_bytes)
                               for f in bag.files],
                        topics={name: t.count for name, t in bag.topics.items()})
    _check_recoverable(p, bag)
    old = bag.metadata or {}
    custom = {k: v for k, v in (old.get("custom_data") or {}).items() if k != "closed"}
    outcome = Recovery(p, was_closed=False)
    topics, files, rewritten, notes = _rewrite_unfinished(bag, _declared_topics(old), custom, outcome)
    backups = _commit(rewritten, p if p.is_dir() else p.parent)
    if p.is_dir():
        custom["recovered"] = (f"{datetime.now(timezone.utc).isoformat(timespec='seconds')} by vsc-ros bag "
                               f"recover: " + "; ".join(notes))
        write_metadata_yaml(p, bag_info(topics.values(), files, custom, closed=True), fsync=True)
        _fsync_dir(p)
    if keep_original:
        outcome.kept_originals = backups
    else:
        for backup in backups:
            backup.unlink(missing_ok=True)
    outcome.topics = {name: t.count for name, t in topics.items()}
    return outcome


def _check_recoverable(p: Path, bag) -> None:
    """BagError when a file's directory is not writable or a process still writes one of the files."""
    for f in bag.files:
        if not os.access(f.path.parent, os.W_OK):
            raise BagError(f"cannot recover {p}: {f.path.parent} is not writable")
    for pid, command in writers_of([f.path for f in bag.files]):
        raise BagError(f"cannot recover {p}: it is still being written by process {pid} ({command}); "
                       f"stop the recorder first")


def _declared_topics(metadata: dict) -> dict[str, dict]:
    """Topic -> its ``topic_metadata`` in the provisional ``metadata.yaml``."""
    declared = {}
    for entry in metadata.get("topics_with_message_count") or []:
        tm = entry.get("topic_metadata") or {}
        if tm.get("name"):
            declared[tm["name"]] = tm
    return declared


def _rewrite_unfinished(bag, declared: dict, custom: dict, outcome: Recovery):
    """Each unfinished file rewritten beside itself (``<file>.recovering``), finished ones counted.

    Returns (topics, file records, [(original, rewrite)], notes); on any error the rewrites are removed.
    Declared topics never seen in any file are listed with no messages.
    """
    topics: dict[str, TopicRecord] = {}
    files: list[FileRecord] = []
    rewritten: list[tuple[Path, Path]] = []
    notes = []
    try:
        for f in bag.files:
            record = FileRecord(f.path.name)
            files.append(record)
            size = f.path.stat().st_size
            if f.indexed:
                _take_finished(f.path, size, record, topics, declared)
                outcome.files.append(FileRecovery(f.path, False, record.count, size, size))
                continue
            tmp = f.path.with_name(f.path.name + _TMP_SUFFIX)
            rewritten.append((f.path, tmp))
            state = _rewrite(f.path, tmp, record, topics, declared, files, custom)
            outcome.files.append(FileRecovery(f.path, True, record.count, size, state["offset"], state["reason"]))
            notes.append(f"{f.path.name}: {record.count} messages up to byte {state['offset']} of {size} "
                         f"({state['reason']})")
    except BaseException:
        for _, tmp in rewritten:
            tmp.unlink(missing_ok=True)
        raise
    for name, tm in declared.items():
        if name not in topics:
            topics[name] = _declared_topic(name, tm)
    return topics, files, rewritten, notes


def _commit(rewritten: list[tuple[Path, Path]], directory: Path) -> list[Path]:
    """Put each finished rewrite in its original's place; returns the originals' second names.

    Each original gets a second name before the rewrite takes its place, so at every instant the
    file's name holds a complete file (the old or the new one).
    """
    backups = []
    for original, tmp in rewritten:
        backup = original.with_name(original.name + BACKUP_SUFFIX)
        if not backup.exists():
            try:
                os.link(original, backup)
            except OSError:
                shutil.copy2(original, backup)
        backups.append(backup)
        os.replace(tmp, original)
    _fsync_dir(directory)
    return backups


# ---------------------------------------------------------------------------------- internals
def _qos_of(channel_metadata: dict, declared: dict | None) -> list:
    text = channel_metadata.get("offered_qos_profiles")
    if text:
        try:
            qos = yaml.safe_load(text)
        except yaml.YAMLError:
            qos = None
        if isinstance(qos, list) and all(isinstance(q, dict) for q in qos):
            return qos
    if declared and isinstance(declared.get("offered_qos_profiles"), list):
        return declared["offered_qos_profiles"]
    return [dict(DEFAULT_QOS)]


def _type_hash(type_name: str, channel_metadata: dict, declared: dict | None) -> str:
    known = channel_metadata.get("topic_type_hash") or (declared or {}).get("type_description_hash")
    if known:
        return str(known)
    try:
        return msgdefs.type_hash(type_name)
    except msgdefs.MessageDefinitionError:
        return ""


def _topic(channel, schema, declared: dict) -> TopicRecord:
    type_name = schema.name if schema is not None else str((declared.get(channel.topic) or {}).get("type", ""))
    tm = declared.get(channel.topic)
    return TopicRecord(channel.topic, type_name, _qos_of(channel.metadata, tm),
                       _type_hash(type_name, channel.metadata, tm))


def _declared_topic(name: str, tm: dict) -> TopicRecord:
    type_name = str(tm.get("type", ""))
    return TopicRecord(name, type_name, _qos_of({}, tm), _type_hash(type_name, {}, tm))


def _take_finished(path: Path, size: int, record: FileRecord, topics: dict, declared: dict) -> None:
    """Counts and topics of a file that was finished (an earlier file of a split bag, or one already
    rewritten by an interrupted recovery)."""
    summary = read_summary(path, size)
    stats = summary.statistics
    for cid, channel in summary.channels.items():
        t = topics.get(channel.topic)
        if t is None:
            t = topics[channel.topic] = _topic(channel, summary.schemas.get(channel.schema_id), declared)
        t.count += int(stats.channel_message_counts.get(cid, 0))
    record.count = int(stats.message_count)
    if record.count:
        record.start_ns, record.end_ns = int(stats.message_start_time), int(stats.message_end_time)


def _rewrite(source: Path, target: Path, record: FileRecord, topics: dict, declared: dict,
             files: list, custom: dict) -> dict:
    """Copy every readable message of ``source`` into a finished MCAP ``target`` (fsynced).

    Channels are registered first in ``metadata.yaml``'s order (the writer's, so the ids are those of
    the bag's other files), declared topics whose channel never reached the file included."""
    try:
        return _copy_messages(source, target, record, topics, declared, files, custom)
    except BaseException:
        target.unlink(missing_ok=True)
        raise


def _new_file(path: Path) -> int:
    """A descriptor of ``path`` created anew (``O_EXCL | O_NOFOLLOW``): a leftover of a killed recovery, or a
    symlink planted under that name, is removed first, never written through."""
    if os.path.islink(path) or (os.path.lexists(path) and not os.path.isdir(path)):
        os.unlink(path)
    return os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o666)


def _copy_messages(source, target, record, topics, declared, files, custom) -> dict:
    messages, state = scan(source)
    for _ in messages:   # first pass: which schemas and channels the file holds
        pass
    in_file = {channel.topic: channel for channel in state["channels"].values()}
    with open(_new_file(target), "wb") as stream:
        writer = new_mcap_writer(stream, "zstd", chunk_size=_CHUNK_SIZE)
        writer.start(profile="ros2", library=LIBRARY)
        schema_ids: dict[tuple, int] = {}
        channel_ids: dict[str, int] = {}

        def register(topic: str, encoding: str, schema, metadata: dict) -> None:
            sid = 0
            if schema is not None:
                key = (schema.name, schema.encoding, schema.data)
                if key not in schema_ids:
                    schema_ids[key] = writer.register_schema(name=schema.name, encoding=schema.encoding,
                                                             data=schema.data)
                sid = schema_ids[key]
            channel_ids[topic] = writer.register_channel(topic=topic, message_encoding=encoding, schema_id=sid,
                                                         metadata=dict(metadata))

        for name, tm in declared.items():
            channel = in_file.get(name)
            if channel is not None:
                register(name, channel.message_encoding, state["schemas"].get(channel.schema_id), channel.metadata)
                continue
            try:   # declared, but its channel never reached the file (no chunk closed after it was added)
                text = msgdefs.full_definition(str(tm.get("type", ""))).encode("utf-8")
            except msgdefs.MessageDefinitionError:
                continue
            topic = topics.setdefault(name, _declared_topic(name, tm))
            register(name, "cdr", Schema(id=0, name=topic.type, encoding="ros2msg", data=text),
                     {"offered_qos_profiles": dump_yaml(topic.qos).rstrip("\n"), "topic_type_hash": topic.type_hash})
        for name, channel in in_file.items():
            if name not in channel_ids:
                register(name, channel.message_encoding, state["schemas"].get(channel.schema_id), channel.metadata)
        for name, channel in in_file.items():
            if name not in topics:
                topics[name] = _topic(channel, state["schemas"].get(channel.schema_id), declared)

        messages, state = scan(source)
        for _schema, channel, message in messages:
            writer.add_message(channel_id=channel_ids[channel.topic], log_time=message.log_time,
                               data=message.data, publish_time=message.publish_time, sequence=message.sequence)
            topics[channel.topic].count += 1
            record.add(message.log_time)
        info = bag_info(topics.values(), files, custom, closed=True)
        writer.add_metadata("rosbag2", {"serialized_metadata": dump_yaml(info)})
        writer.finish()
        stream.flush()
        os.fsync(stream.fileno())
    return state


def writers_of(paths) -> list[tuple[int, str]]:
    """Other processes that hold one of ``paths`` open for writing (from ``/proc``; Linux, best effort)."""
    wanted = {str(Path(x).resolve()) for x in paths}
    found = []
    for proc in Path("/proc").glob("[0-9]*"):
        if int(proc.name) == os.getpid():
            continue
        try:
            fds = list((proc / "fd").iterdir())
        except OSError:
            continue
        for fd in fds:
            try:
                if os.readlink(fd) not in wanted:
                    continue
                flags = next(line for line in (proc / "fdinfo" / fd.name).read_text().splitlines()
                             if line.startswith("flags:"))
            except (OSError, StopIteration):
                continue
            if int(flags.split()[1], 8) & os.O_ACCMODE in (os.O_WRONLY, os.O_RDWR):
                try:
                    command = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
                except OSError:
                    command = "?"
                found.append((int(proc.name), command[:120]))
                break
    return found


def _fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
