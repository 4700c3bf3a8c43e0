"""ROS 2 node ``torsion_estimator``: the eye's torsion and orientation from the eye camera's images.

A thin shell over :class:`eye_vision.estimator.EyeCameraEstimator`, which validates the camera
info and fuses the line and the markers; the node translates messages, parameters and counts.

Subscribes (sensor-data QoS, keep-last 1, so only the newest frame is ever processed; remap them to
plug in a real camera driver):

- ``eye_camera/image_raw`` (sensor_msgs/Image): mono8, mono16, bgr8 or rgb8;
- ``eye_camera/camera_info`` (sensor_msgs/CameraInfo): intrinsics for the marker pose (plumb_bob or
  rational_polynomial distortion). Until one arrives, the description's camera is used.

Publishes, each stamped with the image's ``header.stamp``:

- ``eye/vision/orientation`` (geometry_msgs/QuaternionStamped, frame_id ``head``): the eye frame in
  the head frame from the panel's markers (eye_vision.markers). With ``orientation_from_line`` and no
  markers in view, the torsion-only orientation ``Rx(beta)`` from the line instead (valid at primary
  position: at oblique gaze the line's image tilts by perspective too, see eye_vision.line).
- ``eye/vision/panel_pose`` (geometry_msgs/PoseStamped, frame_id ``eye_camera_optical``): the panel's
  pose in the camera from the same markers (``R_camera_panel``, ``t_camera_panel``, solvePnP's), which
  the panel's printed layout fixes whatever its pose in the head: what a calibration fits the
  camera mount and the panel pose to (eye_calibration, with ``fixed_centre: false``).
- ``eye/vision/torsion`` (sensor_msgs/JointState): ``name = ["torsion"]``, ``position = [beta]`` in
  rad, the cyclotorsion from the painted line's slope, ``beta = alpha - alpha0`` (paper 000 §II),
  positive about the line of sight (frames.py); ``velocity`` and ``effort`` are empty. alpha0 is the
  first frame's line angle (``reference_from_first_frame``) or ``line_reference_angle``; the service
  ``eye/vision/capture_reference`` (std_srvs/Trigger) re-captures it from the next frame.
- ``eye/vision/debug_image`` (sensor_msgs/Image, rgb8), with ``publish_debug_image``: the frame with
  the Hough and refined lines, the markers and the panel axes drawn on it.
- ``/diagnostics`` (diagnostic_msgs/DiagnosticArray): frame counts, rejections by reason, the
  last estimates' quality (line standard error, inliers, marker count, reprojection RMS), and the
  frames processed against the camera's rate (from the frames' stamps: the shortest interval
  between two frames seen is the camera's period; frames the keep-last-1 queue dropped while
  this node was busy show as gaps): WARN below ``rate_warn_fraction``, ERROR below
  ``rate_error_fraction``.

**Lockstep** (``lockstep: true``, the sim graph): the frames are subscribed reliably, and after
each frame (estimated or rejected) the node publishes its stamp on ``eye/vision/frame_done``
(rosgraph_msgs/Clock), which the plant waits for before it renders the next frame
(:mod:`eye_plant_sim.lockstep`); it first publishes 0 there once it sees the camera's publisher.
So no frame is skipped, whatever the machine's load. The estimates are then published
transient-local (:data:`LOCKSTEP_ESTIMATE_QOS`), so a recorder matched late still records the first ones.

A frame with an unsupported encoding, zero size, a short row step or truncated data is rejected with
an error naming the problem, counted by reason, and dropped; the node goes on. A CameraInfo that is
no camera matrix (e.g. an uncalibrated driver's all-zero K) or has an unsupported distortion model is
rejected the same way (``camera_info``), and the intrinsics in use stay; a frame whose size differs
from the intrinsics' gets no marker pose (``image_size``), only the line measurement.
"""

from __future__ import annotations

import math
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, QuaternionStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.time import Time
from rosgraph_msgs.msg import Clock as ClockMessage
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_srvs.srv import Trigger

from eye_description import diagnostics
from eye_description.calibration import calibrated_camera_and_panel, read_calibration
from eye_description.camera import load_camera_and_panel
from eye_description.diagnostics import RateLog, declare_rate_thresholds
from eye_description.frames import CAMERA_OPTICAL_FRAME, HEAD_FRAME
from eye_description.node_main import spin_node
from eye_description.parameters import declare
from eye_description.rate_monitor import OK, WARN, RateMonitor

from .estimator import CameraInfoError, EyeCameraEstimator, FrameEstimate
from .images import ImageError, grey_from_buffer
from .overlay import draw_overlay

