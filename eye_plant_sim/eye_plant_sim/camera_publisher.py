"""The synthetic eye camera in the plant node: ``eye_camera/image_raw`` and ``eye_camera/camera_info``.

A thin ROS shell over :class:`eye_plant_sim.eye_camera.EyeCamera`. It attaches to
:meth:`eye_plant_sim.plant_sim_node.PlantSimNode.add_state_listener`, so each frame is rendered
from the simulated orientation of the very tick it is stamped with: the image's
``header.stamp`` is the exposure time, and ``eye/orientation`` carries the same stamp and
orientation (the ground truth for the vision node).

Frames are rendered and published by a worker thread, so the 10-30 ms of a render do not hold up
the plant's ticks (OpenCV and numpy release the GIL while they work). Frames are rendered in the
order they are taken, from one noise generator, so the images are the same in every run. In
lockstep every frame is rendered (the plant waits for the consumers between frames anyway); in
real time a frame due while the previous one is still rendering is dropped, and counted.
"""

from __future__ import annotations

import queue
import threading

import numpy as np
from scipy.spatial.transform import Rotation
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.time import Time
from sensor_msgs.msg import CameraInfo, Image

from .eye_camera import EyeCamera
from .simulation import PlantSimulation


def camera_info_message(camera: EyeCamera) -> CameraInfo:
    """The constant CameraInfo of ``camera`` (header stamp left for the caller)."""
    info = camera.camera_info()
    message = CameraInfo(width=info["width"], height=info["height"], distortion_model=info["distortion_model"])
    message.header.frame_id = info["frame_id"]
    message.d, message.k, message.r, message.p = info["d"], info["k"], info["r"], info["p"]
    return message


#: QoS of the frames in a lockstep graph: reliable, since the plant waits for each frame's consumers
#: (a best-effort frame lost on the way would stall it), with sensor data's depth; transient-local, so
#: a reader the writer matches late (a recorder, DDS matching each end separately) still gets the
#: first frames: a run under load had lost its t = 5 ms frame. Volatile readers match it as before.
LOCKSTEP_IMAGE_QOS = QoSProfile(depth=qos_profile_sensor_data.depth, reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.TRANSIENT_LOCAL)


class EyeCameraPublisher:
    """Publishes a rendered frame and its CameraInfo at most every ``1 / rate_hz`` seconds of node time.

    Sensor-data QoS (best effort), or :data:`LOCKSTEP_IMAGE_QOS` with ``lockstep``, where no frame
    is dropped (module doc). :meth:`close` stops the worker.
    """

    def __init__(self, node: Node, camera: EyeCamera, rate_hz: float, lockstep: bool = False):
        self.camera = camera
        self.period_ns = int(round(1e9 / rate_hz))
        self._next_ns: int | None = None
        self._info = camera_info_message(camera)
        self._step_bytes = camera.camera.width * (3 if camera.encoding == "rgb8" else 1)
        qos = LOCKSTEP_IMAGE_QOS if lockstep else qos_profile_sensor_data
        self._image_pub = node.create_publisher(Image, "eye_camera/image_raw", qos)
        self._info_pub = node.create_publisher(CameraInfo, "eye_camera/camera_info", qos)
        #: Whether frames are taken (False: acquisition stopped, as a camera's AcquisitionStop; :meth:`due` is False).
        self.acquiring = True
        #: Frames taken (rendered or about to be), and those dropped because the worker was busy.
        self.frames = 0
        self.dropped = 0
        self._jobs: queue.Queue = queue.Queue(maxsize=0 if lockstep else 1)
        self._worker = threading.Thread(target=self._render_loop, name="eye_camera", daemon=True)
        self._worker.start()

    def due(self, now_ns: int) -> bool:
        """Whether a state at ``now_ns`` (node time) gets a frame: acquiring, and a period since the last one."""
        return self.acquiring and (self._next_ns is None or now_ns >= self._next_ns)

    def __call__(self, now: Time, simulation: PlantSimulation) -> None:
        if not self.due(now.nanoseconds):
            return
        self._next_ns = now.nanoseconds + self.period_ns
        try:
            self._jobs.put_nowait((now.to_msg(), simulation.orientation))
        except queue.Full:
            self.dropped += 1
            return
        self.frames += 1

    def _render_loop(self) -> None:
        while (job := self._jobs.get()) is not None:
            stamp, orientation = job
            self._publish(stamp, orientation)

    def _publish(self, stamp, orientation: Rotation) -> None:
        image = Image(height=self._info.height, width=self._info.width, encoding=self.camera.encoding,
                      is_bigendian=0, step=self._step_bytes)
        image.header.frame_id = self._info.header.frame_id
        image.header.stamp = stamp
        image.data = np.ascontiguousarray(self.camera.render(orientation)).tobytes()
        self._info.header.stamp = stamp
        self._image_pub.publish(image)
        self._info_pub.publish(self._info)

    def close(self) -> None:
        """Render what is queued, then stop the worker (before the node is destroyed)."""
        self._jobs.put(None)
        self._worker.join(timeout=5.0)
