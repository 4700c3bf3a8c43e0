"""``eye-plan``: plan saccades with the optimal-control planner and run them on the nonlinear plant.

Usage (angles on the command line in degrees, Fick gaze angles: horizontal + left, vertical + up)::

    eye-plan --to-gaze H V [--from-gaze H0 V0] [--torsion listing|free] --json
    eye-plan batch --n 250 --min-amp 5 --max-amp 40 --seed S [--torsion listing|free] --json
    eye-plan series [--direction right|left|up|down] [--amplitudes 5 10 20 30 40 50 55] --json
    eye-plan bench [--n 60] [--seed S] --json
    eye-plan vor [--freq 0.5 1 2 4] [--amplitude-deg 5] [--cycles 2] [--step-deg D] [--seed S] --json
    eye-plan vor --world-saccade H V [--amplitude-deg 5] [--seed S] --json

``--json`` prints exactly one JSON object on stdout; the progress bar (batch, series, bench) goes to
stderr and only when stderr is a terminal.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from dataclasses import replace

import numpy as np
from scipy.spatial.transform import Rotation
from tqdm import tqdm

from eye_controller.blas import limit_to_one_thread
from eye_controller.execution import SETTLE_S, ExecutedRun, NonlinearPlant
from eye_controller.oculometrics import fit_duration, fit_peak_velocity, profile_shape
from eye_controller.optimal_control import CostWeights
from eye_controller.planner import PlannerConfig, SaccadePlan, SaccadePlanner
from eye_controller.plant_models import PlantModels
from eye_controller.qp import SOLVERS
from eye_controller.statistics import SaccadeRun, batch_statistics
from eye_controller.targets import TorsionRule, direction_from_angles, random_saccades, saccade_walk
from eye_description.cli_output import print_result
from eye_description.description import PULLEY_MODELS, load_description, with_pulleys
from eye_description.frames import MUSCLES, as_gaze_angles, gaze_direction, torsion_from_listing

#: The amplitudes of the thesis's skewness series (paper 001 Fig. 12), deg.
SERIES_AMPLITUDES_DEG = (5.0, 10.0, 20.0, 30.0, 40.0, 50.0, 55.0)
#: Series directions: Fick gaze angles (H + left, V + up) per degree of amplitude, and the
#: agonist and antagonist of this right eye's movement (the horizontal recti, or the vertical
#: recti, which share elevation and depression with the obliques).
SERIES_DIRECTIONS = {"right": ((-1.0, 0.0), "LR", "MR"), "left": ((1.0, 0.0), "MR", "LR"),
                     "up": ((0.0, 1.0), "SR", "IR"), "down": ((0.0, -1.0), "IR", "SR")}
#: After the plan's last command, when the tensions count as the held step, s.
HOLD_AFTER_S = 0.2


def _planner(args) -> SaccadePlanner:
    weights = CostWeights(**{name: getattr(args, name) for name in CostWeights.__dataclass_fields__
                             if getattr(args, name, None) is not None})
    config = PlannerConfig(weights=weights, torsion=TorsionRule(mode=args.torsion), solver=args.solver)
    description = with_pulleys(load_description(), args.pulleys, args.pulley_muscles)
    return SaccadePlanner(PlantModels(description), config)


def listing_deviation_rad(rule: TorsionRule, orientations: Rotation) -> np.ndarray:
    """Angle of each orientation from the Listing's-law orientation with the same gaze (rad)."""
    listing = rule.listing_orientation(gaze_direction(orientations)) if len(orientations) == 1 else Rotation.concatenate(
        [rule.listing_orientation(d) for d in gaze_direction(orientations)])
    return (listing.inv() * orientations).magnitude()


