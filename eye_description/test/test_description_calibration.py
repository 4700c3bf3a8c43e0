"""The calibration overlay: its format round-trips, it corrects the description, and bad files are refused by field."""

import math

import numpy as np
import pytest
import yaml

from eye_description.calibration import (PARAMETERS, apply_calibration, load_calibration, load_tolerances,
                                         nominal_calibration, read_calibration, write_calibration)
from eye_description.description import load_description, with_pulleys
from eye_description.fields import DescriptionError
from eye_description.frames import MUSCLES


@pytest.fixture(scope="module")
def description():
    return load_description()


@pytest.fixture()
def nominal_file(tmp_path, description):
    path = tmp_path / "calibration.yaml"
    write_calibration(nominal_calibration(description), path, "test overlay")
    return path


def test_written_overlay_reads_back_with_every_value_unit_uncertainty_and_source(nominal_file, description):
    data = yaml.safe_load(nominal_file.read_text())
    leaves = [data["muscles"][m][p.key] for p in PARAMETERS if p.per_muscle for m in MUSCLES]
    leaves += [data[p.section][p.key] for p in PARAMETERS if not p.per_muscle]
    assert len(leaves) == 6 * 6 + 5
    assert all(set(leaf) == {"value", "unit", "uncertainty", "source"} for leaf in leaves)
    calibration = load_calibration(nominal_file, description)
    original = nominal_calibration(description)
    for parameter in PARAMETERS:
        np.testing.assert_array_equal(calibration.value(parameter.name), original.value(parameter.name))
        np.testing.assert_array_equal(calibration.uncertainties[parameter.name], original.uncertainties[parameter.name])


def test_the_nominal_overlay_changes_nothing(nominal_file, description):
    calibrated = apply_calibration(description, load_calibration(nominal_file, description))
    np.testing.assert_allclose(calibrated.muscles.insertion_eye_m, description.muscles.insertion_eye_m, atol=1e-15)
    np.testing.assert_array_equal(calibrated.muscles.head_point_m, description.muscles.head_point_m)
    np.testing.assert_array_equal(calibrated.cables.stiffness_n_per_m, np.full(6, description.cables.stiffness_n_per_m))
    assert calibrated.eyeball.damping_n_m_s == description.eyeball.damping_n_m_s
    np.testing.assert_allclose(calibrated.camera.R_eye_camera, description.camera.R_eye_camera, atol=1e-15)
    np.testing.assert_allclose(calibrated.panel.R_head_panel, description.panel.R_head_panel, atol=1e-15)
    # Kt / r_s of the XM430 (3.0 N·m / 2.3 A) on the 15 mm spindle.
    np.testing.assert_allclose(calibrated.cables.current_to_tension_n_per_a, 3.0 / 2.3 / 0.015)
    assert description.calibration is None and calibrated.calibration is not None


def test_corrections_act_as_their_definitions_say(description):
    nominal = nominal_calibration(description)
    so = MUSCLES.index("SO")
    shift = np.zeros((6, 3))
    shift[so] = [0.0, 0.001, 0.0]
    head = np.zeros((6, 3))
    head[so] = [0.002, 0.0, -0.001]
    calibration = nominal.replaced({"muscles.insertion_correction": shift, "muscles.head_point_correction": head,
                                    "eyeball.damping_scale": np.array(1.3), "eyeball.inertia_scale": np.array(0.8),
                                    "camera.mount_rotation": np.array([math.radians(0.5), 0.0, 0.0]),
                                    "panel.position_correction": np.array([0.005, 0.0, 0.0])})
    calibrated = apply_calibration(description, calibration)
    insertion = calibrated.muscles.insertion_eye_m[so]
    assert np.linalg.norm(insertion) == pytest.approx(description.eyeball.radius_m, rel=1e-12)   # glued on the globe
    assert np.linalg.norm(insertion - description.muscles.insertion_eye_m[so]) == pytest.approx(1e-3, rel=0.05)
    np.testing.assert_allclose(calibrated.muscles.head_point_m[so], description.muscles.head_point_m[so] + head[so])
    assert calibrated.eyeball.damping_n_m_s == pytest.approx(1.3 * description.eyeball.damping_n_m_s)
    np.testing.assert_allclose(calibrated.eyeball.inertia_kg_m2, 0.8 * description.eyeball.inertia_kg_m2)
    # The mount rotation turns the optical axis by its angle; the panel moves by its correction.
    axis = calibrated.camera.R_eye_camera[:, 2] @ description.camera.R_eye_camera[:, 2]
    assert math.degrees(math.acos(min(1.0, axis))) == pytest.approx(0.5, rel=1e-6)
    np.testing.assert_allclose(calibrated.panel.t_head_panel - description.panel.t_head_panel, [0.005, 0.0, 0.0])


def test_load_description_applies_an_overlay_file(nominal_file):
    calibrated = load_description(calibration=nominal_file)
    assert calibrated.calibration is not None and calibrated.calibration.robot == "nominal"


