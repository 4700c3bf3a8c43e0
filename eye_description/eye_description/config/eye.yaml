# The six-cable robotic eye of paper 003 (John, Van Opstal, Bernardino), right eye.
# Every leaf quantity is {value, unit, source}; read by eye_description.description.load_description.
# Where the papers give no number, the value is chosen to reproduce their reported behaviour, and
# the source says so.

frames:
  primary_direction:
    value: [1.0, 0.0, 0.0]
    unit: "1"
    source: >-
      primary position is straight ahead: the line of sight along the head frame's +x (REP-103 forward),
      where the eye frame coincides with the head frame (eye_description.frames); Listing's plane is
      then the head's y-z plane

eyeball:
  radius:
    value: 0.04
    unit: m
    source: "paper 003 §V.A: a spherical eyeball of 8 cm diameter"
  inertia_diagonal:
    value: [4.8e-4, 4.3e-4, 3.9e-4]
    unit: kg*m^2
    source: >-
      paper 001 Fig. 4 caption: Ixx 0.48, Iyy 0.43, Izz 0.39 'about 1000x a human eye'
      (a human eye is about 4e-7 kg*m^2), read as 1e-3 kg*m^2; eye-frame principal axes
  damping:
    value: 0.04
    unit: N*m*s/rad
    source: "paper 001 Fig. 4 caption: isotropic damping 0.04 N*m*s (lubricated rollers, paper 003 §V.B)"
  orbital_stiffness:
    value: 0.0
    unit: N*m/rad
    source: >-
      paper 003 §V.B: the eye rests on rollers, with no elastic suspension; 0 by default
      (set it > 0 to model passive orbital tissue)

geometry:
  human_eye_radius:
    value: 0.012
    unit: m
    source: "paper 003 §II: the human eye is approximately spherical with a diameter of 2.4 cm"
  # Miller & Robinson (1984) via paper 003 Table II, right eye, mm, eye centre at the origin,
  # x lateral (temporal +), y anterior, z up. Insertions are projected onto the globe along their
  # direction from the centre; head points are scaled by radius / human_eye_radius.
  muscles:
    MR:
      origin: {value: [-17.00, -30.00, 1.00], unit: mm, source: "paper 003 Table II, MR origin (annulus of Zinn)"}
      insertion: {value: [-9.65, 8.84, 0.00], unit: mm, source: "paper 003 Table II, MR insertion"}
    LR:
      origin: {value: [-13.00, -34.00, -1.00], unit: mm, source: "paper 003 Table II, LR origin (annulus of Zinn)"}
      insertion: {value: [10.08, 6.50, 0.00], unit: mm, source: "paper 003 Table II, LR insertion"}
    SR:
      origin: {value: [-15.00, -31.76, 3.60], unit: mm, source: "paper 003 Table II, SR origin (annulus of Zinn)"}
      insertion: {value: [2.76, 6.46, 10.25], unit: mm, source: "paper 003 Table II, SR insertion"}
    IR:
      origin: {value: [-17.00, -31.76, -2.40], unit: mm, source: "paper 003 Table II, IR origin (annulus of Zinn)"}
      insertion: {value: [1.76, 6.85, -10.22], unit: mm, source: "paper 003 Table II, IR insertion"}
    SO:
      origin:
        value: [-15.27, 8.24, 12.25]
        unit: mm
        source: >-
          the trochlea, not Table II's posterior origin (-18.00, -31.50, 5.00), because the SO cable,
          like the muscle, acts from the trochlea (paper 003 §V.C). Coordinates: the trochlea as the
          SO's functional origin in Miller & Robinson's SQUINT model (paper 003 ref. [6]), superonasal
          and anterior to the eye centre, quoted from memory of that model and not checked against a
          stored copy. Check: the pull direction then makes 48 deg with the line of sight in the horizontal
          plane (anatomy: the SO tendon meets the globe at about 51-54 deg), and the SO abducts, depresses
          and intorts at primary position (paper 003 Table I); with the posterior origin it would elevate
      insertion: {value: [2.90, -8.00, 8.82], unit: mm, source: "paper 003 Table II, SO insertion"}
    IO:
      origin: {value: [-13.00, 10.00, -15.46], unit: mm, source: "paper 003 Table II, IO origin (maxillary bone, anterior)"}
      insertion: {value: [8.00, -9.18, 0.00], unit: mm, source: "paper 003 Table II, IO insertion"}


