"""The torsion_estimator node over real DDS, in closed loop with the plant's synthetic eye camera.

Frames rendered by eye_plant_sim.eye_camera at known orientations go through the node and come back
as orientations and torsions; plus every encoding, each bad frame, newest-frame processing and the
parameters. The node runs as its console script (``ros2 run eye_vision torsion_estimator``); the test
talks to it from an in-process rclpy node with its own context. Waits are on conditions with generous
timeouts, never fixed sleeps.
"""

from __future__ import annotations

import math
import signal
import time

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, QuaternionStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from rcl_interfaces.srv import SetParameters
from rclpy.qos import qos_profile_sensor_data
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import CameraInfo, Image, JointState

from eye_description.camera import load_camera_and_panel
from eye_description.frames import from_gaze_angles
from eye_plant_sim.eye_camera import EyeCamera

pytestmark = pytest.mark.dds
TIMEOUT = 60.0


class Probe:
    """An in-process node publishing frames and collecting what the estimator publishes."""

    def __init__(self):
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = Node("vision_probe", context=self.context)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.images = self.node.create_publisher(Image, "eye_camera/image_raw", qos_profile_sensor_data)
        self.infos = self.node.create_publisher(CameraInfo, "eye_camera/camera_info", qos_profile_sensor_data)
        self.orientations: list[QuaternionStamped] = []
        self.panel_poses: list[PoseStamped] = []
        self.torsions: list[JointState] = []
        self.debug: list[Image] = []
        self.diagnostics: list[DiagnosticArray] = []
        self.node.create_subscription(QuaternionStamped, "eye/vision/orientation", self.orientations.append, 10)
        self.node.create_subscription(JointState, "eye/vision/torsion", self.torsions.append, 10)
        self.node.create_subscription(PoseStamped, "eye/vision/panel_pose", self.panel_poses.append, 10)
        self.node.create_subscription(Image, "eye/vision/debug_image", self.debug.append, qos_profile_sensor_data)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self.diagnostics.append, 10)

    def spin_until(self, condition, timeout: float = TIMEOUT, while_waiting=None) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if condition():
                return True
            if while_waiting is not None:
                while_waiting()
            self.executor.spin_once(timeout_sec=0.05)
        return condition()

    def wait_for_estimator(self):
        assert self.spin_until(lambda: self.images.get_subscription_count() > 0), "estimator never subscribed"

    def latest_diagnostic_values(self) -> dict[str, str]:
        if not self.diagnostics:
            return {}
        return {kv.key: kv.value for kv in self.diagnostics[-1].status[0].values}

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


def image_message(pixels: np.ndarray, encoding: str, stamp_ns: int) -> Image:
    message = Image()
    message.header.stamp.sec, message.header.stamp.nanosec = divmod(stamp_ns, 10 ** 9)
    message.header.frame_id = "eye_camera_optical"
    message.height, message.width = pixels.shape[:2]
    message.encoding = encoding
    message.is_bigendian = 0
    message.step = pixels.strides[0]
    message.data = pixels.tobytes()
    return message


def info_message(eye_camera: EyeCamera) -> CameraInfo:
    info = eye_camera.camera_info()
    message = CameraInfo()
    message.header.frame_id = info["frame_id"]
    message.width, message.height = info["width"], info["height"]
    message.distortion_model = info["distortion_model"]
    message.d, message.k, message.r, message.p = info["d"], info["k"], info["r"], info["p"]
    return message


@pytest.fixture(scope="module")
def eye_camera():
    return EyeCamera(*load_camera_and_panel(), noise_sigma=5.0, blur_px=1.0, seed=4)


@pytest.fixture
def probe():
    probe = Probe()
    yield probe
    probe.close()


def _stamp(message) -> int:
    return message.header.stamp.sec * 10 ** 9 + message.header.stamp.nanosec


