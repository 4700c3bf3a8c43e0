"""The calibration fit: nonlinear least squares with the nominal values as priors, and how far to trust it.

Unknowns (:func:`fit_parameters`): per cable the spindle zero offset, the stiffness, the insertion
moved along the globe (two tangential coordinates), the head point (three) and the
current-to-tension constant; the camera's mount rotation; the panel's rotation and position; and,
from the transients, the damping and inertia scales. The pretension is held at its stated value
(:data:`eye_description.calibration.PRETENSION_HELD`). Each unknown is fitted in units of its
prior standard deviation, ``θ = θ_nominal + σ x``, so the prior is the residual ``x`` itself and
every column of the Jacobian is in the same units.

**Static fit** (:func:`fit_static`). For each settled posture the model's forward statics
(:func:`eye_plant_sim.statics.rest_orientation`, paper 001 eq. 8) puts the eye where the measured
spindle angles hold it; the residuals (:mod:`eye_calibration.sensors`) are the vision's orientation
(3) and camera position (3), whitened together over all postures with their covariance (the free
pose's, shared between nearby views; the encoders' pulses and the settled eye's rest through the
statics), and the six
tensions read from the currents, each over its standard deviation. ``scipy.optimize.least_squares``
(trust-region reflective) minimises them with the priors; the Jacobian is by forward differences. Each posture's statics
start from where the vision, corrected by the current camera mount and panel pose, puts the eye,
so that an iterate can never carry a posture into another basin of the statics.

**Frames.** A common rotation of every head point, with the panel turned back, changes nothing
any sensor sees, and likewise a common rotation of every insertion with the camera mount: the
frames are defined by the parts (:mod:`eye_description.calibration`). Six residual rows hold the
common rotations of the head-point and insertion corrections at zero (to :data:`GAUGE_SIGMA_RAD`).

**Variance components.** The sensors' stated standard deviations are estimates. After a first fit,
each block's reduced χ² (the vision's pose, the tensions) rescales its standard deviation and the fit
is repeated from there, so that no sensor is trusted more than its residuals allow (reported as
``variance_components``). Before that, a tension reading more than the friction band off the first
fit has its approach taken as unknown (its friction is not on its last motion's side; reported as
``readings_with_friction_against_approach``).

**Dynamic fit** (:func:`fit_dynamics`). With the static model fixed, the eye is simulated through
each transient from rest at the previous posture, driven by the measured spindle angles
(linearly interpolated, RKMK4 at 1 kHz, :func:`eye_plant_sim.dynamics.step`), and the damping and
inertia scales are fitted to the vision frames taken during the motion.

**Identifiability** (:func:`identifiability`). ``J`` is the data Jacobian at the solution, in prior
units. Its numerical rank and condition number are reported; the posterior covariance is
``s² (JᵀJ + I)⁻¹`` with ``s²`` the a-posteriori variance factor (the reduced χ² of the data
residuals when above 1, so the intervals widen when the sensors are worse than stated). A
parameter is **identified** when the data shrink its standard deviation below half the prior's;
directions in which the posterior keeps more than a quarter of the prior variance are
**inseparable** by the data: they are listed with the parameters they mix, and the fit leaves
them where the priors put them (the smallest change from the nominal values, in prior units,
that explains the data). 95 % intervals are ``±1.96 σ``. Held-out postures are predicted and
their residuals reported beside the nominal model's.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy.linalg import block_diag, solve_triangular
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from eye_description.calibration import (PRETENSION_HELD, Calibration, apply_calibration, calibrated_geometry,
                                         common_rotation, nominal_calibration)
from eye_description.description import EyeDescription
from eye_description.frames import MUSCLES
from eye_plant_sim import so3
from eye_plant_sim.dynamics import EyeModel, step
from eye_plant_sim.statics import rest_orientation

from .recording import SettledPosture, Transient
from .sensors import (ENCODER_SIGMA_RAD, SETTLED_ROTATION_SIGMA_RAD, VISION_POSE_MEAN, VISION_POSE_VARIANCE,
                      VISION_ROTATION_SIGMA_RAD, VisionModel, current_tension_sigma_n, friction_tension_n,
                      tension_from_current, vision_view_correlation)

#: Settled postures the full procedure's fit needs, besides the held-out ones (a shorter procedure may ask fewer).
MIN_FIT_POSTURES = 20
#: A parameter counts as identified when the data shrink its standard deviation below this fraction of the prior's.
IDENTIFIED_RATIO = 0.5
#: Posterior variance (as a fraction of the prior's) above which a direction counts as not separated by the data.
INSEPARABLE_VARIANCE = 0.25
#: z of a two-sided 95 % interval.
Z95 = 1.959963984540054
#: Forward-difference step of the Jacobian, in prior standard deviations.
JACOBIAN_STEP = 1e-4
#: Step of the vision residual's sensitivities to a spindle angle and to a turn of the eye, rad (the statics
#: converge to 1e-12 rad).
SENSITIVITY_STEP_RAD = 1e-5
#: How tightly the frames' convention holds the common rotations of the geometry corrections at zero, rad.
GAUGE_SIGMA_RAD = 1e-5
#: Residual rows of the frames' convention: the head points' and the insertions' common rotations.
FRAME_CONSTRAINTS = 6
#: Singular value of the data Jacobian (prior units: normalised residual per prior standard deviation) below
#: which a direction is not in the data. A move of one prior σ that changes the residuals by less than a
#: thousandth of a sensor σ is invisible; the forward differences' own noise (step 1e-4 σ, statics solved to
#: 1e-12 rad) is about 1e-5 there, and the smallest singular value a sensor sees is of order 1.
DATA_RANK_TOLERANCE = 1e-3


class CalibrationError(RuntimeError):
    """The calibration cannot be done from these data (too few postures, no convergence)."""


@dataclass(frozen=True)
class FitParameter:
    """One unknown: ``values[name][index] += σ x · direction`` (``direction`` 1 for scalars)."""

    label: str
    name: str
    index: tuple[int, ...]
    sigma: float
    direction: np.ndarray | float = 1.0


def _tangents(point: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors spanning the globe's tangent plane at ``point``: east (about z) and north."""
    radial = point / np.linalg.norm(point)
    east = np.cross([0.0, 0.0, 1.0], radial)
    east /= np.linalg.norm(east)
    return east, np.cross(radial, east)


