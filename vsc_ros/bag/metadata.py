"""A bag's ``metadata.yaml`` as rosbag2 (Jazzy, metadata version 9) writes it: topics with their QoS profiles
(as rosbag2 serializes them: string policies, ``{sec, nsec}`` durations), files with their log-time spans, the
``closed`` flag in ``custom_data``; written atomically. :class:`vsc_ros.bag.writer.BagWriter` keeps it current
while it records, :func:`vsc_ros.bag.recover.recover_bag` rewrites it for a recovered bag.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Mapping

import yaml

METADATA_VERSION = 9  # rosbag2 Jazzy
ROS_DISTRO = "jazzy"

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


def qos_profiles(qos: Any) -> list[dict[str, Any]]:
    if qos is None or isinstance(qos, Mapping) or hasattr(qos, "reliability"):
        return [qos_to_dict(qos)]
    return [qos_to_dict(q) for q in qos]  # an iterable of profiles (one per publisher)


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
    if os.path.islink(tmp) or os.path.isfile(tmp):   # a leftover, or a symlink planted there: removed, not followed
        os.unlink(tmp)
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o666)
    with open(fd, "w", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        if fsync:
            os.fsync(f.fileno())
    os.replace(tmp, path)
    return path


def dump_yaml(obj: Any) -> str:
    return yaml.safe_dump(obj, sort_keys=False, default_flow_style=False, allow_unicode=True)
