"""The saccade_planner node over real DDS: a target in, a timed trajectory within the limits and a status out;
in real time, the landing it takes on message stamps, the corrective saccade and the adaptation (issue 11)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from scipy.spatial.transform import Rotation

from eye_controller.closed_loop import MissPrior, miss_rad
from eye_controller.plant_models import PlantModels
from eye_controller.targets import TorsionRule
from eye_description.description import load_description
from eye_description.frames import MUSCLES

pytestmark = pytest.mark.dds

TIMEOUT_S = 60.0




@pytest.fixture
def probe(ros_node):
    """A client node in its own context: publishes targets and the eye state, collects the planner's output."""
    from diagnostic_msgs.msg import DiagnosticStatus
    from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
    from trajectory_msgs.msg import JointTrajectory

    node = ros_node
    node.trajectories, node.statuses = [], []
    node.create_subscription(JointTrajectory, "eye/motor_trajectory", node.trajectories.append, 10)
    node.create_subscription(DiagnosticStatus, "eye/planner/status", node.statuses.append, 10)
    node.orientation_pub = node.create_publisher(QuaternionStamped, "eye/orientation", 10)
    node.gaze_pub = node.create_publisher(Vector3Stamped, "eye/target_gaze", 10)
    node.target_pub = node.create_publisher(QuaternionStamped, "eye/target", 10)
    return node


def quaternion_msg(xyzw, stamp_s: float = 0.0):
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import QuaternionStamped

    msg = QuaternionStamped()
    msg.header.frame_id = "head"
    nanoseconds = int(round(stamp_s * 1e9))
    msg.header.stamp = Time(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)
    msg.quaternion.x, msg.quaternion.y, msg.quaternion.z, msg.quaternion.w = (float(v) for v in xyzw)
    return msg


def gaze_msg(direction):
    from geometry_msgs.msg import Vector3Stamped

    msg = Vector3Stamped()
    msg.header.frame_id = "head"
    msg.vector.x, msg.vector.y, msg.vector.z = (float(v) for v in direction)
    return msg


def set_parameter(probe, wait_for, name, value):
    """Set one parameter of the running planner through its set_parameters service; its SetParametersResult."""
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    client = probe.create_client(SetParameters, "/saccade_planner/set_parameters")
    assert client.wait_for_service(timeout_sec=TIMEOUT_S)
    parameter_value = (ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value) if isinstance(value, str)
                       else ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value) if isinstance(value, bool)
                       else ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(value)))
    future = client.call_async(SetParameters.Request(parameters=[Parameter(name=name, value=parameter_value)]))
    wait_for(future.done, TIMEOUT_S, f"the answer to setting {name}")
    probe.destroy_client(client)
    return future.result().results[0]


def values(status) -> dict:
    return {kv.key: kv.value for kv in status.values}