def test_encodings_give_the_same_estimate_with_the_image_stamp(ros_run, probe, eye_camera):
    estimator = ros_run("eye_vision", "torsion_estimator", "--ros-args", "-p", "publish_debug_image:=true",
                        "-p", "reference_from_first_frame:=false", "-p", "line_reference_angle:=0.0")
    probe.wait_for_estimator()
    truth = from_gaze_angles(0.0, math.radians(3.0), math.radians(2.0))
    grey = eye_camera.render(truth)
    frames = {
        "mono8": grey,
        "mono16": grey.astype(np.uint16) * 257,
        "rgb8": np.repeat(grey[..., None], 3, axis=-1),
        "bgr8": np.repeat(grey[..., None], 3, axis=-1),
    }
    for index, (encoding, pixels) in enumerate(frames.items()):
        stamp = 1_000_000_000 * (index + 1) + 123
        message = image_message(pixels, encoding, stamp)
        got = lambda: any(_stamp(m) == stamp for m in probe.torsions) and any(
            _stamp(m) == stamp for m in probe.orientations)
        assert probe.spin_until(got, while_waiting=lambda: (probe.infos.publish(info_message(eye_camera)),
                                                            probe.images.publish(message))), \
            f"no estimate for {encoding}\n{estimator.output()}"
        torsion = next(m for m in probe.torsions if _stamp(m) == stamp)
        assert list(torsion.name) == ["torsion"]
        # Looking up 3 deg, the line's image still turns by the torsion (to well under 0.05 deg).
        assert math.degrees(torsion.position[0]) == pytest.approx(2.0, abs=0.05)
        orientation = next(m for m in probe.orientations if _stamp(m) == stamp)
        assert orientation.header.frame_id == "head"
        q = orientation.quaternion
        error = (truth.inv() * Rotation.from_quat([q.x, q.y, q.z, q.w])).as_rotvec()
        assert np.all(np.abs(np.degrees(error)) <= 0.2), encoding
    # The markers' pose of the panel in the camera, with the image's stamp: the camera's centre in the
    # panel frame is where the description puts it for the rendered orientation (to 0.5 mm; eye_calibration
    # measured 0.12-0.16 mm RMS per frame).
    assert probe.spin_until(lambda: any(_stamp(m) == stamp for m in probe.panel_poses))
    pose = next(m for m in probe.panel_poses if _stamp(m) == stamp)
    assert pose.header.frame_id == "eye_camera_optical"
    o, t = pose.pose.orientation, pose.pose.position
    R_camera_panel = Rotation.from_quat([o.x, o.y, o.z, o.w]).as_matrix()
    centre = -R_camera_panel.T @ np.array([t.x, t.y, t.z])
    camera, panel = load_camera_and_panel()
    expected = panel.R_head_panel.T @ (truth.as_matrix() @ camera.t_eye_camera - panel.t_head_panel)
    assert np.linalg.norm(centre - expected) < 0.5e-3
    assert probe.spin_until(lambda: len(probe.debug) > 0)
    debug = probe.debug[-1]
    assert debug.encoding == "rgb8" and (debug.width, debug.height) == (640, 480)