def test_routing_a_calibrated_description_routes_its_nominal_too(nominal_file):
    """The uncertainty screen perturbs the nominal description: it must carry the same cable routing."""
    routed = with_pulleys(load_description(calibration=nominal_file), "fixed")
    assert routed.pulleys.model == "fixed" and routed.nominal.pulleys.model == "fixed"


def test_tolerances_are_the_issue_magnitudes():
    tolerances = load_tolerances()
    assert tolerances.geometry_m == 1e-3 and tolerances.stiffness == 0.2 and tolerances.damping == 0.3
    assert math.degrees(tolerances.spindle_zero_offset_rad) == pytest.approx(1.0)
    assert math.degrees(tolerances.camera_rotation_rad) == pytest.approx(0.5)
    assert tolerances.panel_position_m == 5e-3 and math.degrees(tolerances.panel_rotation_rad) == pytest.approx(1.0)


def _into_the_globe(muscle):
    """The head-point correction that moves ``muscle``'s head point to 90 % of the globe's radius."""
    description = load_description(with_camera=False)
    head = description.muscles.head_point_m[MUSCLES.index(muscle)]
    return (head * (0.9 * description.eyeball.radius_m / np.linalg.norm(head) - 1.0)).tolist()


def _edited(path, edit):
    data = yaml.safe_load(path.read_text())
    edit(data)
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize("edit, field", [
    (lambda d: d["muscles"]["SR"]["stiffness"].update(value=-500.0), "muscles.SR.stiffness.value"),
    (lambda d: d["muscles"]["SR"]["stiffness"].pop("unit"), "muscles.SR.stiffness.unit"),
    (lambda d: d["muscles"]["IO"]["pretension"].pop("uncertainty"), "muscles.IO.pretension.uncertainty"),
    (lambda d: d["muscles"]["MR"]["stiffness"].update(uncertainty=-1.0), "muscles.MR.stiffness.uncertainty"),
    (lambda d: d["muscles"]["LR"]["spindle_zero_offset"].update(unit="deg"), "muscles.LR.spindle_zero_offset.unit"),
    (lambda d: d["eyeball"]["damping_scale"].update(value=float("nan")), "eyeball.damping_scale.value"),
    (lambda d: d["camera"]["mount_rotation"].update(value=[0.0, 0.0]), "camera.mount_rotation.value"),
    (lambda d: d["muscles"]["SO"].pop("head_point_correction"), "muscles.SO.head_point_correction"),
    (lambda d: d["muscles"].update(XX={}), "muscles.XX"),
    (lambda d: d.pop("panel"), "panel"),
])
def test_malformed_overlays_are_refused_with_the_field_named(nominal_file, description, edit, field):
    with pytest.raises(DescriptionError) as error:
        load_calibration(_edited(nominal_file, edit), description)
    assert error.value.field_path == field


@pytest.mark.parametrize("edit, field, words", [
    # Below the minimum tension at primary with the spindle at zero: the cable cannot be taut there.
    (lambda d: d["muscles"]["SR"]["pretension"].update(value=0.2), "muscles.SR.pretension.value", "cannot be taut"),
    (lambda d: d["muscles"]["SO"]["head_point_correction"].update(value=_into_the_globe("SO")),
     "muscles.SO.head_point_correction.value", "into the eyeball"),
])
def test_physically_impossible_overlays_are_refused_with_the_field_named(nominal_file, description, edit, field,
                                                                         words):
    path = _edited(nominal_file, edit)
    read_calibration(path)                      # well formed
    with pytest.raises(DescriptionError) as error:
        load_calibration(path, description)
    assert error.value.field_path == field and words in str(error.value)


def test_a_common_rotation_of_the_parts_is_found_and_removed(description):
    from eye_description.calibration import common_rotation, without_common_rotation

    points = description.muscles.head_point_m
    turn = np.radians([0.3, -0.2, 0.5])
    moves = np.cross(turn, points) + 1e-4 * np.random.default_rng(0).normal(size=points.shape)
    np.testing.assert_allclose(common_rotation(points, moves), turn, atol=2e-3)
    np.testing.assert_allclose(common_rotation(points, without_common_rotation(points, moves)), 0.0, atol=1e-15)


def test_perturbations_move_one_uncertain_scalar_by_one_sigma(description):
    from eye_description.calibration import one_sigma_perturbations

    prior = nominal_calibration(description)
    perturbations = list(one_sigma_perturbations(prior))
    # 6 zero offsets, 6 stiffnesses, 18 + 18 insertion and head-point coordinates, 6 current constants,
    # 2 eyeball scales, 3 + 3 + 3 camera and panel components; the pretension is exact (σ = 0).
    assert len(perturbations) == 65
    label, moved = perturbations[7]
    assert label == "muscles.LR.stiffness"
    changed = moved.value("muscles.stiffness") - prior.value("muscles.stiffness")
    np.testing.assert_allclose(changed, [0.0, 100.0, 0.0, 0.0, 0.0, 0.0])
