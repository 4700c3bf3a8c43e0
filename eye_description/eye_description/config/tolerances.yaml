# How far a built robot may differ from the nominal description: the standard uncertainty (1 sigma)
# of each quantity a calibration overlay corrects (eye_description.calibration). These are the priors
# of eye-calibrate's fit and the default magnitudes of `eye-sim perturb`.
# Every leaf is {value, unit, source}; relative tolerances are fractions of the nominal value (unit "1").

tolerances:
  geometry:
    value: 0.001
    unit: m
    source: >-
      issue 11: insertions glued and head points drilled to about a millimetre; per coordinate, for every
      insertion (on the globe, tangential) and every head point
  spindle_zero_offset:
    value: 0.017453292519943295
    unit: rad
    source: "issue 11: spindle zeros set by hand, to about 1 deg"
  pretension:
    value: 0.0
    unit: N
    source: >-
      by definition: the pretension is the designed tension at primary position with the spindle at its
      nominal zero, and a spindle's zero offset is measured from the angle that gives it. Both move the
      same rest length, so a fit cannot separate them; it holds the pretension at its stated value
  stiffness:
    value: 0.2
    unit: "1"
    source: >-
      issue 11: a torsion spring whose stiffness nobody measured; +-20 % is the spread of stock torsion
      springs of one nominal rate
  damping:
    value: 0.3
    unit: "1"
    source: "issue 11: damping of the lubricated rollers (paper 003 §V.B), known to about 30 %"
  inertia:
    value: 0.2
    unit: "1"
    source: "issue 11: the eyeball's inertia (paper 001 Fig. 4 caption) known to about 20 %"
  camera_rotation:
    value: 0.008726646259971648
    unit: rad
    source: "issue 11: the camera's mount in the eye placed by eye, about 0.5 deg per axis"
  panel_position:
    value: 0.005
    unit: m
    source: "issue 11: the panel placed by eye, about 5 mm per axis"
  panel_rotation:
    value: 0.017453292519943295
    unit: rad
    source: "issue 11: the panel placed by eye, about 1 deg per axis"
  current_to_tension:
    value: 0.05
    unit: "1"
    source: >-
      the XM430's torque constant (stall torque / stall current, e-manual) taken as exact at the output,
      with the spindle radius; 5 % covers motor-to-motor spread of the current sense and the winding radius
