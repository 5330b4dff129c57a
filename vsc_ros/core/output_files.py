"""Where a command writes its files, and how: only into a regular file or a new one (issue 30).

Every file a ``vsc-ros`` command writes (``--out`` of ``design``, ``table``, ``animate``; ``simulate --csv``; the
figures of ``analyze``, ``compare`` and ``montecarlo``; their tables) goes through :func:`staged_path` or
:func:`output_file`: the content is written to a temporary file created beside the target (``O_EXCL``, so never
through anything planted there), which is renamed over the target only when the whole content is written, and
removed on every error. Before the work and again just before that rename the target is read with ``lstat``
(a symlink is not followed): a symlink, a directory, a character or block device, a FIFO or a socket is refused
(:class:`OutputError`, one line naming the path and what it is) and left as it was. Renaming over ``/dev/null``
would replace the device by a regular file; writing "into" a symlink would replace the file it points to.

Output directories (:func:`check_output_directory`) are refused the same way when they are a symlink or not a
directory. Only the last component is read without following: the directories above it are the user's own
choice of path.

ROS-free and numpy-free (the standard library only), so every layer that writes files imports it.
"""
from __future__ import annotations

import os
import stat
import tempfile
from contextlib import contextmanager
from pathlib import Path


class OutputError(Exception):
    """An output path that is not (or cannot become) a regular file or directory of ours; one line."""


#: what an ``lstat`` file type is called in the one-line refusals
_KINDS = ((stat.S_ISLNK, "a symlink"), (stat.S_ISDIR, "a directory"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"))


def file_kind(mode: int) -> str:
    """``a symlink``, ``a directory``, ``a character device``, ... of an ``st_mode`` (``a regular file``)."""
    for test, name in _KINDS:
        if test(mode):
            return name
    return "a regular file" if stat.S_ISREG(mode) else "not a regular file"


def _lstat(path: Path) -> os.stat_result | None:
    try:
        return os.lstat(path)
    except (FileNotFoundError, NotADirectoryError):   # absent; a file on the way: the caller's checks name it
        return None
    except OSError as error:
        raise OutputError(f"{path}: cannot read it ({error.strerror or error})") from None


def refuse_non_regular(path: str | os.PathLike, label: str = "") -> os.stat_result | None:
    """The ``lstat`` of ``path`` if it is a regular file, None if there is nothing there; else
    :class:`OutputError` naming what it is (``label``: the option, e.g. ``--out``, put before the path)."""
    path = Path(path)
    info = _lstat(path)
    if info is not None and not stat.S_ISREG(info.st_mode):
        raise OutputError(f"{label + ' ' if label else ''}{path}: is {file_kind(info.st_mode)}, not a regular file; "
                          f"nothing written (a file is written only into a regular file or a new one)")
    return info


def input_problem(path: str | os.PathLike) -> str | None:
    """Why ``path`` cannot be read as an input file (``is a FIFO, not a regular file``; symlinks followed, as a
    reader may), or None for a regular file or nothing there (the reader says "does not exist"). A FIFO would
    block the reader, a device feed it without end."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return None
    return None if stat.S_ISREG(mode) else f"is {file_kind(mode)}, not a regular file"


def check_output_file(path: str | os.PathLike, label: str = "") -> Path:
    """``path`` if a file can be written there (absent or a regular file we may write; its directory exists and
    takes a new file: probed with a temporary file), else :class:`OutputError` saying why."""
    target = Path(path)
    prefix = f"{label + ' ' if label else ''}{path}"
    info = refuse_non_regular(target, label)
    parent = target.parent
    if not parent.is_dir():
        what = "does not exist" if not parent.exists() else "is not a directory"
        raise OutputError(f"{prefix}: directory {parent} {what}")
    try:
        with tempfile.NamedTemporaryFile(dir=parent, prefix=f".{target.name}.", suffix=".probe"):
            pass
        if info is not None and not os.access(target, os.W_OK, follow_symlinks=False):
            raise PermissionError(f"{target} is read-only")
    except OSError as error:
        raise OutputError(f"{prefix}: cannot write there ({error.strerror or error})") from None
    return target


def check_output_directory(path: str | os.PathLike, label: str = "", empty: bool = True) -> Path:
    """``path`` if it is a directory (not a symlink to one; ``empty``: holding nothing) or absent; else
    :class:`OutputError` naming what it is."""
    target = Path(path)
    info = _lstat(target)
    prefix = f"{label + ' ' if label else ''}{path}"
    if info is None:
        return target
    if not stat.S_ISDIR(info.st_mode):
        raise OutputError(f"{prefix}: is {file_kind(info.st_mode)}, not a directory; nothing written")
    if empty and any(target.iterdir()):
        raise OutputError(f"{prefix}: exists and is not an empty directory")
    return target


def _new_file_mode(existing: os.stat_result | None) -> int:
    """The mode the target gets: an existing file's own, else what ``open()`` would have made (0666 - umask)."""
    if existing is not None:
        return stat.S_IMODE(existing.st_mode)
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


@contextmanager
def staged_path(path: str | os.PathLike, label: str = ""):
    """A new temporary file's path beside ``path`` (same extension: writers that pick the format by it see the
    right one), renamed over ``path`` when the block succeeds and removed when it fails. ``path`` must be a
    regular file or absent, checked before and again just before the rename (:func:`refuse_non_regular`)."""
    target = Path(path)
    refuse_non_regular(target, label)
    handle, name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=f".part{target.suffix}")
    os.close(handle)
    staged = Path(name)
    try:
        yield staged
        existing = refuse_non_regular(target, label)   # planted meanwhile: refused, the staged file removed
        os.chmod(staged, _new_file_mode(existing))
        os.replace(staged, target)
    except BaseException:
        try:
            os.unlink(staged)
        except FileNotFoundError:
            pass
        raise


@contextmanager
def output_file(path: str | os.PathLike, mode: str = "w", label: str = "", **open_args):
    """An open file whose content lands at ``path`` when the block succeeds (:func:`staged_path`)."""
    with staged_path(path, label) as staged:
        with open(staged, mode, **open_args) as handle:
            yield handle
