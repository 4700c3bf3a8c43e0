"""The eye-sim CLI: one JSON object per command, with the keys the issue names and physical values."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from eye_description.description import load_description
from eye_plant_sim.cli import main
from eye_plant_sim.dynamics import EyeModel
from eye_plant_sim.experiments import step_response


def run_json(capsys, *argv):
    assert main([*argv, "--json"]) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1
    return json.loads(out)


def test_equilibrium(capsys):
    result = run_json(capsys, "equilibrium", "--gaze", "20", "10", "--torsion", "2")
    assert result["feasible"] is True
    assert len(result["spindle_rad"]) == 6 and len(result["tensions_n"]) == 6
    assert result["min_tension_n"] == min(result["tensions_n"]) >= 0.5


def test_step_reports_the_cores_step_response(capsys):
    result = run_json(capsys, "step", "--axis", "vertical", "--motor-step-deg", "10", "--duration-s", "0.4")
    description = load_description(with_camera=False)
    response = step_response(EyeModel.from_description(description), description.motor, "vertical", 10.0,
                             duration_s=0.4)
    assert {key: result[key] for key in response.as_dict()} == pytest.approx(response.as_dict())
    assert result["axis"] == "vertical" and result["motor_step_deg"] == 10.0 and result["motors_in_loop"] is True
    assert result["final_deg"] > 0.0          # the vertical agonist (SR) raises the eye: vertical is + up


def test_range(capsys):
    result = run_json(capsys, "range", "--resolution-deg", "5")
    for axis in ("horizontal", "vertical", "torsion"):
        low, high = result[f"{axis}_deg"]
        assert low < 0 < high
        assert len(result[f"{axis}_limited_by"]) == 2


def test_cyclotorsion(capsys):
    result = run_json(capsys, "cyclotorsion", "--model", "push-pull", "--cycles", "2", "--inverse-cycles", "2",
                      "--amplitude-deg", "10")
    torsion = result["torsion_deg_after_cycle"]
    assert len(torsion) == 4 and abs(torsion[-1]) < 1e-6 and abs(torsion[1]) > abs(torsion[0]) > 0.1


def test_bench_reports_both_numbers(capsys):
    result = run_json(capsys, "bench", "--steps", "200", "--batch-size", "50", "--batch-steps", "5", "--repeats", "2")
    # The report's figures are its runs' best, consistently converted (a benchmark, not timed here).
    assert result["real_time_factor"] == max(result["real_time_factor_runs"])
    assert result["batch_eye_steps_per_s"] == max(result["batch_eye_steps_per_s_runs"])
    assert result["single_eye_step_us"] == pytest.approx(1e3 / result["real_time_factor"])


def test_bad_arguments_exit_nonzero():
    with pytest.raises(SystemExit) as error:
        main(["step", "--axis", "diagonal", "--motor-step-deg", "5"])
    assert error.value.code == 2


def test_console_script_prints_exactly_one_json_object():
    script = Path(sys.executable).parent / "eye-sim"
    completed = subprocess.run([str(script), "--json", "equilibrium", "--gaze", "0", "0"], capture_output=True,
                               text=True, timeout=120, check=True)
    assert json.loads(completed.stdout)["feasible"] is True


def test_workspace_and_nori_sweep(capsys):
    workspace = run_json(capsys, "workspace", "--horizontal", "-20", "20", "20", "--vertical", "0", "0", "1")
    assert workspace["feasible_fraction"] == 1.0 and len(workspace["feasible"]) == 3
    sweep = run_json(capsys, "nori-sweep", "--cycles", "4")
    assert len(sweep["levels_off_fraction_per_amplitude"]) == 4
    assert all(0.0 <= f <= 1.0 for f in sweep["levels_off_fraction_per_amplitude"])


def test_perturb_writes_a_robot_that_holds_primary_position(capsys, tmp_path):
    from eye_description.calibration import read_calibration

    out = tmp_path / "robot.yaml"
    result = run_json(capsys, "perturb", "--seed", "3", "--zero-deg", "2", "--out", str(out))
    assert result["magnitudes"]["spindle_zero_offset_rad"] == pytest.approx(0.0349066, rel=1e-5)
    assert result["magnitudes"]["geometry_m"] == pytest.approx(1e-3)       # the default, 1 mm
    assert result["primary_min_tension_n"] >= 0.5 and result["draws"] >= 1
    robot = read_calibration(out)
    assert robot.value("muscles.spindle_zero_offset").tolist() == pytest.approx(
        [x * 3.141592653589793 / 180 for x in result["spindle_zero_offset_deg"]])


def test_equilibrium_and_half_angle_with_pulleys(capsys):
    # 40 deg adduction: beyond this eye's range without pulleys, inside it with head-fixed ones.
    assert run_json(capsys, "equilibrium", "--gaze", "40", "0")["feasible"] is False
    assert run_json(capsys, "equilibrium", "--gaze", "40", "0", "--pulleys", "fixed")["feasible"] is True
    fixed = run_json(capsys, "half-angle", "--pulleys", "fixed", "--angles", "20")
    assert fixed["pulleys"] == "fixed" and set(fixed["fraction_of_eye_rotation"]) == {"MR", "LR", "SR", "IR"}
    # A head-fixed pulley takes no torque from the eye: the whole torque is the wrap's.
    for muscle, turns in fixed["fraction_of_eye_rotation"].items():
        assert turns == pytest.approx(fixed["fraction_of_eye_rotation_wrap_only"][muscle], abs=1e-9)
    assert main(["equilibrium", "--gaze", "0", "0", "--pulleys", "fixed", "--pulley-muscles", "SO", "--json"]) == 2


def test_head_step_and_imu_drift(capsys):
    """The keys of issue 13's two plant CLIs (their physics is tested in test_eye_plant_sim_head/imu)."""
    head = run_json(capsys, "head-step", "--ideal-motors", "--duration-s", "1.5", "--angle-deg", "10")
    assert {"overshoot_pct", "settling_time_ms", "eye_settling_time_ms", "eye_lag_ms"} <= head.keys()
    assert head["overshoot_pct"] > 10 and head["settling_time_ms"] > head["eye_settling_time_ms"] > 0
    assert head["eye_step_head_motion"]["thesis_deg"] == 0.0007
    drift = run_json(capsys, "imu-drift", "--duration-s", "2", "--units", "2", "--calibration-s", "1")
    assert drift["drift_deg_per_min"] > drift["calibrated_drift_deg_per_min"] > 0
    assert drift["imu"] == "BMI088"