#: Shortest interval between two log lines about one rejection reason, s (every rejection is counted).
REJECTION_LOG_PERIOD_S = 1.0
#: Lockstep: QoS of the estimates (orientation, panel pose, torsion). Transient-local, so a reader this node
#: matches late still gets the first frames' estimates: DDS matches the two ends of a topic apart, and a
#: recorder whose subscription the graph already showed lost the first frame's estimates under load. The
#: history (how many a late reader can still get) covers seconds of frames.
LOCKSTEP_ESTIMATE_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                                   durability=DurabilityPolicy.TRANSIENT_LOCAL)


class TorsionEstimatorNode(Node):
    """Measures torsion (painted line) and orientation (markers) in every newest camera frame."""

    def __init__(self):
        super().__init__("torsion_estimator")
        self._declare_parameters()
        self._lockstep = bool(self.get_parameter("lockstep").value)
        warn_fraction, error_fraction = declare_rate_thresholds(self)

        description_file = self.get_parameter("description_file").value or None
        self.camera, self.panel = load_camera_and_panel(description_file)
        calibration_file = self.get_parameter("calibration_file").value
        if calibration_file:
            self.camera, self.panel = calibrated_camera_and_panel(read_calibration(calibration_file), self.camera,
                                                                  self.panel)
        self.counts = {"frames": 0, "lines": 0, "orientations": 0, "no_line": 0, "no_markers": 0}
        self.rejections: dict[str, int] = {}
        self._last_logged: dict[str, float] = {}
        self.last_quality: dict[str, float] = {}
        value = lambda name: self.get_parameter(name).value
        self.estimator = EyeCameraEstimator(self.camera, self.panel, **self._estimator_settings(),
                                            reference_angle=None if value("reference_from_first_frame")
                                            else value("line_reference_angle"))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._on_parameters_set)

        image_qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE if self._lockstep
                               else qos_profile_sensor_data.reliability, durability=qos_profile_sensor_data.durability)
        self._image_subscription = self.create_subscription(Image, "eye_camera/image_raw", self._on_image, image_qos)
        self.create_subscription(CameraInfo, "eye_camera/camera_info", self._on_camera_info, image_qos)
        #: Frames processed, on the frames' stamps; the configured rate is the camera's, learnt from them.
        self._frame_rate = RateMonitor("frames", 30.0, warn_fraction=warn_fraction, error_fraction=error_fraction)
        self._camera_period_ns: int | None = None
        self._last_frame_ns: int | None = None
        self._rate_log = RateLog(self)
        self._frame_done = self.create_publisher(ClockMessage, "eye/vision/frame_done", 10) if self._lockstep else None
        estimate_qos = LOCKSTEP_ESTIMATE_QOS if self._lockstep else 10
        self.orientation_publisher = self.create_publisher(QuaternionStamped, "eye/vision/orientation", estimate_qos)
        self.panel_pose_publisher = self.create_publisher(PoseStamped, "eye/vision/panel_pose", estimate_qos)
        self.torsion_publisher = self.create_publisher(JointState, "eye/vision/torsion", estimate_qos)
        self.debug_publisher = self.create_publisher(Image, "eye/vision/debug_image", qos_profile_sensor_data)
        self.diagnostics_publisher = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_service(Trigger, "eye/vision/capture_reference", self._on_capture_reference)
        self._diagnostics_timer = self.create_timer(self.get_parameter("diagnostics_period").value,
                                                    self._publish_diagnostics,
                                                    clock=Clock(clock_type=ClockType.STEADY_TIME))
        if self._lockstep:
            self._ready_timer = self.create_timer(0.5, self._announce_ready, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f"torsion_estimator: {len(self.panel.marker_ids)} panel markers, "
                               f"line reference {self._reference_text()}")

    # -- configuration ---------------------------------------------------------------------------------
    def _declare_parameters(self) -> None:
        declare(self, "description_file", "", "camera and panel YAML (empty: eye_description's packaged "
                "eye_camera.yaml)", read_only=True)
        declare(self, "calibration_file", "", "the robot's calibration overlay (eye_description.calibration; empty: "
                "nominal): its camera mount rotation and panel pose correct the description's", read_only=True)
        declare(self, "reference_from_first_frame", True, "alpha0 = the line angle of the first frame with a line "
                "(else line_reference_angle)")
        declare(self, "line_reference_angle", 0.0, "alpha0 in rad, the line angle at zero torsion (used when "
                "reference_from_first_frame is false)", (-math.pi / 2, math.pi / 2))
        declare(self, "max_line_tilt", math.radians(35.0), "rad: only lines within this angle of the image's "
                "vertical are searched", (0.01, 1.5))
        declare(self, "hough_bin", math.radians(0.5), "rad: theta bin of the Hough accumulator", (0.0005, 0.0873))
        declare(self, "min_markers", 2, "fewest panel markers for an orientation estimate", (1, 100))
        declare(self, "fixed_centre", True, "refine the marker orientation with the eye's centre held at the head "
                "origin")
        declare(self, "orientation_from_line", False, "without markers, publish the torsion-only orientation "
                "Rx(beta) from the line")
        declare(self, "publish_debug_image", False, "publish eye/vision/debug_image with the measurements drawn on "
                "the frame")
        declare(self, "diagnostics_period", 1.0, "s between /diagnostics messages", (0.1, 60.0), read_only=True)
        declare(self, "lockstep", False, "subscribe frames reliably and report each one processed on "
                "eye/vision/frame_done (the sim graph's lockstep); fixed at start", read_only=True)

    def _estimator_settings(self) -> dict:
        value = lambda name: self.get_parameter(name).value
        return dict(hough_bin=value("hough_bin"), max_tilt=value("max_line_tilt"), min_markers=value("min_markers"),
                    fixed_centre=value("fixed_centre"), orientation_from_line=value("orientation_from_line"))

    def _reference_text(self) -> str:
        reference = self.estimator.line.reference_angle
        return "first frame" if reference is None else f"{reference}"

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        """Validate a runtime change (ranges are checked by rclpy from the descriptors)."""
        for parameter in parameters:
            if isinstance(parameter.value, float) and not math.isfinite(parameter.value):
                return SetParametersResult(successful=False, reason=f"{parameter.name} must be finite")
        return SetParametersResult(successful=True)

    def _on_parameters_set(self, parameters) -> None:
        """Rebuild the estimator's settings; a captured alpha0 stays unless its parameters changed."""
        self.estimator.configure(**self._estimator_settings())
        if {parameter.name for parameter in parameters} & {"reference_from_first_frame", "line_reference_angle"}:
            value = lambda name: self.get_parameter(name).value
            self.estimator.set_reference(None if value("reference_from_first_frame") else value("line_reference_angle"))

    # -- callbacks -------------------------------------------------------------------------------------
    def _reject(self, reason: str, message: str) -> None:
        self.rejections[reason] = self.rejections.get(reason, 0) + 1
        now = time.monotonic()
        if now - self._last_logged.get(reason, -math.inf) >= REJECTION_LOG_PERIOD_S:
            self._last_logged[reason] = now
            self.get_logger().error(f"rejected frame ({reason}, {self.rejections[reason]} so far): {message}")

    def _on_camera_info(self, message: CameraInfo) -> None:
        try:
            self.estimator.set_camera_info(message.k, message.d, message.distortion_model, message.width,
                                           message.height)
        except CameraInfoError as error:
            self._reject(error.reason, str(error))

    def _on_capture_reference(self, request, response):
        self.estimator.set_reference(None)
        response.success, response.message = True, "alpha0 will be captured from the next frame with a line"
        return response

    def _announce_ready(self) -> None:
        """Lockstep: once the camera's publisher is matched, tell the plant that frames may come (stamp 0),
        again and again until the first frame comes (the plant may subscribe after the first telling)."""
        if self._last_frame_ns is not None:
            self.destroy_timer(self._ready_timer)
        elif self._image_subscription.get_publisher_count() > 0:
            self._frame_done.publish(ClockMessage())

    def _on_image(self, message: Image) -> None:
        self._count_frame(Time.from_msg(message.header.stamp).nanoseconds)
        try:
            self._estimate(message)
        finally:
            if self._frame_done is not None:
                self._frame_done.publish(ClockMessage(clock=message.header.stamp))

    def _count_frame(self, stamp_ns: int) -> None:
        """The frame-rate monitor, on stamps; the shortest interval between frames is the camera's period."""
        if self._last_frame_ns is not None and stamp_ns > self._last_frame_ns:
            interval = stamp_ns - self._last_frame_ns
            if self._camera_period_ns is None or interval < self._camera_period_ns:
                self._camera_period_ns = interval
                self._frame_rate.set_rate(1e9 / interval)
        if self._last_frame_ns is None or stamp_ns > self._last_frame_ns:
            self._frame_rate.tick(stamp_ns * 1e-9)
            self._last_frame_ns = stamp_ns

    def _estimate(self, message: Image) -> None:
        try:
            grey = grey_from_buffer(message.data, message.width, message.height, message.step,
                                    message.encoding, bool(message.is_bigendian))
        except ImageError as error:
            self._reject(error.reason, str(error))
            return
        self.counts["frames"] += 1
        estimate = self.estimator.estimate(grey)
        if estimate.size_mismatch:
            self._reject("image_size", estimate.size_mismatch)
        self._count(estimate)
        stamp = message.header.stamp
        if estimate.line is not None:
            self._publish_torsion(stamp, estimate.torsion_rad)
        if estimate.orientation is not None:
            self._publish_orientation(stamp, estimate.orientation)
        if estimate.markers is not None:
            self._publish_panel_pose(stamp, estimate.markers.R_camera_panel, estimate.markers.t_camera_panel)
        if self.get_parameter("publish_debug_image").value:
            self._publish_debug(message.header, grey, estimate)

    def _count(self, estimate: FrameEstimate) -> None:
        """The counts and the last estimates' quality (``/diagnostics``)."""
        line, markers = estimate.line, estimate.markers
        if line is None:
            self.counts["no_line"] += 1
        else:
            self.counts["lines"] += 1
            self.last_quality.update(line_angle=line.angle, torsion=estimate.torsion_rad, line_angle_std=line.angle_std,
                                     line_rms_residual_px=line.rms_residual_px, line_inliers=line.inliers)
        if markers is None:
            self.counts["no_markers"] += 1
        else:
            self.counts["orientations"] += 1
            self.last_quality.update(markers=markers.markers, rms_reprojection_px=markers.rms_reprojection_px,
                                     centre_offset_m=markers.centre_offset_m)

    # -- publishing ------------------------------------------------------------------------------------
    def _publish_torsion(self, stamp, torsion: float) -> None:
        message = JointState()
        message.header.stamp = stamp
        message.header.frame_id = HEAD_FRAME
        message.name = ["torsion"]
        message.position = [float(torsion)]
        self.torsion_publisher.publish(message)

    def _publish_orientation(self, stamp, rotation: Rotation) -> None:
        message = QuaternionStamped()
        message.header.stamp = stamp
        message.header.frame_id = HEAD_FRAME
        x, y, z, w = rotation.as_quat()
        message.quaternion.x, message.quaternion.y, message.quaternion.z, message.quaternion.w = (
            float(x), float(y), float(z), float(w))
        self.orientation_publisher.publish(message)

    def _publish_panel_pose(self, stamp, R_camera_panel: np.ndarray, t_camera_panel: np.ndarray) -> None:
        message = PoseStamped()
        message.header.stamp = stamp
        message.header.frame_id = CAMERA_OPTICAL_FRAME
        message.pose.position.x, message.pose.position.y, message.pose.position.z = (float(v) for v in t_camera_panel)
        x, y, z, w = Rotation.from_matrix(R_camera_panel).as_quat()
        orientation = message.pose.orientation
        orientation.x, orientation.y, orientation.z, orientation.w = float(x), float(y), float(z), float(w)
        self.panel_pose_publisher.publish(message)

    def _publish_debug(self, header, grey, estimate: FrameEstimate) -> None:
        intrinsics = self.estimator.intrinsics
        overlay = draw_overlay(grey, estimate.line, estimate.markers, intrinsics.camera_matrix, intrinsics.distortion,
                               estimate.torsion_rad)
        message = Image()
        message.header = header
        message.height, message.width = overlay.shape[:2]
        message.encoding = "rgb8"
        message.step = 3 * message.width
        message.data = overlay.tobytes()
        self.debug_publisher.publish(message)

    def _publish_diagnostics(self) -> None:
        rejected = sum(self.rejections.values())
        level = WARN if rejected or self.counts["frames"] == 0 else OK
        message = (f"{self.counts['frames']} frames, {self.counts['lines']} lines, "
                   f"{self.counts['orientations']} orientations, {rejected} rejected")
        rate_values = {}
        if self._camera_period_ns is not None:
            rate_level, behind, rate_values = self._rate_log([self._frame_rate.report()], time.monotonic())
            level = max(level, rate_level)
            message += f"; {behind}" if behind else ""
        values = {**{f"count.{k}": v for k, v in self.counts.items()},
                  **{f"rejected.{k}": v for k, v in self.rejections.items()},
                  **{f"last.{k}": v for k, v in self.last_quality.items()}, **rate_values,
                  "mode": "lockstep" if self._lockstep else "real time"}
        status = diagnostics.status("eye_vision: torsion_estimator", "eye_camera", level, message, values)
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_publisher.publish(array)


def main(args=None) -> int:
    """Run the estimator until Ctrl-C (SIGINT), SIGTERM or an external shutdown (:func:`spin_node`)."""
    return spin_node(TorsionEstimatorNode, name="torsion_estimator", args=args)


if __name__ == "__main__":
    raise SystemExit(main())
