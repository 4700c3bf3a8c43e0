"""Corrective aims, saccade adaptation and the margins where the model is uncertain: the mechanics."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from eye_controller.closed_loop import (PLAUSIBLE_MISS_RAD, AdaptationConfig, AimAdaptation, corrected_aim, miss_rad,
                                       needs_correction, plausible)
from eye_controller.plant_models import PlantModels
from eye_controller.robustness import STATICS_QUANTITIES, UncertaintyScreen
from eye_description.calibration import apply_calibration, nominal_calibration, one_sigma_perturbations
from eye_description.frames import MUSCLES
from eye_description.description import load_description
from eye_plant_sim.dynamics import EyeModel
from eye_plant_sim.statics import orientation_from_angles, rest_orientation


def _random_targets(rng, count, spread_deg=25.0):
    return [orientation_from_angles(*np.radians([rng.uniform(-spread_deg, spread_deg),
                                                  rng.uniform(-spread_deg, spread_deg), 0.0])) for _ in range(count)]


def test_the_corrected_aim_lands_on_the_target_when_the_miss_is_locally_constant():
    rng = np.random.default_rng(0)
    miss = Rotation.from_rotvec(np.radians([0.3, -1.5, 2.0]))           # the robot lands at A·E
    for target in _random_targets(rng, 5):
        aim = target * Rotation.from_rotvec(rng.normal(0.0, 0.01, 3))
        landed = aim * miss
        assert needs_correction(target, landed)
        assert math.degrees(miss_rad(target, corrected_aim(target, aim, landed) * miss)) < 1e-9


def test_a_miss_beyond_the_plausible_is_a_fault_neither_corrected_nor_learnt_from():
    target = orientation_from_angles(*np.radians([10.0, -5.0, 0.0]))
    small, fault = (target * Rotation.from_rotvec([0.0, angle, 0.0]) for angle in (math.radians(0.2),
                                                                                      1.5 * PLAUSIBLE_MISS_RAD))
    assert plausible(target, small) and not needs_correction(target, small)      # within the threshold
    assert not plausible(target, fault) and not needs_correction(target, fault)  # an escaped eye


def test_adaptation_learns_a_smooth_miss_and_halves_the_error_within_a_few_dozen_trials():
    """A robot whose miss varies smoothly over the workspace (2–3°): the primary error falls trial by trial."""
    rng = np.random.default_rng(1)

    def robot(aim):                                   # lands at A·E(A), E up to about 3°
        h, v, _ = np.degrees(aim.as_euler("ZYX"))
        return aim * Rotation.from_rotvec(np.radians([0.5, 1.5 + 0.03 * h, -2.0 + 0.02 * v]))

    adaptation = AimAdaptation()
    targets = _random_targets(rng, 100)
    unadapted = np.median([math.degrees(miss_rad(target, robot(target))) for target in targets])
    errors = []
    for target in targets:
        aim = adaptation.aim(target)
        landed = robot(aim)
        errors.append(math.degrees(miss_rad(target, landed)))
        adaptation.update(target, corrected_aim(target, aim, landed))
    assert unadapted > 2.0 and errors[0] == pytest.approx(math.degrees(miss_rad(targets[0], robot(targets[0]))))
    assert np.median(errors[20:40]) < 0.5 * unadapted
    assert np.median(errors[80:]) < 0.1 * unadapted
    assert adaptation.updates == 100


def test_the_correction_is_bounded_and_pulled_back_where_the_model_cannot_hold_it():
    config = AdaptationConfig(max_correction_rad=math.radians(2.0))
    adaptation = AimAdaptation(config)
    target = orientation_from_angles(0.0, 0.0)
    for _ in range(20):                                            # a 30° "miss" every time
        adaptation.update(target, target * Rotation.from_rotvec(np.radians([0.0, 30.0, 0.0])))
    assert math.degrees(np.linalg.norm(adaptation.correction(target))) <= 2.0 + 1e-9
    aim, kept = adaptation.feasible_aim(target, lambda a: (target.inv() * a).magnitude() < math.radians(0.6))
    assert 0.0 < kept < 1.0 and (target.inv() * aim).magnitude() < math.radians(0.6)
    _, none = adaptation.feasible_aim(target, lambda a: False)
    assert none == 0.0


@pytest.fixture(scope="module")
def description():
    return load_description(with_camera=False)


def test_the_uncertainty_screen_predicts_a_robot_one_sigma_away_to_first_order(description):
    """Linearised statics against the exact forward statics of a robot whose SR zero offset is 1 σ off."""
    plant = PlantModels(description)
    equilibrium = plant.equilibrium(orientation_from_angles(*np.radians([10.0, 5.0, 0.0])))
    prior = nominal_calibration(description)
    offsets = np.zeros(6)
    offsets[2] = prior.uncertainties["muscles.spindle_zero_offset"][2]
    robot = EyeModel.from_description(apply_calibration(description, prior.replaced(
        {"muscles.spindle_zero_offset": offsets})))
    rotation = equilibrium.rotation.as_matrix()
    rest, converged = rest_orientation(robot, equilibrium.spindle_rad[None], rotation[None])
    assert converged[0]
    exact = robot.tensions(rest[0], equilibrium.spindle_rad) - equilibrium.tensions_n
    screen = UncertaintyScreen(description)
    spread = screen.spread(rotation, equilibrium.spindle_rad, equilibrium.tensions_n)
    # The SR zero offset is one of the screen's perturbations: its tension change must be the exact one, and no
    # single perturbation can exceed the root sum of squares.
    assert np.all(np.abs(exact) <= spread.tension_sigma_n + 1e-9)
    assert np.max(np.abs(exact)) > 0.05                             # 1° of spindle moves the tensions


def test_a_calibrated_model_without_uncertainty_has_no_spread_and_an_uncertain_one_refuses_the_edges(description):
    exact = apply_calibration(description, nominal_calibration(description).replaced(
        uncertainties={name: np.zeros_like(value) for name, value in nominal_calibration(description).uncertainties.items()}))
    plant = PlantModels(exact)
    equilibrium = plant.equilibrium(orientation_from_angles(0.0, 0.0))
    spread = UncertaintyScreen(exact).spread(equilibrium.rotation.as_matrix(), equilibrium.spindle_rad,
                                             equilibrium.tensions_n)
    assert np.all(spread.tension_sigma_n == 0.0) and spread.stiffness_sigma_n_m_per_rad == 0.0
    # With the nominal tolerances, z = 2.5: primary position passes, 20° of adduction does not (the LR's edge).
    cautious = PlantModels(description, uncertainty_z=2.5)
    assert cautious.equilibrium(orientation_from_angles(0.0, 0.0)).feasible
    edge = cautious.equilibrium(orientation_from_angles(np.radians(20.0), np.radians(-20.0)))
    assert not edge.feasible and edge.reason.startswith("uncertain")
    assert PlantModels(description).equilibrium(orientation_from_angles(np.radians(20.0), np.radians(-20.0))).feasible


def test_where_the_miss_varies_with_the_aim_the_prior_lands_where_the_constant_miss_model_does_not():
    """A robot whose miss is ``M(A) z`` with ``M`` varying over the aim (``J = I + ∂(M z)/∂A ≠ I``, up to 1.5 along
    one axis): from one landing, the aim the prior solves for lands on the target, ``T L⁻¹ A`` does not."""
    from eye_controller.closed_loop import MissPrior

    truth = np.array([0.8, -1.2, 0.6])                              # standard deviations

    def displacements(aim):                                         # (P, 3), rad per standard deviation
        h, v, _ = aim.as_euler("ZYX")
        return np.radians([[1.0 + 25.0 * h, 0.1, 0.0], [0.0, 1.0 + 12.0 * v, 0.2], [0.3, 0.0, 1.0 + 30.0 * h]]).T

    def robot(aim):
        return aim * Rotation.from_rotvec(truth @ displacements(aim))

    prior = MissPrior(displacements, noise_rad=1e-9)                 # noiseless landings: z exactly
    rng = np.random.default_rng(2)
    for target in _random_targets(rng, 5, spread_deg=10.0):
        landed = robot(target)
        assert math.degrees(miss_rad(target, landed)) > 0.5
        plain = miss_rad(target, robot(corrected_aim(target, target, landed)))
        fitted = miss_rad(target, robot(prior.aim(target, [(target, landed)])))
        assert math.degrees(plain) > 0.1 and math.degrees(fitted) < 0.02
        # Two landings (a trial's primary and corrective) explain it as well.
        assert math.degrees(miss_rad(target, robot(prior.aim(target, [(target, landed), (landed, robot(landed))])))) < 0.02


def test_on_a_perturbed_robot_the_prior_explains_the_miss_better_than_a_constant_one(description):
    """The exact forward statics of the robot ``eye-sim perturb --seed 12`` (the issue's default magnitudes) holding
    the model's spindles, trial after trial: the aim that a landing and the trials before explain through the
    uncertainty screen lands closer than ``T L⁻¹ A``."""
    from eye_controller.closed_loop import MissPrior
    from eye_plant_sim.robot import perturbed_robot

    models = PlantModels(description)
    prior = MissPrior.from_models(models)
    robot = EyeModel.from_description(apply_calibration(description, perturbed_robot(12, description=description)[0]))

    def landing(aim):                                   # None where the robot has no taut, stable rest there
        equilibrium = models.equilibrium(aim)
        if not equilibrium.feasible:
            return None
        rest, converged = rest_orientation(robot, equilibrium.spindle_rad[None], equilibrium.rotation.as_matrix()[None])
        return Rotation.from_matrix(rest[0]) if converged[0] else None

    rng = np.random.default_rng(4)
    primary, plain, fitted = [], [], []
    for target in _random_targets(rng, 12, spread_deg=20.0):
        landed = landing(target)
        if landed is None:
            continue
        aim = prior.aim(target, [(target, landed)])
        corrected = landing(aim)
        primary.append(math.degrees(miss_rad(target, landed)))
        plain.append(math.degrees(miss_rad(target, landing(corrected_aim(target, target, landed)))))
        fitted.append(math.degrees(miss_rad(target, corrected)))
        prior.learn([(target, landed), (aim, corrected)])
    assert len(primary) >= 8 and np.median(primary) > 0.5 and prior.learnt == 2 * len(primary)
    # The constant miss leaves some beyond the acceptance's 0.3° (measured: 2 of 11, up to 1.8°), the prior none.
    assert max(plain) > 0.3 and max(fitted) < 0.3 and np.mean(fitted) < 0.5 * np.mean(plain)


def test_a_corrective_aim_the_model_cannot_hold_is_pulled_back_part_of_the_way():
    from eye_controller.closed_loop import MissPrior, corrective_aim

    aim = orientation_from_angles(*np.radians([10.0, 0.0, 0.0]))
    landed = aim * Rotation.from_rotvec(np.radians([0.0, 0.0, 2.0]))
    prior = MissPrior(lambda a: np.radians(np.eye(3)), noise_rad=1e-9)  # a constant miss, noiseless landings
    full, kept = corrective_aim(aim, aim, landed, prior, lambda a: True)
    assert kept == 1.0 and math.degrees(miss_rad(full, corrected_aim(aim, aim, landed))) < 1e-6
    near = lambda a: miss_rad(aim, a) < math.radians(1.2)                # holds only 1.2° around the primary aim
    partial, kept = corrective_aim(aim, aim, landed, prior, near)
    assert kept == 0.5625 and math.degrees(miss_rad(aim, partial)) == pytest.approx(1.125, abs=1e-6)   # to 1/16
    assert corrective_aim(aim, aim, landed, prior, lambda a: False)[1] == 0.0


def test_primaries_aimed_through_the_learnt_posterior_land_on_targets_the_network_has_not_seen():
    """The robot of the varying-miss test plus a constant miss that no ``z`` explains: trained on targets to the
    left only, the network alone does not reach targets to the right (its basis functions there are untrained); aimed
    through the prior's posterior it does, and repeated trials to one target cancel the part the posterior leaves
    (the network learns what it does not explain)."""
    from eye_controller.closed_loop import MissPrior

    truth, unexplained = np.array([0.8, -1.2, 0.6]), Rotation.from_rotvec(np.radians([0.0, 0.15, -0.1]))

    def displacements(aim):
        h, v, _ = aim.as_euler("ZYX")
        return np.radians([[1.0 + 25.0 * h, 0.1, 0.0], [0.0, 1.0 + 12.0 * v, 0.2], [0.3, 0.0, 1.0 + 30.0 * h]]).T

    def robot(aim):
        return aim * Rotation.from_rotvec(truth @ displacements(aim)) * unexplained

    rng = np.random.default_rng(5)
    left = [orientation_from_angles(*np.radians([rng.uniform(-20.0, -10.0), rng.uniform(-10.0, 10.0), 0.0]))
            for _ in range(15)]
    right = [orientation_from_angles(*np.radians([rng.uniform(10.0, 20.0), rng.uniform(-10.0, 10.0), 0.0]))
             for _ in range(5)]
    alone, through, prior = AimAdaptation(), AimAdaptation(), MissPrior(displacements)
    assert prior.predicted_aim(right[0]) is right[0]                     # nothing learnt: the target itself
    for target in left:
        aim = alone.aim(target)
        alone.update(target, corrected_aim(target, aim, robot(aim)))
        aim = through.feasible_aim(target, lambda a: True, prior)[0]
        through.learn(target, [(aim, robot(aim))], prior)
    assert prior.learnt == 15 and through.updates == 15

    def miss_deg(adaptation, target, with_prior):
        return math.degrees(miss_rad(target, robot(adaptation.feasible_aim(target, lambda a: True, with_prior)[0])))
    assert min(miss_deg(alone, target, None) for target in right) > 1.0
    assert max(miss_deg(through, target, prior) for target in right) < 0.3
    target = right[0]
    for _ in range(6):
        aim = through.feasible_aim(target, lambda a: True, prior)[0]
        through.learn(target, [(aim, robot(aim))], prior)
    assert miss_deg(through, target, prior) < 0.02


def test_a_screen_that_learnt_the_robot_passes_what_that_robot_holds_and_refuses_what_it_cannot(description):
    """The uncertainty screen against a learnt posterior of the deviations (``PlantModels.learnt_deviations``): at an
    equilibrium the prior's 2.5 σ refuses (the LR's edge), a posterior centred on a robot whose LR zero offset is
    2 σ off one way passes it, the other way refuses it; the exact forward statics of those two robots, holding the
    model's commands, agree: the first keeps the LR taut with room, the second leaves it lower."""
    models = PlantModels(description, uncertainty_z=2.5)
    edge = orientation_from_angles(np.radians(20.0), np.radians(-20.0))
    assert not models.equilibrium(edge).feasible
    held = PlantModels(description).equilibrium(edge)
    labels = [label for label, _ in one_sigma_perturbations(nominal_calibration(description))
              if label.split(".")[-1].split("[")[0] in STATICS_QUANTITIES]
    quantity, lr = labels.index("muscles.LR.spindle_zero_offset"), MUSCLES.index("LR")
    prior = nominal_calibration(description)
    verdicts, tensions = [], []
    for sign in (1.0, -1.0):
        mean = np.zeros(len(labels))
        mean[quantity] = 2.0 * sign                            # 2 σ off in that quantity, known to 0.1 σ
        models.learnt_deviations(mean, 0.01 * np.eye(len(labels)))
        verdicts.append(models.equilibrium(edge).feasible)
        offsets = np.zeros(6)
        offsets[lr] = 2.0 * sign * prior.uncertainties["muscles.spindle_zero_offset"][lr]
        robot = EyeModel.from_description(apply_calibration(description, prior.replaced(
            {"muscles.spindle_zero_offset": offsets})))
        rest, converged = rest_orientation(robot, held.spindle_rad[None], held.rotation.as_matrix()[None])
        assert converged[0]
        tensions.append(robot.tensions(rest[0], held.spindle_rad)[lr])
    assert sorted(verdicts) == [False, True]
    passed, refused = tensions[verdicts.index(True)], tensions[verdicts.index(False)]
    assert passed > held.tensions_n[lr] > refused
