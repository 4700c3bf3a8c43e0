"""A per-robot calibration overlay: what one built robot (or the model believed of it) differs by.

The nominal description (``config/*.yaml``) is the datasheet; a lab's robot differs from it. A
calibration overlay is a YAML file in the description's own format whose every leaf is
``{value, unit, uncertainty, source}``: ``uncertainty`` is the standard uncertainty (1 σ, as the
GUM defines it) in the value's unit and shape, and ``source`` says where the value comes from (a
fit, a measurement, a seeded perturbation). :func:`apply_calibration` turns the nominal
description into the calibrated one; with no overlay every consumer uses the nominal description.

Layout (all sections and leaves required; nothing falls back to a default)::

    robot: "free text naming the robot"
    muscles:
      MR:                                  # one block per muscle, MUSCLES order: MR LR SR IR SO IO
        spindle_zero_offset: {value: 0.0, unit: rad, uncertainty: 0.017, source: ...}
        stiffness:           {value: 500.0, unit: N/m, ...}     # cable + torsion spring, > 0
        pretension:          {value: 3.0, unit: N, ...}         # designed tension at primary, spindle at zero
        insertion_correction:  {value: [0, 0, 0], unit: m, ...} # eye frame; moved along the globe
        head_point_correction: {value: [0, 0, 0], unit: m, ...} # head frame
        current_to_tension:  {value: 86.96, unit: N/A, ...}     # cable tension per motor current at rest
      ...
    eyeball:
      damping_scale: {value: 1.0, unit: "1", ...}               # × the nominal damping
      inertia_scale: {value: 1.0, unit: "1", ...}               # × the nominal principal inertia
    camera:
      mount_rotation: {value: [0, 0, 0], unit: rad, ...}        # rotation vector, optical frame, after the nominal mount
    panel:
      position_correction: {value: [0, 0, 0], unit: m, ...}     # head frame
      rotation_correction: {value: [0, 0, 0], unit: rad, ...}   # rotation vector, head frame, before the nominal pose

Meaning of the cable quantities (paper 003 eqs 4–5, ``t = k·max(0, l + r_s·u − l0)``):

- the **spindle zero offset** ``z`` is the spindle angle, from its nominal zero, at which the
  encoder reads 0: the spindle turns to ``u + z`` when the motor reports ``u``;
- the **pretension** ``p`` fixes the rest length ``l0 = l_primary − p/k`` (``l_primary`` of the
  calibrated geometry). ``z`` and ``p`` move the same rest length (``r_s z`` and ``p/k``), so no
  measurement separates them; :data:`PRETENSION_HELD` says how a fit treats that;
- the **insertion correction** moves the insertion to ``r (p + δ)/|p + δ|``: the glued point stays
  on the globe, so only the tangential part of δ acts (files written here hold that part).

**Frames are defined by the parts.** Turning every head point together about the eye's centre is
turning the head frame itself, and turning every insertion together is turning the eye frame: no
measurement of the robot can tell them from a rotation of the frames (the panel and the camera
mount turn with them). So, by convention, the head frame is the one in which the head-point
corrections have no common rotation, and the eye frame the one in which the insertion corrections
have none (:func:`common_rotation`, :func:`without_common_rotation`): the robot's mechanical head
and globe define its frames, and a calibration's frames are the same.

Validation (:func:`load_calibration`, :func:`check_against_description`) raises
:class:`~eye_description.fields.DescriptionError` naming the field: a missing unit or
uncertainty, a negative stiffness, a head point moved into the globe, a pretension outside the
cable's tension limits (the cable could not be taut at primary position). Whether the six taut cables can hold the eye at primary position at all is a
question of the statics, answered by :func:`eye_plant_sim.robot.check_primary_equilibrium`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Mapping

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from .fields import DescriptionError, Fields, Provenance
from .frames import MUSCLES

#: The fit holds the pretension fixed at its stated value: it and the zero offset are one rest length.
PRETENSION_HELD = ("the pretension and the spindle zero offset shift the same rest length (p/k and r_s z); "
                   "the fit holds the pretension at its stated value and identifies the zero offset")


@dataclass(frozen=True)
class Parameter:
    """One calibrated quantity: where it lives in the file, its unit, shape and allowed range.

    ``name`` is ``section.key``; per-muscle quantities (section ``muscles``) have one entry of
    ``shape`` per muscle, stored as ``(6,) + shape``.
    """

    section: str
    key: str
    unit: str
    shape: tuple[int, ...]
    low: float
    high: float
    low_inclusive: bool
    meaning: str

    @property
    def name(self) -> str:
        return f"{self.section}.{self.key}"

    @property
    def per_muscle(self) -> bool:
        return self.section == "muscles"

    @property
    def full_shape(self) -> tuple[int, ...]:
        return ((len(MUSCLES),) if self.per_muscle else ()) + self.shape


#: Every quantity of an overlay, in file order (the fit's parameter vector follows it).
PARAMETERS: tuple[Parameter, ...] = (
    Parameter("muscles", "spindle_zero_offset", "rad", (), -math.pi, math.pi, True,
              "spindle angle from its nominal zero at which the encoder reads 0"),
    Parameter("muscles", "stiffness", "N/m", (), 0.0, 1e6, False, "cable and torsion spring in series"),
    Parameter("muscles", "pretension", "N", (), 0.0, 1e3, False,
              "tension at primary position with the spindle at its nominal zero"),
    Parameter("muscles", "insertion_correction", "m", (3,), -0.02, 0.02, True,
              "move of the insertion along the globe, eye frame"),
    Parameter("muscles", "head_point_correction", "m", (3,), -0.05, 0.05, True, "move of the head point, head frame"),
    Parameter("muscles", "current_to_tension", "N/A", (), 0.0, 1e4, False,
              "cable tension per motor current of a motor at rest (Kt / spindle radius)"),
    Parameter("eyeball", "damping_scale", "1", (), 0.0, 10.0, False, "factor on the nominal damping"),
    Parameter("eyeball", "inertia_scale", "1", (), 0.0, 10.0, False, "factor on the nominal principal inertia"),
    Parameter("camera", "mount_rotation", "rad", (3,), -0.5, 0.5, True,
              "rotation vector of the mount error, optical frame, after the nominal mount"),
    Parameter("panel", "position_correction", "m", (3,), -0.2, 0.2, True, "move of the panel's centre, head frame"),
    Parameter("panel", "rotation_correction", "rad", (3,), -0.5, 0.5, True,
              "rotation vector of the panel's pose error, head frame, before the nominal pose"),
)
PARAMETER_BY_NAME: dict[str, Parameter] = {p.name: p for p in PARAMETERS}
SECTIONS: tuple[str, ...] = tuple(dict.fromkeys(p.section for p in PARAMETERS))


@dataclass(frozen=True)
class Calibration:
    """An overlay: ``values`` and standard ``uncertainties`` by parameter name (:data:`PARAMETERS`).

    ``sources`` maps each leaf's dotted path (``muscles.SR.stiffness``, ``eyeball.damping_scale``)
    to its source text; ``robot`` names the robot.
    """

    values: Mapping[str, np.ndarray]
    uncertainties: Mapping[str, np.ndarray]
    sources: Mapping[str, str]
    robot: str

    def value(self, name: str) -> np.ndarray:
        return self.values[name]

    def replaced(self, values: Mapping[str, np.ndarray] | None = None,
                 uncertainties: Mapping[str, np.ndarray] | None = None, sources: Mapping[str, str] | None = None,
                 robot: str | None = None) -> "Calibration":
        """A copy with some values, uncertainties or sources replaced (checked for shape)."""
        new_values = {**self.values, **{k: _frozen(v) for k, v in (values or {}).items()}}
        new_uncertainties = {**self.uncertainties, **{k: _frozen(v) for k, v in (uncertainties or {}).items()}}
        for name, parameter in PARAMETER_BY_NAME.items():
            for table in (new_values, new_uncertainties):
                if table[name].shape != parameter.full_shape:
                    raise ValueError(f"{name}: expected shape {parameter.full_shape}, got {table[name].shape}")
        return Calibration(new_values, new_uncertainties, {**self.sources, **(sources or {})},
                           self.robot if robot is None else robot)


@dataclass(frozen=True)
class Tolerances:
    """The standard uncertainties of the nominal description (``config/tolerances.yaml``), SI.

    Relative entries (``stiffness``, ``damping``, ``inertia``, ``current_to_tension``) are
    fractions of the nominal value.
    """

    geometry_m: float
    spindle_zero_offset_rad: float
    pretension_n: float
    stiffness: float
    damping: float
    inertia: float
    camera_rotation_rad: float
    panel_position_m: float
    panel_rotation_rad: float
    current_to_tension: float
    provenance: Mapping[str, Provenance]


def default_tolerances_file() -> Path:
    """The packaged ``config/tolerances.yaml`` (anchored on this module, see ``camera.default_camera_file``)."""
    return Path(__file__).resolve().parent / "config" / "tolerances.yaml"


def load_tolerances(path: str | Path | None = None) -> Tolerances:
    """Read the assembly tolerances (default: the packaged file)."""
    fields = Fields.from_file(default_tolerances_file() if path is None else path)
    t = fields.sub("tolerances")
    return Tolerances(
        geometry_m=t.number("geometry", "m", 0.0, 0.02),
        spindle_zero_offset_rad=t.number("spindle_zero_offset", "rad", 0.0, 1.0),
        pretension_n=t.number("pretension", "N", 0.0, 10.0),
        stiffness=t.number("stiffness", "1", 0.0, 0.9),
        damping=t.number("damping", "1", 0.0, 0.9),
        inertia=t.number("inertia", "1", 0.0, 0.9),
        camera_rotation_rad=t.number("camera_rotation", "rad", 0.0, 0.2),
        panel_position_m=t.number("panel_position", "m", 0.0, 0.1),
        panel_rotation_rad=t.number("panel_rotation", "rad", 0.0, 0.2),
        current_to_tension=t.number("current_to_tension", "1", 0.0, 0.9),
        provenance=fields.provenance,
    )


def nominal_current_to_tension(description) -> float:
    """Tension per current of a motor at rest, N/A: ``Kt / r_s`` (output torque constant over spindle radius)."""
    return description.motor.torque_constant_n_m_per_a / description.cables.spindle_radius_m


def nominal_calibration(description, tolerances: Tolerances | None = None) -> Calibration:
    """The overlay that changes nothing, with the assembly tolerances as its uncertainties (a fit's prior)."""
    tol = tolerances or load_tolerances()
    n = len(MUSCLES)
    cables = description.cables
    stiffness = float(np.mean(cables.stiffness_n_per_m))
    pretension = float(np.mean(cables.pretension_n))
    gain = nominal_current_to_tension(description)
    values = {
        "muscles.spindle_zero_offset": np.zeros(n), "muscles.stiffness": np.full(n, stiffness),
        "muscles.pretension": np.full(n, pretension), "muscles.insertion_correction": np.zeros((n, 3)),
        "muscles.head_point_correction": np.zeros((n, 3)), "muscles.current_to_tension": np.full(n, gain),
        "eyeball.damping_scale": np.array(1.0), "eyeball.inertia_scale": np.array(1.0),
        "camera.mount_rotation": np.zeros(3), "panel.position_correction": np.zeros(3),
        "panel.rotation_correction": np.zeros(3),
    }
    uncertainties = {
        "muscles.spindle_zero_offset": np.full(n, tol.spindle_zero_offset_rad),
        "muscles.stiffness": np.full(n, tol.stiffness * stiffness),
        "muscles.pretension": np.full(n, tol.pretension_n),
        "muscles.insertion_correction": np.full((n, 3), tol.geometry_m),
        "muscles.head_point_correction": np.full((n, 3), tol.geometry_m),
        "muscles.current_to_tension": np.full(n, tol.current_to_tension * gain),
        "eyeball.damping_scale": np.array(tol.damping), "eyeball.inertia_scale": np.array(tol.inertia),
        "camera.mount_rotation": np.full(3, tol.camera_rotation_rad),
        "panel.position_correction": np.full(3, tol.panel_position_m),
        "panel.rotation_correction": np.full(3, tol.panel_rotation_rad),
    }
    source = "nominal description, uncertainty from config/tolerances.yaml"
    sources = {path: source for path in _leaf_paths()}
    return Calibration({k: _frozen(v) for k, v in values.items()}, {k: _frozen(v) for k, v in uncertainties.items()},
                       sources, "nominal")


def parameter_name(leaf_path: str) -> str:
    """The :data:`PARAMETERS` name of a leaf path (``muscles.SR.stiffness`` → ``muscles.stiffness``)."""
    parts = leaf_path.split(".")
    return f"muscles.{parts[2]}" if parts[0] == "muscles" else leaf_path


def _leaf_paths() -> list[str]:
    paths = []
    for parameter in PARAMETERS:
        if parameter.per_muscle:
            paths.extend(f"muscles.{m}.{parameter.key}" for m in MUSCLES)
        else:
            paths.append(parameter.name)
    return paths


def read_calibration(path: str | Path) -> Calibration:
    """Read an overlay file and check its format and ranges (not yet against a description)."""
    fields = Fields.from_file(path)
    robot = fields.text("robot")
    extra = set(fields.keys()) - set(SECTIONS) - {"robot"}
    if extra:
        raise DescriptionError(sorted(extra)[0], f"unknown section; expected {['robot', *SECTIONS]}")
    values: dict[str, np.ndarray] = {}
    uncertainties: dict[str, np.ndarray] = {}
    muscles = fields.sub("muscles")
    unknown = set(muscles.keys()) - set(MUSCLES)
    if unknown:
        raise DescriptionError(f"muscles.{sorted(unknown)[0]}", f"unknown muscle; expected {list(MUSCLES)}")
    for parameter in PARAMETERS:
        if parameter.per_muscle:
            entries = [muscles.sub(m).uncertain_array(parameter.key, parameter.unit, parameter.shape, parameter.low,
                                                      parameter.high, low_inclusive=parameter.low_inclusive)
                       for m in MUSCLES]
            values[parameter.name] = _frozen(np.stack([v for v, _ in entries]))
            uncertainties[parameter.name] = _frozen(np.stack([u for _, u in entries]))
        else:
            value, uncertainty = fields.sub(parameter.section).uncertain_array(
                parameter.key, parameter.unit, parameter.shape, parameter.low, parameter.high,
                low_inclusive=parameter.low_inclusive)
            values[parameter.name], uncertainties[parameter.name] = value, uncertainty
    sources = {path: provenance.source for path, provenance in fields.provenance.items()}
    return Calibration(values, uncertainties, sources, robot)


def load_calibration(path: str | Path, description) -> Calibration:
    """Read an overlay and check it against the nominal ``description`` (module doc)."""
    calibration = read_calibration(path)
    check_against_description(calibration, description)
    return calibration


def check_against_description(calibration: Calibration, description) -> None:
    """Raise :class:`DescriptionError` naming the field if the overlay is physically impossible here."""
    cables, muscles = description.cables, description.muscles
    radius = description.eyeball.radius_m
    pretension = calibration.value("muscles.pretension")
    for index, name in enumerate(MUSCLES):
        if not cables.min_tension_n < pretension[index] < cables.max_tension_n:
            raise DescriptionError(
                f"muscles.{name}.pretension.value",
                f"the {name} cable cannot be taut at primary position within its tension limits: pretension "
                f"{pretension[index]:.3g} N must lie strictly between the minimum {cables.min_tension_n:g} N "
                f"and the maximum {cables.max_tension_n:g} N")
    insertions, head_points = calibrated_geometry(calibration, description)
    moved = np.linalg.norm(insertions - muscles.insertion_eye_m, axis=1)
    for index, name in enumerate(MUSCLES):
        if moved[index] > 0.5 * radius:
            raise DescriptionError(f"muscles.{name}.insertion_correction.value",
                                   f"moves the insertion {moved[index] * 1e3:.1f} mm, more than half the globe's radius")
        if np.linalg.norm(head_points[index]) <= radius * 1.05:
            raise DescriptionError(f"muscles.{name}.head_point_correction.value",
                                   "moves the head point onto or into the eyeball")


def calibrated_geometry(calibration: Calibration, description) -> tuple[np.ndarray, np.ndarray]:
    """Insertions (eye frame, on the globe) and head points (head frame) with the corrections, (6, 3) m."""
    radius = description.eyeball.radius_m
    moved = description.muscles.insertion_eye_m + calibration.value("muscles.insertion_correction")
    insertions = radius * moved / np.linalg.norm(moved, axis=1, keepdims=True)
    head_points = description.muscles.head_point_m + calibration.value("muscles.head_point_correction")
    return insertions, head_points


def common_rotation(points: np.ndarray, corrections: np.ndarray) -> np.ndarray:
    """The small rotation ``ω`` (rad) that best explains moves of ``points`` (N, 3) by ``corrections`` (N, 3) as
    ``ω × point`` about the origin (least squares)."""
    points = np.asarray(points, dtype=float)
    # ω × p = −[p]× ω: stack −[p]× and solve for ω.
    skew = np.zeros((len(points), 3, 3))
    skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -points[:, 2], points[:, 1], -points[:, 0]
    skew = skew - np.swapaxes(skew, 1, 2)
    design = -skew.reshape(-1, 3)
    return np.linalg.lstsq(design, np.asarray(corrections, dtype=float).reshape(-1), rcond=None)[0]


def without_common_rotation(points: np.ndarray, corrections: np.ndarray) -> np.ndarray:
    """``corrections`` less their :func:`common_rotation` (module doc: the frames are defined by the parts)."""
    omega = common_rotation(points, corrections)
    return np.asarray(corrections, dtype=float) - np.cross(omega, np.asarray(points, dtype=float))


def calibrated_camera_and_panel(calibration: Calibration, camera, panel):
    """The camera with its mount rotation and the panel with its pose corrected (new frozen specs)."""
    mount = Rotation.from_rotvec(np.array(calibration.value("camera.mount_rotation"))).as_matrix()
    panel_rotation = Rotation.from_rotvec(np.array(calibration.value("panel.rotation_correction"))).as_matrix()
    new_camera = replace(camera, R_eye_camera=_frozen(camera.R_eye_camera @ mount))
    new_panel = replace(panel, R_head_panel=_frozen(panel_rotation @ panel.R_head_panel),
                        t_head_panel=_frozen(panel.t_head_panel + calibration.value("panel.position_correction")))
    return new_camera, new_panel


def apply_calibration(description, calibration: Calibration):
    """The calibrated description: geometry, per-cable stiffness, pretension and zero offsets, scaled
    damping and inertia, corrected camera and panel, the current-to-tension constants (module doc).

    The result's ``calibration`` is the overlay (its uncertainties included) and its ``nominal`` the
    description it was applied to.
    """
    check_against_description(calibration, description)
    insertions, head_points = calibrated_geometry(calibration, description)
    eyeball = description.eyeball
    new_eyeball = replace(eyeball, damping_n_m_s=eyeball.damping_n_m_s * float(calibration.value("eyeball.damping_scale")),
                          inertia_kg_m2=_frozen(eyeball.inertia_kg_m2 * float(calibration.value("eyeball.inertia_scale"))))
    cables = replace(description.cables, stiffness_n_per_m=calibration.value("muscles.stiffness"),
                     pretension_n=calibration.value("muscles.pretension"),
                     zero_offset_rad=calibration.value("muscles.spindle_zero_offset"),
                     current_to_tension_n_per_a=calibration.value("muscles.current_to_tension"))
    camera, panel = description.camera, description.panel
    if camera is not None and panel is not None:
        camera, panel = calibrated_camera_and_panel(calibration, camera, panel)
    return replace(description, eyeball=new_eyeball,
                   muscles=replace(description.muscles, insertion_eye_m=_frozen(insertions),
                                   head_point_m=_frozen(head_points)),
                   cables=cables, camera=camera, panel=panel, calibration=calibration,
                   nominal=description if description.nominal is None else description.nominal)


def calibration_document(calibration: Calibration, header: str = "") -> str:
    """The overlay as YAML text (the format of the module doc), leaves in :data:`PARAMETERS` order."""
    def leaf(parameter: Parameter, value, uncertainty, source):
        return {"value": _plain(value), "unit": parameter.unit, "uncertainty": _plain(uncertainty), "source": source}

    document: dict = {"robot": calibration.robot, "muscles": {m: {} for m in MUSCLES}}
    for parameter in PARAMETERS:
        values, uncertainties = calibration.value(parameter.name), calibration.uncertainties[parameter.name]
        if parameter.per_muscle:
            for index, muscle in enumerate(MUSCLES):
                source = calibration.sources.get(f"muscles.{muscle}.{parameter.key}", "unstated")
                document["muscles"][muscle][parameter.key] = leaf(parameter, values[index], uncertainties[index], source)
        else:
            section = document.setdefault(parameter.section, {})
            section[parameter.key] = leaf(parameter, values, uncertainties,
                                          calibration.sources.get(parameter.name, "unstated"))
    comment = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines())
    return comment + yaml.safe_dump(document, sort_keys=False, width=110, default_flow_style=None)


