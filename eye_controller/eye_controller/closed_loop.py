"""Closing the loop on a robot that is not its model: corrective saccades and saccade adaptation (no rclpy).

The planner's model maps commands to orientations; the robot does so differently, so a saccade
planned to the target ``T`` lands at ``L ≠ T``. Both mechanisms here work through the **aim**:
the orientation ``A`` the planner plans to with its own model, whose exact equilibrium commands
(:meth:`eye_controller.plant_models.PlantModels.equilibrium`) end the saccade. Correcting the aim
is correcting the equilibrium commands, and every command the planner emits is then its model's
exact no-slack equilibrium (or the trajectory to it, with the plan's tension constraints): the
model tension never falls below the minimum plus the planner's margins.

**The local error model.** Near an aim the robot's map is ``f(A) ≈ A E`` with ``E`` the miss seen
in the body frame. Aimed at ``A`` and landed at ``L``, ``E = A⁻¹ L``, and the aim that lands on
``T`` is ``T E⁻¹ = T L⁻¹ A`` (:func:`corrected_aim`): the aim is moved past the target by the miss,
as a corrective saccade moves the eye. For ``A = T`` that is the naive correction ``T L⁻¹ T``.

**The miss the model's uncertainty explains** (:class:`MissPrior`). The miss is not constant: a robot whose
statics differ from the model's by ``z`` standard deviations of its stated uncertainty rests, holding the
model's commands for aim ``A``, at ``A exp(M(A) z)``, with ``M(A)`` (3, P) the uncertainty screen's first-order
displacements (:meth:`eye_controller.robustness.UncertaintyScreen.displacements`, paper 001 eq. 8 linearised).
Its landing moves by ``J δ`` when the aim moves by ``δ`` with ``J = I + ∂(M z)/∂A ≠ I`` (measured by finite
differences on ``eye-sim perturb --seed 1``: singular values up to 1.8, the horizontal axis the most
sensitive). From a trial's landings the most probable ``z`` (prior ``N(0, I)``, each landing's scatter
:data:`LANDING_NOISE_RAD`) explains the miss at every aim, and the aim that lands on ``T`` is the fixed
point ``A exp(M(A) z) = T`` (:meth:`MissPrior.aim`, by Broyden's method in the model; its first step is
``T L⁻¹ A``). With adaptation on, the landings of every ended trial sharpen the posterior of ``z``
(:meth:`MissPrior.learn`), so a corrective saccade is aimed with all that the robot has shown so far and
its own trial's landing.

**Corrective saccades** (:func:`needs_correction`). After a saccade settles, if the measured
orientation is more than ``threshold_rad`` (default 0.3°) from the target (and less than
:data:`PLAUSIBLE_MISS_RAD`: a larger miss is a fault, not the model's error), one corrective saccade
is planned from where the model believes the eye is (the aim it just reached: the held commands
are that aim's equilibrium) to the corrected aim, as humans make a corrective saccade after an
undershoot. Where the model cannot hold the corrected aim without slack, the corrective saccade goes
part of the way (:func:`pulled_back`: the longest part of the aim step that the model holds).

**Adaptation** (:class:`AimAdaptation`). Two parts, both learnt from every ended trial. The miss prior's
posterior (above) is a model of the whole robot: a primary saccade aims at the aim it says lands on the target
(:meth:`MissPrior.predicted_aim`), so a target in a region no trial has visited yet still gains from what the
landings elsewhere showed. What one ``z`` for the whole workspace cannot explain (the first-order model's error) a
smooth, bounded correction over the workspace learns: a normalised Gaussian radial-basis-function network over the
target's gaze direction (Fick angles; centres every ``spacing_deg``, width ``width_deg``) whose output is the
rotation vector ``c`` of the orientation ``T exp(c^)`` the primary aims to land on through the posterior. After
each trial it moves toward ``c* = −r``, ``r`` the part of the last landing's miss the updated posterior leaves
unexplained (:meth:`MissPrior.unexplained`), by the normalised least-mean-squares (delta) rule with gain ``rate``;
each weight is clipped to ``max_correction_rad``, so the correction is bounded everywhere. This is the error-driven
gain adaptation that the McLaughlin double-step paradigm reveals in humans (the saccade adapts to a consistent
post-saccadic error over tens of trials), here over the whole workspace instead of one gain. An aim outside the
model's workspace is pulled back toward the target (:meth:`AimAdaptation.feasible_aim`), so the planner never has
to hold a command its model cannot hold without slack. The landings also teach the uncertainty screen
(:meth:`eye_controller.plant_models.PlantModels.learnt_deviations`): an aim the prior's tolerances refuse passes
where the learnt robot holds it within the same ``z`` standard deviations of its posterior.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from eye_controller.robustness import UncertaintyScreen
from eye_description.frames import as_gaze_angles

#: Default threshold of the corrective saccade, rad (issue 11: about 0.3°).
CORRECTION_THRESHOLD_RAD = math.radians(0.3)
#: A miss beyond this is no error of the model but a fault (a slack cable, an eye that escaped): nothing is
#: corrected or learnt from it, rad. The largest miss of the nominal model on a robot perturbed by the
#: tolerances that settled where it should was 5° (issue 11's table: 4.8° p95).
PLAUSIBLE_MISS_RAD = math.radians(8.0)


def corrected_aim(target: Rotation, aim: Rotation, landed: Rotation) -> Rotation:
    """The aim that lands on ``target`` if aiming at ``aim`` landed at ``landed`` and the miss is constant near the
    aim (module doc): ``T L⁻¹ A``."""
    return target * landed.inv() * aim


def pulled_back(origin: Rotation, aim: Rotation, feasible, bisections: int = 4) -> tuple[Rotation, float]:
    """``aim``, or the longest part of the step from ``origin`` toward it that is ``feasible``, found by bisection to
    ``2^-bisections`` of the step; returns the aim and the fraction of the step kept (0: ``origin`` itself)."""
    step = (origin.inv() * aim).as_rotvec()
    if feasible(aim):
        return aim, 1.0
    held, refused = 0.0, 1.0
    for _ in range(bisections):
        fraction = 0.5 * (held + refused)
        if feasible(origin * Rotation.from_rotvec(fraction * step)):
            held = fraction
        else:
            refused = fraction
    return origin * Rotation.from_rotvec(held * step), held


def corrective_aim(target: Rotation, aim: Rotation, landed: Rotation, prior: "MissPrior",
                   feasible) -> tuple[Rotation, float]:
    """The corrective saccade's aim after aiming at ``aim`` landed at ``landed`` (module doc): the aim the landing
    explains (:meth:`MissPrior.aim`), pulled back toward ``aim`` until ``feasible``; and the fraction of the step
    kept (0: no corrective saccade the model can hold)."""
    return pulled_back(aim, prior.aim(target, [(aim, landed)]), feasible)


def miss_rad(target: Rotation, landed: Rotation) -> float:
    """The rotation angle between the target and where the eye landed, rad."""
    return float((target.inv() * landed).magnitude())


def plausible(target: Rotation, landed: Rotation) -> bool:
    """Whether a miss is small enough to be the model's error rather than a fault (:data:`PLAUSIBLE_MISS_RAD`)."""
    return miss_rad(target, landed) <= PLAUSIBLE_MISS_RAD


