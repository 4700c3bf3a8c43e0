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
from eye_controller.closed_loop import (CORRECTION_THRESHOLD_RAD, AimAdaptation, MissPrior, corrective_aim, miss_rad,
                                       needs_correction, plausible)
from eye_controller.execution import SETTLE_S, ExecutedRun, NonlinearPlant, PlantBatch, split_runs
from eye_controller.oculometrics import fit_duration, fit_peak_velocity, profile_shape
from eye_controller.optimal_control import CostWeights
from eye_controller.planner import PlannerConfig, SaccadePlan, SaccadePlanner
from eye_controller.plant_models import EQUILIBRIUM_MARGIN_N, PlantModels
from eye_controller.qp import SOLVERS
from eye_controller.statistics import SaccadeRun, batch_statistics
from eye_controller.targets import TorsionRule, direction_from_angles, random_saccades, saccade_walk
from eye_description.cli_output import print_result
from eye_description.description import PULLEY_MODELS, with_pulleys
from eye_description.fields import DescriptionError
from eye_plant_sim.robot import load_robot_description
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
    margin = getattr(args, "margin_n", 0.0)
    config = PlannerConfig(weights=weights, torsion=TorsionRule(mode=args.torsion), solver=args.solver,
                           tension_margin_n=PlannerConfig.tension_margin_n + margin)
    return SaccadePlanner(PlantModels(model_description(args), equilibrium_margin_n=EQUILIBRIUM_MARGIN_N + margin,
                                      uncertainty_z=getattr(args, "uncertainty_z", 0.0)), config)


# -- the robot and the model (issue 11) ----------------------------------------------------------------
def _routed(args, calibration):
    """The nominal description with ``calibration`` applied (``None``: none), its cables routed by ``--pulleys``."""
    return with_pulleys(load_robot_description(calibration), args.pulleys, args.pulley_muscles)


def model_description(args):
    """What the planner believes: the nominal description, or with the ``--model`` calibration applied."""
    return _routed(args, getattr(args, "model", None))


def robot_plant(args, planner: SaccadePlanner) -> NonlinearPlant:
    """The plant the plans run on: the ``--robot`` overlay's robot, or the planner's own model."""
    robot = getattr(args, "robot", None)
    return NonlinearPlant(planner.plant.description if robot is None else _routed(args, robot))


def add_robot_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", metavar="YAML", help="run on this robot: a calibration overlay of the true plant "
                        "(e.g. from eye-sim perturb); default: the planner's own model")
    parser.add_argument("--model", metavar="YAML", help="plan with this calibration overlay (e.g. from "
                        "eye-calibrate); default: the nominal description")


def listing_deviation_rad(rule: TorsionRule, orientations: Rotation) -> np.ndarray:
    """Angle of each orientation from the Listing's-law orientation with the same gaze (rad)."""
    listing = rule.listing_orientation(gaze_direction(orientations)) if len(orientations) == 1 else Rotation.concatenate(
        [rule.listing_orientation(d) for d in gaze_direction(orientations)])
    return (listing.inv() * orientations).magnitude()


def execute(planner: SaccadePlanner, plant: NonlinearPlant, plan: SaccadePlan, start_command):
    """Run an accepted plan open loop on the nonlinear plant through ``SETTLE_S`` of settling.

    Returns the :class:`SaccadeRun` for the statistics and the raw :class:`ExecutedRun`.
    """
    return execute_batch(planner, plant, [plan], [start_command])[0]


def execute_batch(planner: SaccadePlanner, plant: NonlinearPlant, plans: list[SaccadePlan], start_commands):
    """:func:`execute` for many plans at once (:meth:`NonlinearPlant.run_batch`): ``(SaccadeRun, ExecutedRun)`` each."""
    if not plans:
        return []
    raws = plant.run_batch([plan.start for plan in plans], start_commands, [plan.command_at for plan in plans],
                           [plan.duration_s + SETTLE_S for plan in plans])
    return [(saccade_run(planner, plan, raw), raw) for plan, raw in zip(plans, raws)]


