"""The plant's cable load on a fake bus: :func:`subscribe_cable_tensions`, and a node for a bus in a
process of its own (``eye-bus fake --pty --cable-tensions``).

A thin ROS shell: it subscribes ``eye/cable_tensions`` (sensor_msgs/JointState, effort = tension N
per cable, from plant_sim) and sets the fake motors' load torque to tension x spindle radius
(:func:`eye_dynamixel_driver.fake_bus.load_torque_from_tensions`). The driver node subscribes its
in-process fake bus the same way; :class:`CableLoadThread` spins the node in a background thread,
and the bus loop reads the latest load.
Bad samples are logged (throttled), counted and dropped; the last good load stays.
rclpy's signal handlers are left off: ``eye-bus`` handles SIGINT and SIGTERM itself.
"""

from __future__ import annotations

import threading
from typing import Callable, Sequence

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState

from .fake_bus import FakeBus, load_torque_from_tensions


def subscribe_cable_tensions(node: Node, bus: FakeBus, joint_names: Sequence[str], spindle_radius_m: float,
                             on_bad: Callable[[str], None]):
    """Subscribe ``node`` to ``eye/cable_tensions`` and load ``bus``'s motors (``joint_names`` order) with each
    sample's tension x ``spindle_radius_m``; a bad sample goes to ``on_bad(problem)`` and the last load stays."""
    joint_names = tuple(joint_names)

    def on_tensions(msg: JointState) -> None:
        try:
            bus.set_load_torque(load_torque_from_tensions(msg.name, msg.effort, joint_names, spindle_radius_m))
        except ValueError as error:
            on_bad(str(error))

    return node.create_subscription(JointState, "eye/cable_tensions", on_tensions, 10)


class CableLoad(Node):
    """Feeds ``eye/cable_tensions`` into ``bus`` (motors in ``joint_names`` order)."""

    def __init__(self, bus: FakeBus, joint_names, spindle_radius_m: float, context: rclpy.Context | None = None):
        super().__init__("fake_bus_cable_load", context=context)
        self.bad_messages = 0
        subscribe_cable_tensions(self, bus, joint_names, spindle_radius_m, self._bad)

    def _bad(self, problem: str) -> None:
        self.bad_messages += 1
        self.get_logger().warning(f"dropped eye/cable_tensions: {problem} ({self.bad_messages} bad messages "
                                  f"so far)", throttle_duration_sec=1.0)


class CableLoadThread:
    """:class:`CableLoad` spinning in a daemon thread of its own rclpy context; :meth:`close` ends it."""

    def __init__(self, bus: FakeBus, joint_names, spindle_radius_m: float):
        self._context = rclpy.Context()
        rclpy.init(context=self._context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = CableLoad(bus, joint_names, spindle_radius_m, context=self._context)
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self.node)
        self._thread = threading.Thread(target=self._executor.spin, name="cable_load", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self._context)
        self._thread.join(timeout=2.0)