def needs_correction(target: Rotation, landed: Rotation, threshold_rad: float = CORRECTION_THRESHOLD_RAD) -> bool:
    """A plausible miss beyond the threshold."""
    return threshold_rad < miss_rad(target, landed) <= PLAUSIBLE_MISS_RAD


@dataclass(frozen=True)
class AdaptationConfig:
    """The aim-correction network (module doc): centres and width in deg, gain, bound in rad."""

    horizontal_deg: tuple[float, float] = (-70.0, 30.0)
    vertical_deg: tuple[float, float] = (-45.0, 70.0)
    spacing_deg: float = 10.0
    width_deg: float = 12.0
    rate: float = 0.5
    max_correction_rad: float = math.radians(6.0)

    def __post_init__(self):
        if not (0.0 < self.rate <= 1.0 and self.spacing_deg > 0 and self.width_deg > 0
                and self.max_correction_rad > 0):
            raise ValueError(f"adaptation settings out of range: {self}")


def gaze_centres_rad(config: AdaptationConfig) -> np.ndarray:
    """The network's centres (K, 2): Fick gaze angles (horizontal, vertical) every ``spacing_deg``, rad."""
    h = np.arange(config.horizontal_deg[0], config.horizontal_deg[1] + 1e-9, config.spacing_deg)
    v = np.arange(config.vertical_deg[0], config.vertical_deg[1] + 1e-9, config.spacing_deg)
    return np.radians(np.array([(a, b) for a in h for b in v]))