def saccade_run(planner: SaccadePlanner, plan: SaccadePlan, run: ExecutedRun) -> SaccadeRun:
    """The statistics' view of one executed plan."""
    spindle_speed = np.abs(np.diff(run.spindle_rad, axis=0)) / np.diff(run.times_s)[:, None]
    return SaccadeRun(run.times_s, run.orientations, run.tensions_n, plan.target, plan.plan_time_s,
                      plan.duration_s, float(np.min(planner.limits.tension_min_n)),
                      float(np.max(spindle_speed)), speed_limited_fraction(planner, plan))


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
    plant = robot_plant(args, planner)
    refusals = {}
    pairs = walk_saccades(planner, args.n, args.min_amp, args.max_amp, args.seed) if args.walk \
        else random_saccade_pairs(planner, args.n, args.min_amp, args.max_amp, args.seed)
    if args.correct or args.adapt:
        return closed_loop_batch(args, planner, plant, pairs)
    records, accepted = [], []
    for start, start_eq, direction in _progress(pairs, len(pairs), "plans"):
        plan = planner.plan_gaze(direction, start, start_eq)
        record = {"start_gaze_deg": np.rad2deg(as_gaze_angles(start)[:2]).tolist(),
                  "target_direction": direction.tolist(), "accepted": plan.accepted, "reason": plan.reason}
        records.append(record)
        if not plan.accepted:
            refusals[plan.reason] = refusals.get(plan.reason, 0) + 1
            continue
        accepted.append((record, plan, start_eq.command))
    runs = [run for run, _ in execute_batch(planner, plant, [plan for _, plan, _ in accepted],
                                            [command for _, _, command in accepted])]
    for (record, plan, _), run in zip(accepted, runs):
        record.update({"target_quaternion_xyzw": plan.target.as_quat().tolist(),
                       "target_torsion_deg": float(np.rad2deg(torsion_from_listing(plan.target))),
                       "planned_duration_ms": 1e3 * plan.duration_s, "plan_time_ms": 1e3 * plan.plan_time_s,
                       "final_error_deg": float(np.rad2deg(run.final_error_rad)),
                       "min_tension_n": float(np.min(run.tensions_n)), "slack_samples": run.slack_samples,
                       "costs": plan.costs})
        saccade = run.main_saccade()
        if saccade is not None:
            record.update(saccade.as_dict())
    if args.runs:
        with open(args.runs, "w") as out:
            out.writelines(json.dumps(record) + "\n" for record in records)
    stats = batch_statistics(runs)
    stats.update({"n": args.n, "executed": len(runs), "refusals": refusals, "seed": args.seed,
                  "torsion": args.torsion, "min_amp_deg": args.min_amp, "max_amp_deg": args.max_amp,
                  "solver": planner.config.solver, "pulleys": args.pulleys, "robot": args.robot, "model": args.model})
    return stats


# -- the closed loop: corrective saccades and adaptation (issue 11) ------------------------------------
#: Trials whose medians ``adaptation_summary`` reports, in order.
ADAPTATION_WINDOW = 20
#: Issue 11's acceptance: after at most one corrective saccade, the final error within this in ≥ 95 % of trials, deg
#: (``within_acceptance_fraction``, whatever ``--correction-threshold-deg`` is).
ACCEPTANCE_ERROR_DEG = 0.3