def test_a_plan_no_driver_hears_is_refused_and_the_planner_says_what_it_waits_for(ros_run, ros_node, wait_for):
    """With the eye state but no reader matched on eye/motor_trajectory the planner is not ready and refuses a
    target as no_driver (the trajectory would reach no motor); once a driver's reader matches, it is ready and plans."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
    from trajectory_msgs.msg import JointTrajectory

    ros_run("eye_controller", "saccade_planner")
    statuses, readiness = [], []
    ros_node.create_subscription(DiagnosticStatus, "eye/planner/status", statuses.append, 10)
    ros_node.create_subscription(DiagnosticArray, "/diagnostics", lambda array: readiness.extend(
        status.message for status in array.status if status.name == "saccade_planner: counts"), 10)
    orientation_pub = ros_node.create_publisher(QuaternionStamped, "eye/orientation", 10)
    gaze_pub = ros_node.create_publisher(Vector3Stamped, "eye/target_gaze", 10)
    wait_for(lambda: ros_node.count_subscribers("eye/target_gaze") > 0 and ros_node.count_subscribers("eye/orientation")
             > 0 and ros_node.count_publishers("eye/planner/status") > 0, TIMEOUT_S, "the planner's topics")

    def waiting_for(message):
        orientation_pub.publish(quaternion_msg([0.0, 0.0, 0.0, 1.0]))
        return readiness and readiness[-1] == message

    wait_for(lambda: waiting_for("waiting for a driver on eye/motor_trajectory"), TIMEOUT_S, "the planner's readiness")
    gaze_pub.publish(gaze_msg([math.cos(0.1), math.sin(0.1), 0.0]))
    wait_for(lambda: statuses, TIMEOUT_S, "the refusal of a plan no driver hears")
    refused = values(statuses.pop(0))
    assert refused["accepted"] == "false" and refused["reason"] == "no_driver" and "no motor" in refused["detail"]

    trajectories = []
    ros_node.create_subscription(JointTrajectory, "eye/motor_trajectory", trajectories.append, 10)
    wait_for(lambda: waiting_for("ready"), TIMEOUT_S, "the planner ready once a driver's reader matched")
    gaze_pub.publish(gaze_msg([math.cos(0.1), math.sin(0.1), 0.0]))
    wait_for(lambda: statuses and trajectories, TIMEOUT_S, "a plan and its trajectory")
    assert values(statuses[0])["accepted"] == "true" and len(trajectories[0].points) > 1


def test_planner_node_plans_refuses_and_keeps_running(ros_run, probe, wait_for, tmp_path):
    node = ros_run("eye_controller", "saccade_planner")
    wait_for(lambda: probe.count_subscribers("eye/target_gaze") > 0 and probe.count_subscribers("eye/orientation") > 0,
             TIMEOUT_S, "the planner's subscriptions")

    # Before any eye orientation: refused, with the reason.
    wait_for(lambda: probe.count_publishers("eye/planner/status") > 0 and
             probe.get_subscriptions_info_by_topic("eye/planner/status") is not None, TIMEOUT_S, "the status publisher")
    probe.gaze_pub.publish(gaze_msg([1.0, 0.1, 0.0]))
    wait_for(lambda: probe.statuses, TIMEOUT_S, "the refusal of a target without an eye orientation")
    early = values(probe.statuses.pop(0))
    assert early["accepted"] == "false" and early["reason"] == "invalid_start" and "orientation" in early["detail"]

    # The eye at primary position; a target 12° left and 6° up.
    def send_orientation():
        probe.orientation_pub.publish(quaternion_msg([0.0, 0.0, 0.0, 1.0]))

    send_orientation()
    time.sleep(0.5)
    send_orientation()
    h, v = math.radians(12.0), math.radians(6.0)
    probe.gaze_pub.publish(gaze_msg([math.cos(v) * math.cos(h), math.cos(v) * math.sin(h), math.sin(v)]))
    wait_for(lambda: probe.trajectories and probe.statuses, TIMEOUT_S, "a trajectory and a status")

    trajectory = probe.trajectories[0]
    assert list(trajectory.joint_names) == list(MUSCLES)
    times = np.array([p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in trajectory.points])
    positions = np.array([p.positions for p in trajectory.points])
    assert np.all(np.diff(times) > 0) and 0.03 < times[-1] < 0.6
    limits = PlantModels(load_description()).motor_limits
    assert limits.command_violation(times, positions) == 0.0
    status = probe.statuses[0]
    assert status.message == "accepted" and values(status)["accepted"] == "true"
    assert float(values(status)["predicted_duration_ms"]) == pytest.approx(1e3 * times[-1], abs=0.5)

    # Bad input: a NaN quaternion target is refused with the reason; the node keeps going.
    probe.target_pub.publish(quaternion_msg([math.nan, 0.0, 0.0, 1.0]))
    wait_for(lambda: len(probe.statuses) >= 2, TIMEOUT_S, "the refusal of a NaN target")
    refused = values(probe.statuses[1])
    assert refused["accepted"] == "false" and refused["reason"] == "invalid_target" and "finite" in refused["detail"]

    # A burst of bad targets: every one is refused and counted, but the log says so about once a second.
    logged = node.output().count("dropped eye/target:")
    for _ in range(8):
        probe.target_pub.publish(quaternion_msg([math.nan, 0.0, 0.0, 1.0]))
        time.sleep(0.02)
    wait_for(lambda: len(probe.statuses) >= 10, TIMEOUT_S, "the refusals of a burst of NaN targets")
    assert all(values(s)["reason"] == "invalid_target" for s in probe.statuses[2:10])
    assert logged >= 1 and node.output().count("dropped eye/target:") - logged <= 2   # the first NaN's line, then few
    del probe.statuses[2:10]

    # Outside the workspace: refused with the statics' reason, and no trajectory.
    probe.gaze_pub.publish(gaze_msg([math.cos(0.6) * math.cos(0.7), math.cos(0.6) * math.sin(0.7), -math.sin(0.6)]))
    wait_for(lambda: len(probe.statuses) >= 3, TIMEOUT_S, "the refusal of an unreachable target")
    refused = values(probe.statuses[2])
    assert refused["reason"] == "outside_workspace" and refused["detail"]
    assert len(probe.trajectories) == 1

    # Still alive: a second valid target is planned.
    send_orientation()
    probe.gaze_pub.publish(gaze_msg([1.0, -0.1, 0.05]))
    wait_for(lambda: len(probe.trajectories) >= 2, TIMEOUT_S, "a second trajectory")
    wait_for(lambda: "target refused (outside_workspace)" in node.output(), TIMEOUT_S, "the refusal in the log")

    # Parameters are validated when set at run time: a bad one is rejected, a good one taken.
    assert set_parameter(probe, wait_for, "solver", "cplex").successful is False
    assert set_parameter(probe, wait_for, "torsion_mode", "sideways").successful is False
    assert set_parameter(probe, wait_for, "pulleys", "fixed").successful is False     # the routing is fixed at start
    assert set_parameter(probe, wait_for, "weight_energy", 5.0).successful is True
    assert set_parameter(probe, wait_for, "correction_threshold_rad", -0.1).successful is False   # outside its range
    assert "dropped eye/target" in node.output()

    # The closed loop in real time: a landing 1° off the target, stamped after the plan's settling, gets one
    # corrective saccade to the corrected aim; with correction off, none, but adaptation learns.
    primary = np.array([1.0, 0.0, 0.0])
    for correct in (True, False):
        assert set_parameter(probe, wait_for, "correction_enabled", correct).successful is True
        send_orientation()
        statuses, trajectories = len(probe.statuses), len(probe.trajectories)
        direction = np.array([1.0, -0.1, 0.05]) / np.linalg.norm([1.0, -0.1, 0.05])
        probe.gaze_pub.publish(gaze_msg(direction))
        wait_for(lambda: len(probe.trajectories) > trajectories and len(probe.statuses) > statuses, TIMEOUT_S,
                 "a primary plan")
        plan = values(probe.statuses[statuses])
        assert plan["saccade"] == "primary" and plan["trial"] and plan["aim_correction_deg"] is not None
        target = TorsionRule().target(direction, start=Rotation.identity())
        landed = target * Rotation.from_rotvec(np.radians([0.0, 1.0, 0.0]))
        check_s = float(plan["landing_check_s"])
        for stamp_s in (check_s - 0.15, check_s + 0.01):             # still over the last 0.1 s
            probe.orientation_pub.publish(quaternion_msg(landed.as_quat(), stamp_s))
            time.sleep(0.1)                                           # the state's QoS keeps only the newest
        wait_for(lambda: any(values(s).get("saccade") == "landing" for s in probe.statuses[statuses + 1:]), TIMEOUT_S,
                 "the landing's status")
        landing = next(values(s) for s in probe.statuses[statuses + 1:] if values(s).get("saccade") == "landing")
        assert landing["after"] == "primary" and float(landing["miss_deg"]) == pytest.approx(1.0, abs=1e-3)
        assert landing["settled"] == "true" and landing["correction_enabled"] == str(correct).lower()
        if correct:
            assert landing["decision"] == "corrective" and landing["adaptation_updated"] == "false"
            wait_for(lambda: len(probe.trajectories) > trajectories + 1, TIMEOUT_S, "the corrective trajectory")
            wait_for(lambda: any(values(s).get("saccade") == "corrective" for s in probe.statuses), TIMEOUT_S,
                     "the corrective saccade's status")
            corrective = next(values(s) for s in probe.statuses if values(s).get("saccade") == "corrective")
            assert corrective["accepted"] == "true" and corrective["trial"] == plan["trial"]
            # The aim that the landing explains through the nominal model's uncertainty (closed_loop.MissPrior):
            # past the target against the 1° miss, by less than 1° where the model expects the robot to overshoot.
            expected = MissPrior.from_models(PlantModels(load_description())).aim(target, [(target, landed)])
            assert 0.5 < math.degrees(miss_rad(target, expected)) < 1.5
            assert float(corrective["aim_correction_deg"]) == pytest.approx(math.degrees(miss_rad(target, expected)),
                                                                            abs=0.01)
        else:
            assert landing["decision"] == "correction_off" and landing["adaptation_updated"] == "true"
            assert int(landing["adaptation_updates"]) == 1
            assert len(probe.trajectories) == trajectories + 1
    probe.orientation_pub.publish(quaternion_msg([0.0, 0.0, 0.0, 0.0], check_s + 0.02))   # not a rotation: dropped
    wait_for(lambda: node.output().count("dropped eye/orientation") >= 1, TIMEOUT_S, "the bad landing logged")

    # A new calibration between trials, without a restart: a physically impossible one is refused with its field
    # named and the planner keeps its model; a good one is taken, and the next trial plans with it.
    import yaml

    from eye_description.calibration import write_calibration
    from eye_plant_sim.robot import perturbed_robot

    good, bad = tmp_path / "calibration.yaml", tmp_path / "negative_stiffness.yaml"
    write_calibration(perturbed_robot(11)[0], good)
    data = yaml.safe_load(good.read_text())
    data["muscles"]["IR"]["stiffness"]["value"] = -10.0
    bad.write_text(yaml.safe_dump(data))
    refused = set_parameter(probe, wait_for, "calibration_file", str(bad))
    assert refused.successful is False and "muscles.IR.stiffness" in refused.reason
    assert set_parameter(probe, wait_for, "calibration_file", str(good)).successful is True
    statuses = len(probe.statuses)
    send_orientation()
    probe.gaze_pub.publish(gaze_msg([1.0, 0.1, -0.05]))
    wait_for(lambda: len(probe.statuses) > statuses, TIMEOUT_S, "a plan with the new calibration")
    after = values(probe.statuses[statuses])
    assert after["accepted"] == "true" and after["model"] == str(good) and int(after["trial"]) > int(plan["trial"])
    assert node.stop() == 0, node.output()
