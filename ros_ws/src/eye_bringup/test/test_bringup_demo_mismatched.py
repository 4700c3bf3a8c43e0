"""eye-demo's mismatched-robot segment without DDS (issue 11): the demo-sized posture set its calibration
through DDS runs, and the summary line that sets its phases side by side."""

from __future__ import annotations

import numpy as np

from eye_bringup.calibration_plans import calibration_plans, calibration_schedule
from eye_bringup.demo import (DEMO_CALIBRATION_MIN_POSTURES, DEMO_CALIBRATION_POSTURES, DemoOptions,
                              mismatch_summary_line, mismatch_targets)
from eye_calibration.cli import held_out_mask
from eye_description.calibration import nominal_calibration
from eye_description.description import load_description
from eye_description.frames import as_gaze_angles


def test_the_demos_posture_set_brackets_its_targets_and_goes_to_the_driver_whole():
    """`make demo` calibrates the mismatched robot on a demo-sized posture set: every posture the
    uncertainty screen keeps is held as planned and, where the screen keeps it, co-contracted right after (which
    tells the zero offsets from the geometry); the set spans every target of the demo's mismatched run in both
    gaze angles; enough postures remain for the fit beside the held-out ones; and the whole schedule, led in from
    the sim's motors at 0 rad, is cut into plans the driver accepts within the motors' limits."""
    nominal = load_description()
    config = DEMO_CALIBRATION_POSTURES
    schedule = calibration_schedule(nominal, nominal_calibration(nominal), config)
    grid = schedule.postures
    twins = np.flatnonzero(grid.cocontracted)
    assert twins.size and np.all(~grid.cocontracted[twins - 1])
    np.testing.assert_array_equal(grid.angles_deg[twins], grid.angles_deg[twins - 1])
    assert np.count_nonzero(~held_out_mask(len(grid))) >= DEMO_CALIBRATION_MIN_POSTURES
    gaze = grid.angles_deg[:, :2]
    for target in mismatch_targets(DemoOptions(out=None).mismatch_gaze_deg):
        h, v = np.degrees(as_gaze_angles(target)[:2])
        assert gaze[:, 0].min() - 1e-6 <= h <= gaze[:, 0].max() + 1e-6, h
        assert gaze[:, 1].min() - 1e-6 <= v <= gaze[:, 1].max() + 1e-6, v
    limits = (nominal.motor.position_limit_min_rad, nominal.motor.position_limit_max_rad)
    plans = calibration_plans(schedule, np.zeros(6), config.move_speed_rad_s, limits)
    assert len(plans) == len(schedule.hold_windows_s) + 1


def test_the_mismatched_robots_line_sets_before_adaptation_and_after_calibration_side_by_side():
    """eye-demo's ninth summary line (issue 11): each phase's primary and final miss, the slack over every phase, how
    the calibration through DDS was made, or that it failed (the demo's other figures stand)."""
    def phase(primary, final, final_max, trials=4):
        return {"primary_miss_deg": {"median": primary}, "final_miss_deg": {"median": final, "max": final_max},
                "primary_miss_per_trial_deg": [primary] * trials}

    phases = {"before": phase(1.26, 1.26, 2.31, 2), "adaptation": phase(0.92, 0.08, 0.24),
              "before, after calibration": phase(0.05, 0.05, 0.09, 2)}
    tension = {"status": "ok", "slack_samples": 3}
    calibration = {"converged": True, "postures": {"fit": 15}, "robot_time_s": 21.5,
                   "held_out_residuals": {"calibrated": {"vision_rms_deg": 0.037}, "nominal": {"vision_rms_deg": 0.791}}}
    line = mismatch_summary_line(1, phases, tension, 2, calibration)
    parts = [line.index(text) for text in ("before primary 1.26, final 1.26 / max 2.31",
                                           "adaptation primary 0.92 (last round 0.92), final 0.08 / max 0.24",
                                           "before, after calibration primary 0.05, final 0.05 / max 0.09",
                                           "slack samples, every phase: 3",
                                           "15 postures fitted in 21.5 s of robot time, static fit")]
    assert parts == sorted(parts)
    failed = mismatch_summary_line(1, dict(list(phases.items())[:2]), tension, 2,
                                   {"converged": False, "error": "only 4 settled postures to fit"})
    assert failed.endswith("calibration through DDS failed: only 4 settled postures to fit")
    assert "after calibration" not in failed
