"""A robot that is not its datasheet: calibration overlays checked by the statics, and seeded perturbed robots.

A *robot* here is a calibration overlay (:mod:`eye_description.calibration`) that states what a
built eye differs by: the simulated plant can run it as the true robot while the planner plans
with the nominal description or a believed calibration.

- :func:`load_robot_description` loads the nominal description with an overlay applied and
  refuses one whose six taut cables cannot hold the eye at primary position
  (:func:`check_primary_equilibrium`, the inverse statics of :mod:`eye_plant_sim.statics`).
- :func:`perturbed_robot` draws a random but plausible robot from a seed (``eye-sim perturb``):
  every quantity is the nominal one plus a normal draw of the given standard deviation
  (relative ones as factors ``1 + σ·z``), each draw ``z`` clipped to ±2 so that no factor can
  reach zero; insertions move along the globe. The head points' and the insertions' moves lose
  their common rotation (:func:`eye_description.calibration.without_common_rotation`: the robot's
  parts define its frames), which takes 3 of their 18 and 12 degrees of freedom. A draw whose statics cannot hold the primary
  position with every cable taut is replaced by the next draw of the same seeded stream (the
  number of draws is returned).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from eye_description.calibration import (Calibration, Tolerances, apply_calibration, calibrated_geometry,
                                         load_calibration, load_tolerances, nominal_calibration, parameter_name,
                                         without_common_rotation)
from eye_description.description import EyeDescription, load_description
from eye_description.fields import DescriptionError
from eye_description.frames import MUSCLES

from .dynamics import EyeModel
from .statics import solve_equilibrium

#: Largest |z| of a perturbation draw (module doc).
DRAW_CLIP = 2.0
#: Draws tried before a perturbation is given up as impossible.
MAX_DRAWS = 50


def check_primary_equilibrium(description: EyeDescription, path: str = "wrapped") -> None:
    """Raise :class:`DescriptionError` if no taut, in-limits, stable tension set holds primary position.

    The field named is the calibrated quantity to look at: the cable whose motor would have to
    leave its range (``muscles.<M>.spindle_zero_offset``), or the geometry when no set of taut
    cables balances the eye at all.
    """
    model = EyeModel.from_description(description, path=path)
    equilibrium = solve_equilibrium(model, np.eye(3))
    if equilibrium.feasible:
        return
    reason = equilibrium.reason
    if reason.startswith("motor limits"):
        # Which cables would need their motor beyond its limits: the tensions without motor bounds.
        relaxed = solve_equilibrium(EyeModel.from_description(description, path=path,
                                                              motor_limits_rad=(-1e3, 1e3)), np.eye(3))
        low, high = model.motor_limits_rad
        outside = [] if not relaxed.feasible else [
            name for name, u in zip(MUSCLES, relaxed.spindle_rad) if not low <= u <= high]
        name = outside[0] if outside else MUSCLES[0]
        raise DescriptionError(f"muscles.{name}.spindle_zero_offset",
                               f"the {name} cable cannot be taut at primary position within its motor's range: "
                               f"{reason}")
    if reason.startswith("tension limits"):
        raise DescriptionError("muscles.pretension", f"the cables cannot hold primary position: {reason}")
    raise DescriptionError("muscles.head_point_correction",
                           f"the six taut cables cannot hold the eye at primary position: {reason}")


def load_robot_description(calibration: str | Path | Calibration | None = None, *,
                           with_camera: bool = True, path: str = "wrapped") -> EyeDescription:
    """The nominal description, or with a calibration overlay (file or object) applied and checked."""
    nominal = load_description(with_camera=with_camera)
    if calibration is None:
        return nominal
    overlay = calibration if isinstance(calibration, Calibration) else load_calibration(calibration, nominal)
    description = apply_calibration(nominal, overlay)
    check_primary_equilibrium(description, path)
    return description


@dataclass(frozen=True)
class Perturbation:
    """Standard deviations of a perturbed robot, SI (relative ones as fractions)."""

    geometry_m: float
    spindle_zero_offset_rad: float
    stiffness: float
    damping: float
    inertia: float
    camera_rotation_rad: float
    panel_position_m: float
    panel_rotation_rad: float

    @classmethod
    def from_tolerances(cls, tolerances: Tolerances | None = None) -> "Perturbation":
        """The assembly tolerances of ``config/tolerances.yaml`` (issue 11's default magnitudes)."""
        t = tolerances or load_tolerances()
        return cls(t.geometry_m, t.spindle_zero_offset_rad, t.stiffness, t.damping, t.inertia,
                   t.camera_rotation_rad, t.panel_position_m, t.panel_rotation_rad)


def _draw(description: EyeDescription, rng: np.random.Generator, sizes: Perturbation, seed: int) -> Calibration:
    n = len(MUSCLES)
    nominal = nominal_calibration(description)

    def z(*shape):
        return np.clip(rng.standard_normal(shape), -DRAW_CLIP, DRAW_CLIP)

    # Insertions move along the globe: the tangential part of a 3-D draw (what calibrated_geometry applies),
    # less the common rotation of the moves (which would be a rotation of the eye frame).
    insertion_draw = sizes.geometry_m * z(n, 3)
    insertions, _ = calibrated_geometry(nominal.replaced({"muscles.insertion_correction": insertion_draw}),
                                        description)
    tangential = without_common_rotation(description.muscles.insertion_eye_m,
                                         insertions - description.muscles.insertion_eye_m)
    insertions, _ = calibrated_geometry(nominal.replaced({"muscles.insertion_correction": tangential}), description)
    values = {
        "muscles.spindle_zero_offset": sizes.spindle_zero_offset_rad * z(n),
        "muscles.stiffness": nominal.value("muscles.stiffness") * (1.0 + sizes.stiffness * z(n)),
        "muscles.insertion_correction": insertions - description.muscles.insertion_eye_m,
        "muscles.head_point_correction": without_common_rotation(description.muscles.head_point_m,
                                                                 sizes.geometry_m * z(n, 3)),
        "eyeball.damping_scale": np.array(1.0 + sizes.damping * z()),
        "eyeball.inertia_scale": np.array(1.0 + sizes.inertia * z()),
        "camera.mount_rotation": sizes.camera_rotation_rad * z(3),
        "panel.position_correction": sizes.panel_position_m * z(3),
        "panel.rotation_correction": sizes.panel_rotation_rad * z(3),
    }
    draws = {
        "muscles.spindle_zero_offset": f"N(0, {sizes.spindle_zero_offset_rad:.6g} rad)",
        "muscles.stiffness": f"nominal x (1 + {sizes.stiffness:g} z)",
        "muscles.insertion_correction": f"N(0, {sizes.geometry_m:g} m) per coordinate, moved along the globe, "
                                        "common rotation removed",
        "muscles.head_point_correction": f"N(0, {sizes.geometry_m:g} m) per coordinate, common rotation removed",
        "eyeball.damping_scale": f"1 + {sizes.damping:g} z", "eyeball.inertia_scale": f"1 + {sizes.inertia:g} z",
        "camera.mount_rotation": f"N(0, {sizes.camera_rotation_rad:.6g} rad) per axis",
        "panel.position_correction": f"N(0, {sizes.panel_position_m:g} m) per axis",
        "panel.rotation_correction": f"N(0, {sizes.panel_rotation_rad:.6g} rad) per axis",
    }
    sources = {}
    for path in nominal.sources:
        name = parameter_name(path)
        sources[path] = (f"eye-sim perturb --seed {seed}: {draws[name]}, z ~ N(0, 1) clipped to +-{DRAW_CLIP:g}"
                         if name in draws else f"eye-sim perturb --seed {seed}: nominal")
    zeros = {name: np.zeros_like(value) for name, value in nominal.uncertainties.items()}
    return nominal.replaced(values, zeros, sources, robot=f"perturbed robot, seed {seed} (true values: "
                                                           f"uncertainty 0)")


def perturbed_robot(seed: int, sizes: Perturbation | None = None, description: EyeDescription | None = None,
                    path: str = "wrapped") -> tuple[Calibration, int]:
    """A seeded perturbed robot (module doc) and the number of draws it took."""
    description = description or load_description()
    sizes = sizes or Perturbation.from_tolerances()
    rng = np.random.default_rng(seed)
    for draw in range(1, MAX_DRAWS + 1):
        robot = _draw(description, rng, sizes, seed)
        try:
            check_primary_equilibrium(apply_calibration(description, robot), path)
        except DescriptionError:
            continue
        return robot, draw
    raise RuntimeError(f"no draw of {MAX_DRAWS} holds primary position with every cable taut: the magnitudes "
                       "are too large for this robot")
