"""The XM430-W210-R model against its datasheet (shared/reference/xm430-protocol2.md)."""

import math

import numpy as np
import pytest

from eye_description.description import load_description
from eye_plant_sim.motor import MotorBank, OperatingMode, position_gain_pwm_per_rad

RPM = 2 * math.pi / 60


@pytest.fixture(scope="module")
def spec():
    return load_description(with_camera=False).motor


def dead_band(spec):
    """The position error (rad) at which the P-only loop's torque just equals the gearbox's dry friction."""
    servo_stiffness = spec.torque_constant_n_m_per_a * spec.supply_voltage_v / spec.winding_resistance_ohm \
        * position_gain_pwm_per_rad(spec)
    return spec.coulomb_friction_n_m / servo_stiffness * 1.01


def run(bank, seconds, dt=1e-3, **kwargs):
    trace = []
    for _ in range(round(seconds / dt)):
        bank.step(dt, **kwargs)
        trace.append((bank.position_rad.copy(), bank.velocity_rad_s.copy(), bank.current_a.copy()))
    return [np.array(x) for x in zip(*trace)]


def test_tuned_no_load_speed_is_the_datasheets_77_rpm_at_full_pwm(spec):
    """A tuned value: motors.yaml derives the viscous friction so that full PWM without load gives the
    e-manual's 77 rpm. This checks that derivation and the model's integration of it, both directions."""
    bank = MotorBank(spec, 2)
    run(bank, 1.0, mode=OperatingMode.PWM, torque_enabled=True, goal_pwm=[1.0, -1.0])
    np.testing.assert_allclose(bank.velocity_rad_s, [77 * RPM, -77 * RPM], rtol=1e-3)


def test_stall_torque_caps_the_output_and_current_is_torque_over_kt(spec):
    # Full PWM against a load just below the 3.0 N*m stall torque (within the gearbox's dry friction):
    # the shaft holds, at the 2.3 A stall current.
    bank = MotorBank(spec, 1)
    position, _, current = run(bank, 0.5, mode=OperatingMode.PWM, torque_enabled=True, goal_pwm=1.0,
                               load_torque_nm=3.0 - 0.5 * spec.coulomb_friction_n_m)
    assert abs(position[-1, 0]) < 1e-6
    assert current[-1, 0] == pytest.approx(2.3, rel=1e-6)
    assert bank.torque_n_m[0] == pytest.approx(3.0, rel=1e-6)
    # A load beyond stall (plus the gearbox friction) back-drives it, even asking for the Current Limit.
    bank = MotorBank(spec, 1)
    position, velocity, current = run(bank, 0.5, mode=OperatingMode.CURRENT, torque_enabled=True,
                                      goal_current_a=spec.current_limit_a, load_torque_nm=3.3)
    assert position[-1, 0] < -0.01 and velocity[-1, 0] < 0
    assert np.all(current[:, 0] * spec.torque_constant_n_m_per_a <= 3.0 + 1e-9 + spec.torque_constant_n_m_per_a
                  * (-velocity[:, 0].min()) * spec.torque_constant_n_m_per_a / spec.winding_resistance_ohm)


def test_speed_falls_linearly_with_load_along_the_speed_torque_line(spec):
    loads = np.array([0.0, 0.75, 1.5, 2.25])
    bank = MotorBank(spec, loads.size)
    run(bank, 1.0, mode=OperatingMode.PWM, torque_enabled=True, goal_pwm=1.0, load_torque_nm=loads)
    speeds = bank.velocity_rad_s
    slopes = np.diff(speeds) / np.diff(loads)
    np.testing.assert_allclose(slopes, slopes[0], rtol=1e-6)
    assert speeds[0] == pytest.approx(77 * RPM, rel=1e-3)      # the tuned no-load speed, as above
    # Extrapolated to zero speed, the line ends at the stall torque minus the gearbox's Coulomb friction.
    assert -speeds[0] / slopes[0] == pytest.approx(3.0 - spec.coulomb_friction_n_m, rel=1e-6)


def test_an_unfollowable_position_step_moves_no_faster_than_the_motor_can(spec):
    bank = MotorBank(spec, 1)
    _, velocity, current = run(bank, 1.5, mode=OperatingMode.POSITION, torque_enabled=True, goal_position_rad=3.0)
    assert velocity.max() <= 77 * RPM * (1 + 1e-9)
    assert np.abs(current).max() <= spec.current_limit_a
    assert bank.position_rad[0] == pytest.approx(3.0, abs=dead_band(spec))


