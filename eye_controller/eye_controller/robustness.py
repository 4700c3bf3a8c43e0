"""Safety where the model is uncertain: equilibria that hold for every robot the model's uncertainty allows (no rclpy).

A model (the nominal description, or a calibration) states how far the real robot may differ
from it: the assembly tolerances (``eye_description/config/tolerances.yaml``) for the nominal
one, the posterior standard deviations for a calibration. Where it differs, the commands of an
exact equilibrium of the model hold the real eye elsewhere, with other tensions and another
stiffness, and near the workspace's edges a robot 1 σ away already lets a cable go slack or the
eye escape (measured: the nominal model on a perturbed robot, 12 of 60 saccades slackened a cable
and 8 escaped, some by 60–90°, from starts and targets that were sound for the model).

:class:`UncertaintyScreen` predicts that spread to first order. For each uncertain quantity of the
statics moved by one standard deviation (:func:`eye_description.calibration.one_sigma_perturbations`:
zero offsets, stiffness, insertions, head points) and the model's commands held, the eye moves by
``δη = K⁻¹ δτ`` (``δτ`` the torque that the change leaves at the model's rest, ``K`` its stiffness,
paper 001 eq. 8 linearised) and each tension changes by ``δt = (∂t/∂θ) + (∂t/∂η) δη``; the
stiffness is re-evaluated there. The root sum of squares over the quantities is the standard
deviation. An equilibrium passes if every tension stays ``z`` standard deviations above the
minimum plus ``margin_n`` and the smallest stiffness eigenvalue ``z`` standard deviations above
:data:`eye_plant_sim.statics.STIFFNESS_MARGIN_N_M_PER_RAD`.

**In flight** the robot's tensions leave the model's prediction further than at rest, and by its
dynamics as much as by its statics (measured with the nominal model's plans, 60 saccades on robots
perturbed only in geometry and zero offsets, or only in damping and inertia: the in-flight minimum
tension fell 0.45 N and 0.6 N below the plan's prediction at the median, 1.2 N and 1.4 N at worst; on
the model itself 0.08 N at worst). For the dynamics the planner plans against a second robot too,
:func:`dynamic_corner`: the model with its damping ``z`` standard deviations lower and its inertia ``z``
higher, the least damped, heaviest eye the uncertainty allows, whose predicted tensions must keep the
same floor under the same commands. Lower damping and higher inertia both let the eye overshoot, and
the overshoot slackens the antagonist (the opposite corner, damping ×1.6 and inertia ×0.6, slackened
no cable in those 60 saccades; this one, ×0.4 and ×1.4, two). For the statics in flight, a per-cable
floor of ``z`` standard deviations was tried and not kept: the path's equilibria sit at the floor, so
it asks for co-contraction and refused 25 of 60 saccades; ``--margin-n`` raises the floor everywhere.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eye_description.calibration import apply_calibration, nominal_calibration, one_sigma_perturbations
from eye_description.description import EyeDescription
from eye_plant_sim import so3
from eye_plant_sim.dynamics import EyeModel
from eye_plant_sim.equilibrium import stiffness
from eye_plant_sim.linearize import torque_jacobians
from eye_plant_sim.statics import STIFFNESS_MARGIN_N_M_PER_RAD

#: The overlay quantities that change the statics (the others act on sensors or dynamics).
STATICS_QUANTITIES = ("spindle_zero_offset", "stiffness", "pretension", "insertion_correction",
                      "head_point_correction")


@dataclass(frozen=True)
class Spread:
    """First-order standard deviations at one equilibrium: tensions (6,), N; smallest stiffness, N·m/rad."""

    tensions_n: np.ndarray
    tension_sigma_n: np.ndarray
    stiffness_n_m_per_rad: float
    stiffness_sigma_n_m_per_rad: float

    def passes(self, min_tension_n: float, z: float, margin_n: float = 0.0,
               stiffness_floor: float = STIFFNESS_MARGIN_N_M_PER_RAD) -> tuple[bool, str]:
        """Whether the tensions and the stiffness keep ``z`` standard deviations above their floors, and why not."""
        low = self.tensions_n - z * self.tension_sigma_n
        if np.any(low < min_tension_n + margin_n):
            worst = int(np.argmin(low))
            return False, (f"uncertain: at {z:g} standard deviations of the model's uncertainty cable {worst} could "
                           f"fall to {low[worst]:.2f} N (model {self.tensions_n[worst]:.2f} N, sigma "
                           f"{self.tension_sigma_n[worst]:.2f} N)")
        stiffness = self.stiffness_n_m_per_rad - z * self.stiffness_sigma_n_m_per_rad
        if stiffness < stiffness_floor:
            return False, (f"uncertain: at {z:g} standard deviations the stiffness could fall to {stiffness:.3f} "
                           f"N*m/rad (model {self.stiffness_n_m_per_rad:.3f}, sigma "
                           f"{self.stiffness_sigma_n_m_per_rad:.3f})")
        return True, ""


class UncertaintyScreen:
    """First-order spread of an equilibrium over the model's uncertainty (module doc)."""

    def __init__(self, description: EyeDescription, path: str = "wrapped"):
        nominal, overlay = _overlay(description)
        self.model = EyeModel.from_description(description, path=path)
        self.perturbed = [EyeModel.from_description(apply_calibration(nominal, moved), path=path)
                          for label, moved in one_sigma_perturbations(overlay)
                          if label.split(".")[-1].split("[")[0] in STATICS_QUANTITIES]
        #: The deviations' distribution in standard deviations of the stated uncertainty: None for the prior
        #: ``N(0, I)``, else the mean (P,) and covariance (P, P) that :meth:`learnt` set.
        self.deviations: tuple[np.ndarray, np.ndarray] | None = None

    def learnt(self, mean: np.ndarray, covariance: np.ndarray) -> None:
        """The robot's deviations as landings have shown them, ``N(mean, covariance)`` (in standard deviations of the
        stated uncertainty, the order of :meth:`displacements`): :meth:`spreads` adds their spread."""
        self.deviations = (np.asarray(mean, dtype=float), np.asarray(covariance, dtype=float))

    def displacements(self, rotation: np.ndarray, spindle_rad: np.ndarray, tensions_n: np.ndarray) -> np.ndarray:
        """The rest's displacement ``δη = K⁻¹ δτ`` (rad, body frame) for each quantity moved by one standard
        deviation, the model's spindles held (module doc): (P, 3)."""
        return self._moved(rotation, spindle_rad, stiffness(self.model, rotation, tensions_n))[0]

    def _moved(self, rotation, spindle_rad, rest_stiffness):
        moved, tensions = [], []
        for model in self.perturbed:
            torque, tension = model.cable_torque(rotation, spindle_rad)
            moved.append(np.linalg.solve(rest_stiffness, torque + model.passive_torque(rotation, np.zeros(3))))
            tensions.append(tension)
        return np.array(moved), tensions

    def spread(self, rotation: np.ndarray, spindle_rad: np.ndarray, tensions_n: np.ndarray) -> Spread:
        """At the model's rest ``rotation`` (3, 3) with spindles ``spindle_rad`` and ``tensions_n`` (module doc), over
        the prior ``N(0, I)`` of the deviations."""
        return _spread(*self._changes(rotation, spindle_rad, tensions_n), None)

    def spreads(self, rotation: np.ndarray, spindle_rad: np.ndarray, tensions_n: np.ndarray) -> list[Spread]:
        """:meth:`spread` over the prior, and over the learnt :attr:`deviations` where :meth:`learnt` set them."""
        changes = self._changes(rotation, spindle_rad, tensions_n)
        return [_spread(*changes, None)] + ([] if self.deviations is None else [_spread(*changes, self.deviations)])

    def _changes(self, rotation, spindle_rad, tensions_n):
        """The tensions (6,) and their changes (P, 6), N, the smallest stiffness and its changes (P,), N·m/rad, for
        each quantity moved by one standard deviation (module doc)."""
        _, _, (d_t_d_eta, _) = torque_jacobians(self.model, rotation, tensions_n)
        rest_stiffness = stiffness(self.model, rotation, tensions_n)
        smallest = float(np.linalg.eigvalsh(rest_stiffness)[0])
        d_tensions, d_smallest = [], []
        for model, moved, tension in zip(self.perturbed, *self._moved(rotation, spindle_rad, rest_stiffness)):
            d_tensions.append(tension - tensions_n + d_t_d_eta @ moved)
            there = rotation @ so3.exp(moved)
            moved_stiffness = stiffness(model, there, model.tensions(there, spindle_rad))
            d_smallest.append(float(np.linalg.eigvalsh(moved_stiffness)[0]) - smallest)
        return np.asarray(tensions_n, dtype=float), np.array(d_tensions), smallest, np.array(d_smallest)


