"""The driver node's safety shell (issue 12), in process on the in-process fake bus with real rclpy topics and
services: the operator's reset and reboot services, a plan dropped on a fault, NaN for a silent motor,
/diagnostics ERROR naming the cable and the port, plan stamps refused, and the runtime tension limit bounded by
the description. The fault detection and reaction themselves are measured on the driver core
(test_dynamixel_safety.py), in process and over the pty."""

from __future__ import annotations

import dataclasses
import math
import time

import pytest
import rclpy
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from eye_description.description import load_description
from eye_description.frames import MUSCLES
from eye_dynamixel_driver.control_table import HardwareError
from eye_dynamixel_driver.dynamixel_driver_node import DynamixelDriverNode

pytestmark = pytest.mark.dds
SR = MUSCLES.index("SR")  # ID 3


class Operator:
    """The driver node and a node of the operator's in one context and one executor: topics, services."""

    def __init__(self, **parameters):
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        overrides = [Parameter(name, value=value) for name, value in parameters.items()]
        self.driver = DynamixelDriverNode(context=self.context, parameter_overrides=overrides)
        self.node = rclpy.create_node("operator", context=self.context)
        self.states: list[JointState] = []
        self.diagnostics: list[DiagnosticArray] = []
        self.node.create_subscription(JointState, "eye/motor_states", self.states.append, 100)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self.diagnostics.append, 10)
        self.trajectories = self.node.create_publisher(JointTrajectory, "eye/motor_trajectory", 10)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.driver)
        self.executor.add_node(self.node)

    def spin_until(self, condition, what: str, timeout_s: float = 20.0) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)
            if condition():
                return
        pytest.fail(f"timed out after {timeout_s} s waiting for {what}")

    def call(self, service: str) -> Trigger.Response:
        client = self.node.create_client(Trigger, service)
        self.spin_until(client.service_is_ready, f"service {service}")
        future = client.call_async(Trigger.Request())
        self.spin_until(future.done, f"the reply of {service}")
        return future.result()

    def send_plan(self, stamp_s: float, position_rad: float, duration_s: float) -> None:
        plan = JointTrajectory(joint_names=list(MUSCLES), points=[JointTrajectoryPoint(
            positions=[position_rad] * 6, time_from_start=Duration(sec=int(duration_s),
                                                                    nanosec=int(duration_s % 1 * 1e9)))])
        plan.header.stamp.sec, plan.header.stamp.nanosec = int(stamp_s), int(stamp_s % 1 * 1e9)
        self.trajectories.publish(plan)

    def now_s(self) -> float:
        return self.driver.get_clock().now().nanoseconds * 1e-9

    def bus_status(self):
        return self.diagnostics[-1].status[0] if self.diagnostics else None

    def value(self, status, key: str) -> str | None:
        return next((v.value for v in status.values if v.key == key), None)

    def close(self) -> None:
        self.driver.driver.shutdown()
        self.driver.destroy_node()
        self.node.destroy_node()
        self.context.try_shutdown()


@pytest.fixture(scope="module")
def operator():
    """One driver node (the robot's defaults, on the in-process fake bus) for every test here; each test starts
    and ends with no fault latched and no plan."""
    operator = Operator()
    operator.spin_until(lambda: len(operator.states) > 5, "motor states")
    yield operator
    operator.close()


@pytest.fixture(autouse=True)
def idle(operator):
    assert operator.driver.driver.fault is None and operator.driver.plan is None
    yield
    assert operator.driver.driver.fault is None


def sr_status(operator):
    return next(s for s in operator.diagnostics[-1].status if s.name == "dynamixel_driver: SR")


