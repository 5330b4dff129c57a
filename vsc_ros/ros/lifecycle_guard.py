"""A lifecycle node's ``~/change_state`` service that answers ``success=false`` to a transition its state has not.

rclpy's ``LifecycleNode`` (Jazzy) triggers the requested transition id in its state machine before anything else;
an id the current state has no transition for (``activate`` while unconfigured, ``cleanup`` while active, a
second ``activate`` of a burst) raises rcl's ``RCLError`` ("Transition is not registered") out of the service
callback, and the exception ends the executor's spin: the node's process dies with a traceback, its run with it.
ros2_control's and rclcpp's lifecycle nodes answer such a request ``success=false`` and stay in their state; so
does a node wrapped here: the refusal is logged as one warning with the state and the transition asked for.
"""
from __future__ import annotations

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy


def refuse_invalid_transitions(node) -> None:
    """Wrap ``node``'s ``change_state`` service callback (see the module docstring); nothing if it has none."""
    service = getattr(node, "_service_change_state", None)
    if service is None:
        return
    original = service.callback

    def change_state(request, response):
        try:
            return original(request, response)
        except _rclpy.RCLError as error:
            state = node._state_machine.current_state[1]
            asked = request.transition.label or f"id {request.transition.id}"
            reason = " ".join(str(error).split(",")[0].split())
            node.get_logger().warning(f"change_state: transition {asked} refused in state {state!r} ({reason})")
            response.success = False
            return response

    service.callback = change_state