def test_current_limit_caps_the_current_modes_only(spec):
    # ROBOTIS e-manual, Current Limit (38): "used in Torque Control Mode and Current-based Position
    # Control Mode". A 0.2 A limit leaves a loaded position-mode step as it is without one, and
    # caps the same step in current-based position mode (there with Goal Current at the limit).
    load = 0.25  # N*m, a taut cable (25 N on a 10 mm spindle)
    step = dict(torque_enabled=True, goal_position_rad=1.0, load_torque_nm=load)
    free, limited = MotorBank(spec, 1), MotorBank(spec, 1)
    _, _, free_current = run(free, 0.3, mode=OperatingMode.POSITION, **step)
    _, _, limited_current = run(limited, 0.3, mode=OperatingMode.POSITION, current_limit_a=0.2, **step)
    np.testing.assert_array_equal(limited_current, free_current)
    assert np.abs(free_current).max() > 1.0
    capped = MotorBank(spec, 1)
    _, _, capped_current = run(capped, 0.3, mode=OperatingMode.CURRENT_BASED_POSITION, current_limit_a=0.2,
                               goal_current_a=0.2, **step)
    assert np.abs(capped_current).max() <= 0.2 + 1e-12
    # 0.2 A gives Kt * 0.2 A of torque, about 0.26 N*m: barely above the load, so the step is slow.
    assert capped.position_rad[0] < 0.5 * free.position_rad[0]


def test_profile_velocity_and_acceleration_are_honoured(spec):
    bank = MotorBank(spec, 1)
    v_profile, a_profile = 2.0, 10.0
    references = []
    for _ in range(1500):
        bank.step(1e-3, mode=OperatingMode.POSITION, torque_enabled=True, goal_position_rad=2.0,
                  profile_velocity_rad_s=v_profile, profile_acceleration_rad_s2=a_profile)
        references.append((bank.reference_position_rad[0], bank.reference_velocity_rad_s[0], bank.velocity_rad_s[0]))
    ref_p, ref_v, shaft_v = np.array(references).T
    assert ref_v.max() == pytest.approx(v_profile, rel=1e-9)
    assert np.abs(np.diff(ref_v)).max() <= a_profile * 1e-3 * (1 + 1e-9)
    cruise = (ref_v == v_profile)
    assert cruise.sum() > 500  # 2 rad at 2 rad/s with 0.2 s ramps: about 0.8 s of cruise
    np.testing.assert_allclose(shaft_v[cruise][200:], v_profile, rtol=0.02)
    assert ref_p[-1] == 2.0 and bank.position_rad[0] == pytest.approx(2.0, abs=dead_band(spec))


def test_position_mode_clips_to_the_position_limits_extended_mode_does_not(spec):
    bank = MotorBank(spec, 2)
    run(bank, 2.0, mode=[OperatingMode.POSITION, OperatingMode.EXTENDED_POSITION], torque_enabled=True,
        goal_position_rad=5.0)
    assert bank.position_rad[0] == pytest.approx(spec.position_limit_max_rad, abs=2e-3)
    assert bank.position_rad[1] == pytest.approx(5.0, abs=2e-3)


def test_current_based_position_caps_the_current_at_goal_current(spec):
    bank = MotorBank(spec, 1)
    position, _, current = run(bank, 1.0, mode=OperatingMode.CURRENT_BASED_POSITION, torque_enabled=True,
                               goal_position_rad=1.0, goal_current_a=0.3, load_torque_nm=0.6)
    # 0.3 A gives 0.39 N*m < 0.6 N*m of load: the servo yields instead of reaching its goal.
    assert np.abs(current).max() <= 0.3 + 1e-12
    assert position[-1, 0] < 0.0
    bank = MotorBank(spec, 1)
    run(bank, 1.0, mode=OperatingMode.CURRENT_BASED_POSITION, torque_enabled=True, goal_position_rad=1.0,
        goal_current_a=1.0, load_torque_nm=0.2)
    assert bank.position_rad[0] == pytest.approx(1.0, abs=0.02)


def test_velocity_mode_reaches_goal_velocity_with_profile_acceleration(spec):
    bank = MotorBank(spec, 1)
    _, velocity, _ = run(bank, 1.0, mode=OperatingMode.VELOCITY, torque_enabled=True, goal_velocity_rad_s=4.0,
                         profile_acceleration_rad_s2=20.0)
    assert velocity[-1, 0] == pytest.approx(4.0, rel=0.01)
    assert velocity[100, 0] < 0.5 * 4.0  # the 20 rad/s^2 ramp needs 0.2 s
    # Asking more than the Velocity Limit gets the Velocity Limit.
    bank = MotorBank(spec, 1)
    run(bank, 1.0, mode=OperatingMode.VELOCITY, torque_enabled=True, goal_velocity_rad_s=50.0)
    assert bank.velocity_rad_s[0] <= spec.velocity_limit_rad_s * 1.01


def test_torque_off_shaft_is_back_driven_only_past_the_friction(spec):
    bank = MotorBank(spec, 2)
    run(bank, 0.5, mode=OperatingMode.POSITION, torque_enabled=False,
        load_torque_nm=[0.5 * spec.coulomb_friction_n_m, 3 * spec.coulomb_friction_n_m])
    assert bank.position_rad[0] == 0.0 and bank.current_a[0] == 0.0
    assert bank.position_rad[1] < -0.05


