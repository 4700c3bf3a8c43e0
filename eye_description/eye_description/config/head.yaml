# The head that carries the eye (paper 001 §II.B, eqs 2, 4, 6, Figs. 5-7), and the two inertial
# measurement units: one in the eyeball (paper 003 §V.A, §VII) and one on the head.
# Every leaf quantity is {value, unit, source}; read by eye_description.head.load_head.
# Where the papers give no number, the value is chosen, and the source says so and why.

head:
  inertia_diagonal:
    value: [0.181, 0.215, 0.142]
    unit: kg*m^2
    source: >-
      paper 001 Fig. 5 caption: Ixx 181, Iyy 215, Izz 142, in the units of its eye inertia (Fig. 4 caption:
      Ixx 0.48, Iyy 0.43, Izz 0.39), which eye.yaml reads as 1e-3 kg*m^2 (the eye then 4.8e-4 kg*m^2, as an
      8 cm globe of ABS with a camera inside is); the same reading gives 0.181, 0.215, 0.142 kg*m^2, about
      400x the eye (the thesis: 'around 1000 times bigger'). Head-frame principal axes (x forward, y left, z up)
  neck_stiffness_diagonal:
    value: [70.0, 35.0, 35.0]
    unit: N*m/rad
    source: >-
      paper 001 Fig. 5 caption gives 'elasticity and damping matrices 1 and 35'. Read in that order (1 N*m/rad,
      35 N*m*s/rad) the head would be overdamped (damping ratio 41, a 35 s time constant), against the same
      page ('well approximated by an underdamped system', settling 'around 10 times' the eye's); read the other
      way round (stiffness 35 N*m/rad, damping 1 N*m*s/rad) it is underdamped with a 2.2 Hz natural frequency
      and damping ratio 0.2, which is the passive human head-neck of the thesis's ref. [10] (Peng, Hain &
      Peterson 1996: second-order underdamped, 5.2 dB resonance at 2.1 Hz). This file takes the second
      reading, a choice. Isotropic about pitch (y) and yaw (z), as the thesis says; about the torsional axis
      (roll, x) stiffer, as the thesis says without a number: 2x, chosen because the human neck's passive range
      in lateral bending (about +-45 deg) is about half its range in axial rotation (+-70-80 deg)
  neck_damping:
    value: 1.0
    unit: N*m*s/rad
    source: >-
      paper 001 Fig. 5 caption, read as explained under neck_stiffness_diagonal (the caption's 'elasticity 1');
      isotropic (paper 001 §IV.A: 'the head, like the eye, is modelled as an isotropic system')
  max_torque:
    value: 20.0
    unit: N*m
    source: >-
      chosen: the largest applied head torque the plant accepts (a larger one is clamped and counted); it holds
      the head 0.57 rad (33 deg) from rest against the 35 N*m/rad neck, beyond the experiments' +-20 deg

# Both IMUs are a Bosch Sensortec BMI088 (6-axis MEMS, 16-bit gyroscope and accelerometer), the part
# of drone and robot flight controllers; figures from its data sheet BST-BMI088-DS001 (rev. 1.3, May
# 2018), and where the stored copies searched for this file lacked the specification table, as
# recalled and marked so. "1 sigma" follows Bosch: typical values are 1-sigma of the parts, min/max 3-sigma.
imu:
  part: BMI088
  rate:
    value: 400.0
    unit: Hz
    source: "BMI088 data sheet §5.5.6: gyroscope output data rates 100-2000 Hz; 400 Hz chosen (twice per 5 ms tick)"
  gyro_noise_density:
    value: 2.443e-4
    unit: rad/s/sqrt(Hz)
    source: >-
      BMI088 data sheet, gyroscope rate noise density 0.014 deg/s/sqrt(Hz) (as quoted by Bosch Sensortec's
      application engineer: 'BMI088 gyro has typical noise density of 0.014dps/rt(Hz)', Bosch Sensortec
      community forum, 2020); an angle random walk of 0.84 deg/sqrt(h)
  gyro_zero_rate_offset:
    value: 0.017453
    unit: rad/s
    source: >-
      BMI088 data sheet, zero-rate offset typical +-1 deg/s (1 sigma), +-3 deg/s min/max (Bosch Sensortec's
      application engineer on the community forum: 'typical +/-1dps or +/-3dps min/max'): the turn-on bias of
      each axis is drawn from N(0, 1 deg/s)
  gyro_bias_instability:
    value: 9.696e-6
    unit: rad/s
    source: >-
      BMI088 data sheet, gyroscope bias stability 2 deg/h (recalled, not read: the stored copies had the
      register pages, not this table); modelled as a first-order Gauss-Markov bias of this stationary sigma
  gyro_bias_correlation_time:
    value: 100.0
    unit: s
    source: >-
      chosen: the data sheet gives no correlation time for its bias stability; 100 s puts the Gauss-Markov
      bias's Allan-deviation bump at the tens of seconds where MEMS gyros' flicker floor usually lies
  gyro_bias_random_walk:
    value: 6.45e-7
    unit: rad/s/sqrt(s)
    source: >-
      chosen (the data sheet gives no rate random walk): the value whose Allan deviation K sqrt(tau/3) reaches
      the bias-instability floor 0.664 x 2 deg/h at tau = 300 s, so the random walk dominates only beyond the
      5-minute runs this stack makes
  gyro_scale_factor_error:
    value: 0.01
    unit: "1"
    source: "BMI088 data sheet, gyroscope sensitivity tolerance +-1 % (1 sigma; recalled, not read)"
  gyro_cross_axis:
    value: 0.01
    unit: "1"
    source: "BMI088 data sheet, gyroscope cross-axis sensitivity +-1 % (1 sigma; recalled, not read)"
  accel_noise_density:
    value: 1.716e-3
    unit: m/s^2/sqrt(Hz)
    source: "BMI088 data sheet, accelerometer output noise density 175 ug/sqrt(Hz) (recalled, not read)"
  accel_zero_g_offset:
    value: 0.196
    unit: m/s^2
    source: "BMI088 data sheet, zero-g offset typical +-20 mg (1 sigma; recalled, not read)"
  accel_bias_random_walk:
    value: 1.0e-5
    unit: m/s^2/sqrt(s)
    source: "chosen (not in the data sheet): a slow wander, below the zero-g offset over an hour"
  accel_scale_factor_error:
    value: 0.005
    unit: "1"
    source: "chosen like the gyroscope's: the data sheet's accelerometer sensitivity tolerance was not found"
  accel_cross_axis:
    value: 0.005
    unit: "1"
    source: "BMI088 data sheet, accelerometer cross-axis sensitivity 0.5 % (recalled, not read)"
  gravity:
    value: 9.80665
    unit: m/s^2
    source: "standard gravity (CGPM 1901); the world's -z in REP-103"
  eye_mount_position:
    value: [-0.015, 0.0, 0.0]
    unit: m
    source: >-
      chosen: paper 003 §V.A puts the IMU inside the eyeball with the camera (Fig. 3) without a position; here
      15 mm behind the centre on the line of sight, behind the camera; eye-frame axes (x line of sight)
  head_mount_position:
    value: [0.0, 0.0, 0.06]
    unit: m
    source: "chosen: on the head box's top plate, 6 cm above the eye's centre; head-frame axes"