BAD_FRAMES = {
    "encoding": lambda good: (lambda m: setattr(m, "encoding", "yuv422")),
    "empty": lambda good: (lambda m: (setattr(m, "width", 0), setattr(m, "height", 0), setattr(m, "step", 0),
                                      setattr(m, "data", b""))),
    "truncated": lambda good: (lambda m: setattr(m, "data", bytes(good.data[: len(good.data) // 2]))),
    "step": lambda good: (lambda m: setattr(m, "step", good.width - 1)),
}


def test_bad_frames_are_rejected_counted_and_the_node_goes_on(ros_run, probe, eye_camera):
    estimator = ros_run("eye_vision", "torsion_estimator", "--ros-args", "-p", "diagnostics_period:=0.2")
    probe.wait_for_estimator()
    pixels = eye_camera.render(from_gaze_angles(0.0, 0.0, 0.01))
    good = image_message(pixels, "mono8", 5)
    for index, (reason, make_change) in enumerate(BAD_FRAMES.items()):
        bad = image_message(pixels, "mono8", 100 + index)
        make_change(good)(bad)
        counted = lambda: int(probe.latest_diagnostic_values().get(f"rejected.{reason}", "0")) >= 1
        assert probe.spin_until(counted, while_waiting=lambda: probe.images.publish(bad)), \
            f"{reason} not counted\n{estimator.output()}"
        assert probe.spin_until(lambda: reason in estimator.output() and "rejected frame" in estimator.output())
    # Still alive and measuring.
    assert probe.spin_until(lambda: any(_stamp(m) == 5 for m in probe.torsions),
                            while_waiting=lambda: probe.images.publish(good)), estimator.output()
    assert "yuv422" in estimator.output() and "truncated" in estimator.output()
    assert not any(_stamp(m) >= 100 for m in probe.torsions + probe.orientations)
    assert estimator.stop() == 0, estimator.output()


def test_bad_camera_info_and_mismatched_size_are_rejected(ros_run, probe, eye_camera):
    """An uncalibrated CameraInfo (K all zero) is rejected and counted; a frame of another size than
    the intrinsics gets no marker pose (counted), while the line is still measured."""
    estimator = ros_run("eye_vision", "torsion_estimator", "--ros-args", "-p", "diagnostics_period:=0.2")
    probe.wait_for_estimator()
    uncalibrated = info_message(eye_camera)
    uncalibrated.k = [0.0] * 9
    counted = lambda: int(probe.latest_diagnostic_values().get("rejected.camera_info", "0")) >= 1
    assert probe.spin_until(counted, while_waiting=lambda: probe.infos.publish(uncalibrated)), estimator.output()
    assert "CameraInfo K is not a camera matrix" in estimator.output()
    frame = eye_camera.render(from_gaze_angles(0.0, 0.0, 0.0))
    cropped = image_message(np.ascontiguousarray(frame[:, 40:600]), "mono8", 31)
    assert probe.spin_until(lambda: any(_stamp(m) == 31 for m in probe.torsions),
                            while_waiting=lambda: probe.images.publish(cropped)), estimator.output()
    assert probe.spin_until(lambda: "intrinsics are for 640x480" in estimator.output())
    assert not any(_stamp(m) == 31 for m in probe.orientations)


def test_frames_without_line_or_markers_give_no_estimate(ros_run, probe, eye_camera):
    estimator = ros_run("eye_vision", "torsion_estimator", "--ros-args", "-p", "diagnostics_period:=0.2")
    probe.wait_for_estimator()
    away = image_message(eye_camera.render(from_gaze_angles(math.radians(89.0), 0.0)), "mono8", 7)
    counted = lambda: int(probe.latest_diagnostic_values().get("count.no_markers", "0")) >= 2 and int(
        probe.latest_diagnostic_values().get("count.no_line", "0")) >= 2
    assert probe.spin_until(counted, while_waiting=lambda: probe.images.publish(away)), estimator.output()
    assert not probe.torsions and not probe.orientations


def test_torsion_only_orientation_from_the_line_without_markers(ros_run, probe, eye_camera):
    """With orientation_from_line and too few markers for a pose, the orientation is Rx(beta)."""
    estimator = ros_run("eye_vision", "torsion_estimator", "--ros-args", "-p", "orientation_from_line:=true",
                        "-p", "min_markers:=100", "-p", "reference_from_first_frame:=false")
    probe.wait_for_estimator()
    message = image_message(eye_camera.render(from_gaze_angles(0.0, 0.0, math.radians(2.5))), "mono8", 9)
    assert probe.spin_until(lambda: probe.orientations, while_waiting=lambda: probe.images.publish(message)), \
        estimator.output()
    q = probe.orientations[-1].quaternion
    rotation_vector = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_rotvec()
    np.testing.assert_allclose(np.degrees(rotation_vector), [2.5, 0.0, 0.0], atol=0.05)


def test_reference_captured_from_the_first_frame_and_on_request(ros_run, probe, eye_camera):
    """beta = alpha - alpha0 with alpha0 from the first frame; capture_reference takes the next one."""
    from std_srvs.srv import Trigger

    estimator = ros_run("eye_vision", "torsion_estimator")
    probe.wait_for_estimator()

    def torsion_of(torsion_deg: float, stamp: int) -> float:
        message = image_message(eye_camera.render(from_gaze_angles(0.0, 0.0, math.radians(torsion_deg))), "mono8", stamp)
        assert probe.spin_until(lambda: any(_stamp(m) == stamp for m in probe.torsions),
                                while_waiting=lambda: probe.images.publish(message)), estimator.output()
        return math.degrees(next(m for m in probe.torsions if _stamp(m) == stamp).position[0])

    assert torsion_of(1.0, 11) == 0.0
    assert torsion_of(2.5, 12) == pytest.approx(1.5, abs=0.02)
    client = probe.node.create_client(Trigger, "eye/vision/capture_reference")
    assert probe.spin_until(client.service_is_ready)
    future = client.call_async(Trigger.Request())
    assert probe.spin_until(future.done) and future.result().success
    assert torsion_of(2.5, 13) == 0.0
    assert torsion_of(-0.5, 14) == pytest.approx(-3.0, abs=0.02)


def test_camera_topics_are_remappable(ros_run, probe, eye_camera):
    """A real camera driver's topics plug in by remapping (here /usb_cam/image_raw and camera_info)."""
    estimator = ros_run("eye_vision", "torsion_estimator", "--ros-args",
                        "-r", "eye_camera/image_raw:=/usb_cam/image_raw",
                        "-r", "eye_camera/camera_info:=/usb_cam/camera_info")
    images = probe.node.create_publisher(Image, "/usb_cam/image_raw", qos_profile_sensor_data)
    assert probe.spin_until(lambda: images.get_subscription_count() > 0), estimator.output()
    message = image_message(eye_camera.render(from_gaze_angles(0.1, 0.0, 0.0)), "mono8", 21)
    assert probe.spin_until(lambda: any(_stamp(m) == 21 for m in probe.orientations),
                            while_waiting=lambda: images.publish(message)), estimator.output()
    assert probe.images.get_subscription_count() == 0


def test_only_the_newest_frame_is_processed(ros_run, probe, eye_camera):
    """A burst of frames faster than the node measures them: it never works through a backlog, and the
    last frame of the burst is among those it measured."""
    estimator = ros_run("eye_vision", "torsion_estimator", "--ros-args", "-p", "diagnostics_period:=0.2")
    probe.wait_for_estimator()
    pixels = eye_camera.render(from_gaze_angles(0.0, 0.0, 0.0))
    warm = image_message(pixels, "mono8", 1)
    assert probe.spin_until(lambda: probe.torsions, while_waiting=lambda: probe.images.publish(warm))
    burst = [image_message(pixels, "mono8", 1000 + index) for index in range(200)]
    for message in burst:
        probe.images.publish(message)
    last = _stamp(burst[-1])
    assert probe.spin_until(lambda: any(_stamp(m) == last for m in probe.torsions),
                            while_waiting=lambda: probe.images.publish(burst[-1])), estimator.output()
    measured = {_stamp(m) for m in probe.torsions if 1000 <= _stamp(m) < last}
    assert len(measured) < len(burst) - 1
    # Sensor-data QoS as DDS discovery reports it (discovery does not carry the history depth of 1).
    from rclpy.qos import ReliabilityPolicy
    readers = probe.node.get_subscriptions_info_by_topic("/eye_camera/image_raw")
    assert len(readers) == 1 and readers[0].qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT


def test_parameters_are_validated_at_runtime(ros_run, probe):
    estimator = ros_run("eye_vision", "torsion_estimator")
    client = probe.node.create_client(SetParameters, "torsion_estimator/set_parameters")
    assert probe.spin_until(client.service_is_ready), estimator.output()

    def set_parameter(name, value):
        request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
        future = client.call_async(request)
        assert probe.spin_until(future.done)
        return future.result().results[0]

    assert not set_parameter("max_line_tilt", 2.5).successful          # out of range
    assert not set_parameter("hough_bin", float("nan")).successful
    assert not set_parameter("min_markers", 0).successful
    assert not set_parameter("diagnostics_period", 2.0).successful     # read-only
    assert set_parameter("max_line_tilt", 0.3).successful
    assert set_parameter("min_markers", 3).successful
    assert estimator.stop(signal.SIGTERM) == 0, estimator.log_path.read_text()


@pytest.mark.slow
def test_closed_loop_orientations_and_torsions(ros_run, probe, eye_camera):
    """Acceptance (closed loop): rendered at a known orientation, back through the node within 0.2 deg
    per axis (markers, over +-30 deg); at primary position the line's torsion within 0.05 deg."""
    estimator = ros_run("eye_vision", "torsion_estimator", "--ros-args",
                        "-p", "reference_from_first_frame:=false", "-p", "line_reference_angle:=0.0")
    probe.wait_for_estimator()
    info = info_message(eye_camera)
    cases = [(30.0, -30.0, 30.0), (-30.0, 30.0, -30.0), (-12.0, 22.0, 7.0), (25.0, 5.0, -18.0),
             (0.0, 0.0, 4.3), (0.0, 0.0, -2.7)]
    for index, gaze in enumerate(cases):
        truth = from_gaze_angles(*np.radians(gaze))
        stamp = 10 ** 9 * (index + 1)
        message = image_message(eye_camera.render(truth), "mono8", stamp)
        done = lambda: any(_stamp(m) == stamp for m in probe.orientations)
        assert probe.spin_until(done, while_waiting=lambda: (probe.infos.publish(info), probe.images.publish(message))), \
            f"no orientation for {gaze}\n{estimator.output()}"
        q = next(m for m in probe.orientations if _stamp(m) == stamp).quaternion
        error = np.degrees((truth.inv() * Rotation.from_quat([q.x, q.y, q.z, q.w])).as_rotvec())
        assert np.all(np.abs(error) <= 0.2), (gaze, error)
        if gaze[:2] == (0.0, 0.0):
            assert probe.spin_until(lambda: any(_stamp(m) == stamp for m in probe.torsions))
            torsion = next(m for m in probe.torsions if _stamp(m) == stamp).position[0]
            assert math.degrees(torsion) == pytest.approx(gaze[2], abs=0.05)


def test_lockstep_reports_each_frame_and_a_late_reader_still_gets_its_estimate(ros_run, probe, eye_camera):
    """Lockstep: the node says it is ready (stamp 0), reports the frame it processed, and a reader that
    matches only afterwards (a recorder DDS matched late) still receives that frame's estimates."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock as ClockMessage

    reliable = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)
    images = probe.node.create_publisher(Image, "eye_camera/image_raw", reliable)
    done: list[int] = []
    probe.node.create_subscription(ClockMessage, "eye/vision/frame_done",
                                   lambda m: done.append(m.clock.sec * 10 ** 9 + m.clock.nanosec), 10)
    estimator = ros_run("eye_vision", "torsion_estimator", "--ros-args", "-p", "lockstep:=true")
    assert probe.spin_until(lambda: 0 in done), f"no readiness report\n{estimator.output()}"
    stamp = 5_000_000
    truth = from_gaze_angles(math.radians(4.0), math.radians(-2.0), 0.0)
    images.publish(image_message(eye_camera.render(truth), "mono8", stamp))
    assert probe.spin_until(lambda: stamp in done), f"frame not reported done\n{estimator.output()}"

    late = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    received: list[QuaternionStamped] = []
    probe.node.create_subscription(QuaternionStamped, "eye/vision/orientation", received.append, late)
    assert probe.spin_until(lambda: any(_stamp(m) == stamp for m in received)), \
        f"a reader matched after the frame got no estimate of it\n{estimator.output()}"
    q = next(m for m in received if _stamp(m) == stamp).quaternion
    error = (truth.inv() * Rotation.from_quat([q.x, q.y, q.z, q.w])).magnitude()
    assert math.degrees(error) <= 0.2