def gaze_activation(centres_rad: np.ndarray, width_deg: float, target: Rotation) -> np.ndarray:
    """Normalised Gaussian activations (K,) of the target's gaze direction."""
    gaze = np.asarray(as_gaze_angles(target))[:2]
    distance2 = np.sum((centres_rad - gaze) ** 2, axis=1)
    activation = np.exp(-0.5 * distance2 / math.radians(width_deg) ** 2)
    return activation / activation.sum()


class AimAdaptation:
    """A bounded, smooth aim correction over gaze direction, updated after each trial (module doc)."""

    def __init__(self, config: AdaptationConfig = AdaptationConfig()):
        self.config = config
        self.centres_rad = gaze_centres_rad(config)
        self.weights = np.zeros((len(self.centres_rad), 3))
        self.updates = 0

    def _activation(self, target: Rotation) -> np.ndarray:
        return gaze_activation(self.centres_rad, self.config.width_deg, target)

    def correction(self, target: Rotation) -> np.ndarray:
        """The aim's rotation vector ``c`` (rad, body frame) for ``target``."""
        return self._activation(target) @ self.weights

    def aim(self, target: Rotation) -> Rotation:
        return target * Rotation.from_rotvec(self.correction(target))

    def feasible_aim(self, target: Rotation, feasible, prior: "MissPrior | None" = None,
                     bisections: int = 4) -> tuple[Rotation, float]:
        """The adapted aim (module doc): the aim that the ``prior``'s learnt posterior says lands on the network's
        ``T exp(c(T)^)`` (:meth:`MissPrior.predicted_aim`; without a prior, that orientation itself), pulled back
        toward the target until ``feasible(aim)`` (:func:`pulled_back`); returns the aim and the fraction of the
        correction kept (0: the target itself)."""
        aim = self.aim(target) if prior is None else prior.predicted_aim(self.aim(target))
        return pulled_back(target, aim, feasible, bisections)

    def update(self, target: Rotation, wanted_aim: Rotation) -> None:
        """Move the correction at ``target`` toward ``log(T⁻¹ A*)`` (normalised LMS), weights clipped."""
        activation = self._activation(target)
        wanted = (target.inv() * wanted_aim).as_rotvec()
        error = wanted - activation @ self.weights
        self.weights += self.config.rate * np.outer(activation, error) / float(activation @ activation)
        norms = np.linalg.norm(self.weights, axis=1, keepdims=True)
        self.weights *= np.minimum(1.0, self.config.max_correction_rad / np.maximum(norms, 1e-300))
        self.updates += 1

    def learn(self, target: Rotation, landings, prior: "MissPrior") -> None:
        """An ended trial to ``target`` with ``landings`` [(aim, landed)] (module doc): they join the ``prior``'s
        posterior (:meth:`MissPrior.learn`), and the network moves toward the shift of the target that cancels
        what the posterior leaves unexplained at the last landing (:meth:`MissPrior.unexplained`, ``r``):
        ``T exp(−r^)``, whose aim through the posterior then lands on ``T``."""
        prior.learn(landings)
        self.update(target, target * Rotation.from_rotvec(-prior.unexplained(*landings[-1])))

    def summary(self) -> dict:
        norms = np.linalg.norm(self.weights, axis=1)
        return {"method": "normalised Gaussian RBF network over gaze, normalised LMS updates",
                "updates": self.updates, "centres": len(self.centres_rad),
                "max_correction_deg": float(np.degrees(norms.max())) if len(norms) else 0.0,
                "bound_deg": math.degrees(self.config.max_correction_rad)}


