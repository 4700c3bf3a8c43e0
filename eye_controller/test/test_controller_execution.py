"""The nonlinear plant runs many saccades at once exactly as it runs each alone, and keeps its state between segments."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from eye_controller.execution import NonlinearPlant, PlantBatch
from eye_controller.plant_models import PlantModels
from eye_controller.targets import TorsionRule, direction_from_angles
from eye_description.description import load_description


@pytest.fixture(scope="module")
def plant():
    return PlantModels(load_description(with_camera=False))


def _ramp(start_command, end_command, duration_s):
    def command(t):
        s = np.clip(np.asarray(t, dtype=float) / duration_s, 0.0, 1.0)[..., None]
        return (1.0 - s) * start_command + s * end_command
    return command


def _equilibrium(plant, h_deg, v_deg):
    rotation = TorsionRule().target(direction_from_angles(np.deg2rad(h_deg), np.deg2rad(v_deg)))
    equilibrium = plant.equilibrium(rotation)
    assert equilibrium.feasible
    return rotation, equilibrium


def test_a_batch_equals_the_runs_one_by_one(plant):
    simulator = NonlinearPlant(plant.description)
    moves = [((0, 0), (10, 5), 0.1), ((-10, 5), (5, -5), 0.15), ((5, 10), (5, 0), 0.08)]
    starts, commands, functions, durations = [], [], [], []
    for (h0, v0), (h1, v1), ramp_s in moves:
        start, start_eq = _equilibrium(plant, h0, v0)
        target, target_eq = _equilibrium(plant, h1, v1)
        starts.append(start)
        commands.append(start_eq.command)
        functions.append(_ramp(start_eq.command, target_eq.command, ramp_s))
        durations.append(ramp_s + 0.1)
    batch = simulator.run_batch(starts, commands, functions, durations, presettle_s=0.05)
    for index, run in enumerate(batch):
        alone = simulator.run(starts[index], commands[index], functions[index], durations[index], presettle_s=0.05)
        assert len(run.times_s) == len(alone.times_s) == int(round(durations[index] / 1e-3)) + 1
        assert np.max((run.orientations.inv() * alone.orientations).magnitude()) < 1e-10
        np.testing.assert_allclose(run.tensions_n, alone.tensions_n, atol=1e-9)
        np.testing.assert_array_equal(run.commands_rad, alone.commands_rad)
        # Goal Position holds whole pulses of 2π/4096 rad.
        pulses = run.commands_rad / plant.description.motor.rad_per_pulse
        np.testing.assert_allclose(pulses, np.round(pulses), atol=1e-9)


def test_a_batch_continues_from_where_its_last_segment_left_the_eye(plant):
    simulator = NonlinearPlant(plant.description)
    start, start_eq = _equilibrium(plant, 0, 0)
    _, target_eq = _equilibrium(plant, 8, 0)
    steps = 150
    ramp = _ramp(start_eq.command, target_eq.command, 0.05)(np.arange(2 * steps) * 1e-3)[None]
    whole = PlantBatch(simulator, [start], [start_eq.command], presettle_s=0.05).run(ramp)
    split = PlantBatch(simulator, [start], [start_eq.command], presettle_s=0.05)
    first, second = split.run(ramp[:, :steps]), split.run(ramp[:, steps:])
    rotations = np.concatenate([first["rotations"], second["rotations"]], axis=1)
    np.testing.assert_allclose(rotations, whole["rotations"], atol=1e-12)
    # The eye moved toward the target and its motors carry the cables' load (currents above zero).
    moved = Rotation.from_matrix(whole["rotations"][0, -1]) * Rotation.from_matrix(whole["rotations"][0, 0]).inv()
    assert np.degrees(moved.magnitude()) > 5.0
    assert np.all(whole["currents"][0, -1] > 0.0)


def test_settle_holds_the_last_goals_until_the_eye_is_at_rest(plant):
    """A step of the goals: after the 0.15 s run the eye still moves; settle holds until it is below the rest speed."""
    from eye_controller.execution import SETTLED_SPEED_RAD_S

    simulator = NonlinearPlant(plant.description)
    start, start_eq = _equilibrium(plant, 0, 0)
    target, target_eq = _equilibrium(plant, 6, 0)
    batch = PlantBatch(simulator, [start], [start_eq.command], presettle_s=0.05)
    samples = batch.run(np.broadcast_to(target_eq.command, (1, 150, 6)))
    assert np.linalg.norm(batch.omega[0]) > SETTLED_SPEED_RAD_S
    settled = batch.settle(samples, max_s=1.0)
    assert settled["rotations"].shape[1] > 150 and np.all(settled["commands"][0, 150:] == samples["commands"][0, -1])
    np.testing.assert_array_equal(settled["rotations"][:, :150], samples["rotations"])
    assert np.linalg.norm(batch.omega[0]) < SETTLED_SPEED_RAD_S
    # At rest the eye holds the target: the model's own equilibrium, to the Goal Position register's resolution.
    assert np.degrees((target.inv() * Rotation.from_matrix(settled["rotations"][0, -1])).magnitude()) < 0.05
    again = batch.settle(settled)                                   # already at rest: nothing is added
    assert again["rotations"].shape == settled["rotations"].shape