def closed_loop_batch(args, planner: SaccadePlanner, plant: NonlinearPlant, pairs) -> dict:
    """The batch with corrective saccades (``--correct``) and adaptation (``--adapt``), :mod:`.closed_loop`.

    Each trial: the primary saccade to the target's aim, run until the eye is at rest
    (:meth:`PlantBatch.settle`); if the plant's orientation misses by more than the threshold, one
    corrective saccade from the aim to the corrected aim, run from where the primary left the eye and
    the motors, again until at rest; then the adaptation learns from the last landing. Adaptation
    needs the trials one after another (one eye); corrections alone run every trial's primary, then
    every trial's corrective, side by side. The main-sequence statistics are the primary saccades',
    each cut to its plan and ``SETTLE_S``, as in the open-loop batch.
    """
    threshold = np.deg2rad(args.correction_threshold_deg)
    adaptation = AimAdaptation() if args.adapt else None
    prior = MissPrior.from_models(planner.plant)
    block = 1 if adaptation is not None else len(pairs)
    runs, trials, refusals = [], [], {}
    slack = {"in_flight": 0, "after_plan": 0, "cables": set()}
    corrective_refusals, faults, partial = {}, 0, 0
    minimum = float(np.min(planner.limits.tension_min_n))
    feasible = lambda aim: planner.plant.equilibrium(aim).feasible
    for first in _progress(range(0, len(pairs), block), (len(pairs) + block - 1) // block, "trials"):
        prepared = []
        for start, start_eq, direction in pairs[first:first + block]:
            target = planner.config.torsion.target(direction, start=start)
            aim = target if adaptation is None else adaptation.feasible_aim(target, feasible, prior)[0]
            plan = planner.plan(aim, start, start_eq)
            if not plan.accepted:
                refusals[plan.reason] = refusals.get(plan.reason, 0) + 1
                continue
            prepared.append((target, aim, plan, start_eq.command))
        if not prepared:
            continue
        primary_plans = [plan for _, _, plan, _ in prepared]
        batch = PlantBatch(plant, [plan.start for plan in primary_plans], [command for *_, command in prepared])
        primary = batch.settle(_run_plans(batch, plant, primary_plans))
        landed = [Rotation.from_matrix(samples[-1]) for samples in primary["rotations"]]
        correctives = []
        for (target, aim, plan, _), first_landing in zip(prepared, landed):
            corrective = None
            if args.correct and needs_correction(target, first_landing, threshold):
                second_aim, kept = corrective_aim(target, aim, first_landing, prior, feasible)
                if kept > 0.0:
                    corrective = planner.plan(second_aim, aim, planner.plant.equilibrium(aim))
                reason = "aim_outside_workspace" if corrective is None else corrective.reason
                if corrective is None or not corrective.accepted:
                    corrective_refusals[reason] = corrective_refusals.get(reason, 0) + 1
                    corrective = None
                partial += corrective is not None and kept < 1.0
            correctives.append(corrective)
        final = list(landed)
        segments = [(primary, primary_plans, [False] * len(prepared))]
        if any(c is not None for c in correctives):
            held = [c if c is not None else plan for c, plan in zip(correctives, primary_plans)]
            hold_only = [c is None for c in correctives]
            second = batch.settle(_run_plans(batch, plant, held, hold_only=hold_only))
            segments.append((second, held, hold_only))
            for index, corrective in enumerate(correctives):
                if corrective is not None:
                    final[index] = Rotation.from_matrix(second["rotations"][index, -1])
        counts = [int(round((plan.duration_s + SETTLE_S) / plant.dt_s)) + 1 for plan in primary_plans]
        cut = split_runs(primary, np.arange(max(counts)) * plant.dt_s, counts)
        for index, ((target, aim, plan, _), corrective) in enumerate(zip(prepared, correctives)):
            for samples, plans, hold_only in segments:
                _count_slack(slack, samples["tensions"][index] < minimum,
                             0.0 if hold_only[index] else plans[index].duration_s, plant.dt_s)
            runs.append(saccade_run(planner, replace(plan, target=target), cut[index]))
            if adaptation is not None and plausible(target, final[index]):
                landings = [(aim, landed[index])] + ([(corrective.target, final[index])] if corrective else [])
                adaptation.learn(target, landings, prior)
            faults += not plausible(target, landed[index])
            trials.append({"primary_error_rad": miss_rad(target, landed[index]),
                           "final_error_rad": miss_rad(target, final[index]), "corrected": corrective is not None})
    stats = batch_statistics(runs) if len(runs) >= 3 else {}
    primary_errors = np.rad2deg([t["primary_error_rad"] for t in trials])
    final_errors = np.rad2deg([t["final_error_rad"] for t in trials])
    spread = (lambda errors: {"median": float(np.median(errors)), "max": float(np.max(errors))} if len(errors) else None)
    stats.update({
        "final_error_deg": spread(final_errors),
        "primary_final_error_deg": spread(primary_errors),
        "corrective_saccades": int(sum(t["corrected"] for t in trials)),
        "corrective_refusals": sum(corrective_refusals.values()),
        "corrective_refusal_reasons": corrective_refusals,
        "partial_correctives": partial,
        "faults": faults,
        "within_threshold_fraction": float(np.mean(final_errors <= args.correction_threshold_deg)) if len(trials) else None,
        "within_acceptance_fraction": float(np.mean(final_errors <= ACCEPTANCE_ERROR_DEG)) if len(trials) else None,
        "final_error_per_trial_deg": final_errors.tolist(),
        "correction_threshold_deg": args.correction_threshold_deg,
        "slack_events": slack["in_flight"] + slack["after_plan"],
        "slack_samples": {"in_flight": slack["in_flight"], "after_plan": slack["after_plan"],
                          "cables": [muscle for muscle in MUSCLES if muscle in slack["cables"]]},
        "n": args.n, "executed": len(runs), "refusals": refusals, "seed": args.seed, "torsion": args.torsion,
        "min_amp_deg": args.min_amp, "max_amp_deg": args.max_amp, "solver": planner.config.solver,
        "pulleys": args.pulleys, "robot": args.robot, "model": args.model, "margin_n": args.margin_n,
        "uncertainty_z": args.uncertainty_z, "correct": bool(args.correct), "adapt": bool(args.adapt),
        "miss_prior": prior.summary()})
    if adaptation is not None:
        windows = [primary_errors[k:k + ADAPTATION_WINDOW] for k in range(0, len(primary_errors), ADAPTATION_WINDOW)]
        stats["adaptation"] = primary_errors.tolist()
        stats["adaptation_summary"] = {**adaptation.summary(), "window_trials": ADAPTATION_WINDOW,
                                       "window_median_primary_error_deg": [float(np.median(w)) for w in windows]}
    return stats


def _count_slack(slack: dict, low: np.ndarray, flight_s: float, dt_s: float) -> None:
    """Add one eye's samples with a cable below the minimum (``low`` (K, 6)) to ``slack``: in flight up to the
    plan's last command at ``flight_s``, and after it (settling and held); and the cables that went slack."""
    flight = int(round(flight_s / dt_s)) + 1
    any_low = np.any(low, axis=1)
    slack["in_flight"] += int(np.count_nonzero(any_low[:flight]))
    slack["after_plan"] += int(np.count_nonzero(any_low[flight:]))
    slack["cables"].update(MUSCLES[cable] for cable in np.flatnonzero(np.any(low, axis=0)))


def _run_plans(batch: PlantBatch, plant: NonlinearPlant, plans: list[SaccadePlan], hold_only=None) -> dict:
    """One segment for every eye of ``batch``: each plan's commands through ``SETTLE_S`` (or, where
    ``hold_only``, its last command held), the longest setting the segment's length."""
    hold_only = hold_only or [False] * len(plans)
    durations = [0.0 if hold else plan.duration_s for plan, hold in zip(plans, hold_only)]
    times = np.arange(int(round((max(durations) + SETTLE_S) / plant.dt_s)) + 1) * plant.dt_s
    goals = np.stack([np.broadcast_to(plan.knot_commands_rad[-1], (len(times), plan.knot_commands_rad.shape[1]))
                      if hold else plan.command_at(times) for plan, hold in zip(plans, hold_only)])
    return batch.run(goals)


def add_closed_loop_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--correct", action="store_true", help="a corrective saccade after a primary saccade that "
                        "misses by more than --correction-threshold-deg (from the plant's orientation)")
    parser.add_argument("--adapt", action="store_true", help="adapt the aim to the landing errors, trial by trial "
                        "(eye_controller.closed_loop; the trials then run one after another)")
    parser.add_argument("--correction-threshold-deg", type=float, default=np.degrees(CORRECTION_THRESHOLD_RAD),
                        help="miss that triggers a corrective saccade, deg (default 0.3)")
    parser.add_argument("--margin-n", type=float, default=0.0, help="extra tension floor, N, on the planner's "
                        "equilibria and trajectories: safety for a model that is not yet calibrated (default 0)")
    parser.add_argument("--uncertainty-z", type=float, default=0.0, help="refuse starts and targets that a robot "
                        "this many standard deviations of the model's uncertainty away could not hold taut and "
                        "stiff (eye_controller.robustness; default 0: off)")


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
    add_robot_arguments(batch_parser)
    add_closed_loop_arguments(batch_parser)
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
        try:
            result = batch(args)
        except DescriptionError as error:
            parser.error(f"{error}")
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
