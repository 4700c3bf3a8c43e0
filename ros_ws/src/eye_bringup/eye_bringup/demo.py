"""``eye-demo`` (``make demo``): the simulated hardware-in-the-loop demo, recorded and analysed.

Two runs of the ``sim`` graph (:mod:`eye_bringup.graph`, one process per node), each recorded
to a rosbag2 bag by the graph's ``recorder`` and analysed by :mod:`eye_bringup.analysis`:

1. **Six-cable eye.** planner → driver (fake XM430 bus, loaded by the plant's cable tensions) →
   plant → eye camera → torsion estimator.

   - A saccade programme: ``--saccades`` random Listing's-law targets, a random walk with
     amplitudes of 5–40° within ±30° of primary position, each end a feasible no-slack
     equilibrium, published on ``eye/target`` for the ``saccade_planner`` node. The next
     target follows once the plan's predicted duration plus :data:`SETTLE_S` has passed.
   - A closed motor path: the motors go through the inverse-statics commands of four gazes
     (a square of ±``--loop-deg``) and back to their start, ``--loop-cycles`` times, as
     ``eye/motor_trajectory`` plans for the driver. An elastic plant with every cable taut
     returns to the same orientation for the same motor positions; the demo reports the
     orientation's return error after each loop, and the vision estimate beside the truth.
2. **Nori's two-tendon eye** (paper 000): the plant runs the pull-only model (22), the driver
   holds two fake motors, and the motors follow the position paths (34) ``--cycles`` times and
   (35) ``--inverse-cycles`` times with amplitude θ̄ = ``--amplitude-deg``. After each cycle
   the eye rests for :data:`REST_S` and the torsion measured from the camera is set against
   the plant's truth. Its bus cycle and lockstep tick run at ``nori_cycle_hz`` (:class:`DemoOptions`).

The programmes themselves (the walk's targets, the closed motor path, Nori's paths) are pure
functions: :func:`eye_controller.targets.saccade_walk` and :mod:`eye_bringup.demo_programmes`.

3. **The eye on a moving head** (issue 13), in process beside the two graphs (no graph: a lockstep
   sim_head graph with the camera, fusion and the VOR runs far slower than real time here), on the
   robot that differs from the models (stiffer cables, heavier globe, the BMI088s' drawn errors), the
   head swinging ``--head-deg`` at 1 Hz on its neck: the orientation benchmark of
   :func:`eye_vision.fusion_experiment.fusion_experiment` over ``--head-s`` (saccades and fixations;
   gyro-only, vision-only and fused RMS against the plant's truth) and the VOR of
   :func:`eye_controller.vor.vor_experiment` at 1 Hz over one cycle (gain and phase).

4. **A robot that is not its model** (issue 11): the ``sim`` graph again (no camera), its plant a seeded
   perturbed robot (``eye-sim perturb --seed`` ``--mismatch-seed``, the issue's default magnitudes)
   and its planner the nominal one. Saccades around the corners of a rectangle of ±``--mismatch-gaze-deg``
   (horizontal) by ±2/3 of that (vertical), the first ``--mismatch-targets`` of them: one round **before** (the planner's correction and adaptation
   off, by parameter), then ``--mismatch-rounds`` rounds with both on (**adaptation**: the primary
   saccade's miss per trial, and the corrective saccades). The analysis's ``closed_loop`` section
   shows the phases side by side. Meanwhile (unless ``--no-mismatch-calibrate``) the robot is
   calibrated through DDS, in a process and DDS domain of its own (:func:`calibrate_mismatched`:
   ``eye-calibrate-graph``'s conductor and fit on the sim graph whose plant is that robot, the currents from the
   fake bus and the orientations from the vision node; a demo-sized posture set, :data:`DEMO_CALIBRATION_POSTURES`,
   and the static fit alone); with ``--mismatch-calibration FILE`` a calibration made elsewhere stands in for it.
   Then the same round runs once more on the same graph, its planner given that calibration at run time (its
   ``calibration_file``; the graph holds simulated time while the calibration is made): **after calibration**,
   correction and adaptation off, in the same bag and report. The summary line sets before,
   adaptation and after calibration side by side.

All graphs run in lockstep (:mod:`eye_plant_sim.lockstep`): the demo's conductor is a gate of
the plant, so the figures are those of simulated time on any machine, however slow or loaded;
``--real-time`` runs them on the host's clock instead, and the analysis then says whether any
node fell behind (its ``timing`` section and banner).

Prints where the bags and reports are and the eight-line summary (the analysis's main sequence,
Listing's plane, final error, slack, vision error, timing; the moving head's fused orientation and
VOR), each node's CPU seconds per second
and the real-time factor, and writes ``demo.json`` with every figure. Everything is on real DDS
with real bags; nothing is mocked.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import functools
import datetime
import json
import math
import multiprocessing
import os
import sys
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import rclpy
from builtin_interfaces.msg import Time as TimeMessage
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import QuaternionStamped
from rcl_interfaces.srv import SetParameters
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden
from rosgraph_msgs.msg import Clock as ClockMessage
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import JointState
from tqdm import tqdm
from trajectory_msgs.msg import JointTrajectory

from eye_bringup.demo_programmes import closed_loop_knots, nori_cycle_knots
from eye_bringup.graph import GraphRunner, Profile, load_profile
from eye_bringup.recorder_node import DEFAULT_EXCLUDE
from eye_bringup.ros_interop import DDS_MATCH_SETTLE_S
from eye_calibration.fit import CalibrationError
from eye_calibration.postures import PostureSetConfig
from eye_controller.execution import SETTLE_S as BATCH_SETTLE_S
from eye_controller.planner import PlannerConfig
from eye_controller.plant_models import EQUILIBRIUM_MARGIN_N, PlantModels
from eye_controller.saccade_planner_node import LOCKSTEP_START_DELAY_S
from eye_controller.targets import TorsionRule, direction_from_angles, saccade_walk
from eye_description.description import load_description
from eye_description.frames import HEAD_FRAME, MUSCLES, torsion_from_listing
from eye_description.messages import joint_trajectory
from eye_description.node_main import make_executor

#: Rest after each saccade's predicted end before the next target, s: ``eye-plan batch``'s, so that
#: both read the final orientation as long after the plan's end.
SETTLE_S = BATCH_SETTLE_S
#: The eye counts as settled when it turns less than this over :data:`SETTLED_WINDOW_S` of plant time, rad.
SETTLED_ANGLE_RAD = math.radians(0.01)
SETTLED_WINDOW_S = 0.1
#: Rest of Nori's eye after each cycle, once its motors are back, before its torsion is read, s.
REST_S = 0.1
#: Truth samples kept to match vision estimates by stamp (5 s at the plant's 200 Hz).
TRUTH_HISTORY = 1000
#: Niceness of Nori's segment (its graph and analysis) in ``eye-demo``: it is done long before the six-cable graph
#: and the mismatched robot's calibration, which the demo's length waits for, and gives them its share of the cores.
NORI_NICENESS = 5
#: Tendon names of Nori's eye, as the plant's two-tendon model expects them.
NORI_JOINTS = ("tendon_1", "tendon_2")
#: The profile's planner node, and the eye's state it needs before it takes a target.
PLANNER_NODE = "saccade_planner"
PLANNER_STATE_TOPICS = ("/eye/orientation", "/eye/motor_states")
#: After the planner has subscribed to the eye's state, how long before simulated time is released, s. Whether the
#: plant's and the driver's writers have matched the planner's readers cannot be seen from here, and a state they
#: publish before they match is lost to the planner (volatile QoS), which then waits for it forever in lockstep:
#: :data:`DDS_MATCH_SETTLE_S` (0.5 s) was seen too short on a loaded host (the planner held a target, 0 plans).
PLANNER_MATCH_SETTLE_S = 2.0
#: Lockstep: the topic on which the conductor releases simulated time (a gate of the plant).
RELEASE_TOPIC = "eye_demo/sim_release"
#: The profile's recorder node (the sim profile's name for it).
RECORDER_NODE = "recorder"
#: Lockstep: simulated time between two looks at a waiting condition, s. The conductor keeps one
#: such chunk released ahead, and acts at the end of the chunk after the one its condition held in.
#: It releases time in whole chunks only, so the plant's tick (5 ms) must divide it.
CHUNK_S = 0.02
#: Lockstep: the longest the conductor waits, in wall seconds, for the data of a released time.
WALL_TIMEOUT_S = 120.0
#: Lockstep: wall seconds between two sends of the same release while the conductor waits.
RELEASE_RESEND_S = 0.5


# -- the conductor: the demo's own node in the graph ------------------------------------------------------

def _stamp_ns(message) -> int:
    return message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec


def _stamp_s(message) -> float:
    return 1e-9 * _stamp_ns(message)


def _rotation(message: QuaternionStamped) -> Rotation:
    q = message.quaternion
    return Rotation.from_quat([q.x, q.y, q.z, q.w])


class Conductor(Node):
    """Sends the experiment's targets and plans, and keeps the latest truth and vision estimates.

    In a lockstep graph (``lockstep``) the conductor is one of the plant's gates: simulated time
    passes only as far as it releases it on :data:`RELEASE_TOPIC`. It looks at a waiting
    condition every :data:`CHUNK_S` of simulated time, on the data up to that time, with the
    next chunk already released so the plant does not stop; once the condition holds, it acts
    at the end of that next chunk, with simulated time held there until its command is out
    (a target is answered by the planner's status). Every decision thus rests on data of known
    stamps, and every command has a known stamp: the run is the same whenever messages arrive.
    In real time the same calls wait on the host's clock.
    """

    def __init__(self, lockstep: bool = False, camera_period_s: float = 0.0):
        super().__init__("eye_demo")
        self.lockstep = lockstep
        #: The eye camera's frame period, s: a torsion check lets this much time (and a tick) pass,
        #: so that a frame of the resting eye is taken.
        self.camera_period_s = camera_period_s
        self.targets = self.create_publisher(QuaternionStamped, "eye/target", 10)
        self.trajectories = self.create_publisher(JointTrajectory, "eye/motor_trajectory", 10)
        self.statuses: list[DiagnosticStatus] = []
        #: How many of :attr:`statuses` the experiment has taken (:meth:`next_status`).
        self.statuses_taken = 0
        self.truth: QuaternionStamped | None = None
        self.vision: QuaternionStamped | None = None
        self.motor_states: JointState | None = None
        self._recent: list[QuaternionStamped] = []
        self._truth_by_stamp: dict[int, QuaternionStamped] = {}
        self._vision_by_stamp: dict[int, QuaternionStamped] = {}
        self.planner_ready = False
        #: Lockstep: simulated time released to the plant, and the time up to which truth and motor
        #: states have all arrived, ns.
        self.released_ns = 0
        self.reached_ns = 0
        self.create_subscription(DiagnosticStatus, "eye/planner/status", self.statuses.append, 10)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 10)
        self.create_subscription(QuaternionStamped, "eye/orientation", self._on_truth, 10)
        self.create_subscription(QuaternionStamped, "eye/vision/orientation", self._on_vision, 10)
        self.create_subscription(JointState, "eye/motor_states", self._on_motor_states, 10)
        if lockstep:
            self._release = self.create_publisher(ClockMessage, RELEASE_TOPIC, 10)
        self._parameter_clients: dict[str, object] = {}
        self._executor = make_executor()
        self._executor.add_node(self)

    def close(self) -> None:
        """Leave the executor and destroy the node."""
        self._executor.remove_node(self)
        self._executor.shutdown()
        self.destroy_node()

    def _on_truth(self, message):
        self._truth_by_stamp[_stamp_ns(message)] = message
        if len(self._truth_by_stamp) > TRUTH_HISTORY:
            del self._truth_by_stamp[next(iter(self._truth_by_stamp))]
        if self.truth is not None:
            self._recent.append(message)
            window_start = _stamp_s(message) - SETTLED_WINDOW_S
            while len(self._recent) > 2 and _stamp_s(self._recent[1]) <= window_start:
                self._recent.pop(0)
        self.truth = message

    def settled(self) -> bool:
        """The plant's eye has turned by less than SETTLED_ANGLE_RAD over the last SETTLED_WINDOW_S."""
        if len(self._recent) < 2 or _stamp_s(self._recent[-1]) - _stamp_s(self._recent[0]) < SETTLED_WINDOW_S:
            return False
        return (_rotation(self._recent[0]).inv() * _rotation(self._recent[-1])).magnitude() < SETTLED_ANGLE_RAD

    def _on_vision(self, message):
        self.vision = message
        self._vision_by_stamp[_stamp_ns(message)] = message
        if len(self._vision_by_stamp) > TRUTH_HISTORY:
            del self._vision_by_stamp[next(iter(self._vision_by_stamp))]

    def _on_motor_states(self, message):
        self.motor_states = message

    def _on_diagnostics(self, message: DiagnosticArray):
        for status in message.status:
            if status.name == "saccade_planner: counts":
                self.planner_ready = status.message == "ready"

    # -- waiting, on the host's clock or on released simulated time ---------------------------------
    def _spin(self, condition: Callable[[], bool], timeout_s: float, what: str) -> None:
        """Process messages until ``condition`` holds (no more simulated time released); wall timeout.

        In lockstep the release is sent again every :data:`RELEASE_RESEND_S` meanwhile: a plant
        that subscribed after it was sent learns it then."""
        started = time.monotonic()
        resent = started
        while not condition():
            now = time.monotonic()
            if now - started > timeout_s:
                raise TimeoutError(f"eye-demo: timed out after {timeout_s:.0f} s waiting for {what}")
            if self.lockstep and now - resent > RELEASE_RESEND_S:
                resent = now
                self._publish_release()
            self._executor.spin_once(timeout_sec=0.02)

    def _release_to(self, until_ns: int) -> None:
        if until_ns > self.released_ns:
            self.released_ns = until_ns
            self._publish_release()

    def _publish_release(self) -> None:
        self._release.publish(ClockMessage(clock=TimeMessage(sec=self.released_ns // 1_000_000_000,
                                                             nanosec=self.released_ns % 1_000_000_000)))

    def _reach(self, until_ns: int) -> None:
        """Lockstep: release up to ``until_ns`` and wait until truth and motor states have come up to it."""
        self._release_to(until_ns)
        self._spin(lambda: self.truth is not None and self.motor_states is not None
                   and _stamp_ns(self.truth) >= until_ns and _stamp_ns(self.motor_states) >= until_ns,
                   WALL_TIMEOUT_S, f"the plant's state at t = {until_ns * 1e-9:.3f} s")
        self.reached_ns = until_ns

    def spin_until(self, condition: Callable[[], bool], timeout_s: float, what: str) -> None:
        """Let time pass until ``condition`` holds; ``timeout_s`` of simulated time in lockstep, else wall."""
        if not self.lockstep:
            self._spin(condition, timeout_s, what)
            return
        chunk = int(CHUNK_S * 1e9)
        deadline = self.reached_ns + int(timeout_s * 1e9)
        self._release_to(self.reached_ns + chunk)
        while not condition():
            if self.reached_ns > deadline:
                raise TimeoutError(f"eye-demo: {what} did not happen within {timeout_s:.0f} s of simulated time")
            self._release_to(self.reached_ns + 2 * chunk)
            self._reach(self.reached_ns + chunk)
        self._reach(self.released_ns)  # act at the end of the chunk already released

    def spin_for(self, duration_s: float) -> None:
        """Let ``duration_s`` of time pass (in lockstep, of simulated time, rounded up to whole chunks)."""
        if self.lockstep:
            chunk = int(CHUNK_S * 1e9)
            self._reach(max(self.released_ns, self.reached_ns + chunk * math.ceil(duration_s * 1e9 / chunk - 1e-9)))
            return
        end = time.monotonic() + duration_s
        while time.monotonic() < end:
            self._executor.spin_once(timeout_sec=max(0.0, min(0.02, end - time.monotonic())))

    def now_msg(self) -> TimeMessage:
        """The time a command sent now is meant for: the reached simulated time, or the node's clock."""
        if self.lockstep:
            return TimeMessage(sec=self.reached_ns // 1_000_000_000, nanosec=self.reached_ns % 1_000_000_000)
        return self.get_clock().now().to_msg()

    def command_start(self) -> TimeMessage | None:
        """Start stamp of a motor plan sent now: lockstep, the planner's delay after now; real time, on arrival."""
        if not self.lockstep:
            return None
        start = self.reached_ns + int(LOCKSTEP_START_DELAY_S * 1e9)
        return TimeMessage(sec=start // 1_000_000_000, nanosec=start % 1_000_000_000)

    # -- the graph ------------------------------------------------------------------------------
    def wait_for_graph(self, timeout_s: float = 60.0) -> None:
        """Until the plant, the driver and (in real time) the vision estimate are heard.

        In lockstep only the plant's and the driver's data decide when the experiment starts (the
        vision's come at their own pace, and are read by their stamps)."""
        self.spin_until(lambda: self.truth is not None and self.motor_states is not None
                        and (self.lockstep or self.vision is not None), timeout_s,
                        "the plant, the driver and the vision estimate")

    def wait_for_planner_state_readers(self, timeout_s: float = 60.0) -> None:
        """Until the planner has subscribed to the eye's state (:data:`PLANNER_STATE_TOPICS`), then
        :data:`PLANNER_MATCH_SETTLE_S` for the plant's writers to match it; before any simulated time is released.

        The planner's node is in the graph before its subscriptions are (it builds its models first):
        released too early, a lockstep plant publishes the state that starts the run before the planner
        hears it, then waits for the conductor, and the planner never receives the eye state."""
        def subscribed() -> bool:
            return all(any(r.node_name == PLANNER_NODE for r in self.get_subscriptions_info_by_topic(topic))
                       for topic in PLANNER_STATE_TOPICS)

        self._spin(subscribed, timeout_s, "the planner to subscribe to the eye's state")
        settled = time.monotonic() + PLANNER_MATCH_SETTLE_S
        self._spin(lambda: time.monotonic() >= settled, timeout_s, "the planner's state readers to match")

    def wait_for_recorder(self, nodes: list[tuple[str, str]], exclude: set[str], timeout_s: float = 60.0) -> None:
        """Until the recorder subscribes to every topic ``nodes`` ((name, namespace)) and the conductor publish, but
        ``exclude`` and hidden ones; before any simulated time is released, so in lockstep the
        bag holds the run from its first message (the recorder finds topics by periodic discovery)."""
        def missing() -> list[str]:
            present = set(self.get_node_names_and_namespaces())
            absent = [node for node in nodes if node not in present]
            if absent:
                return absent
            gaps = []
            for node, namespace in [*nodes, (self.get_name(), self.get_namespace())]:
                gaps += [topic for topic, _ in self.get_publisher_names_and_types_by_node(node, namespace)
                         if topic not in exclude
                         and not topic_or_service_is_hidden(topic)
                         and not any(info.node_name == RECORDER_NODE
                                     for info in self.get_subscriptions_info_by_topic(topic))]
            return gaps

        self._spin(lambda: not missing(), timeout_s, "the recorder to subscribe to the graph's topics")
        settled = time.monotonic() + DDS_MATCH_SETTLE_S   # and for the publishers to match it (the first frame)
        self._spin(lambda: time.monotonic() > settled, timeout_s, "the recorder's subscriptions to match")

    def send_target(self, target: Rotation) -> None:
        message = QuaternionStamped()
        message.header.frame_id = HEAD_FRAME
        message.header.stamp = self.now_msg()
        x, y, z, w = target.as_quat()
        message.quaternion.x, message.quaternion.y, message.quaternion.z, message.quaternion.w = x, y, z, w
        self.targets.publish(message)

    def next_status(self, saccade: str, what: str) -> dict[str, str]:
        """The values of the planner's next status about a ``saccade`` (primary, corrective or landing) not taken
        yet; simulated time held until it comes. Statuses of other kinds before it are passed over."""
        def found() -> dict[str, str] | None:
            while self.statuses_taken < len(self.statuses):
                values = {kv.key: kv.value for kv in self.statuses[self.statuses_taken].values}
                self.statuses_taken += 1
                if values.get("saccade") == saccade:
                    return values
            return None

        values = found()
        while values is None:
            self._spin(lambda: self.statuses_taken < len(self.statuses), 30.0, what)
            values = found()
        return values

    def plan(self, target: Rotation) -> dict[str, str]:
        """Send ``target`` to the planner and return the values of its status (simulated time held meanwhile)."""
        self.send_target(target)
        return self.next_status("primary", "the planner's status")

    def saccade(self, target: Rotation) -> list[dict[str, str]]:
        """One closed-loop trial (:mod:`eye_controller.trial_loop`): the target, then each landing the planner
        takes and the corrective saccade it may plan. Simulated time runs to each landing's stamp and is held
        there until the planner has said what it does (so a corrective plan reaches the driver before its
        start). Returns the statuses in order: the primary's, then landings and the corrective's."""
        statuses = [self.plan(target)]
        while statuses[-1]["accepted"] == "true":
            check_s = float(statuses[-1]["landing_check_s"])
            self.spin_for(max(0.0, check_s - self.now_s()))
            statuses.append(self.next_status("landing", "the planner's landing"))
            if statuses[-1]["decision"] != "corrective":
                break
            statuses.append(self.next_status("corrective", "the corrective saccade's status"))
        return statuses

    def set_node_parameters(self, node: str, **values) -> None:
        """Set parameters of the running ``node`` through its set_parameters service (one client per node, kept);
        each must be taken (RuntimeError names those refused)."""
        client = self._parameter_clients.get(node)
        if client is None:
            client = self._parameter_clients[node] = self.create_client(SetParameters, f"/{node}/set_parameters")
        self._spin(client.service_is_ready, 30.0, f"the {node}'s set_parameters service")
        future = client.call_async(SetParameters.Request(
            parameters=[Parameter(name, value=value).to_parameter_msg() for name, value in values.items()]))
        self._spin(future.done, 30.0, f"the {node}'s answer to setting its parameters")
        refused = [f"{name}: {result.reason}" for name, result in zip(values, future.result().results)
                   if not result.successful]
        if refused:
            raise RuntimeError(f"eye-demo: the {node} refused {refused}")

    def now_s(self) -> float:
        """The reached simulated time (lockstep) or the node's clock, s."""
        return self.reached_ns * 1e-9 if self.lockstep else self.get_clock().now().nanoseconds * 1e-9

    def wait_for_planner(self, timeout_s: float = 60.0) -> None:
        """Spin until the planner's diagnostics say it is ready (it has the eye state and a driver's reader is
        matched to its trajectories), so no target meets a planner that has not heard the plant yet or whose
        plan no motor would hear (it would refuse it as ``invalid_start`` or ``no_driver``)."""
        self._spin(lambda: self.planner_ready, timeout_s, "the planner to receive the eye state and match a driver")

        def planner_hears_targets() -> bool:  # DDS matches the two ends apart: this writer has to match its reader
            readers = self.get_subscriptions_info_by_topic(self.targets.topic_name)
            return (any(r.node_name == PLANNER_NODE for r in readers)
                    and self.targets.get_subscription_count() >= len(readers))

        self._spin(planner_hears_targets, timeout_s, "the planner's eye/target subscription to match")
        settled = time.monotonic() + DDS_MATCH_SETTLE_S
        self._spin(lambda: time.monotonic() >= settled, timeout_s, "the planner's reader to match")

    def fresh_torsions_deg(self) -> tuple[float, float]:
        """(truth, vision) torsion about the line of sight relative to Listing's law, deg, of one instant.

        The vision estimate of the first frame taken at or after the latest truth sample; the plant
        stamps each frame with the tick it was rendered at, so the truth of that very tick is the
        one it is compared with. In lockstep one camera period and a tick of simulated time pass
        first (a frame of the resting eye is then certainly taken), then time is held until its
        estimate has come: estimates arrive in the order of their frames.
        """
        since = _stamp_ns(self.truth)
        if self.lockstep:
            self.spin_for(self.camera_period_s + CHUNK_S)
        first = lambda: min((t for t in self._vision_by_stamp if t >= since and t in self._truth_by_stamp), default=None)
        self._spin(lambda: first() is not None, WALL_TIMEOUT_S if self.lockstep else 30.0,
                   "a vision estimate of the resting eye")
        stamp = first()
        truth, vision = self._truth_by_stamp[stamp], self._vision_by_stamp[stamp]
        return (math.degrees(float(torsion_from_listing(_rotation(truth)))),
                math.degrees(float(torsion_from_listing(_rotation(vision)))))

    def wait_motors_at(self, positions, what: str, tolerance_rad: float = 0.01) -> None:
        """Let time pass until every motor state is within ``tolerance_rad`` of ``positions``, then until the eye is still."""
        goal = np.asarray(positions, dtype=float)
        self.spin_until(lambda: np.all(np.abs(np.asarray(self.motor_states.position) - goal) < tolerance_rad),
                        30.0, f"the motors to reach {what}")
        self.spin_until(self.settled, 30.0, f"the eye to settle after {what}")


# -- the runs ---------------------------------------------------------------------------------------------

@dataclasses.dataclass
class DemoOptions:
    out: Path
    saccades: int = 30
    seed: int = 0
    loop_deg: float = 15.0
    loop_cycles: int = 1
    loop_speed_rad_s: float = 1.5
    cycles: int = 5
    inverse_cycles: int = 5
    amplitude_deg: float = 10.0
    phase_s: float = 0.4
    #: Nori's graph: the bus cycle and the plant's lockstep tick, Hz (the sim profile's 200 Hz elsewhere). Its
    #: paths are slow and smooth, and its kinematic eye follows the tendons' velocity over each tick: at 50 Hz its
    #: ten torsions agree with 200 Hz's within 0.0005 deg, for a quarter of the round trips (eye_bringup README).
    nori_cycle_hz: float = 50.0
    #: Eye camera rate, Hz, in both runs. Rendering, estimating and recording a frame is the graph's
    #: largest cost after the plant and the driver (eye_bringup README, "make demo"): at the camera's
    #: 30 Hz, in real time, it starves the driver and the plant. The demo reads the vision estimates
    #: at rest.
    camera_rate_hz: float = 5.0
    #: Run the graphs on the host's clock instead of in lockstep (timing experiments).
    real_time: bool = False
    #: The mismatched robot (module doc, 4.): its seed, the targets' horizontal eccentricity (deg), the rounds
    #: with correction and adaptation on (0: no mismatched run), and a calibration for the "after" stage.
    mismatch_seed: int = 1
    mismatch_gaze_deg: float = 12.0
    mismatch_rounds: int = 2
    mismatch_targets: int = 2
    mismatch_calibration: Path | None = None
    #: Calibrate the mismatched robot through DDS for the "after calibration" stage (unless a calibration is given).
    mismatch_calibrate: bool = True


def _progress(total: int, desc: str):
    return tqdm(total=total, desc=desc, file=sys.stderr, disable=None, leave=False)


def _profile(options: DemoOptions, bag: Path, overrides: dict[str, dict], exclude: tuple[str, ...] = ()) -> Profile:
    profile = load_profile("sim").select(exclude=exclude).with_parameter("recorder", "output", str(bag))
    if options.real_time:
        profile = profile.real_time()
    else:  # the conductor is a gate; the graph runs as fast as its slowest node allows
        profile = profile.with_parameter("plant_sim", "lockstep_gates", [RELEASE_TOPIC])
        profile = profile.with_parameter("plant_sim", "real_time_factor", 100.0)
    for node, parameters in overrides.items():
        for name, value in parameters.items():
            profile = profile.with_parameter(node, name, value)
    return profile


def wait_for_profile_recorder(conductor: Conductor, profile: Profile) -> None:
    """:meth:`Conductor.wait_for_recorder` on the profile's ROS nodes and its recorder's exclusions."""
    recorder = profile.node(RECORDER_NODE)
    exclude = set(recorder.parameters.get("exclude", DEFAULT_EXCLUDE))
    conductor.wait_for_recorder([(n.name, "/" + n.namespace.strip("/")) for n in profile.nodes
                                 if n.ros_args and n.name != RECORDER_NODE], exclude)


def graph_timing(runner: GraphRunner, conductor: Conductor, began_s: float) -> dict:
    """CPU seconds per wall second of each node so far, and the simulated seconds per wall second."""
    wall = time.monotonic() - began_s
    timing = {"wall_s": wall, "cpu_s_per_s": {name: cpu / wall for name, cpu in runner.cpu_seconds().items()}}
    if conductor.lockstep:
        timing["real_time_factor"] = conductor.reached_ns * 1e-9 / wall
    return timing


def _timing_line(timing: dict) -> str:
    line = ", ".join(f"{name} {share:.2f}" for name, share in timing["cpu_s_per_s"].items())
    factor = f"; real-time factor {timing['real_time_factor']:.2f}" if "real_time_factor" in timing else ""
    return f"CPU s per s: {line}{factor}"


def run_six_cable(options: DemoOptions, log: Callable[[str], None]) -> dict:
    models = PlantModels(load_description())
    bag = options.out / "six_cable_bag"
    profile = _profile(options, bag, {"recorder": {"metadata": ["profile=sim", "experiment=six_cable",
                                                                f"min_tension_n={models.model.min_tension_n:g}"]},
                                      "plant_sim": {"camera_rate_hz": options.camera_rate_hz}})
    result = {"bag": str(bag), "refusals": {}, "loop_return_error_deg": [], "loop_vision_torsion_error_deg": []}
    with GraphRunner(profile, log_dir=options.out / "logs_six_cable", sink=lambda line: None) as runner:
        began = time.monotonic()
        # While the nodes start: the programme (the walk's targets, each checked for a feasible equilibrium).
        targets = saccade_walk(lambda target: models.equilibrium(target).feasible, options.saccades, 5.0, 40.0,
                               options.seed)
        loop_times, loop_commands = closed_loop_knots(models, options.loop_deg, options.loop_speed_rad_s)
        conductor = Conductor(not options.real_time, 1.0 / options.camera_rate_hz)
        try:
            wait_for_profile_recorder(conductor, profile)
            conductor.wait_for_planner_state_readers()
            conductor.wait_for_graph()
            conductor.wait_for_planner()
            log(f"six-cable graph up: {', '.join(runner.alive())}")
            with _progress(len(targets), "saccades") as bar:
                for target in targets:
                    _trial(conductor, target, result["refusals"])
                    bar.update()
            log(f"saccade programme: {len(targets)} targets sent, refusals {result['refusals'] or 'none'}")
            # Closed motor path: from wherever the programme ended to primary position (the planner's trial
            # ended: its landing taken), then the loops.
            _trial(conductor, TorsionRule().primary_orientation, result["refusals"])
            start = _rotation(conductor.truth)
            for _ in range(options.loop_cycles):
                conductor.trajectories.publish(joint_trajectory(MUSCLES, loop_times, loop_commands,
                                                                  conductor.command_start()))
                conductor.spin_for(loop_times[-1])
                conductor.wait_motors_at(loop_commands[-1], "the end of a closed motor path")
                result["loop_return_error_deg"].append(math.degrees((start.inv() * _rotation(conductor.truth)).magnitude()))
                truth, vision = conductor.fresh_torsions_deg()
                result["loop_vision_torsion_error_deg"].append(vision - truth)
            if options.loop_cycles:
                log("closed motor path: orientation back to within "
                    f"{max(result['loop_return_error_deg']):.4f} deg of its start after each of "
                    f"{options.loop_cycles} loops")
            result["timing"] = graph_timing(runner, conductor, began)
            log(_timing_line(result["timing"]))
        finally:
            conductor.close()
    return result


def mismatch_targets(gaze_deg: float) -> list[Rotation]:
    """The corners of the mismatched run's rectangle (module doc, 4.), Listing's law, in saccade order."""
    rule = TorsionRule()
    h, v = math.radians(gaze_deg), math.radians(gaze_deg) * 2.0 / 3.0
    return [rule.target(direction_from_angles(x, y)) for x, y in ((h, v), (-h, v), (-h, -v), (h, -v))]


def write_mismatched_robot(seed: int, path: Path) -> None:
    """``eye-sim perturb --seed seed --out path`` (the issue's default magnitudes), its report kept beside it."""
    from eye_plant_sim.cli import main as eye_sim

    with open(path.with_suffix(".json"), "w") as report, contextlib.redirect_stdout(report):
        if eye_sim(["perturb", "--seed", str(seed), "--out", str(path), "--json"]) != 0:
            raise RuntimeError(f"eye-sim perturb --seed {seed} failed: {path.with_suffix('.json')}")


#: The mismatched robot's planner plans with the margins of an uncertain model, as ``eye-plan batch
#: --uncertainty-z 2 --margin-n 1.5`` (eye_controller README): without them, its cables went below the minimum;
#: with 1 N, the closed loop on two of five perturbed robots still did.
UNCERTAIN_MODEL_MARGIN_N = 1.5
UNCERTAIN_MODEL_MARGINS = {"uncertainty_z": 2.0,
                           "equilibrium_margin_n": EQUILIBRIUM_MARGIN_N + UNCERTAIN_MODEL_MARGIN_N,
                           "tension_margin_n": PlannerConfig.tension_margin_n + UNCERTAIN_MODEL_MARGIN_N}


def mismatched_robot(options: DemoOptions) -> Path:
    """The mismatched robot's overlay in the output directory, written by :func:`write_mismatched_robot` if absent."""
    robot = options.out / f"robot_seed{options.mismatch_seed}.yaml"
    if not robot.exists():
        write_mismatched_robot(options.mismatch_seed, robot)
    return robot


#: The demo's posture set for calibrating the mismatched robot through DDS: the grid of
#: :mod:`eye_calibration.postures` every 12° over ±12° about primary position, where the demo's targets are
#: (3 × 3 gazes and the co-contracted twins the uncertainty screen keeps, which tell the zero offsets and
#: stiffnesses from the geometry), led in from primary position: 18 postures, 21 s of the robot's time, against
#: 127 postures and 141 s for the full set.
#: What it leaves unidentified, and what its calibration is worth beyond the demo's targets: eye_bringup README.
DEMO_CALIBRATION_POSTURES = PostureSetConfig(spacing_deg=12.0, horizontal_deg=(-12.0, 12.0), vertical_deg=(-12.0, 12.0))
#: Settled postures the demo's fit needs besides the held-out ones (its set gives 15 and holds 3 out).
DEMO_CALIBRATION_MIN_POSTURES = 10
#: The eye camera's rate while the demo calibrates, Hz: a frame every second tick of :data:`DEMO_CALIBRATION_CYCLE_HZ`,
#: so every settled posture's window (0.2 s) gets five frames, where the extraction asks three
#: (``eye_calibration.recording.ExtractionConfig``); in lockstep it acquires only around those windows
#: (``GraphCalibration.frames_in_windows_only``).
DEMO_CALIBRATION_CAMERA_HZ = 25.0
#: The bus cycle and the plant's lockstep tick while the demo calibrates, Hz (the sim profile's 200 Hz elsewhere):
#: the schedule's holds and slow ramps need no faster command stream (the motors' own profile and PID run at their
#: 1 kHz control period either way, and a 0.1 rad/s approach moves 1.3 pulses a cycle), and each lockstep tick is a
#: round trip between the plant and the driver, so the schedule takes a fraction of the wall time and of the nodes'
#: CPU; the fit is the same as at 200 Hz (eye_bringup README, "After calibration").
DEMO_CALIBRATION_CYCLE_HZ = 50.0


def calibrate_mismatched(options: DemoOptions, log: Callable[[str], None]) -> dict:
    """The mismatched robot calibrated through DDS (module doc, 4.): ``eye-calibrate-graph``'s run on the sim
    graph whose plant is that robot (driver on the fake bus, vision node, recorder), then its fit, static
    alone (the planner's model needs the statics; damping and inertia stay at their priors), with rclpy up."""
    from eye_bringup.calibration_graph import GraphCalibration, calibrate_through_graph

    stage = GraphCalibration(out=options.out / f"calibration_seed{options.mismatch_seed}.yaml",
                             bag=options.out / "calibration_bag", robot_file=str(mismatched_robot(options)),
                             postures=DEMO_CALIBRATION_POSTURES, camera_rate_hz=DEMO_CALIBRATION_CAMERA_HZ,
                             real_time=options.real_time, log_dir=options.out / "logs_calibration", dynamic=False,
                             min_postures=DEMO_CALIBRATION_MIN_POSTURES,
                             frames_in_windows_only=not options.real_time,   # lockstep only: on time, to the tick
                             overrides=(f"dynamixel_driver.cycle_rate_hz={DEMO_CALIBRATION_CYCLE_HZ!r}",
                                        f"plant_sim.publish_rate_hz={DEMO_CALIBRATION_CYCLE_HZ!r}"))
    began = time.monotonic()
    report = calibrate_through_graph(stage, lambda line: log(f"calibration: {line}"))
    report["stage_wall_s"] = time.monotonic() - began
    log(f"calibration through DDS: {report['postures']['fit']} postures fitted, {report['robot_time_s']:.1f} s of "
        f"the robot's time, {report['stage_wall_s']:.1f} s wall (graph {report['run_wall_s']:.1f} s, fit "
        f"{report['fit_wall_s']:.1f} s)")
    return report


def run_mismatched(options: DemoOptions, log: Callable[[str], None],
                   calibration: Callable[[], Path | None] | None = None) -> dict:
    """The mismatched robot (module doc, 4.): the before and adaptation rounds, then, if ``calibration()`` gives a
    calibration (it may wait for one being made: the graph holds simulated time meanwhile), the planner takes it as
    its ``calibration_file`` and the "after calibration" round runs, all in one bag."""
    robot = mismatched_robot(options)
    bag = options.out / "mismatched_bag"
    planner = {"correction_enabled": False, "adaptation_enabled": False, **UNCERTAIN_MODEL_MARGINS}
    minimum = PlantModels(load_description()).model.min_tension_n
    profile = _profile(options, bag, {"recorder": {"metadata": ["profile=sim", "experiment=mismatched",
                                                                f"robot_file={robot}", f"min_tension_n={minimum:g}"]},
                                      "plant_sim": {"robot_file": str(robot), "camera_rate_hz": 0.0},
                                      "saccade_planner": planner}, exclude=("torsion_estimator",))
    targets = mismatch_targets(options.mismatch_gaze_deg)[:options.mismatch_targets]
    rounds = [False] + [True] * options.mismatch_rounds     # closed loop off ("before"), then on ("adaptation")
    result = {"bag": str(bag), "robot_file": str(robot), "calibration_file": None, "refusals": {}}
    with GraphRunner(profile, log_dir=options.out / "logs_mismatched", sink=lambda line: None) as runner:
        began = time.monotonic()
        conductor = Conductor(not options.real_time)
        try:
            wait_for_profile_recorder(conductor, profile)
            conductor.wait_for_planner_state_readers()
            conductor.wait_for_graph()
            conductor.wait_for_planner()
            log(f"mismatched graph up (plant: {robot.name}): {', '.join(runner.alive())}")

            def run_round(closed: bool, **parameters) -> None:
                conductor.set_node_parameters(PLANNER_NODE, correction_enabled=closed, adaptation_enabled=closed,
                                              **parameters)
                for target in targets:
                    _trial(conductor, target, result["refusals"])

            with _progress(len(rounds) * len(targets), "mismatched trials") as bar:
                for closed in rounds:
                    run_round(closed)
                    bar.update(len(targets))
            calibrated = calibration() if calibration is not None else None
            if calibrated is not None:
                result["calibration_file"] = str(calibrated)
                run_round(False, calibration_file=str(calibrated))
            result["timing"] = graph_timing(runner, conductor, began)
            log(_timing_line(result["timing"]))
        finally:
            conductor.close()
    return result


def _trial(conductor: Conductor, target: Rotation, refusals: dict) -> list[dict[str, str]]:
    """:meth:`Conductor.saccade` to ``target``, then until the eye is still; a refusal is counted in ``refusals``
    and followed by :data:`SETTLE_S` of rest."""
    statuses = conductor.saccade(target)
    if statuses[0]["accepted"] == "true":
        conductor.spin_until(conductor.settled, 30.0, "the eye to settle after a saccade")
    else:
        refusals[statuses[0]["reason"]] = refusals.get(statuses[0]["reason"], 0) + 1
        conductor.spin_for(SETTLE_S)
    return statuses


def run_nori(options: DemoOptions, log: Callable[[str], None]) -> dict:
    bag = options.out / "nori_bag"
    profile = _profile(options, bag, {
        "recorder": {"metadata": ["profile=sim", "experiment=nori_cyclotorsion"]},
        "plant_sim": {"model": "nori-pull-only", "camera_rate_hz": options.camera_rate_hz},
        # Each of Nori's motors winds one end of its tendon and pays out the other (paper 000, §V.A): its
        # current is the difference of two tensions, which the one-cable tension monitor cannot judge.
        "dynamixel_driver": {"ids": [1, 2], "joint_names": list(NORI_JOINTS), "tension_monitor": False,
                             "cycle_rate_hz": options.nori_cycle_hz},
    }, exclude=("saccade_planner",))
    profile = profile.with_parameter("plant_sim", "publish_rate_hz", options.nori_cycle_hz)
    # Beside the six-cable graph: its plant and driver on the other two cores' turns.
    profile = profile.with_cpus("plant_sim", (1,)).with_cpus("dynamixel_driver", (0,))
    result = {"bag": str(bag), "model": "nori-pull-only", "amplitude_deg": options.amplitude_deg,
              "cycles": options.cycles, "inverse_cycles": options.inverse_cycles,
              "torsion_truth_deg": [], "torsion_vision_deg": []}
    with GraphRunner(profile, log_dir=options.out / "logs_nori", sink=lambda line: None) as runner:
        began = time.monotonic()
        conductor = Conductor(not options.real_time, 1.0 / options.camera_rate_hz)
        try:
            wait_for_profile_recorder(conductor, profile)
            conductor.wait_for_graph()
            log(f"Nori graph up: {', '.join(runner.alive())}")
            conductor.spin_until(conductor.settled, 30.0, "Nori's eye to rest")
            truth0, vision0 = conductor.fresh_torsions_deg()
            with _progress(options.cycles + options.inverse_cycles, "cycles") as bar:
                for index in range(options.cycles + options.inverse_cycles):
                    times, positions = nori_cycle_knots(math.radians(options.amplitude_deg),
                                                        index >= options.cycles, options.phase_s)
                    conductor.trajectories.publish(joint_trajectory(NORI_JOINTS, times, positions,
                                                                      conductor.command_start()))
                    conductor.spin_for(times[-1])
                    conductor.wait_motors_at(positions[-1], "the end of a cycle")
                    conductor.spin_for(REST_S)
                    truth, vision = conductor.fresh_torsions_deg()
                    result["torsion_truth_deg"].append(truth - truth0)
                    result["torsion_vision_deg"].append(vision - vision0)
                    bar.update()
            result["timing"] = graph_timing(runner, conductor, began)
            log(_timing_line(result["timing"]))
        finally:
            conductor.close()
    errors = np.subtract(result["torsion_vision_deg"], result["torsion_truth_deg"])
    result["vision_error_max_deg"] = float(np.max(np.abs(errors)))
    log("Nori cyclotorsion, torsion after each cycle (truth / vision, deg): "
        + ", ".join(f"{t:+.2f}/{v:+.2f}" for t, v in zip(result["torsion_truth_deg"], result["torsion_vision_deg"])))
    return result


def analyse(bag: str, out: Path) -> dict:
    # Imported here: scipy.stats and matplotlib cost seconds that the graphs' start should not wait for.
    from eye_bringup.analysis import analyze, summary_lines
    from eye_bringup.report import write_report

    report = analyze(bag)
    paths = write_report(report, out)
    return {"html": str(paths["html"]), "json": str(paths["json"]), "summary": summary_lines(report.sections),
            "sections": report.sections}


def run_head_segment(head_s: float, head_deg: float, seed: int = 0, niceness: int = 0) -> dict:
    """The moving-head segment (module doc, 3.), ``niceness`` below the graphs: its figures and two summary
    lines."""
    os.nice(niceness)
    from eye_controller.vor import HUMAN_GAIN_RANGE, vor_experiment
    from eye_description.head import load_head
    from eye_plant_sim.head import HeadModel
    from eye_plant_sim.head_motion import torque_for_amplitude
    from eye_vision.fusion_experiment import fusion_experiment

    began = time.monotonic()
    torque = torque_for_amplitude(HeadModel.from_spec(load_head().head), math.radians(head_deg), 1.0)
    fusion = fusion_experiment(head_s, seed=seed, head_torque_n_m=torque)
    vor = vor_experiment((1.0,), head_amplitude_deg=head_deg, cycles=1.0, seed=seed)["frequencies"][0]
    phases = " / ".join(f"{name.replace('_', ' ')} {fusion[name]['rms_fixation_deg']:.3f}, "
                        f"{fusion[name]['rms_saccade_deg']:.3f}" for name in ("gyro_only", "vision_only", "fused"))
    return {"fusion": fusion, "vor": vor, "wall_s": time.monotonic() - began, "summary": [
        f"moving head ({head_deg:g} deg at 1 Hz, {head_s:g} s) orientation RMS deg, fixation, saccades: {phases}",
        f"VOR at 1 Hz: gain {vor['gain']:.3f}, phase {vor['phase_deg']:+.1f} deg (human gain "
        f"{HUMAN_GAIN_RANGE[0]}-{HUMAN_GAIN_RANGE[1]}), gaze error in the world RMS {vor['gaze_error_rms_deg']:.2f} deg"]}


def _logger(began: float) -> Callable[[str], None]:
    def log(message: str) -> None:
        print(f"[eye-demo {time.monotonic() - began:5.1f} s] {message}", flush=True)
    return log


def _run_in_domain(run: Callable[[DemoOptions, Callable[[str], None]], dict], options: DemoOptions,
                   domain_id: int | None, began: float) -> dict:
    """``run`` with rclpy up, in DDS domain ``domain_id`` (None: the environment's), its graph's nodes too."""
    if domain_id is not None:
        os.environ["ROS_DOMAIN_ID"] = str(domain_id)
    rclpy.init()
    try:
        return run(options, _logger(began))
    finally:
        rclpy.try_shutdown()


def _run_and_analyse(run: Callable[[DemoOptions, Callable[[str], None]], dict], options: DemoOptions,
                     domain_id: int | None, began: float, what: str, report_dir: str) -> dict:
    """:func:`_run_in_domain`, then the bag's analysis and report in ``options.out / report_dir``."""
    result = _run_in_domain(run, options, domain_id, began)
    _logger(began)(f"analysing {what} bag")
    result["analysis"] = analyse(result["bag"], options.out / report_dir)
    return result


def _niced(niceness: int, run: Callable, *args):
    """``run(*args)`` in this (worker) process and the graph processes it starts, ``niceness`` below the rest."""
    os.nice(niceness)
    return run(*args)


def run_mismatched_segment(options: DemoOptions, domain_id: int, began: float) -> dict:
    """The mismatched robot's run and its analysis in DDS domain ``domain_id``; beside it, in a process and domain
    of its own (``domain_id + 2``), its calibration through DDS (:func:`calibrate_mismatched`), unless
    ``options.mismatch_calibration`` gives one, for the run's "after calibration" round (module doc, 4.)."""
    mismatched_robot(options)   # before the calibration's process reads it
    segment: dict = {}
    with ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn")) as pool:
        calibrating = (pool.submit(_run_in_domain, calibrate_mismatched, options, (domain_id + 2) % 233, began)
                       if options.mismatch_calibration is None and options.mismatch_calibrate else None)

        def calibration() -> Path | None:
            if calibrating is None:
                return options.mismatch_calibration
            try:
                segment["calibration"] = calibrating.result()
            except (CalibrationError, TimeoutError) as error:   # the demo's other figures still count
                segment["calibration"] = {"converged": False, "error": str(error)}
                _logger(began)(f"calibration through DDS FAILED, no after-calibration round: {error}")
                return None
            return Path(segment["calibration"]["out"])

        segment["run"] = _run_and_analyse(functools.partial(run_mismatched, calibration=calibration), options,
                                          domain_id, began, "the mismatched robot's", "report_mismatched")
    sections = segment["run"]["analysis"]["sections"]
    segment["phases"] = sections["closed_loop"].get("phases", {}) if sections["closed_loop"]["status"] == "ok" else {}
    segment["summary"] = mismatch_summary_line(options.mismatch_seed, segment["phases"], sections["tension"],
                                               options.mismatch_targets, segment.get("calibration"))
    return segment


def mismatch_summary_line(seed: int, phases: dict, tension: dict, targets: int, calibration: dict | None = None) -> str:
    """The demo's summary line of the mismatched robot: each phase's primary and final miss side by side, the run's
    slack samples over every phase (``tension``: the analysis's tension section), and how ``calibration`` (the
    report of :func:`calibrate_mismatched`, if the demo calibrated) was made."""
    def one(name, phase):
        last_round = phase["primary_miss_per_trial_deg"][-targets:]
        return (f"{name} primary {phase['primary_miss_deg']['median']:.2f}"
                + (f" (last round {np.median(last_round):.2f})" if name == "adaptation" else "")
                + f", final {phase['final_miss_deg']['median']:.2f} / max {phase['final_miss_deg']['max']:.2f}")
    slack = tension["slack_samples"] if tension.get("status") == "ok" else "absent"
    made = ("" if calibration is None else
            f"; calibration through DDS failed: {calibration['error']}" if not calibration["converged"] else
            f"; calibrated through DDS: {calibration['postures']['fit']} postures fitted in "
            f"{calibration['robot_time_s']:.1f} s of robot time, static fit, held-out vision "
            f"{calibration['held_out_residuals']['calibrated']['vision_rms_deg']:.3f} deg RMS (nominal "
            f"{calibration['held_out_residuals']['nominal']['vision_rms_deg']:.3f})")
    return (f"mismatched robot (eye-sim perturb --seed {seed}), miss median deg: "
            + "; ".join(one(name, phase) for name, phase in phases.items())
            + f"; slack samples, every phase: {slack}{made}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="eye-demo", description=__doc__.splitlines()[0])
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y%m%d_%H%M%S")
    parser.add_argument("--out", type=Path, default=Path("output") / f"demo_{stamp}", help="output directory")
    defaults = DemoOptions(out=Path("."))
    parser.add_argument("--saccades", type=int, default=defaults.saccades, help="targets in the saccade programme")
    parser.add_argument("--seed", type=int, default=defaults.seed, help="seed of the saccade programme")
    parser.add_argument("--loop-cycles", type=int, default=defaults.loop_cycles,
                        help="closed motor paths on the six-cable eye")
    parser.add_argument("--cycles", type=int, default=defaults.cycles, help="cyclic paths (34) on Nori's eye")
    parser.add_argument("--inverse-cycles", type=int, default=defaults.inverse_cycles,
                        help="inverse paths (35) on Nori's eye")
    parser.add_argument("--amplitude-deg", type=float, default=defaults.amplitude_deg,
                        help="motor amplitude of Nori's paths, deg")
    parser.add_argument("--head-s", type=float, default=2.0,
                        help="simulated seconds of the moving-head orientation benchmark (> 1.5; 1 s at rest)")
    parser.add_argument("--head-deg", type=float, default=5.0, help="the head's swing at 1 Hz, deg")
    parser.add_argument("--head-nice", type=int, default=10, choices=range(0, 20), metavar="N",
                        help="the moving-head segment's niceness: it takes the CPU the graphs leave (default 10; "
                             "0 when the graphs are shorter than it)")
    parser.add_argument("--mismatch-seed", type=int, default=defaults.mismatch_seed,
                        help="seed of the mismatched robot (eye-sim perturb --seed)")
    parser.add_argument("--mismatch-gaze-deg", type=float, default=defaults.mismatch_gaze_deg,
                        help="horizontal eccentricity of the mismatched run's targets, deg (vertical: 2/3 of it)")
    parser.add_argument("--mismatch-rounds", type=int, default=defaults.mismatch_rounds,
                        help="rounds of the four targets with correction and adaptation on (0: no mismatched run)")
    parser.add_argument("--mismatch-targets", type=int, default=defaults.mismatch_targets, choices=range(1, 5),
                        metavar="N",
                        help=f"how many of the four corners each round visits (default {defaults.mismatch_targets})")
    parser.add_argument("--mismatch-calibration", type=Path, default=None, metavar="YAML",
                        help="a calibration of the mismatched robot: run its round once more with the planner "
                             "planning with it (after calibration)")
    parser.add_argument("--mismatch-calibrate", action=argparse.BooleanOptionalAction, default=defaults.mismatch_calibrate,
                        help="calibrate the mismatched robot through DDS (eye-calibrate-graph's run on a demo-sized "
                             "posture set, static fit), then run its round once more with that calibration "
                             "(after calibration; default on)")
    parser.add_argument("--real-time", action="store_true",
                        help="run the graphs on the host's clock, not in lockstep (timing experiments)")
    args = parser.parse_args(argv)
    if args.head_s <= 1.5 or not 0.0 < args.head_deg <= 20.0:
        parser.error("--head-s must exceed 1.5 s and --head-deg be in (0, 20]")
    options = DemoOptions(out=args.out.resolve(), saccades=args.saccades, seed=args.seed, loop_cycles=args.loop_cycles,
                          cycles=args.cycles, inverse_cycles=args.inverse_cycles, amplitude_deg=args.amplitude_deg,
                          real_time=args.real_time, mismatch_seed=args.mismatch_seed,
                          mismatch_gaze_deg=args.mismatch_gaze_deg, mismatch_rounds=args.mismatch_rounds,
                          mismatch_targets=args.mismatch_targets, mismatch_calibrate=args.mismatch_calibrate,
                          mismatch_calibration=args.mismatch_calibration.resolve() if args.mismatch_calibration
                          else None)
    options.out.mkdir(parents=True, exist_ok=True)
    began = time.monotonic()
    log = _logger(began)
    log(f"writing to {options.out}")
    # The two runs are two graphs in two DDS domains, Nori's in a process of its own: each lockstep graph
    # waits on its messages most of the time, and the other uses the cores meanwhile.
    domain = int(os.environ.get("ROS_DOMAIN_ID", "0"))
    nori_domain, mismatch_domain = (domain + 1) % 233, (domain + 2) % 233
    spawn = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=1, mp_context=spawn) as pool, \
            ProcessPoolExecutor(max_workers=1, mp_context=spawn) as head_pool, \
            ProcessPoolExecutor(max_workers=1, mp_context=spawn) as mismatch_pool:
        # The mismatched robot's segment first: its calibration through DDS is the longest chain but the six-cable
        # graph's; Nori's graph, done long before either, at a lower priority (NORI_NICENESS).
        mismatch_run = (mismatch_pool.submit(run_mismatched_segment, options, mismatch_domain, began)
                        if options.mismatch_rounds > 0 else None)
        nori_run = pool.submit(_niced, NORI_NICENESS, _run_and_analyse, run_nori, options, nori_domain, began,
                               "Nori's", "report_nori")
        head_run = head_pool.submit(run_head_segment, args.head_s, args.head_deg, args.seed, args.head_nice)
        six_cable = _run_and_analyse(run_six_cable, options, None, began, "the six-cable", "report_six_cable")
        nori = nori_run.result()
        head = head_run.result()
        mismatched = mismatch_run.result() if mismatch_run is not None else None
        log(f"moving-head segment took {head['wall_s']:.1f} s beside the graphs")
    both = lambda k: (f"six-cable {six_cable['analysis']['summary'][k].split(': ', 1)[1]}; "
                      f"Nori {nori['analysis']['summary'][k].split(': ', 1)[1]}")
    summary = (six_cable["analysis"]["summary"][:4] + [f"vision torsion error: {both(4)}", f"timing: {both(5)}"]
               + head["summary"] + ([mismatched["summary"]] if mismatched is not None else []))
    document = {"elapsed_s": time.monotonic() - began, "summary": summary, "six_cable": six_cable, "nori": nori,
                "moving_head": head, "mismatched": mismatched}
    from eye_bringup.report import jsonable

    (options.out / "demo.json").write_text(json.dumps(jsonable(document), indent=1))
    print()
    runs = [six_cable, nori] + ([] if mismatched is None else [mismatched["run"]])
    bags = [run["bag"] for run in runs]
    if mismatched is not None and "bag" in mismatched.get("calibration", {}):
        bags.append(mismatched["calibration"]["bag"])     # the calibration's, through DDS
    print(f"bags:    {'  '.join(bags)}")
    print(f"reports: {'  '.join(run['analysis']['html'] for run in runs)}")
    print(f"numbers: {options.out / 'demo.json'}")
    for line in summary:
        print(f"  {line}")
    log("done")
    return 0


if __name__ == "__main__":
    sys.exit(main())
