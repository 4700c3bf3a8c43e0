"""``eye-calibrate``: calibrate the robot from recorded data (also ``ros2 run eye_calibration eye-calibrate``).

Usage::

    eye-calibrate run --robot robot.yaml --out calibration.yaml [--seed S] [--save-recording run.npz] --json
    eye-calibrate fit BAG|run.npz --out calibration.yaml --json
    eye-calibrate vision-noise [--frames 6] --json

- ``run``: offline, no DDS. The posture set (:mod:`eye_calibration.postures`) runs on the robot of
  ``--robot`` (a calibration overlay, e.g. from ``eye-sim perturb``): the nonlinear plant, its
  camera renderer and the vision pipeline stand in for it (:mod:`eye_calibration.procedure`).
  Since the truth is known, the report also says which intervals hold it.
- ``fit``: from a rosbag2 bag of a calibration run through the graph (:mod:`eye_calibration.bag`), or
  from a recording that ``run --save-recording`` kept (``.npz``), to refit the same data.
- ``vision-noise``: the free-pose vision's error over the posture set on the nominal robot, rendered as
  ``run`` renders: the measurement behind the vision's sensor model (:mod:`eye_calibration.vision_noise`).

Both find the settled postures and transients in the data and run the same fit
(:func:`eye_calibration.fit.calibrate`). A fit that does not converge, or data with too few
settled postures, says so (exit status 3) and writes nothing. ``--json`` prints one JSON object.
"""

from __future__ import annotations

import os

# Small dense linear algebra: BLAS threads only contend for the cores (see eye_controller.cli).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import sys
import time

import numpy as np

from eye_description.calibration import nominal_calibration, write_calibration
from eye_description.cli_output import print_result
from eye_description.description import EyeDescription, load_description
from eye_description.fields import DescriptionError
from eye_plant_sim.robot import load_robot_description

from .fit import MIN_FIT_POSTURES, CalibrationError, calibrate
from .postures import believed_plant, posture_set, schedule
from .procedure import OfflineConfig, record_offline
from .recording import Recording, extract

#: Every this many-th settled posture is held out of the fit to test it.
HELD_OUT_EVERY = 5
#: Exit status of a calibration that cannot be done from the data.
EXIT_NOT_CALIBRATED = 3


def held_out_mask(count: int) -> np.ndarray:
    return np.arange(count) % HELD_OUT_EVERY == HELD_OUT_EVERY - 1


def calibrate_recording(recording: Recording, nominal: EyeDescription, robot_name: str, source: str,
                        truth=None, dynamic: bool = True, min_postures: int = MIN_FIT_POSTURES) -> tuple[object, dict]:
    """Settled postures and transients of ``recording``, both fit stages (the static one alone without
    ``dynamic``: damping and inertia stay at their priors), and the report; at least ``min_postures`` fitted."""
    postures, transients = extract(recording, nominal.motor.rad_per_pulse)
    result = calibrate(nominal, nominal_calibration(nominal), postures, transients if dynamic else [],
                       held_out_mask(len(postures)), robot_name, source, truth, min_postures)
    report = dict(result.report)
    report["robot_time_s"] = recording.robot_time_s
    report["dynamic_fit"] = "run" if dynamic else "skipped: damping and inertia scales kept at their priors"
    return result, report


def truth_coverage(report: dict) -> dict:
    """Of the identified parameters, how many 95 % intervals hold the truth (offline runs only)."""
    rows = [row for stage in ("static", "dynamic") if stage in report for row in report[stage]["parameters"]
            if row["identified"] and "truth_in_interval" in row]
    inside = [row["parameter"] for row in rows if row["truth_in_interval"]]
    return {"identified": len(rows), "truth_in_interval": len(inside),
            "fraction": len(inside) / len(rows) if rows else None,
            "outside": [row["parameter"] for row in rows if not row["truth_in_interval"]]}


