"""``eye-calibrate-graph``: calibrate the robot through the running graph (issue 11 §2, the third way in).

Usage::

    eye-calibrate-graph --profile sim [--robot robot.yaml] --out calibration.yaml [--bag DIR] [--spacing-deg 8] --json
    eye-calibrate-graph --profile hardware --out calibration.yaml [--bag DIR] --json

The same conductor runs both profiles (:func:`calibrate_through_graph`):

1. brings up the profile's driver, vision node and recorder (:class:`eye_bringup.graph.GraphRunner`; in
   ``sim`` also the plant, the robot of ``--robot`` if given, ``eye-sim perturb``), without the planner,
   the fusion or the digital twin: nothing but the calibration commands the motors. The vision node runs
   with ``fixed_centre: false`` (the free marker pose the fit's sensor model needs); the recorder records
   every topic but the camera images (the fit reads the vision node's estimates);
2. waits until the recorder has subscribed to every topic and the driver to the conductor's plans,
   then sends the schedule of :mod:`eye_bringup.calibration_plans` (the posture set of
   :mod:`eye_calibration.postures`, led in from primary position) to the driver on
   ``eye/motor_trajectory``, one plan per posture, each sent :data:`SEND_LEAD_S` before it starts.
   In the ``sim`` profile the conductor is a gate of the lockstep plant and releases simulated time
   (:class:`eye_bringup.demo.Conductor`), so the run is the same on any machine; on ``hardware`` it
   runs on the host's clock. With ``frames_in_windows_only`` (sim in lockstep, static fit: the demo's) the
   conductor also stops the plant camera's acquisition but around each hold's end, where the extraction's
   window lies (the plant's ``camera_acquiring``). A latched driver fault or a plan the driver refused ends the run at
   once (nothing is fitted), as does Ctrl-C; the graph always stops in its shutdown order (the
   driver first: torque off);
3. stops the graph, checks that the recorder closed the bag cleanly, and runs the fit of
   ``eye-calibrate fit`` on the bag (:func:`eye_calibration.cli.calibrate_recording`), writing the
   calibration overlay, or nothing with exit status 3 when the data cannot calibrate the robot.

``--spacing-deg`` coarsens the posture grid (the module doc of :mod:`eye_calibration.postures`) for a
shorter run. With ``--robot`` (sim) the truth is known, and the report adds which identified
parameters' 95 % intervals hold it (``coverage``), as ``eye-calibrate run`` does.
"""

from __future__ import annotations

import os

# Small dense linear algebra in the fit: BLAS threads only contend for the cores (see eye_calibration.cli).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import dataclasses
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import rclpy
from builtin_interfaces.msg import Time as TimeMessage
from diagnostic_msgs.msg import DiagnosticArray
from tqdm import tqdm

from eye_bringup.calibration_plans import TimedPlan, calibration_plans, calibration_schedule
from eye_bringup.demo import (RECORDER_NODE, RELEASE_TOPIC, Conductor, graph_timing,
                              wait_for_profile_recorder)
from eye_bringup.graph import GraphError, GraphRunner, Profile, load_profile
from eye_bringup.recorder_node import DEFAULT_EXCLUDE
from eye_calibration.bag import recording_from_bag
from eye_calibration.cli import (EXIT_NOT_CALIBRATED, calibrate_recording, print_outcome, truth_coverage,
                                 write_overlay)
from eye_calibration.fit import MIN_FIT_POSTURES, CalibrationError
from eye_calibration.postures import PostureSetConfig
from eye_description.calibration import nominal_calibration
from eye_description.description import load_description
from eye_description.fields import DescriptionError
from eye_description.frames import MUSCLES
from eye_description.messages import joint_trajectory
from eye_plant_sim.robot import load_robot_description

