"""Node ``plant_sim``: the simulated eye in the node graph (``ros2 run eye_plant_sim plant_sim``).

Subscribes ``eye/motor_states`` (sensor_msgs/JointState from the driver: positions in rad, joint
names the muscles MR, LR, SR, IR, SO, IO — or tendon_1, tendon_2 for Nori's eye; in lockstep
``eye/motor_motion``, the emulated spindles' motion, instead), advances
:class:`eye_plant_sim.simulation.PlantSimulation` at the physics step and publishes, stamped with
the time the state is at (whole physics steps):

- ``eye/orientation`` geometry_msgs/QuaternionStamped: the eye frame in frame_id ``head``;
- ``eye/angles`` sensor_msgs/JointState: Fick angles (rad; horizontal + left, vertical + up,
  torsion + extorsion of the right eye, :mod:`eye_description.frames`) named eye_horizontal,
  eye_vertical, eye_torsion — the URDF's joint names, so robot_state_publisher can take it;
- ``eye/cable_tensions`` sensor_msgs/JointState: effort = tension (N) per cable (six-cable model);
- ``/diagnostics`` once a wall second: the model, cable path and pulleys it simulates, accepted and
  dropped samples per reason, and the timing below.

**Two ways to run** (``lockstep``, fixed at start):

- **Real time** (default; the hardware profile's digital twin). At ``publish_rate_hz`` of the
  host's clock the simulation advances to the node's clock minus ``input_delay_s`` (80 ms: the
  motor reports for the time it integrates have then nearly always arrived, so the spindle
  angles are interpolated between reports rather than extrapolated past the newest; the fake
  motors' load is then the tension of up to 80 ms ago, which changes the lowest tension of a
  replayed saccade by at most 0.01 N). Diagnostics report the publishing rate, the physics steps
  per wall second and the camera's frames against their configured rates (WARN below ``rate_warn_fraction``, ERROR below
  ``rate_error_fraction``), with their worst gaps, and the **input gaps**: ticks that integrated
  past the newest motor report (it came later than ``input_delay_s``), with the worst lateness.
- **Lockstep** (the sim profile and ``make demo``): the plant owns ``/clock`` and advances one
  tick of ``1 / publish_rate_hz`` only when the inputs for it have arrived — the driver's
  ``eye/motor_motion`` for that tick (the fake spindles' angles each 1 ms), the gates' releases,
  and the frame consumers' acknowledgements
  (:mod:`eye_plant_sim.lockstep` documents the handshake). It publishes, per tick,
  ``eye/motor_step`` (sensor_msgs/JointState, stamped with the time the motors must advance to,
  effort = load torque on each motor shaft, N·m: tension × spindle radius) and, at
  ``clock_rate_hz`` of simulated time (50 Hz: every sim-time node wakes for each), ``/clock``.
  ``real_time_factor`` caps simulated seconds per wall second; diagnostics report the factor
  achieved and what the steps waited for, and an ERROR when an input has been missing for over
  :data:`STALL_ERROR_S`.

Bad samples (NaN or inf, a wrong number of joints, unknown names, a stamp earlier than the last
accepted one) are logged (throttled), counted and dropped; the node keeps the last good command.

Parameters: ``model`` (six-cable | nori-push-pull | nori-pull-only), ``cable_path`` (wrapped |
straight), ``pulleys`` (none | fixed | active: the rectus cable routing), ``robot_file`` (a calibration
overlay: the simulated plant is that robot, not the nominal one; issue 11), ``integrator`` (rkmk4 |
reference), ``physics_rate_hz``, ``publish_rate_hz``,
``input_delay_s``, ``lockstep``, ``lockstep_gates``, ``lockstep_frame_consumers``,
``real_time_factor``, ``clock_rate_hz``, the rate thresholds, and the synthetic eye camera's ``camera_rate_hz``
(0: off), ``camera_noise_sigma``, ``camera_blur_px``, ``camera_supersample``,
``camera_encoding``, ``camera_seed``, ``camera_acquiring``. The model, path, pulleys, integrator, rates of physics
and publishing, the lockstep settings and the camera are fixed at start; ``input_delay_s``, ``real_time_factor``
and ``camera_acquiring`` (the camera's acquisition stopped and started) may be changed at run time.

With ``head:=free`` the eye rides a head on its neck (paper 001 eqs 2–7, :mod:`eye_plant_sim.head`),
driven by ``head/torque`` (geometry_msgs/WrenchStamped) and published on ``head/orientation``; with
``imus:=true`` the eye's and the head's IMUs publish ``eye/imu`` and ``head/imu`` (sensor_msgs/Imu):
:mod:`eye_plant_sim.head_publisher`. Parameters ``head``, ``imus``, ``imu_seed``, ``head_torque_gate``,
``head_max_torque_n_m``. By default (fixed head, no IMUs) none of it runs.

With the camera on, ``eye_camera/image_raw`` (sensor_msgs/Image) and ``eye_camera/camera_info``
(sensor_msgs/CameraInfo) carry the frame rendered from the orientation of the tick they are
stamped with (:mod:`eye_plant_sim.camera_publisher`); sensor-data QoS, reliable in lockstep.

Extra publishers (e.g. the synthetic eye camera) attach with :meth:`PlantSimNode.add_state_listener`:
each listener is called after every publish with ``(stamp, simulation)``.
"""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Callable

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import QuaternionStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.time import Time
from rosgraph_msgs.msg import Clock as ClockMessage
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from eye_description.description import PULLEY_MODELS, with_pulleys
from eye_description.diagnostics import RateLog, declare_rate_thresholds, status
from eye_description.frames import HEAD_FRAME, MUSCLES
from eye_description.head import load_head
from eye_description.node_main import spin_node
from eye_description.parameters import declare, declare_string_array
from eye_description.rate_monitor import ERROR, OK, WARN, RateMonitor, RateReport

