"""Node ``player``: republish a rosbag2 bag's topics with their original timing (``ros2 run eye_bringup player``).

Messages go out as the recorded CDR bytes (no deserialisation), each at
``start + (t_bag − t_first) / rate`` on the wall clock, from a playback thread;
with ``loop`` the bag starts over. With ``publish_clock`` the node also publishes
``/clock`` (rosgraph_msgs/Clock) at ``clock_rate_hz`` and just before every
message, running at ``rate`` times real time from the bag's first timestamp, so
nodes with ``use_sim_time`` follow the recording's time. Each topic is
published with the reliability and durability offered when it was recorded.

Parameters (all fixed once the node runs):
  ``bag`` (string, required): bag directory.
  ``rate`` (double): playback speed factor (2.0 plays twice as fast).
  ``loop`` (bool): start over at the end.
  ``topics`` (string[]): only these topics (absolute names as recorded); empty: all but the command
  topics (``eye/motor_trajectory``, ``eye/motor_commands``, ``eye/target*``, in any namespace), which
  are played only when named here, so that a bag replayed beside a live robot cannot move it.
  ``publish_clock`` (bool), ``clock_rate_hz`` (double): simulated time.
  ``wait_for_subscribers_s`` (double): before starting, wait up to this long
  until every played topic has a subscriber (0: start at once), then
  :data:`DDS_MATCH_SETTLE_S` more.
  ``exit_when_done`` (bool): stop the node when playback ends (not with ``loop``).
"""

from __future__ import annotations

import threading
import time

import rclpy
from builtin_interfaces.msg import Time
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock

from eye_bringup.bag import BagError, BagReader, is_command_topic
from eye_bringup.topic_monitor import message_type
from eye_bringup.ros_interop import DDS_MATCH_SETTLE_S, from_bag_qos
from eye_description.node_main import spin_node
from eye_description.parameters import declare, declare_string_array


class Player(Node):
    def __init__(self, **kwargs):
        super().__init__("player", **kwargs)
        fixed = {"read_only": True}
        path = declare(self, "bag", "", "bag directory to play", **fixed)
        self._rate = declare(self, "rate", 1.0, "playback speed factor", (0.01, 100.0), **fixed)
        self._loop = declare(self, "loop", False, "start over at the end", **fixed)
        chosen = set(declare_string_array(self, "topics", "topics to play; empty: all", **fixed))
        publish_clock = declare(self, "publish_clock", False, "publish /clock from the bag's time", **fixed)
        self._clock_period = 1.0 / declare(self, "clock_rate_hz", 100.0, "/clock publishing rate, Hz", (1.0, 1000.0),
                                           **fixed)
        self._wait_s = declare(self, "wait_for_subscribers_s", 0.0,
                               "wait up to this long for a subscriber on every topic, s", (0.0, 600.0), **fixed)
        self.exit_when_done = declare(self, "exit_when_done", True, "stop the node when playback ends",
                                      **fixed) and not self._loop

        if not path:
            raise ValueError("parameter bag is required (the bag directory to play)")
        self._reader = BagReader(path)
        infos = self._reader.topics
        if unknown := chosen - set(infos):
            raise ValueError(f"topics not in the bag {path}: {sorted(unknown)} (it has {sorted(infos)})")
        held_back = sorted(t for t in infos if is_command_topic(t) and t not in chosen)
        self._topics = sorted(chosen or (set(infos) - set(held_back)))
        if held_back and not chosen:
            self.get_logger().warning(f"not playing the command topics {held_back}: name them in the topics "
                                      f"parameter to replay them (they move a live robot)")
        self._topic_publishers = {}
        for topic in self._topics:
            info = infos[topic]
            qos = from_bag_qos(info.qos[0], min_depth=100) if info.qos else QoSProfile(depth=100)
            self._topic_publishers[topic] = self.create_publisher(message_type(info.msgtype), topic, qos)
        self._clock_publisher = self.create_publisher(Clock, "/clock", 10) if publish_clock else None
        self.published = 0
        self._first_ns = 0
        self.done = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._play, name="bag-player", daemon=True)
        self._thread.start()
        self.get_logger().info(f"playing {path}: {len(self._topics)} topics at rate {self._rate}"
                               f"{', loop' if self._loop else ''}{', /clock' if self._clock_publisher else ''}")

    def _wait_for_subscribers(self) -> None:
        deadline = time.monotonic() + self._wait_s
        while not self._stop.is_set() and time.monotonic() < deadline:
            if all(p.get_subscription_count() > 0 for p in self._topic_publishers.values()):
                self._stop.wait(DDS_MATCH_SETTLE_S)
                return
            self._stop.wait(0.05)
        missing = [t for t, p in self._topic_publishers.items() if p.get_subscription_count() == 0]
        if missing and not self._stop.is_set():
            self.get_logger().warning(f"starting without subscribers on {missing}")

    def _publish_clock(self, bag_ns: int) -> None:
        self._clock_publisher.publish(Clock(clock=Time(sec=bag_ns // 1_000_000_000, nanosec=bag_ns % 1_000_000_000)))

    def _sleep_until(self, wall: float, bag_at, target_ns: int) -> bool:
        """Sleep until monotonic time ``wall``, ticking /clock up to ``target_ns`` at most; False if stopped."""
        while (remaining := wall - time.monotonic()) > 0:
            if self._clock_publisher is not None:
                self._publish_clock(min(max(bag_at(time.monotonic()), self._first_ns), target_ns))
            if self._stop.wait(min(remaining, self._clock_period)):
                return False
        return not self._stop.is_set()

    def _play(self) -> None:
        try:
            if self._wait_s > 0:
                self._wait_for_subscribers()
            while not self._stop.is_set():
                first = None
                for message in self._reader.messages(self._topics):
                    if first is None:
                        # with /clock, lead in by one clock period so that sim-time nodes have the
                        # bag's time before its first message
                        lead_in = self._clock_period if self._clock_publisher is not None else 0.0
                        first, start = message.timestamp_ns, time.monotonic() + lead_in
                        self._first_ns = first

                        def bag_at(now, first=first, start=start):
                            return first + int((now - start) * self._rate * 1e9)
                    if not self._sleep_until(start + (message.timestamp_ns - first) / self._rate / 1e9, bag_at,
                                             message.timestamp_ns):
                        return
                    if self._clock_publisher is not None:
                        self._publish_clock(message.timestamp_ns)
                    self._topic_publishers[message.topic].publish(message.raw)
                    self.published += 1
                if not self._loop or first is None:
                    break
            rclpy.logging.get_logger(f"eye_bringup.{self.get_name()}").info(f"playback finished: {self.published} messages published")
        except Exception as exc:  # a broken bag must end playback with a reason, not a silent thread
            rclpy.logging.get_logger(f"eye_bringup.{self.get_name()}").error(f"playback stopped: {exc}")
        finally:
            self.done.set()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()
        self._reader.close()


def main(args=None) -> int:
    """Play until the bag ends (``exit_when_done``), Ctrl-C (SIGINT), SIGTERM or an external shutdown."""
    return spin_node(Player, name="player", args=args,
                     fatal_errors=(ValueError, ImportError, AttributeError, BagError), close=Player.stop,
                     finished=lambda node: node.exit_when_done and node.done.is_set(), poll_period_s=0.1)


if __name__ == "__main__":
    raise SystemExit(main())
