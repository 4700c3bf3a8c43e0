"""``eye-sim``: the plant from the command line (also ``ros2 run eye_plant_sim eye-sim``).

Subcommands (angles in degrees on the command line and in ``..._deg`` keys; ``--json`` prints
exactly one JSON object on stdout):

- ``equilibrium --gaze H V [--torsion T]``: inverse statics at the Listing's-law orientation for the
  Fick gaze (H, V) plus torsion T; keys ``feasible``, ``reason``, ``spindle_rad``,
  ``tensions_n``, ``min_tension_n``, ``stiffness_eigenvalues_n_m_per_rad``.
- ``step --axis horizontal|vertical --motor-step-deg A``: paper 003 Fig. 7 (agonist +A, antagonist
  −A, XM430s in the loop); keys ``rise_time_ms`` (10–90 %), ``overshoot_pct``, ``final_deg``.
- ``range``: ``horizontal_deg``, ``vertical_deg``, ``torsion_deg`` as [min, max] reachable without
  slack, within the tension and motor limits, and stable; with paper 003's reported ranges.
- ``cyclotorsion --model push-pull|pull-only --cycles N --inverse-cycles M --amplitude-deg A``:
  paper 000 paths (34) then (35); key ``torsion_deg_after_cycle`` (N + M values).
- ``workspace``: feasibility over a horizontal × vertical × torsion grid, with a progress bar.
- ``half-angle [--angles 20 40]``: the fraction of the eye's rotation by which each rectus' pulling
  axis turns at eccentric gaze (``fraction_of_eye_rotation``; the half-angle rule is 0.5), and the
  same for the force along the wrap alone (``..._wrap_only``).
- ``equilibrium``, ``step``, ``range``, ``workspace``, ``half-angle`` take ``--pulleys none|fixed|active``
  (the rectus cable routing) and ``--pulley-muscles M ...``.
- ``head-step [--angle-deg 20] [--ideal-motors]``: paper 001 Figs 5–7 on the eye–head pair
  (:mod:`eye_plant_sim.head`): a torque step that holds the head ``--angle-deg`` to the left, the
  eye's motors held; keys ``overshoot_pct``, ``settling_time_ms`` (the head's, 2 %),
  ``eye_settling_time_ms`` (the eye's own step of the same angle), ``eye_lag_ms`` (how far the
  dragged eye trails the head), and ``eye_step_head_motion`` (the head's turn when only the eye
  steps, beside the thesis's 0.0007°).
- ``imu-drift [--duration-s 60] [--units 20]``: paper 003's drift — the eye IMU's gyroscope at rest,
  integrated alone (:func:`eye_plant_sim.imu.gyro_drift`); keys ``drift_deg_per_min`` (RMS over the
  units, raw), ``calibrated_drift_deg_per_min`` (after a stationary bias calibration) and the data
  sheet's figures beside them.
- ``nori-sweep``: the geometry × amplitude sweep of the two-tendon eye's model (22).
- ``bench``: ``real_time_factor`` of one eye at 1 kHz (wrapped cables) and ``batch_eye_steps_per_s``.
- ``perturb --seed S [--geometry-mm 1 --zero-deg 1 --stiffness 0.2 --damping 0.3 --inertia 0.2
  --camera-deg 0.5 --panel-mm 5 --panel-deg 1] --out robot.yaml``: a seeded perturbed robot, as a
  calibration overlay (:mod:`eye_plant_sim.robot`); the defaults are ``config/tolerances.yaml``'s.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from dataclasses import asdict

import numpy as np

from eye_description.calibration import apply_calibration, write_calibration
from eye_description.cli_output import print_error, print_result
from eye_description.description import PULLEY_MODELS, load_description, with_pulleys

from . import so3
from .cables import PATH_MODELS
from .dynamics import EyeModel, SingleEyeStepper, step
from .experiments import HALF_ANGLE_GAZE, half_angle_table, step_response
from .nori import LENGTH_CONSTRAINTS, MODELS, TwoTendonEye, cyclotorsion, sweep
from .robot import Perturbation, perturbed_robot
from .statics import orientation_from_angles, reachable_range, solve_equilibrium, workspace_map

#: Paper 003 §VII: the ranges reached on the robot from straight ahead.
PAPER_RANGES_DEG = {"horizontal": [-55.0, 55.0], "vertical": [-40.0, 40.0], "torsion": [-30.0, 30.0]}


def _description(args):
    """The packaged description with the cable routing of ``--pulleys`` (and ``--pulley-muscles``)."""
    return with_pulleys(load_description(with_camera=False), args.pulleys, args.pulley_muscles)


def _model(args) -> EyeModel:
    return EyeModel.from_description(_description(args), path=args.path)


def cmd_equilibrium(args) -> dict:
    result = solve_equilibrium(_model(args), orientation_from_angles(*np.radians([args.gaze[0], args.gaze[1],
                                                                                 args.torsion])))
    return {"gaze_deg": list(args.gaze), "torsion_deg": args.torsion, **result.as_dict()}


def cmd_step(args) -> dict:
    description = _description(args)
    model = EyeModel.from_description(description, path=args.path)
    response = step_response(model, description.motor, args.axis, args.motor_step_deg, args.duration_s,
                             with_motors=not args.ideal_motors)
    return {"axis": args.axis, "motor_step_deg": args.motor_step_deg, "motors_in_loop": not args.ideal_motors,
            **response.as_dict()}


def cmd_range(args) -> dict:
    model = _model(args)
    out = {}
    for axis in ("horizontal", "vertical", "torsion"):
        bounds = reachable_range(model, axis, limit_deg=args.limit_deg, resolution_deg=args.resolution_deg)
        out[f"{axis}_deg"] = bounds
        limits = []
        for bound in bounds:
            beyond = bound + math.copysign(0.05, bound)
            angles = {"horizontal": (beyond, 0, 0), "vertical": (0, beyond, 0), "torsion": (0, 0, beyond)}[axis]
            result = solve_equilibrium(model, orientation_from_angles(*np.radians(angles)))
            limits.append(result.reason if not result.feasible else f"search limit {args.limit_deg} deg")
        out[f"{axis}_limited_by"] = limits
        paper = PAPER_RANGES_DEG[axis]
        out[f"{axis}_reaches_paper_range"] = [bounds[0] <= paper[0], bounds[1] >= paper[1]]
    out["paper_ranges_deg"] = PAPER_RANGES_DEG
    out["pulleys"] = args.pulleys
    out["pulley_muscles"] = list(model.muscles[i] for i, m in enumerate(model.pulley_models) if m != "none")
    out["convention"] = "Fick gaze at Listing's law; torsion about the line of sight (eye_plant_sim.statics)"
    return out


def cmd_half_angle(args) -> dict:
    model = _model(args)
    return {"pulleys": args.pulleys, "angles_deg": args.angles,
            "gaze_axis": dict(HALF_ANGLE_GAZE),
            "fraction_of_eye_rotation": half_angle_table(model, args.angles, "total"),
            "fraction_of_eye_rotation_wrap_only": half_angle_table(model, args.angles, "wrap"),
            "half_angle_rule": 0.5}


def cmd_cyclotorsion(args) -> dict:
    eye = TwoTendonEye.from_description(load_description(with_camera=False).nori, model=args.model,
                                        length_constraint=args.length_constraint)
    run = cyclotorsion(eye, args.cycles, args.inverse_cycles, args.amplitude_deg)
    return {"model": args.model, "length_constraint": args.length_constraint, "amplitude_deg": args.amplitude_deg,
            "cycles": args.cycles, "inverse_cycles": args.inverse_cycles,
            "torsion_deg_after_cycle": np.degrees(run.torsion_rad).tolist(),
            "return_error_rad": float(np.linalg.norm(so3.log(run.final_rotation)))}


def cmd_workspace(args) -> dict:
    grid = [np.radians(np.arange(low, high + 1e-9, step)) for low, high, step in
            (args.horizontal, args.vertical, args.torsion)]
    workspace = workspace_map(_model(args), *grid)
    return {"horizontal_deg": np.degrees(workspace.horizontal_rad).tolist(),
            "vertical_deg": np.degrees(workspace.vertical_rad).tolist(),
            "torsion_deg": np.degrees(workspace.torsion_rad).tolist(),
            "feasible_fraction": workspace.feasible_fraction, "infeasible_reasons": workspace.reasons,
            "feasible": workspace.feasible.tolist(),
            "min_tension_n": np.where(workspace.feasible, workspace.min_tension_n, -1.0).tolist()}


def cmd_head_step(args) -> dict:
    from eye_description.head import load_head

    from .head import HeadModel, eye_step_head_motion, head_step_response

    description = load_description(with_camera=False)
    eye = EyeModel.from_description(description)
    head = HeadModel.from_spec(load_head().head)
    motor = None if args.ideal_motors else description.motor
    response = head_step_response(eye, head, motor, args.angle_deg, args.duration_s)
    motion = eye_step_head_motion(eye, head, motor, args.angle_deg)
    return {"angle_deg": args.angle_deg, "motors_in_loop": not args.ideal_motors, **response.as_dict(),
            "eye_step_head_motion": motion.as_dict()}


def cmd_imu_drift(args) -> dict:
    from eye_description.head import load_head

    from .imu import gyro_drift

    spec = load_head().imu
    drift = gyro_drift(spec, args.duration_s, args.units, args.calibration_s, args.seed)
    return {"imu": spec.part, "rate_hz": spec.rate_hz, **drift.as_dict()}


def cmd_nori_sweep(args) -> dict:
    result = sweep(length_constraint=args.length_constraint, cycles=args.cycles)
    return {"length_constraint": args.length_constraint, "cycles": args.cycles,
            "levels_off_fraction_per_amplitude": result.levels_off.mean(axis=(0, 1)).tolist(), **result.as_dict()}


def cmd_bench(args) -> dict:
    """Best of ``--repeats`` runs (the machine may be shared); every run's figures are reported too."""
    description = load_description(with_camera=False)
    model = EyeModel.from_description(description, path="wrapped")
    rest = solve_equilibrium(model, np.eye(3))
    goal = solve_equilibrium(model, orientation_from_angles(math.radians(20), math.radians(10))).spindle_rad
    stepper = SingleEyeStepper(model)
    dt = 1e-3
    rng = np.random.default_rng(0)
    batch = args.batch_size
    motors = rest.spindle_rad + 0.05 * rng.normal(size=(batch, 6))
    factors, throughputs = [], []
    for _ in range(args.repeats):
        rotation, omega = rest.rotation.copy(), np.zeros(3)
        start = time.perf_counter()
        # As plant_sim runs it: 5 physics steps per 200 Hz tick with the latest motor command held;
        # the command alternates between two gazes every 200 ms, so the eye keeps moving.
        for index in range(0, args.steps, 5):
            command = goal if index % 400 < 200 else rest.spindle_rad
            rotation, omega = stepper.advance(rotation, omega, command, dt, 5)
        factors.append(args.steps * dt / (time.perf_counter() - start))
        rotations = np.broadcast_to(rest.rotation, (batch, 3, 3)).copy()
        omegas = np.zeros((batch, 3))
        start = time.perf_counter()
        for _ in range(args.batch_steps):
            rotations, omegas, _ = step(model, rotations, omegas, motors, dt)
        throughputs.append(batch * args.batch_steps / (time.perf_counter() - start))
    return {"real_time_factor": max(factors), "batch_eye_steps_per_s": max(throughputs),
            "real_time_factor_runs": factors, "batch_eye_steps_per_s_runs": throughputs,
            "single_eye_step_us": 1e3 / max(factors), "batch_size": batch, "batch_steps": args.batch_steps,
            "steps": args.steps, "repeats": args.repeats, "physics_rate_hz": 1.0 / dt, "cable_path": "wrapped",
            "integrator": "rkmk4", "cpu_count": os.cpu_count(), "load_average_1min": os.getloadavg()[0]}


