"""eye-plan: one JSON object on stdout with the issue's keys, for a saccade, a small batch and the bench."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

EYE_PLAN = str(Path(sys.executable).parent / "eye-plan")


def run_json(*args: str) -> dict:
    completed = subprocess.run([EYE_PLAN, *args, "--json"], capture_output=True, text=True, timeout=600, check=True)
    lines = [line for line in completed.stdout.splitlines() if line.strip()]
    assert len(lines) == 1, completed.stdout
    return json.loads(lines[0])


@pytest.mark.slow
def test_single_saccade_json():
    result = run_json("--to-gaze", "12", "-6", "--from-gaze", "-4", "3")
    for key in ("duration_ms", "peak_velocity_dps", "final_error_deg", "min_tension_n", "listing_deviation_deg",
                "plan_time_ms"):
        assert isinstance(result[key], float), key
    assert result["accepted"] is True
    assert result["final_error_deg"] < 0.2 and result["min_tension_n"] >= 0.5
    # The gaze turns 18.3 deg: the peak speed lies above the saccade's mean speed and, for a single-peaked
    # profile, within twice it (a minimum-jerk profile peaks at 1.875 times its mean).
    mean_dps = 18.338 / (1e-3 * result["measured_duration_ms"])
    assert mean_dps < result["peak_velocity_dps"] < 2.0 * mean_dps


def test_unreachable_target_json_says_why():
    result = run_json("--to-gaze", "60", "0")
    assert result["accepted"] is False and result["reason"] == "outside_workspace" and result["detail"]


@pytest.mark.slow
def test_small_batch_json_has_the_issue_keys():
    result = run_json("batch", "--n", "5", "--min-amp", "5", "--max-amp", "25", "--seed", "4")
    assert set(result["final_error_deg"]) == {"median", "max"}
    assert isinstance(result["slack_events"], int)
    assert isinstance(result["listing_plane_sd_deg"], float)
    assert isinstance(result["max_trajectory_listing_dev_deg"], float)
    assert {"duration_slope_ms_per_deg", "duration_intercept_ms", "duration_r2", "vmax_dps",
            "amp_constant_deg"} <= set(result["main_sequence"])
    assert isinstance(result["skewness_by_amplitude"], list)
    assert set(result["plan_time_ms"]) == {"median", "p95"}
    assert result["executed"] + sum(result["refusals"].values()) == 5


@pytest.mark.slow
def test_bench_json_compares_solvers():
    result = run_json("bench", "--n", "3", "--solvers", "daqp", "clarabel", "osqp")
    assert set(result["solvers"]) == {"daqp", "clarabel", "osqp"}
    assert result["solver"] == "daqp" and set(result["plan_time_ms"]) == {"median", "p95"}
    assert result["solvers"]["clarabel"]["max_cost_difference_vs_first"] < 1e-3
    assert result["solvers"]["osqp"]["max_cost_difference_vs_first"] < 1e-2


@pytest.mark.slow
def test_series_json_reports_both_phases_and_refuses_with_a_reason():
    result = run_json("series", "--direction", "left", "--amplitudes", "5", "10", "40")
    assert result["direction"] == "left"
    small, larger, beyond = result["saccades"]
    for record in (small, larger):
        assert record["accepted"] is True and record["slack_samples"] == 0
        assert record["acceleration_ms"] + record["deceleration_ms"] == pytest.approx(record["duration_ms"])
        assert record["skewness"] == pytest.approx(record["acceleration_ms"] / record["duration_ms"])
        assert 0.0 < record["half_amplitude_fraction"] < 1.0 and 0.0 < record["plateau_fraction"] <= 1.0
        assert record["tensions"]["agonist"]["muscle"] == "MR" and record["tensions"]["antagonist"]["muscle"] == "LR"
    assert larger["deceleration_ms"] > small["deceleration_ms"]
    # Adduction past about 27 deg is outside this eye's workspace (the wrapped LR slips over the globe).
    assert beyond["accepted"] is False and beyond["reason"] == "outside_workspace" and beyond["detail"]


@pytest.fixture(scope="module")
def perturbed_robot_file(tmp_path_factory):
    from eye_description.calibration import write_calibration
    from eye_plant_sim.robot import perturbed_robot

    path = tmp_path_factory.mktemp("robot") / "robot.yaml"
    write_calibration(perturbed_robot(11)[0], path)
    return path


@pytest.mark.slow
def test_mismatched_batch_runs_nominal_plans_on_another_robot_with_the_same_keys(perturbed_robot_file):
    result = run_json("batch", "--n", "4", "--min-amp", "5", "--max-amp", "20", "--seed", "4",
                      "--robot", str(perturbed_robot_file))
    assert result["robot"] == str(perturbed_robot_file) and result["model"] is None
    assert {"final_error_deg", "slack_events", "listing_plane_sd_deg", "main_sequence", "skewness_by_amplitude",
            "plan_time_ms", "executed", "refusals"} <= set(result)
    # Geometry off by about a millimetre moves the equilibria by degrees (issue 11): the nominal plans miss.
    assert result["final_error_deg"]["median"] > 0.2


def test_a_bad_robot_file_is_refused_with_the_field_named(perturbed_robot_file, tmp_path):
    import yaml

    data = yaml.safe_load(perturbed_robot_file.read_text())
    data["muscles"]["IR"]["stiffness"]["value"] = -10.0
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(data))
    completed = subprocess.run([EYE_PLAN, "batch", "--n", "3", "--robot", str(bad), "--json"], capture_output=True,
                               text=True, timeout=600)
    assert completed.returncode == 2
    assert "muscles.IR.stiffness.value" in completed.stderr and completed.stdout == ""


@pytest.mark.slow
def test_closed_loop_batch_corrects_the_misses_adapts_and_keeps_every_cable_taut(perturbed_robot_file):
    """Nominal plans on another robot, with the margins, a corrective saccade and adaptation (issue 11 §3)."""
    result = run_json("batch", "--n", "4", "--min-amp", "5", "--max-amp", "20", "--seed", "4",
                      "--robot", str(perturbed_robot_file), "--correct", "--adapt", "--uncertainty-z", "2",
                      "--margin-n", "1", "--correction-threshold-deg", "0.15")
    assert result["correct"] and result["adapt"] and result["faults"] == 0
    executed = result["executed"]
    assert len(result["adaptation"]) == len(result["final_error_per_trial_deg"]) == executed == 4
    primary, final = np.array(result["adaptation"]), np.array(result["final_error_per_trial_deg"])
    # A primary miss beyond the threshold gets one corrective saccade, which lands closer than the primary did.
    missed = primary > 0.15
    assert result["corrective_saccades"] == np.count_nonzero(missed) > 0
    assert np.all(final[missed] < primary[missed])
    assert result["within_acceptance_fraction"] == np.mean(final <= 0.3)
    # The margins: no cable below the minimum tension in any sample of either saccade.
    assert result["slack_events"] == 0


def test_vor_refuses_a_frequency_out_of_range(capsys):
    """In process (argparse's exit 2); the experiment's JSON is checked by test_controller_vor."""
    from eye_controller.cli import main

    with pytest.raises(SystemExit) as exit_info:
        main(["vor", "--freq", "0", "--json"])
    assert exit_info.value.code == 2 and "vor needs --freq" in capsys.readouterr().err


def test_a_closed_loop_batch_with_no_trial_executed_reports_instead_of_crashing():
    """Every target refused (here: none drawn) leaves nothing to run: the keys say so, with no statistics."""
    from eye_controller.cli import _parser, _planner, closed_loop_batch, robot_plant

    args = _parser().parse_args(["batch", "--n", "3", "--correct", "--adapt"])
    planner = _planner(args)
    result = closed_loop_batch(args, planner, robot_plant(args, planner), [])
    assert result["executed"] == 0 and result["final_error_deg"] is None and result["adaptation"] == []
    assert result["slack_events"] == 0 and "main_sequence" not in result
