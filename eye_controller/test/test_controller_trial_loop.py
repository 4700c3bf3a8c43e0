"""The planner node's closed loop, trial by trial, on a robot that is not its model (issue 11).

The nominal planner plans; the saccades run on the nonlinear plant of a seeded perturbed robot
(``eye-sim perturb --seed 1``, the issue's default magnitudes), one eye continuing from where the
last saccade left it, as the node's corrective saccade continues from the primary's landing.
"""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from eye_controller.closed_loop import PLAUSIBLE_MISS_RAD, MissPrior, miss_rad
from eye_controller.execution import SETTLE_S, NonlinearPlant, PlantBatch
from eye_controller.planner import SaccadePlanner
from eye_controller.plant_models import PlantModels
from eye_controller.targets import TorsionRule, direction_from_angles
from eye_controller.trial_loop import SETTLED_WINDOW_S, LoopSettings, TrialLoop, still
from eye_description.calibration import apply_calibration
from eye_description.description import load_description
from eye_plant_sim.robot import perturbed_robot

#: A target whose primary saccade misses by about 2° on robot 1 (measured: 2.3°).
TARGET_GAZE_DEG = (-10.0, 10.0)


@pytest.fixture(scope="module")
def setup():
    nominal = load_description(with_camera=False)
    robot, _ = perturbed_robot(1, description=nominal)
    planner = SaccadePlanner(PlantModels(nominal))
    rule = TorsionRule()
    target = rule.target(direction_from_angles(*np.radians(TARGET_GAZE_DEG)))
    return planner, NonlinearPlant(apply_calibration(nominal, robot)), NonlinearPlant(nominal), rule, target


def _loop(planner, settings=LoopSettings()):
    return TrialLoop(lambda aim: planner.plant.equilibrium(aim).feasible, MissPrior.from_models(planner.plant), settings)


def _run(planner, plant, batch, plan):
    """Run ``plan`` on the eye of ``batch`` through SETTLE_S: where it landed, whether it was still, the least tension."""
    times = np.arange(int(round((plan.duration_s + SETTLE_S) / plant.dt_s)) + 1) * plant.dt_s
    samples = batch.run(plan.command_at(times)[None])
    rotations = Rotation.from_matrix(samples["rotations"][0])
    window = int(round(SETTLED_WINDOW_S / plant.dt_s))
    return rotations[-1], still(rotations[-1 - window], rotations[-1]), float(samples["tensions"].min())


def _trial(planner, plant, loop, target, start):
    """One trial from rest at ``start``: the primary, its landing, the corrective saccade it calls for and its landing."""
    start_eq = planner.plant.equilibrium(start)
    batch = PlantBatch(plant, [start], [start_eq.command])
    aim = loop.primary_aim(target)
    plan = planner.plan(aim.aim, start, start_eq)
    assert plan.accepted, plan.detail
    landed, settled, low = _run(planner, plant, batch, plan)
    loop.planned(aim)
    landings = [loop.landed(landed, settled)]
    if landings[0].corrective is not None:
        corrective = planner.plan(landings[0].corrective.aim, aim.aim, planner.plant.equilibrium(aim.aim))
        assert corrective.accepted, corrective.detail
        landed, settled, second_low = _run(planner, plant, batch, corrective)
        loop.planned(landings[0].corrective)
        landings.append(loop.landed(landed, settled))
        low = min(low, second_low)
    return aim, landings, low


def test_a_miss_beyond_the_threshold_gets_one_corrective_saccade_that_lands_closer_and_is_learnt(setup):
    planner, robot, _, rule, target = setup
    loop = _loop(planner)
    minimum = float(np.min(planner.limits.tension_min_n))
    aim, (primary, corrective), low = _trial(planner, robot, loop, target, rule.primary_orientation)
    assert aim.correction_rad == 0.0                              # nothing learnt yet: aimed at the target
    assert primary.miss_rad > 3 * loop.settings.threshold_rad and primary.decision == "corrective"
    assert corrective.after == "corrective" and corrective.decision == "final"   # at most one per trial
    assert corrective.miss_rad < 0.2 * primary.miss_rad and corrective.primary_miss_rad == primary.miss_rad
    assert low > minimum                                          # no cable went slack on the way
    assert corrective.adaptation_updated and loop.adaptation.updates == 1
    assert loop.counts["corrective_saccades"] == 1
    assert primary.corrective.kept_fraction == 1.0                # the model holds the whole corrective step

    # The next trial to the same target aims where the first landing taught, and its primary lands closer.
    aim, (primary_2, *_), _ = _trial(planner, robot, loop, target, rule.primary_orientation)
    assert aim.correction_rad > 0.2 * primary.miss_rad
    assert primary_2.miss_rad < 0.7 * primary.miss_rad