# -- perturbed robots (issue 11) -------------------------------------------------------------------
#: ``perturb`` flags: (flag, Perturbation field, factor from the flag's unit to SI).
PERTURB_FLAGS = (("geometry-mm", "geometry_m", 1e-3), ("zero-deg", "spindle_zero_offset_rad", math.pi / 180),
                 ("stiffness", "stiffness", 1.0), ("damping", "damping", 1.0), ("inertia", "inertia", 1.0),
                 ("camera-deg", "camera_rotation_rad", math.pi / 180), ("panel-mm", "panel_position_m", 1e-3),
                 ("panel-deg", "panel_rotation_rad", math.pi / 180))


def cmd_perturb(args) -> dict:
    sizes = Perturbation(**{field: getattr(args, flag.replace("-", "_")) * factor
                            for flag, field, factor in PERTURB_FLAGS})
    description = load_description(with_camera=True)
    robot, draws = perturbed_robot(args.seed, sizes, description)
    flags = " ".join(f"--{flag} {getattr(args, flag.replace('-', '_')):g}" for flag, _, _ in PERTURB_FLAGS)
    write_calibration(robot, args.out, f"A seeded perturbed robot: eye-sim perturb --seed {args.seed} {flags}\n"
                      "The true values of a simulated robot (uncertainty 0); load it as the plant's robot.")
    primary = solve_equilibrium(EyeModel.from_description(apply_calibration(description, robot)), np.eye(3))
    values = robot.values
    return {"out": str(args.out), "seed": args.seed, "draws": draws, "magnitudes": asdict(sizes),
            "primary_tensions_n": primary.tensions_n.tolist(), "primary_min_tension_n": primary.min_tension_n,
            "max_insertion_move_mm": float(1e3 * np.max(np.linalg.norm(values["muscles.insertion_correction"], axis=1))),
            "max_head_point_move_mm": float(1e3 * np.max(np.linalg.norm(values["muscles.head_point_correction"],
                                                                        axis=1))),
            "spindle_zero_offset_deg": np.degrees(values["muscles.spindle_zero_offset"]).tolist(),
            "stiffness_n_per_m": values["muscles.stiffness"].tolist(),
            "damping_scale": float(values["eyeball.damping_scale"]),
            "inertia_scale": float(values["eyeball.inertia_scale"])}