def fit_parameters(prior: Calibration, description: EyeDescription, dynamic: bool) -> list[FitParameter]:
    """The unknowns of the static fit (``dynamic=False``) or of the dynamic fit (module doc)."""
    sigma = prior.uncertainties
    if dynamic:
        return [FitParameter(name, name, (), float(sigma[name])) for name in ("eyeball.damping_scale",
                                                                              "eyeball.inertia_scale")
                if sigma[name] > 0]
    parameters = []
    for m, muscle in enumerate(MUSCLES):
        for key in ("spindle_zero_offset", "stiffness", "current_to_tension"):
            parameters.append(FitParameter(f"muscles.{muscle}.{key}", f"muscles.{key}", (m,),
                                           float(sigma[f"muscles.{key}"][m])))
        for axis, direction in zip(("east", "north"), _tangents(description.muscles.insertion_eye_m[m])):
            parameters.append(FitParameter(f"muscles.{muscle}.insertion_correction.{axis}",
                                           "muscles.insertion_correction", (m,),
                                           float(np.mean(sigma["muscles.insertion_correction"][m])), direction))
        for k, axis in enumerate("xyz"):
            parameters.append(FitParameter(f"muscles.{muscle}.head_point_correction.{axis}",
                                           "muscles.head_point_correction", (m, k),
                                           float(sigma["muscles.head_point_correction"][m, k])))
    for name in ("camera.mount_rotation", "panel.rotation_correction", "panel.position_correction"):
        for k, axis in enumerate("xyz"):
            parameters.append(FitParameter(f"{name}.{axis}", name, (k,), float(sigma[name][k])))
    return [p for p in parameters if p.sigma > 0]


def calibration_from(x: np.ndarray, parameters: list[FitParameter], prior: Calibration) -> Calibration:
    """The overlay at normalised unknowns ``x`` (module doc)."""
    values = {name: np.array(value, dtype=float) for name, value in prior.values.items()}
    for parameter, xi in zip(parameters, x):
        values[parameter.name][parameter.index] += parameter.sigma * xi * parameter.direction
    return prior.replaced(values)


@dataclass
class _Posture:
    """The static fit's view of the settled postures (stacked arrays)."""

    spindle_rad: np.ndarray
    current_a: np.ndarray
    vision_rotations: np.ndarray
    camera_in_panel_m: np.ndarray
    approach: np.ndarray

    @classmethod
    def stack(cls, postures: list[SettledPosture]) -> "_Posture":
        return cls(np.array([p.spindle_rad for p in postures]), np.array([p.current_a for p in postures]),
                   np.array([p.vision_rotation for p in postures]), np.array([p.camera_in_panel_m for p in postures]),
                   np.array([p.approach for p in postures]))


