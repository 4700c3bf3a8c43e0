"""plant_sim over real DDS: motor states in, orientation, angles and tensions out; bad input counted and dropped."""

import math
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import QuaternionStamped
from builtin_interfaces.msg import Time
from rosgraph_msgs.msg import Clock as ClockMessage
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import Image, JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from eye_description.description import load_description
from eye_description.frames import MUSCLES
from eye_plant_sim.dynamics import EyeModel
from eye_plant_sim.statics import orientation_from_angles, solve_equilibrium

pytestmark = pytest.mark.dds


class Probe:
    """The plant's topics on the shared probe node (root conftest): sends motor states, collects outputs."""

    def __init__(self, ros):
        self.node, self.wait = ros.node, ros.wait
        self.orientations = ros.subscribe(QuaternionStamped, "eye/orientation")
        self.angles = ros.subscribe(JointState, "eye/angles")
        self.tensions = ros.subscribe(JointState, "eye/cable_tensions")
        self.diagnostics = ros.subscribe(DiagnosticArray, "/diagnostics", 10)
        self.clock = ros.subscribe(ClockMessage, "/clock")
        self.motor_states = ros.publisher(JointState, "eye/motor_states")

    def send(self, positions, names=MUSCLES, stamp_s=None):
        msg = JointState(name=list(names), position=[float(p) for p in positions])
        if stamp_s is not None:
            msg.header.stamp.sec, msg.header.stamp.nanosec = int(stamp_s), int(round((stamp_s % 1) * 1e9))
        else:
            msg.header.stamp = self.node.get_clock().now().to_msg()
        self.motor_states.publish(msg)

    def diagnostic(self, key):
        for array in reversed(self.diagnostics):
            for status in array.status:
                if status.name == "plant_sim":
                    return {v.key: v.value for v in status.values}.get(key)
        return None


@pytest.fixture
def probe(ros_probe):
    return Probe(ros_probe)


def gaze_from(msg: QuaternionStamped) -> np.ndarray:
    q = msg.quaternion
    return Rotation.from_quat([q.x, q.y, q.z, q.w])


def test_plant_follows_motor_states_and_drops_bad_input(ros_run, probe):
    model = EyeModel.from_description(load_description(with_camera=False))
    target = solve_equilibrium(model, orientation_from_angles(math.radians(15.0), math.radians(-5.0)))
    node = ros_run("eye_plant_sim", "plant_sim")
    probe.wait(lambda: len(probe.orientations) > 5, what="eye/orientation")
    assert probe.orientations[-1].header.frame_id == "head"
    assert list(probe.tensions[-1].name) == list(MUSCLES)

    def reached():
        probe.send(target.spindle_rad)
        if not probe.orientations:
            return False
        error = (Rotation.from_matrix(target.rotation).inv() * gaze_from(probe.orientations[-1])).magnitude()
        return math.degrees(error) < 0.05
    probe.wait(reached, what="the eye to settle at the commanded equilibrium")
    probe.wait(lambda: probe.angles and abs(math.degrees(probe.angles[-1].position[0]) - 15.0) < 0.2,
               what="eye/angles near 15 deg horizontal")
    assert list(probe.angles[-1].name) == ["eye_horizontal", "eye_vertical", "eye_torsion"]
    # The tensions (a separate topic, so possibly a few ticks behind) settle at the equilibrium's.
    probe.wait(lambda: np.allclose(probe.tensions[-1].effort, target.tensions_n, atol=0.05),
               what="eye/cable_tensions at the equilibrium tensions")

    # Bad samples: non-finite, wrong count, unknown names, time going backwards.
    probe.send([math.nan] * 6)
    probe.send(target.spindle_rad[:5], names=MUSCLES[:5])
    probe.send(target.spindle_rad, names=("MR", "LR", "SR", "IR", "SO", "XX"))
    probe.send(target.spindle_rad, stamp_s=1.0)
    expected = {"dropped_non_finite", "dropped_wrong_count", "dropped_unknown_names", "dropped_time_backwards"}
    probe.wait(lambda: all((probe.diagnostic(k) or "0") != "0" for k in expected), what="dropped counts")
    # The eye is still where the last good command holds it, and the node is still publishing.
    count = len(probe.orientations)
    probe.wait(lambda: len(probe.orientations) > count + 5, what="publishing after bad input")
    error = (Rotation.from_matrix(target.rotation).inv() * gaze_from(probe.orientations[-1])).magnitude()
    assert math.degrees(error) < 0.05
    assert "dropped eye/motor_states sample" in node.output()
    assert node.stop() == 0, node.output()


