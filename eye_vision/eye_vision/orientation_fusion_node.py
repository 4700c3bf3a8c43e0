"""Node ``orientation_fusion``: the eye orientation from the eye gyro and vision, at the IMU's rate.

A thin ROS shell over :class:`eye_vision.fusion.OrientationFilter` (error-state Kalman filter on SO(3);
its noise model is the IMU data sheet of ``eye_description``'s ``head.yaml``):

- subscribes ``eye/imu`` (sensor_msgs/Imu, reliable): the eye gyro, each sample stamped at its time;
- subscribes ``head/imu`` (sensor_msgs/Imu) with ``head_gyro`` (a free head): the head gyro, the newest
  sample held for the eye's samples after it;
- subscribes ``eye/vision/orientation`` (geometry_msgs/QuaternionStamped, frame ``head``): the vision
  estimate, applied at its image's stamp (the filter's history re-runs from there);
- publishes ``eye/fused/orientation`` (geometry_msgs/QuaternionStamped, frame ``head``, the IMU
  sample's stamp) for each eye IMU sample once the first vision orientation has come: the same type
  and frame as ``eye/orientation`` and ``eye/vision/orientation``, so any consumer of those (the
  planner, the recorder, eye-analyze) takes it by a remap;
- publishes ``eye/fused/pose`` (geometry_msgs/PoseWithCovarianceStamped, frame ``head``, the same
  stamp): the covariance. The message choice: ROS has no stamped quaternion with covariance; a pose is
  the eye frame in the head, its position the eye's centre at the head's origin (held there by the
  mechanics, covariance 0), its orientation covariance (rows/columns 3–5) about the head frame's
  x, y, z axes (REP-103's convention for PoseWithCovariance), rad²;
- without a gyro (no eye IMU sample, or with ``head_gyro`` no head IMU sample, within ``imu_timeout_s``
  of a vision orientation; e.g. a robot whose IMU has no driver yet) publishes each vision orientation
  itself on both topics, stamped with its image, the covariance the vision's ``σ_v² I``
  (:class:`eye_vision.fusion.GyroOrVision`), and says so on ``/diagnostics`` (WARN, naming the missing
  IMU topic); fused again once the gyro is back;
- publishes ``/diagnostics``: the mode (fused or vision_only), samples, vision applied / outliers / resets / dropped by reason, IMU
  samples rejected by reason, the estimated gyro bias (rad/s), the orientation's 1-sigma (rad), and the
  latency: the processing time of a sample (wall clock, callback to publication) and the age of the
  published estimate (node clock at publication minus the IMU stamp), mean and max over the period.

Bad input: an ``Imu`` with a non-finite rate, a non-unit orientation (when it carries one:
``orientation_covariance[0] != −1``) or a stamp not after the previous is rejected and counted; a vision
quaternion that is not unit (within 1e-3) or non-finite, one stamped before the filter's ``history``
or one repeating a stamp is dropped and counted; the node goes on.
"""

from __future__ import annotations

import math
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseWithCovarianceStamped, QuaternionStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import Imu

from eye_description.diagnostics import status
from eye_description.frames import HEAD_FRAME
from eye_description.head import load_head
from eye_description.node_main import spin_node
from eye_description.parameters import declare
from eye_description.rate_monitor import OK, WARN
from eye_plant_sim import so3

from .fusion import DEFAULT_VISION_SIGMA_RAD, VISION_ONLY, FusedOrientation, FusionNoise, GyroOrVision, OrientationFilter

#: IMU samples (and so the fused outputs) come in bursts (a lockstep tick's at once, or after the node
#: was descheduled): reliable, and a second of them kept.
IMU_QOS = QoSProfile(depth=400, reliability=ReliabilityPolicy.RELIABLE)
UNIT_TOLERANCE = 1e-3


def _stamp_s(header) -> float:
    return Time.from_msg(header.stamp).nanoseconds * 1e-9


def imu_problem(message: Imu) -> str | None:
    """Why an Imu sample cannot be used (its rate, and its orientation when it carries one), or None."""
    rate = message.angular_velocity
    if not all(math.isfinite(v) for v in (rate.x, rate.y, rate.z)):
        return "non_finite"
    if message.orientation_covariance[0] != -1.0:
        q = message.orientation
        norm = math.sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w)
        if not (math.isfinite(norm) and abs(norm - 1.0) <= UNIT_TOLERANCE):
            return "non_unit_orientation"
    return None