def execute(planner: SaccadePlanner, plant: NonlinearPlant, plan: SaccadePlan, start_command):
    """Run an accepted plan open loop on the nonlinear plant through ``SETTLE_S`` of settling.

    Returns the :class:`SaccadeRun` for the statistics and the raw :class:`ExecutedRun`.
    """
    run = plant.run(plan.start, start_command, plan.command_at, plan.duration_s + SETTLE_S)
    spindle_speed = np.abs(np.diff(run.spindle_rad, axis=0)) / np.diff(run.times_s)[:, None]
    saccade_run = SaccadeRun(run.times_s, run.orientations, run.tensions_n, plan.target, plan.plan_time_s,
                             plan.duration_s, float(np.min(planner.limits.tension_min_n)),
                             float(np.max(spindle_speed)), speed_limited_fraction(planner, plan))
    return saccade_run, run


def speed_limited_fraction(planner: SaccadePlanner, plan: SaccadePlan) -> float:
    """Share of the plan's knot intervals in which some motor's command runs at the planned speed limit."""
    slopes = np.abs(np.diff(plan.knot_commands_rad, axis=0)) / np.diff(plan.knot_times_s)[:, None]
    return float(np.mean(np.any(slopes >= 0.999 * planner.limits.speed_max_rad_s, axis=1)))


def single(args) -> dict:
    planner = _planner(args)
    rule = planner.config.torsion
    start = TorsionRule().target(direction_from_angles(*np.deg2rad(args.from_gaze)))
    start_eq = planner.plant.equilibrium(start)
    plan = planner.plan_gaze(direction_from_angles(*np.deg2rad(args.to_gaze)), start, start_eq)
    result = plan.summary()
    if not plan.accepted:
        return result
    run, raw = execute(planner, NonlinearPlant(planner.plant.description), plan, start_eq.command)
    saccade = run.main_saccade()
    result.update({
        "duration_ms": 1e3 * plan.duration_s,
        "measured_duration_ms": 1e3 * saccade.duration_s if saccade else 0.0,
        "peak_velocity_dps": float(np.rad2deg(run.peak_velocity_rad_s())),
        "skewness": saccade.skewness if saccade else None,
        "final_error_deg": float(np.rad2deg(run.final_error_rad)),
        "min_tension_n": float(np.min(run.tensions_n)),
        "slack_samples": run.slack_samples,
        "listing_deviation_deg": float(np.rad2deg(np.max(listing_deviation_rad(TorsionRule(
            primary_direction=rule.primary_direction), run.orientations)))),
        "plan_time_ms": 1e3 * plan.plan_time_s, "pulleys": args.pulleys,
        "target_torsion_deg": float(np.rad2deg(torsion_from_listing(plan.target, rule.primary_direction))),
        "motor_speed": {"no_load_rad_s": float(planner.hardware_limits.speed_max_rad_s[0]),
                        "planned_limit_rad_s": float(planner.limits.speed_max_rad_s[0]),
                        "peak_spindle_rad_s": run.peak_spindle_speed_rad_s,
                        "speed_limited_interval_fraction": run.speed_limited_fraction},
    })
    if args.trace:
        with open(args.trace, "w") as trace:
            json.dump({"times_s": raw.times_s.tolist(), "quaternions_xyzw": raw.orientations.as_quat().tolist(),
                       "tensions_n": raw.tensions_n.tolist(), "commands_rad": raw.commands_rad.tolist(),
                       "spindle_rad": raw.spindle_rad.tolist(), "muscles": list(MUSCLES),
                       "knot_times_s": plan.knot_times_s.tolist(), "knot_commands_rad": plan.knot_commands_rad.tolist()},
                      trace)
    return result


def random_saccade_pairs(planner: SaccadePlanner, count: int, min_amp_deg: float, max_amp_deg: float, seed: int):
    """(start, start equilibrium, target direction) of the thesis's batch
    (:func:`~eye_controller.targets.random_saccades`)."""
    pairs = random_saccades(lambda orientation: planner.plant.equilibrium(orientation).feasible, count, min_amp_deg,
                            max_amp_deg, seed)
    return [(start, planner.plant.equilibrium(start), direction) for start, direction in pairs]