def test_a_hardware_error_drops_the_plan_and_only_the_operator_clears_it(operator):
    """Reboot refused while a plan runs; an overload on SR during the plan drops the plan (the motors stop
    following it), /diagnostics goes ERROR at once naming SR and the port; the reset is refused while SR reports
    the overload; after the operator's reboot (allowed now: the plan is gone) the reset clears the fault."""
    assert operator.driver.driver.config.mode.value == "current_based_position"  # the description's tension cap
    operator.send_plan(operator.now_s() + 0.1, 0.4, 4.0)  # 0.1 rad/s
    operator.spin_until(lambda: operator.driver.plan is not None, "the plan")
    refused = operator.call("eye/reboot")
    assert not refused.success and "plan is running" in refused.message
    operator.spin_until(lambda: operator.states[-1].position[0] > 0.05, "the motors following the plan")

    operator.driver.fake_bus.devices[3].raise_hardware_error(HardwareError.OVERLOAD)
    operator.spin_until(lambda: operator.driver.driver.fault is not None, "the fault")
    assert operator.driver.plan is None
    operator.spin_until(lambda: operator.bus_status() is not None and operator.value(operator.bus_status(), "fault")
                        == "hardware_error", "ERROR on /diagnostics")
    bus = operator.bus_status()
    assert bus.level == b"\x02" and "SR" in bus.message and "port fake" in bus.message, bus.message
    sr = sr_status(operator)
    assert sr.level == b"\x02" and "overload" in sr.message and sr.hardware_id == "dynamixel id 3 on fake"
    held, count = operator.states[-1].position[0], len(operator.states)
    operator.spin_until(lambda: len(operator.states) > count + 40, "40 states while faulted", 10.0)
    assert abs(operator.states[-1].position[0] - held) < 0.01  # MR holds: the plan (to 0.4 rad) is gone
    operator.send_plan(operator.now_s() + 0.1, 0.4, 4.0)  # refused while faulted
    operator.spin_until(lambda: operator.driver.driver.counts["rejected_faulted"] >= 1, "the plan refused")
    assert operator.driver.plan is None

    refused = operator.call("eye/reset_fault")
    assert not refused.success and "SR" in refused.message and "overload" in refused.message
    assert operator.driver.driver.fault is not None
    rebooted = operator.call("eye/reboot")
    assert rebooted.success and "stays latched" in rebooted.message
    assert operator.driver.driver.fault is not None
    cleared = operator.call("eye/reset_fault")
    assert cleared.success, cleared.message
    assert operator.driver.driver.fault is None and operator.driver.driver.torque_enabled


def test_a_silent_motor_is_published_as_nan_and_latches_after_its_misses(operator):
    bus = operator.driver.fake_bus
    bus.faults = dataclasses.replace(bus.faults, mute_ids=frozenset({3}))
    operator.spin_until(lambda: math.isnan(operator.states[-1].position[SR]), "NaN for SR")
    state = operator.states[-1]
    assert all(math.isfinite(p) for row, p in enumerate(state.position) if row != SR)
    assert math.isnan(state.velocity[SR]) and math.isnan(state.effort[SR])
    operator.spin_until(lambda: operator.driver.driver.fault is not None, "the silent-motor fault")
    assert operator.driver.driver.fault.kind == "silent_motor" and operator.driver.driver.fault.ids == (3,)
    operator.spin_until(lambda: operator.diagnostics and operator.value(operator.bus_status(), "fault") ==
                        "silent_motor" and "silent" in sr_status(operator).message, "ERROR on /diagnostics, SR silent")
    assert "cable SR" in operator.bus_status().message and sr_status(operator).level == b"\x02"
    assert not operator.call("eye/reset_fault").success  # SR still silent
    bus.faults = dataclasses.replace(bus.faults, mute_ids=frozenset())
    operator.spin_until(lambda: not operator.driver.driver.silent_ids, "SR answering again")
    assert operator.call("eye/reset_fault").success
    operator.spin_until(lambda: math.isfinite(operator.states[-1].position[SR]), "SR's state again")


def test_plan_stamps_are_checked_against_the_clock_and_the_tension_limit_against_the_description(operator):
    """A plan due 1 s ago (beyond the 0.1 s tolerance) or 100 s ahead (beyond 10 s) is refused and counted; one
    due now is taken. max_tension_n can be lowered at run time, never raised past the description's maximum."""
    driver = operator.driver
    starts, rejected = dict(driver.plan_starts), driver.driver.counts["rejected_trajectory"]
    operator.send_plan(operator.now_s() - 1.0, 0.0, 1.0)
    operator.send_plan(operator.now_s() + 100.0, 0.0, 1.0)
    operator.spin_until(lambda: driver.plan_starts["stale"] == starts["stale"] + 1 and
                        driver.plan_starts["ahead"] == starts["ahead"] + 1, "the refused plans")
    assert driver.plan is None and driver.driver.counts["rejected_trajectory"] == rejected + 2
    operator.send_plan(operator.now_s() + 0.5, 0.0, 1.0)
    operator.spin_until(lambda: driver.plan is not None, "the plan due in 0.5 s")
    assert driver.plan_starts["on_time"] == starts["on_time"] + 1
    driver.plan = None

    maximum = load_description().cables.max_tension_n
    monitor = driver.driver.tension_monitor
    try:
        assert not driver.set_parameters([Parameter("max_tension_n", value=maximum + 1.0)])[0].successful
        assert monitor.limits.max_tension_n == maximum
        assert driver.set_parameters([Parameter("max_tension_n", value=maximum / 2)])[0].successful
        assert monitor.limits.max_tension_n == maximum / 2
        assert driver.driver.config.tension_limits.max_tension_n == maximum / 2
    finally:
        driver.set_parameters([Parameter("max_tension_n", value=maximum)])
