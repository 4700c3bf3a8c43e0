"""The plant node's moving head and IMUs: ``head/torque`` in; ``head/orientation``, ``eye/imu``, ``head/imu`` out.

A thin ROS shell over :class:`eye_plant_sim.moving_head.MovingHead`, attached to
:meth:`eye_plant_sim.plant_sim_node.PlantSimNode.add_state_listener` like the camera:

- ``head/torque`` (geometry_msgs/WrenchStamped, frame ``head``): the applied head torque, N·m, in
  force from its stamp (a stamp of zero: now) until the next. Bad samples (non-finite, a frame other
  than ``head``, a stamp before the previous one) are logged, counted and dropped; a torque above the
  limit is clamped, counted and applied. In lockstep with ``head_torque_gate`` the stream is also a
  gate of the plant: a torque stamped ``t`` releases the tick from ``t``, so the source must send one
  per tick, and every tick is integrated with the torque meant for it whenever it arrives.
- ``head/orientation`` (geometry_msgs/QuaternionStamped, frame ``world``): the head in the world, each tick.
- ``eye/imu``, ``head/imu`` (sensor_msgs/Imu, frames ``eye_imu``, ``head_imu``): each sample, stamped with
  its time; no orientation (``orientation_covariance[0] = −1``, the message's convention), angular
  velocity and linear acceleration with the diagonal covariances of one sample's white noise.
"""

from __future__ import annotations

from collections.abc import Callable

from geometry_msgs.msg import QuaternionStamped, WrenchStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from sensor_msgs.msg import Imu

from eye_description.frames import HEAD_FRAME
from eye_description.head import EYE_IMU_FRAME, HEAD_IMU_FRAME, WORLD_FRAME

from . import so3
from .imu import SimulatedImu
from .moving_head import ImuReading, MovingHead
from .simulation import PlantSimulation

HEAD_TORQUE_TOPIC = "head/torque"
#: IMU samples are kept by the subscribers' queues for a whole lockstep burst (reliable, in order).
IMU_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


def imu_message(reading: ImuReading, frame_id: str, imu: SimulatedImu) -> Imu:
    """The sensor_msgs/Imu of one sample (module doc)."""
    message = Imu()
    message.header.frame_id = frame_id
    message.header.stamp = Time(nanoseconds=int(round(reading.stamp_s * 1e9))).to_msg()
    message.orientation_covariance[0] = -1.0
    (message.angular_velocity.x, message.angular_velocity.y,
     message.angular_velocity.z) = reading.angular_velocity.tolist()
    (message.linear_acceleration.x, message.linear_acceleration.y,
     message.linear_acceleration.z) = reading.linear_acceleration.tolist()
    gyro, accel = imu.gyro_sigma_rad_s ** 2, imu.accel_sigma_m_s2 ** 2
    for index in (0, 4, 8):
        message.angular_velocity_covariance[index] = gyro
        message.linear_acceleration_covariance[index] = accel
    return message


class MovingHeadPublisher:
    """The head's input and outputs for a plant whose simulation runs :class:`MovingHead` (module doc).

    ``now_ns`` gives the node's time (for a torque stamped zero); ``release`` (lockstep with the gate on)
    is called with the stamp of each torque taken, ns.
    """

    def __init__(self, node: Node, moving: MovingHead, now_ns: Callable[[], int],
                 release: Callable[[int], None] | None = None):
        self._node = node
        self.moving = moving
        self._now_ns = now_ns
        self._release = release
        self._head_pub = node.create_publisher(QuaternionStamped, "head/orientation", 10) if moving.free else None
        self._eye_imu_pub = self._head_imu_pub = None
        if moving.eye_imu is not None:
            self._eye_imu_pub = node.create_publisher(Imu, "eye/imu", IMU_QOS)
            self._head_imu_pub = node.create_publisher(Imu, "head/imu", IMU_QOS)
        if moving.free:
            node.create_subscription(WrenchStamped, HEAD_TORQUE_TOPIC, self._on_torque, 100)

    def _on_torque(self, message: WrenchStamped) -> None:
        stamp = message.header.stamp
        stamp_ns = (Time.from_msg(stamp).nanoseconds if (stamp.sec or stamp.nanosec)
                    else self._now_ns())
        torque = message.wrench.torque
        problem = self.moving.apply_head_torque((torque.x, torque.y, torque.z), stamp_ns * 1e-9,
                                                message.header.frame_id or HEAD_FRAME)
        if problem is not None:
            self._node.get_logger().warn(f"dropped {HEAD_TORQUE_TOPIC} sample ({problem}); "
                                         f"{self.moving.counters.dropped_total} dropped so far",
                                         throttle_duration_sec=1.0)
        elif self._release is not None:
            self._release(stamp_ns)

    def __call__(self, now: Time, simulation: PlantSimulation) -> None:
        stamp = now.to_msg()
        if self._head_pub is not None:
            message = QuaternionStamped()
            message.header.stamp, message.header.frame_id = stamp, WORLD_FRAME
            q = message.quaternion
            q.x, q.y, q.z, q.w = so3.quaternion_xyzw(self.moving.state.head_world).tolist()
            self._head_pub.publish(message)
        if self._eye_imu_pub is not None:
            eye, head = self.moving.take_imu_readings()
            for reading in eye:
                self._eye_imu_pub.publish(imu_message(reading, EYE_IMU_FRAME, self.moving.eye_imu))
            for reading in head:
                self._head_imu_pub.publish(imu_message(reading, HEAD_IMU_FRAME, self.moving.head_imu))

    def diagnostic_values(self) -> dict[str, str]:
        counters = self.moving.counters
        values = {"head": "free" if self.moving.free else "fixed",
                  "imus": "on" if self.moving.eye_imu is not None else "off"}
        if self.moving.free:
            values.update({"head_torques_accepted": counters.accepted, "head_torques_clamped": counters.clamped,
                           **{f"head_torques_dropped_{k}": v for k, v in counters.dropped.items()}})
        return {k: str(v) for k, v in values.items()}
