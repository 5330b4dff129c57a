"""Whether a controller process of this host is still there, from the kernel (issue 21: hot standby).

Each controller of a hot-standby pair holds an exclusive ``flock(2)`` on a file named after its node, in a
directory of the run's ROS domain and namespace, for as long as its process lives. The kernel drops a
process's locks the moment it ends, by SIGKILL too, so the other controller's non-blocking attempt to take
that lock succeeds at once: the process is gone (:meth:`ProcessLiveness.state`). A stopped (SIGSTOP, or a
tracer's stop) process keeps its lock, and its ``/proc/PID/stat`` says ``T``: stopped, it answers nothing until
continued. A merely slow process keeps its lock and runs: for it only the missing commands tell (rule 2 of
:mod:`vsc_ros.core.redundancy`). A peer on another host has no file here: "unknown", and only the commands
tell about it too.

The lock alone is late, though: the kernel drops it only when the process's last thread has torn down its
address space, 7.6-16.8 ms after a SIGKILL for an idle controller process here, about 20 ms in a running graph
(a Python process with rclpy, numpy and Pinocchio maps some 150 MB; docs/measurements/README.md). The
thread-group leader is
marked exiting (``PF_EXITING`` in ``/proc/PID/stat``) or a zombie within 0.4-5.7 ms of the signal
(``docs/measurements/process_liveness.py``), but only once it runs: a killed process that waits for a CPU
(a loaded 2-core machine) is neither for as long. Earlier still, ``kill(2)`` itself queues SIGKILL on
every thread of the group before it returns (``complete_signal`` in kernel/signal.c, for any fatal signal):
the leader's pending-signal word (field 31 of ``/proc/PID/stat``) has it 0.13-0.15 ms after the signal, while a
starved victim (SCHED_IDLE beside a busy loop on its CPU) stayed unmarked for 2.9-3.8 ms
(``docs/measurements/process_liveness.py``). So
the holder writes its PID and start time into its file, and a held lock whose holder is exiting or has SIGKILL
pending counts as gone too. The start time guards against a reused PID (and a holder in another PID namespace:
then only the lock tells); the holder's ``/proc/PID/stat`` is kept open, so a probe is one ``pread`` (about
6 us) and a holder reaped meanwhile reads as ESRCH.

Why not DDS liveliness: a lease (``AUTOMATIC`` or ``MANUAL_BY_TOPIC``) expires for a slow process as for a
dead one, so it says no more than the missing commands, and a lease of a few periods costs an assertion a
period; the kernel knows which of the two it is, for free.

The directory is this user's own (:mod:`vsc_ros.runtime.private_directory`: every component below the temporary
directory created 0700, owned by this user, writable by nobody else, never a symlink) and the lock files are
opened without following a symlink: anything another user could have planted is refused (:class:`UnsafeDirectory`)
rather than followed. :func:`check_locks` tries the pair's locks before a run starts its nodes.

Lock files are never removed: a restarted controller locks the same inode again, and a peer's cached
descriptor keeps pointing at it (checked against the path's inode before a process is called gone).
"""
from __future__ import annotations

import fcntl
import os
import tempfile
import time
from pathlib import Path

from vsc_ros.core.redundancy import ALIVE, GONE, STOPPED   # what ProcessLiveness.state says of a peer
from vsc_ros.runtime.private_directory import UnsafeDirectory, open_private_directory, open_private_file

#: how long a starting controller tries to take its own lock (a peer's probe holds it for microseconds)
OWN_LOCK_TIMEOUT_S = 0.5
#: the kernel's task flag of a process in do_exit (include/linux/sched.h)
PF_EXITING = 0x4
#: SIGKILL's bit in a pending-signal word (signal n is bit n - 1)
SIGKILL_PENDING = 1 << 8


def _parse_stat(data: bytes) -> tuple[str, int, int, int]:
    """(state, flags, start time in clock ticks, pending signals) from the text of a ``/proc/PID/stat``."""
    # the command name (field 2) may hold spaces and parentheses: the fields after it follow the last ')'
    fields = data[data.rindex(b")") + 2:].split()
    return fields[0].decode(), int(fields[6]), int(fields[19]), int(fields[28])