def add_perturb_command(add) -> None:
    perturb = add("perturb", cmd_perturb, "write a seeded perturbed robot (a calibration overlay)")
    perturb.add_argument("--seed", type=int, required=True)
    perturb.add_argument("--out", required=True, help="the robot's overlay file to write (YAML)")
    defaults = Perturbation.from_tolerances()
    for flag, field, factor in PERTURB_FLAGS:
        perturb.add_argument(f"--{flag}", type=float, default=getattr(defaults, field) / factor,
                             help=f"standard deviation (default {getattr(defaults, field) / factor:g})")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="eye-sim", description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    sub = parser.add_subparsers(dest="command", required=True)

    def add(name, function, help_text):
        command = sub.add_parser(name, help=help_text)
        command.add_argument("--json", action="store_true", default=argparse.SUPPRESS,
                             help="print one JSON object on stdout")
        command.set_defaults(function=function)
        return command

    equilibrium = add("equilibrium", cmd_equilibrium, "inverse statics at a gaze")
    equilibrium.add_argument("--gaze", nargs=2, type=float, metavar=("H", "V"), required=True,
                             help="Fick gaze angles in deg (horizontal + left, vertical + up)")
    equilibrium.add_argument("--torsion", type=float, default=0.0, help="torsion from Listing's law, deg")
    step_command = add("step", cmd_step, "agonist/antagonist motor step (paper 003 Fig. 7)")
    step_command.add_argument("--axis", choices=("horizontal", "vertical"), required=True)
    step_command.add_argument("--motor-step-deg", type=float, required=True)
    step_command.add_argument("--duration-s", type=float, default=0.6)
    step_command.add_argument("--ideal-motors", action="store_true", help="step the spindles instantly")
    range_command = add("range", cmd_range, "reachable ranges without slack")
    range_command.add_argument("--limit-deg", type=float, default=90.0)
    range_command.add_argument("--resolution-deg", type=float, default=0.5)
    half_angle = add("half-angle", cmd_half_angle, "how far each rectus' pulling axis turns with the eye")
    half_angle.add_argument("--angles", nargs="+", type=float, default=[20.0, 40.0], metavar="DEG",
                            help="eccentricities, deg, each in both directions")
    cyclo = add("cyclotorsion", cmd_cyclotorsion, "paper 000 cyclic and inverse paths")
    cyclo.add_argument("--model", choices=MODELS, required=True)
    cyclo.add_argument("--cycles", type=int, required=True)
    cyclo.add_argument("--inverse-cycles", type=int, default=0)
    cyclo.add_argument("--amplitude-deg", type=float, required=True, help="motor excursion θ̄ in deg")
    cyclo.add_argument("--length-constraint", choices=LENGTH_CONSTRAINTS, default="pulled")
    workspace = add("workspace", cmd_workspace, "feasibility over a gaze and torsion grid")
    for axis, default in (("horizontal", (-60.0, 60.0, 10.0)), ("vertical", (-45.0, 45.0, 15.0)),
                          ("torsion", (0.0, 0.0, 1.0))):
        workspace.add_argument(f"--{axis}", nargs=3, type=float, default=default, metavar=("MIN", "MAX", "STEP"))
    head_step = add("head-step", cmd_head_step, "paper 001 Figs 5-7: head torque step, eye dragged; eye step, head")
    head_step.add_argument("--angle-deg", type=float, default=20.0, help="the head's (and the eye's) step, deg left")
    head_step.add_argument("--duration-s", type=float, default=4.0)
    head_step.add_argument("--ideal-motors", action="store_true", help="the eye's spindles step at once (no XM430s)")
    imu_drift = add("imu-drift", cmd_imu_drift, "paper 003's IMU drift: the eye gyro at rest, integrated alone")
    imu_drift.add_argument("--duration-s", type=float, default=60.0)
    imu_drift.add_argument("--units", type=int, default=20, help="simulated IMUs (seeds seed .. seed + units - 1)")
    imu_drift.add_argument("--calibration-s", type=float, default=10.0, help="stationary bias calibration first")
    imu_drift.add_argument("--seed", type=int, default=0)
    nori_sweep = add("nori-sweep", cmd_nori_sweep, "geometry x amplitude sweep of model (22)")
    nori_sweep.add_argument("--length-constraint", choices=LENGTH_CONSTRAINTS, default="pulled")
    nori_sweep.add_argument("--cycles", type=int, default=8)
    bench = add("bench", cmd_bench, "one-eye real-time factor and batch throughput")
    bench.add_argument("--steps", type=int, default=20000, help="single-eye physics steps (a multiple of 5)")
    bench.add_argument("--batch-size", type=int, default=2000)
    bench.add_argument("--batch-steps", type=int, default=200)
    bench.add_argument("--repeats", type=int, default=3, help="report the best of this many runs")
    add_perturb_command(add)
    for command in (equilibrium, step_command, range_command, workspace, half_angle):
        command.add_argument("--path", choices=PATH_MODELS, default="wrapped", help="cable path model")
        command.add_argument("--pulleys", choices=PULLEY_MODELS, default="none",
                             help="rectus cable routing: none (paper 003's robot), fixed (head-fixed pulleys) or "
                                  "active (pulleys moving with the eye); positions from the description")
        command.add_argument("--pulley-muscles", nargs="+", metavar="M", default=None,
                             help="only these muscles' cables pass through their pulleys (default: every pulley "
                                  "the description has, the four recti)")
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        result = args.function(args)
    except (ValueError, RuntimeError) as error:
        print_error("eye-sim", error, args.json)
        return 2
    print_result(result, args.json, max_list_length=12)
    return 0


if __name__ == "__main__":
    sys.exit(main())