#: The scatter of one landing about the statics' rest, rad: the rest the motors reach after a saccade and the rest
#: they reach from the held command alone differ by 0.09–0.14° (their friction; measured on ``eye-sim perturb
#: --seed 1``). It sets how closely :meth:`MissPrior.explain` fits the trial's own landings.
LANDING_NOISE_RAD = math.radians(0.1)
#: How closely the first-order model explains a landing of an earlier trial, rad (:meth:`MissPrior.learn`): one
#: ``z`` for the whole workspace leaves the linearisation's error at each aim. Tuned value: chosen over 0.3° and 1°
#: on the forward statics of robots ``eye-sim perturb --seed 11, 12, 13``, not on the robots the README reports.
LEARNT_LANDING_NOISE_RAD = math.radians(0.3)
#: The farthest :meth:`MissPrior.aim` moves an aim, per radian of the miss it starts from: the landing moves by
#: ``J δ`` when the aim moves by ``δ``, and ``J``'s smallest singular value was 0.63 (a secant of the landing map
#: learnt on ``eye-sim perturb --seed 1…5``, README), so cancelling a miss ``m`` needs at most ``m / 0.63 ≈ 1.6 m``;
#: 2 leaves room. A root farther away is the first-order model's artefact (measured: a 0.46° miss whose fixed point
#: lay 4.4° away, on ``--seed 2``'s forward statics).
STEP_PER_MISS = 2.0


