# Dynamixel XM430-W210-R at 12 V, as used for all six cables (paper 003 §V.C).
# Facts: the ROBOTIS e-manual, summarised in shared/reference/xm430-protocol2.md.
xm430_w210_r:
  supply_voltage: {value: 12.0, unit: V, source: "paper 003 robot: XM430-W210-R rated at 12 V (e-manual)"}
  pulses_per_revolution: {value: 4096, unit: "1", source: "XM430-W210 e-manual: resolution 4096 pulse/rev"}
  gear_ratio: {value: 212.6, unit: "1", source: "XM430-W210 e-manual: gear ratio 212.6:1"}
  no_load_speed: {value: 77.0, unit: rpm, source: "XM430-W210 e-manual: no-load speed 77 rpm at 12 V"}
  stall_torque: {value: 3.0, unit: N*m, source: "XM430-W210 e-manual: stall torque 3.0 N*m at 12 V"}
  stall_current: {value: 2.3, unit: A, source: "XM430-W210 e-manual: stall current 2.3 A at 12 V"}
  current_unit: {value: 2.69e-3, unit: A, source: "XM430-W210 e-manual: Present/Goal Current unit 2.69 mA"}
  velocity_unit: {value: 0.229, unit: rpm, source: "XM430-W210 e-manual: velocity unit 0.229 rpm"}
  profile_acceleration_unit: {value: 214.577, unit: rev/min^2, source: "XM430-W210 e-manual: Profile Acceleration unit 214.577 rev/min^2"}
  current_limit: {value: 3.20917, unit: A, source: "XM430-W210 e-manual: Current Limit max 1193 x 2.69 mA"}
  velocity_limit: {value: 7.91367, unit: rad/s, source: "XM430-W210 e-manual: Velocity Limit default 330 x 0.229 rpm = 75.57 rpm"}
  position_limit_min: {value: -3.14159265, unit: rad, source: "XM430 position mode: Min Position Limit 0 pulses, with 2048 pulses as the spindle's 0 rad"}
  position_limit_max: {value: 3.14005867, unit: rad, source: "XM430 position mode: Max Position Limit 4095 pulses, with 2048 pulses as the spindle's 0 rad"}
  output_inertia:
    value: 2.6e-3
    unit: kg*m^2
    source: >-
      not given by ROBOTIS: rotor and gearbox inertia reflected to the output shaft (5.8e-8 kg*m^2 at the
      rotor times 212.6^2), chosen for an 8 ms mechanical time constant (J*R/(Kt*Ke)), typical of a small
      coreless motor; with the default gains the position loop is then near critically damped (no visible
      overshoot, as paper 003 Fig. 7 shows for the whole robot)
  coulomb_friction:
    value: 0.02
    unit: N*m
    source: >-
      not given by ROBOTIS: gearbox dry friction at the output, chosen so that the default position P gain
      settles within about one encoder pulse (0.02 N*m / 13.8 N*m/rad = 1.4 mrad); the viscous friction is
      then derived so that the no-load speed is exactly 77 rpm on the datasheet's stall line
  position_p_gain: {value: 800.0, unit: "1", source: "XM430-W210 e-manual: Position P Gain default 800 (KPP = 800/128)"}
  position_d_gain: {value: 0.0, unit: "1", source: "XM430-W210 e-manual: Position D Gain default 0"}
  position_i_gain: {value: 0.0, unit: "1", source: "XM430-W210 e-manual: Position I Gain default 0"}
  velocity_p_gain: {value: 100.0, unit: "1", source: "XM430-W210 e-manual: Velocity P Gain default 100 (KVP = 100/128)"}
  velocity_i_gain: {value: 1920.0, unit: "1", source: "XM430-W210 e-manual: Velocity I Gain default 1920 (KVI = 1920/65536)"}
  pwm_limit: {value: 885, unit: "1", source: "XM430-W210 e-manual: PWM Limit 885 = 100 %"}

# The firmware settings this robot's six motors must hold (checked by the driver at bring-up; written
# only when asked, with torque off). The cap on cable tension is the firmware's Current Limit in
# current-based position mode: Current Limit "is used in Torque Control Mode and Current-based Position
# Control Mode" (e-manual), and inert in position mode (3), where only PWM Limit caps the output.
safety_settings:
  operating_mode:
    value: 5
    unit: "1"
    source: >-
      current-based position mode, so that Current Limit caps the motor torque and with it the cable
      tension at stall. Position mode (3) could cap only the PWM, which caps speed as much as torque: the
      saccades reach PWM 0.86 (30 eye-plan saccades, seed 2026), so a PWM Limit that leaves them alone
      still lets a stalled motor pull 0.9 x 3 N*m / 15 mm = 180 N, three times the cable's breaking load
      (eye_dynamixel_driver README, "The tension cap")
  current_limit:
    value: 0.6
    unit: A
    source: >-
      the least round value above the saccades' peak motor current (0.554 A in 30 eye-plan saccades of
      5-40 deg, seed 2026: mostly the reflected rotor inertia's acceleration, not the cable), so that the
      cap leaves the sim figures as they are; it holds a stalled motor to (Kt x 0.6 A + Coulomb friction)
      / spindle radius = 53.5 N, below the cable's 60 N breaking load. The working maximum (20 N) is
      enforced by the driver's software tension monitor; the 0.23 A that max_tension x radius / Kt gives
      would slow the saccades about threefold (git log: aefb47b)
  position_d_gain:
    value: 2361
    unit: "1"
    source: >-
      derived (eye_plant_sim.motor.back_emf_matching_d_gain): Kd = Kt / V restores, in mode 5, the
      electrical damping the back-EMF gives mode 3, so that below the current cap mode 5 is the mode-3
      servo of the planner's linear model (test_eye_plant_sim_motor). Check the step response on the robot
  pwm_limit: {value: 885, unit: "1", source: "XM430 e-manual default (100 %): the current cap, not the PWM, limits the tension"}
  velocity_limit: {value: 7.91367, unit: rad/s, source: "XM430 e-manual default Velocity Limit 330 x 0.229 rpm, as xm430_w210_r.velocity_limit"}
  temperature_limit: {value: 80, unit: degC, source: "XM430 e-manual default Temperature Limit 80 degC (the motor's rating)"}
  shutdown:
    value: 52
    unit: "1"
    source: "XM430 e-manual default Shutdown 52: torque off on overheating, electrical shock and overload"
  position_limit_min: {value: -1.5707963, unit: rad, source: "the driver's goal range -pi/2 (Min Position Limit 1024 pulses); +-47 mm of cable at the 15 mm spindle"}
  position_limit_max: {value: 1.5707963, unit: rad, source: "the driver's goal range +pi/2 (Max Position Limit 3072 pulses)"}