def walk_saccades(planner: SaccadePlanner, count: int, min_amp_deg: float, max_amp_deg: float, seed: int):
    """(start, start equilibrium, target direction) of ``make demo``'s programme: ``count`` saccades of a
    random walk from primary position, then the saccade back to primary position."""
    primary = TorsionRule().primary_orientation
    targets = saccade_walk(lambda target: planner.plant.equilibrium(target).feasible, count, min_amp_deg,
                           max_amp_deg, seed) + [primary]
    starts = [primary] + targets[:-1]
    return [(start, planner.plant.equilibrium(start), gaze_direction(target)) for start, target in zip(starts, targets)]


def _progress(iterable, total, desc):
    return tqdm(iterable, total=total, desc=desc, unit="saccade", file=sys.stderr, disable=None)


def batch(args) -> dict:
    planner = _planner(args)
    plant = NonlinearPlant(planner.plant.description)
    runs, refusals = [], {}
    pairs = walk_saccades(planner, args.n, args.min_amp, args.max_amp, args.seed) if args.walk \
        else random_saccade_pairs(planner, args.n, args.min_amp, args.max_amp, args.seed)
    records = []
    for start, start_eq, direction in _progress(pairs, len(pairs), "saccades"):
        plan = planner.plan_gaze(direction, start, start_eq)
        record = {"start_gaze_deg": np.rad2deg(as_gaze_angles(start)[:2]).tolist(),
                  "target_direction": direction.tolist(), "accepted": plan.accepted, "reason": plan.reason}
        if not plan.accepted:
            refusals[plan.reason] = refusals.get(plan.reason, 0) + 1
            records.append(record)
            continue
        run = execute(planner, plant, plan, start_eq.command)[0]
        runs.append(run)
        saccade = run.main_saccade()
        record.update({"target_quaternion_xyzw": plan.target.as_quat().tolist(),
                       "target_torsion_deg": float(np.rad2deg(torsion_from_listing(plan.target))),
                       "planned_duration_ms": 1e3 * plan.duration_s, "plan_time_ms": 1e3 * plan.plan_time_s,
                       "final_error_deg": float(np.rad2deg(run.final_error_rad)),
                       "min_tension_n": float(np.min(run.tensions_n)), "slack_samples": run.slack_samples,
                       "costs": plan.costs})
        if saccade is not None:
            record.update(saccade.as_dict())
        records.append(record)
    if args.runs:
        with open(args.runs, "w") as out:
            out.writelines(json.dumps(record) + "\n" for record in records)
    stats = batch_statistics(runs)
    stats.update({"n": args.n, "executed": len(runs), "refusals": refusals, "seed": args.seed,
                  "torsion": args.torsion, "min_amp_deg": args.min_amp, "max_amp_deg": args.max_amp,
                  "solver": planner.config.solver, "pulleys": args.pulleys})
    return stats


def pulse_step(run: ExecutedRun, plan: SaccadePlan, agonist: str, antagonist: str) -> dict:
    """The agonist's and antagonist's tensions (N): at the start, their extreme in flight, and the held step.

    In flight is up to the plan's last command; the step is the mean from ``HOLD_AFTER_S`` after it.
    A pulse–step is an agonist peak above its step and an antagonist dip below both ends (paper 001 Fig. 13).
    """
    during = run.times_s <= plan.duration_s
    hold = run.times_s >= plan.duration_s + HOLD_AFTER_S
    pull, relax = run.tensions_n[:, MUSCLES.index(agonist)], run.tensions_n[:, MUSCLES.index(antagonist)]
    return {"agonist": {"muscle": agonist, "start_n": float(pull[0]), "peak_n": float(np.max(pull[during])),
                        "step_n": float(np.mean(pull[hold]))},
            "antagonist": {"muscle": antagonist, "start_n": float(relax[0]), "min_n": float(np.min(relax[during])),
                           "step_n": float(np.mean(relax[hold]))}}


