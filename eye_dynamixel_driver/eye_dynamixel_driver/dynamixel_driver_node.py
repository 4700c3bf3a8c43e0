"""ROS 2 node ``dynamixel_driver``: six XM430-W210-R (or the fake bus) on the eye's topics.

Topics (relative names, so ``/eye/...`` in the root namespace):

- subscribes ``eye/motor_commands`` (sensor_msgs/JointState): ``position`` = spindle angle,
  rad; ``effort`` = goal current, A (used in the current modes; in current-based position mode
  it caps the cable tension). Empty ``name`` means all joints in the configured order.
- subscribes ``eye/motor_trajectory`` (trajectory_msgs/JointTrajectory): a timed plan of spindle
  angles (``effort`` = goal currents), started at ``header.stamp`` (0: on arrival) and sampled
  every cycle; a new plan or a command replaces it.
- with ``port: fake``, subscribes ``eye/cable_tensions`` (sensor_msgs/JointState, effort = N per
  cable): the fake motors' load torque is tension x spindle radius (eye_description).
- publishes ``eye/motor_states`` (sensor_msgs/JointState) each cycle: position rad, velocity
  rad/s, effort = present current A; names as ``joint_names``; stamped with the cycle's time.
- publishes ``/diagnostics`` (diagnostic_msgs/DiagnosticArray) once a wall second: per-motor
  hardware errors, temperature, voltage, watchdog; driver counts, and the bus cycle's achieved
  rate against ``cycle_rate_hz`` with its worst gap and late cycles (WARN below
  ``rate_warn_fraction``, ERROR below ``rate_error_fraction``), and the cycles that overran
  their period on the bus (on the robot a late cycle is a real event).
- services ``eye/torque_enable`` (std_srvs/SetBool), ``eye/reboot`` (std_srvs/Trigger; refused while a
  plan runs) and ``eye/reset_fault`` (std_srvs/Trigger: the operator clears the latched fault).

**Safety** (issue 12; the core is :mod:`.driver` and :mod:`.safety`): the motors run the description's
firmware cap (``mode`` current-based position, Current Limit and Position D Gain from
``safety_settings``), checked at bring-up (written only with ``write_firmware_settings``; a motor in
overload or overheating is rebooted only with ``reboot_at_bring_up`` or through ``eye/reboot``). A
hardware error, an over-tension or a slack cable (the tension estimated from present current; limit
``max_tension_n``, never above the description's), a motor silent for ``silent_misses`` reads, or a lost
serial port latches the fault state: the plan is dropped, the motors hold (the faulted one torque off),
commands are refused and ``/diagnostics`` shows ERROR naming the cable and the port, until
``eye/reset_fault``. A silent motor's position, velocity and effort are published as NaN. A plan whose
``header.stamp`` lies more than ``plan_late_tolerance_s`` in the past or ``plan_max_lead_s`` in the
future is refused and counted (``plans_stale``, ``plans_ahead``); one that starts late within the
tolerance, or unstamped, is counted (``plans_late``, ``plans_unstamped``: in lockstep, where its start
depends on delivery, with a warning).

**Lockstep** (``lockstep: true``, with ``port: fake`` only; the sim profile): there is no cycle
timer. The driver runs one bus cycle for each ``eye/motor_step`` (sensor_msgs/JointState from the
plant, :mod:`eye_plant_sim.lockstep`): the fake motors advance to its ``header.stamp`` under its
efforts as load torques (N·m), and it publishes ``eye/motor_motion`` (trajectory_msgs/JointTrajectory,
stamped with the step's start): the emulated spindles' angle (rad) and speed (rad/s) after each
1 ms control period of the step, which the plant integrates the eye with (the cable is driven by
the spindle itself, not by the 1.5 mrad steps of its position register). Then the plan is sampled
at that time, the bus cycle runs, and the state is published stamped with it: the motion does not
depend on the cycle, so the plant integrates the eye while the driver runs it. So the motors, and
everything the plan does, run on simulated time.

Torque goes off on Ctrl-C, SIGTERM and any exit; the Bus Watchdog stops the motors if the
process dies without that.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.time import Time
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from eye_description.description import load_description
from eye_description.diagnostics import RateLog, declare_rate_thresholds, status
from eye_description.frames import MUSCLES
from eye_description.node_main import spin_node
from eye_description.parameters import declare
from eye_description.rate_monitor import ERROR, OK, WARN, RateMonitor

from . import units
from .driver import MAX_CURRENT_LIMIT_A, ControlMode, DriverConfig, DriverError, DynamixelDriver
from .cable_load import subscribe_cable_tensions
from .fake_bus import FakeBus, by_joint
from .port import FAKE_PORT, PortError, open_port
from .safety import TensionLimits
from .trajectory import PLAN_STARTS, MotorPlan, PlanError, plan_start

FAKE_WATCHDOG_S = 2.54
"""The in-process fake bus dies with the driver, so its watchdog guards nothing: a trip there would only come
from the whole process stalling on a loaded machine, and would stop a simulated experiment for nothing."""

RUNTIME_PARAMETERS = ("max_velocity_rad_s", "max_current_rate_a_s", "cycle_rate_hz", "max_tension_n")
"""Parameters that may change while running; the rest configure the motors at bring-up (read-only)."""


def _stamp_to_s(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


class DynamixelDriverNode(Node):
    def __init__(self, **node_options):
        """``node_options`` go to rclpy's Node (a context, parameter overrides)."""
        super().__init__("dynamixel_driver", **node_options)
        description = load_description()
        self.spindle_radius_m = description.cables.spindle_radius_m
        safety = description.safety
        max_tension_n = description.cables.max_tension_n
        p = functools.partial(declare, self)
        port_name = p("port", FAKE_PORT, "serial device (/dev/ttyUSB0, /dev/serial/by-id/...) or 'fake'", read_only=True)
        baud = p("baud", 1_000_000, "bus bit rate, bps (dynamixel_sdk-supported rates)", (9600, 4_500_000),
                 read_only=True)
        ids = p("ids", [1, 2, 3, 4, 5, 6], "Dynamixel IDs, one per joint", read_only=True)
        names = p("joint_names", list(MUSCLES), "joint (cable) names, in ids order", read_only=True)
        mode = p("mode", ControlMode.from_register(safety.operating_mode).value,
                 "position | current_based_position | current (default: the description's safety_settings, the "
                 "tension cap)", read_only=True)
        monitor = p("tension_monitor", True, "estimate each cable's tension from present current and latch a fault "
                    "on over-tension or slack (position modes)", read_only=True)
        tension = p("max_tension_n", max_tension_n, f"the tension monitor's maximum cable tension, N (at most the "
                    f"description's {max_tension_n:g} N)", (0.1, max_tension_n))
        config = DriverConfig.from_description(
            description,
            ids=tuple(ids), joint_names=tuple(names), mode=ControlMode(mode),
            write_firmware_settings=p("write_firmware_settings", port_name == FAKE_PORT,
                                      "write firmware safety settings that differ from the description at bring-up "
                                      "(EEPROM, torque off) instead of refusing the torque-on (default: true only "
                                      "with port 'fake', whose emulated motors start at factory settings)",
                                      read_only=True),
            reboot_at_bring_up=p("reboot_at_bring_up", False, "reboot at bring-up a motor that reports a hardware "
                                 "error (overload, overheating); default: come up faulted for an operator to look",
                                 read_only=True),
            tension_limits=(TensionLimits.from_description(description, max_tension_n=tension)
                            if monitor else None),
            position_min_rad=p("position_min_rad", safety.position_limit_min_rad, "lowest spindle goal, rad",
                               (-math.pi, math.pi), read_only=True),
            position_max_rad=p("position_max_rad", safety.position_limit_max_rad, "highest spindle goal, rad",
                               (-math.pi, math.pi), read_only=True),
            current_limit_a=p("current_limit_a", safety.current_limit_a,
                              "largest goal current and the motors' Current Limit, A (default: the description's "
                              "safety_settings, the tension cap)", (float(units.current_to_a(1)), MAX_CURRENT_LIMIT_A),
                              read_only=True),
            max_velocity_rad_s=p("max_velocity_rad_s", min(7.9, safety.velocity_limit_rad_s),
                                 "largest rate of change of the written goal position, rad/s (at most the motors' "
                                 "Velocity Limit)", (0.01, safety.velocity_limit_rad_s)),
            max_current_rate_a_s=p("max_current_rate_a_s", 50.0, "largest rate of change of the goal current, A/s",
                                   (0.01, 1000.0)),
            profile_velocity_rad_s=p("profile_velocity_rad_s", 0.0, "motor profile velocity, rad/s (0: none)",
                                     (0.0, 100.0), read_only=True),
            profile_acceleration_rad_s2=p("profile_acceleration_rad_s2", 0.0, "motor profile acceleration, "
                                          "rad/s^2 (0: none)", (0.0, 10000.0), read_only=True),
            watchdog_s=p("watchdog_s", FAKE_WATCHDOG_S if port_name == FAKE_PORT else 0.1,
                         "Bus Watchdog: the motors stop this long after the last packet, s (default 0.1; 2.54 "
                         "with port 'fake', whose bus dies with the driver)", (0.02, 2.54), read_only=True),
            retries=p("retries", 2, "extra attempts per read within a cycle", (0, 10), read_only=True),
            status_period_cycles=p("status_period_cycles", 20, "cycles between watchdog/voltage/temperature reads",
                                   (0, 10000), read_only=True),
            silent_misses=p("silent_misses", 5, "reads in a row a motor may miss before the fault latches",
                            (1, 1000), read_only=True),
        )
        self.plan_late_tolerance_s = p("plan_late_tolerance_s", 0.1, "a plan stamped to start more than this in the "
                                       "past is refused, s", (0.0, 10.0))
        self.plan_max_lead_s = p("plan_max_lead_s", 10.0, "a plan stamped to start more than this in the future is "
                                 "refused, s", (0.0, 3600.0))
        self.cycle_rate_hz = p("cycle_rate_hz", 200.0, "bus cycle rate, Hz", (1.0, 1000.0))
        self.lockstep = p("lockstep", False, "run one bus cycle per eye/motor_step of the plant, on its simulated "
                          "time (port 'fake' only)", read_only=True)
        warn_fraction, error_fraction = declare_rate_thresholds(self)
        if self.lockstep and port_name != FAKE_PORT:
            raise ValueError(f"lockstep needs port 'fake' (its motors run on simulated time), got {port_name!r}")
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        #: Lockstep: the time of the last bus cycle, ns of simulated time.
        self._cycle_ns = 0
        clock = (lambda: self._cycle_ns * 1e-9) if self.lockstep else time.monotonic
        self.fake_bus = FakeBus(config.ids, baud_bps=baud, clock=clock) if port_name == FAKE_PORT else None
        if self.lockstep:
            self.fake_bus.step_on_io = False  # the motors advance only at each step, to its time
            self.fake_bus.record_motion = True
        self.port = open_port(port_name, baud, fake_bus=self.fake_bus, warn=self.get_logger().warning)
        self.driver = DynamixelDriver(self.port, config, clock=clock, logger=self.get_logger())
        try:
            found = self.driver.bring_up()
        except DriverError:
            self.driver.shutdown()  # some motors may already hold torque
            raise
        self.get_logger().info(f"{port_name} at {baud} bps: {len(found)} XM430-W210 "
                               f"{dict(zip(config.joint_names, config.ids))}, mode {config.mode.value}, torque on "
                               f"at the present position, watchdog {config.watchdog_s * 1e3:.0f} ms")
        self.plan: MotorPlan | None = None
        self.bad_messages = 0
        self._rate = RateMonitor("bus cycle", self.cycle_rate_hz, warn_fraction=warn_fraction,
                                 error_fraction=error_fraction)
        self._rate_log = RateLog(self)
        #: Real time: cycles whose bus transactions took longer than the cycle period (in all, and since
        #: the last diagnostics), and the longest cycle, s.
        self.overruns = 0
        self._window_overruns = 0
        self._longest_cycle_s = 0.0
        #: Plans by how their stamped start stood to the clock on arrival (trajectory.PLAN_STARTS).
        self.plan_starts = dict.fromkeys(PLAN_STARTS, 0)
        #: The latched fault last published on /diagnostics.
        self._reported_fault = None
        self._last_state: JointState | None = None

        self.state_pub = self.create_publisher(JointState, "eye/motor_states", 10)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(JointState, "eye/motor_commands", self._on_command, 10)
        self.create_subscription(JointTrajectory, "eye/motor_trajectory", self._on_trajectory, 10)
        if self.lockstep:
            self.create_subscription(JointState, "eye/motor_step", self._on_motor_step, 10)
            self.motion_pub = self.create_publisher(JointTrajectory, "eye/motor_motion", 10)
            self._last_motion: JointTrajectory | None = None
        elif self.fake_bus is not None:
            subscribe_cable_tensions(self, self.fake_bus, self.driver.config.joint_names, self.spindle_radius_m,
                                     lambda problem: self._bad("eye/cable_tensions", problem))
        self.create_service(SetBool, "eye/torque_enable", self._on_torque_enable)
        self.create_service(Trigger, "eye/reboot", self._on_reboot)
        self.create_service(Trigger, "eye/reset_fault", self._on_reset_fault)
        self.cycle_timer = None if self.lockstep else self.create_timer(1.0 / self.cycle_rate_hz, self._on_cycle)
        self.create_timer(1.0, self._publish_diagnostics, clock=self._steady)

    # -- parameters ---------------------------------------------------------------------------
    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        changes = {}
        for parameter in parameters:
            if parameter.name in ("plan_late_tolerance_s", "plan_max_lead_s"):
                continue  # read where used
            if parameter.name not in RUNTIME_PARAMETERS:
                return SetParametersResult(successful=False,
                                           reason=f"{parameter.name} is set at bring-up; restart the driver")
            if parameter.type_ not in (Parameter.Type.DOUBLE, Parameter.Type.INTEGER) \
                    or not math.isfinite(parameter.value):
                return SetParametersResult(successful=False, reason=f"{parameter.name} must be a finite number")
            changes[parameter.name] = float(parameter.value)
        rate = changes.pop("cycle_rate_hz", None)
        if rate is not None and self.lockstep:
            return SetParametersResult(successful=False, reason="in lockstep the plant's steps set the cycle rate")
        tension = changes.pop("max_tension_n", None)
        config = self.driver.config
        if tension is not None and config.tension_limits is None:
            return SetParametersResult(successful=False, reason="the tension monitor is off (tension_monitor)")
        try:
            if tension is not None:
                changes["tension_limits"] = dataclasses.replace(config.tension_limits, max_tension_n=tension)
            config = dataclasses.replace(config, **changes)
            self.driver.reconfigure(config)
        except ValueError as error:
            return SetParametersResult(successful=False, reason=str(error))
        if rate is not None:
            self.cycle_rate_hz = rate
            self._rate.set_rate(rate)
            self.cycle_timer.cancel()
            self.destroy_timer(self.cycle_timer)
            self.cycle_timer = self.create_timer(1.0 / rate, self._on_cycle)
        return SetParametersResult(successful=True)

    # -- inputs ---------------------------------------------------------------------------------
    def _bad(self, what: str, problem: str) -> None:
        self.bad_messages += 1
        self.get_logger().warning(f"dropped {what}: {problem} ({self.bad_messages} bad messages so far)",
                                  throttle_duration_sec=1.0)

    def _on_command(self, msg: JointState) -> None:
        self.plan = None
        result = self.driver.command(list(msg.name), list(msg.position), list(msg.effort))
        if not result.accepted:
            self._bad("eye/motor_commands", result.problem)
        elif result.clamped:
            self.get_logger().warning(f"clamped to the limits: {result.clamped}", throttle_duration_sec=1.0)

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        now = self._now_s()
        start, kind = plan_start(_stamp_to_s(msg.header.stamp), now, self.get_parameter("plan_late_tolerance_s").value,
                                 self.get_parameter("plan_max_lead_s").value)
        self.plan_starts[kind] += 1
        if kind in ("stale", "ahead"):
            self.driver.counts["rejected_trajectory"] += 1
            self._bad("eye/motor_trajectory", f"{kind} plan: stamped to start at {start:.3f} s, the clock reads "
                      f"{now:.3f} s (limits: {self.get_parameter('plan_late_tolerance_s').value:g} s late, "
                      f"{self.get_parameter('plan_max_lead_s').value:g} s ahead)")
            return
        if self.lockstep and kind in ("late", "unstamped"):
            # Started on arrival, or due before the cycle just run: where it starts depends on delivery.
            self.get_logger().warning(f"lockstep: {kind} plan on eye/motor_trajectory (start {start:.3f} s, last "
                                      f"cycle {now:.3f} s): its timing is not repeatable", throttle_duration_sec=5.0)
        if self.driver.fault is not None:
            self.driver.counts["rejected_faulted"] += 1
            self._bad("eye/motor_trajectory", f"the driver is in the fault state ({self.driver.fault.kind}); an "
                      f"operator must reset it (eye/reset_fault)")
            return
        points = list(msg.points)
        try:
            plan = MotorPlan.build(msg.joint_names, start, [_stamp_to_s(point.time_from_start) for point in points],
                                   [point.positions for point in points], [point.velocities for point in points],
                                   [point.effort for point in points], known_joints=self.driver.config.joint_names,
                                   ramp_from_rad=dict(zip(self.driver.config.joint_names,
                                                          self.driver.goal_position_rad)))
        except (PlanError, ValueError, TypeError) as error:
            self.driver.counts["rejected_trajectory"] += 1
            self._bad("eye/motor_trajectory", str(error))
            return
        self.plan = plan

    def _on_motor_step(self, msg: JointState) -> None:
        """Lockstep: advance the fake motors to the step's time under its loads, publish their motion, then run
        the bus cycle there (the plant's next step waits for the motion, not for the cycle)."""
        step_ns = Time.from_msg(msg.header.stamp).nanoseconds
        if step_ns <= self._cycle_ns:
            if step_ns == self._cycle_ns and self._last_motion is not None:
                self.motion_pub.publish(self._last_motion)  # the plant asked again: its copy was lost or late
            return
        try:
            load = by_joint(msg.name, msg.effort, self.driver.config.joint_names, "load torque")
        except ValueError as error:
            self._bad("eye/motor_step", str(error))
            return
        self.fake_bus.set_load_torque(load)
        start_ns, self._cycle_ns = self._cycle_ns, step_ns
        self.fake_bus.advance()
        self._publish_motion(start_ns)
        self._on_cycle()

    def _publish_motion(self, start_ns: int) -> None:
        """Lockstep: the fake spindles' motion over the step just taken, each 1 ms control period, for the plant."""
        motion = self.fake_bus.motion
        message = JointTrajectory(joint_names=list(self.driver.config.joint_names))
        message.header.stamp = Time(nanoseconds=start_ns, clock_type=ClockType.ROS_TIME).to_msg()
        for t, position, velocity in zip(motion.times_s, motion.positions_rad, motion.velocities_rad_s):
            point = JointTrajectoryPoint(positions=position.tolist(), velocities=velocity.tolist())
            point.time_from_start = Duration(nanoseconds=int(round(t * 1e9)) - start_ns).to_msg()
            message.points.append(point)
        self.motion_pub.publish(message)
        self._last_motion = message

    def _on_torque_enable(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        try:
            self.plan = None
            self.driver.set_torque(request.data)
            response.success, response.message = True, f"torque {'on at the present position' if request.data else 'off'}"
        except DriverError as error:
            response.success, response.message = False, str(error)
        return response

    def _plan_running(self) -> bool:
        """A plan is due or under way (not yet past its last knot)."""
        return self.plan is not None and self._now_s() <= self.plan.end_s

    def _on_reboot(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        try:
            self.driver.reboot(plan_running=self._plan_running())
            self.plan = None
            response.success, response.message = True, ("rebooted; the fault stays latched until eye/reset_fault"
                                                         if self.driver.fault else "rebooted and brought up again")
        except DriverError as error:
            response.success, response.message = False, str(error)
        self.get_logger().warning(f"eye/reboot: {response.message}")
        return response

    def _on_reset_fault(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        try:
            response.success, response.message = True, self.driver.reset_fault()
        except DriverError as error:
            response.success, response.message = False, str(error)
        self.get_logger().warning(f"eye/reset_fault: {response.message}")
        return response

    # -- the cycle --------------------------------------------------------------------------------
    def _now_s(self) -> float:
        """The driver's time, s: the last cycle's simulated time in lockstep, else the node clock."""
        return self._cycle_ns * 1e-9 if self.lockstep else self.get_clock().now().nanoseconds * 1e-9

    def _on_cycle(self) -> None:
        started = time.monotonic()
        if self.plan is not None:
            sample = self.plan.sample(self._now_s())
            if sample is not None:
                positions, currents = sample
                self.driver.command(self.plan.joint_names, positions, currents or ())
        state = self.driver.cycle()
        if self.driver.fault is not None and self.plan is not None:
            self.plan = None
            self.get_logger().error(f"plan dropped: {self.driver.fault.kind} fault latched; the motors hold")
        if self.driver.fault is not self._reported_fault:
            self._reported_fault = self.driver.fault
            self._publish_diagnostics()  # a fault's ERROR goes out at once, not at the next second
        if self.lockstep:
            self._rate.tick(self._cycle_ns * 1e-9)
        else:
            took = time.monotonic() - started
            self._longest_cycle_s = max(self._longest_cycle_s, took)
            self._window_overruns += took > 1.0 / self.cycle_rate_hz
            self._rate.tick(started)
        if state is None:
            return
        msg = JointState()
        msg.header.stamp = (Time(nanoseconds=self._cycle_ns, clock_type=ClockType.ROS_TIME) if self.lockstep
                            else self.get_clock().now()).to_msg()
        msg.name = list(self.driver.config.joint_names)
        msg.position, msg.velocity, msg.effort = state.position_rad, state.velocity_rad_s, state.current_a
        self.state_pub.publish(msg)
        self._last_state = msg

    def _publish_diagnostics(self) -> None:
        driver = self.driver
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        counts = dict(sorted(driver.counts.items()))
        # In lockstep the cycles are counted on simulated time (their rate is the plant's tick by
        # construction); on the host's clock they follow the graph's real-time factor.
        if self.lockstep:
            # Cycles come at the plant's ticks of simulated time; how fast that time runs is the plant's to report.
            report = self._rate.report()
            level, rate_values = OK, report.values()
            message = f"lockstep, {self._rate.total_ticks} cycles to t = {self._cycle_ns * 1e-9:.3f} s"
        else:
            report = self._rate.report(time.monotonic())
            level, behind, rate_values = self._rate_log([report], time.monotonic())
            message = behind or f"{report.achieved_hz:.1f} Hz of {report.configured_hz:g} Hz"
        if self._window_overruns:
            self.overruns += self._window_overruns
            level = max(level, WARN)
            message += (f"; {self._window_overruns} cycles overran their {1e3 / self.cycle_rate_hz:.1f} ms period "
                        f"(longest so far {1e3 * self._longest_cycle_s:.1f} ms)")
            self._window_overruns = 0
        refused = self.plan_starts["stale"] + self.plan_starts["ahead"]
        repeatability = self.plan_starts["late"] + self.plan_starts["unstamped"] if self.lockstep else 0
        if refused or repeatability:
            level = max(level, WARN)
            message += (f"; plans refused stale {self.plan_starts['stale']}, ahead {self.plan_starts['ahead']}; "
                        f"late {self.plan_starts['late']}, unstamped {self.plan_starts['unstamped']}")
        port = str(self.port.getPortName())
        fault = driver.fault
        if fault is not None:
            level = ERROR
            message = f"FAULT {fault.kind} (port {port}): {fault.message}; " + message
        elif not driver.port_ok:
            level = ERROR
        values = {"mode": "lockstep" if self.lockstep else "real time", **rate_values,
                  "overruns": self.overruns, "longest_cycle_ms": f"{1e3 * self._longest_cycle_s:.2f}",
                  "cycles": driver.cycles, "bad_messages": self.bad_messages,
                  "fault": fault.kind if fault else "none", "fault_ids": list(fault.ids) if fault else [],
                  "port_ok": driver.port_ok, "silent_ids": sorted(driver.silent_ids),
                  **{f"plans_{k}": v for k, v in self.plan_starts.items()},
                  **{f"count_{k}": v for k, v in counts.items()}}
        overall = status("dynamixel_driver: bus", port, level,
                         f"{message}; torque {'on' if driver.torque_enabled else 'off'}", values)
        array.status.append(overall)
        tensions = driver.last_state.tension_n if driver.last_state is not None else None
        for row, (name, device_id) in enumerate(zip(driver.config.joint_names, driver.config.ids)):
            motor = driver.status[device_id]
            problems = [f"hardware error: {', '.join(motor.hardware_errors)}"] if motor.hardware_errors else []
            if device_id in driver.silent_ids:
                problems.append("silent (no reply): its state is published as NaN")
            if motor.watchdog_tripped:
                problems.append("bus watchdog tripped")
            if fault is not None and device_id in fault.ids:
                problems.append(f"{fault.kind}: {fault.message}")
            array.status.append(status(
                f"dynamixel_driver: {name}", f"dynamixel id {device_id} on {port}", ERROR if problems else OK,
                "; ".join(problems) or "ok",
                {"cable": name, "hardware_error_status": motor.hardware_error, "temperature_c": motor.temperature_c,
                 "input_voltage_v": motor.input_voltage_v, "watchdog_tripped": motor.watchdog_tripped,
                 "torque": driver.motor_torque.get(device_id),
                 "tension_n": f"{tensions[row]:.2f}" if tensions is not None else "n/a"}))
        self.diagnostics_pub.publish(array)


def main(args=None) -> int:
    """Run the driver until Ctrl-C (SIGINT), SIGTERM or an external shutdown (:func:`spin_node`).

    A signal never interrupts a bus transaction or a publish half-way: the cycle in progress
    completes, then the torque goes off.
    """
    def torque_off(node: DynamixelDriverNode) -> None:
        node.driver.shutdown()
        node.get_logger().info("torque off; driver stopped")

    return spin_node(DynamixelDriverNode, name="dynamixel_driver", args=args,
                     fatal_errors=(PortError, DriverError, ValueError), close=torque_off)


if __name__ == "__main__":
    raise SystemExit(main())
