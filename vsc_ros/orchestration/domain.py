"""The ROS_DOMAIN_ID of a run: the one asked for, or a free one, reserved while the run lasts.

Two graphs on one DDS domain exchange each other's messages (two plants, two controllers answering
the same stamps): results that look plausible and are wrong. So every ``vsc-ros run`` (and ``bench
ros``) reserves its domain for its lifetime:

* the reservation is a Linux abstract-namespace socket ``@vsc_ros.orchestration.domain.<id>``: a second
  ``bind`` fails while the holder lives, the kernel releases it when the holder dies (even by SIGKILL),
  and it leaves no file anywhere; the holder's pid is read back with ``SO_PEERCRED``;
* a domain other ROS processes use is recognised by its participants' ports: Fast DDS (and Cyclone
  DDS) bind participant i of domain d to the unicast discovery port 7400 + 250 d + 10 + 2 i, so a port
  already bound there is a participant (RTPS 2.x default port mapping);
* ``--domain-id`` (or an exported ``ROS_DOMAIN_ID``, which a run respects) must be 0-232: with the
  default port mapping a larger domain's ports pass 65535.

A free domain (none asked for) is one that no run holds and no participant uses, picked at random
from 1-101: 0 is every ROS install's default, and above 101 the ports fall into Linux's ephemeral
range (32768-60999), where any program's outgoing sockets may take them.
"""
from __future__ import annotations

import errno
import os
import random
import socket
import struct
from contextlib import contextmanager

MAX_DOMAIN_ID = 232
AUTO_DOMAINS = range(1, 102)
#: participants per domain whose discovery ports are probed (a run has five)
PROBED_PARTICIPANTS = 20

_held: dict[int, list] = {}   # domain -> [socket, count]: reservations of this process (re-entrant)


class DomainError(ValueError):
    """A domain that cannot be used; the message says which and why."""


def check_domain_id(domain, source: str = "--domain-id") -> int:
    """``domain`` as an int in 0-232, else DomainError naming ``source`` and the reason."""
    try:
        value = int(str(domain).strip())
    except ValueError:
        raise DomainError(f"{source} must be an integer 0-{MAX_DOMAIN_ID}, got {domain!r}") from None
    if not 0 <= value <= MAX_DOMAIN_ID:
        raise DomainError(f"{source} must be 0-{MAX_DOMAIN_ID}, got {value}: DDS derives its UDP ports from "
                          f"the domain (7400 + 250 x domain + offsets), and above {MAX_DOMAIN_ID} they pass 65535")
    return value


def discovery_port(domain: int, participant: int) -> int:
    """Unicast discovery (metatraffic) port of ``participant`` on ``domain`` (RTPS default mapping)."""
    return 7400 + 250 * domain + 10 + 2 * participant


def participants(domain: int) -> int:
    """How many of the first participant slots of ``domain`` are taken on this host (ports bound)."""
    taken = 0
    for participant in range(PROBED_PARTICIPANTS):
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            probe.bind(("0.0.0.0", discovery_port(domain, participant)))
        except OSError as error:
            if error.errno == errno.EADDRINUSE:
                taken += 1
        finally:
            probe.close()
    return taken


def _name(domain: int) -> bytes:
    return f"\0vsc_ros.ros_domain.{domain}".encode()


def holder(domain: int) -> int | None:
    """pid of the process (of any user on this host) that reserved ``domain``, or ``None``."""
    client = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        client.connect(_name(domain))
        pid, _, _ = struct.unpack("3i", client.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED,
                                                          struct.calcsize("3i")))
        return pid
    except OSError:
        return None
    finally:
        client.close()


def _try_reserve(domain: int) -> bool:
    if domain in _held:
        _held[domain][1] += 1
        return True
    lock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)  # not inherited by child processes
    try:
        lock.bind(_name(domain))
        lock.listen(8)  # so that holder() can connect and read our pid
    except OSError as error:
        lock.close()
        if error.errno == errno.EADDRINUSE:
            return False
        raise
    _held[domain] = [lock, 1]
    return True


def _release(domain: int) -> None:
    entry = _held[domain]
    entry[1] -= 1
    if entry[1] == 0:
        entry[0].close()
        del _held[domain]


def _free_domain() -> int:
    """Reserve and return a domain that no run holds and no participant uses."""
    candidates = [d for d in AUTO_DOMAINS if d not in _held]
    random.shuffle(candidates)
    for domain in candidates:
        if participants(domain) or not _try_reserve(domain):
            continue
        if participants(domain):  # a graph started between the probe and the reservation
            _release(domain)
            continue
        return domain
    raise DomainError(f"no free ROS domain among {AUTO_DOMAINS.start}-{AUTO_DOMAINS.stop - 1}: every one is "
                      f"reserved or has participants; give one with --domain-id")


@contextmanager
def reserved_domain(requested: int | None = None, environ=os.environ, warn=None):
    """Reserve a ROS domain for the ``with`` block and yield its id.

    ``requested`` (``--domain-id``) wins over an exported ``ROS_DOMAIN_ID``; either must be 0-232 and
    not reserved by another run (DomainError naming the holder). When neither is given, a free domain is
    picked. ``warn(text)`` is told when a requested domain already has other participants.
    """
    if requested is not None:
        domain, source = check_domain_id(requested), "--domain-id"
    elif environ.get("ROS_DOMAIN_ID", "").strip():
        domain, source = check_domain_id(environ["ROS_DOMAIN_ID"], "ROS_DOMAIN_ID (exported)"), "ROS_DOMAIN_ID"
    else:
        domain, source = None, None
    if domain is not None:
        if not _try_reserve(domain):
            pid = holder(domain)
            raise DomainError(f"ROS domain {domain} ({source}) is in use by another vsc-ros run"
                              f"{f' (pid {pid})' if pid else ''}: two runs on one domain exchange each "
                              f"other's messages; choose another, or give none to get a free one")
        others = participants(domain) if _held[domain][1] == 1 else 0  # re-entered: our own graph
        if others and warn is not None:
            warn(f"ROS domain {domain} ({source}) already has {others} other participant(s); the plant stops "
                 f"the run if any of them publishes on the run's topics")
    else:
        domain = _free_domain()
    try:
        yield domain
    finally:
        _release(domain)