#: Each plan is sent this long before it starts (of the robot's time), inside the hold whose constant goal it
#: replaces: a plan starts at a hold's middle, so it must be below half a hold (0.3 s), and the plan may arrive
#: up to this plus the driver's ``plan_late_tolerance_s`` (0.1 s) late and still start within the hold.
SEND_LEAD_S = 0.2
#: The first plan starts this long after it is sent, s of the robot's time.
START_DELAY_S = 0.2
#: After the last plan's end, the robot's time let pass before the graph stops, s.
TAIL_S = 0.2
#: A profile's nodes the calibration does not run: nothing else may command the motors, nor take the CPU.
NOT_IN_CALIBRATION = ("saccade_planner", "orientation_fusion", "plant_twin")
DRIVER_NODE = "dynamixel_driver"
VISION_NODE = "torsion_estimator"
PLANT_NODE = "plant_sim"
#: The driver's overall status on /diagnostics.
DRIVER_STATUS = "dynamixel_driver: bus"
#: Driver diagnostics values that count plans it refused.
REFUSED_PLAN_COUNTS = ("plans_stale", "plans_ahead", "count_rejected_trajectory", "count_rejected_faulted")
#: Wall seconds to wait for the driver's diagnostics after the last plan.
DIAGNOSTICS_TIMEOUT_S = 5.0
#: ``frames_in_windows_only``: the camera acquires from this long before each hold's end, s of the robot's time:
#: the extraction's window and trim (``eye_calibration.recording.ExtractionConfig``: 0.2 + 0.05 s before the still
#: stretch's end) and 0.1 s to spare ...
ACQUISITION_BEFORE_HOLD_END_S = 0.35
#: ... to this long after it: the still stretch ends once the encoders see the next move, a servo lag after it began.
ACQUISITION_AFTER_HOLD_END_S = 0.05


@dataclasses.dataclass(frozen=True)
class GraphCalibration:
    """What :func:`calibrate_through_graph` runs and where it writes."""

    out: Path                       # the calibration overlay to write (YAML)
    bag: Path                       # the bag directory to create
    profile: str = "sim"            # a shipped profile with the driver, the vision node and the recorder
    robot_file: str = ""            # sim: the plant's true robot, a calibration overlay (empty: nominal)
    postures: PostureSetConfig = PostureSetConfig()   # the posture set and its schedule
    camera_rate_hz: float = 30.0    # sim: the eye camera's frames per second
    real_time: bool = False         # sim: the host's clock instead of lockstep
    log_dir: Path | None = None     # each node's log, DIR/<node>.log
    overrides: tuple[str, ...] = () # NODE.PARAM=VALUE, as eye-graph --set (e.g. the driver's port)
    dynamic: bool = True            # also fit damping and inertia to the transients (False: static fit alone)
    min_postures: int = MIN_FIT_POSTURES   # settled postures the fit needs besides the held-out ones
    #: sim, static fit: the camera acquires only around the settled windows the fit reads
    #: (:data:`ACQUISITION_BEFORE_HOLD_END_S`), its acquisition stopped in between (the plant's
    #: ``camera_acquiring``): most of a run's renders and vision estimates saved. The dynamic fit's transients
    #: need the frames of the moves.
    frames_in_windows_only: bool = False


def calibration_profile(options: GraphCalibration) -> Profile:
    """``options.profile`` as the calibration runs it (module doc, 1.); GraphError names what does not fit."""
    profile = load_profile(options.profile)
    for item in options.overrides:
        profile = profile.with_override(item)
    present = {n.name for n in profile.nodes}
    missing = [n for n in (DRIVER_NODE, VISION_NODE, RECORDER_NODE) if n not in present]
    if missing:
        raise GraphError(f"profile {profile.name}: a calibration needs the nodes {missing}")
    profile = profile.select(exclude=[n for n in NOT_IN_CALIBRATION if n in present])
    recorder, vision = profile.node(RECORDER_NODE), profile.node(VISION_NODE)
    image = "/" + vision.remappings.get("eye_camera/image_raw", "eye_camera/image_raw").lstrip("/")
    exclude = [*recorder.parameters.get("exclude", DEFAULT_EXCLUDE), image]
    metadata = [*recorder.parameters.get("metadata", []), "experiment=calibration",
                f"posture_spacing_deg={options.postures.spacing_deg:g}"]
    profile = (profile.with_parameter(RECORDER_NODE, "output", str(options.bag))
               .with_parameter(RECORDER_NODE, "exclude", exclude).with_parameter(RECORDER_NODE, "metadata", metadata)
               .with_parameter(VISION_NODE, "fixed_centre", False))
    if PLANT_NODE not in present:
        if options.robot_file:
            raise GraphError(f"--robot: profile {profile.name} has no simulated plant; the hardware is its own robot")
        return profile
    profile = profile.with_parameter(PLANT_NODE, "camera_rate_hz", options.camera_rate_hz)
    if options.frames_in_windows_only:   # no frames before the first window (CalibrationConductor.run_plans)
        profile = profile.with_parameter(PLANT_NODE, "camera_acquiring", False)
    if options.robot_file:
        profile = profile.with_parameter(PLANT_NODE, "robot_file", str(Path(options.robot_file).resolve()))
    if options.real_time:
        return profile.real_time()
    if profile.lockstep:  # the conductor is a gate; the graph runs as fast as its slowest node allows
        profile = profile.with_parameter(PLANT_NODE, "lockstep_gates", [RELEASE_TOPIC])
        profile = profile.with_parameter(PLANT_NODE, "real_time_factor", 100.0)
    return profile


