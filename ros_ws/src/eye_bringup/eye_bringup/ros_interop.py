"""Helpers shared by the recorder, the player and eye-demo (shell: imports rclpy): QoS and matching.

Converts QoS profiles between rclpy and the rosbags metadata form (policy
enums by name, durations as ``(sec, nsec)``; rmw's infinite duration stays
``9223372036 s 854775807 ns``, as Jazzy's rosbag2 writes it).
"""

from __future__ import annotations

from collections.abc import Sequence

from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

#: Wall time to let pass once a subscriber is seen, before sending what it must not miss, s. DDS
#: matches the two ends separately: a reader can be in the graph (and a writer can count it) before
#: the other end has matched it, and a sample written meanwhile reaches it late (a sim-time recorder
#: then stamps it late) or, from a writer that had not matched it yet, never. ``ros2 bag play
#: --delay`` exists for the same reason.
DDS_MATCH_SETTLE_S = 0.5


def _bag_time(duration: Duration) -> QosTime:
    return QosTime(*divmod(int(duration.nanoseconds), 1_000_000_000))


def to_bag_qos(profile: QoSProfile) -> Qos:
    """The rosbags form of an rclpy QoS profile (e.g. a publisher's offered QoS)."""
    liveliness = QosLiveliness[profile.liveliness.name] if profile.liveliness.name in QosLiveliness.__members__ \
        else QosLiveliness.UNKNOWN
    return Qos(QosHistory[profile.history.name], int(profile.depth), QosReliability[profile.reliability.name],
               QosDurability[profile.durability.name], _bag_time(profile.deadline), _bag_time(profile.lifespan),
               liveliness, _bag_time(profile.liveliness_lease_duration),
               bool(profile.avoid_ros_namespace_conventions))


def from_bag_qos(qos: Qos, min_depth: int = 1) -> QoSProfile:
    """An rclpy QoS profile to publish a recorded topic with; an unknown history becomes keep-last ``min_depth``."""
    known_history = qos.history in (QosHistory.KEEP_LAST, QosHistory.KEEP_ALL)
    liveliness = LivelinessPolicy[qos.liveliness.name] if qos.liveliness.name in LivelinessPolicy.__members__ \
        else LivelinessPolicy.SYSTEM_DEFAULT

    def duration(t: QosTime) -> Duration:
        return Duration(nanoseconds=t.sec * 1_000_000_000 + t.nsec)

    return QoSProfile(
        history=HistoryPolicy[qos.history.name] if known_history else HistoryPolicy.KEEP_LAST,
        depth=max(int(qos.depth), min_depth),
        reliability=_known(ReliabilityPolicy, qos.reliability.name, ReliabilityPolicy.RELIABLE),
        durability=_known(DurabilityPolicy, qos.durability.name, DurabilityPolicy.VOLATILE),
        deadline=duration(qos.deadline), lifespan=duration(qos.lifespan), liveliness=liveliness,
        liveliness_lease_duration=duration(qos.liveliness_lease_duration),
        avoid_ros_namespace_conventions=qos.avoid_ros_namespace_conventions)


def _known(enum, name: str, fallback):
    """``enum[name]``, or ``fallback`` for a policy a publisher cannot offer (``UNKNOWN``)."""
    return fallback if name == "UNKNOWN" or name not in enum.__members__ else enum[name]


def subscription_qos(offered: Sequence[QoSProfile], depth: int) -> QoSProfile:
    """A subscription profile compatible with every offered profile, keeping ``depth`` messages.

    Reliable only if every publisher is reliable (a reliable reader does not match a
    best-effort writer); transient-local only if every publisher is (late-joining
    recorders then still get latched messages).
    """
    reliable = bool(offered) and all(p.reliability == ReliabilityPolicy.RELIABLE for p in offered)
    latched = bool(offered) and all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offered)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