def test_a_robot_file_that_cannot_hold_primary_position_is_refused(ros_run, tmp_path):
    from eye_description.calibration import nominal_calibration, write_calibration

    description = load_description()
    calibration = nominal_calibration(description)
    stiffness = np.array(calibration.value("muscles.stiffness"), dtype=float)
    stiffness[0] *= -1.0
    write_calibration(calibration.replaced({"muscles.stiffness": stiffness}), tmp_path / "robot.yaml")
    node = ros_run("eye_plant_sim", "plant_sim", "--ros-args", "-p", f"robot_file:={tmp_path / 'robot.yaml'}")
    assert node.process.wait(timeout=60) != 0
    assert "stiffness" in node.output(), node.output()


class Motors:
    """Stands in for the lockstep driver: answers each eye/motor_step with the spindles' motion over it
    (held at ``positions``), each 1 ms, stamped with the step's start."""

    def __init__(self, ros, names, positions):
        self.names, self.positions, self.answering = list(names), list(positions), True
        self.steps: list[JointState] = []
        self._motion = ros.publisher(JointTrajectory, "eye/motor_motion")
        ros.node.create_subscription(JointState, "eye/motor_step", self._on_step, 50)

    def _on_step(self, step: JointState) -> None:
        end = _ns(step.header.stamp)
        start = max((_ns(s.header.stamp) for s in self.steps if _ns(s.header.stamp) < end), default=0)
        if not self.steps or _ns(self.steps[-1].header.stamp) != end:   # a step asked again is not a new one
            self.steps.append(step)
        if self.answering:
            motion = JointTrajectory(joint_names=self.names)
            motion.header.stamp = Time(sec=start // 1_000_000_000, nanosec=start % 1_000_000_000)
            for k in range(1, (end - start) // 1_000_000 + 1):
                point = JointTrajectoryPoint(positions=[float(p) for p in self.positions],
                                             velocities=[0.0] * len(self.names))
                point.time_from_start.nanosec = k * 1_000_000
                motion.points.append(point)
            self._motion.publish(motion)


def _ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def test_lockstep_steps_only_when_its_inputs_have_come(ros_run, ros_probe, probe):
    """The plant owns /clock and takes a 5 ms tick only with the motor report for it and the gate's
    release: simulated time stops without them, whatever the wall clock does (eye_plant_sim.lockstep)."""
    rest = solve_equilibrium(EyeModel.from_description(load_description(with_camera=False)), np.eye(3))
    motors = Motors(ros_probe, MUSCLES, rest.spindle_rad)
    release = ros_probe.publisher(ClockMessage, "test/release")
    node = ros_run("eye_plant_sim", "plant_sim", "--ros-args", "-p", "lockstep:=true", "-p", "camera_rate_hz:=0.0",
                   "-p", "real_time_factor:=100.0", "-p", "lockstep_gates:=[test/release]")
    probe.wait(lambda: probe.diagnostic("mode") == "lockstep", what="the plant's diagnostics")
    time.sleep(1.0)
    assert not motors.steps and not probe.orientations  # the gate has released nothing: no step
    # A gate may hold time on purpose: past STALL_ERROR_S that is a warning, not an error (and the stall of an
    # input logged later from the same place is an error: rclpy refuses one call site logging at two severities).
    probe.wait(lambda: "[WARN]" in node.output() and "s for test/release" in node.output(),
               what="the gate's hold logged")
    assert "[ERROR]" not in node.output()

    def release_to(seconds):
        release.publish(ClockMessage(clock=Time(sec=int(seconds), nanosec=int(round(seconds % 1 * 1e9)))))

    probe.wait(lambda: release_to(0.1) or (probe.orientations and _ns(probe.orientations[-1].header.stamp) >= 100_000_000),
               what="the state at the gate's release")
    time.sleep(0.5)
    stamps = [_ns(m.header.stamp) for m in probe.orientations]
    assert stamps == [5_000_000 * k for k in range(1, 21)]        # every tick to the release, and not one beyond
    assert [_ns(s.header.stamp) for s in motors.steps] == stamps    # each asked of the motors first
    loads = np.array(motors.steps[0].effort)
    np.testing.assert_allclose(loads, rest.tensions_n * load_description().cables.spindle_radius_m, rtol=1e-6)
    clock = [_ns(c.clock) for c in probe.clock]
    assert clock == sorted(clock) and clock[-1] <= stamps[-1] and all(t % 5_000_000 == 0 for t in clock)

    # The motors stop answering: simulated time waits for them, loudly, then goes on when they answer.
    motors.answering = False
    release_to(1.0)
    probe.wait(lambda: any(s.level == b"\x02" and "waiting for driver" in s.message
                           for a in probe.diagnostics for s in a.status if s.name == "plant_sim"),
               what="the stall reported as an ERROR")
    probe.wait(lambda: "[ERROR]" in node.output() and "s for driver" in node.output(), what="the driver's stall logged")
    assert _ns(probe.orientations[-1].header.stamp) == 100_000_000   # the last tick answered
    motors.answering = True
    probe.wait(lambda: _ns(probe.orientations[-1].header.stamp) == 1_000_000_000, what="the run on to the release")
    stamps = [_ns(m.header.stamp) for m in probe.orientations]
    assert stamps == [5_000_000 * k for k in range(1, 201)]
    assert node.stop() == 0, node.output()


def _set_parameter(ros_probe, node: str, name: str, value) -> None:
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    client = ros_probe.node.create_client(SetParameters, f"/{node}/set_parameters")
    assert client.wait_for_service(timeout_sec=30.0)
    future = client.call_async(SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()]))
    ros_probe.wait(future.done, what=f"the answer to setting {name}")
    ros_probe.node.destroy_client(client)
    assert future.result().results[0].successful, future.result().results[0].reason


