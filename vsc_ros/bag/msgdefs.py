"""Full ROS 2 message definitions in rosbag2's concatenated ``ros2msg`` form.

``ros2 bag record`` (rosbag2_storage_mcap's ``MessageDefinitionCache::get_full_text``) stores, as
the MCAP schema of each topic type, the top-level ``.msg`` text followed by every (transitive)
dependency exactly once, each introduced by::

    \\n
    ================================================================================\\n
    MSG: pkg/Name\\n
    <text of pkg/msg/Name.msg>

Dependencies are visited depth first, in sorted order per message, as rosbag2 does (it keeps them
in a ``std::set``). The ``MSG:`` names are the ones written in the ``.msg`` files
(``std_msgs/Header``), with same-package references qualified by the package.

This module is ROS-free: it only reads ``.msg`` files from the share directories, found through
``ament_index_python`` (``AMENT_PREFIX_PATH``) with ``sys.prefix/share`` as a fallback.

Why the text is built here and not by ``rosbags.typesys`` (``Typestore.generate_msgdef``): the typestore
regenerates a definition from its parsed fields (comments and blank lines gone, constants reformatted,
dependencies in first-use order, no blank line before each separator), so its bytes differ from what
rosbag2 stores for every type this project records. Both decode the same, but a bag's schema should be
rosbag2's. The type hash is the typestore's (``Typestore.hash_rihs01``, equal to rosidl's for every type
recorded here, see test_bag.py); the installed ``.json`` remains for types the typestore does not ship.
"""

from __future__ import annotations

import functools
import json
import os
import re
import sys

__all__ = [
    "MessageDefinitionError",
    "SEPARATOR",
    "full_definition",
    "find_msg_file",
    "normalize_type",
    "type_hash",
]

SEPARATOR = "=" * 80

# rosidl primitive types (plus the ROS 1 names rosbag2 also treats as built in).
PRIMITIVE_TYPES = frozenset(
    {
        "bool",
        "byte",
        "char",
        "float32",
        "float64",
        "int8",
        "uint8",
        "int16",
        "uint16",
        "int32",
        "uint32",
        "int64",
        "uint64",
        "string",
        "wstring",
    }
)

_TYPE_RE = re.compile(r"^([A-Za-z][A-Za-z0-9_]*)/(?:(msg)/)?([A-Za-z][A-Za-z0-9_]*)$")
_MAX_DEPTH = 50


class MessageDefinitionError(LookupError):
    """A message type could not be resolved to .msg files."""


def normalize_type(type_name: str) -> tuple[str, str]:
    """``'pkg/msg/Name'`` or ``'pkg/Name'`` -> ``('pkg', 'Name')``."""
    m = _TYPE_RE.match(type_name.strip()) if isinstance(type_name, str) else None
    if m is None:
        raise MessageDefinitionError(
            f"message type {type_name!r} is not of the form 'pkg/msg/Name' or 'pkg/Name'"
        )
    return m.group(1), m.group(3)


def _share_dirs(package: str) -> list[str]:
    """Candidate share directories of ``package``, most authoritative first."""
    dirs: list[str] = []
    try:
        from ament_index_python.packages import (  # noqa: PLC0415
            PackageNotFoundError,
            get_package_share_directory,
        )

        try:
            dirs.append(get_package_share_directory(package))
        except (PackageNotFoundError, LookupError, OSError, ValueError):
            pass
    except ImportError:
        pass
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            dirs.append(os.path.join(prefix, "share", package))
    dirs.append(os.path.join(sys.prefix, "share", package))
    seen: set[str] = set()
    out = []
    for d in dirs:
        if d not in seen:
            seen.add(d)
            out.append(d)
    return out


@functools.lru_cache(maxsize=None)
def find_msg_file(type_name: str, ext: str = ".msg") -> str:
    """Path of the interface file of ``type_name`` (``.msg`` by default)."""
    package, name = normalize_type(type_name)
    tried = []
    for share in _share_dirs(package):
        path = os.path.join(share, "msg", name + ext)
        tried.append(path)
        if os.path.isfile(path):
            return path
    raise MessageDefinitionError(
        f"unknown message type {package}/msg/{name}: no {name}{ext} in "
        + ", ".join(tried)
        + " (is AMENT_PREFIX_PATH set and the package installed?)"
    )