def _proc_stat(pid: int) -> tuple[str, int, int, int] | None:
    """:func:`_parse_stat` of process ``pid``; None if there is none."""
    try:
        fd = os.open(f"/proc/{pid}/stat", os.O_RDONLY)
    except OSError:
        return None
    try:
        return _parse_stat(os.read(fd, 1024))
    except OSError:
        return None
    finally:
        os.close(fd)


def _dying(stat: tuple[str, int, int, int]) -> bool:
    """A process that has begun to end: a zombie, in do_exit, or with SIGKILL queued (not yet run to it)."""
    state, flags, _, pending = stat
    return state in ("Z", "X") or bool(flags & PF_EXITING) or bool(pending & SIGKILL_PENDING)


class LockHeld(RuntimeError):
    """A controller's lock is held by another live process (a controller of that name runs already)."""


def _split(directory: Path) -> tuple[Path, tuple[str, ...]]:
    """(shared root, private parts) of a liveness directory: below the temporary directory everything is private
    (created 0700, checked as this user's own); elsewhere the last component only."""
    directory = Path(os.path.abspath(directory))
    base = Path(os.path.abspath(tempfile.gettempdir()))
    try:
        return base, directory.relative_to(base).parts
    except ValueError:
        return directory.parent, (directory.name,)


def open_directory(directory: Path) -> int:
    """A descriptor of the liveness ``directory``, created and checked (:func:`open_private_directory`)."""
    return open_private_directory(*_split(directory))


def _holder_text(fd: int) -> str:
    """``process PID (its command line)`` from a held lock file's word, or ``another process``."""
    try:
        pid = int(os.pread(fd, 64, 0).split()[0])
    except (ValueError, IndexError, OSError):
        return "another process"
    try:
        command = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
    except OSError:
        command = ""
    command = " ".join(command.split())[:120]   # one line
    return f"process {pid}" + (f" ({command})" if command else "")


def check_locks(directory: Path, names) -> None:
    """Before a run starts its pair: :class:`UnsafeDirectory` if the directory or a lock file is not safely this
    user's, :class:`LockHeld` naming the lock and its holder's PID if a live process holds one of ``names``'s
    locks already (the controllers would refuse to start, later and less clearly)."""
    dir_fd = open_directory(directory)
    try:
        for name in names:
            fd = open_private_file(dir_fd, f"{name}.lock", directory)
            try:
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    raise LockHeld(f"{directory / (name + '.lock')} is locked by {_holder_text(fd)}: a controller "
                                   f"named {name!r} runs in this ROS domain and namespace already") from None
                fcntl.flock(fd, fcntl.LOCK_UN)
            finally:
                os.close(fd)
    finally:
        os.close(dir_fd)


def liveness_directory(domain_id: int, namespace: str) -> Path:
    """The lock files' directory of one ROS domain and namespace on this host (per user)."""
    parts = [part for part in namespace.split("/") if part]
    return Path(tempfile.gettempdir(), f"vsc_ros-{os.getuid()}", "liveness", f"domain{domain_id}", *parts)