class MissPrior:
    """The miss as the model's stated uncertainty explains it, fitted to the landings (module doc).

    ``displacements(aim)``: ``M(A)ᵀ`` (P, 3), rad per standard deviation, at the model's equilibrium for ``aim``, or
    None where the model has none (:meth:`from_models`). ``z`` starts from its prior ``N(0, I)``; the landings of
    ended trials (:meth:`learn`) sharpen it, in information form (the Gaussian posterior of a linear model).
    """

    def __init__(self, displacements, noise_rad: float = LANDING_NOISE_RAD,
                 learnt_noise_rad: float = LEARNT_LANDING_NOISE_RAD, iterations: int = 6,
                 tolerance_rad: float = math.radians(0.005), on_learnt=None):
        if not (noise_rad > 0 and learnt_noise_rad > 0 and iterations >= 1 and tolerance_rad > 0):
            raise ValueError(f"miss prior settings out of range: noise {noise_rad}, learnt noise {learnt_noise_rad}, "
                             f"iterations {iterations}, tolerance {tolerance_rad}")
        self.displacements, self.noise_rad, self.learnt_noise_rad = displacements, noise_rad, learnt_noise_rad
        self.iterations, self.tolerance_rad = iterations, tolerance_rad
        #: The posterior's information matrix (P, P) and information vector (P,), None until the first landing.
        self.information: np.ndarray | None = None
        self.evidence: np.ndarray | None = None
        self.learnt = 0
        #: Called with the posterior's mean and covariance after each :meth:`learn` (None: nobody).
        self.on_learnt = on_learnt

    @classmethod
    def from_models(cls, models, **settings) -> "MissPrior":
        """On a :class:`~eye_controller.plant_models.PlantModels`: its equilibria, and its uncertainty screen (one
        for its description where it screens nothing)."""
        screen = models.screen if models.screen is not None else UncertaintyScreen(models.description)

        def displacements(aim: Rotation):
            equilibrium = models.equilibrium(aim)
            if not equilibrium.feasible:
                return None
            return screen.displacements(equilibrium.rotation.as_matrix(), equilibrium.spindle_rad,
                                        equilibrium.tensions_n)
        return cls(displacements, on_learnt=models.learnt_deviations, **settings)

    def _stacked(self, landings) -> tuple[np.ndarray, np.ndarray]:
        """``M`` (3N, P) and the misses ``m = log(A⁻¹ L)`` (3N,) of ``landings`` [(aim, landed)]."""
        stacked = np.concatenate([self.displacements(aim).T for aim, _ in landings])
        misses = np.concatenate([(aim.inv() * landed).as_rotvec() for aim, landed in landings])
        if self.information is None:
            self.information, self.evidence = np.eye(stacked.shape[1]), np.zeros(stacked.shape[1])
        return stacked, misses

    def explain(self, landings) -> np.ndarray:
        """The most probable deviations ``z`` (P,), in standard deviations, given ``landings`` [(aim, landed)] (each
        within ``noise_rad``) and the learnt ones; with none learnt, ``Mᵀ (M Mᵀ + σ² I)⁻¹ m``."""
        stacked, misses = self._stacked(landings)
        weight = self.noise_rad ** -2
        return np.linalg.solve(self.information + weight * stacked.T @ stacked,
                               self.evidence + weight * stacked.T @ misses)

    def learn(self, landings) -> None:
        """Add an ended trial's ``landings`` [(aim, landed)] to the posterior, each within ``learnt_noise_rad``."""
        stacked, misses = self._stacked(landings)
        weight = self.learnt_noise_rad ** -2
        self.information += weight * stacked.T @ stacked
        self.evidence += weight * stacked.T @ misses
        self.learnt += len(landings)
        if self.on_learnt is not None:
            self.on_learnt(self.deviations(), np.linalg.inv(self.information))

    def summary(self) -> dict:
        deviations = self.deviations() if self.information is not None else np.zeros(0)
        return {"method": "first-order miss over the model's stated uncertainty (uncertainty screen), Gaussian "
                          "posterior of its deviations from the landings",
                "landings_learnt": self.learnt, "deviations": len(deviations),
                "largest_deviation_sigma": float(np.max(np.abs(deviations))) if len(deviations) else 0.0}

    def deviations(self) -> np.ndarray | None:
        """The posterior mean of the deviations ``z`` (P,) from the learnt landings alone, None before the first."""
        return None if self.information is None else np.linalg.solve(self.information, self.evidence)

    def aim(self, target: Rotation, landings) -> Rotation:
        """The aim that lands on ``target`` as ``landings`` [(aim, landed)] explain the robot: the root of
        ``g(A) = log(T⁻¹ A exp(M(A) z))`` by Broyden's method from the last aim with ``J = I`` (its first step is
        ``T L⁻¹ A``), to ``tolerance_rad`` or ``iterations`` steps, or the first iterate where the model has no
        equilibrium; within :data:`STEP_PER_MISS` times the first miss ``|g|`` of the last aim (an iterate beyond is cut
        back to that distance)."""
        return self._fixed_point(target, self.explain(landings), landings[-1][0])

    def predicted_aim(self, target: Rotation) -> Rotation:
        """The aim that lands on ``target`` as the learnt landings alone explain the robot (the root of :meth:`aim`'s
        ``g`` with the posterior mean, from ``target``): a primary saccade's aim before it lands; ``target`` itself
        before the first landing is learnt."""
        deviations = self.deviations()
        return target if deviations is None else self._fixed_point(target, deviations, target)

    def unexplained(self, aim: Rotation, landed: Rotation) -> np.ndarray:
        """The part of a landing's miss that the learnt posterior does not explain: ``log((A exp(M(A) z))⁻¹ L)``,
        rad (body frame of the predicted rest); the whole miss ``log(A⁻¹ L)`` before the first landing is learnt."""
        deviations, moved = self.deviations(), self.displacements(aim)
        predicted = aim if deviations is None or moved is None else aim * Rotation.from_rotvec(deviations @ moved)
        return (predicted.inv() * landed).as_rotvec()

    def _fixed_point(self, target: Rotation, deviations: np.ndarray, aim: Rotation) -> Rotation:
        def residual(aim, moved):
            return (target.inv() * aim * Rotation.from_rotvec(deviations @ moved)).as_rotvec()

        moved = self.displacements(aim)
        if moved is None:
            return aim
        start, wrong, jacobian = aim, residual(aim, moved), np.eye(3)
        reach = STEP_PER_MISS * float(np.linalg.norm(wrong))
        for _ in range(self.iterations):
            step = -np.linalg.solve(jacobian, wrong)
            aim = aim * Rotation.from_rotvec(step)
            away = (start.inv() * aim).as_rotvec()
            if np.linalg.norm(away) > reach:                   # beyond what the miss can ask: cut to the reach
                return start * Rotation.from_rotvec(away * reach / np.linalg.norm(away))
            moved = self.displacements(aim)
            if moved is None:
                break
            following = residual(aim, moved)
            if np.linalg.norm(following) < self.tolerance_rad:
                break
            jacobian += np.outer(following - wrong - jacobian @ step, step) / float(step @ step)
            wrong = following
        return aim
