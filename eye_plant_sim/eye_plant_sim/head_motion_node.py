"""Node ``head_motion``: the head-motion source of the experiments, ``head/torque`` from a profile.

Publishes geometry_msgs/WrenchStamped on ``head/torque`` (frame ``head``, N·m) from a
:class:`~eye_plant_sim.head_motion.HeadTorqueProfile`: ``profile`` (off, sine, step), ``amplitude_deg``
(the head swing or step wanted, sized by the neck of ``head.yaml``: :func:`torque_for_amplitude`) or
``amplitude_n_m`` (when ``amplitude_deg`` is 0), ``frequency_hz``, ``start_s`` (simulated or node time),
``axis`` (x, y or z of the head).

- **Lockstep** (``lockstep: true``, with the plant's ``head_torque_gate``): the plant's tick from ``t``
  waits for a torque stamped ``t``, and ``/clock`` comes only every few ticks (the plant's
  ``clock_rate_hz``). The node sends one torque per tick (``tick_s``, the plant's tick) ahead of time,
  each stamped with its tick's start: up to ``ahead_s`` once the plant (the node ``plant_node``)
  subscribes — not merely any subscriber, such as the recorder, or the plant would miss them — then up to
  ``c + ahead_s`` for every ``/clock`` time ``c`` (``ahead_s`` must exceed the clock's period). The
  profile is a function of time, so the run is the same on any machine.
- Otherwise it publishes every ``1 / rate_hz`` of node time, stamped now.
"""

from __future__ import annotations

import math

from geometry_msgs.msg import WrenchStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from rosgraph_msgs.msg import Clock as ClockMessage

from eye_description.frames import HEAD_FRAME
from eye_description.head import load_head
from eye_description.node_main import spin_node
from eye_description.parameters import declare

from .head import HeadModel
from .head_motion import PROFILES, HeadTorqueProfile, torque_for_amplitude
from .head_publisher import HEAD_TORQUE_TOPIC

AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


class HeadMotionNode(Node):
    """Publishes the profile's head torque (module doc)."""

    def __init__(self):
        super().__init__("head_motion")
        p = lambda name, default, text, value_range=None: declare(self, name, default, text + "; fixed at start.",
                                                                  value_range, read_only=True)   # noqa: E731
        p("profile", "sine", f"The torque's profile, one of {list(PROFILES)}")
        p("amplitude_deg", 5.0, "deg of head swing (sine) or step; 0: amplitude_n_m", (0.0, 30.0))
        p("amplitude_n_m", 0.0, "N*m, when amplitude_deg is 0", (-100.0, 100.0))
        p("frequency_hz", 1.0, "Hz of the sinusoid", (0.01, 100.0))
        p("start_s", 0.0, "s: no torque before", (0.0, 1e6))
        p("axis", "z", "The head axis: x, y or z")
        p("lockstep", False, "One torque per plant tick, stamped with the tick's start (head_torque_gate)")
        p("rate_hz", 200.0, "Hz of publication without lockstep", (1.0, 2000.0))
        p("tick_s", 0.005, "s, the plant's tick (lockstep)", (1e-4, 1.0))
        p("ahead_s", 0.05, "s of torques sent ahead of /clock (lockstep)", (0.0, 1.0))
        p("plant_node", "plant_sim", "Lockstep: the node whose head/torque subscription the first torques wait for")
        value = lambda name: self.get_parameter(name).value      # noqa: E731
        kind, axis = value("profile"), value("axis")
        if axis not in AXES:
            raise ValueError(f"axis must be x, y or z, got {axis!r}")
        amplitude = value("amplitude_n_m")
        if value("amplitude_deg") > 0.0:
            head = HeadModel.from_spec(load_head().head)
            amplitude = torque_for_amplitude(head, math.radians(value("amplitude_deg")),
                                             value("frequency_hz") if kind == "sine" else 0.0, "xyz".index(axis))
        self.profile = HeadTorqueProfile(kind, amplitude, value("frequency_hz"), value("start_s"), AXES[axis])
        self.publisher = self.create_publisher(WrenchStamped, HEAD_TORQUE_TOPIC,
                                               QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        self.published = 0
        self._last_ns = -1
        self._tick_ns = int(round(1e9 * value("tick_s")))
        self._ahead_ns = int(round(1e9 * value("ahead_s")))
        if value("lockstep"):
            self.create_subscription(ClockMessage, "/clock", self._on_clock, 10)
            # On the steady clock: simulated time stands still until this first torque has come.
            self._first = self.create_timer(0.05, self._send_first, clock=Clock(clock_type=ClockType.STEADY_TIME))
        else:
            self.create_timer(1.0 / value("rate_hz"), lambda: self._send(self.get_clock().now().nanoseconds))
        self.get_logger().info(f"head torque: {kind}, {amplitude:.4f} N*m about {axis}")

    def _send_first(self) -> None:
        plant = self.get_parameter("plant_node").value
        if any(info.node_name == plant for info in self.get_subscriptions_info_by_topic(HEAD_TORQUE_TOPIC)):
            self._first.cancel()
            self._send_until(self._ahead_ns)

    def _on_clock(self, message: ClockMessage) -> None:
        self._send_until(Time.from_msg(message.clock).nanoseconds + self._ahead_ns)

    def _send_until(self, until_ns: int) -> None:
        """One torque per tick, from the tick after the last one sent up to ``until_ns``."""
        stamp = 0 if self._last_ns < 0 else self._last_ns + self._tick_ns
        while stamp <= until_ns:
            self._send(stamp)
            stamp += self._tick_ns

    def _send(self, stamp_ns: int) -> None:
        if stamp_ns <= self._last_ns:
            return
        self._last_ns = stamp_ns
        message = WrenchStamped()
        message.header.stamp = Time(nanoseconds=stamp_ns).to_msg()
        message.header.frame_id = HEAD_FRAME
        t = message.wrench.torque
        t.x, t.y, t.z = self.profile.torque_at(stamp_ns * 1e-9).tolist()
        self.publisher.publish(message)
        self.published += 1


def main(args=None) -> int:
    """Run the source until Ctrl-C (SIGINT), SIGTERM or an external shutdown (:func:`spin_node`)."""
    return spin_node(HeadMotionNode, name="head_motion", args=args)


if __name__ == "__main__":
    raise SystemExit(main())
