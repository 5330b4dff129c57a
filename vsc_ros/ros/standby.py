"""A controller's side of a hot-standby pair (``redundancy`` primary | standby, realtime only).

The rules are :class:`vsc_ros.core.redundancy.ControllerRole`'s; this is their ROS side in a controller node
(:mod:`vsc_ros.ros.nodes.controller_node`). The node also listens to the command topic, runs the law on every
state either way, and publishes (commands and signals, the latter on the primary's ``<primary>/signals``) only
while its role is active; its commands carry ``<node>#<term>`` in ``header.frame_id``; it holds a lock while its
process lives (:mod:`vsc_ros.runtime.liveness`), by which the other controller of the pair sees a SIGKILL at once.
Role changes are logged, written on stdout (:func:`vsc_ros.ros.protocol.write_role`) and in the shutdown report.
In a pair the stale-state watchdog publishes nothing (the plant's ``on_command_timeout`` is the safe stop; two
controllers sending stale efforts would fight).
"""
from __future__ import annotations

from sensor_msgs.msg import JointState

from vsc_ros.core.redundancy import ControllerRole, parse_tag
from vsc_ros.ros import interface as topics
from vsc_ros.ros import protocol
from vsc_ros.ros.messages import stamp_and_frame_id
from vsc_ros.runtime.liveness import ProcessLiveness, liveness_directory

#: a hot-standby pair's controller (realtime) keeps this many states queued and feeds those behind the newest to
#: its law before answering the newest (:meth:`StandbyRole.backlog`): at most 7 extra law steps, about 1 ms
CATCH_UP_DEPTH = 8


class StandbyRole:
    """The role of ``node`` (a controller node) in its pair, its liveness lock and what it counts."""

    def __init__(self, node, own: dict, period: float):
        name = node.get_name()
        redundancy = own["redundancy"]
        if own["mode"] != "realtime":
            raise SystemExit(f"{name}: redundancy {redundancy!r} needs mode realtime (in lockstep "
                             "the plant waits for each command, so a missing one never shows)")
        if own["command_interface"] == "array":
            raise SystemExit(f"{name}: redundancy {redundancy!r} needs stamped commands "
                             "(command_interface stamped or both): the pair tells states apart by stamp")
        self.node = node
        self.liveness = None
        # held while this process lives: the pair's other controller sees at once when it has ended (rule 2a)
        directory = liveness_directory(node.context.get_domain_id(), node.get_namespace())
        try:
            self.liveness = ProcessLiveness(directory, name)
        except RuntimeError as error:   # a second live controller of this name, or a directory planted by another user
            raise SystemExit(f"{name}: {error}") from None
        except OSError as error:
            node.get_logger().warning(f"no process liveness lock in {directory} ({error}): the other "
                                      "controller of the pair sees this one's death by its missing commands only")
        self.role = ControllerRole(name, redundancy, own["takeover_periods"], int(round(period * 1e9)),
                                   peer_state=None if self.liveness is None else self.liveness.state)
        self.told = 0             # role changes told so far
        self.passive_states = 0   # states answered by the law but not published
        self.caught_up_states = 0   # older states fed to the law behind a newer one (backlog)

    def listen(self) -> None:
        """Subscribe to the command topic: the other controller's commands (and our own, heard back)."""
        # raw: only the header is read (the tag and stamp), not the whole message built at 1 kHz (every
        # command of the pair comes here, our own included). Best effort: the newest command is what the
        # role needs; woken from a stop, a reliable input hands the controller the other's missed commands in
        # order, behind the states, and it would take over from that stale view (interface.realtime_input_qos)
        self.node.create_subscription(JointState, topics.EFFORT_COMMAND, self.on_command_seen,
                                      topics.realtime_input_qos(reliable=False), raw=True)

    def on_command_seen(self, data: bytes) -> None:
        """A command on the command topic (its CDR bytes): the pair's other controller commands (or yields to us)."""
        try:
            stamp, tag = stamp_and_frame_id(data)
        except ValueError as error:
            self.node.rejects.reject(topics.EFFORT_COMMAND, str(error))
            return
        parsed = parse_tag(tag)
        if parsed is None:
            return   # an untagged command: no controller of a pair sent it
        self.role.on_command(stamp, *parsed)
        self.tell()

    def on_state(self, stamp: int, arrived_ns: int) -> bool:
        """A state to answer: whether this controller publishes its answer (its role is active)."""
        # while it has heard no command: is another controller there (discovered, not yet matched)?
        others = self.role.listening and self.node.count_publishers(topics.EFFORT_COMMAND) > 1
        publish = self.role.on_state(stamp, others, arrived_ns)
        self.tell()
        return publish

    def tell(self) -> None:
        """Tell a role change, if there was one: the command tag, a log line, the starter's stdout line."""
        if len(self.role.events) <= self.told:
            return
        event = self.role.events[-1]
        self.told = len(self.role.events)
        protocol.write_role("active" if self.role.active else "passive", self.role.term)
        text = (f"{'active' if self.role.active else 'passive'} (term {self.role.term}) at the state "
                f"{event['stamp_ns'] / 1e9:.3f} s: {event['why']}")
        self.node.loop_log.info(text)

    def backlog(self, data: bytes, subscription, depth: int) -> list[bytes]:
        """``data`` (the state delivered) and the states queued behind it on ``subscription``, up to ``depth`` in
        all, in order: all but the last go through the law unanswered, the last is answered.

        Why: the states queued behind this one (it was busy or descheduled: the other's death costs a CPU for its
        teardown) go through the law first, unanswered, so that its memory spans one period at the newest. The
        law's backward difference over a gap of several periods puts a step into a takeover (TVSC: beta / boundary
        layer = 900 1/s on the velocity's error; docs/measurements/README.md, "Incidents behind the code").
        """
        backlog = [data]
        while len(backlog) < depth:
            taken = subscription.handle.take_message(JointState, True)
            if taken is None:
                break
            backlog.append(taken[0])
        return backlog

    def diagnostics(self) -> dict:
        return {"active": self.role.active, "term": self.role.term, "passive_states": self.passive_states,
                "caught_up_states": self.caught_up_states}

    def report(self) -> dict:
        return {"redundancy": self.role.redundancy, "active": self.role.active, "term": self.role.term,
                "passive_states": self.passive_states, "caught_up_states": self.caught_up_states,
                "role_changes": self.role.events}

    def close(self) -> None:
        """This node commands no more: its peer may take over at once (rule 2a)."""
        if self.liveness is not None:
            self.liveness.close()