class ProcessLiveness:
    """This process's own lock (taken at construction, held until the process ends) and probes of others'."""

    def __init__(self, directory: Path, own_name: str):
        self.directory = Path(directory)
        self.own_name = own_name
        self._dir = open_directory(self.directory)   # UnsafeDirectory: planted by another user, refused
        try:
            self._own = open_private_file(self._dir, self._name(own_name), self.directory)
        except BaseException:
            os.close(self._dir)
            raise
        deadline = time.monotonic() + OWN_LOCK_TIMEOUT_S
        while True:
            try:
                fcntl.flock(self._own, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() > deadline:
                    holder = _holder_text(self._own)
                    os.close(self._own)
                    os.close(self._dir)
                    raise LockHeld(f"{self._path(own_name)} is locked by another live process ({holder}): two "
                                   f"controllers named {own_name!r} in one domain and namespace") from None
                time.sleep(0.005)
        own = _proc_stat(os.getpid())
        os.ftruncate(self._own, 0)
        os.pwrite(self._own, f"{os.getpid()} {own[2] if own else -1}\n".encode(), 0)
        self._peers: dict[str, int] = {}
        self._holders: dict[str, tuple[int, int, int]] = {}   # name -> (pid, start time, its /proc stat fd)

    def _path(self, name: str) -> Path:
        return self.directory / self._name(name)

    @staticmethod
    def _name(name: str) -> str:
        return f"{name}.lock"

    def is_gone(self, name: str) -> bool | None:
        """True: ``name``'s process ran on this host and has ended; False: it holds its lock (alive, perhaps
        stopped); None: no lock file of that name here (another host, or never started)."""
        state = self.state(name)
        return None if state is None else state == GONE

    def state(self, name: str) -> str | None:
        """``name``'s process: :data:`GONE` (ran on this host and has ended, or has begun to), :data:`STOPPED`
        (holds its lock but is stopped: SIGSTOP, or a tracer's stop; it answers nothing until continued),
        :data:`ALIVE`, or None (no lock file of that name here: another host, or never started)."""
        if name == self.own_name:
            return ALIVE
        fd = self._peers.get(name)
        if fd is None:
            try:
                fd = open_private_file(self._dir, self._name(name), self.directory, create=False)
            except (FileNotFoundError, UnsafeDirectory):
                return None   # no lock file, or one not safely ours (a symlink...): unknown, as for another host
            self._peers[name] = fd
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return self._holder_state(name, fd)
        fcntl.flock(fd, fcntl.LOCK_UN)   # at once: a restarting peer must get it
        self._forget_holder(name)   # whoever locks it next writes its own PID
        try:
            same_file = os.stat(self._name(name), dir_fd=self._dir, follow_symlinks=False).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same_file = False
        if not same_file:   # the file was replaced: probe the new one next time
            os.close(self._peers.pop(name))
            return None
        return GONE

    def _holder_state(self, name: str, fd: int) -> str:
        """The lock is held: :data:`GONE` if its holder has begun to end (:func:`_dying`: SIGKILL queued,
        exiting, a zombie), :data:`STOPPED` if it is stopped, else :data:`ALIVE`; read through its
        ``/proc/PID/stat`` kept open (a holder reaped since: the file is read again)."""
        for attempt in (0, 1):
            holder = self._holders.get(name)
            if holder is None or attempt:   # the file's word, read again once: a restarted holder rewrote it
                self._forget_holder(name)
                try:
                    pid, start = (int(field) for field in os.pread(fd, 64, 0).split())
                except ValueError:
                    return ALIVE   # being written, or not ours: the held lock says alive
                try:
                    stat_fd = os.open(f"/proc/{pid}/stat", os.O_RDONLY)
                except OSError:
                    continue   # no such process here (reaped, or another PID namespace): read the file again
                holder = self._holders[name] = (pid, start, stat_fd)
            try:
                stat = _parse_stat(os.pread(holder[2], 1024, 0))
            except OSError:   # ESRCH: reaped while the lock is held, so by another process now: read again
                continue
            if stat[2] == holder[1]:
                return GONE if _dying(stat) else STOPPED if stat[0] in ("T", "t") else ALIVE
        return ALIVE   # no such process here with that start time (another PID namespace): alive, as locked

    def _forget_holder(self, name: str) -> None:
        holder = self._holders.pop(name, None)
        if holder is not None:
            os.close(holder[2])

    def close(self) -> None:
        """Give up the own lock and the peers' descriptors (the process's end does the same)."""
        for fd in self._peers.values():
            os.close(fd)
        self._peers.clear()
        for name in list(self._holders):
            self._forget_holder(name)
        if self._own is not None:
            os.close(self._own)
            self._own = None
            os.close(self._dir)