# The rectus pulleys (Demer and colleagues): connective-tissue sleeves near the globe through which
# each rectus passes; they are its functional origin (posterior to them the path is stable in the
# orbit, anterior to them it follows the insertion). A robot adds them as guide rings. Same axes and
# scaling as the origins above (Table II axes, mm, human; scaled by radius / human_eye_radius).
pulleys:
  model:
    # none | fixed | active; paper 003's robot has no pulleys. eye-sim/eye-plan --pulleys and the
    # nodes' `pulleys` parameter override it.
    none
  active_fraction:
    value: 0.5
    unit: "1"
    source: >-
      the active-pulley hypothesis (Demer; Kono, Clark & Demer 2002, IOVS 43:2179): pulleys shift with
      gaze so that each rectus' pulling direction turns by half the eye's rotation (Raphan 1998, J
      Neurophysiol 79:2653: torque axes turning by 50 % of the eye rotation give Listing's law). 0.5 is
      the hypothesis' value, not a measurement; eye_plant_sim.cables.active_pulley_paths defines the motion
  points:
    MR:
      value: [-14.2, -6.6, 0.0]
      unit: mm
      source: &pulley_source >-
        central-gaze rectus pulley locations in an oculocentric frame (globe centre origin), after Clark,
        Miller & Demer 2000 (IOVS 41:3787, MRI path inflections in 22 orbits) and Kono, Clark & Demer 2002:
        the MR pulley about 14 mm nasal and 6-7 mm behind the globe centre, the LR's about 10 mm temporal
        and 9 mm behind, the SR's and IR's 12-13 mm above and below, 6-8 mm behind. These magnitudes are
        recalled, not read from the papers: the stored material here had only their abstracts, so they
        are unchecked to about +-2 mm. The horizontal recti's pulleys are put in the horizontal plane, and
        the vertical recti's nasal offsets are where Table II's straight origin-insertion line crosses
        the pulley's anteroposterior plane (-3.8 and -4.7 mm), a choice: with 2 mm less (the offsets of
        the primary paths' tangent points) the SR abducted at primary position, against Table I. Check (eye_plant_sim README, Pulleys): every rectus keeps
        paper 003 Table I's actions at primary position, and each pulley lies behind its insertion by
        more than paper 003's range in that muscle's direction
    LR:
      value: [10.4, -9.4, 0.0]
      unit: mm
      source: *pulley_source
    SR:
      value: [-3.8, -7.6, 11.9]
      unit: mm
      source: *pulley_source
    IR:
      value: [-4.7, -6.4, -13.0]
      unit: mm
      source: *pulley_source

cables:
  spindle_radius:
    value: 0.015
    unit: m
    source: >-
      paper 003 gives no spindle size (Fig. 5); chosen so that the XM430's one-turn position range
      (about +-3.1 rad) winds +-47 mm, more than the +-38 mm a 55 deg rotation of the 8 cm eye needs
  stiffness:
    value: 500.0
    unit: N/m
    source: >-
      paper 003 eq. 5 uses one linear k for the nylon cable plus the torsion spring (§V.C); no value is
      given. 500 N/m (a 0.11 N*m/rad torsion spring at the 15 mm spindle; the 0.3 mm nylon is far stiffer)
      is chosen so that, with the damping and inertia above and the XM430 servos in the loop, agonist/
      antagonist motor steps give no overshoot and rise times of tens of ms (paper 003 §VII, Fig. 7):
      55-70 ms here (eye-sim step)
  pretension:
    value: 3.0
    unit: N
    source: >-
      paper 003 §V.C: spindle rotation sets the initial cable lengths and so the pretensions; no value is
      given. Rest lengths are set so that every cable pulls with this tension at primary position with
      the motors at 0 rad
  min_tension:
    value: 0.5
    unit: N
    source: >-
      no-slack threshold (paper 001 §III.F uses a threshold without a number); 0.5 N keeps the 0.3 mm
      nylon straight and on its spindle
  max_tension:
    value: 20.0
    unit: N
    source: >-
      working limit for 0.3 mm nylon monofilament (breaking load about 60 N for typical 0.30 mm line),
      a safety factor of 3; well below the 200 N the 3 N*m stall torque could pull at a 15 mm spindle
  breaking_tension:
    value: 60.0
    unit: N
    source: >-
      typical breaking load of 0.30 mm nylon monofilament (the figure max_tension's safety factor is taken
      from); not measured on this robot's cable. The motors' firmware current cap keeps the stall tension
      below it (motors.yaml, safety_settings.current_limit)