def run(args) -> dict:
    nominal = load_description()
    robot = load_robot_description(args.robot)
    prior = nominal_calibration(nominal)
    clock = time.perf_counter()
    postures = posture_set(nominal, prior)
    plan = schedule(believed_plant(nominal, prior), postures)
    recording = record_offline(robot, nominal, plan, OfflineConfig(seed=args.seed))
    if args.save_recording:
        recording.save(args.save_recording)
    recorded = time.perf_counter()
    result, report = calibrate_recording(recording, nominal, f"calibrated offline from {args.robot}",
                                         f"eye-calibrate run --robot {args.robot} --seed {args.seed}",
                                         truth=robot.calibration)
    report.update({"robot": args.robot, "postures_planned": len(postures), "schedule_s": plan.duration_s,
                   "coverage": truth_coverage(report), "record_wall_s": recorded - clock,
                   "fit_wall_s": time.perf_counter() - recorded})
    return write_overlay(result, args.out, report)


def fit(args) -> dict:
    from .bag import recording_from_bag

    nominal = load_description()
    recording = Recording.load(args.bag) if str(args.bag).endswith(".npz") else recording_from_bag(args.bag)
    result, report = calibrate_recording(recording, nominal, f"calibrated from {args.bag}",
                                         f"eye-calibrate fit {args.bag}")
    report["bag"] = args.bag
    return write_overlay(result, args.out, report)


def vision_noise(args) -> dict:
    from .vision_noise import measure

    return measure(load_description(), args.frames)


def write_overlay(result, out: str, report: dict) -> dict:
    """Write ``result``'s calibration overlay to ``out`` (YAML); ``report`` with ``out`` and ``converged``."""
    write_calibration(result.calibration, out, "Calibration of the robotic eye by eye-calibrate (issue 11).\n"
                      "uncertainty: posterior standard deviation (1 sigma); see the JSON report for the\n"
                      "identifiability and the held-out residuals.")
    report["out"] = out
    report["converged"] = True
    return report


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="eye-calibrate", description=__doc__.split("\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    run_parser = sub.add_parser("run", help="calibrate offline a simulated robot (no DDS)")
    run_parser.add_argument("--robot", required=True, help="the true robot: a calibration overlay (eye-sim perturb)")
    run_parser.add_argument("--seed", type=int, default=0, help="seed of the camera's sensor noise")
    run_parser.add_argument("--save-recording", metavar="NPZ", help="also keep the recorded streams (numpy .npz) "
                            "for eye-calibrate fit")
    run_parser.set_defaults(function=run)
    fit_parser = sub.add_parser("fit", help="calibrate from a bag of a calibration run")
    fit_parser.add_argument("bag", help="rosbag2 bag directory, or a recording from run --save-recording (.npz)")
    fit_parser.set_defaults(function=fit)
    noise_parser = sub.add_parser("vision-noise", help="measure the free-pose vision's error over the posture set")
    noise_parser.add_argument("--frames", type=_positive_int, default=6,
                              help="frames averaged per posture, as a settled window")
    noise_parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    noise_parser.set_defaults(function=vision_noise)
    for command in (run_parser, fit_parser):
        command.add_argument("--out", required=True, help="the calibration overlay to write (YAML)")
        command.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    return parser


def main(argv=None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        result = args.function(args)
        status = 0
    except (CalibrationError, DescriptionError) as error:
        result = {"converged": False, "error": str(error), "out": None}
        status = EXIT_NOT_CALIBRATED if isinstance(error, CalibrationError) else 2
    return print_outcome("eye-calibrate", result, status, args.json)


def print_outcome(program: str, result: dict, status: int, as_json: bool) -> int:
    """Print a calibration's report, or (status not 0, no ``as_json``) its error on stderr; return ``status``."""
    if status and not as_json:
        print(f"{program}: {result['error']} (nothing written)", file=sys.stderr)
    else:
        print_result(result, as_json)
    return status


if __name__ == "__main__":
    sys.exit(main())
