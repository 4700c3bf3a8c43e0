"""The robot's description as frozen, validated dataclasses, loaded from the YAML in ``config/``.

:func:`load_description` reads ``eye.yaml`` (eyeball, muscle geometry, cables), ``motors.yaml``
(the XM430-W210-R) and ``nori_eye.yaml`` (paper 000's two-tendon eye) through
:class:`~eye_description.fields.Fields`, so every number carries its source and a bad field
raises :class:`~eye_description.fields.DescriptionError` naming its dotted path.

Geometry conversion (paper 003 Table II → REP-103 head frame)
--------------------------------------------------------------
Table II is Miller & Robinson's right eye in mm, eye centre at the origin, x lateral (temporal
+), y anterior, z up. The head frame (:mod:`eye_description.frames`) has x forward, y left, z up,
so ``head = (y_table, -x_table, z_table)`` (for the right eye, temporal is to the right). Each
insertion is projected radially onto the 8 cm globe (Table II's insertions lie 12–13 mm from the
centre); each head point (origin, or the trochlea for the SO) is scaled by
``eyeball radius / human eye radius`` so that every pulling direction is kept.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Mapping

import numpy as np

from .calibration import apply_calibration, load_calibration
from .fields import DescriptionError, Fields, Provenance
from .frames import MUSCLES

_RPM = 2.0 * math.pi / 60.0
_PACKAGE_DIR = Path(__file__).resolve().parent


def _table_to_head(points_mm: np.ndarray) -> np.ndarray:
    """Paper 003 Table II axes (x temporal, y anterior, z up; mm) → REP-103 head axes (m)."""
    points = np.asarray(points_mm, dtype=float) * 1e-3
    return np.stack([points[..., 1], -points[..., 0], points[..., 2]], axis=-1)


@dataclass(frozen=True)
class Eyeball:
    """The rigid globe: radius (m), principal inertia (kg·m², eye axes), damping (N·m·s/rad)."""

    radius_m: float
    inertia_kg_m2: np.ndarray          # (3, 3), diagonal in the eye frame
    damping_n_m_s: float               # isotropic viscous damping D (paper 003 eq. 2)
    orbital_stiffness_n_m_per_rad: float  # optional passive restoring stiffness toward primary position


@dataclass(frozen=True)
class MuscleGeometry:
    """Cable end points in SI, rows in :data:`~eye_description.frames.MUSCLES` order.

    ``insertion_eye``: the insertion on the globe in the eye frame (|p| = eyeball radius).
    ``head_point``: the head-fixed routing point in the head frame (the origin; the trochlea for the SO).
    """

    names: tuple[str, ...]
    insertion_eye_m: np.ndarray   # (6, 3)
    head_point_m: np.ndarray      # (6, 3)


@dataclass(frozen=True)
class CableSpec:
    """Cable and spindle: ``tension = k · max(0, l_path + r·(u + z) − l0)`` (paper 003 eqs 4–5).

    Nominal: one stiffness and pretension for all cables and no zero offsets. A calibrated
    description (:func:`eye_description.calibration.apply_calibration`) holds per-cable (6,)
    arrays of ``stiffness_n_per_m``, ``pretension_n``, ``zero_offset_rad`` (the spindle angle at
    which the encoder reads 0) and ``current_to_tension_n_per_a``; ``None`` there means
    ``Kt / spindle radius``.
    """

    spindle_radius_m: float
    stiffness_n_per_m: float | np.ndarray
    pretension_n: float | np.ndarray
    min_tension_n: float
    max_tension_n: float
    breaking_tension_n: float
    zero_offset_rad: float | np.ndarray = 0.0
    current_to_tension_n_per_a: np.ndarray | None = None


@dataclass(frozen=True)
class MotorSpec:
    """One Dynamixel XM430-W210-R, all quantities at the output shaft, SI.

    Electrical model (derived, see :mod:`eye_plant_sim.motor`): ``Kt = stall torque / stall
    current`` and ``R = V / stall current``; the back-EMF constant equals Kt (SI), and the viscous
    friction is the value that, with the Coulomb friction, brings the free shaft to exactly the
    datasheet's no-load speed: ``b = (Kt (V − Kt ω0)/R − τc) / ω0``.
    """

    supply_voltage_v: float
    pulses_per_revolution: int
    gear_ratio: float
    no_load_speed_rad_s: float
    stall_torque_n_m: float
    stall_current_a: float
    current_unit_a: float
    velocity_unit_rad_s: float
    profile_acceleration_unit_rad_s2: float
    current_limit_a: float
    velocity_limit_rad_s: float
    position_limit_min_rad: float
    position_limit_max_rad: float
    output_inertia_kg_m2: float
    coulomb_friction_n_m: float
    position_p_gain: float
    position_i_gain: float
    position_d_gain: float
    velocity_p_gain: float
    velocity_i_gain: float
    pwm_limit: int

    @property
    def torque_constant_n_m_per_a(self) -> float:
        """Kt at the output shaft: stall torque / stall current (N·m/A)."""
        return self.stall_torque_n_m / self.stall_current_a

    @property
    def winding_resistance_ohm(self) -> float:
        """Terminal resistance: supply voltage / stall current (Ω)."""
        return self.supply_voltage_v / self.stall_current_a

    @property
    def viscous_friction_n_m_s(self) -> float:
        """Output viscous friction that makes the unloaded shaft run at exactly the no-load speed."""
        kt, w0 = self.torque_constant_n_m_per_a, self.no_load_speed_rad_s
        drive = kt * (self.supply_voltage_v - kt * w0) / self.winding_resistance_ohm
        return (drive - self.coulomb_friction_n_m) / w0

    @property
    def rad_per_pulse(self) -> float:
        """Output-shaft angle of one encoder pulse (rad)."""
        return 2.0 * math.pi / self.pulses_per_revolution


@dataclass(frozen=True)
class SafetySettings:
    """The firmware settings the robot's motors must hold (checked by the driver at bring-up), SI.

    ``operating_mode`` is the control table's Operating Mode (11); ``shutdown`` the Shutdown (63) bit mask;
    ``position_d_gain`` a register value; the others in SI (the driver converts them to register units).
    """

    operating_mode: int
    current_limit_a: float
    position_d_gain: int
    pwm_limit: int
    velocity_limit_rad_s: float
    temperature_limit_c: int
    shutdown: int
    position_limit_min_rad: float
    position_limit_max_rad: float


@dataclass(frozen=True)
class NoriEye:
    """Paper 000's two-tendon eye: eye points E1–E4 (eye frame) and head points C1–C4 (head frame), m.

    Tendon 1 runs E1–C1 … C3–E3 (motor 1 pulls E1 when v1 > 0, E3 when v1 < 0); tendon 2 runs
    E2–C2 … C4–E4 (paper 000 §V.A, Fig. 7).
    """

    radius_m: float
    eye_points_m: np.ndarray    # (4, 3): E1, E2, E3, E4
    head_points_m: np.ndarray   # (4, 3): C1, C2, C3, C4
    pulley_radius_m: float


#: Cable routings through the rectus pulleys (:class:`Pulleys`).
PULLEY_MODELS = ("none", "fixed", "active")


@dataclass(frozen=True)
class Pulleys:
    """Guide points (pulleys) that the cables of ``names`` pass through on their way to the globe, SI.

    ``model``: "none" (each cable runs from its head point straight onto the globe, paper 003's robot),
    "fixed" (through a head-fixed pulley) or "active" (through a pulley that moves with the eye by
    ``active_fraction`` of its rotation; see :func:`eye_plant_sim.cables.active_pulley_paths`).
    ``point_m`` (len(names), 3): the pulleys at primary position, head frame.
    """

    model: str
    names: tuple[str, ...]
    point_m: np.ndarray
    active_fraction: float


@dataclass(frozen=True)
class EyeDescription:
    """Everything the stack knows about the robot, with the source of every number."""

    eyeball: Eyeball
    muscles: MuscleGeometry
    cables: CableSpec
    motor: MotorSpec
    nori: NoriEye
    safety: SafetySettings | None = None
    primary_direction: np.ndarray = field(default_factory=lambda: _frozen(np.array([1.0, 0.0, 0.0])))
    camera: object = None
    panel: object = None
    provenance: Mapping[str, Provenance] = field(default_factory=dict)
    #: The calibration overlay applied to the nominal files (``None``: the nominal robot).
    calibration: object = None
    #: The nominal description the overlay was applied to (``None`` for the nominal one itself).
    nominal: object = None
    pulleys: Pulleys | None = None


def _config_path(name: str) -> Path:
    """A packaged description file (shipped as package data beside this module).

    Anchored on this module's own location rather than ``importlib.resources.files("eye_description")``:
    run from the repository root, that name resolves to the namespace portion ``./eye_description``
    (the package's project folder), not the installed package.
    """
    return _PACKAGE_DIR / "config" / name


def load_primary_direction(fields: Fields) -> np.ndarray:
    """The line of sight at primary position, head frame (unit vector)."""
    frames = fields.sub("frames")
    direction = frames.array("primary_direction", "1", (3,))
    if not math.isclose(float(np.linalg.norm(direction)), 1.0, rel_tol=1e-9):
        raise DescriptionError(f"{frames.path}.primary_direction", "must be a unit vector")
    return _frozen(direction)


def load_eyeball(fields: Fields) -> Eyeball:
    eb = fields.sub("eyeball")
    inertia = eb.array("inertia_diagonal", "kg*m^2", (3,), 0.0, 1.0, low_inclusive=False)
    return Eyeball(
        radius_m=eb.number("radius", "m", 0.0, 1.0, low_inclusive=False),
        inertia_kg_m2=_frozen(np.diag(inertia)),
        damping_n_m_s=eb.number("damping", "N*m*s/rad", 0.0, 100.0),
        orbital_stiffness_n_m_per_rad=eb.number("orbital_stiffness", "N*m/rad", 0.0, 1e3),
    )


def load_muscles(fields: Fields, eyeball_radius_m: float) -> MuscleGeometry:
    geometry = fields.sub("geometry")
    human_radius = geometry.number("human_eye_radius", "m", 0.0, 0.1, low_inclusive=False)
    muscles = geometry.sub("muscles")
    extra = set(muscles.keys()) - set(MUSCLES)
    if extra:
        raise DescriptionError(f"{muscles.path}", f"unknown muscles {sorted(extra)}; expected {list(MUSCLES)}")
    insertions, head_points = [], []
    for name in MUSCLES:
        muscle = muscles.sub(name)
        insertion = _table_to_head(muscle.array("insertion", "mm", (3,)))
        origin = _table_to_head(muscle.array("origin", "mm", (3,)))
        norm = np.linalg.norm(insertion)
        if norm < 0.5 * human_radius or norm > 1.5 * human_radius:
            raise DescriptionError(f"{muscle.path}.insertion", f"lies {norm * 1e3:.1f} mm from the centre, "
                                   f"not on a globe of radius {human_radius * 1e3:.1f} mm")
        scaled_origin = origin * (eyeball_radius_m / human_radius)
        if np.linalg.norm(scaled_origin) <= eyeball_radius_m * 1.05:
            raise DescriptionError(f"{muscle.path}.origin", "lies on or inside the eyeball once scaled")
        insertions.append(insertion / norm * eyeball_radius_m)
        head_points.append(scaled_origin)
    return MuscleGeometry(MUSCLES, _frozen(np.array(insertions)), _frozen(np.array(head_points)))


def load_pulleys(fields: Fields, eyeball_radius_m: float, head_points_m: np.ndarray) -> Pulleys | None:
    """The ``pulleys`` section (None when the file has none): Table II axes in mm, scaled like the head points.

    Each pulley must lie outside the globe, and the straight cable from its head point to it must
    not pass through the globe.
    """
    if not fields.has("pulleys"):
        return None
    section = fields.sub("pulleys")
    human_radius = fields.sub("geometry").number("human_eye_radius", "m", 0.0, 0.1, low_inclusive=False)
    points = section.sub("points")
    names = tuple(name for name in MUSCLES if points.has(name))
    extra = set(points.keys()) - set(MUSCLES)
    if extra:
        raise DescriptionError(points.path, f"unknown muscles {sorted(extra)}; expected some of {list(MUSCLES)}")
    scaled = []
    for name in names:
        point = _table_to_head(points.array(name, "mm", (3,))) * (eyeball_radius_m / human_radius)
        if np.linalg.norm(point) <= eyeball_radius_m * 1.02:
            raise DescriptionError(f"{points.path}.{name}", "lies on or inside the eyeball once scaled")
        head = head_points_m[MUSCLES.index(name)]
        along = np.clip(np.dot(-point, head - point) / np.dot(head - point, head - point), 0.0, 1.0)
        if np.linalg.norm(point + along * (head - point)) < eyeball_radius_m:
            raise DescriptionError(f"{points.path}.{name}", "the cable from the head point to this pulley "
                                   "would pass through the eyeball")
        scaled.append(point)
    fraction = section.number("active_fraction", "1", 0.0, 1.0)
    return Pulleys(section.text("model", PULLEY_MODELS), names, _frozen(np.array(scaled)), fraction)


def with_pulleys(description: EyeDescription, model: str, names=None) -> EyeDescription:
    """``description`` with its cables routed by ``model`` ("none", "fixed" or "active").

    ``names`` limits the pulleys to those muscles (default: every muscle the description has a pulley for).
    """
    if model not in PULLEY_MODELS:
        raise ValueError(f"pulley model must be one of {PULLEY_MODELS}, got {model!r}")
    pulleys = description.pulleys
    if pulleys is None:
        if model == "none":
            return description
        raise ValueError("the description has no pulleys (no 'pulleys' section in its eye file)")
    if names is not None:
        unknown = set(names) - set(pulleys.names)
        if unknown:
            raise ValueError(f"no pulley described for {sorted(unknown)}; the description has {list(pulleys.names)}")
        keep = [index for index, name in enumerate(pulleys.names) if name in names]
        pulleys = replace(pulleys, names=tuple(pulleys.names[i] for i in keep),
                          point_m=_frozen(pulleys.point_m[keep]))
    nominal = description.nominal   # a calibrated description's nominal one is routed the same way
    return replace(description, pulleys=replace(pulleys, model=model),
                   nominal=None if nominal is None else with_pulleys(nominal, model, names))


def load_cables(fields: Fields) -> CableSpec:
    c = fields.sub("cables")
    spec = CableSpec(
        spindle_radius_m=c.number("spindle_radius", "m", 0.0, 0.1, low_inclusive=False),
        stiffness_n_per_m=c.number("stiffness", "N/m", 0.0, 1e6, low_inclusive=False),
        pretension_n=c.number("pretension", "N", 0.0, 1e3, low_inclusive=False),
        min_tension_n=c.number("min_tension", "N", 0.0, 1e3),
        max_tension_n=c.number("max_tension", "N", 0.0, 1e3, low_inclusive=False),
        breaking_tension_n=c.number("breaking_tension", "N", 0.0, 1e4, low_inclusive=False),
    )
    if not spec.min_tension_n < spec.pretension_n < spec.max_tension_n:
        raise DescriptionError(f"{c.path}.pretension", "must lie strictly between min_tension and max_tension")
    if not spec.max_tension_n < spec.breaking_tension_n:
        raise DescriptionError(f"{c.path}.breaking_tension", "must exceed max_tension")
    return spec


def load_motor(fields: Fields) -> MotorSpec:
    m = fields.sub("xm430_w210_r")
    pulses = m.number("pulses_per_revolution", "1", 1, 1 << 20)
    if pulses != int(pulses):
        raise DescriptionError(f"{m.path}.pulses_per_revolution", "must be an integer")
    spec = MotorSpec(
        supply_voltage_v=m.number("supply_voltage", "V", 0.0, 48.0, low_inclusive=False),
        pulses_per_revolution=int(pulses),
        gear_ratio=m.number("gear_ratio", "1", 1.0, 1e4),
        no_load_speed_rad_s=m.number("no_load_speed", "rpm", 0.0, 1e4, low_inclusive=False) * _RPM,
        stall_torque_n_m=m.number("stall_torque", "N*m", 0.0, 100.0, low_inclusive=False),
        stall_current_a=m.number("stall_current", "A", 0.0, 100.0, low_inclusive=False),
        current_unit_a=m.number("current_unit", "A", 0.0, 1.0, low_inclusive=False),
        velocity_unit_rad_s=m.number("velocity_unit", "rpm", 0.0, 10.0, low_inclusive=False) * _RPM,
        profile_acceleration_unit_rad_s2=m.number("profile_acceleration_unit", "rev/min^2", 0.0, 1e4,
                                                  low_inclusive=False) * 2.0 * math.pi / 3600.0,
        current_limit_a=m.number("current_limit", "A", 0.0, 100.0, low_inclusive=False),
        velocity_limit_rad_s=m.number("velocity_limit", "rad/s", 0.0, 1e3, low_inclusive=False),
        position_limit_min_rad=m.number("position_limit_min", "rad", -1e4, 1e4),
        position_limit_max_rad=m.number("position_limit_max", "rad", -1e4, 1e4),
        output_inertia_kg_m2=m.number("output_inertia", "kg*m^2", 0.0, 10.0, low_inclusive=False),
        coulomb_friction_n_m=m.number("coulomb_friction", "N*m", 0.0, 10.0),
        position_p_gain=m.number("position_p_gain", "1", 0.0, 16383),
        position_i_gain=m.number("position_i_gain", "1", 0.0, 16383),
        position_d_gain=m.number("position_d_gain", "1", 0.0, 16383),
        velocity_p_gain=m.number("velocity_p_gain", "1", 0.0, 16383),
        velocity_i_gain=m.number("velocity_i_gain", "1", 0.0, 16383),
        pwm_limit=int(m.number("pwm_limit", "1", 1, 885)),
    )
    if spec.position_limit_min_rad >= spec.position_limit_max_rad:
        raise DescriptionError(f"{m.path}.position_limit_min", "must be below position_limit_max")
    if spec.viscous_friction_n_m_s < 0.0:
        raise DescriptionError(f"{m.path}.coulomb_friction",
                               "too large: the shaft could not reach the no-load speed")
    return spec


def load_safety(fields: Fields, motor: MotorSpec) -> SafetySettings:
    f = fields.sub("safety_settings")
    spec = SafetySettings(
        operating_mode=int(f.number("operating_mode", "1", 0, 16)),
        current_limit_a=f.number("current_limit", "A", 0.0, motor.current_limit_a, low_inclusive=False),
        position_d_gain=int(f.number("position_d_gain", "1", 0, 16383)),
        pwm_limit=int(f.number("pwm_limit", "1", 1, 885)),
        velocity_limit_rad_s=f.number("velocity_limit", "rad/s", 0.0, motor.velocity_limit_rad_s * 1.0001,
                                      low_inclusive=False),
        temperature_limit_c=int(f.number("temperature_limit", "degC", 0, 100)),
        shutdown=int(f.number("shutdown", "1", 0, 255)),
        position_limit_min_rad=f.number("position_limit_min", "rad", motor.position_limit_min_rad, 0.0),
        position_limit_max_rad=f.number("position_limit_max", "rad", 0.0, motor.position_limit_max_rad),
    )
    if spec.operating_mode not in (0, 1, 3, 4, 5, 16):
        raise DescriptionError(f"{f.path}.operating_mode", "must be an XM430 Operating Mode (0, 1, 3, 4, 5, 16)")
    return spec


def load_nori(fields: Fields) -> NoriEye:
    n = fields.sub("nori_eye")
    radius = n.number("radius", "m", 0.0, 1.0, low_inclusive=False)
    eye_points, head_points = [], []
    for index in range(1, 5):
        e = n.array(f"E{index}", "m", (3,))
        c = n.array(f"C{index}", "m", (3,))
        if not math.isclose(float(np.linalg.norm(e)), radius, rel_tol=1e-3):
            raise DescriptionError(f"{n.path}.E{index}", "must lie on the eyeball (|E| = radius)")
        if np.linalg.norm(c) < radius * (1.0 - 1e-3):
            raise DescriptionError(f"{n.path}.C{index}", "must lie on or outside the eyeball")
        eye_points.append(e)
        head_points.append(c)
    return NoriEye(radius, _frozen(np.array(eye_points)), _frozen(np.array(head_points)),
                   n.number("pulley_radius", "m", 0.0, 1.0, low_inclusive=False))


def load_description(path: str | Path | None = None, *, motors_path: str | Path | None = None,
                     nori_path: str | Path | None = None, with_camera: bool = True,
                     calibration: str | Path | None = None) -> EyeDescription:
    """Load the robot's description: the packaged YAML by default, or the given files.

    ``path`` is the eye file (eyeball, geometry, cables). The camera and panel come from
    :func:`eye_description.camera.load_camera_and_panel` when that module is installed and
    ``with_camera`` is true. ``calibration`` is a calibration overlay file
    (:mod:`eye_description.calibration`) applied to the nominal description; without it the
    description is the nominal one.
    """
    eye_fields = Fields.from_file(path or _config_path("eye.yaml"))
    motor_fields = Fields.from_file(motors_path or _config_path("motors.yaml"))
    nori_fields = Fields.from_file(nori_path or _config_path("nori_eye.yaml"))
    eyeball = load_eyeball(eye_fields)
    motor = load_motor(motor_fields)
    muscles = load_muscles(eye_fields, eyeball.radius_m)
    description = dict(
        eyeball=eyeball,
        muscles=muscles,
        pulleys=load_pulleys(eye_fields, eyeball.radius_m, muscles.head_point_m),
        cables=load_cables(eye_fields),
        motor=motor,
        nori=load_nori(nori_fields),
        safety=load_safety(motor_fields, motor) if "safety_settings" in motor_fields.keys() else None,
        primary_direction=load_primary_direction(eye_fields),
    )
    provenance: dict[str, Provenance] = {}
    for prefix, fields in (("eye", eye_fields), ("motors", motor_fields), ("nori_eye", nori_fields)):
        provenance.update({f"{prefix}:{key}": value for key, value in fields.provenance.items()})
    camera = panel = None
    if with_camera:
        camera, panel = _load_camera_and_panel()
    nominal = EyeDescription(**description, camera=camera, panel=panel, provenance=provenance)
    if calibration is None:
        return nominal
    return apply_calibration(nominal, load_calibration(calibration, nominal))


def _load_camera_and_panel():
    """The vision helper's camera and panel objects, if its module has landed."""
    try:
        from . import camera as camera_module
    except ImportError:
        return None, None
    loader = getattr(camera_module, "load_camera_and_panel", None)
    if loader is None:
        return None, None
    return loader()


def _frozen(array: np.ndarray) -> np.ndarray:
    array = np.array(array, dtype=float)
    array.setflags(write=False)
    return array