def test_lockstep_camera_acquires_only_while_asked_to(ros_run, ros_probe, probe):
    """``camera_acquiring`` stops and starts the synthetic camera at run time (as a camera's AcquisitionStop and
    Start): stopped, the ticks go on without frames; started, a frame is taken at the first tick after it and then
    one per camera period of simulated time (50 Hz: every fourth 5 ms tick), stamped with its tick."""
    rest = solve_equilibrium(EyeModel.from_description(load_description(with_camera=False)), np.eye(3))
    Motors(ros_probe, MUSCLES, rest.spindle_rad)
    images = ros_probe.subscribe(Image, "eye_camera/image_raw")
    release = ros_probe.publisher(ClockMessage, "test/release")
    node = ros_run("eye_plant_sim", "plant_sim", "--ros-args", "-p", "lockstep:=true", "-p", "camera_rate_hz:=50.0",
                   "-p", "camera_acquiring:=false", "-p", "real_time_factor:=100.0",
                   "-p", "lockstep_gates:=[test/release]")
    probe.wait(lambda: probe.diagnostic("mode") == "lockstep", what="the plant's diagnostics")

    def run_to(seconds: float) -> None:
        stamp = Time(sec=int(seconds), nanosec=int(round(seconds % 1 * 1e9)))
        probe.wait(lambda: release.publish(ClockMessage(clock=stamp)) or (
            probe.orientations and _ns(probe.orientations[-1].header.stamp) >= _ns(stamp)), what=f"t = {seconds} s")

    run_to(0.1)
    time.sleep(0.5)
    assert not images                                                 # 20 ticks, acquisition stopped: no frame
    _set_parameter(ros_probe, "plant_sim", "camera_acquiring", True)
    run_to(0.2)
    probe.wait(lambda: len(images) >= 5, what="the frames of 0.1-0.2 s")
    _set_parameter(ros_probe, "plant_sim", "camera_acquiring", False)
    run_to(0.3)
    time.sleep(0.5)
    assert [_ns(i.header.stamp) for i in images] == [105_000_000 + 20_000_000 * k for k in range(5)]
    probe.wait(lambda: probe.diagnostic("camera_frames") == "5" and probe.diagnostic("simulated_time_s") == "0.300",
               what="the plant's count of frames at t = 0.3 s")
    assert node.stop() == 0, node.output()


def test_lockstep_two_tendon_eye_loads_no_motor(ros_run, ros_probe, probe):
    """Nori's kinematic eye asks its two motors for steps with zero load, and publishes no tensions."""
    motors = Motors(ros_probe, ("tendon_1", "tendon_2"), [0.0, 0.0])
    node = ros_run("eye_plant_sim", "plant_sim", "--ros-args", "-p", "lockstep:=true", "-p", "camera_rate_hz:=0.0",
                   "-p", "model:=nori-pull-only", "-p", "real_time_factor:=100.0")
    probe.wait(lambda: len(probe.orientations) > 20, what="the two-tendon eye in lockstep")
    assert list(motors.steps[0].name) == ["tendon_1", "tendon_2"] and list(motors.steps[0].effort) == [0.0, 0.0]
    motors.positions = [math.radians(10.0), 0.0]                   # pulling tendon 1 turns the eye
    probe.wait(lambda: abs(probe.angles[-1].position[0]) > math.radians(1.0), what="the two-tendon eye to turn")
    assert not probe.tensions
    assert node.stop() == 0, node.output()


