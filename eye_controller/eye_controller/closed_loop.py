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

**The robot's sensitivity** (:class:`LandingSensitivity`). The miss is not constant: where the robot is
softer or stiffer than the model, its landing moves by ``J δ`` when the aim moves by ``δ`` (body frame),
with ``J ≠ I`` (measured on perturbed robots: up to 1.45 along one axis for corrective steps of 1–2°). A
corrective saccade is a secant of that map (:func:`aim_and_landing_steps`); Broyden's rank-one updates of
``J`` over a coarse gaze basis learn it, and the corrected aim becomes ``A exp(J⁻¹ m)`` with ``m`` the
landing step wanted (:func:`corrected_aim`; ``J = I`` is ``T L⁻¹ A``).

**Corrective saccades** (:func:`needs_correction`). After a saccade settles, if the measured
orientation is more than ``threshold_rad`` (default 0.3°) from the target (and less than
:data:`PLAUSIBLE_MISS_RAD`: a larger miss is a fault, not the model's error), one corrective saccade
is planned from where the model believes the eye is (the aim it just reached: the held commands
are that aim's equilibrium) to the corrected aim, as humans make a corrective saccade after an
undershoot.

**Adaptation** (:class:`AimAdaptation`). A smooth, bounded correction of the aim over the
workspace, learnt from every trial: a normalised Gaussian radial-basis-function network over
the target's gaze direction (Fick angles; centres every ``spacing_deg``, width ``width_deg``)
whose output is the rotation vector ``c`` of the aim ``A = T exp(c^)``. After each trial it moves
toward the correction the trial measured, ``c* = log(T⁻¹ A*)`` with ``A*`` the corrected aim of
the trial's last saccade, by the normalised least-mean-squares (delta) rule with gain
``rate``; each weight is clipped to ``max_correction_rad``, so the correction is bounded
everywhere. This is the error-driven gain adaptation that the McLaughlin double-step paradigm
reveals in humans (the saccade adapts to a consistent post-saccadic error over tens of trials),
here over the whole workspace instead of one gain. An aim outside the model's workspace is
pulled back toward the target (:meth:`AimAdaptation.feasible_aim`), so the planner never has to
hold a command its model cannot hold without slack.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from eye_description.frames import as_gaze_angles

#: Default threshold of the corrective saccade, rad (issue 11: about 0.3°).
CORRECTION_THRESHOLD_RAD = math.radians(0.3)
#: A miss beyond this is no error of the model but a fault (a slack cable, an eye that escaped): nothing is
#: corrected or learnt from it, rad. The largest miss of the nominal model on a robot perturbed by the
#: tolerances that settled where it should was 5° (issue 11's table: 4.8° p95).
PLAUSIBLE_MISS_RAD = math.radians(8.0)


def corrected_aim(target: Rotation, aim: Rotation, landed: Rotation, jacobian: np.ndarray | None = None) -> Rotation:
    """The aim that lands on ``target`` if aiming at ``aim`` landed at ``landed`` (module doc).

    Without ``jacobian`` the miss is taken as constant near the aim: ``T L⁻¹ A``. With the robot's
    sensitivity ``jacobian`` (3, 3) of the landing step to the aim step (:func:`aim_and_landing_steps`),
    the aim step is ``J⁻¹ m`` with ``m = log(A⁻¹ T L⁻¹ A)`` the landing step wanted, so ``J = I`` is ``T L⁻¹ A``.
    """
    if jacobian is None:
        return target * landed.inv() * aim
    wanted = (aim.inv() * target * landed.inv() * aim).as_rotvec()
    return aim * Rotation.from_rotvec(np.linalg.solve(jacobian, wanted))


def aim_and_landing_steps(aim: Rotation, landed: Rotation, next_aim: Rotation, next_landed: Rotation):
    """The secant of the robot's landing map between two aims, rad (3,) each, in the first aim's body frame:
    the aim step ``log(A₁⁻¹ A₂)`` and the landing step ``log(A₁⁻¹ L₂ L₁⁻¹ A₁)``, equal where the miss is constant."""
    return ((aim.inv() * next_aim).as_rotvec(),
            (aim.inv() * next_landed * landed.inv() * aim).as_rotvec())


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

    def feasible_aim(self, target: Rotation, feasible, halvings: int = 4) -> tuple[Rotation, float]:
        """The corrected aim, pulled back toward the target (halving the correction) until ``feasible(aim)``;
        returns the aim and the fraction of the correction kept (0: the target itself)."""
        correction = self.correction(target)
        for step in range(halvings + 1):
            fraction = 0.5 ** step
            aim = target * Rotation.from_rotvec(fraction * correction)
            if feasible(aim):
                return aim, fraction
        return target, 0.0

    def update(self, target: Rotation, wanted_aim: Rotation) -> None:
        """Move the correction at ``target`` toward ``log(T⁻¹ A*)`` (normalised LMS), weights clipped."""
        activation = self._activation(target)
        wanted = (target.inv() * wanted_aim).as_rotvec()
        error = wanted - activation @ self.weights
        self.weights += self.config.rate * np.outer(activation, error) / float(activation @ activation)
        norms = np.linalg.norm(self.weights, axis=1, keepdims=True)
        self.weights *= np.minimum(1.0, self.config.max_correction_rad / np.maximum(norms, 1e-300))
        self.updates += 1

    def summary(self) -> dict:
        norms = np.linalg.norm(self.weights, axis=1)
        return {"method": "normalised Gaussian RBF network over gaze, normalised LMS updates",
                "updates": self.updates, "centres": len(self.centres_rad),
                "max_correction_deg": float(np.degrees(norms.max())) if len(norms) else 0.0,
                "bound_deg": math.degrees(self.config.max_correction_rad)}


#: The sensitivity's basis: coarser and wider than the aim correction's, since a secant comes only from a
#: corrective saccade of at least ``min_step_rad``. Tuned value: chosen (with ``min_step_rad``) over widths
#: 12°–global and minimum steps 0.25–0.5° on the secants of robot ``eye-sim perturb --seed 11``, not on the
#: robots the README reports.
SENSITIVITY_BASIS = AdaptationConfig(spacing_deg=20.0, width_deg=25.0)


class LandingSensitivity:
    """The robot's sensitivity of the landing to the aim, learnt from secants over the workspace (module doc).

    ``J(T) = Σ φₖ(T) Jₖ`` over the adaptation's gaze basis, each ``Jₖ`` starting at the model's ``I``. Each
    secant ``(δ, ε)`` (:func:`aim_and_landing_steps`, a primary landing and its corrective's) moves the nearby
    ``Jₖ`` by Broyden's rank-one update ``(ε − J δ) δᵀ / δᵀδ``, spread over the centres by the normalised
    least-mean-squares rule as the aim correction is; steps below ``min_step_rad`` (within the spindles'
    friction and the Goal Position register's resolution) are not learnt from, and the singular values of
    each ``Jₖ`` stay within ``bounds``.
    """

    def __init__(self, config: AdaptationConfig = SENSITIVITY_BASIS, bounds: tuple[float, float] = (0.5, 2.0),
                 min_step_rad: float = math.radians(0.5)):
        self.config, self.bounds, self.min_step_rad = config, bounds, min_step_rad
        self.centres_rad = gaze_centres_rad(config)
        self.jacobians = np.broadcast_to(np.eye(3), (len(self.centres_rad), 3, 3)).copy()
        self.updates = 0

    def jacobian(self, target: Rotation) -> np.ndarray:
        """``J(T)`` (3, 3)."""
        return np.einsum("k,kij->ij", gaze_activation(self.centres_rad, self.config.width_deg, target), self.jacobians)

    def update(self, target: Rotation, aim_step: np.ndarray, landing_step: np.ndarray) -> None:
        aim_step, landing_step = np.asarray(aim_step, dtype=float), np.asarray(landing_step, dtype=float)
        size2 = float(aim_step @ aim_step)
        if size2 < self.min_step_rad ** 2:
            return
        activation = gaze_activation(self.centres_rad, self.config.width_deg, target)
        residual = landing_step - self.jacobian(target) @ aim_step
        gain = self.config.rate * activation / float(activation @ activation)
        self.jacobians += gain[:, None, None] * np.outer(residual, aim_step)[None] / size2
        u, singular, vt = np.linalg.svd(self.jacobians)
        self.jacobians = u @ (np.clip(singular, *self.bounds)[..., None] * vt)
        self.updates += 1

    def summary(self) -> dict:
        singular = np.linalg.svd(self.jacobians, compute_uv=False)
        return {"method": "Broyden secant updates of the landing Jacobian over the gaze basis",
                "updates": self.updates, "singular_value_range": [float(singular.min()), float(singular.max())],
                "bounds": list(self.bounds)}
