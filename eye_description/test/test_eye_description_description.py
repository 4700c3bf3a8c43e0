"""The description: Table II converted and scaled, SO from the trochlea, motor facts, validation errors."""

import math
from pathlib import Path

import numpy as np
import pytest

from eye_description.description import load_description, with_pulleys
from eye_description.fields import DescriptionError
from eye_description.frames import MUSCLES

CONFIG = Path(__file__).resolve().parents[1] / "eye_description" / "config"


@pytest.fixture(scope="module")
def description():
    return load_description(with_camera=False)


def test_insertions_lie_on_the_8cm_globe_and_head_points_outside(description):
    p = description.muscles.insertion_eye_m
    assert description.muscles.names == MUSCLES
    np.testing.assert_allclose(np.linalg.norm(p, axis=1), 0.04, rtol=1e-12)
    assert np.all(np.linalg.norm(description.muscles.head_point_m, axis=1) > 0.04)


def test_table_ii_axes_map_to_rep103(description):
    # Table II MR insertion (-9.65, 8.84, 0) mm: nasal (left for the right eye) and anterior.
    mr = description.muscles.insertion_eye_m[MUSCLES.index("MR")]
    np.testing.assert_allclose(mr / np.linalg.norm(mr), np.array([8.84, 9.65, 0.0]) / math.hypot(8.84, 9.65))
    # LR insertion is temporal: to the right (-y); the recti origins are behind the eye (-x).
    assert description.muscles.insertion_eye_m[MUSCLES.index("LR")][1] < 0
    assert np.all(description.muscles.head_point_m[:4, 0] < 0)
    # Origins are scaled by 40/12: the MR origin (-17, -30, 1) mm → (-0.1, 0.0567, 0.0033) m.
    np.testing.assert_allclose(description.muscles.head_point_m[0], np.array([-30.0, 17.0, 1.0]) * 1e-3 * 40 / 12)


def test_superior_oblique_acts_from_the_trochlea_in_front_of_the_centre(description):
    so = MUSCLES.index("SO")
    trochlea = description.muscles.head_point_m[so]
    insertion = description.muscles.insertion_eye_m[so]
    assert trochlea[0] > 0 and trochlea[1] > 0 and trochlea[2] > 0   # anterior, nasal, superior
    pull = trochlea - insertion
    horizontal_angle = math.degrees(math.atan2(abs(pull[1]), pull[0]))
    assert 40.0 < horizontal_angle < 60.0   # anatomy: the SO tendon meets the globe at about 51-54 deg


def test_motor_spec_holds_the_datasheet_facts(description):
    m = description.motor
    assert m.pulses_per_revolution == 4096
    assert m.gear_ratio == 212.6
    assert m.no_load_speed_rad_s == pytest.approx(77 * 2 * math.pi / 60)
    assert m.stall_torque_n_m == 3.0 and m.stall_current_a == 2.3
    assert m.current_unit_a == pytest.approx(2.69e-3)
    assert m.velocity_unit_rad_s == pytest.approx(0.229 * 2 * math.pi / 60)
    assert m.profile_acceleration_unit_rad_s2 == pytest.approx(214.577 * 2 * math.pi / 3600)
    assert m.current_limit_a == pytest.approx(1193 * 2.69e-3, rel=1e-5)
    assert m.viscous_friction_n_m_s > 0


def test_every_value_has_a_source(description):
    assert len(description.provenance) > 40
    assert all(p.source for p in description.provenance.values())
    assert "trochlea" in description.provenance["eye:geometry.muscles.SO.origin"].source


@pytest.mark.parametrize("mutate, field", [
    (lambda d: d["cables"].pop("stiffness"), "cables.stiffness"),
    (lambda d: d["cables"]["stiffness"].update(value=float("nan")), "cables.stiffness.value"),
    (lambda d: d["cables"]["stiffness"].update(unit="N/mm"), "cables.stiffness.unit"),
    (lambda d: d["eyeball"]["radius"].update(value=-0.04), "eyeball.radius.value"),
    (lambda d: d["cables"]["pretension"].update(value=50.0), "cables.pretension"),
    (lambda d: d["geometry"]["muscles"]["SO"]["origin"].update(value=[1.0, 1.0, 1.0]), "geometry.muscles.SO.origin"),
    (lambda d: d["geometry"]["muscles"]["IO"]["insertion"].update(value=[1.0, 2.0]), "geometry.muscles.IO.insertion.value"),
    (lambda d: d["eyeball"]["damping"].update(source=" "), "eyeball.damping.source"),
    (lambda d: d["pulleys"].update(model="elastic"), "pulleys.model"),
    (lambda d: d["pulleys"]["points"]["LR"].update(value=[10.0, 0.0, 0.0]), "pulleys.points.LR"),
    (lambda d: d["pulleys"]["points"].update(XX=d["pulleys"]["points"]["LR"]), "pulleys.points"),
    (lambda d: d["pulleys"]["active_fraction"].update(value=1.5), "pulleys.active_fraction.value"),
])
def test_bad_fields_are_named(modified_yaml, mutate, field):
    with pytest.raises(DescriptionError) as error:
        load_description(modified_yaml(CONFIG / "eye.yaml", mutate), with_camera=False)
    assert error.value.field_path == field


def test_packaged_files_are_declared_in_setup():
    setup_text = (Path(__file__).resolve().parents[1] / "setup.py").read_text()
    assert '"config/*.yaml"' in setup_text and "share/" in setup_text
    assert {p.name for p in CONFIG.glob("*.yaml")} >= {"eye.yaml", "motors.yaml", "nori_eye.yaml"}


def test_primary_position_is_straight_ahead(description, modified_yaml):
    np.testing.assert_array_equal(description.primary_direction, [1.0, 0.0, 0.0])
    path = modified_yaml(CONFIG / "eye.yaml", lambda d: d["frames"]["primary_direction"].update(value=[1.0, 1.0, 0.0]))
    with pytest.raises(DescriptionError) as error:
        load_description(path, with_camera=False)
    assert error.value.field_path == "frames.primary_direction"


def test_rectus_pulleys_are_scaled_like_the_origins_and_lie_behind_the_globe(description):
    pulleys = description.pulleys
    assert pulleys.model == "none" and pulleys.names == ("MR", "LR", "SR", "IR") and pulleys.active_fraction == 0.5
    # Table II axes → head axes, scaled by 40/12 like the origins: the LR pulley (10.4, -9.4, 0) mm.
    np.testing.assert_allclose(pulleys.point_m[1], np.array([-9.4, -10.4, 0.0]) * 1e-3 * 40 / 12)
    distance = np.linalg.norm(pulleys.point_m, axis=1)
    assert np.all(distance > 0.04) and np.all(distance < 0.06)          # outside the globe, close to it
    assert np.all(pulleys.point_m[:, 0] < 0)                            # behind the centre
    assert "recalled" in description.provenance["eye:pulleys.points.LR"].source


def test_with_pulleys_selects_the_routing_and_the_muscles(description):
    assert with_pulleys(description, "none").pulleys.model == "none"
    lateral = with_pulleys(description, "fixed", ["LR"])
    assert lateral.pulleys.model == "fixed" and lateral.pulleys.names == ("LR",)
    np.testing.assert_array_equal(lateral.pulleys.point_m, description.pulleys.point_m[[1]])
    with pytest.raises(ValueError, match="pulley model"):
        with_pulleys(description, "sliding")
    with pytest.raises(ValueError, match="SO"):
        with_pulleys(description, "active", ["SO"])