def series(args) -> dict:
    """The thesis's skewness experiment: saccades of increasing amplitude from straight ahead in one direction.

    Each is planned from rest at primary position and run on the nonlinear plant; the
    report gives each saccade's two phases (onset to peak velocity, peak to offset), its
    skewness, its main-sequence figures and its agonist and antagonist tensions.
    """
    planner = _planner(args)
    plant = NonlinearPlant(planner.plant.description)
    (unit_h, unit_v), agonist, antagonist = SERIES_DIRECTIONS[args.direction]
    start = TorsionRule().target(direction_from_angles(0.0, 0.0))
    start_eq = planner.plant.equilibrium(start)
    records, saccades = [], []
    for amplitude in _progress(args.amplitudes, len(args.amplitudes), "saccades"):
        target = direction_from_angles(*np.deg2rad([unit_h * amplitude, unit_v * amplitude]))
        plan = planner.plan_gaze(target, start, start_eq)
        record = {"target_amplitude_deg": amplitude, "accepted": plan.accepted, "reason": plan.reason}
        if not plan.accepted:
            records.append({**record, "detail": plan.detail})
            continue
        run, raw = execute(planner, plant, plan, start_eq.command)
        saccade = run.main_saccade()
        record.update({"planned_duration_ms": 1e3 * plan.duration_s, "plan_time_ms": 1e3 * plan.plan_time_s,
                       "final_error_deg": float(np.rad2deg(run.final_error_rad)),
                       "min_tension_n": float(np.min(run.tensions_n)), "slack_samples": run.slack_samples,
                       "peak_spindle_rad_s": run.peak_spindle_speed_rad_s,
                       "tensions": pulse_step(raw, plan, agonist, antagonist)})
        if saccade is not None:
            saccades.append(saccade)
            record.update({**saccade.as_dict(), **profile_shape(raw.times_s, raw.orientations, saccade)})
        records.append(record)
    result = {"direction": args.direction, "start": "primary position", "pulleys": args.pulleys, "saccades": records,
              "no_load_speed_rad_s": float(planner.hardware_limits.speed_max_rad_s[0]),
              "planned_speed_limit_rad_s": float(planner.limits.speed_max_rad_s[0])}
    if len(saccades) >= 3:
        amplitudes = np.array([s.amplitude_rad for s in saccades])
        result["main_sequence"] = {
            **fit_duration(amplitudes, [s.duration_s for s in saccades]).as_dict(),
            **fit_peak_velocity(amplitudes, [s.peak_velocity_rad_s for s in saccades]).as_dict()}
    return result


def bench(args) -> dict:
    """Planning latency (duration search included) per solver on the same random saccades."""
    planner = _planner(args)
    pairs = random_saccade_pairs(planner, args.n, 5.0, 40.0, args.seed)
    for start, start_eq, direction in pairs[:3]:          # warm-up (imports, caches), not timed
        planner.plan_gaze(direction, start, start_eq)
    report: dict = {"n": args.n, "seed": args.seed, "cpu_count": os.cpu_count(),
                    "load_average_1min": os.getloadavg()[0]}
    solvers = {}
    reference_costs = None
    for solver in args.solvers:
        timed = SaccadePlanner(planner.plant, replace(planner.config, solver=solver))
        times, cpu_times, costs, refused, evaluated = [], [], [], 0, []
        for start, start_eq, direction in _progress(pairs, len(pairs), solver):
            clock, cpu_clock = time.perf_counter(), time.process_time()
            plan = timed.plan_gaze(direction, start, start_eq)
            times.append(time.perf_counter() - clock)
            cpu_times.append(time.process_time() - cpu_clock)
            costs.append(plan.costs.get("total", math.inf))
            refused += not plan.accepted
            evaluated.append(len(plan.durations_evaluated_s))
        costs = np.array(costs)
        if reference_costs is None:
            reference_costs = costs
        finite = np.isfinite(costs) & np.isfinite(reference_costs)
        solvers[solver] = {
            "plan_time_ms": {"median": float(1e3 * np.median(times)), "p95": float(1e3 * np.percentile(times, 95))},
            # CPU time of this process: what the wall time would be on an otherwise idle core.
            "plan_cpu_ms": {"median": float(1e3 * np.median(cpu_times)),
                            "p95": float(1e3 * np.percentile(cpu_times, 95))},
            "refused": int(refused),
            "durations_evaluated_mean": float(np.mean(evaluated)),
            "max_cost_difference_vs_first": float(np.max(np.abs(costs[finite] - reference_costs[finite])
                                                         / np.maximum(1.0, np.abs(reference_costs[finite]))))
            if finite.any() else None,
        }
    report["solvers"] = solvers
    report["plan_time_ms"] = solvers[args.solvers[0]]["plan_time_ms"]
    report["plan_cpu_ms"] = solvers[args.solvers[0]]["plan_cpu_ms"]
    report["solver"] = args.solvers[0]
    return report