class CalibrationConductor(Conductor):
    """The demo's conductor (lockstep gate, waits, stamps) sending timed plans and watching the driver's health."""

    def __init__(self, lockstep: bool, camera_period_s: float):
        super().__init__(lockstep, camera_period_s)
        #: The driver's latched fault, as its diagnostics state it (None: healthy).
        self.driver_fault: str | None = None
        #: Plans the driver refused, by count name (:data:`REFUSED_PLAN_COUNTS`).
        self.refused: dict[str, int] = {}
        self.driver_reports = 0

    def _on_diagnostics(self, message: DiagnosticArray):
        super()._on_diagnostics(message)
        for status in message.status:
            if status.name != DRIVER_STATUS:
                continue
            values = {kv.key: kv.value for kv in status.values}
            self.driver_reports += 1
            if values.get("fault", "none") != "none":
                self.driver_fault = status.message
            self.refused = {name: int(values[name]) for name in REFUSED_PLAN_COUNTS if int(values.get(name, 0))}

    def check_driver(self) -> None:
        """Raise CalibrationError if the driver has latched a fault or refused a plan."""
        if self.driver_fault is not None:
            raise CalibrationError(f"the driver latched a fault, the calibration stopped: {self.driver_fault}")
        if self.refused:
            raise CalibrationError(f"the driver refused calibration plans ({self.refused}); see its /diagnostics")

    def wait_for_driver_and_vision(self, timeout_s: float = 60.0) -> None:
        """Until the driver's motor states have come (in lockstep the plant's state too) and the driver's reader
        of ``eye/motor_trajectory`` has matched the conductor's writer; in real time also a vision estimate."""
        if self.lockstep:
            self.wait_for_graph(timeout_s)
        else:
            self._spin(lambda: self.motor_states is not None and self.vision is not None, timeout_s,
                       "the driver's motor states and the vision's estimates")

        def driver_hears_plans() -> bool:
            readers = self.get_subscriptions_info_by_topic(self.trajectories.topic_name)
            return (any(r.node_name == DRIVER_NODE for r in readers)
                    and self.trajectories.get_subscription_count() >= len(readers))

        self._spin(driver_hears_plans, timeout_s, "the driver's eye/motor_trajectory subscription to match")

    def present_positions(self) -> np.ndarray:
        """The motors' present positions, rad, in MUSCLES order (by joint name)."""
        names = list(self.motor_states.name)
        return np.array([self.motor_states.position[names.index(m)] for m in MUSCLES])

    def run_plans(self, plans: list[TimedPlan], acquisition_s: np.ndarray | None = None) -> float:
        """Send ``plans`` (their times from a start :data:`START_DELAY_S` from now), each :data:`SEND_LEAD_S`
        before it starts; let time pass to the last one's end and :data:`TAIL_S`, then hear the driver once more
        (CalibrationError if it faulted or refused a plan). Returns the start, s of the robot's clock.

        ``acquisition_s`` (K, 2): windows, s from that start, in which the simulated camera acquires; it is
        stopped before the first and between them (the plant's ``camera_acquiring``). None: left as it is."""
        start_ns = int(round((self.now_s() + START_DELAY_S) * 1e9))
        events: list[tuple[float, TimedPlan | bool]] = [(plan.start_s - SEND_LEAD_S, plan) for plan in plans]
        if acquisition_s is not None:
            self.set_node_parameters(PLANT_NODE, camera_acquiring=False)
            events += [(float(t), on) for window in acquisition_s for t, on in zip(window, (True, False))]
        with tqdm(total=len(plans), desc="postures", unit="plan", file=sys.stderr, disable=None, leave=False) as bar:
            for at_s, event in sorted(events, key=lambda e: e[0]):
                self._wait_until(start_ns + int(round(at_s * 1e9)))
                if isinstance(event, bool):
                    self.set_node_parameters(PLANT_NODE, camera_acquiring=event)
                    continue
                self.check_driver()
                stamp = start_ns + int(round(event.start_s * 1e9))
                self.trajectories.publish(joint_trajectory(MUSCLES, event.times_s, event.positions_rad, TimeMessage(
                    sec=stamp // 1_000_000_000, nanosec=stamp % 1_000_000_000)))
                bar.update()
        self._wait_until(start_ns + int((plans[-1].end_s + TAIL_S) * 1e9))
        reports = self.driver_reports
        self._spin(lambda: self.driver_reports > reports, DIAGNOSTICS_TIMEOUT_S, "the driver's diagnostics")
        self.check_driver()
        return start_ns * 1e-9

    def _wait_until(self, time_ns: int) -> None:
        remaining_s = time_ns * 1e-9 - self.now_s()
        if remaining_s > 0.0:
            self.spin_for(remaining_s)


def record_through_graph(options: GraphCalibration, log: Callable[[str], None]) -> dict:
    """Steps 1 and 2 of the module doc, with rclpy initialised: the bag of a calibration run, and how it went."""
    nominal = load_description()
    config = options.postures
    profile = calibration_profile(options)
    if options.frames_in_windows_only and (options.dynamic or options.real_time or not profile.lockstep):
        raise CalibrationError("frames only in the settled windows: for a static fit on a lockstep simulated plant "
                               "alone (the dynamic fit's transients need the frames of the moves; a real camera runs "
                               "on; on the host's clock the camera would start and stop late)")
    with GraphRunner(profile, log_dir=options.log_dir, sink=lambda line: None) as runner:
        began = time.monotonic()
        # While the nodes start: the posture set, screened for every robot the model's uncertainty allows.
        if min(config.hold_s, config.first_hold_s) <= 2.0 * SEND_LEAD_S:
            raise CalibrationError(f"holds of {min(config.hold_s, config.first_hold_s):g} s: a plan is sent "
                                   f"{SEND_LEAD_S:g} s before a hold's middle, so a hold must exceed {2 * SEND_LEAD_S:g} s")
        plan = calibration_schedule(nominal, nominal_calibration(nominal), config)
        log(f"{len(plan.postures)} postures, {plan.duration_s:.1f} s of the robot's time; graph "
            f"{profile.name}: {', '.join(n.name for n in profile.nodes)}")
        conductor = CalibrationConductor(profile.lockstep, 1.0 / options.camera_rate_hz)
        try:
            wait_for_profile_recorder(conductor, profile)
            conductor.wait_for_driver_and_vision()
            plans = calibration_plans(plan, conductor.present_positions(), config.move_speed_rad_s,
                                      (nominal.motor.position_limit_min_rad, nominal.motor.position_limit_max_rad))
            log(f"graph up after {time.monotonic() - began:.1f} s; sending {len(plans)} plans")
            hold_ends_s = plans[0].times_s[0] + plan.hold_windows_s[:, 1]
            acquisition = (np.stack([hold_ends_s - ACQUISITION_BEFORE_HOLD_END_S,
                                     hold_ends_s + ACQUISITION_AFTER_HOLD_END_S], axis=1)
                           if options.frames_in_windows_only else None)
            if acquisition is not None:   # the last hold's still stretch ends with the run
                acquisition[-1, 1] = plans[-1].end_s + TAIL_S
            run_began = time.monotonic()
            start_s = conductor.run_plans(plans, acquisition)
            run_wall_s = time.monotonic() - run_began
            timing = graph_timing(runner, conductor, began)
        finally:
            conductor.close()
    recorder = runner.outcomes[RECORDER_NODE]
    if recorder.returncode != 0:
        raise CalibrationError(f"the recorder exited with code {recorder.returncode}: the bag {options.bag} may be "
                               f"incomplete (eye-bag recover); nothing fitted")
    log(f"schedule done in {run_wall_s:.1f} s wall; graph stopped")
    holds = start_s + (plans[0].times_s[0] + plan.hold_windows_s)   # the schedule starts after the lead-in
    return {"bag": str(options.bag), "profile": profile.name, "postures_planned": len(plan.postures),
            "schedule_s": plan.duration_s, "plans_sent": len(plans), "holds_s": holds.tolist(), "run_wall_s": run_wall_s, "timing": timing}


def fit_recorded_run(options: GraphCalibration, run: dict, log: Callable[[str], None]) -> dict:
    """Step 3 of the module doc, no rclpy: the fit of ``eye-calibrate fit`` on the bag of ``run`` (from
    :func:`record_through_graph`), the overlay written to ``options.out``; the fit's report with the run's figures.

    Raises :class:`~eye_calibration.fit.CalibrationError` (nothing written) when the data cannot calibrate.
    """
    truth = load_robot_description(options.robot_file).calibration if options.robot_file else None
    nominal = load_description()
    clock = time.monotonic()
    recording = recording_from_bag(options.bag)
    result, report = calibrate_recording(recording, nominal, f"calibrated through the {run['profile']} graph",
                                         f"eye-calibrate-graph --profile {run['profile']} (bag {options.bag})", truth,
                                         options.dynamic, options.min_postures)
    report.update(run)
    report["fit_wall_s"] = time.monotonic() - clock
    if truth is not None:
        report["robot"] = options.robot_file
        report["coverage"] = truth_coverage(report)
    log(f"fit: {report['postures']['fit']} postures, {report['postures']['held_out']} held out, "
        f"{report['fit_wall_s']:.1f} s wall")
    return write_overlay(result, str(options.out), report)


def calibrate_through_graph(options: GraphCalibration, log: Callable[[str], None]) -> dict:
    """The calibration through the graph (module doc), with rclpy initialised: :func:`record_through_graph`, then
    :func:`fit_recorded_run`. Raises :class:`~eye_calibration.fit.CalibrationError` (nothing written) when the run
    or the fit fails."""
    if options.robot_file:
        load_robot_description(options.robot_file)   # a robot the plant would refuse, before the graph starts
    return fit_recorded_run(options, record_through_graph(options, log), log)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="eye-calibrate-graph", description=__doc__.splitlines()[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--profile", default="sim", help="shipped profile: sim (the plant) or hardware (the robot)")
    parser.add_argument("--robot", default="", help="sim: the true robot the plant is (a calibration overlay, "
                        "eye-sim perturb)")
    parser.add_argument("--out", type=Path, required=True, help="the calibration overlay to write (YAML)")
    parser.add_argument("--bag", type=Path, default=None, help="bag directory to create (default: OUT without its "
                        "suffix, plus _bag)")
    parser.add_argument("--spacing-deg", type=float, default=PostureSetConfig.spacing_deg,
                        help="gaze grid spacing of the posture set, deg (coarser: fewer postures, a shorter run)")
    parser.add_argument("--camera-rate-hz", type=float, default=GraphCalibration.camera_rate_hz,
                        help="sim: the eye camera's rate, Hz (a settled posture needs 3 frames in its last 0.2 s)")
    parser.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                        help="override a node's parameter (VALUE parsed as YAML), e.g. dynamixel_driver.port=/dev/ttyUSB1")
    parser.add_argument("--real-time", action="store_true", help="sim: run on the host's clock, not in lockstep")
    parser.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (default: the environment's)")
    parser.add_argument("--log-dir", type=Path, default=None, help="each node's log (default: BAG_logs)")
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    bag = args.bag or args.out.with_name(args.out.stem + "_bag")
    if not 0.0 < args.spacing_deg <= 40.0 or not 15.0 <= args.camera_rate_hz <= 120.0:
        print("eye-calibrate-graph: --spacing-deg must be in (0, 40] and --camera-rate-hz in [15, 120]", file=sys.stderr)
        return 2
    if bag.exists():
        print(f"eye-calibrate-graph: {bag} exists; the bag directory must be new", file=sys.stderr)
        return 2
    options = GraphCalibration(out=args.out, bag=bag, profile=args.profile, robot_file=args.robot,
                               postures=PostureSetConfig(spacing_deg=args.spacing_deg), camera_rate_hz=args.camera_rate_hz,
                               real_time=args.real_time, overrides=tuple(args.set), log_dir=args.log_dir or bag.with_name(bag.name + "_logs"))
    if args.domain_id is not None:
        os.environ["ROS_DOMAIN_ID"] = str(args.domain_id)
    began = time.monotonic()

    def log(message: str) -> None:
        print(f"[eye-calibrate-graph {time.monotonic() - began:6.1f} s] {message}", file=sys.stderr, flush=True)

    rclpy.init()
    try:
        result, status = calibrate_through_graph(options, log), 0
    except (CalibrationError, DescriptionError, GraphError, TimeoutError) as error:
        status = EXIT_NOT_CALIBRATED if isinstance(error, (CalibrationError, TimeoutError)) else 2
        result = {"converged": False, "error": str(error), "out": None, "bag": str(bag)}
    finally:
        rclpy.try_shutdown()
    result["wall_s"] = time.monotonic() - began
    return print_outcome("eye-calibrate-graph", result, status, args.json)


if __name__ == "__main__":
    sys.exit(main())