#: interfaces whose package has no wheel here, as their upstream ``.msg`` files read (rosbag2 stores the
#: text as is); an installed ``.msg`` file wins
BUNDLED = {"tf2_msgs/TFMessage": "geometry_msgs/TransformStamped[] transforms\n"}


@functools.lru_cache(maxsize=None)
def _load(type_name: str) -> tuple[str, tuple[str, ...]]:
    """(text, sorted dependency names as written 'pkg/Name') of one message."""
    package, name = normalize_type(type_name)
    try:
        path = find_msg_file(type_name)
    except MessageDefinitionError:
        if f"{package}/{name}" not in BUNDLED:
            raise
        text = BUNDLED[f"{package}/{name}"]
        return text, tuple(sorted(_dependencies(text, package)))
    with open(path, encoding="utf-8") as f:
        text = f.read()
    return text, tuple(sorted(_dependencies(text, package)))


def _dependencies(text: str, package: str) -> set[str]:
    deps: set[str] = set()
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        field_type = line.split()[0]
        field_type = field_type.split("[", 1)[0]  # arrays: T[], T[3], T[<=3]
        field_type = field_type.split("<=", 1)[0]  # bounded strings: string<=10
        if field_type in PRIMITIVE_TYPES:
            continue
        if "/" not in field_type:
            field_type = f"{package}/{field_type}"
        else:
            pkg, name = normalize_type(field_type)
            field_type = f"{pkg}/{name}"
        deps.add(field_type)
    return deps


@functools.lru_cache(maxsize=None)
def full_definition(type_name: str) -> str:
    """The concatenated definition of ``type_name`` as rosbag2 stores it (encoding ``ros2msg``).

    Raises :class:`MessageDefinitionError` for unknown types or malformed names.
    """
    package, name = normalize_type(type_name)
    seen: set[str] = set()

    def append(tname: str, depth: int) -> str:
        if depth <= 0:
            raise MessageDefinitionError(
                f"maximum recursion depth reached resolving {package}/msg/{name}"
            )
        try:
            text, deps = _load(tname)
        except MessageDefinitionError as exc:
            if tname == f"{package}/{name}":
                raise
            raise MessageDefinitionError(
                f"cannot resolve dependency {tname} of {package}/msg/{name}: {exc}"
            ) from None
        out = [text]
        for dep in deps:
            if dep not in seen:
                seen.add(dep)
                out.append(f"\n{SEPARATOR}\nMSG: {dep}\n")
                out.append(append(dep, depth - 1))
        return "".join(out)

    return append(f"{package}/{name}", _MAX_DEPTH)


@functools.lru_cache(maxsize=1)
def _jazzy_typestore():
    from rosbags.typesys import Stores, get_typestore  # noqa: PLC0415 - loading it takes a while

    return get_typestore(Stores.ROS2_JAZZY)


@functools.lru_cache(maxsize=None)
def type_hash(type_name: str) -> str:
    """The ``RIHS01_...`` type description hash, or ``''`` when it cannot be known.

    rosbag2 stores it as ``type_description_hash`` (metadata.yaml) and ``topic_type_hash``
    (MCAP channel metadata). From the rosbags Jazzy typestore; a type it does not ship is looked up
    in its installed type description (``.json``); neither gives ``''``.
    """
    package, name = normalize_type(type_name)
    store = _jazzy_typestore()
    if f"{package}/msg/{name}" in store.fielddefs:
        return store.hash_rihs01(f"{package}/msg/{name}")
    return _installed_type_hash(package, name)


def _installed_type_hash(package: str, name: str) -> str:
    """The hash in ``share/<package>/msg/<name>.json`` (written by rosidl), or ``''``."""
    try:
        path = find_msg_file(f"{package}/{name}", ext=".json")
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
    except (MessageDefinitionError, OSError, ValueError):
        return ""
    full = f"{package}/msg/{name}"
    for entry in data.get("type_hashes", []):
        if entry.get("type_name") == full:
            return str(entry.get("hash_string", ""))
    return ""