def vor(args) -> dict:
    """The VOR experiment (:func:`eye_controller.vor.vor_experiment`) with a progress bar on a terminal."""
    from eye_controller.vor import vor_experiment, world_saccade_experiment

    if args.world_saccade is not None:
        report = world_saccade_experiment(tuple(args.world_saccade), head_amplitude_deg=args.amplitude_deg,
                                          seed=args.seed)
        report.pop("series")
        return report
    runs = len(args.freq) + (args.step_deg is not None)
    with tqdm(total=runs, desc="head motions", unit="run", file=sys.stderr, disable=not sys.stderr.isatty()) as bar:
        return vor_experiment(tuple(args.freq), head_amplitude_deg=args.amplitude_deg, cycles=args.cycles,
                              step_deg=args.step_deg, seed=args.seed, progress=lambda: bar.update(1))


def _parser() -> argparse.ArgumentParser:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--torsion", choices=("listing", "free"), default="listing",
                        help="target torsion for a gaze direction: Listing's law, or chosen by the planner")
    common.add_argument("--solver", choices=SOLVERS, default="daqp", help="QP solver (default daqp, see bench)")
    common.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    common.add_argument("--pulleys", choices=PULLEY_MODELS, default="none",
                        help="rectus cable routing of the plant and the planner's model: none (paper 003's robot), "
                             "fixed or active pulleys (positions from the description)")
    common.add_argument("--pulley-muscles", nargs="+", metavar="M", default=None,
                        help="only these muscles' cables pass through their pulleys (default: the four recti)")
    for name, default in CostWeights().__dict__.items():
        common.add_argument(f"--{name.replace('_', '-')}", dest=name, type=float, default=None,
                            help=f"cost weight {name} (default {default})")
    parser = argparse.ArgumentParser(prog="eye-plan", description=__doc__.split("\n")[0], parents=[common],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--to-gaze", nargs=2, type=float, metavar=("H", "V"), help="target gaze angles, deg")
    parser.add_argument("--trace", metavar="PATH", help="write the run's samples (times, quaternions, tensions, "
                        "commands, spindle angles) and the plan's knots to this JSON file")
    parser.add_argument("--from-gaze", nargs=2, type=float, metavar=("H0", "V0"), default=(0.0, 0.0),
                        help="start gaze angles, deg (default straight ahead); the start obeys Listing's law")
    commands = parser.add_subparsers(dest="command")
    batch_parser = commands.add_parser("batch", parents=[common], help="the thesis's random-saccade experiment")
    batch_parser.add_argument("--n", type=int, default=250)
    batch_parser.add_argument("--min-amp", type=float, default=5.0, help="deg")
    batch_parser.add_argument("--max-amp", type=float, default=40.0, help="deg")
    batch_parser.add_argument("--seed", type=int, default=0)
    batch_parser.add_argument("--walk", action="store_true",
                              help="make demo's programme instead: N saccades of a random walk from primary "
                                   "position, each from the last one's target (eye_controller.targets.saccade_walk), "
                                   "then back to primary position")
    batch_parser.add_argument("--runs", metavar="PATH", help="also write one JSON line per saccade (inputs, costs, "
                              "measured figures) to this file")
    series_parser = commands.add_parser("series", parents=[common],
                                        help="the thesis's skewness series: saccades of growing amplitude from "
                                             "straight ahead")
    series_parser.add_argument("--direction", choices=sorted(SERIES_DIRECTIONS), default="right",
                               help="gaze direction of the saccades (default right: abduction for this right eye, "
                                    "the direction with room for the thesis's 55 deg)")
    series_parser.add_argument("--amplitudes", nargs="+", type=float, default=list(SERIES_AMPLITUDES_DEG),
                               metavar="DEG", help="saccade amplitudes, deg (default: the thesis's Fig. 12)")
    bench_parser = commands.add_parser("bench", parents=[common], help="planning latency per QP solver")
    bench_parser.add_argument("--n", type=int, default=60)
    bench_parser.add_argument("--seed", type=int, default=1)
    bench_parser.add_argument("--solvers", nargs="+", choices=SOLVERS, default=list(SOLVERS))
    vor_parser = commands.add_parser("vor", parents=[common],
                                     help="gaze stabilisation on a moving head: VOR gain and phase per frequency "
                                          "(the default description; the planner's options do not apply)")
    vor_parser.add_argument("--freq", nargs="+", type=float, default=[0.5, 1.0, 2.0, 4.0], metavar="HZ",
                            help="head yaw sinusoid frequencies, Hz (default 0.5 1 2 4)")
    vor_parser.add_argument("--amplitude-deg", type=float, default=5.0, help="head amplitude, deg (default 5)")
    vor_parser.add_argument("--cycles", type=float, default=2.0, help="cycles fitted per frequency (default 2)")
    vor_parser.add_argument("--step-deg", type=float, default=None, help="also a head torque step of this size, deg")
    vor_parser.add_argument("--seed", type=int, default=0, help="the head IMU's seed")
    vor_parser.add_argument("--world-saccade", nargs=2, type=float, default=None, metavar=("H", "V"),
                            help="instead: a saccade to this world gaze direction (deg, + left, + up) while the "
                                 "head turns at 1 Hz, on the fused orientation")
    return parser


def main(argv=None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    limit_to_one_thread()
    if args.command == "batch":
        if args.n < 3 or not 0 < args.min_amp < args.max_amp:
            parser.error("batch needs --n >= 3 and 0 < --min-amp < --max-amp")
        result = batch(args)
    elif args.command == "series":
        if not all(0.0 < a <= 90.0 for a in args.amplitudes):
            parser.error("series needs amplitudes in (0, 90] deg")
        result = series(args)
    elif args.command == "vor":
        if not all(0.05 <= f <= 20.0 for f in args.freq) or not 0.0 < args.amplitude_deg <= 20.0 \
                or not 0.5 <= args.cycles <= 50.0:
            parser.error("vor needs --freq in [0.05, 20] Hz, --amplitude-deg in (0, 20], --cycles in [0.5, 50]")
        if args.world_saccade is not None and not all(abs(a) <= 30.0 for a in args.world_saccade):
            parser.error("vor --world-saccade needs H and V within 30 deg")
        result = vor(args)
    elif args.command == "bench":
        if args.n < 1:
            parser.error("bench needs --n >= 1")
        result = bench(args)
    else:
        if args.to_gaze is None:
            parser.error("give --to-gaze H V (degrees), or a subcommand: batch, series, bench, vor")
        result = single(args)
    print_result(result, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
