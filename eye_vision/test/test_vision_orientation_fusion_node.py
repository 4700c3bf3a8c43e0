"""The orientation_fusion node over real DDS: eye/imu and delayed eye/vision/orientation in, the fused
orientation out at the IMU's rate with its covariance; bad input counted while the node goes on."""

from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseWithCovarianceStamped, QuaternionStamped
from rclpy.time import Time
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import Imu

from eye_vision.orientation_fusion_node import IMU_QOS

pytestmark = pytest.mark.dds
PERIOD_NS = 2_500_000
BIAS = np.array([0.012, -0.02, 0.015])        # rad/s, the gyro's (unknown to the node)
TRUTH = Rotation.from_rotvec([0.0, 0.1, 0.2])   # the eye held still in the head


def imu(stamp_ns: int, rate, orientation=None) -> Imu:
    message = Imu()
    message.header.stamp = Time(nanoseconds=stamp_ns).to_msg()
    message.header.frame_id = "eye_imu"
    message.orientation_covariance[0] = -1.0
    if orientation is not None:
        message.orientation_covariance[0] = 0.0
        message.orientation.x, message.orientation.y, message.orientation.z, message.orientation.w = orientation
    message.angular_velocity.x, message.angular_velocity.y, message.angular_velocity.z = (float(v) for v in rate)
    return message


def vision(stamp_ns: int, quaternion) -> QuaternionStamped:
    message = QuaternionStamped()
    message.header.stamp = Time(nanoseconds=stamp_ns).to_msg()
    message.header.frame_id = "head"
    q = message.quaternion
    q.x, q.y, q.z, q.w = (float(v) for v in quaternion)
    return message


def test_fused_orientation_at_the_imu_rate_from_delayed_vision_and_bad_input_counted(ros_run, ros_probe):
    node = ros_run("eye_vision", "orientation_fusion", "--ros-args", "-p", "diagnostics_period:=0.5")
    fused = ros_probe.subscribe(QuaternionStamped, "eye/fused/orientation", qos=1000)
    poses = ros_probe.subscribe(PoseWithCovarianceStamped, "eye/fused/pose", qos=1000)
    diagnostics = ros_probe.subscribe(DiagnosticArray, "/diagnostics")
    imus = ros_probe.publisher(Imu, "eye/imu", IMU_QOS)
    visions = ros_probe.publisher(QuaternionStamped, "eye/vision/orientation")
    ros_probe.wait(lambda: imus.get_subscription_count() and visions.get_subscription_count(), 60.0,
                   "the node's subscriptions")
    samples = 600
    stamps = [(k + 1) * PERIOD_NS for k in range(samples)]
    def values():
        for array in reversed(diagnostics):
            for status in array.status:
                if status.name == "eye_vision: orientation_fusion":
                    return {kv.key: kv.value for kv in status.values}
        return {}

    for k, stamp in enumerate(stamps):
        imus.publish(imu(stamp, BIAS))
        if k == 16:   # the first image comes after the samples up to its arrival (DDS orders no two topics)
            ros_probe.wait(lambda: values().get("samples") == "17", 60.0, "the first 17 samples taken")
        if k >= 16 and (k - 16) % 13 == 0:           # a 30 Hz camera, each image 40 ms late
            visions.publish(vision(stamps[k - 16], TRUTH.as_quat()))
        if k % 10 == 0:
            time.sleep(0.01)                         # well within the queues of 100
    ros_probe.wait(lambda: fused and Time.from_msg(fused[-1].header.stamp).nanoseconds == stamps[-1], 60.0,
                   "the fused orientation of the last sample")
    # One output per sample from the first vision's arrival (after sample 16) on, stamped as the samples.
    start = stamps.index(Time.from_msg(fused[0].header.stamp).nanoseconds)
    assert 17 <= start <= 40
    assert [Time.from_msg(m.header.stamp).nanoseconds for m in fused] == stamps[start:]
    assert all(m.header.frame_id == "head" for m in fused)
    estimate = Rotation.from_quat([fused[-1].quaternion.x, fused[-1].quaternion.y, fused[-1].quaternion.z,
                                   fused[-1].quaternion.w])
    assert math.degrees((estimate.inv() * TRUTH).magnitude()) < 0.05
    covariance = np.array(poses[-1].pose.covariance).reshape(6, 6)
    assert np.all(covariance[:3, :] == 0.0) and np.all(np.linalg.eigvalsh(covariance[3:, 3:]) > 0.0)
    assert math.sqrt(np.trace(covariance[3:, 3:]) / 3.0) < math.radians(0.05)

    last = stamps[-1]
    imus.publish(imu(last + PERIOD_NS, [math.nan, 0.0, 0.0]))
    imus.publish(imu(last + 2 * PERIOD_NS, BIAS, orientation=(0.0, 0.0, 0.0, 2.0)))
    imus.publish(imu(last - PERIOD_NS, BIAS))                      # backwards
    visions.publish(vision(last, (0.0, 0.0, 0.0, 3.0)))            # not unit
    visions.publish(vision(PERIOD_NS, TRUTH.as_quat()))            # older than the 0.5 s history
    imus.publish(imu(last + 3 * PERIOD_NS, BIAS))                  # still running

    ros_probe.wait(lambda: values().get("samples") == str(samples + 1)
                   and values().get("vision_dropped.too_old") == "1", 60.0, "the diagnostics with the bad input")
    counted = values()
    assert counted["rejected.imu_non_finite"] == "1"
    assert counted["rejected.imu_non_unit_orientation"] == "1"
    assert counted["rejected.imu_time_backwards"] == "1"
    assert counted["rejected.vision_non_unit"] == "1"
    bias = np.array(json.loads(counted["eye_gyro_bias_rad_s"]))
    np.testing.assert_allclose(bias, BIAS, atol=2e-3)
    assert Time.from_msg(fused[-1].header.stamp).nanoseconds == last + 3 * PERIOD_NS
    assert float(counted["processing_ms_max"]) > 0.0
    assert node.process.poll() is None