def test_bank_is_vectorised_like_independent_motors(spec):
    modes = [OperatingMode.POSITION, OperatingMode.PWM, OperatingMode.CURRENT]
    kwargs = dict(goal_position_rad=[1.0, 0.0, 0.0], goal_pwm=[0.0, 0.4, 0.0], goal_current_a=[0.0, 0.0, 0.5],
                  load_torque_nm=[0.1, 0.2, 0.3])
    bank = MotorBank(spec, 3)
    run(bank, 0.3, mode=modes, torque_enabled=True, **kwargs)
    for index, mode in enumerate(modes):
        single = MotorBank(spec, 1)
        run(single, 0.3, mode=mode, torque_enabled=True, **{k: v[index] for k, v in kwargs.items()})
        assert single.position_rad[0] == pytest.approx(bank.position_rad[index], rel=1e-12, abs=1e-15)


@pytest.mark.parametrize("kwargs", [dict(goal_position_rad=math.nan), dict(load_torque_nm=math.inf),
                                    dict(mode=7)])
def test_bad_inputs_are_refused(spec, kwargs):
    bank = MotorBank(spec, 1)
    call = dict(mode=OperatingMode.POSITION, torque_enabled=True) | kwargs
    with pytest.raises(ValueError):
        bank.step(1e-3, **call)


def test_is_moving_while_the_profile_runs(spec):
    bank = MotorBank(spec, 1)
    bank.step(1e-3, mode=OperatingMode.POSITION, torque_enabled=True, goal_position_rad=0.5,
              profile_velocity_rad_s=2.0, profile_acceleration_rad_s2=20.0)
    assert bank.is_moving[0]
    run(bank, 1.5, mode=OperatingMode.POSITION, torque_enabled=True, goal_position_rad=0.5,
        profile_velocity_rad_s=2.0, profile_acceleration_rad_s2=20.0)
    assert not bank.is_moving[0]


def test_current_based_position_with_the_matched_d_gain_is_the_position_servo_below_its_cap(spec):
    """The robot's firmware cap (motors.yaml safety_settings): mode 5, Current Limit 0.6 A, Position D Gain
    Kt / V. Below the cap it moves exactly as mode 3 (the planner's model): the back-EMF damping mode 3 gets
    from the supply is the D term in mode 5. Above it, the current (so the stall torque) stops at the cap."""
    from eye_plant_sim.motor import back_emf_matching_d_gain

    d_gain = round(back_emf_matching_d_gain(spec))
    assert d_gain == load_description(with_camera=False).safety.position_d_gain
    cap = 0.6
    mode5 = dict(mode=OperatingMode.CURRENT_BASED_POSITION, goal_current_a=cap, current_limit_a=cap,
                 position_d_gain=d_gain)
    small = dict(torque_enabled=True, goal_position_rad=0.02, load_torque_nm=0.05)
    p3, _, i3 = run(MotorBank(spec, 1), 0.3, mode=OperatingMode.POSITION, **small)
    p5, _, i5 = run(MotorBank(spec, 1), 0.3, **mode5, **small)
    assert np.abs(i3).max() < cap  # unsaturated: the case the planner's linear model describes
    np.testing.assert_allclose(p5, p3, atol=1e-6)  # the register's rounding of Kd is all that differs
    stall = dict(torque_enabled=True, goal_position_rad=1.0, load_torque_nm=0.9)  # more than the cap can hold
    _, _, i3 = run(MotorBank(spec, 1), 0.3, mode=OperatingMode.POSITION, **stall)
    p5, _, i5 = run(MotorBank(spec, 1), 0.3, **mode5, **stall)
    assert np.abs(i3).max() > 2.0 and np.abs(i5).max() == pytest.approx(cap)
    # Stalled against the load: the motor holds at most Kt x cap (+ friction) of cable torque.
    assert spec.torque_constant_n_m_per_a * cap + spec.coulomb_friction_n_m < 0.9 and p5[-1] < 0.0 < p3[-1]


def test_the_position_loop_draws_the_current_its_gains_say(spec):
    """``position_loop_current_gains`` against the model itself, below every cap: a spindle turning at 1 rad/s
    held 10 mrad short of its goal draws ``kp · 0.01 − kd · 1`` in its next control period, in current-based
    position mode (with the description's matched D gain) and in position mode (the back-EMF's damping added)."""
    from eye_plant_sim.motor import CONTROL_PERIOD_S, position_loop_current_gains

    d_gain = load_description(with_camera=False).safety.position_d_gain
    for mode in (OperatingMode.CURRENT_BASED_POSITION, OperatingMode.POSITION):
        bank = MotorBank(spec, 1, max_substep_s=CONTROL_PERIOD_S)
        drive = dict(mode=mode, torque_enabled=True, goal_current_a=spec.current_limit_a, position_d_gain=d_gain)
        bank.step(CONTROL_PERIOD_S, goal_position_rad=0.0, **drive)
        bank.velocity_rad_s[:] = 1.0
        bank.step(CONTROL_PERIOD_S, goal_position_rad=bank.position_rad + 0.01, **drive)
        kp, kd = position_loop_current_gains(spec, mode, d_gain)
        assert bank.current_a[0] == pytest.approx(kp * 0.01 - kd * 1.0, rel=1e-9)
    with pytest.raises(ValueError, match="no position loop"):
        position_loop_current_gains(spec, OperatingMode.CURRENT)
