"""A directory of this user's own on this host, opened only when nobody else can plant anything in it (issue 30).

The hot standby's lock files (:mod:`vsc_ros.runtime.liveness`) live under the system's temporary directory
(``$TMPDIR``, usually ``/tmp``), where any local user may create names first: a ``vsc_ros-<uid>`` directory of
theirs, a ``domainN`` symlink to a directory of the victim's, a lock file that is a symlink to a file whose
content the controller would then replace by its PID. :func:`open_private_directory` walks the path one
component at a time with directory descriptors (``openat``), so what it checks is what it opens:

* every directory above the private part (``/``, ``/tmp``, ...) is owned by root or this user and is writable by
  nobody else unless it is sticky (``/tmp``'s 1777: others cannot remove or rename our names in it); a symlink
  there is followed only when root or this user owns it;
* every component of the private part is created ``0700`` if absent, and must be a directory (never a symlink:
  ``O_NOFOLLOW``) owned by this user and writable by neither group nor others.

Anything else is :class:`UnsafeDirectory`, one line naming the path and the reason; nothing is created past it.
:func:`open_private_file` opens a file in such a directory the same way: never through a symlink, and only a
regular file of this user's with one link (a hard link planted to another file is refused too).
"""
from __future__ import annotations

import errno
import os
import stat
from pathlib import Path


class UnsafeDirectory(RuntimeError):
    """A directory on the way that another user could have planted or could write; one line."""


_DIRECTORY = os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC


def _mode_text(info: os.stat_result) -> str:
    return f"mode {stat.S_IMODE(info.st_mode):04o}"


def _check_ancestor(path: Path, info: os.stat_result, uid: int) -> None:
    if info.st_uid not in (0, uid):
        raise UnsafeDirectory(f"{path}: owned by uid {info.st_uid}, neither root nor this user (uid {uid})")
    if info.st_mode & (stat.S_IWGRP | stat.S_IWOTH) and not info.st_mode & stat.S_ISVTX:
        raise UnsafeDirectory(f"{path}: writable by others and not sticky ({_mode_text(info)})")


def _check_private(path: Path, info: os.stat_result, uid: int) -> None:
    if info.st_uid != uid:
        raise UnsafeDirectory(f"{path}: owned by uid {info.st_uid}, not by this user (uid {uid}); "
                              f"another user made it: remove it")
    if info.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        raise UnsafeDirectory(f"{path}: writable by group or others ({_mode_text(info)}); "
                              f"`chmod go-w {path}` or remove it")


def _open_ancestors(root: Path, uid: int) -> int:
    """A descriptor of ``root`` (absolute), every directory from ``/`` down to it checked (:func:`_check_ancestor`)."""
    fd = os.open("/", _DIRECTORY)
    here = Path("/")
    try:
        _check_ancestor(here, os.fstat(fd), uid)
        for part in root.parts[1:]:
            here = here / part
            link = os.stat(part, dir_fd=fd, follow_symlinks=False)
            if stat.S_ISLNK(link.st_mode) and link.st_uid not in (0, uid):
                raise UnsafeDirectory(f"{here}: a symlink owned by uid {link.st_uid}, neither root nor this user")
            new = os.open(part, _DIRECTORY, dir_fd=fd)   # a trusted symlink (root's /var/run) is followed
            os.close(fd)
            fd = new
            _check_ancestor(here, os.fstat(fd), uid)
    except FileNotFoundError:
        os.close(fd)
        raise UnsafeDirectory(f"{here}: does not exist") from None
    except NotADirectoryError:
        os.close(fd)
        raise UnsafeDirectory(f"{here}: is not a directory") from None
    except BaseException:
        os.close(fd)
        raise
    return fd


def open_private_directory(root: str | os.PathLike, parts) -> int:
    """An ``O_DIRECTORY`` descriptor of ``root/parts...``: ``root`` and the directories above it checked as shared
    ones, each of ``parts`` created ``0700`` if absent and checked as this user's own (module docstring); the
    caller closes it. :class:`UnsafeDirectory` naming the first directory that fails, with the reason."""
    uid = os.geteuid()
    here = Path(os.path.abspath(root))
    fd = _open_ancestors(here, uid)
    try:
        for part in parts:
            if part in ("", ".", "..") or "/" in part:
                raise UnsafeDirectory(f"{here}: {part!r} is not a plain directory name")
            here = here / part
            try:
                os.mkdir(part, 0o700, dir_fd=fd)
            except FileExistsError:
                pass
            try:
                new = os.open(part, _DIRECTORY | os.O_NOFOLLOW, dir_fd=fd)
            except OSError as error:
                if error.errno in (errno.ELOOP, errno.ENOTDIR):
                    link = os.stat(part, dir_fd=fd, follow_symlinks=False)
                    kind = "a symlink" if stat.S_ISLNK(link.st_mode) else "not a directory"
                    raise UnsafeDirectory(f"{here}: is {kind}; this user's own directory was expected there "
                                          f"(remove it)") from None
                raise
            os.close(fd)
            fd = new
            _check_private(here, os.fstat(fd), uid)
    except BaseException:
        os.close(fd)
        raise
    return fd


def open_private_file(dir_fd: int, name: str, directory: Path, create: bool = True) -> int:
    """A read-write descriptor of ``name`` in the directory ``dir_fd`` (``directory``: its path, for the message):
    ``O_NOFOLLOW``, created ``0600`` if ``create``; :class:`UnsafeDirectory` unless it is a regular file of this
    user's with one link. FileNotFoundError when it is absent and not ``create``."""
    flags = os.O_RDWR | os.O_NOFOLLOW | os.O_CLOEXEC | os.O_NONBLOCK | (os.O_CREAT if create else 0)
    try:
        fd = os.open(name, flags, 0o600, dir_fd=dir_fd)
    except OSError as error:
        if error.errno in (errno.ELOOP, errno.EISDIR, errno.ENXIO):
            kind = "a symlink" if error.errno == errno.ELOOP else "not a regular file"
            raise UnsafeDirectory(f"{directory / name}: is {kind}; a lock file of this user's was expected there "
                                  f"(remove it)") from None
        raise
    info = os.fstat(fd)
    problem = ("not a regular file" if not stat.S_ISREG(info.st_mode) else
               f"owned by uid {info.st_uid}, not by this user" if info.st_uid != os.geteuid() else
               f"a file with {info.st_nlink} hard links" if info.st_nlink != 1 else None)
    if problem:
        os.close(fd)
        raise UnsafeDirectory(f"{directory / name}: is {problem}; a lock file of this user's was expected there "
                              f"(remove it)")
    os.set_blocking(fd, True)
    return fd