def _spread(tensions, d_tensions, smallest, d_smallest, deviations) -> Spread:
    """The spread over the prior (``deviations`` None), or over ``deviations`` (mean, covariance), centred then on
    the tensions and stiffness that robot has to first order."""
    if deviations is None:
        return Spread(tensions, np.sqrt(np.sum(np.square(d_tensions), axis=0)), smallest,
                      float(np.sqrt(np.sum(np.square(d_smallest)))))
    mean, covariance = deviations
    return Spread(tensions + mean @ d_tensions, np.sqrt(np.einsum("pi,pq,qi->i", d_tensions, covariance, d_tensions)),
                  smallest + float(mean @ d_smallest), float(np.sqrt(d_smallest @ covariance @ d_smallest)))


def _overlay(description: EyeDescription):
    """The nominal description and the overlay (its calibration, or the nominal one with the tolerances)."""
    nominal = description.nominal if description.nominal is not None else description
    return nominal, description.calibration if description.calibration is not None else nominal_calibration(nominal)


def dynamic_corner(description: EyeDescription, z: float, path: str = "wrapped") -> EyeModel | None:
    """The model with its damping scale ``z`` standard deviations lower (at least a tenth of it) and its inertia
    scale ``z`` higher (module doc); None when the model states no uncertainty for either."""
    nominal, overlay = _overlay(description)
    damping, inertia = (float(overlay.value(f"eyeball.{key}")) for key in ("damping_scale", "inertia_scale"))
    damping_sigma, inertia_sigma = (float(overlay.uncertainties[f"eyeball.{key}"])
                                    for key in ("damping_scale", "inertia_scale"))
    if not (damping_sigma > 0 or inertia_sigma > 0):
        return None
    corner = overlay.replaced({"eyeball.damping_scale": np.array(max(damping - z * damping_sigma, 0.1 * damping)),
                               "eyeball.inertia_scale": np.array(inertia + z * inertia_sigma)})
    return EyeModel.from_description(apply_calibration(nominal, corner), path=path)