def test_without_an_imu_the_vision_orientation_is_forwarded_at_its_rate_and_diagnostics_say_so(ros_run, ros_probe):
    """The hardware profile's case until the robot's IMU has a driver: no eye/imu at all. Every vision
    orientation comes out on eye/fused/orientation and eye/fused/pose with its own stamp (vision's rate),
    the covariance the vision's, and /diagnostics WARNs naming the missing eye/imu."""
    sigma = 2e-4
    ros_run("eye_vision", "orientation_fusion", "--ros-args", "-p", "diagnostics_period:=0.2",
            "-p", f"vision_sigma:={sigma}")
    fused, poses = [], []
    readers = [ros_probe.node.create_subscription(QuaternionStamped, "eye/fused/orientation", fused.append, 1000),
               ros_probe.node.create_subscription(PoseWithCovarianceStamped, "eye/fused/pose", poses.append, 1000)]
    diagnostics = ros_probe.subscribe(DiagnosticArray, "/diagnostics")
    visions = ros_probe.publisher(QuaternionStamped, "eye/vision/orientation")
    ros_probe.wait(lambda: visions.get_subscription_count() and all(r.get_publisher_count() for r in readers), 60.0,
                   "the node's vision subscription and its fused publishers")
    frame_ns = 33_333_333                           # a 30 Hz camera
    stamps = [(k + 1) * frame_ns for k in range(16)]
    held = [TRUTH * Rotation.from_rotvec([0.0, 0.0, 0.01 * k]) for k in range(len(stamps))]
    for stamp, rotation in zip(stamps, held):
        visions.publish(vision(stamp, rotation.as_quat()))
        time.sleep(frame_ns * 1e-9)                 # at the camera's rate: the gyro's absence is judged on arrival too
    ros_probe.wait(lambda: fused and poses and Time.from_msg(fused[-1].header.stamp).nanoseconds == stamps[-1]
                   and Time.from_msg(poses[-1].header.stamp).nanoseconds == stamps[-1], 60.0, "the last vision forwarded")
    # The images of the first imu_timeout_s (0.1 s: 3 frames, by stamp and by arrival) wait for a gyro that
    # may start late; from then on each one is forwarded, with its own stamp.
    forwarded = list(range(len(stamps) - len(fused), len(stamps)))
    assert 3 <= forwarded[0] <= 8
    assert [Time.from_msg(m.header.stamp).nanoseconds for m in fused] == [stamps[k] for k in forwarded]
    for message, rotation in zip(fused, [held[k] for k in forwarded]):
        q = message.quaternion
        assert (Rotation.from_quat([q.x, q.y, q.z, q.w]).inv() * rotation).magnitude() < 1e-9
    covariance = np.array(poses[-1].pose.covariance).reshape(6, 6)
    np.testing.assert_allclose(covariance[3:, 3:], sigma ** 2 * np.eye(3), atol=1e-15)

    def status():
        for array in reversed(diagnostics):
            for entry in array.status:
                if entry.name == "eye_vision: orientation_fusion" and entry.values:
                    return entry
        return None

    ros_probe.wait(lambda: status() is not None and dict((kv.key, kv.value) for kv in status().values).get(
        "vision_forwarded") == str(len(forwarded)), 60.0, "the diagnostics after the last vision")
    entry = status()
    values = {kv.key: kv.value for kv in entry.values}
    assert entry.level == bytes([1]) and "eye/imu" in entry.message and "vision only" in entry.message
    assert values["mode"] == "vision_only" and values["missing_imu"] == "eye/imu"
