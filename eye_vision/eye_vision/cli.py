"""``eye-torsion``: the painted line's angle and the torsion in image files, and the vision benchmark.

    eye-torsion IMAGE... [--reference REF | --reference-angle-deg A] [--panel [YAML]] [--max-tilt-deg T] [--json]
    eye-torsion bench [--frames N] [--json]
    eye-torsion fusion [--duration-s S] [--latency-ms L] [--jitter-ms J] [--imu-noise-factor F]
                       [--head-torque-nm T] [--seed N] [--json]

Per image: ``line_angle_deg`` (alpha, counter-clockwise from the image's vertical as displayed, see
eye_vision.line), ``hough_angle_deg`` (the plain Hough peak at its bin size), with a reference
``torsion_deg`` (``beta = alpha - alpha0``, paper 000 §II), and ``quality`` (``angle_std_deg``, the
fit's standard error; ``rms_residual_px``; ``inliers``; ``edges``; ``hough_votes``). An image without a
line gets ``"line_angle_deg": null`` and an ``error``; the exit status is then 1.

``bench`` renders synthetic 640x480 frames with the project's eye camera (eye_plant_sim.eye_camera;
noise sigma 5 grey levels, 1 px blur) and reports, on one core (``cv2.setNumThreads(1)``):
``fps_line`` and ``fps_markers`` (measurement only, rendering excluded) per CPU second of the
single-threaded process, i.e. what one dedicated core sustains, with ``fps_*_wall`` per wall-clock
second beside them (lower on a machine shared with other work), and the errors against the
rendered truth: ``rms_error_deg``/``max_error_deg`` of the line over torsions uniform in +-5 deg,
``hough_rms_error_deg`` of the plain Hough peak, ``lsd_*`` of OpenCV's line segment detector (the
alternative refinement, for comparison), the markers' worst per-axis error over +-30 deg
with and without the fixed-centre refinement, and ``fps_render`` of the synthetic camera itself.
``fusion`` is the fused-orientation benchmark (eye_vision.fusion_experiment): saccades and fixations
of the simulated eye with its XM430s, its simulated BMI088 and its rendered camera measured by the
markers, delayed; gyro-only, vision-only and fused errors against the plant's truth (``rms_*_deg``,
``max_*_deg`` in fixation and in saccades), vision's latency and the fused output's (``*_ms``).

A ``--json`` run prints exactly one JSON object.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import cv2
import numpy as np
from tqdm import tqdm

from eye_description.cli_output import print_error, print_result

from .images import ImageError, read_grey
from .line import LineDetector, lsd_line_angle, painted_line_detector, torsion_from_line_angles


def _line_report(line, reference_angle: float | None) -> dict:
    report = {
        "line_angle_deg": math.degrees(line.angle),
        "hough_angle_deg": math.degrees(line.hough_angle),
        "hough_bin_deg": math.degrees(line.hough_bin),
        "quality": {"angle_std_deg": math.degrees(line.angle_std), "rms_residual_px": line.rms_residual_px,
                    "inliers": line.inliers, "edges": line.edges, "hough_votes": line.hough_votes},
    }
    if reference_angle is not None:
        report["torsion_deg"] = math.degrees(torsion_from_line_angles(line.angle, reference_angle))
    return report


def measure_images(paths: list[str], detector: LineDetector, reference_path: str | None = None,
                   reference_angle: float | None = None) -> dict:
    """The JSON-ready report of ``eye-torsion IMAGE...`` (angles in the report in deg)."""
    report: dict = {"images": []}
    if reference_path is not None:
        reference = detector.detect(read_grey(reference_path))
        if reference is None:
            raise ImageError("no_line", f"no line found in the reference image {reference_path}")
        reference_angle = reference.angle
        report["reference"] = {"path": reference_path, **_line_report(reference, None)}
    elif reference_angle is not None:
        report["reference"] = {"line_angle_deg": math.degrees(reference_angle)}
    for path in paths:
        entry: dict = {"path": path}
        try:
            line = detector.detect(read_grey(path))
        except ImageError as error:
            entry.update(line_angle_deg=None, error=str(error))
        else:
            if line is None:
                entry.update(line_angle_deg=None, error="no line found")
            else:
                entry.update(_line_report(line, reference_angle))
        report["images"].append(entry)
    return report


def _timed_rates(function, frames: list[np.ndarray]) -> tuple[float, float]:
    """Frames per second of ``function``: per CPU second of this process (one core's throughput, as
    the process runs single-threaded), and per wall-clock second (lower when other work shares the core)."""
    wall, cpu = time.perf_counter(), time.process_time()
    for frame in frames:
        function(frame)
    return len(frames) / (time.process_time() - cpu), len(frames) / (time.perf_counter() - wall)


def _rendered_frames(camera, panel, frames: int, seed: int, progress=None):
    """``frames`` line frames (primary gaze, torsion uniform in ±5°) with their line angles (rad), and
    ``frames`` marker frames (Fick angles uniform in ±30°) with their orientations, and the CPU s it took."""
    from eye_description.frames import from_gaze_angles
    from eye_plant_sim.eye_camera import EyeCamera

    eye_camera = EyeCamera(camera, panel, noise_sigma=5.0, blur_px=1.0, seed=seed)
    rng = np.random.default_rng(seed)
    torsions = rng.uniform(-math.radians(5.0), math.radians(5.0), frames)
    gazes = rng.uniform(-math.radians(30.0), math.radians(30.0), (frames, 3))
    line_frames, line_truth, marker_frames, marker_truth = [], [], [], []
    ends = panel.panel_to_head(panel.line_endpoints_panel())
    render_cpu = time.process_time()
    for index in range(frames):
        rotation = from_gaze_angles(0.0, 0.0, torsions[index])
        line_frames.append(eye_camera.render(rotation))
        pixels = eye_camera.project(rotation, ends)
        up = pixels[1] - pixels[0]                       # bottom end to top end
        line_truth.append(math.atan2(-up[0], -up[1]))
        rotation = from_gaze_angles(*gazes[index])
        marker_frames.append(eye_camera.render(rotation))
        marker_truth.append(rotation)
        if progress is not None:
            progress()
    return line_frames, line_truth, marker_frames, marker_truth, time.process_time() - render_cpu


def _marker_errors(estimator, frames, truths) -> np.ndarray:
    """Per-axis absolute errors (deg, (found, 3)) of the marker estimates against the rendered truth."""
    worst = []
    for frame, truth in zip(frames, truths):
        estimate = estimator.estimate(frame)
        if estimate is not None:
            worst.append(np.abs(np.degrees((truth.inv() * estimate.rotation).as_rotvec())))
    return np.array(worst).reshape(-1, 3)


def benchmark(frames: int = 40, seed: int = 0, progress=None) -> dict:
    """Speed and accuracy of the line and marker methods on rendered 640x480 frames (see module doc)."""
    from eye_description.camera import load_camera_and_panel

    from .markers import MarkerOrientation

    cv2.setNumThreads(1)
    camera, panel = load_camera_and_panel()
    line_frames, line_truth, marker_frames, marker_truth, render_cpu = _rendered_frames(camera, panel, frames, seed,
                                                                                        progress)
    detector = painted_line_detector(camera, panel)
    free = MarkerOrientation(camera.camera_matrix, camera.distortion, panel, camera.R_eye_camera,
                             camera.t_eye_camera, fixed_centre=False)
    fixed = MarkerOrientation(camera.camera_matrix, camera.distortion, panel, camera.R_eye_camera,
                              camera.t_eye_camera, fixed_centre=True)
    lines = [detector.detect(frame) for frame in line_frames]
    found = [(line, truth) for line, truth in zip(lines, line_truth) if line is not None]
    errors = np.degrees([line.angle - truth for line, truth in found])
    hough_errors = np.degrees([line.hough_angle - truth for line, truth in found])
    lsd = [(lsd_line_angle(frame), truth) for frame, truth in zip(line_frames, line_truth)]
    lsd_errors = np.degrees([angle - truth for angle, truth in lsd if angle is not None])
    free_errors = _marker_errors(free, marker_frames, marker_truth)
    fixed_errors = _marker_errors(fixed, marker_frames, marker_truth)
    fps_line, fps_line_wall = _timed_rates(detector.detect, line_frames)
    fps_markers, fps_markers_wall = _timed_rates(fixed.estimate, marker_frames)
    fps_free, _ = _timed_rates(free.estimate, marker_frames)
    fps_lsd, _ = _timed_rates(lsd_line_angle, line_frames)
    return {
        "frames": frames,
        "resolution": [camera.width, camera.height],
        "threads": cv2.getNumThreads(),
        "fps_line": fps_line,
        "fps_markers": fps_markers,
        "fps_line_wall": fps_line_wall,
        "fps_markers_wall": fps_markers_wall,
        "fps_markers_free_pnp": fps_free,
        "rms_error_deg": float(np.sqrt(np.mean(errors ** 2))),
        "max_error_deg": float(np.max(np.abs(errors))),
        "hough_rms_error_deg": float(np.sqrt(np.mean(hough_errors ** 2))),
        "hough_max_error_deg": float(np.max(np.abs(hough_errors))),
        "hough_bin_deg": math.degrees(detector.hough_bin),
        "lsd_rms_error_deg": float(np.sqrt(np.mean(lsd_errors ** 2))),
        "lsd_max_error_deg": float(np.max(np.abs(lsd_errors))),
        "fps_lsd": fps_lsd,
        "fps_render": 2 * frames / render_cpu,
        "line_found": len(found),
        "markers_found": len(fixed_errors),
        "markers_max_error_deg_per_axis": fixed_errors.max(axis=0).tolist(),
        "markers_free_pnp_max_error_deg_per_axis": free_errors.max(axis=0).tolist(),
        "markers_rms_error_deg": float(np.sqrt(np.mean(fixed_errors ** 2))),
    }


def _bench_main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="eye-torsion bench", description="speed and accuracy on synthetic frames")
    parser.add_argument("--frames", type=int, default=40, help="frames per method (default 40)")
    parser.add_argument("--seed", type=int, default=0, help="random seed of the torsions, gazes and noise")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    if args.frames < 2:
        parser.error("--frames must be at least 2")
    with tqdm(total=args.frames, desc="rendering", file=sys.stderr, disable=None) as bar:
        result = benchmark(args.frames, args.seed, progress=lambda: bar.update(1))
    print_result(result, args.json)
    return 0


def _fusion_main(argv: list[str]) -> int:
    from .fusion_experiment import fusion_experiment

    parser = argparse.ArgumentParser(prog="eye-torsion fusion",
                                     description="gyro-only, vision-only and fused orientation against the plant")
    parser.add_argument("--duration-s", type=float, default=6.0, help="simulated time (default 6 s; 1 s at rest)")
    parser.add_argument("--latency-ms", type=float, default=40.0, help="vision's delay after exposure (default 40)")
    parser.add_argument("--jitter-ms", type=float, default=10.0, help="plus a uniform jitter up to this (default 10)")
    parser.add_argument("--imu-noise-factor", type=float, default=1.0,
                        help="the simulated gyro's noise and bias instability, times the data sheet's (default 1)")
    parser.add_argument("--head-torque-nm", type=float, default=0.0,
                        help="a free head driven by a 1 Hz yaw torque of this amplitude (default 0: fixed head)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    if args.duration_s <= 1.5:
        parser.error("--duration-s must exceed 1.5 s (1 s at rest, then saccades)")
    if args.latency_ms < 0.0 or args.jitter_ms < 0.0 or args.imu_noise_factor <= 0.0:
        parser.error("--latency-ms and --jitter-ms must be >= 0, --imu-noise-factor > 0")
    with tqdm(total=int(args.duration_s * 30.0) + 1, desc="frames", file=sys.stderr, disable=None) as bar:
        result = fusion_experiment(args.duration_s, seed=args.seed, vision_latency_s=1e-3 * args.latency_ms,
                                   vision_jitter_s=1e-3 * args.jitter_ms, imu_noise_factor=args.imu_noise_factor,
                                   head_torque_n_m=args.head_torque_nm, progress=lambda: bar.update(1))
    print_result(result, args.json)
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "bench":
        return _bench_main(argv[1:])
    if argv and argv[0] == "fusion":
        return _fusion_main(argv[1:])
    parser = argparse.ArgumentParser(
        prog="eye-torsion", description="line angle and cyclotorsion (paper 000: beta = alpha - alpha0) in images",
        epilog="'eye-torsion bench' runs the benchmark (see 'eye-torsion bench --help'), 'eye-torsion fusion' "
               "the fused-orientation benchmark; name an image file 'bench' or 'fusion' as ./bench, ./fusion")
    parser.add_argument("images", nargs="+", metavar="IMAGE", help="image files (any format OpenCV reads)")
    reference = parser.add_mutually_exclusive_group()
    reference.add_argument("--reference", metavar="REF", help="image at zero torsion; alpha0 is its line angle")
    reference.add_argument("--reference-angle-deg", type=float, metavar="A", help="alpha0 in degrees")
    parser.add_argument("--max-tilt-deg", type=float, default=None,
                        help="only consider lines within this angle of the image's vertical (default: any)")
    parser.add_argument("--hough-bin-deg", type=float, default=0.5, help="Hough theta bin (default 0.5)")
    parser.add_argument("--panel", nargs="?", const="", metavar="DESCRIPTION",
                        help="only accept the calibration panel's painted line (a dark band of the width the "
                             "camera description predicts; optional camera/panel YAML, default the packaged one)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    options = {"hough_bin": math.radians(args.hough_bin_deg)}
    if args.max_tilt_deg is not None:
        options["max_tilt"] = math.radians(args.max_tilt_deg)
    try:
        if args.panel is None:
            detector = LineDetector(**options)
        else:
            from eye_description.camera import load_camera_and_panel
            detector = painted_line_detector(*load_camera_and_panel(args.panel or None), **options)
    except ValueError as error:   # DescriptionError is a ValueError
        parser.error(str(error))
    reference_angle = None if args.reference_angle_deg is None else math.radians(args.reference_angle_deg)
    try:
        report = measure_images(args.images, detector, args.reference, reference_angle)
    except ImageError as error:
        print_error("eye-torsion", error, args.json)
        return 2
    if args.json:
        print(json.dumps(report))
    else:
        for entry in report["images"]:
            if entry["line_angle_deg"] is None:
                print(f"{entry['path']}: {entry['error']}")
                continue
            torsion = f", torsion {entry['torsion_deg']:+.4f} deg" if "torsion_deg" in entry else ""
            print(f"{entry['path']}: line {entry['line_angle_deg']:+.4f} deg (hough "
                  f"{entry['hough_angle_deg']:+.2f}){torsion}, std {entry['quality']['angle_std_deg']:.4f} deg, "
                  f"{entry['quality']['inliers']} edge points")
    return 0 if all(entry["line_angle_deg"] is not None for entry in report["images"]) else 1


if __name__ == "__main__":
    sys.exit(main())