def write_calibration(calibration: Calibration, path: str | Path, header: str = "") -> None:
    """Write an overlay file that :func:`read_calibration` reads back to the same values."""
    Path(path).write_text(calibration_document(calibration, header), encoding="utf-8")


def one_sigma_perturbations(calibration: Calibration):
    """``(leaf label, overlay)`` for every uncertain scalar of ``calibration``, moved by one standard deviation.

    The first-order spread of anything computed from a description is the root sum of squares of its
    change over these (used for safety margins where the model is uncertain).
    """
    for parameter in PARAMETERS:
        values, sigmas = calibration.value(parameter.name), calibration.uncertainties[parameter.name]
        for index in np.ndindex(sigmas.shape):
            if not sigmas[index] > 0:
                continue
            moved = np.array(values, dtype=float)
            moved[index] += sigmas[index]
            label = f"muscles.{MUSCLES[index[0]]}.{parameter.key}" if parameter.per_muscle else parameter.name
            component = index[1:] if parameter.per_muscle else index
            yield label + ("[" + ",".join(map(str, component)) + "]" if component else ""), \
                calibration.replaced({parameter.name: moved})


def _plain(value):
    array = np.asarray(value, dtype=float)
    return float(array) if array.ndim == 0 else array.tolist()


def _frozen(array) -> np.ndarray:
    array = np.array(array, dtype=float)
    array.setflags(write=False)
    return array