class StaticResiduals:
    """Residuals of the settled postures for an overlay (module doc), with the statics warm-started."""

    def __init__(self, nominal: EyeDescription, postures: list[SettledPosture]):
        self.nominal = nominal
        self.data = _Posture.stack(postures)
        self.vision = VisionModel(nominal.camera, nominal.panel, VISION_POSE_MEAN)
        self.tension_sigma_n = current_tension_sigma_n(nominal, self.data.approach)
        #: Each sensor block's standard deviation relative to the stated one (variance components, module doc).
        self.scale = {"pose": np.ones(1), "tension": np.ones(1)}
        #: Readings whose approach the fit took as unknown (:meth:`release_approach`).
        self.released_approaches = 0

    @cached_property
    def pose_whitening(self) -> np.ndarray:
        """``L`` (6P, 6P), lower triangular, with ``L Lᵀ`` the covariance of the stacked vision residuals
        (:mod:`eye_calibration.sensors`): the free pose's, per component and shared between nearby views
        (:func:`~eye_calibration.sensors.vision_view_correlation` ⊗ ``diag(VISION_POSE_VARIANCE)``); and per
        posture the encoders' pulses and the settled eye's rest through the residual's sensitivities, at the
        nominal model, to the six spindle angles (``σ_q² H Hᵀ``) and to a turn of the eye (``σ_s² G Gᵀ``)."""
        calibration = nominal_calibration(self.nominal)
        rotations, base = self._pose_errors(calibration)
        columns = []
        for motor in range(6):
            spindle = self.data.spindle_rad.copy()
            spindle[:, motor] += SENSITIVITY_STEP_RAD
            columns.append((self._pose_errors(calibration, rotations, spindle)[1] - base) / SENSITIVITY_STEP_RAD)
        sensitivity = np.stack(columns, axis=-1)
        turns = []
        for axis in np.eye(3):
            turned = rotations @ so3.exp(SENSITIVITY_STEP_RAD * axis)
            turns.append((self._pose_residual(*self._report(calibration, turned)) - base) / SENSITIVITY_STEP_RAD)
        turn = np.stack(turns, axis=-1)
        local = (ENCODER_SIGMA_RAD ** 2 * sensitivity @ np.swapaxes(sensitivity, -1, -2)
                 + SETTLED_ROTATION_SIGMA_RAD ** 2 * turn @ np.swapaxes(turn, -1, -2))
        covariance = np.kron(vision_view_correlation(self.data.vision_rotations), np.diag(VISION_POSE_VARIANCE))
        return np.linalg.cholesky(covariance + block_diag(*local))

    def release_approach(self, calibration: Calibration) -> int:
        """Take as unknown the approach of each reading whose tension misses ``calibration``'s by more than the
        friction band ``τc/r_s``: its motor's friction is not on the side its last motion says (a reading on the
        right side is within the register's resolution, :mod:`eye_calibration.sensors`). Returns how many."""
        error = self.errors(calibration)["tension"]
        released = (np.abs(error) > friction_tension_n(self.nominal)) & (self.data.approach != 0)
        self.data.approach = np.where(released, 0.0, self.data.approach)
        self.tension_sigma_n = current_tension_sigma_n(self.nominal, self.data.approach)
        return int(np.count_nonzero(released))

    def variance_components(self, calibration: Calibration, unknowns: int) -> dict[str, np.ndarray]:
        """Each block's reduced χ² at ``calibration``: its share of the redundancy assumed proportional to its
        rows, bounded to [1/4, 16] (a variance-component estimate)."""
        blocks = self.blocks(calibration)
        rows = sum(blocks[name].size for name in self.scale)
        redundancy = 1.0 - unknowns / rows
        return {name: np.clip(np.mean(blocks[name] ** 2) / redundancy, 0.25, 16.0) * np.ones(1) for name in self.scale}

    def rescale(self, components: dict[str, np.ndarray]) -> None:
        """Take the sensors' standard deviations as the stated ones times the square roots of ``components``."""
        self.scale = {name: self.scale[name] * np.sqrt(components[name]) for name in self.scale}

    def predict(self, calibration: Calibration, start: np.ndarray | None = None, spindle: np.ndarray | None = None):
        """Rest orientations (P, 3, 3), model tensions (P, 6), the vision's report and camera centres, on the
        measured spindle angles or on ``spindle`` (P, 6)."""
        spindle = self.data.spindle_rad if spindle is None else spindle
        description = apply_calibration(self.nominal, calibration)
        model = EyeModel.from_description(description)
        rotations, _ = rest_orientation(model, spindle,
                                        self.vision.true_orientation(self.data.vision_rotations, calibration)
                                        if start is None else start)
        return (rotations, model.tensions(rotations, spindle)) + self._report(calibration, rotations)

    def _report(self, calibration: Calibration, rotations: np.ndarray):
        """What the vision reports for eye orientations (P, 3, 3) under ``calibration``'s camera and panel."""
        return self.vision.predict(rotations, calibration.value("camera.mount_rotation"),
                                   calibration.value("panel.rotation_correction"),
                                   calibration.value("panel.position_correction"))

    def _pose_errors(self, calibration: Calibration, start: np.ndarray | None = None,
                     spindle: np.ndarray | None = None):
        """The rest orientations (P, 3, 3) and the vision's residual (P, 6): rotation (rad) and centre (m)."""
        rotations, _, reported, centres = self.predict(calibration, start, spindle)
        return rotations, self._pose_residual(reported, centres)

    def _pose_residual(self, reported: np.ndarray, centres: np.ndarray) -> np.ndarray:
        rotation = Rotation.from_matrix(np.swapaxes(reported, -1, -2) @ self.data.vision_rotations).as_rotvec()
        return np.concatenate([rotation, self.data.camera_in_panel_m - centres], axis=1)

    def errors(self, calibration: Calibration, start: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """The residuals in their units: ``rotation`` (P, 3) rad, ``centre`` (P, 3) m, ``tension`` (P, 6) N."""
        return self.errors_and_rest(calibration, start)[0]

    def errors_and_rest(self, calibration: Calibration, start: np.ndarray | None = None):
        """:meth:`errors` and the rest orientations (P, 3, 3) they were computed at."""
        rotations, tensions, reported, centres = self.predict(calibration, start)
        pose = self._pose_residual(reported, centres)
        measured = tension_from_current(self.nominal, calibration.value("muscles.current_to_tension"),
                                        self.data.current_a, self.data.approach)
        return {"rotation": pose[:, :3], "centre": pose[:, 3:], "tension": measured - tensions}, rotations

    def blocks(self, calibration: Calibration, start: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Normalised residuals by sensor: ``pose`` (P, 6, whitened together), ``tension`` (P, 6), ``frames`` (6,)."""
        return self.blocks_and_rest(calibration, start)[0]

    def blocks_and_rest(self, calibration: Calibration, start: np.ndarray | None = None):
        """:meth:`blocks` and the rest orientations (P, 3, 3) they were computed at."""
        errors, rotations = self.errors_and_rest(calibration, start)
        pose = np.concatenate([errors["rotation"], errors["centre"]], axis=1)
        whitened = solve_triangular(self.pose_whitening, pose.ravel(), lower=True).reshape(pose.shape)
        return {"pose": whitened / self.scale["pose"],
                "tension": errors["tension"] / (self.tension_sigma_n * self.scale["tension"]),
                "frames": self.frames(calibration) / GAUGE_SIGMA_RAD}, rotations

    def frames(self, calibration: Calibration) -> np.ndarray:
        """The common rotations (rad) of the head-point and of the insertion corrections (module doc)."""
        muscles = self.nominal.muscles
        insertions, _ = calibrated_geometry(calibration, self.nominal)
        return np.concatenate([common_rotation(muscles.head_point_m, calibration.value("muscles.head_point_correction")),
                               common_rotation(muscles.insertion_eye_m, insertions - muscles.insertion_eye_m)])

    def vector(self, calibration: Calibration, start: np.ndarray | None = None) -> np.ndarray:
        return self.vector_and_rest(calibration, start)[0]

    def vector_and_rest(self, calibration: Calibration, start: np.ndarray | None = None):
        """:meth:`vector` and the rest orientations (P, 3, 3) it was computed at."""
        blocks, rotations = self.blocks_and_rest(calibration, start)
        return np.concatenate([block.ravel() for block in blocks.values()]), rotations


def _least_squares(residual, jacobian, count: int, max_nfev: int, start: np.ndarray | None = None):
    result = least_squares(lambda x: np.concatenate([residual(x), x]),
                           np.zeros(count) if start is None else start,
                           jac=lambda x: np.vstack([jacobian(x), np.eye(count)]),
                           method="trf", x_scale=1.0, ftol=1e-12, xtol=1e-10, gtol=1e-10, max_nfev=max_nfev)
    return result


def _forward_difference(function, x: np.ndarray, base: np.ndarray) -> np.ndarray:
    columns = []
    for k in range(len(x)):
        shifted = x.copy()
        shifted[k] += JACOBIAN_STEP
        columns.append((function(shifted) - base) / JACOBIAN_STEP)
    return np.column_stack(columns)


@dataclass
class StageResult:
    """One fit stage: the unknowns, their estimate and posterior covariance (prior units), the Jacobian."""

    parameters: list[FitParameter]
    prior: Calibration
    x: np.ndarray
    covariance: np.ndarray
    jacobian: np.ndarray
    residual: np.ndarray
    variance_factor: float
    converged: bool
    message: str
    evaluations: int
    constraints: int = 0            # the last rows of the residual hold conventions, not data


def _stage(residual_of, parameters, prior: Calibration, max_nfev: int, constraints: int = 0,
           start: np.ndarray | None = None, near=None) -> StageResult:
    """Minimise ``|r(x)|² + |x|²`` and compute the posterior (module doc); the last ``constraints`` rows of
    ``r`` are conventions (held at zero), not measurements. ``near(x)``, when given, is ``r`` for points
    near ``x`` (the Jacobian's forward differences), e.g. with the statics started from ``x``'s solution."""
    cache: dict[bytes, np.ndarray] = {}

    def residual(x):
        key = x.tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = residual_of(x)
        return cache[key]

    def jacobian(x):
        return _forward_difference(residual_of if near is None else near(x), x, residual(x))

    result = _least_squares(residual, jacobian, len(parameters), max_nfev, start)
    data = residual(result.x)
    # The trust-region method evaluates the Jacobian again after every step it accepts, so its last one is at
    # its solution: the data rows, above the priors'.
    matrix = result.jac[:-len(parameters)]
    measured = data[:data.size - constraints]
    dof = max(1, measured.size - int(np.count_nonzero(np.linalg.svd(matrix, compute_uv=False) > DATA_RANK_TOLERANCE)))
    variance_factor = max(1.0, float(measured @ measured) / dof)
    covariance = variance_factor * np.linalg.inv(matrix.T @ matrix + np.eye(len(parameters)))
    converged = bool(result.success) and result.status > 0 and np.all(np.isfinite(result.x))
    return StageResult(parameters, prior, result.x, covariance, matrix, data, variance_factor, converged,
                       str(result.message), int(result.nfev), constraints)


def fit_static(nominal: EyeDescription, prior: Calibration, postures: list[SettledPosture],
               max_nfev: int = 40) -> tuple[StageResult, StaticResiduals]:
    """The static fit (module doc) on ``postures``, then refitted with each sensor's variance component."""
    parameters = fit_parameters(prior, nominal, dynamic=False)
    residuals = StaticResiduals(nominal, postures)

    def overlay(x):
        return calibration_from(x, parameters, prior)

    last_rest: dict[bytes, np.ndarray] = {}           # the rest orientations of the last residual evaluated

    def vector(x):
        values, rest = residuals.vector_and_rest(overlay(x))
        last_rest.clear()
        last_rest[x.tobytes()] = rest
        return values

    def near(x):
        # A forward-difference step moves the rest by microradians: Newton from x's rest takes half the iterations.
        rest = last_rest.get(x.tobytes())
        if rest is None:
            rest = residuals.predict(overlay(x))[0]
        return lambda shifted: residuals.vector(overlay(shifted), rest)

    def fit(start=None):
        return _stage(vector, parameters, prior, max_nfev, FRAME_CONSTRAINTS, start, near)

    stage = fit()
    if stage.converged:
        residuals.released_approaches = residuals.release_approach(overlay(stage.x))
        residuals.rescale(residuals.variance_components(overlay(stage.x), len(parameters)))
        stage = fit(stage.x)
    return stage, residuals


class DynamicResiduals:
    """Residuals of the vision frames in the transients for the damping and inertia scales (module doc)."""

    def __init__(self, nominal: EyeDescription, transients: list[Transient], start_rotations: np.ndarray,
                 dt_s: float = 1e-3):
        self.nominal, self.dt_s = nominal, dt_s
        self.transients = transients
        self.vision = VisionModel(nominal.camera, nominal.panel, VISION_POSE_MEAN)
        self.steps = max(int(math.ceil(t.motor_times_s[-1] / dt_s)) for t in transients) + 1
        grid = np.arange(self.steps) * dt_s
        self.spindles = np.stack([np.column_stack([np.interp(grid, t.motor_times_s, t.spindle_rad[:, m])
                                                   for m in range(t.spindle_rad.shape[1])]) for t in transients])
        self.start = start_rotations
        self.frame_steps = [np.minimum(np.round(t.vision_times_s / dt_s).astype(int), self.steps - 1)
                            for t in transients]
        self.measured = np.concatenate([t.vision_rotations for t in transients])

    def simulate(self, calibration: Calibration, start: np.ndarray | None = None) -> np.ndarray:
        """Orientations (B, steps, 3, 3) of the eye through the transients, from rest at ``start`` (B, 3, 3)."""
        model = EyeModel.from_description(apply_calibration(self.nominal, calibration))
        rotation = (self.start if start is None else start).copy()
        omega = np.zeros((len(self.transients), 3))
        history = np.empty((len(self.transients), self.steps, 3, 3))
        for index in range(self.steps):
            history[:, index] = rotation
            # The eye moves over each step on the spindle angles the motors reach at its end (PlantBatch).
            spindle = self.spindles[:, min(index + 1, self.steps - 1)]
            rotation, omega, _ = step(model, rotation, omega, spindle, self.dt_s)
        return history

    def vector(self, calibration: Calibration, start: np.ndarray | None = None) -> np.ndarray:
        history = self.simulate(calibration, start)
        seen = np.concatenate([history[b, steps] for b, steps in enumerate(self.frame_steps)])
        reported, _ = self.vision.predict(seen, calibration.value("camera.mount_rotation"),
                                          calibration.value("panel.rotation_correction"),
                                          calibration.value("panel.position_correction"))
        error = Rotation.from_matrix(np.swapaxes(reported, -1, -2) @ self.measured).as_rotvec()
        return (error / VISION_ROTATION_SIGMA_RAD).ravel()


def fit_dynamics(nominal: EyeDescription, static_stage: StageResult, static_residuals: StaticResiduals,
                 transients: list[Transient], previous: list[int], max_nfev: int = 20) -> StageResult:
    """The dynamic fit (module doc), the static overlay held, with the static estimate's uncertainty propagated.

    ``previous[b]`` is the index, among the static fit's postures, of the posture transient ``b``
    starts from. The dynamic estimate depends on the static one (the damping and inertia act
    against the cables' stiffness), so its covariance adds ``G C_static Gᵀ``, with
    ``G = −(J_dᵀJ_d + I)⁻¹ J_dᵀ J_s`` the sensitivity of the dynamic optimum to the static unknowns
    (implicit function theorem; ``J_s`` by forward differences, each with its own rest orientations).
    """
    static = calibration_from(static_stage.x, static_stage.parameters, static_stage.prior)
    parameters = fit_parameters(static, nominal, dynamic=True)
    residuals = DynamicResiduals(nominal, transients, static_residuals.predict(static)[0][previous])
    stage = _stage(lambda x: residuals.vector(calibration_from(x, parameters, static)), parameters, static, max_nfev)
    if not stage.converged:
        return stage

    def dynamic_residual(x_static):
        moved = calibration_from(x_static, static_stage.parameters, static_stage.prior)
        rest = static_residuals.predict(moved)[0]
        return residuals.vector(calibration_from(stage.x, parameters, moved), rest[previous])

    sensitivity = _forward_difference(dynamic_residual, static_stage.x, stage.residual)
    normal = stage.jacobian.T @ stage.jacobian + np.eye(len(parameters))
    gain = -np.linalg.solve(normal, stage.jacobian.T @ sensitivity)
    stage.covariance = stage.covariance + gain @ static_stage.covariance @ gain.T
    return stage


def identifiability(stage: StageResult) -> dict:
    """Rank, condition number, identified and inseparable parameters of one stage (module doc).

    Rank and condition number are those of the measurements' Jacobian alone (without the priors
    and the frames' convention), the rank to :data:`DATA_RANK_TOLERANCE` and the condition number
    over the singular values above it: the directions it cannot see are what the priors and the
    convention decide.
    """
    data_jacobian = stage.jacobian[:stage.jacobian.shape[0] - stage.constraints]
    singular = np.linalg.svd(data_jacobian, compute_uv=False)
    rank = int(np.count_nonzero(singular > DATA_RANK_TOLERANCE))
    ratio = np.sqrt(np.diag(stage.covariance))
    eigenvalues, vectors = np.linalg.eigh(stage.covariance)
    inseparable = []
    for value, vector in zip(eigenvalues[::-1], vectors.T[::-1]):
        if value <= INSEPARABLE_VARIANCE * stage.variance_factor:
            break
        weights = vector ** 2
        order = np.argsort(weights)[::-1]
        members = [stage.parameters[k].label for k in order if weights[k] >= 0.1]
        inseparable.append({"posterior_variance_over_prior": float(value / stage.variance_factor),
                            "parameters": members,
                            "loadings": [float(vector[k]) for k in order if weights[k] >= 0.1]})
    return {"parameters": len(stage.parameters), "rank": rank, "convention_rows": stage.constraints,
            "condition_number": float(singular[0] / singular[rank - 1]) if rank else math.inf,
            "singular_values_max_min": [float(singular[0]), float(singular[-1])],
            "unseen_directions": len(singular) - rank,
            "identified": int(np.sum(ratio < IDENTIFIED_RATIO)),
            "variance_factor": stage.variance_factor,
            "inseparable": inseparable,
            "inseparable_handling": "held where the priors put them: the fit's estimate moves them no further "
                                    "from nominal than the data require, and their intervals stay about the priors'"}


def posterior_sigmas(stage: StageResult) -> np.ndarray:
    """Posterior standard deviations in the parameters' own units."""
    return np.sqrt(np.diag(stage.covariance)) * np.array([p.sigma for p in stage.parameters])


@dataclass
class CalibrationResult:
    """A converged calibration: the overlay (posterior uncertainties), both stages and the report."""

    calibration: Calibration
    static: StageResult
    dynamic: StageResult | None
    report: dict = field(default_factory=dict)


def _with_uncertainties(calibration: Calibration, stage: StageResult, source: str) -> Calibration:
    """Replace the fitted parameters' uncertainties by their posterior standard deviations, per coordinate."""
    uncertainties = {name: np.array(value, dtype=float) for name, value in calibration.uncertainties.items()}
    covariance = stage.covariance * np.outer([p.sigma for p in stage.parameters], [p.sigma for p in stage.parameters])
    touched: dict[tuple[str, tuple[int, ...]], list[int]] = {}
    for k, parameter in enumerate(stage.parameters):
        touched.setdefault((parameter.name, parameter.index), []).append(k)
    sources = dict(calibration.sources)
    for (name, index), columns in touched.items():
        directions = np.array([np.atleast_1d(stage.parameters[k].direction) * np.ones(1) for k in columns])
        block = covariance[np.ix_(columns, columns)]
        if directions.shape[1] == 1:
            uncertainties[name][index] = math.sqrt(float(directions[:, 0] @ block @ directions[:, 0]))
        else:                                        # tangential coordinates mapped to x, y, z
            uncertainties[name][index] = np.sqrt(np.diag(directions.T @ block @ directions))
        leaf = _leaf(name, index)
        sources[leaf] = source
    return calibration.replaced(uncertainties=uncertainties, sources=sources)


def _leaf(name: str, index: tuple[int, ...]) -> str:
    section, key = name.split(".")
    return f"muscles.{MUSCLES[index[0]]}.{key}" if section == "muscles" else name


def parameter_table(stage: StageResult, truth: Calibration | None = None) -> list[dict]:
    """Per unknown: estimate, prior, posterior σ, 95 % interval, identified, and (with ``truth``) whether
    the interval holds the true value."""
    rows = []
    sigmas = posterior_sigmas(stage)
    for parameter, xi, sigma in zip(stage.parameters, stage.x, sigmas):
        estimate_change = parameter.sigma * xi
        row = {"parameter": parameter.label, "estimate_minus_nominal": float(estimate_change),
               "prior_sigma": parameter.sigma, "sigma": float(sigma),
               "interval_95_minus_nominal": [float(estimate_change - Z95 * sigma), float(estimate_change + Z95 * sigma)],
               "identified": bool(sigma < IDENTIFIED_RATIO * parameter.sigma)}
        if truth is not None:
            true_change = _true_change(parameter, truth, stage.prior)
            row["truth_minus_nominal"] = true_change
            row["truth_in_interval"] = bool(abs(true_change - estimate_change) <= Z95 * sigma)
        rows.append(row)
    return rows


def _true_change(parameter: FitParameter, truth: Calibration, prior: Calibration) -> float:
    """The true value of an unknown, as its change from the prior's (insertions: the tangential component)."""
    value = np.asarray(truth.value(parameter.name))[parameter.index]
    nominal = np.asarray(prior.value(parameter.name))[parameter.index]
    change = value - nominal
    if np.ndim(parameter.direction):
        return float(np.dot(change, parameter.direction))
    return float(change)


def calibrate(nominal: EyeDescription, prior: Calibration, postures: list[SettledPosture],
              transients: list[Transient], held_out: np.ndarray, robot_name: str, source: str,
              truth: Calibration | None = None, min_postures: int = MIN_FIT_POSTURES) -> CalibrationResult:
    """Both stages on the fit postures, the report on the held-out ones (module doc).

    Raises :class:`CalibrationError` if there are too few postures or a stage does not converge.
    """
    held_out = np.asarray(held_out, dtype=bool)
    fit_postures = [p for p, out in zip(postures, held_out) if not out]
    test_postures = [p for p, out in zip(postures, held_out) if out]
    if len(fit_postures) < min_postures:
        raise CalibrationError(f"only {len(fit_postures)} settled postures to fit (need {min_postures}): the "
                               "recording holds too few still, well-seen postures")
    clock = time.process_time()
    static, residuals = fit_static(nominal, prior, fit_postures)
    static_cpu_s = time.process_time() - clock
    if not static.converged:
        raise CalibrationError(f"the static fit did not converge: {static.message}")
    calibration = calibration_from(static.x, static.parameters, prior)
    calibration = _with_uncertainties(calibration, static, source)
    dynamic = None
    usable = [t for t in transients if not held_out[t.previous] and not held_out[t.target]]
    if usable:
        index = {id(p): k for k, p in enumerate(fit_postures)}
        dynamic = fit_dynamics(nominal, static, residuals, usable, [index[id(postures[t.previous])] for t in usable])
        if not dynamic.converged:
            raise CalibrationError(f"the dynamic fit did not converge: {dynamic.message}")
        calibration = _with_uncertainties(calibration_from(dynamic.x, dynamic.parameters, calibration), dynamic, source)
    sources = dict(calibration.sources)
    for m in MUSCLES:
        sources[f"muscles.{m}.pretension"] = f"held at its stated value: {PRETENSION_HELD}"
    calibration = calibration.replaced(sources=sources, robot=robot_name)
    report = {"postures": {"fit": len(fit_postures), "held_out": len(test_postures)},
              "cpu_s": {"static": static_cpu_s, "dynamic": time.process_time() - clock - static_cpu_s},
              "variance_components": {name: (value ** 2).tolist() for name, value in residuals.scale.items()},
              "transients": len(usable),
              "static": {"identifiability": identifiability(static), "evaluations": static.evaluations,
                         "readings_with_friction_against_approach": residuals.released_approaches,
                         "parameters": parameter_table(static, truth)},
              "held_out_residuals": _held_out(nominal, prior, calibration, test_postures)}
    if dynamic is not None:
        report["dynamic"] = {"identifiability": identifiability(dynamic), "evaluations": dynamic.evaluations,
                             "parameters": parameter_table(dynamic, truth)}
    return CalibrationResult(calibration, static, dynamic, report)


def _held_out(nominal: EyeDescription, prior: Calibration, calibration: Calibration,
              postures: list[SettledPosture]) -> dict:
    """RMS residuals of the held-out postures, calibrated and nominal (deg, mm, N)."""
    if not postures:
        return {}
    residuals = StaticResiduals(nominal, postures)

    def summary(overlay):
        errors = residuals.errors(overlay)
        return {"vision_rms_deg": float(np.degrees(np.sqrt(np.mean(errors["rotation"] ** 2)))),
                "vision_max_deg": float(np.degrees(np.max(np.linalg.norm(errors["rotation"], axis=1)))),
                "camera_position_rms_mm": float(1e3 * np.sqrt(np.mean(errors["centre"] ** 2))),
                "tension_rms_n": float(np.sqrt(np.mean(errors["tension"] ** 2)))}

    return {"count": len(postures), "calibrated": summary(calibration), "nominal": summary(prior)}