class OrientationFusionNode(Node):
    """Publishes the fused eye orientation for each eye IMU sample (module doc)."""

    def __init__(self):
        super().__init__("orientation_fusion")
        p = lambda name, default, text, value_range=None: declare(self, name, default, text + "; fixed at start.",
                                                                  value_range, read_only=True)   # noqa: E731
        spec = load_head(p("head_description_file", "", "Head and IMU YAML (empty: eye_description's "
                           "packaged head.yaml)") or None).imu
        self._head_gyro = bool(p("head_gyro", False, "The head is free: use head/imu for the head's motion"))
        noise = FusionNoise.from_imu_spec(spec, vision_sigma_rad=p(
            "vision_sigma", DEFAULT_VISION_SIGMA_RAD, "rad: 1-sigma per axis of one vision orientation", (1e-6, 0.1)))
        self.filter = OrientationFilter(noise, head_gyro=self._head_gyro, history_s=p(
            "history", 0.5, "s of inputs kept to apply delayed vision at its image time", (0.05, 5.0)))
        self._imu_timeout_s = p("imu_timeout_s", 0.1, "s: the gyro counts as missing for a vision orientation "
                                "stamped this long after its newest sample (then vision is published alone)",
                                (0.005, 10.0))
        self.fusion = GyroOrVision(self.filter, self._imu_timeout_s)
        diagnostics_period = p("diagnostics_period", 1.0, "s between /diagnostics messages", (0.1, 60.0))
        #: What the node itself refuses; the filter counts the IMU stamps that go back (its counters).
        self.rejected = {"imu_non_finite": 0, "imu_non_unit_orientation": 0,
                         "head_imu_non_finite": 0, "head_imu_non_unit_orientation": 0,
                         "vision_non_unit": 0, "waiting_for_head_imu": 0}
        self._head_rate: np.ndarray | None = None
        self._head_stamp_s = self._head_arrival_s = -math.inf
        self._eye_stamp_s = -math.inf      # the newest eye IMU sample received, s
        self._vision_stamp_s = -math.inf   # the newest vision orientation received, s
        self._processing_s: list[float] = []
        self._age_s: list[float] = []
        self.orientation_publisher = self.create_publisher(QuaternionStamped, "eye/fused/orientation", IMU_QOS)
        self.pose_publisher = self.create_publisher(PoseWithCovarianceStamped, "eye/fused/pose", IMU_QOS)
        self.diagnostics_publisher = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(Imu, "eye/imu", self._on_eye_imu, IMU_QOS)
        if self._head_gyro:
            self.create_subscription(Imu, "head/imu", self._on_head_imu, IMU_QOS)
        self.create_subscription(QuaternionStamped, "eye/vision/orientation", self._on_vision, 10)
        self.create_timer(diagnostics_period, self._publish_diagnostics)

    def _on_head_imu(self, message: Imu) -> None:
        problem = imu_problem(message)
        if problem is not None:
            self.rejected[f"head_imu_{problem}"] += 1
            self.get_logger().warn(f"rejected head/imu sample: {problem}", throttle_duration_sec=1.0)
            return
        rate = message.angular_velocity
        self._head_rate = np.array([rate.x, rate.y, rate.z])
        self._head_stamp_s = _stamp_s(message.header)
        self._head_arrival_s = time.monotonic()

    def _on_eye_imu(self, message: Imu) -> None:
        began = time.monotonic()
        problem = imu_problem(message)
        if problem is not None:
            self.rejected[f"imu_{problem}"] += 1
            self.get_logger().warn(f"rejected eye/imu sample: {problem}", throttle_duration_sec=1.0)
            return
        stamp_s = _stamp_s(message.header)
        self._eye_stamp_s = max(self._eye_stamp_s, stamp_s)
        # The head gyro is missing when its newest sample is older than the timeout, by stamp and by arrival.
        if self._head_gyro and (stamp_s - self._head_stamp_s > self._imu_timeout_s
                                and began - self._head_arrival_s > self._imu_timeout_s):
            self.rejected["waiting_for_head_imu"] += 1
            return
        rate = message.angular_velocity
        try:
            estimate = self.fusion.add_imu(stamp_s, [rate.x, rate.y, rate.z], self._head_rate, began)
        except ValueError as error:  # counted by the filter
            self.get_logger().warn(f"rejected eye/imu sample: {error}", throttle_duration_sec=1.0)
            return
        if estimate is not None:
            self._publish(estimate, message.header.stamp, began)

    def _publish(self, estimate: FusedOrientation, stamp, began: float) -> None:
        q = so3.quaternion_xyzw(estimate.rotation).tolist()
        orientation = QuaternionStamped()
        orientation.header.stamp, orientation.header.frame_id = stamp, HEAD_FRAME
        o = orientation.quaternion
        o.x, o.y, o.z, o.w = q
        pose = PoseWithCovarianceStamped()
        pose.header = orientation.header
        p = pose.pose.pose.orientation
        p.x, p.y, p.z, p.w = q
        covariance = np.zeros((6, 6))
        covariance[3:6, 3:6] = estimate.covariance_head
        pose.pose.covariance = covariance.ravel().tolist()
        self.orientation_publisher.publish(orientation)
        self.pose_publisher.publish(pose)
        self._processing_s.append(time.monotonic() - began)
        self._age_s.append(self.get_clock().now().nanoseconds * 1e-9 - estimate.stamp_s)

    def _on_vision(self, message: QuaternionStamped) -> None:
        began = time.monotonic()
        q = message.quaternion
        values = [q.x, q.y, q.z, q.w]
        norm = math.sqrt(sum(v * v for v in values))
        if not (math.isfinite(norm) and abs(norm - 1.0) <= UNIT_TOLERANCE):
            self.rejected["vision_non_unit"] += 1
            self.get_logger().warn(f"dropped eye/vision/orientation: quaternion of norm {norm:.6f}",
                                   throttle_duration_sec=1.0)
            return
        stamp_s = _stamp_s(message.header)
        self._vision_stamp_s = max(self._vision_stamp_s, stamp_s)
        problem, alone = self.fusion.add_vision(stamp_s, Rotation.from_quat(values).as_matrix(), began)
        if problem is not None:
            self.get_logger().warn(f"dropped eye/vision/orientation: {problem}", throttle_duration_sec=1.0)
        if alone is not None:
            self._publish(alone, message.header.stamp, began)

    def missing_imu(self) -> str | None:
        """The IMU topic whose samples are missing while vision is published alone, or None when fused."""
        if self.fusion.mode != VISION_ONLY:
            return None
        eye_recent = self._vision_stamp_s - self._eye_stamp_s <= self._imu_timeout_s
        return "head/imu" if self._head_gyro and eye_recent else "eye/imu"

    def diagnostic_values(self) -> dict[str, str]:
        counters = self.filter.counters
        latest = self.filter.latest
        values = {"mode": self.fusion.mode, "missing_imu": self.missing_imu() or "",
                  "vision_forwarded": self.fusion.vision_forwarded, "restarts": self.fusion.restarts,
                  "vision_dropped.out_of_order": self.fusion.vision_out_of_order,
                  "samples": counters.imu_samples, "vision_applied": counters.vision_applied,
                  "vision_outliers": counters.vision_outliers, "resets": counters.resets,
                  **{f"vision_dropped.{k}": v for k, v in counters.vision_dropped.items()},
                  **{f"rejected.{k}": v for k, v in self.rejected.items()},
                  "rejected.imu_time_backwards": counters.imu_rejected["time_backwards"],
                  "head_gyro": self._head_gyro}
        if latest is not None:
            values["eye_gyro_bias_rad_s"] = np.round(latest.eye_gyro_bias, 6).tolist()
            values["orientation_sigma_rad"] = math.sqrt(float(np.trace(latest.covariance_eye)) / 3.0)
        for name, samples in (("processing", self._processing_s), ("age", self._age_s)):
            if samples:
                values[f"{name}_ms_mean"] = 1e3 * float(np.mean(samples))
                values[f"{name}_ms_max"] = 1e3 * float(np.max(samples))
        return {key: str(value) for key, value in values.items()}

    def _publish_diagnostics(self) -> None:
        counters = self.filter.counters
        dropped = (sum(counters.vision_dropped.values()) + sum(self.rejected.values())
                   + counters.imu_rejected["time_backwards"] + self.fusion.vision_out_of_order)
        missing = self.missing_imu()
        started = self.filter.latest is not None or self.fusion.vision_forwarded
        level = OK if started and not dropped and missing is None else WARN
        if missing is not None:
            message = (f"vision only: no {missing} (the {missing.split('/')[0]} IMU is missing); "
                       f"eye/fused/orientation is eye/vision/orientation at its rate, covariance from vision "
                       f"({self.fusion.vision_forwarded} forwarded, {dropped} dropped)")
        else:
            message = (f"{counters.imu_samples} samples, {counters.vision_applied} vision applied, "
                       f"{counters.vision_outliers} outliers, {dropped} dropped")
        if not started:
            message += "; waiting for the first vision orientation"
        array = DiagnosticArray(status=[status("eye_vision: orientation_fusion", "eye_imu", level, message,
                                               self.diagnostic_values())])
        array.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_publisher.publish(array)
        self._processing_s, self._age_s = [], []


def main(args=None) -> int:
    """Run the fusion until Ctrl-C (SIGINT), SIGTERM or an external shutdown (:func:`spin_node`)."""
    return spin_node(OrientationFusionNode, name="orientation_fusion", args=args)


if __name__ == "__main__":
    raise SystemExit(main())