from . import lockstep as ls
from .cables import PATH_MODELS
from .camera_publisher import EyeCameraPublisher
from .eye_camera import ENCODINGS, EyeCamera
from .head import HeadModel
from .head_publisher import HEAD_TORQUE_TOPIC, MovingHeadPublisher
from .moving_head import HEAD_MODES
from .robot import load_robot_description
from .simulation import ANGLE_NAMES, INTEGRATORS, PLANT_MODELS, PlantSimulation

StateListener = Callable[[Time, PlantSimulation], None]

#: Wall seconds an input may be missing before a lockstep step reports ERROR (and logs it).
STALL_ERROR_S = 2.0
#: Wall seconds after which a lockstep step request, and the state it answers, are sent again
#: (a node that joined late, or a message lost on the way).
RESEND_AFTER_S = 0.5


class PlantSimNode(Node):
    def __init__(self, **kwargs):
        super().__init__("plant_sim", **kwargs)
        settings = self._declare_parameters()
        self.add_on_set_parameters_callback(self._on_set_parameters)

        #: What the simulated eye is, on /diagnostics (eye-analyze reads the routing from a bag by it).
        self._model_values = {"model": settings.model, "cable_path": settings.cable_path,
                              "pulleys": settings.pulleys}
        self._tick_s = 1.0 / settings.publish_rate_hz
        steps_per_tick = settings.physics_rate_hz / settings.publish_rate_hz
        description = with_pulleys(load_robot_description(settings.robot_file or None, path=settings.cable_path),
                                  settings.pulleys)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.lockstep: ls.Lockstep | None = None
        if self._lockstep_on:
            if abs(steps_per_tick - round(steps_per_tick)) > 1e-9 or 1e9 * self._tick_s != round(1e9 * self._tick_s):
                raise ValueError(f"lockstep needs a whole number of physics steps per tick and a tick of whole ns: "
                                 f"physics_rate_hz {settings.physics_rate_hz:g} / publish_rate_hz "
                                 f"{settings.publish_rate_hz:g}")
            self._steps_per_tick = int(round(steps_per_tick))
            head_gate = (HEAD_TORQUE_TOPIC,) if settings.head["free"] and settings.head["gate"] else ()
            self.lockstep = ls.Lockstep(int(round(1e9 * self._tick_s)), ls.names(settings.gates) + head_gate,
                                        ls.names(settings.consumers), self.get_parameter("real_time_factor").value)
        start_s = 0.0 if self._lockstep_on else self.get_clock().now().nanoseconds * 1e-9
        self.simulation = PlantSimulation(description, model=settings.model, cable_path=settings.cable_path,
                                          integrator=settings.integrator, physics_dt_s=1.0 / settings.physics_rate_hz,
                                          start_time_s=start_s)
        self._listeners: list[StateListener] = []
        self._steps = 0
        self._wall_start_s = self._wall_s()
        self._sim_at_report = (self._wall_start_s, 0)
        self._rate_log = RateLog(self)
        self._rate_thresholds = (settings.warn_fraction, settings.error_fraction)
        self._physics_rate_hz = settings.physics_rate_hz
        self._physics_at_report = (self._wall_start_s, 0)
        thresholds = dict(warn_fraction=settings.warn_fraction, error_fraction=settings.error_fraction)
        self._publish_rate = RateMonitor("publishing", settings.publish_rate_hz, **thresholds)
        self._camera_rate = (RateMonitor("camera", settings.camera_rate_hz, **thresholds)
                             if settings.camera_rate_hz > 0.0 else None)
        #: Real time: ticks that integrated past the newest motor report, and the worst lateness, s.
        self.input_gaps = 0
        self._worst_input_gap_s = 0.0

        self._create_topics(description, settings)
        self.get_logger().info(
            f"plant_sim: model {settings.model}, {settings.cable_path} cables, {settings.integrator} at "
            f"{settings.physics_rate_hz:g} Hz, joints {list(self.simulation.joint_names)}, "
            + (f"lockstep on /clock, {1e3 * self._tick_s:g} ms ticks, gates {list(self.lockstep.gates)}, "
               f"frame consumers {list(self.lockstep.frame_consumers)}" if self.lockstep is not None
               else f"real time, publishing at {settings.publish_rate_hz:g} Hz")
            + (f", eye camera at {settings.camera_rate_hz:g} Hz" if self.camera else ""))

    def _declare_parameters(self) -> SimpleNamespace:
        """Declare every parameter (descriptors and ranges); the values fixed at start, checked."""
        p = lambda *args, **kw: declare(self, *args, **kw)
        model = p("model", "six-cable", f"Plant model, one of {list(PLANT_MODELS)}; fixed at start.", read_only=True)
        cable_path = p("cable_path", "wrapped", f"Cable path of the six-cable eye, one of {list(PATH_MODELS)}; "
                       "fixed at start.", read_only=True)
        pulleys = p("pulleys", "none", f"Rectus cable routing of the six-cable eye (the description's pulleys), one "
                    f"of {list(PULLEY_MODELS)}; fixed at start.", read_only=True)
        robot_file = p("robot_file", "", "The robot this plant is: a calibration overlay of the nominal description "
                       "(eye_description.calibration, e.g. from eye-sim perturb; empty: the nominal robot). Refused, "
                       "naming the field, if six taut cables cannot hold primary position; fixed at start.",
                       read_only=True)
        integrator = p("integrator", "rkmk4", "rkmk4: fixed-step RKMK4 on SO(3); reference: DOP853 per tick (slow, "
                       f"for checks). One of {list(INTEGRATORS)}; fixed at start.", read_only=True)
        physics_rate_hz = p("physics_rate_hz", 1000.0, "Physics steps per simulated second; fixed at start.",
                            (50.0, 20000.0), read_only=True)
        publish_rate_hz = p("publish_rate_hz", 200.0, "Publishing (and simulation tick) rate, Hz; in lockstep, "
                            "the driver's cycle rate; fixed at start.", (1.0, 1000.0), read_only=True)
        self._lockstep_on = p("lockstep", False, "Own /clock and advance a tick only when its inputs have arrived "
                              "(the motor report, the gates, the frame consumers); fixed at start.", read_only=True)
        gates = declare_string_array(self, "lockstep_gates", "Lockstep: rosgraph_msgs/Clock topics on which "
                                     "experiment scripts release simulated time; each must have released a tick "
                                     "before it is taken.", read_only=True)
        consumers = declare_string_array(self, "lockstep_frame_consumers", "Lockstep: rosgraph_msgs/Clock topics on "
                                         "which camera consumers report the stamp of each frame they have "
                                         "processed; a new frame waits for them.", read_only=True)
        p("real_time_factor", 1.0, "Lockstep: the most simulated seconds per wall-clock second (the graph may run "
          "slower, never faster).", (0.01, 100.0))
        clock_rate_hz = p("clock_rate_hz", 50.0, "Lockstep: /clock messages per simulated second (each carries the "
                          "time of the tick it is sent at; every sim-time node wakes for it); fixed at start.",
                          (1.0, 1000.0), read_only=True)
        p("input_delay_s", 0.08, "Real time: the simulated state runs this far behind the clock, s, so that the "
          "motor reports for the time it integrates have (nearly always) arrived: they are interpolated, not "
          "extrapolated.", (0.0, 0.2))
        camera_rate_hz = p("camera_rate_hz", 30.0, "Synthetic eye camera frames per second of node time on "
                           "eye_camera/image_raw (0: off); fixed at start.", (0.0, 120.0), read_only=True)
        p("camera_acquiring", True, "Whether the synthetic eye camera takes frames (false: acquisition stopped, as "
          "a camera's AcquisitionStop: no renders, no frames for the vision node; e.g. a calibration between the "
          "settled windows it reads). May be changed at run time; a frame is due at the first tick after a start.")
        noise = p("camera_noise_sigma", 2.0, "Camera read noise, grey levels (std); fixed at start.", (0.0, 50.0),
                  read_only=True)
        blur = p("camera_blur_px", 0.7, "Camera optical blur, Gaussian sigma in px (0: none); fixed at start.",
                 (0.0, 10.0), read_only=True)
        supersample = p("camera_supersample", 1, "Rays per pixel side of the camera renderer (the cost grows with "
                        "its square; README, Measured); fixed at start.", (1, 4), read_only=True)
        encoding = p("camera_encoding", "mono8", f"Camera image encoding, one of {list(ENCODINGS)}; fixed at start.",
                     read_only=True)
        seed = p("camera_seed", 0, "Seed of the camera's read noise (a run is repeatable); fixed at start.",
                 (0, 2**31 - 1), read_only=True)
        head_options = self._declare_head_parameters()
        warn_fraction, error_fraction = declare_rate_thresholds(self)
        for name, value, choices in (("model", model, PLANT_MODELS), ("cable_path", cable_path, PATH_MODELS),
                                     ("pulleys", pulleys, PULLEY_MODELS),
                                     ("integrator", integrator, INTEGRATORS), ("camera_encoding", encoding, ENCODINGS)):
            if value not in choices:
                raise ValueError(f"parameter {name} must be one of {list(choices)}, got {value!r}")
        return SimpleNamespace(model=model, cable_path=cable_path, pulleys=pulleys, robot_file=robot_file,
                               integrator=integrator,
                               physics_rate_hz=physics_rate_hz, publish_rate_hz=publish_rate_hz, gates=gates,
                               consumers=consumers, clock_rate_hz=clock_rate_hz, camera_rate_hz=camera_rate_hz,
                               noise=noise, blur=blur, supersample=supersample, encoding=encoding, seed=seed,
                               warn_fraction=warn_fraction, error_fraction=error_fraction, head=head_options)

    def _create_topics(self, description, settings: SimpleNamespace) -> None:
        """The subscriptions, publishers, the eye camera and the timers of the chosen mode."""
        if self._lockstep_on:
            self.create_subscription(JointTrajectory, "eye/motor_motion", self._on_motor_motion, 10)
        else:
            self.create_subscription(JointState, "eye/motor_states", self._on_motor_states, 10)
        self._orientation_pub = self.create_publisher(QuaternionStamped, "eye/orientation", 10)
        self._angles_pub = self.create_publisher(JointState, "eye/angles", 10)
        self._tensions_pub = self.create_publisher(JointState, "eye/cable_tensions", 10)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.camera = None
        if settings.camera_rate_hz > 0.0:
            camera = EyeCamera(description.camera, description.panel, noise_sigma=settings.noise,
                               blur_px=settings.blur, encoding=settings.encoding, seed=settings.seed,
                               supersample=settings.supersample)
            self.camera = EyeCameraPublisher(self, camera, settings.camera_rate_hz, lockstep=self._lockstep_on)
            self.camera.acquiring = self.get_parameter("camera_acquiring").value
            self.add_state_listener(self.camera)
        self.head_io = self._attach_moving_head(settings.head)
        if self.lockstep is not None:
            self._clock_pub = self.create_publisher(ClockMessage, "/clock", 10)
            self._step_pub = self.create_publisher(JointState, "eye/motor_step", 10)
            for gate in ls.names(settings.gates):
                self.create_subscription(ClockMessage, gate, lambda m, g=gate: self._on_release(g, m), 10)
            for consumer in self.lockstep.frame_consumers:
                self.create_subscription(ClockMessage, consumer, lambda m, c=consumer: self._on_frame_done(c, m), 10)
            self._requested_wall_s = -math.inf
            self._stall_logged_s = -math.inf
            self._clock_period_ns = int(round(1e9 / settings.clock_rate_hz))
            self._clock_sent_ns: int | None = None
            self._pace_timer = None
            # Steps follow their inputs at once; this timer only re-sends a request nobody answered and logs stalls.
            self.create_timer(RESEND_AFTER_S / 5, self._lockstep_step, clock=self._steady)
        else:
            self.create_timer(self._tick_s, self._tick, clock=self._steady)
        self.create_timer(1.0, self._publish_diagnostics, clock=self._steady)

    # -- the eye on a moving head, and its IMUs (eye_plant_sim.head_publisher) -------------------------------
    def _declare_head_parameters(self) -> dict:
        p = lambda *args, **kw: declare(self, *args, **kw)
        head = p("head", "fixed", f"The head: one of {list(HEAD_MODES)} (free: on its neck, driven by head/torque; "
                 "paper 001 eqs 2-7); fixed at start.", read_only=True)
        if head not in HEAD_MODES:
            raise ValueError(f"parameter head must be one of {list(HEAD_MODES)}, got {head!r}")
        imus = p("imus", False, "Simulate the eye's and the head's IMUs (eye/imu, head/imu; the description's "
                 "head.yaml); fixed at start.", read_only=True)
        limit = load_head().head.max_torque_n_m
        return {"free": head == "free", "imus": imus,
                "seed": p("imu_seed", 0, "Seed of the IMUs' errors and noise (a run is repeatable); fixed at start.",
                          (0, 2**31 - 2), read_only=True),
                "gate": p("head_torque_gate", False, "Lockstep: head/torque is a gate (its source sends one torque "
                          "per tick, and each tick waits for its own); fixed at start.", read_only=True),
                "max_torque": p("head_max_torque_n_m", limit, "Applied head torques above this magnitude are "
                                "clamped to it and counted, N*m; fixed at start.", (0.0, 1000.0), read_only=True)}

    def _attach_moving_head(self, options: dict) -> MovingHeadPublisher | None:
        """The moving head and IMUs when asked for (the six-cable eye); None leaves today's plant untouched."""
        if not (options["free"] or options["imus"]):
            return None
        described = load_head()
        head = HeadModel.from_spec(described.head, max_torque_n_m=options["max_torque"]) if options["free"] else None
        moving = self.simulation.enable_moving_head(head, described.imu if options["imus"] else None, options["seed"])
        release = None
        if self.lockstep is not None and HEAD_TORQUE_TOPIC in self.lockstep.gates:
            release = self._on_head_torque
        publisher = MovingHeadPublisher(self, moving, lambda: self._now().nanoseconds, release)
        self.add_state_listener(publisher)
        return publisher

    def _on_head_torque(self, stamp_ns: int) -> None:
        """Lockstep: a torque stamped ``stamp_ns`` releases the tick that starts then."""
        self.lockstep.release(HEAD_TORQUE_TOPIC, stamp_ns + self.lockstep.step_ns)
        self._lockstep_step()

    # -- parameters and time -----------------------------------------------------------------------------
    def _on_set_parameters(self, parameters) -> SetParametersResult:
        for parameter in parameters:
            if parameter.name == "real_time_factor" and self.lockstep is not None:
                self.lockstep.max_real_time_factor = float(parameter.value)
            elif parameter.name == "camera_acquiring" and self.camera is not None:
                if parameter.value and not self.camera.acquiring and self._camera_rate is not None:
                    self._camera_rate.restart()   # the pause is not a gap in the frames
                self.camera.acquiring = bool(parameter.value)
        return SetParametersResult(successful=True)

    def _wall_s(self) -> float:
        return self._steady.now().nanoseconds * 1e-9

    def _now(self) -> Time:
        if self.lockstep is not None:
            return Time(nanoseconds=self.lockstep.time_ns, clock_type=ClockType.ROS_TIME)
        return self.get_clock().now()

    # -- callbacks -------------------------------------------------------------------------------------------
    def _on_motor_states(self, msg: JointState) -> None:
        """Real time: a motor report of the driver, kept for the interpolation of the spindle angles."""
        stamped = msg.header.stamp.sec or msg.header.stamp.nanosec
        stamp_ns = Time.from_msg(msg.header.stamp).nanoseconds if stamped else self._now().nanoseconds
        self._apply(msg.name, msg.position, stamp_ns, msg.velocity, "eye/motor_states")

    def _apply(self, names, positions, stamp_ns: int, velocities, topic: str) -> bool:
        problem = self.simulation.apply_motor_state(names, positions, stamp_ns * 1e-9, velocities)
        if problem is not None:
            self.get_logger().warn(f"dropped {topic} sample ({problem}); "
                                   f"{self.simulation.counters.dropped_total} dropped so far",
                                   throttle_duration_sec=1.0)
        return problem is None

    def _on_motor_motion(self, msg: JointTrajectory) -> None:
        """Lockstep: the emulated spindles' motion over the step asked for; integrate the eye through it."""
        lockstep = self.lockstep
        start_ns = Time.from_msg(msg.header.stamp).nanoseconds
        points = list(msg.points)
        times = [start_ns + Duration.from_msg(p.time_from_start).nanoseconds for p in points]
        if start_ns != lockstep.time_ns or not points or times[-1] != lockstep.awaiting_ns:
            return  # a motion re-sent, or of a step not asked for: the tick it answers is done
        # The six-cable eye is driven by every control period's angles; the kinematic two-tendon eye by
        # the tendon velocity over the whole step (from the last sample).
        used = zip(times, points) if self.simulation.tensions_n is not None else [(times[-1], points[-1])]
        if not all(self._apply(msg.joint_names, p.positions, t, p.velocities, "eye/motor_motion") for t, p in used):
            return
        lockstep.report(times[-1])
        self.simulation.step(self._steps_per_tick)
        self._steps += self._steps_per_tick
        now = self._now()
        if self.camera is not None and self.camera.due(now.nanoseconds):
            lockstep.frame_published(now.nanoseconds)   # the frame the listener below takes
        self._lockstep_step()      # the motors can start on the next tick while this one is published
        self._publish_state(now)

    def _on_release(self, gate: str, msg: ClockMessage) -> None:
        self.lockstep.release(gate, Time.from_msg(msg.clock).nanoseconds)
        self._lockstep_step()

    def _on_frame_done(self, consumer: str, msg: ClockMessage) -> None:
        self.lockstep.frame_done(consumer, Time.from_msg(msg.clock).nanoseconds)
        self._lockstep_step()

    def _lockstep_step(self) -> None:
        """Ask for the next tick if nothing holds it up; re-send a request nobody answered."""
        wall = self._wall_s()
        lockstep = self.lockstep
        frame_due = self.camera is not None and self.camera.due(lockstep.next_ns)
        cause = lockstep.blocker(wall, frame_due)
        if cause is None:
            self._request(lockstep.request(wall), wall)
            return
        waiting = lockstep.waiting_since(wall)
        if waiting is not None and waiting[1] > STALL_ERROR_S and wall - self._stall_logged_s > STALL_ERROR_S:
            self._stall_logged_s = wall
            # As in the diagnostics: a gate (an experiment script) may hold time on purpose; a missing input may not.
            # (Two calls: rclpy refuses one call site logging at two severities.)
            stall = (f"lockstep: the step to t = {lockstep.next_ns * 1e-9:.3f} s has waited {waiting[1]:.1f} s "
                     f"for {cause}")
            if cause in lockstep.gates:
                self.get_logger().warning(stall)
            else:
                self.get_logger().error(stall)
        if cause == ls.DRIVER and wall - self._requested_wall_s > RESEND_AFTER_S:
            self._request(lockstep.awaiting_ns, wall)
        elif cause == ls.REAL_TIME and self._pace_timer is None:
            self._pace_timer = self.create_timer(max(lockstep.real_time_due_s() - wall, 1e-4), self._on_pace,
                                                 clock=self._steady)

    def _on_pace(self) -> None:
        """The real-time-factor cap allows the next step now."""
        self.destroy_timer(self._pace_timer)
        self._pace_timer = None
        self._lockstep_step()

    def _request(self, step_ns: int, wall_s: float) -> None:
        """Publish ``/clock`` and the motors' step to ``step_ns``, with the loads of the present state."""
        self._requested_wall_s = wall_s
        stamp = Time(nanoseconds=step_ns, clock_type=ClockType.ROS_TIME).to_msg()
        if self._clock_sent_ns is None or step_ns - self._clock_sent_ns >= self._clock_period_ns:
            self._clock_sent_ns = step_ns
            self._clock_pub.publish(ClockMessage(clock=stamp))
        step = JointState(name=list(self.simulation.joint_names))
        step.header.stamp = stamp
        tensions = self.simulation.tensions_n
        step.effort = ([0.0] * len(step.name) if tensions is None
                       else (tensions * self.simulation.eye.spindle_radius_m).tolist())
        self._step_pub.publish(step)

    def _tick(self) -> None:
        """Real time: advance to the clock minus the input delay and publish."""
        now = self.get_clock().now()
        simulation = self.simulation
        steps = simulation.advance(now.nanoseconds * 1e-9 - self.get_parameter("input_delay_s").value)
        if steps == 0:
            return                    # less than a physics step since the last tick: no new state
        self._steps += steps
        newest = simulation.newest_report_s
        if simulation.tensions_n is not None and newest is not None and simulation.time_s > newest + 1e-9:
            self.input_gaps += 1
            self._worst_input_gap_s = max(self._worst_input_gap_s, simulation.time_s - newest)
        # Stamped with the time the state is at (a whole number of physics steps, up to one step
        # before now): a velocity from two samples 5 ms apart is then not off by up to 20 %.
        self._publish_state(Time(nanoseconds=int(round(simulation.time_s * 1e9)), clock_type=now.clock_type))
        self._publish_rate.tick(self._wall_s())

    def add_state_listener(self, listener: StateListener) -> None:
        """Call ``listener(stamp, simulation)`` after each publish (e.g. a camera renderer)."""
        self._listeners.append(listener)

    def _publish_state(self, now: Time) -> None:
        stamp = now.to_msg()
        orientation = QuaternionStamped()
        orientation.header.stamp, orientation.header.frame_id = stamp, HEAD_FRAME
        x, y, z, w = self.simulation.quaternion_xyzw.tolist()
        orientation.quaternion.x, orientation.quaternion.y, orientation.quaternion.z, orientation.quaternion.w = x, y, z, w
        self._orientation_pub.publish(orientation)
        angles = JointState()
        angles.header.stamp = stamp
        angles.name = list(ANGLE_NAMES)
        angles.position = self.simulation.fick_angles_rad.tolist()
        self._angles_pub.publish(angles)
        if self.simulation.tensions_n is not None:
            tensions = JointState()
            tensions.header.stamp = stamp
            tensions.name = list(MUSCLES)
            tensions.effort = self.simulation.tensions_n.tolist()
            self._tensions_pub.publish(tensions)
        frames = self.camera.frames if self.camera is not None else 0
        for listener in self._listeners:
            listener(now, self.simulation)
        if self.lockstep is None and self.camera is not None and self.camera.frames > frames:
            self._camera_rate.tick(self._wall_s())

    # -- diagnostics -----------------------------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        wall = self._wall_s()
        counters = self.simulation.counters
        values = {**self._model_values, "accepted": counters.accepted, **{f"dropped_{k}": v for k, v in counters.dropped.items()},
                  "physics_steps": self._steps, "camera_frames": self.camera.frames if self.camera else 0,
                  "simulated_time_s": f"{self.simulation.time_s:.3f}",
                  "min_tension_n": "" if self.simulation.tensions_n is None
                  else f"{float(self.simulation.tensions_n.min()):.3f}"}
        level, problems = OK, []
        if counters.dropped_total:
            level = WARN
            problems.append(f"{counters.dropped_total} motor-state samples dropped")
        if self.head_io is not None:
            values.update(self.head_io.diagnostic_values())
            head_counters = self.head_io.moving.counters
            if head_counters.dropped_total or head_counters.clamped:
                level = max(level, WARN)
                problems.append(f"head torques: {head_counters.dropped_total} dropped, {head_counters.clamped} clamped")
        if self.lockstep is None:
            publishing = self._publish_rate.report(wall)
            reports = [publishing, self._physics_report(wall, publishing)] + (
                [self._camera_rate.report(wall)] if self._camera_rate and self.camera.acquiring else [])
            rate_level, behind, rate_values = self._rate_log(reports, wall)
            values.update(rate_values)
            values.update({"mode": "real time", "input_gaps": self.input_gaps,
                           "worst_input_gap_ms": f"{1e3 * self._worst_input_gap_s:.1f}",
                           "input_delay_ms": f"{1e3 * self.get_parameter('input_delay_s').value:.1f}",
                           "skipped_time_s": f"{self.simulation.skipped_s:.3f}"})
            level = max(level, rate_level)
            if behind:
                problems.append(behind)
            if self.input_gaps:
                level = max(level, WARN)
                problems.append(f"{self.input_gaps} ticks ran past the newest motor report (worst "
                                f"{1e3 * self._worst_input_gap_s:.0f} ms late)")
            if self.simulation.skipped_s:
                level = ERROR
                problems.append(f"{self.simulation.skipped_s:.3f} s of simulated time skipped (the host fell "
                                f"more than 0.25 s behind)")
        else:
            values.update(self._lockstep_values(wall))
            waiting = self.lockstep.waiting_since(wall)
            if waiting is not None and waiting[1] > STALL_ERROR_S:
                # A gate is an experiment script, which may hold time on purpose; a missing motor report
                # or frame acknowledgement stops the simulation.
                level = max(level, WARN if waiting[0] in self.lockstep.gates else ERROR)
                problems.append(f"lockstep stalled {waiting[1]:.1f} s waiting for {waiting[0]}")
        message = "; ".join(problems) or "ok"
        array = DiagnosticArray(status=[status("plant_sim", "simulated_eye", level, message,
                                               {k: str(v) for k, v in values.items()})])
        array.header.stamp = self._now().to_msg()
        self._diagnostics_pub.publish(array)

    def _physics_report(self, wall: float, publishing) -> RateReport:
        """Physics steps per wall second since the last report against ``physics_rate_hz`` (the steps run in
        the publishing ticks, in bursts: their worst gap is the ticks')."""
        wall0, steps0 = self._physics_at_report
        self._physics_at_report = (wall, self._steps)
        window = max(wall - wall0, 1e-9)
        return RateReport.judged("physics", self._physics_rate_hz, (self._steps - steps0) / window,
                                 publishing.worst_gap_s, 0, self._steps - steps0, window, *self._rate_thresholds)

    def _lockstep_values(self, wall: float) -> dict[str, str]:
        """The real-time factor since the last report and the shares of wall time each input held the steps."""
        wall0, sim0 = self._sim_at_report
        self._sim_at_report = (wall, self.lockstep.time_ns)
        elapsed = max(wall - wall0, 1e-9)
        values = {"mode": "lockstep", "real_time_factor": f"{(self.lockstep.time_ns - sim0) * 1e-9 / elapsed:.3f}",
                  "real_time_factor_cap": f"{self.lockstep.max_real_time_factor:g}"}
        for cause, seconds in sorted(self.lockstep.take_waits(wall).items()):
            values[f"waited_for {cause}"] = f"{seconds / elapsed:.3f}"
        return values


    def close(self) -> None:
        """Stop the camera's worker (its queued frames published first)."""
        if self.camera is not None:
            self.camera.close()


def main(args=None) -> int:
    """Run the node until Ctrl-C (SIGINT), SIGTERM or an external shutdown (:func:`spin_node`)."""
    return spin_node(PlantSimNode, name="plant_sim", args=args, close=PlantSimNode.close)


if __name__ == "__main__":
    raise SystemExit(main())