def test_simulation_core_checks_input_without_ros():
    from eye_plant_sim.simulation import PlantSimulation

    simulation = PlantSimulation(load_description(with_camera=False))
    rest = simulation.spindle_rad.copy()
    assert simulation.apply_motor_state(MUSCLES, rest + 0.01, 1.0) is None
    assert simulation.apply_motor_state(list(reversed(MUSCLES)), list(reversed(rest + 0.02)), 1.1) is None
    np.testing.assert_allclose(simulation.spindle_rad, rest + 0.02)            # matched by name, not order
    assert simulation.apply_motor_state(MUSCLES, rest, 0.5).startswith("time_backwards")
    assert simulation.apply_motor_state(MUSCLES, [math.inf] * 6, 1.2).startswith("non_finite")
    assert simulation.counters.accepted == 2 and simulation.counters.dropped_total == 2
    assert simulation.advance(simulation.time_s + 0.010) == 10                 # 1 kHz physics
    assert simulation.advance(simulation.time_s + 5.0) == 250 and simulation.skipped_s > 4.7


def test_lockstep_moving_head_takes_one_torque_per_tick_and_publishes_head_and_imus(ros_run, ros_probe, probe):
    """head:=free with the torque gate: each tick waits for its own head/torque, the head turns under it,
    head/orientation and both IMUs (400 Hz, covariances from the noise model) come out; a NaN torque is
    dropped and an over-limit one clamped, both counted."""
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import Imu

    rest = solve_equilibrium(EyeModel.from_description(load_description(with_camera=False)), np.eye(3))
    Motors(ros_probe, MUSCLES, rest.spindle_rad)
    heads = ros_probe.subscribe(QuaternionStamped, "head/orientation", 100)
    eye_imu, head_imu = ros_probe.subscribe(Imu, "eye/imu", 200), ros_probe.subscribe(Imu, "head/imu", 200)
    torques = ros_probe.publisher(WrenchStamped, "head/torque", 100)
    node = ros_run("eye_plant_sim", "plant_sim", "--ros-args", "-p", "lockstep:=true", "-p", "camera_rate_hz:=0.0",
                   "-p", "real_time_factor:=100.0", "-p", "head:=free", "-p", "imus:=true",
                   "-p", "head_torque_gate:=true")
    probe.wait(lambda: probe.diagnostic("head") == "free", what="the plant's diagnostics")
    time.sleep(0.5)
    assert not probe.orientations                                  # no torque yet: no tick

    def torque(stamp_ms, z):
        message = WrenchStamped()
        message.header.frame_id = "head"
        message.header.stamp = Time(sec=0, nanosec=stamp_ms * 1_000_000)
        message.wrench.torque.z = float(z)
        torques.publish(message)

    torque(0, math.nan)                                             # dropped: releases nothing
    for k in range(20):
        torque(5 * k, 100.0 if k == 10 else 5.0)                    # one per tick; tick 10's is clamped
    probe.wait(lambda: heads and _ns(heads[-1].header.stamp) == 100_000_000, what="the head state at 100 ms")
    time.sleep(0.5)
    assert [_ns(m.header.stamp) for m in probe.orientations] == [5_000_000 * k for k in range(1, 21)]
    assert heads[-1].header.frame_id == "world"
    yaw = 2.0 * math.atan2(heads[-1].quaternion.z, heads[-1].quaternion.w)
    assert yaw > 0.002                                              # turned left under the torque
    probe.wait(lambda: len(eye_imu) == 40 and len(head_imu) == 40, what="100 ms of IMU samples")
    assert [_ns(m.header.stamp) for m in eye_imu] == [2_500_000 * k for k in range(1, 41)]
    assert eye_imu[0].header.frame_id == "eye_imu" and head_imu[0].header.frame_id == "head_imu"
    assert eye_imu[0].orientation_covariance[0] == -1.0 and eye_imu[0].angular_velocity_covariance[0] > 0.0
    assert abs(eye_imu[0].linear_acceleration.z - 9.81) < 0.5      # gravity, as the rotating frame sees it
    assert head_imu[-1].angular_velocity.z > 0.1
    probe.wait(lambda: probe.diagnostic("head_torques_dropped_non_finite") == "1"
               and probe.diagnostic("head_torques_clamped") == "1", what="the head-torque counts")
    assert "dropped head/torque sample" in node.output()
    assert node.stop() == 0, node.output()