def test_correction_and_adaptation_switched_off_leave_the_miss(setup):
    planner, robot, _, rule, target = setup
    loop = _loop(planner, LoopSettings(correct=False, adapt=False))
    _, landings, _ = _trial(planner, robot, loop, target, rule.primary_orientation)
    assert len(landings) == 1 and landings[0].decision == "correction_off" and landings[0].corrective is None
    assert landings[0].miss_rad > loop.settings.threshold_rad
    assert not landings[0].adaptation_updated and loop.adaptation.updates == 0
    loop.configure(adapt=True)
    assert loop.primary_aim(target).correction_rad == 0.0         # nothing was learnt while off


def test_on_its_own_model_the_eye_lands_within_the_threshold(setup):
    planner, _, nominal, rule, target = setup
    loop = _loop(planner)
    _, landings, _ = _trial(planner, nominal, loop, target, rule.primary_orientation)
    assert len(landings) == 1 and landings[0].decision == "within_threshold"
    assert landings[0].adaptation_updated                         # a small miss still teaches


def test_faults_and_moving_eyes_are_neither_corrected_nor_learnt_from(setup):
    planner, _, _, _, target = setup
    loop = _loop(planner)
    small = target * Rotation.from_rotvec([0.0, 0.02, 0.0])
    cases = ((target * Rotation.from_rotvec([0.0, 1.5 * PLAUSIBLE_MISS_RAD, 0.0]), True, True, "fault"),
             (small, False, True, "unsettled"), (small, True, False, "not_held"))
    for landed, settled, held, decision in cases:
        loop.planned(loop.primary_aim(target))
        landing = loop.landed(landed, settled, held)
        assert landing.decision == decision and landing.corrective is None and not landing.adaptation_updated
    assert loop.adaptation.updates == 0 and loop.counts["faults"] == loop.counts["unsettled"] == 1
    assert loop.counts["not_held"] == 1
    with pytest.raises(RuntimeError):
        loop.landed(target, True)                                 # no saccade awaits a landing
    with pytest.raises(ValueError):
        loop.configure(threshold_rad=-math.radians(0.1))


def test_a_corrective_aim_the_model_cannot_hold_goes_part_of_the_way(setup):
    planner, _, _, _, target = setup
    primary = planner.plant.equilibrium(target)
    assert primary.feasible
    near = lambda aim: miss_rad(target, aim) < math.radians(0.8) and planner.plant.equilibrium(aim).feasible
    loop = TrialLoop(near, MissPrior.from_models(planner.plant), LoopSettings(adapt=False))
    loop.planned(loop.primary_aim(target))
    landing = loop.landed(target * Rotation.from_rotvec(np.radians([0.0, 1.0, 0.0])), True)
    assert landing.decision == "corrective" and 0.0 < landing.corrective.kept_fraction < 1.0
    assert miss_rad(target, landing.corrective.aim) < math.radians(0.8)
    loop.planned(landing.corrective)
    assert loop.counts["partial_correctives"] == 1
    assert loop.landed(target, True).decision == "final"
    loop.feasible = lambda aim: False                            # no fraction of the step is held: refused
    loop.planned(loop.primary_aim(target))
    assert loop.landed(target * Rotation.from_rotvec(np.radians([0.0, 1.0, 0.0])), True).decision == "outside_workspace"
    assert loop.counts["corrective_refusals"] == 1


def test_a_new_model_between_trials_forgets_what_was_learnt_against_the_old_one_and_goes_on_counting(setup):
    """A new calibration (the node's calibration_file set at run time): the learnt aim and the miss prior's landings
    were against the old model, so they go; the trials and counts go on; not while a saccade awaits its landing."""
    planner, robot, _, rule, target = setup
    loop = _loop(planner, LoopSettings(correct=False))
    _trial(planner, robot, loop, target, rule.primary_orientation)
    assert loop.adaptation.updates == 1 and loop.primary_aim(target).correction_rad > 0.0   # a 2° miss taught it
    loop.planned(loop.primary_aim(target))
    with pytest.raises(RuntimeError, match="between trials"):
        loop.new_model(MissPrior.from_models(planner.plant))
    loop.landed(target, settled=True)
    trials, landings = loop.trials, loop.counts["landings"]
    loop.new_model(MissPrior.from_models(planner.plant))
    aim = loop.primary_aim(target)
    assert aim.correction_rad == 0.0 and loop.adaptation.updates == 0
    assert aim.trial == trials + 1 and loop.counts["landings"] == landings
